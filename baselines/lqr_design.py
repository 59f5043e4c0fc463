r"""The design of the gain-scheduled LQR of :mod:`baselines.lqr`: its weights
(:class:`LQRWeights`, Bryson's rule), the frozen-time channels discretised with a zero-order
hold, the LQI gains with integral action, the trims and the Kalman gains, tabulated over the
flight (:class:`LQRSchedule`, :func:`design_lqr_schedule`). :mod:`baselines.lqr` gives the
equations and flies the schedule; :mod:`baselines.mpc` designs on the same channels.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import control
import numpy as np
import numpy.typing as npt

from rocket_env.env import CONTROL_PERIOD_S
from rocket_env.fields import ranged, validate_ranges
from rocket_env.linear import linearize
from rocket_env.params import RocketParams
from rocket_env.profile import FlightProfile

__all__ = [
    "PITCH_STATES",
    "ROLL_STATES",
    "ChannelSchedule",
    "LQRSchedule",
    "LQRWeights",
    "augmented",
    "cost_weights",
    "design_lqr_schedule",
]

# The two channels as slices of the plant state (rocket_env.plant.STATE_NAMES), and which
# of their states the observation measures (channel-local indices).
ROLL_STATES = (0, 1, 2, 3)  # delta_r, ddelta_r, phi, p
PITCH_STATES = (4, 5, 6, 7, 8)  # delta_p, ddelta_p, alpha, theta, q
_MEASURED = ((0, 2, 3), (0, 3, 4))  # (flap, angle, rate) of roll, of pitch
_ANGLE = (2, 3)  # the angle's channel-local index, roll and pitch
_BURNOUT_SIDE_S = 1e-6  # the design point just before burnout (jet damping still on)
_T = CONTROL_PERIOD_S


# Weights and noises are positive: the range excludes its lower end.
_positive = functools.partial(ranged, low_open=True)


@dataclass(frozen=True)
class LQRWeights:
    r"""Weights and settings of the LQR design, its reference governor and its Kalman filter.

    **LQR (Bryson's rule).** Each weighted quantity gets the inverse square of its largest
    acceptable value, :math:`Q_{ii} = 1/z_{i,\max}^2`, :math:`R = 1/u_{\max}^2`; the fields
    give those values in degrees and seconds (converted to radians for the design). A
    smaller value is a heavier weight. The servo rates are not weighted.

    **Reference governor** (see the module docstring): prefilter time constants, slew rates
    and error windows of the references the LQR tracks.

    **Kalman filter.** Process noise (standard deviation per 0.1 s control period, on the
    channel's states) and measurement noise (standard deviation of the flap, angle and rate
    measurements): its dual weights, saying how far the frozen-time model is trusted against
    the sensors.

    ==============================  =========  ========  =============================
    field                           default    unit      meaning
    ==============================  =========  ========  =============================
    ``roll_angle_deg``              2          deg       largest roll-angle error
    ``roll_rate_deg_s``             30         deg/s     largest roll rate
    ``roll_integral_deg_s``         3          deg s     largest roll-error integral
    ``pitch_angle_deg``             0.5        deg       largest pitch-angle error
    ``pitch_rate_deg_s``            5          deg/s     largest pitch rate
    ``alpha_deg``                   2          deg       largest angle of attack
    ``pitch_integral_deg_s``        0.25       deg s     largest pitch-error integral
    ``flap_deg``                    10         deg       largest flap deflection (both)
    ``command_deg``                 10         deg       largest flap command (``R``)
    ``min_qbar_psf``                1          lbf/ft²   dynamic-pressure floor of the LQR
    ``roll_prefilter_s``            0.4        s         roll reference time constant
    ``pitch_prefilter_s``           0.7        s         pitch reference time constant
    ``roll_slew_deg_s``             45         deg/s     roll reference slew rate
    ``pitch_slew_deg_s``            5          deg/s     pitch reference slew rate
    ``roll_window_deg``             8          deg       roll reference window
    ``pitch_window_deg``            2          deg       pitch reference window
    ``process_angle_deg``           0.01       deg       Kalman process noise, angles
    ``process_rate_deg_s``          0.2        deg/s     Kalman process noise, rates
    ``process_alpha_deg``           0.5        deg       Kalman process noise, alpha
    ``process_flap_deg``            0.05       deg       Kalman process noise, flaps
    ``process_servo_rate_deg_s``    2          deg/s     Kalman process noise, servo rates
    ``sensor_angle_deg``            0.01       deg       Kalman sensor noise, angles
    ``sensor_rate_deg_s``           0.05       deg/s     Kalman sensor noise, rates
    ``sensor_flap_deg``             0.01       deg       Kalman sensor noise, flaps
    ==============================  =========  ========  =============================

    Every value must be finite and positive (the prefilter time constants may be 0: no
    prefilter), and at most the bound the field's metadata gives.

    Raises
    ------
    ValueError
        If a value is not a number or outside its allowed range; the message names the
        field, the value and the range.

    Examples
    --------
    >>> LQRWeights(pitch_angle_deg=1.0).pitch_angle_deg
    1.0
    >>> LQRWeights(roll_angle_deg=0.0)
    Traceback (most recent call last):
    ...
    ValueError: roll_angle_deg=0.0 is outside the allowed range (0.0, 90.0] (deg)
    """

    # LQR, Bryson's rule: largest acceptable values.
    roll_angle_deg: float = _positive(2.0, "deg", 0.0, 90.0, "largest roll-angle error")
    roll_rate_deg_s: float = _positive(30.0, "deg/s", 0.0, 1000.0, "largest roll rate")
    roll_integral_deg_s: float = _positive(3.0, "deg s", 0.0, 1000.0, "largest roll-error integral")
    pitch_angle_deg: float = _positive(0.5, "deg", 0.0, 90.0, "largest pitch-angle error")
    pitch_rate_deg_s: float = _positive(5.0, "deg/s", 0.0, 1000.0, "largest pitch rate")
    alpha_deg: float = _positive(2.0, "deg", 0.0, 90.0, "largest angle of attack")
    pitch_integral_deg_s: float = _positive(
        0.25, "deg s", 0.0, 1000.0, "largest pitch-error integral"
    )
    flap_deg: float = _positive(10.0, "deg", 0.0, 1000.0, "largest flap deflection")
    command_deg: float = _positive(10.0, "deg", 0.0, 1000.0, "largest flap command (R)")
    min_qbar_psf: float = _positive(
        1.0, "lbf/ft^2", 0.0, 1000.0, "dynamic-pressure floor of the LQR"
    )
    # Reference governor.
    roll_prefilter_s: float = ranged(0.4, "s", 0.0, 10.0, "roll reference time constant")
    pitch_prefilter_s: float = ranged(0.7, "s", 0.0, 10.0, "pitch reference time constant")
    roll_slew_deg_s: float = _positive(45.0, "deg/s", 0.0, 1e4, "roll reference slew rate")
    pitch_slew_deg_s: float = _positive(5.0, "deg/s", 0.0, 1e4, "pitch reference slew rate")
    roll_window_deg: float = _positive(8.0, "deg", 0.0, 360.0, "roll reference window")
    pitch_window_deg: float = _positive(2.0, "deg", 0.0, 360.0, "pitch reference window")
    # Kalman filter: process noise per period and sensor noise, standard deviations.
    process_angle_deg: float = _positive(0.01, "deg", 0.0, 100.0, "process noise, angles")
    process_rate_deg_s: float = _positive(0.2, "deg/s", 0.0, 1000.0, "process noise, rates")
    process_alpha_deg: float = _positive(0.5, "deg", 0.0, 100.0, "process noise, alpha")
    process_flap_deg: float = _positive(0.05, "deg", 0.0, 100.0, "process noise, flaps")
    process_servo_rate_deg_s: float = _positive(
        2.0, "deg/s", 0.0, 1e4, "process noise, servo rates"
    )
    sensor_angle_deg: float = _positive(0.01, "deg", 0.0, 100.0, "sensor noise, angles")
    sensor_rate_deg_s: float = _positive(0.05, "deg/s", 0.0, 1000.0, "sensor noise, rates")
    sensor_flap_deg: float = _positive(0.01, "deg", 0.0, 100.0, "sensor noise, flaps")

    def __post_init__(self) -> None:
        validate_ranges(self)


@dataclass(frozen=True, eq=False)
class ChannelSchedule:
    """One channel's design tables on the schedule's grid (``n`` grid times).

    ``m`` is the channel's number of plant states (roll 4, pitch 5, in the order of
    :data:`ROLL_STATES`, :data:`PITCH_STATES`); units are the plant's (rad, rad/s) and the
    input is the flap command (rad).

    Attributes
    ----------
    phi : ndarray, shape (n, m, m)
        ZOH state matrix over one control period of the frozen plant at each grid time.
    gamma : ndarray, shape (n, m)
        ZOH input vector (flap command, rad) of the same.
    gain : ndarray, shape (n, m + 1)
        LQR gain ``[K_x, K_xi]`` (the last entry multiplies the error integral).
    trim : ndarray, shape (n, m + 1, 2)
        ``[[N_x, M_x], [N_u, M_u]]``: the equilibrium state and command per radian of angle
        held (column 0) and per rad/s of a ramp (column 1).
    observer : ndarray, shape (n, m, 3)
        Filtered Kalman gain ``M`` on the measurements ``(flap, angle, rate)``.
    cost_to_go : ndarray, shape (n, m + 1, m + 1)
        The LQR's cost-to-go matrix ``S`` (``control.dlqr``'s second result): the infinite-
        horizon cost of the augmented state is ``z' S z``. Model predictive control
        (:mod:`baselines.mpc`) uses it as its terminal cost.

    ``phi`` and ``gamma`` are the plant at the grid time; ``gain``, ``trim``, ``observer`` and
    ``cost_to_go`` are designed on the plant at :attr:`LQRSchedule.design_time_s`.
    """

    phi: np.ndarray
    gamma: np.ndarray
    gain: np.ndarray
    trim: np.ndarray
    observer: np.ndarray
    cost_to_go: np.ndarray

    @functools.cached_property
    def _flat(self) -> tuple[np.ndarray, tuple[tuple[int, ...], ...]]:
        """Every table flattened per grid time and placed side by side ``(n, total)``, with
        each table's shape past the grid axis, in field order."""
        tables = [getattr(self, k.name) for k in dataclasses.fields(self)]
        n = len(tables[0])
        flat = np.concatenate([np.reshape(v, (n, -1)) for v in tables], axis=1)
        return flat, tuple(tuple(v.shape[1:]) for v in tables)

    def at(self, times_s: np.ndarray, t: float | np.ndarray) -> ChannelSchedule:
        """The tables linearly interpolated at time `t` (s) on the grid `times_s`.

        Parameters
        ----------
        times_s : ndarray
            The schedule's grid (:attr:`LQRSchedule.times_s`).
        t : float or ndarray
            Flight time (s); outside the grid the nearest end is held. An array of times
            ``(n,)`` gives the tables at each (elementwise the same arithmetic).

        Returns
        -------
        ChannelSchedule
            The same tables at `t`: every attribute loses its first axis (for an array of
            times, that axis has the times' length).
        """
        if np.ndim(t):  # a batch of times: every attribute gains a leading batch axis
            ib = np.clip(np.searchsorted(times_s, t, side="right") - 1, 0, times_s.size - 2)
            fb = np.clip((t - times_s[ib]) / (times_s[ib + 1] - times_s[ib]), 0.0, 1.0)
            # All tables side by side, interpolated at once (the same arithmetic per entry):
            # one policy step interpolates every table, and a loop over them costs more.
            flat, shapes = self._flat
            fk = fb[:, None]
            mixed = (1.0 - fk) * flat[ib] + fk * flat[ib + 1]
            out, start = [], 0
            for shape in shapes:
                size = math.prod(shape)
                block = mixed[:, start : start + size].reshape(fb.shape + shape)
                out.append(np.ascontiguousarray(block))
                start += size
            return ChannelSchedule(*out)
        i = int(np.clip(np.searchsorted(times_s, t, side="right") - 1, 0, times_s.size - 2))
        f = float(np.clip((t - times_s[i]) / (times_s[i + 1] - times_s[i]), 0.0, 1.0))
        return ChannelSchedule(
            *(
                (1.0 - f) * getattr(self, k.name)[i] + f * getattr(self, k.name)[i + 1]
                for k in dataclasses.fields(self)
            )
        )


@dataclass(frozen=True, eq=False)
class LQRSchedule:
    """The gain-scheduled LQR and Kalman tables, built by :func:`design_lqr_schedule`.

    All arrays are read-only.

    Attributes
    ----------
    params : RocketParams
        The rocket the schedule was designed for.
    weights : LQRWeights
        The design weights.
    times_s : ndarray, shape (n,)
        Grid times (s), strictly increasing; the tables are interpolated linearly between
        them and held outside.
    design_time_s : ndarray, shape (n,)
        The time whose frozen plant the gains, trims and Kalman gains of each grid time were
        designed on: ``times_s`` itself, or the nearest time with the floor dynamic pressure
        where ``times_s`` has less.
    roll, pitch : ChannelSchedule
        Each channel's tables.
    rail_exit_time_s : float
        When the rocket leaves the rail (s); the policy commands nothing before.
    flap_limit_rad : float
        The flap limit (rad), which action 1 commands.
    """

    params: RocketParams
    weights: LQRWeights
    times_s: np.ndarray
    design_time_s: np.ndarray
    roll: ChannelSchedule
    pitch: ChannelSchedule
    rail_exit_time_s: float
    flap_limit_rad: float

    def gains(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The interpolated LQR gains at flight time `t` (s).

        Parameters
        ----------
        t : float
            Flight time (s).

        Returns
        -------
        roll, pitch : ndarray
            ``[K_x, K_xi]`` of each channel, shapes ``(5,)`` and ``(6,)``: rad of flap command
            per rad (rad/s, rad s) of state.

        Examples
        --------
        >>> roll, pitch = design_lqr_schedule().gains(6.0)
        >>> roll.shape, pitch.shape
        ((5,), (6,))
        """
        return self.roll.at(self.times_s, t).gain, self.pitch.at(self.times_s, t).gain


def _default_times(params: RocketParams, profile: FlightProfile) -> np.ndarray:
    """Rail exit, every 0.5 s after it up to the last before apogee, both sides of burnout."""
    rail = profile.rail_exit_time_s
    half = 0.5 * np.arange(math.floor(profile.apogee_time_s / 0.5) + 1)
    times = [rail, *half[half > rail + 1e-3]]
    burn = params.burn_time_s
    if rail + 1e-3 < burn - _BURNOUT_SIDE_S and burn < profile.apogee_time_s:
        times += [burn - _BURNOUT_SIDE_S, burn]
    out = np.unique(np.asarray(times, dtype=float))
    return out[np.concatenate([[True], np.diff(out) > 1e-9])]


def _floored(
    params: RocketParams, profile: FlightProfile, times: np.ndarray, floor_psf: float
) -> np.ndarray:
    """Each time moved to the nearest profile time whose dynamic pressure is at least
    ``floor_psf`` (the dynamic pressure rises, then falls, once)."""
    grid = profile.time_s
    ok = grid[profile.dynamic_pressure(grid, params) >= floor_psf]
    if ok.size == 0:
        raise ValueError(
            f"min_qbar_psf={floor_psf!r} is above the flight's largest dynamic pressure, "
            f"{float(np.max(profile.dynamic_pressure(grid, params))):.1f} lbf/ft^2"
        )
    out: np.ndarray = np.clip(times, ok[0], ok[-1])
    return out


def cost_weights(weights: LQRWeights) -> tuple[tuple[np.ndarray, np.ndarray], float]:
    """The LQR's stage cost from Bryson's rule: the diagonals of ``Q`` of the roll and pitch
    channels' augmented states (``(m + 1,)``, 1/rad², in :data:`ROLL_STATES` and
    :data:`PITCH_STATES` order, the error integral last) and ``R`` (1/rad²).

    Examples
    --------
    >>> (q_roll, q_pitch), r = cost_weights(LQRWeights())
    >>> q_roll.shape, q_pitch.shape, round(r, 1)
    ((5,), (6,), 32.8)
    """
    w = weights

    def inv_sq(*deg: float) -> np.ndarray:
        return 1.0 / np.radians(np.asarray(deg)) ** 2

    q = (  # servo rates unweighted: 1/inf^2 = 0
        inv_sq(w.flap_deg, np.inf, w.roll_angle_deg, w.roll_rate_deg_s, w.roll_integral_deg_s),
        inv_sq(
            w.flap_deg, np.inf, w.alpha_deg, w.pitch_angle_deg, w.pitch_rate_deg_s,
            w.pitch_integral_deg_s,
        ),
    )  # fmt: skip
    return q, float(inv_sq(w.command_deg)[0])


def _discrete_channels(params: RocketParams, t: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """``[(Phi_r, Gamma_r), (Phi_p, Gamma_p)]``: each channel's ZOH model at frozen time `t`,
    the flap command (rad) as input."""
    sys = linearize(t, params)
    c0 = params.servo_stiffness_per_s2
    sysd = control.sample_system(control.ss(sys.A, sys.B * c0, sys.C, sys.D), _T, "zoh")
    a, b = np.asarray(sysd.A), np.asarray(sysd.B)
    out = []
    for states, col in ((ROLL_STATES, 0), (PITCH_STATES, 1)):
        idx = np.asarray(states)
        out.append((a[np.ix_(idx, idx)], b[idx, col]))
    return out


def augmented(phi: np.ndarray, gamma: np.ndarray, angle: int) -> tuple[np.ndarray, np.ndarray]:
    """The channel model augmented with the angle-error integral, ``xi' = xi + T y``.

    Parameters
    ----------
    phi, gamma : ndarray
        A channel's ZOH model, shapes ``(m, m)`` and ``(m,)``.
    angle : int
        Index of the angle among the channel's states.

    Returns
    -------
    a, b : ndarray
        Shapes ``(m + 1, m + 1)`` and ``(m + 1, 1)``.
    """
    m = phi.shape[0]
    a = np.zeros((m + 1, m + 1))
    a[:m, :m] = phi
    a[m, angle] = _T
    a[m, m] = 1.0
    b = np.zeros((m + 1, 1))
    b[:m, 0] = gamma
    return a, b


def _lqi_gain(
    phi: np.ndarray, gamma: np.ndarray, angle: int, q: np.ndarray, r: float
) -> tuple[np.ndarray, np.ndarray]:
    """``control.dlqr`` gain and cost-to-go of the model augmented with the angle-error
    integral."""
    a, b = augmented(phi, gamma, angle)
    k, s, _ = control.dlqr(a, b, np.diag(q), np.array([[r]]))
    return np.asarray(k)[0], np.asarray(s)


def _trim(phi: np.ndarray, gamma: np.ndarray, angle: int) -> np.ndarray:
    """Reference trims ``[[N_x, M_x], [N_u, M_u]]``, shape ``(m + 1, 2)``.

    Held angle: ``(Phi - I) N_x + Gamma N_u = 0`` with ``N_x[angle] = 1``. Ramp at rate ``v``,
    ``x_k = N_x r_k + M_x v``, ``u_k = N_u r_k + M_u v``, advancing the angle by ``v T`` a
    period: ``(Phi - I) M_x + Gamma M_u = T N_x`` with ``M_x[angle] = 0``.
    """
    m = phi.shape[0]
    lhs = np.zeros((m + 1, m + 1))
    lhs[:m, :m] = phi - np.eye(m)
    lhs[:m, m] = gamma
    lhs[m, angle] = 1.0
    held = np.linalg.solve(lhs, np.eye(m + 1)[m])
    rhs = np.zeros(m + 1)
    rhs[:m] = _T * held[:m]
    ramp = np.linalg.solve(lhs, rhs)
    return np.stack([held, ramp], axis=-1)


def _observer_gain(
    phi: np.ndarray, measured: tuple[int, ...], qn: np.ndarray, rn: np.ndarray
) -> np.ndarray:
    """Filtered Kalman gain ``M = P C^T (C P C^T + Rn)^-1``, ``P`` from ``control.dlqe``
    (the predicted covariance; dlqe's own gain ``L = Phi M`` is the predictor form)."""
    m = phi.shape[0]
    c = np.eye(m)[list(measured)]
    _, p, _ = control.dlqe(phi, np.eye(m), c, np.diag(qn), np.diag(rn))
    p = np.asarray(p)
    gain: np.ndarray = np.linalg.solve(c @ p @ c.T + np.diag(rn), c @ p).T
    return gain


def design_lqr_schedule(
    params: RocketParams | None = None,
    weights: LQRWeights | None = None,
    times: npt.ArrayLike | None = None,
) -> LQRSchedule:
    """Design the gain-scheduled LQR and Kalman filter along the flight (python-control).

    At every grid time, each channel's frozen plant (:func:`rocket_env.linearize`) is
    discretised (``control.sample_system``, ZOH, 0.1 s, flap command as input),
    ``control.dlqr`` designs the LQR gain of the model augmented with the error integral, the
    equilibria give the reference trims and ``control.dlqe`` the Kalman gain, all three on
    the floored design time's plant; the module docstring gives the equations. Results are
    cached per ``(params, weights, times)``, so the tables are shared, and read-only.

    Parameters
    ----------
    params : RocketParams, optional
        The rocket; default the thesis rocket.
    weights : LQRWeights, optional
        Design weights; default ``LQRWeights()``.
    times : array_like of float, optional
        Grid times (s): at least two, finite, strictly increasing, inside ``[0, apogee]``.
        Default: rail exit, every 0.5 s after it up to the last one before apogee (15.0 s
        for the thesis rocket), and both sides of burnout.

    Returns
    -------
    LQRSchedule

    Raises
    ------
    TypeError
        If `params` or `weights` has the wrong type.
    ValueError
        If `times` is malformed, or the floor dynamic pressure exceeds the flight's largest.

    Examples
    --------
    >>> s = design_lqr_schedule()
    >>> s.times_s[:3].round(3).tolist(), float(s.times_s[-1])
    ([0.304, 0.5, 1.0], 15.0)
    """
    params = RocketParams() if params is None else params
    weights = LQRWeights() if weights is None else weights
    if not isinstance(params, RocketParams):
        raise TypeError(f"params must be a RocketParams, got {type(params).__name__}")
    if not isinstance(weights, LQRWeights):
        raise TypeError(f"weights must be an LQRWeights, got {type(weights).__name__}")
    key = None
    if times is not None:
        grid = np.asarray(times, dtype=float)
        if grid.ndim != 1:
            raise ValueError(f"times must be 1-D, got shape {grid.shape}")
        key = tuple(float(t) for t in grid)
    return _design(params, weights, key)


@functools.lru_cache(maxsize=16)
def _design(
    params: RocketParams, weights: LQRWeights, times: tuple[float, ...] | None
) -> LQRSchedule:
    profile = FlightProfile.from_params(params)
    if times is None:
        grid = _default_times(params, profile)
    else:
        grid = np.asarray(times, dtype=float)
        if grid.size < 2 or not np.all(np.isfinite(grid)):
            raise ValueError(f"times must hold at least two finite values, got {list(times)}")
        if np.any(np.diff(grid) <= 0.0):
            raise ValueError(f"times must be strictly increasing, got {list(times)}")
        if grid[0] < 0.0 or grid[-1] > profile.apogee_time_s:
            raise ValueError(
                f"times must lie in [0, {profile.apogee_time_s:.3f}] s (ignition to apogee), "
                f"got {grid[0]!r} to {grid[-1]!r}"
            )
    w = weights
    design_t = _floored(params, profile, grid, w.min_qbar_psf)

    def sq(*deg: float) -> np.ndarray:
        return np.radians(np.asarray(deg)) ** 2

    q, r_u = cost_weights(w)
    qn = (
        sq(w.process_flap_deg, w.process_servo_rate_deg_s, w.process_angle_deg,
           w.process_rate_deg_s),
        sq(w.process_flap_deg, w.process_servo_rate_deg_s, w.process_alpha_deg,
           w.process_angle_deg, w.process_rate_deg_s),
    )  # fmt: skip
    rn = sq(w.sensor_flap_deg, w.sensor_angle_deg, w.sensor_rate_deg_s)

    names = [f.name for f in dataclasses.fields(ChannelSchedule)]
    tables: list[dict[str, list[np.ndarray]]] = [{k: [] for k in names} for _ in range(2)]
    models_at: dict[float, list[tuple[np.ndarray, np.ndarray]]] = {}
    for t, td in zip(grid.tolist(), design_t.tolist(), strict=True):
        models = _discrete_channels(params, t)
        models_at.setdefault(t, models)
        if td not in models_at:
            models_at[td] = _discrete_channels(params, td)
        for ch in range(2):
            tab = tables[ch]
            tab["phi"].append(models[ch][0])  # prediction: the plant at t itself
            tab["gamma"].append(models[ch][1])
            phi, gamma = models_at[td][ch]  # design: at the floored time
            gain, cost_to_go = _lqi_gain(phi, gamma, _ANGLE[ch], q[ch], r_u)
            tab["gain"].append(gain)
            tab["cost_to_go"].append(cost_to_go)
            tab["trim"].append(_trim(phi, gamma, _ANGLE[ch]))
            tab["observer"].append(_observer_gain(phi, _MEASURED[ch], qn[ch], rn))

    def frozen(a: np.ndarray) -> np.ndarray:
        a.setflags(write=False)
        return a

    roll, pitch = (
        ChannelSchedule(**{k: frozen(np.stack(v)) for k, v in tab.items()}) for tab in tables
    )
    return LQRSchedule(
        params=params,
        weights=weights,
        times_s=frozen(grid.copy()),
        design_time_s=frozen(design_t),
        roll=roll,
        pitch=pitch,
        rail_exit_time_s=float(profile.rail_exit_time_s),
        flap_limit_rad=params.flap_limit_rad,
    )
