r"""Discrete PID attitude control with dynamic-pressure gain scheduling (thesis §7.2).

The thesis closes with a recommendation (§7.2): "better control may be achievable with
differential and integral feedback. This PID control solution [...] may be necessary for
eliminating the steady-state error of the system's response." :class:`PIDPolicy` is that
controller for ``RocketAttitude-v0`` in ``action_mode="flap"``: one loop per channel (roll,
pitch), run at the env's 0.1 s control period, acting only on the observation.

The control law
---------------
At each control sample, per channel, with the error :math:`e` (deg, command − angle), the gyro
rate :math:`r` (deg/s) and the dynamic pressure :math:`\bar q` (lbf/ft²) decoded from the
observation (``rocket_env.flights.OBS_NAMES``, ``OBS_SCALES``):

.. math::

    \sigma &= \bar q_{ref} / \max(\bar q, \bar q_{min}) \\
    u &= \sigma\,(k_p e - k_d r + z), \qquad a = \operatorname{clip}(u / \delta_{max}, -1, 1) \\
    z &\leftarrow \operatorname{clip}(z + k_i e \,\Delta t, -z_{max}, z_{max})
        \quad\text{unless the integration is held (below)}

with :math:`\Delta t = 0.1` s, :math:`\delta_{max}` the flap limit (10°) and :math:`a` the flap
action (the env's servo settles at :math:`a\,\delta_{max}`). The output uses :math:`z` as it
was before the sample's update (forward Euler).

- **Derivative on the measured rate.** The D term is :math:`-k_d r` with the gyro's rate, not
  the derivative of the error, so a step in the command does not kick the flaps, and no
  derivative filter is needed.
- **Gain scheduling.** The flaps' authority is proportional to :math:`\bar q`: roll
  acceleration per radian of flap :math:`\bar q S d\,C_{l_\delta}/I_{xx}`, pitch
  :math:`\bar q S d\,C_{m_\delta}/I_{yy}`. Dividing the whole controller by
  :math:`\bar q/\bar q_{ref}` keeps the loop gain near its value at the reference pressure
  (exactly, for the roll channel, a double integrator whose gain is all in
  :math:`\bar q`). The gains are therefore stated at :math:`\bar q_{ref}` = 100 lbf/ft² (a
  round value inside the flight's 0–374 lbf/ft²). The integral term :math:`z` is scheduled
  with the rest: it stores a demand for *angular acceleration* (in flap degrees at
  :math:`\bar q_{ref}`), so that what it learnt while the pressure was low is not applied
  with a hundred times the authority at burnout. (Stored in actual flap degrees, the usual
  "bumpless" choice, the roll integral gathered on the rail and in the first second acts at
  full strength at burnout: the ramped roll then overshoots by 9.4° instead of 2.3°, and by
  84° without the integration band.)
- **The floor** :math:`\bar q_{min}` = 2 lbf/ft² caps the gains at 50 times their reference
  values. The pressure is zero on the pad and falls to zero again at apogee (15.08 s); below
  2 lbf/ft² (t < 0.23 s, on the rail, and t > 13.8 s) the flaps can give at most 12°/s² of roll
  and 2.5°/s² of pitch acceleration, and raising the gains further would only make the flaps
  bang between their stops for little effect. The floor was chosen by flying 0.5, 1, 2, 3, 5 and
  10 lbf/ft² with the final gains: from 0.5 to 2 no metric of any window moves by more than
  0.16°; from 5 on, the pitch loop is too weak in its last seconds (pitch-return overshoots by
  0.55° at 5 and by 2.0° at 10 and no longer settles).
- **Anti-windup, conditional integration.** The integration is held in a sample where
  the commanded flap is saturated (:math:`|u| \ge \delta_{max}`) and the error would drive it
  further into saturation (:math:`k_i e` has the sign of :math:`u`); it resumes as soon as the
  error changes sign or the command leaves the stop. It is also held while
  :math:`|e|` exceeds the *integration band* (Åström and Hägglund's conditional integration:
  integrate only near the set point), and :math:`|z|` is bounded by ``integral_limit_deg``.
  The band matters for the ramps: following a ramp, a derivative-on-measurement loop lags by
  :math:`(k_d/k_p)\,\dot r` (about 30° in roll, 7° in pitch), a tracking lag and not an
  offset, and integrating it turns into overshoot after the ramp's end (without the band the
  ramped roll overshoots by 12.6° and keeps a 10.4° steady-state error).
- :meth:`PIDPolicy.reset` zeroes the integrators; the policy has no other state.

How the default gains were found
--------------------------------
1. **Frozen-time loops.** At 16 flight times from rail exit to 13 s (0.35, 0.5, 0.75, 1, 1.5,
   2, 3, 3.2, 4, 5, 6, 7, 8, 10, 12, 13 s), :func:`rocket_env.linearize` gives the plant with
   its servo; each channel, with the flap command as input (``e_a = 40 δ_cmd``), was discretised
   by zero-order hold at 0.1 s (``control.c2d``) and closed with the scheduled PID above
   (the integrator included). The constraint: every frozen loop stable with a peak
   sensitivity :math:`M_s = \max_\omega |1/(1 + L(e^{j\omega T}))| \le 3` (gain margin
   ≥ 3.5 dB, phase margin ≥ 19°). The statically unstable pitch channel with the servo's lag
   cannot do much better: its smallest attainable :math:`M_s` is 1.6, with no proportional
   gain at all. For comparison, in the same frozen loops Table 7.2's schedule with the
   thesis's lead networks reaches :math:`M_s` = 43 in roll (at 3.2 s), and its pitch loop is
   unstable at every frozen time from 0.85 s to 10.7 s.
2. **Flights.** Within that constraint, Nelder–Mead (``scipy.optimize.minimize``, three
   starts, on the logarithms of :math:`k_p, k_i, k_d` and the band, floor 2 lbf/ft²)
   minimised a cost over real episodes of ``RocketAttitude-v0`` on the ramped plan
   (weight 1) and the stepped plan (weight 0.5): per window, with :math:`S` the maneuver
   size (deg) and times in seconds, :math:`3\,OS/S + T_s/5 + 10\max|e|/S + IAE/(5S)`
   (:math:`\max|e|` over the window's last second rather than the mean error, which a
   response crossing zero can make small by chance; a window that does not settle counts
   :math:`T_s` = 7 s), plus a penalty for more overshoot or steady-state error than
   thesis-7.2 on the ramped plan. Roll and pitch are
   decoupled, so each channel was tuned alone. The optimum was rounded to two digits.

Final gains (:class:`PIDGains` defaults), at :math:`\bar q_{ref}` = 100 lbf/ft²:

=======  ===========  ==========  ===========  ==========  ========  =====
channel  k_p (°/°)    k_i (1/s)   k_d (s)      band (°)    z_max     M_s
=======  ===========  ==========  ===========  ==========  ========  =====
roll     0.033        0.0047      0.034        5.4         10°       2.33
pitch    0.15         0.008       0.21         2.5         10°       2.97
=======  ===========  ==========  ===========  ==========  ========  =====

Results
-------
The metrics of docs/metrics.md, this PID (``action_mode="flap"``) against Table 7.2's schedule
(``ScheduledGainPolicy("thesis-7.2")``, ``action_mode="gain"``) on the same flights;
overshoot, steady-state error (mean over the window's last second) and IAE in degrees and
degree-seconds, settling time in seconds from the window's start ("—": never settles):

=======  ============  ==============  ==============  ===============  ==============
plan     window        overshoot       settling        ss error         IAE
                       PID / 7.2       PID / 7.2       PID / 7.2        PID / 7.2
=======  ============  ==============  ==============  ===============  ==============
ramped   roll          2.29 / 18.65    4.0 / —         0.75 / 14.32     84.5 / 81.0
ramped   pitch_up      0.04 / 4.91     3.4 / —         0.028 / 1.006    11.5 / 10.2
ramped   pitch_return  0.12 / 2.56     3.8 / —         0.062 / 2.279    12.7 / 9.7
stepped  roll          4.58 / 0.00     4.4 / —         3.72 / 54.51     131.4 / 347.0
stepped  pitch_up      0.46 / 15.71    1.8 / 4.9       0.123 / 0.559    11.6 / 25.6
stepped  pitch_return  0.13 / 0.00     2.3 / —         0.114 / 3.225    11.9 / 33.9
=======  ============  ==============  ==============  ===============  ==============

On the ramped plan the PID beats thesis-7.2 (docs/metrics.md) in every window: less overshoot,
settled where the schedule never settles, and a pitch steady-state error 36 and 37 times
smaller. Its IAE is larger there: the derivative-on-measurement loops lag the ramps (above).
On the stepped plan it beats the schedule on settling and steady-state error everywhere and
on overshoot in pitch-up, but not in roll and pitch-return, where the schedule never reaches
its target and so has no overshoot at all.

What the integral does. With :math:`k_i = 0` and everything else the same, the ramped
steady-state errors are 0.048° (pitch-up), 0.035° (pitch-return) and 0.70° (roll), against
0.028°, 0.062° and 0.75° with it: on these flights almost all of the improvement over the
thesis comes from the scheduled proportional and rate gains, whose loop gain stays up as the
pressure falls; the thesis's "steady-state error" is mostly the tracking lag of a low-gain
loop, not an offset. The integrator's job is a true offset (a misaligned flap,
say), which the nominal flights do not contain; the roll loop, a double integrator with a
huge flap authority, would need it most, but its 1 rad/s bandwidth allows only a slow
integrator. A command-rate feedforward (which the observation would allow) would remove the
ramp lag; it is not part of this controller, which takes no derivative of the command.

Examples
--------
>>> import gymnasium as gym
>>> import rocket_env  # registers RocketAttitude-v0
>>> from baselines import run_episode
>>> env = gym.make("RocketAttitude-v0", flight_plan="ramped")
>>> traj, metrics, infos = run_episode(env, PIDPolicy())
>>> round(metrics["pitch_up"].steady_state_error_deg, 3)
0.028
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from baselines.rollout import as_observations
from rocket_env.env import CONTROL_PERIOD_S
from rocket_env.fields import check_choice, ranged, replace_fields, validate_ranges
from rocket_env.flights import OBS_NAMES, OBS_SCALES
from rocket_env.params import RocketParams

__all__ = ["CHANNELS", "PIDGains", "PIDPolicy"]

CHANNELS = ("roll", "pitch")
"""The two loops, in the order of the action's entries."""

_ERROR_INDEX = [OBS_NAMES.index(f"{c}_error") for c in CHANNELS]
_RATE_INDEX = [OBS_NAMES.index(f"{c}_rate") for c in CHANNELS]
_QBAR_INDEX = OBS_NAMES.index("qbar")
# The observation is each physical value divided by its scale (OBS_SCALES, in radians for the
# angles); these take it back to degrees, degrees per second and lbf/ft^2.
_ERROR_SCALE_DEG = np.array([math.degrees(OBS_SCALES[f"{c}_error"]) for c in CHANNELS])
_RATE_SCALE_DEG_S = np.array([math.degrees(OBS_SCALES[f"{c}_rate"]) for c in CHANNELS])
_QBAR_SCALE_PSF = OBS_SCALES["qbar"]

_LOOP_FIELDS = (
    "kp",
    "ki",
    "kd",
    "qbar_ref_psf",
    "qbar_min_psf",
    "integral_limit_deg",
    "integral_band_deg",
)


@dataclass(frozen=True)
class PIDGains:
    """The gains of the roll and pitch PID loops of :class:`PIDPolicy`.

    Gains are stated at the channel's reference dynamic pressure ``qbar_ref_psf`` and are
    multiplied by ``qbar_ref_psf / max(qbar, qbar_min_psf)`` in flight (see the module
    docstring). Every field has its unit and allowed closed range in its metadata
    (``dataclasses.fields(PIDGains)[i].metadata``); the defaults are the tuned values.

    ============================  =======  =================================================
    field (``roll_``/``pitch_``)  unit     meaning
    ============================  =======  =================================================
    ``kp``                        deg/deg  flap per degree of error, at ``qbar_ref_psf``
    ``ki``                        1/s      flap per degree-second of integrated error
    ``kd``                        s        flap per degree/second of measured rate
    ``qbar_ref_psf``              lbf/ft²  dynamic pressure at which the gains apply
    ``qbar_min_psf``              lbf/ft²  floor of the pressure in the schedule
    ``integral_limit_deg``        deg      bound on the integral term (flap at the reference)
    ``integral_band_deg``         deg      integrate only while abs(error) <= band
    ============================  =======  =================================================

    Raises
    ------
    ValueError
        If a value is not a finite number in its allowed range; the message names the
        field, the value and the range.

    Examples
    --------
    >>> PIDGains().pitch_kp
    0.15
    >>> PIDGains(roll_kd=-1.0)
    Traceback (most recent call last):
    ...
    ValueError: roll_kd=-1.0 is outside the allowed range [0.0, 100.0] (s)
    """

    roll_kp: float = ranged(0.033, "deg/deg", 0.0, 100.0, "roll flap per degree of roll error")
    roll_ki: float = ranged(0.0047, "1/s", 0.0, 100.0, "roll flap per degree-second of error")
    roll_kd: float = ranged(0.034, "s", 0.0, 100.0, "roll flap per deg/s of roll rate")
    roll_qbar_ref_psf: float = ranged(100.0, "lbf/ft^2", 1.0, 1e4, "roll gains' reference qbar")
    roll_qbar_min_psf: float = ranged(2.0, "lbf/ft^2", 1e-3, 1e4, "roll schedule's qbar floor")
    roll_integral_limit_deg: float = ranged(10.0, "deg", 0.0, 1e3, "bound on roll integral term")
    roll_integral_band_deg: float = ranged(5.4, "deg", 0.0, 1e4, "roll integration band")
    pitch_kp: float = ranged(0.15, "deg/deg", 0.0, 100.0, "pitch flap per degree of pitch error")
    pitch_ki: float = ranged(0.008, "1/s", 0.0, 100.0, "pitch flap per degree-second of error")
    pitch_kd: float = ranged(0.21, "s", 0.0, 100.0, "pitch flap per deg/s of pitch rate")
    pitch_qbar_ref_psf: float = ranged(100.0, "lbf/ft^2", 1.0, 1e4, "pitch gains' reference qbar")
    pitch_qbar_min_psf: float = ranged(2.0, "lbf/ft^2", 1e-3, 1e4, "pitch schedule's qbar floor")
    pitch_integral_limit_deg: float = ranged(10.0, "deg", 0.0, 1e3, "bound on pitch integral term")
    pitch_integral_band_deg: float = ranged(2.5, "deg", 0.0, 1e4, "pitch integration band")

    def __post_init__(self) -> None:
        validate_ranges(self)

    def replace(self, **changes: Any) -> PIDGains:
        """A copy with some fields changed.

        Parameters
        ----------
        **changes
            New values by field name.

        Returns
        -------
        PIDGains

        Raises
        ------
        TypeError
            If a name is not a field; the message names it.
        ValueError
            As the constructor.
        """
        return replace_fields(self, **changes)

    def loop(self, channel: str) -> dict[str, float]:
        """One channel's fields without their ``roll_``/``pitch_`` prefix.

        Parameters
        ----------
        channel : {"roll", "pitch"}

        Returns
        -------
        dict of str to float
            ``kp``, ``ki``, ``kd``, ``qbar_ref_psf``, ``qbar_min_psf``,
            ``integral_limit_deg``, ``integral_band_deg``.

        Raises
        ------
        ValueError
            If `channel` is not one of :data:`CHANNELS`.
        """
        check_choice("channel", channel, CHANNELS)
        return {name: float(getattr(self, f"{channel}_{name}")) for name in _LOOP_FIELDS}

    def _pair(self, name: str) -> np.ndarray:
        """``(roll, pitch)`` values of one loop field, as a float64 array."""
        return np.array([getattr(self, f"{c}_{name}") for c in CHANNELS], dtype=np.float64)


class PIDPolicy:
    """Two gain-scheduled discrete PID loops for ``RocketAttitude-v0``, ``action_mode="flap"``.

    The control law, its anti-windup and its tuning are in the module docstring.

    Parameters
    ----------
    gains : PIDGains, optional
        The loops' gains; default ``PIDGains()``, the tuned values.
    params : rocket_env.RocketParams, optional
        The rocket the env flies; only its flap limit (``flap_limit_deg``) is used, to turn
        flap degrees into the action's units. Default ``RocketParams()``.

    Raises
    ------
    TypeError
        If `gains` is not a :class:`PIDGains` or `params` not a ``RocketParams``.

    Notes
    -----
    The policy is stateful: it keeps each loop's integral term, which :meth:`reset` zeroes
    (:func:`baselines.run_episode` calls it before each episode). It takes one observation
    ``(10,)`` or a batch ``(n, 10)`` (one per flight of a vector env, each with its own
    integrals, elementwise the same arithmetic); the first call after :meth:`reset` fixes
    which.

    Examples
    --------
    >>> policy = PIDPolicy()
    >>> obs = np.zeros(10, dtype=np.float32)
    >>> obs[1] = 0.1  # pitch error 1 deg
    >>> obs[9] = 100.0 / 350.0  # qbar 100 lbf/ft^2, the reference: kp applies as it is
    >>> policy(obs)  # pitch flap 0.15 deg, in units of the 10 deg limit
    array([0.   , 0.015], dtype=float32)
    >>> policy.integral_deg  # the integration step comes after the output
    array([0.    , 0.0008])
    """

    action_mode = "flap"
    """The env action mode the policy's actions are meant for."""

    def __init__(self, gains: PIDGains | None = None, params: RocketParams | None = None) -> None:
        gains = PIDGains() if gains is None else gains
        params = RocketParams() if params is None else params
        if not isinstance(gains, PIDGains):
            raise TypeError(f"gains must be a PIDGains, got {type(gains).__name__}")
        if not isinstance(params, RocketParams):
            raise TypeError(f"params must be a RocketParams, got {type(params).__name__}")
        self.gains: PIDGains = gains
        self.params: RocketParams = params
        self._kp = gains._pair("kp")
        self._ki = gains._pair("ki")
        self._kd = gains._pair("kd")
        self._qbar_ref = gains._pair("qbar_ref_psf")
        self._qbar_min = gains._pair("qbar_min_psf")
        self._z_max = gains._pair("integral_limit_deg")
        self._band = gains._pair("integral_band_deg")
        self._limit_deg = params.flap_limit_deg
        self._z: np.ndarray | None = None  # (n, 2) once the first call fixes n
        self._single = True  # the calls since reset() took one observation, not a batch

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.gains!r})"

    def reset(self) -> None:
        """Start a new episode: zero both integral terms."""
        self._z = None
        self._single = True

    @property
    def integral_deg(self) -> np.ndarray:
        """The integral terms ``z`` (roll, pitch), in flap degrees at the reference pressure
        (a copy; ``(n, 2)`` for a batch)."""
        if self._z is None:
            return np.zeros(2)
        return self._z[0].copy() if self._single else self._z.copy()

    def schedule(self, qbar_psf: float) -> np.ndarray:
        """The gain factors ``qbar_ref / max(qbar, qbar_min)`` (roll, pitch) at a pressure.

        Parameters
        ----------
        qbar_psf : float
            Dynamic pressure (lbf/ft²), finite.

        Returns
        -------
        numpy.ndarray
            Shape ``(2,)``, float64, each in ``(0, qbar_ref / qbar_min]``.

        Raises
        ------
        ValueError
            If `qbar_psf` is not finite.

        Examples
        --------
        >>> PIDPolicy().schedule(50.0)  # half the reference pressure: twice the gains
        array([2., 2.])
        >>> PIDPolicy().schedule(0.0)  # on the pad: the floor, 2 lbf/ft^2
        array([50., 50.])
        """
        q = float(qbar_psf)
        if not math.isfinite(q):
            raise ValueError(f"qbar_psf={qbar_psf!r} must be finite")
        factor: np.ndarray = self._qbar_ref / np.maximum(q, self._qbar_min)
        return factor

    def __call__(self, obs: npt.ArrayLike) -> np.ndarray:
        """The flap action for one observation, and one step of the integrators.

        Parameters
        ----------
        obs : array_like
            An observation of ``RocketAttitude-v0``, shape ``(10,)``, or a batch ``(n, 10)``.

        Returns
        -------
        numpy.ndarray
            float32, shape ``(2,)`` (or ``(n, 2)``), in ``[-1, 1]``: roll and pitch flap
            commands divided by the flap limit.

        Raises
        ------
        ValueError
            If `obs` has another shape, holds a value that is not finite, or its batch size
            differs from the calls since :meth:`reset`.
        """
        o, single = as_observations(obs)
        if self._z is None:
            self._z, self._single = np.zeros((len(o), 2)), single
        elif self._z.shape[0] != len(o) or self._single != single:
            raise ValueError(
                f"obs has shape {np.shape(obs)}, but the policy has flown a batch of "
                f"{self._z.shape[0]} since reset(); call reset() first"
            )
        error = o[:, _ERROR_INDEX] * _ERROR_SCALE_DEG
        rate = o[:, _RATE_INDEX] * _RATE_SCALE_DEG_S
        qbar = o[:, _QBAR_INDEX] * _QBAR_SCALE_PSF
        factor = self._qbar_ref / np.maximum(qbar[:, None], self._qbar_min)
        flap = factor * (self._kp * error - self._kd * rate + self._z)
        action = np.clip(flap / self._limit_deg, -1.0, 1.0)

        step = self._ki * error * CONTROL_PERIOD_S
        winding = (np.abs(flap) >= self._limit_deg) & (step * flap > 0.0)
        held = winding | (np.abs(error) > self._band)
        self._z = np.clip(np.where(held, self._z, self._z + step), -self._z_max, self._z_max)
        out = action.astype(np.float32)
        return out[0] if single else out
