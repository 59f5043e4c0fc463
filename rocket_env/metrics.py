"""Per-maneuver flight metrics (docs/metrics.md).

A flight is scored window by window: roll 0-5 s, pitch-up 5-10 s and pitch-return
10-15 s for the thesis flight plan (:data:`THESIS_WINDOWS`). Every metric is in degrees
and seconds, because the thesis reports overshoot in degrees.

Overshoot and settling time come from :func:`control.step_info` applied to the window's
normalised response, so that the benchmark's step metrics are the ones python-control
defines rather than a hand-written copy. This module imports neither gymnasium nor
anything of the environment: a :class:`Trajectory` is plain arrays.

Examples
--------
>>> import numpy as np
>>> t = np.arange(0.0, 5.05, 0.1)
>>> roll = 90.0 * (1.0 - np.exp(-2.0 * t))
>>> zeros = np.zeros_like(t)
>>> traj = Trajectory(t, roll, zeros, np.full_like(t, 90.0), zeros, zeros, zeros)
>>> m = window_metrics(traj, THESIS_WINDOWS[0])
>>> m.settled, round(m.settling_time_s, 1), m.overshoot_deg
(True, 1.5, 0.0)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.integrate import trapezoid

from rocket_env.fields import ranged, validate_ranges

__all__ = [
    "BEATS_TOLERANCE",
    "THESIS_WINDOWS",
    "LossBounds",
    "Trajectory",
    "SCORED_METRICS",
    "Window",
    "WindowMetrics",
    "beats",
    "flight_metrics",
    "lost_control_time",
    "window_metrics",
    "worse_metrics",
]

_CHANNELS = ("roll", "pitch")

# Slack on sample times when deciding which samples belong to a window (s): control
# instants are accumulated in floating point, so 5.0 may arrive as 4.999999999999.
_TIME_TOL_S = 1e-9

# A window whose command does not change (|target - c0| below this, deg) has no maneuver.
_NO_MANEUVER_SIZE_DEG = 1e-9

# Settling band for a window without a maneuver (deg): 5 % of a zero-size maneuver
# would be a zero-width band that no real response could ever stay in.
_NO_MANEUVER_BAND_DEG = 0.5

# Tolerance for "the flap is at its limit" (deg): a saturated flap equals the limit up to
# rounding of the action scaling.
_FLAP_LIMIT_TOL_DEG = 1e-6

# Length of the tail over which the steady-state error is averaged (s).
_STEADY_STATE_TAIL_S = 1.0

# How much worse a metric may be and still count as no worse in beats() (deg, and s for the
# settling time): float32 actions move a replayed flight's metrics by about 1e-6, and every
# report rounds them to 0.01 or coarser.
BEATS_TOLERANCE = 1e-4

# python-control's default rise-time limits, as fractions of the maneuver's size.
_RISE_TIME_LIMITS = (0.1, 0.9)


@dataclass(frozen=True)
class Window:
    """One maneuver window of a flight plan.

    Parameters
    ----------
    name : str
        Key of the window in :func:`flight_metrics`' result, e.g. ``"pitch_up"``.
    channel : {"roll", "pitch"}
        Which attitude angle, command and flap the window scores.
    start_s : float
        Start of the window (s), finite.
    end_s : float
        End of the window (s), finite and greater than `start_s`.

    Raises
    ------
    ValueError
        If `channel` is not ``"roll"`` or ``"pitch"``, a bound is not finite, or
        ``end_s <= start_s``.
    """

    name: str  # key in flight_metrics' result
    channel: str  # "roll" or "pitch"
    start_s: float  # window start (s)
    end_s: float  # window end (s), > start_s

    def __post_init__(self) -> None:
        if self.channel not in _CHANNELS:
            raise ValueError(f"channel must be one of {_CHANNELS}, got {self.channel!r}")
        for field_name in ("start_s", "end_s"):
            value = getattr(self, field_name)
            if not math.isfinite(value):
                raise ValueError(f"{field_name} must be finite, got {value!r}")
        if not self.end_s > self.start_s:
            raise ValueError(
                f"end_s must be greater than start_s={self.start_s!r}, got {self.end_s!r}"
            )


THESIS_WINDOWS: tuple[Window, ...] = (
    Window("roll", "roll", 0.0, 5.0),
    Window("pitch_up", "pitch", 5.0, 10.0),
    Window("pitch_return", "pitch", 10.0, 15.0),
)
"""The thesis flight plan: roll to 90 deg, pitch up to 10 deg, pitch back to 0 deg."""


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Plain arrays sampled at the control instants; degrees and seconds.

    Every field is stored as a read-only 1-D ``float64`` copy of what was passed, so a
    trajectory cannot change after it has been scored. Equality is identity (``eq=False``)
    because element-wise ``==`` on arrays has no single truth value.

    Parameters
    ----------
    time_s : array_like
        Sample times (s), strictly increasing.
    roll_deg, pitch_deg : array_like
        Attitude angles (deg).
    roll_cmd_deg, pitch_cmd_deg : array_like
        Commanded angles (deg).
    roll_flap_deg, pitch_flap_deg : array_like
        Flap deflections (deg).

    Raises
    ------
    ValueError
        If a field is not 1-D, the fields differ in length, the time is not strictly
        increasing, or a value is not finite.
    """

    time_s: np.ndarray  # sample times (s), strictly increasing
    roll_deg: np.ndarray  # roll angle (deg)
    pitch_deg: np.ndarray  # pitch angle (deg)
    roll_cmd_deg: np.ndarray  # roll command (deg)
    pitch_cmd_deg: np.ndarray  # pitch command (deg)
    roll_flap_deg: np.ndarray  # roll flap deflection (deg)
    pitch_flap_deg: np.ndarray  # pitch flap deflection (deg)

    def __post_init__(self) -> None:
        length: int | None = None
        for f in fields(self):
            arr = np.array(getattr(self, f.name), dtype=np.float64)
            if arr.ndim != 1:
                raise ValueError(f"{f.name} must be 1-D, got shape {arr.shape}")
            if length is None:
                length = arr.size
            elif arr.size != length:
                raise ValueError(
                    f"all fields must have the same length: time_s has {length} samples, "
                    f"{f.name} has {arr.size}"
                )
            if not np.all(np.isfinite(arr)):
                bad = int(np.flatnonzero(~np.isfinite(arr))[0])
                raise ValueError(f"{f.name} must be finite, got {arr[bad]} at index {bad}")
            arr.setflags(write=False)
            object.__setattr__(self, f.name, arr)
        steps = np.diff(self.time_s)
        if np.any(steps <= 0.0):
            bad = int(np.flatnonzero(steps <= 0.0)[0])
            raise ValueError(
                "time_s must be strictly increasing, got "
                f"time_s[{bad}]={self.time_s[bad]} then time_s[{bad + 1}]={self.time_s[bad + 1]}"
            )


@dataclass(frozen=True)
class WindowMetrics:
    """Metrics of one maneuver window (see :func:`window_metrics` for the definitions).

    Attributes
    ----------
    target_deg : float
        The window's final command (deg).
    size_deg : float
        Size of the maneuver, ``|target - c0|`` (deg).
    overshoot_deg : float
        Largest excursion past the target in the maneuver's direction (deg), >= 0.
    settled : bool
        Whether the response is inside the settling band from some instant to the
        window's end.
    settling_time_s : float
        Time from the window's start to that instant (s); ``math.nan`` when not settled.
    steady_state_error_deg : float
        ``|mean(command - angle)|`` over the window's last second (deg).
    iae_deg_s : float
        Integral of ``|command - angle|`` over the window (deg s).
    time_at_flap_limit_s : float
        Time the flap spends at its deflection limit (s).
    effort_rms_deg : float
        RMS flap deflection over the window (deg).
    """

    target_deg: float
    size_deg: float
    overshoot_deg: float
    settled: bool
    settling_time_s: float
    steady_state_error_deg: float
    iae_deg_s: float
    time_at_flap_limit_s: float
    effort_rms_deg: float

    def as_dict(self) -> dict[str, float | bool | None]:
        """Return the metrics as a JSON-friendly dict.

        Returns
        -------
        dict of str to float, bool or None
            One entry per field, in field order; ``nan`` (a settling time that does not
            exist) becomes ``None``, which JSON can represent.
        """
        out: dict[str, float | bool | None] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool):
                out[f.name] = value
            else:
                out[f.name] = None if math.isnan(value) else float(value)
        return out


def _check_options(flap_limit_deg: float, settling_fraction: float) -> None:
    if not (math.isfinite(flap_limit_deg) and flap_limit_deg > 0.0):
        raise ValueError(f"flap_limit_deg must be a finite number > 0, got {flap_limit_deg!r}")
    if not 0.0 < settling_fraction < 1.0:
        raise ValueError(
            f"settling_fraction must be in the open interval (0, 1), got {settling_fraction!r}"
        )


def _settling_time(timepts: npt.NDArray[np.float64], outside: npt.NDArray[np.bool_]) -> float:
    """Settling time by python-control's rule, for the no-maneuver window.

    The time of the first sample after the last one outside the band, ``nan`` when the
    last sample is outside, ``timepts[0]`` when no sample is.
    """
    idx = np.flatnonzero(outside)
    settled = 0 if idx.size == 0 else int(idx[-1]) + 1
    return float(timepts[settled]) if settled < timepts.size else math.nan


def window_metrics(
    traj: Trajectory,
    window: Window,
    *,
    flap_limit_deg: float = 10.0,
    settling_fraction: float = 0.05,
) -> WindowMetrics:
    r"""Score one maneuver window of a flight.

    Let :math:`y`, :math:`r` and :math:`\delta` be the window's channel's angle, command
    and flap deflection (deg), and take the samples with
    ``start_s - 1e-9 <= t < end_s - 1e-9``. The window is half-open so that the sample at
    ``end_s`` belongs to the next window: a flight plan that switches at ``end_s`` already
    commands the next window's angle there (the stepped plan's pitch command is 0 at
    t = 10 s), and a closed window would take that as its target (pitch-up's target
    would become 0 deg, a maneuver of size 0) and count it in its errors.

    - target :math:`r_f`: the command at the last sample of the window.
    - :math:`c_0`: the command at the last sample before the window, or 0 when there is
      none (the rocket sits at zero attitude before launch, so a plan that commands
      90 deg roll from t = 0 is a 90 deg maneuver).
    - size :math:`s = |r_f - c_0|`, direction :math:`d = \operatorname{sign}(r_f - c_0)`.
    - overshoot :math:`\max(0, \max_t d\,(y - r_f))`.
    - settling time: from the window's start to the first sample after the last sample
      with :math:`|y - r_f| \ge b`, where the band is :math:`b = f s` with
      ``f = settling_fraction``. A sample exactly on the band's edge counts as outside
      (python-control's convention). If the last sample is outside, the window is not
      settled and the settling time is ``nan``; if no sample is outside, it is 0.
    - steady-state error :math:`|\operatorname{mean}(r - y)|` over the samples with
      ``t >= end_s - 1 - 1e-9``.
    - IAE :math:`\int |r - y|\,dt` from the window's first sample to its last, by the
      trapezoidal rule.
    - time at flap limit: :math:`\sum_i (t_{i+1} - t_i)` over the window's samples with
      :math:`|\delta_i| \ge` ``flap_limit_deg - 1e-6``; a sample holds until the next one,
      so the window's last sample counts 0.
    - effort: :math:`\sqrt{\operatorname{mean}(\delta^2)}` over the window's samples.

    Overshoot and settling time are :func:`control.step_info`'s ``Overshoot`` (in percent,
    times :math:`s/100`) and ``SettlingTime`` of the normalised response
    :math:`d\,(y - c_0)` with ``final_output`` :math:`s`, time measured from ``start_s``
    and ``SettlingTimeThreshold`` ``f``. Two cases do not go to ``step_info``:

    - The normalised response never reaches :math:`\min(0.9, 1 - f)\,s`, where
      ``step_info`` would raise ``IndexError`` finding the rise time. The response then
      stays below the target (overshoot 0) and never enters the band (not settled).
      (The guard also keeps ``step_info``'s ``|max| - |final|`` overshoot formula away
      from a response that only goes the wrong way, where it would be spurious.)
    - No maneuver, :math:`s < 10^{-9}` deg: overshoot is 0 and, since 5 % of nothing is
      a band no response can stay in, settling uses an absolute band of 0.5 deg
      instead, by the same rule.

    Parameters
    ----------
    traj : Trajectory
        The flight.
    window : Window
        The window to score.
    flap_limit_deg : float, optional
        Flap deflection limit (deg), > 0. Default 10.
    settling_fraction : float, optional
        Settling band as a fraction of the maneuver's size, in (0, 1). Default 0.05.

    Returns
    -------
    WindowMetrics
        The window's metrics.

    Raises
    ------
    ValueError
        If an option is out of range, the trajectory has fewer than 2 samples in the
        window, or none in the window's last second.
    """
    import control  # imported on use: `import rocket_env` does without it

    _check_options(flap_limit_deg, settling_fraction)
    t_all = traj.time_s
    in_window = (t_all >= window.start_s - _TIME_TOL_S) & (t_all < window.end_s - _TIME_TOL_S)
    if np.count_nonzero(in_window) < 2:
        raise ValueError(
            f"the trajectory does not cover the window {window.name!r} "
            f"[{window.start_s}, {window.end_s}) s: it has "
            f"{np.count_nonzero(in_window)} samples there, at least 2 are needed"
        )
    angle_all = getattr(traj, f"{window.channel}_deg")
    cmd_all = getattr(traj, f"{window.channel}_cmd_deg")
    flap_all = getattr(traj, f"{window.channel}_flap_deg")
    t = t_all[in_window]
    y = angle_all[in_window]
    cmd = cmd_all[in_window]
    flap = flap_all[in_window]

    tail = t >= window.end_s - _STEADY_STATE_TAIL_S - _TIME_TOL_S
    if not np.any(tail):
        raise ValueError(
            f"the trajectory does not cover the last {_STEADY_STATE_TAIL_S} s of the window "
            f"{window.name!r}: its last sample there is at {t[-1]} s, window ends at "
            f"{window.end_s} s"
        )

    target = float(cmd[-1])
    before = np.flatnonzero(t_all < window.start_s - _TIME_TOL_S)
    c0 = float(cmd_all[before[-1]]) if before.size else 0.0
    size = abs(target - c0)
    timepts = t - window.start_s
    length_s = window.end_s - window.start_s

    if size < _NO_MANEUVER_SIZE_DEG:
        overshoot = 0.0
        settling = _settling_time(timepts, np.abs(y - target) >= _NO_MANEUVER_BAND_DEG)
    else:
        normalised = math.copysign(1.0, target - c0) * (y - c0)
        rise_limits = (_RISE_TIME_LIMITS[0], min(_RISE_TIME_LIMITS[1], 1.0 - settling_fraction))
        if not np.any(normalised >= rise_limits[1] * size):
            overshoot = 0.0
            settling = math.nan
        else:
            info = control.step_info(
                normalised,
                timepts=timepts,
                final_output=size,
                SettlingTimeThreshold=settling_fraction,
                RiseTimeLimits=rise_limits,
            )
            overshoot = info["Overshoot"] * size / 100.0
            settling = info["SettlingTime"]

    settled = not math.isnan(settling)
    if settled:
        # step_info reports the time of the sample where settling begins; "settled from the
        # first sample" is 0 by definition, even if that sample sits a hair off start_s.
        settling = 0.0 if settling <= timepts[0] else min(max(settling, 0.0), length_s)

    error = cmd - y
    at_limit = np.abs(flap[:-1]) >= flap_limit_deg - _FLAP_LIMIT_TOL_DEG
    return WindowMetrics(
        target_deg=target,
        size_deg=size,
        overshoot_deg=float(overshoot),
        settled=settled,
        settling_time_s=float(settling),
        steady_state_error_deg=float(abs(np.mean(error[tail]))),
        iae_deg_s=float(trapezoid(np.abs(error), t)),
        time_at_flap_limit_s=float(np.sum(np.diff(t)[at_limit])),
        effort_rms_deg=float(np.sqrt(np.mean(flap**2))),
    )


def flight_metrics(
    traj: Trajectory,
    windows: Sequence[Window] = THESIS_WINDOWS,
    *,
    flap_limit_deg: float = 10.0,
    settling_fraction: float = 0.05,
) -> dict[str, WindowMetrics]:
    """Score every maneuver window of a flight.

    Parameters
    ----------
    traj : Trajectory
        The flight.
    windows : sequence of Window, optional
        The flight plan's windows, with distinct names. Default :data:`THESIS_WINDOWS`.
    flap_limit_deg : float, optional
        Flap deflection limit (deg), > 0. Default 10.
    settling_fraction : float, optional
        Settling band as a fraction of the maneuver's size, in (0, 1). Default 0.05.

    Returns
    -------
    dict of str to WindowMetrics
        :func:`window_metrics` of each window, keyed by window name, in window order.

    Raises
    ------
    ValueError
        If two windows share a name, or as :func:`window_metrics`.
    """
    names = [w.name for w in windows]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ValueError(f"window names must be distinct, got duplicates {duplicates}")
    return {
        w.name: window_metrics(
            traj, w, flap_limit_deg=flap_limit_deg, settling_fraction=settling_fraction
        )
        for w in windows
    }


# --- loss of control ------------------------------------------------------------------------


@dataclass(frozen=True)
class LossBounds:
    """The attitude errors past which a flight has left the model's validity: lost.

    A flight loses control at the first control sample after ignition where
    ``|command - angle|`` exceeds its channel's bound (``docs/flight-plans.md`` gives the
    reasons for the defaults).

    Parameters
    ----------
    roll_deg : float
        Roll bound (deg), in (0, 3600]; default 360. The roll equation has no term in the
        roll angle (the airframe is axisymmetric), so no small-angle limit applies: the bound
        says when the loop has run away, a whole turn off its command, twice the largest roll
        maneuver of a drawn plan.
    pitch_deg : float
        Pitch bound (deg), in (0, 90]; default 20. The short-period model is linear in the
        angle of attack and the pitch angle, about vertical flight: past about 20 deg its
        aerodynamics (constant ``Cz_alpha``, ``Cm_alpha``) and the vertical flight profile no
        longer describe the rocket.

    Raises
    ------
    ValueError
        If a bound is outside its range (the message names it).
    """

    roll_deg: float = ranged(360.0, "deg", 0.0, 3600.0, "roll error bound", low_open=True)
    pitch_deg: float = ranged(20.0, "deg", 0.0, 90.0, "pitch error bound", low_open=True)

    def __post_init__(self) -> None:
        try:
            validate_ranges(self)
        except ValueError as exc:
            raise ValueError(f"LossBounds.{exc}") from None


def lost_control_time(traj: Trajectory, bounds: LossBounds | None = None) -> float | None:
    """When a flight lost control: the time (s) of its first sample after the first where
    ``|command - angle|`` exceeds the bound of :class:`LossBounds` in roll or pitch, else None.

    The env checks the same inequality at every step, on its info's degrees
    (``tests/python_step.py`` writes the step out), so this gives the env's
    ``lost_control_time_s`` from its trajectory.

    Examples
    --------
    >>> t = np.arange(0.0, 1.05, 0.1)
    >>> pitch = 30.0 * t  # deg: diverging
    >>> zeros = np.zeros_like(t)
    >>> traj = Trajectory(t, zeros, pitch, zeros, zeros, zeros, zeros)
    >>> round(lost_control_time(traj), 1)
    0.7
    """
    b = LossBounds() if bounds is None else bounds
    out = (np.abs(traj.roll_cmd_deg - traj.roll_deg) > b.roll_deg) | (
        np.abs(traj.pitch_cmd_deg - traj.pitch_deg) > b.pitch_deg
    )
    out[:1] = False  # on the pad at ignition: not flown yet
    lost = np.flatnonzero(out)
    return float(traj.time_s[lost[0]]) if lost.size else None


def _scores(m: WindowMetrics | Mapping[str, Any]) -> tuple[float, float, float]:
    """Overshoot, settling time (``inf`` when not settled) and steady-state error of one
    window's metrics, a :class:`WindowMetrics` or its :meth:`~WindowMetrics.as_dict`."""
    d: Mapping[str, Any] = m.as_dict() if isinstance(m, WindowMetrics) else m
    settle = float(d["settling_time_s"]) if d["settled"] else math.inf
    return float(d["overshoot_deg"]), settle, float(d["steady_state_error_deg"])


def beats(
    a: Mapping[str, WindowMetrics | Mapping[str, Any]],
    b: Mapping[str, WindowMetrics | Mapping[str, Any]],
    tolerance: float = BEATS_TOLERANCE,
) -> bool:
    """Whether flight `a` beats flight `b`: the benchmark's rule (docs/metrics.md, "Beats").

    `a` beats `b` when `b` covers at least one window, `a` covers every window `b` covers,
    and in each of them `a` is no worse on overshoot, settling time ("not settled" is worse
    than any time) and steady-state error. A tie is no worse, so a flight beats itself.

    Parameters
    ----------
    a, b : mapping of str to WindowMetrics or mapping
        Metrics by window name, as :func:`flight_metrics` returns them or as their
        ``as_dict()`` (the form in ``metrics.json`` and the benchmark's records).
    tolerance : float, optional
        How much worse (deg; s for the settling time) a metric of `a` may be and still count
        as no worse. The default, :data:`BEATS_TOLERANCE` = 1e-4, absorbs the ~1e-6 that
        float32 actions move a replayed flight's metrics by, so a float32 replay of a
        flight beats the flight; it is far below the 0.01 that reports print.

    Returns
    -------
    bool

    Examples
    --------
    >>> m = {"settled": True, "settling_time_s": 1.5, "overshoot_deg": 2.0,
    ...      "steady_state_error_deg": 0.1}
    >>> beats({"roll": m}, {"roll": m}), beats({}, {"roll": m})
    (True, False)
    """
    return bool(b) and not worse_metrics(a, b, tolerance)


SCORED_METRICS = ("overshoot_deg", "settling_time_s", "steady_state_error_deg")
"""The window metrics that :func:`beats` compares, in :func:`worse_metrics`'s order."""


def worse_metrics(
    a: Mapping[str, WindowMetrics | Mapping[str, Any]],
    b: Mapping[str, WindowMetrics | Mapping[str, Any]],
    tolerance: float = BEATS_TOLERANCE,
) -> list[tuple[str, str]]:
    """Where flight `a` is worse than flight `b` by :func:`beats`'s rule: the ``(window,
    metric)`` pairs, in `b`'s window order, in which `a`'s overshoot, settling time ("not
    settled" worse than any time) or steady-state error is more than `tolerance` above
    `b`'s (the metric names of :data:`SCORED_METRICS`), and ``(window, "missed")`` for a
    window of `b` that `a` does not cover. `a` beats `b` when `b` has a window and this is
    empty.

    Examples
    --------
    >>> m = {"settled": True, "settling_time_s": 1.5, "overshoot_deg": 2.0,
    ...      "steady_state_error_deg": 0.1}
    >>> worse_metrics({"roll": {**m, "settled": False}}, {"roll": m, "pitch_up": m})
    [('roll', 'settling_time_s'), ('pitch_up', 'missed')]
    """
    out = []
    for w, theirs in b.items():
        if w not in a:
            out.append((w, "missed"))
            continue
        scores = zip(SCORED_METRICS, _scores(a[w]), _scores(theirs), strict=True)
        out += [(w, name) for name, x, y in scores if x > y + tolerance]
    return out
