r"""Gain-scheduled discrete LQR with integral action and a Kalman filter, flap mode.

The controller flies ``RocketAttitude-v0`` in ``action_mode="flap"``: every 0.1 s it chooses
the roll and pitch flap commands, which the env holds for the control period while the servos
drive the flaps toward them. Everything is designed with python-control on the frozen-time
plant :func:`rocket_env.linearize` (servos included), channel by channel: in the linear model
the roll states ``(delta_r, ddelta_r, phi, p)`` and the pitch states
``(delta_p, ddelta_p, alpha, theta, q)`` do not couple.

**Plant seen by the design.** At a design time :math:`t` the frozen plant
:math:`\dot x = A(t) x + B e_a` gets the flap *command* as its input (:math:`e_a = c_0
\delta_{cmd}`, ``c0 = params.servo_stiffness_per_s2``; the servo's DC gain is :math:`1/c_0`)
and is discretised with a zero-order hold over the control period,
``control.sample_system(sys, 0.1, "zoh")``, which is how the env applies a command:

.. math::

    x_{k+1} = \Phi(t)\,x_k + \Gamma(t)\,u_k, \qquad u_k = \delta_{cmd,k}\ \text{(rad)}.

**Integral action.** Each channel's state is augmented with the integral of its angle's
tracking error, :math:`\xi_{k+1} = \xi_k + T\,(y_k - r_k)` (:math:`y` = ``phi`` or ``theta``,
:math:`r` the reference, :math:`T = 0.1` s), and ``control.dlqr`` designs
:math:`K = [K_x\ K_\xi]` for

.. math::

    \begin{bmatrix} x \\ \xi \end{bmatrix}_{k+1} =
    \begin{bmatrix} \Phi & 0 \\ T C & 1 \end{bmatrix}
    \begin{bmatrix} x \\ \xi \end{bmatrix}_k + \begin{bmatrix} \Gamma \\ 0 \end{bmatrix} u_k,
    \qquad J = \sum_k z_k^\top Q z_k + R\,u_k^2 .

**Weights (Bryson's rule).** :math:`Q = \operatorname{diag}(1/z_{i,\max}^2)`,
:math:`R = 1/u_{\max}^2`, with the largest acceptable values of :class:`LQRWeights`, in
degrees converted to radians (the servo rate is not weighted). Defaults: roll angle 2°, roll
rate 30°/s, roll-error integral 3°·s; pitch angle 0.5°, pitch rate 5°/s, angle of attack 2°,
pitch-error integral 0.25°·s; flap deflection and flap command 10° (the limit) in both
channels.

**Schedule.** The design is repeated at a grid of flight times, by default rail exit, every
0.5 s after it up to 15 s, and both sides of burnout (where jet damping stops and the plant
jumps), and the tables are interpolated linearly in time; control period
:math:`[t_k, t_k + T]` uses them at its midpoint :math:`t_k + T/2`. Controllability vanishes
with the dynamic pressure near apogee (the flap's moment goes with it), where LQR gains would
grow without bound: a grid time whose dynamic pressure is below ``LQRWeights.min_qbar_psf``
(1 lbf/ft², reached at 14.2 s) has its gains (LQR, trims, Kalman) designed on the frozen plant
at the nearest time with exactly the floor, so the last good gains are held and stay bounded;
the loop then weakens with the rocket's authority. (The same floor covers a rail so short that
the rocket leaves it with almost no airspeed.) The estimator's prediction models are always
the plant at the grid time itself.

**Reference governor.** The thesis had to ramp its commands (§6.3, §6.4): a 90° roll step
drives any linear design deep into the flap limit, where the roll channel (a double integrator
with an integrator added) is only conditionally stable. The command :math:`c_k` is therefore
not tracked directly but through a reference :math:`r_k` that

1. follows it through a first-order prefilter, time constant :math:`\tau` (roll 0.4 s, pitch
   0.7 s), so that the reference's rate is continuous when a ramp or step ends;
2. moves at most at a slew rate :math:`S` (roll 45°/s, pitch 5°/s: Table 7.1's ramps are
   30°/s and 5°/s; faster pitch references lose the rocket near apogee, where the flaps have
   little authority left);
3. stays within a window :math:`W` of the measured angle (roll 8°, pitch 2°), so the
   LQR's errors stay in the range its weights were chosen for (an *error governor*).

:math:`r_k = \operatorname{clip}\big(r_{k-1} + \operatorname{clip}((c_k - r_{k-1})
(1 - e^{-T/\tau}), \pm S T), y_k \pm W\big)`, with the rate
:math:`\dot r_k = (r_k - r_{k-1})/T` (clipped to :math:`\pm S`).

**Reference trim and law.** The frozen model's equilibria give the state and command that
hold the angle at :math:`r` and that ramp it at rate :math:`\dot r`:
:math:`\begin{bmatrix}\Phi - I & \Gamma\\ C & 0\end{bmatrix}
\begin{bmatrix}N_x & M_x\\ N_u & M_u\end{bmatrix} =
\begin{bmatrix}0 & T N_x\\ 1 & 0\end{bmatrix}` (roll: :math:`\phi = r`, :math:`p = \dot r`;
pitch adds the trim angle of attack and flap that hold the attitude against gravity's turn
of the flight path). The law is

.. math::

    x^\mathrm{ref}_k = N_x r_k + M_x \dot r_k, \qquad
    u_k = \operatorname{sat}\!\big(N_u r_k + M_u \dot r_k
          - K_x(\hat x_k - x^\mathrm{ref}_k) - K_\xi\,\xi_k\big),

saturated at the flap limit (action ±1), with :math:`\hat x_k` the Kalman estimate below.

**Estimator.** The observation carries the angles (command − error), the gyro rates and the
flap positions, but neither the angle of attack nor the servo rates. A discrete Kalman filter
per channel, designed with ``control.dlqe`` on the same frozen models, supplies them. It is
predicted with the period's model and the policy's own applied command and corrected in the
filtered ("current estimate") form :math:`\hat x_{k|k} = \hat x_{k|k-1} + M(y_k -
C\hat x_{k|k-1})`, :math:`M = P C^\top (C P C^\top + R_n)^{-1}`, with the measurements
:math:`y_k = (\delta, \text{angle}, \text{rate})`, so the command at :math:`t_k` uses the
measurement at :math:`t_k`. Its noise levels are fields of :class:`LQRWeights` too: the
sensors (float32 observations) are trusted far more than the frozen-time model.

**Anti-windup, rail, apogee.** The integrator stops (conditional integration) whenever the
command is saturated and the error would drive it further into saturation. Until the rocket
leaves the launch rail (``FlightProfile.rail_exit_time_s``) its attitude is held: the policy
commands zero flaps and keeps its integrators, reference and estimate at zero. Actions are
always finite and inside ``[-1, 1]``.

**Where each part lives.** The design above (weights, channels, gains, Kalman gains, their
tables over the flight) is :mod:`baselines.lqr_design`. This module flies it:
:class:`TrackingPolicy` holds what the LQR and the MPC (:mod:`baselines.mpc`) share (the
estimator, the governor, anti-windup, the rail), and :class:`LQRPolicy` is the LQR's law.

Examples
--------
>>> import gymnasium as gym
>>> import rocket_env  # registers RocketAttitude-v0
>>> from baselines import run_episode
>>> env = gym.make("RocketAttitude-v0", action_mode="flap", flight_plan="ramped")
>>> traj, metrics, infos = run_episode(env, LQRPolicy())
>>> metrics["pitch_up"].steady_state_error_deg < 0.2
True
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from baselines.lqr_design import (
    _MEASURED,
    _T,
    PITCH_STATES,
    ROLL_STATES,
    ChannelSchedule,
    LQRSchedule,
    LQRWeights,
    design_lqr_schedule,
)
from baselines.rollout import as_observations
from baselines.schedules import ScheduledGainPolicy
from rocket_env.flights import OBS_NAMES, OBS_SCALES
from rocket_env.params import RocketParams

__all__ = ["LQRPolicy", "TrackingPolicy"]

_OBS = {name: i for i, name in enumerate(OBS_NAMES)}


class TrackingPolicy:
    """What every model-based flap controller on the LQR's schedule shares: the observation
    read, the Kalman estimate, the reference governor, anti-windup and the rail.

    A subclass supplies the control law, :meth:`_law`, which maps the estimate, the error
    integrals and the governed references to the flap commands; :class:`LQRPolicy` is the
    LQR's law, :class:`baselines.mpc.MPCPolicy` the model predictive one. The policy is a
    pure function of the observation history: it keeps its own Kalman estimates, error
    integrals, governed references and last applied commands, and :meth:`reset` clears them.
    It reads the flight time from the observation (snapped onto the 0.1 s grid, as
    :meth:`ScheduledGainPolicy.flight_time` does), never the env's internal state.

    Parameters
    ----------
    params : RocketParams, optional
        The rocket the policy is designed for; default the thesis rocket. It should be the
        env's.
    weights : LQRWeights, optional
        Design weights; default ``LQRWeights()``.

    Attributes
    ----------
    schedule : LQRSchedule
        The design (cached per `params` and `weights`).

    Notes
    -----
    One call, with observation :math:`o_k` at flight time :math:`t_k`:

    1. Before rail exit: clear the state and return zero flaps.
    2. Otherwise predict the estimates with the previous period's model and the previous
       applied commands (the first call after a reset, or off the rail, starts them from
       the measurements, with zero angle of attack and servo rates, and the references at
       the measured angles), and correct them with the measurements.
    3. Advance the governed references; interpolate the tables at the period's midpoint
       :math:`t_k + T/2`; compute the commands (:meth:`_law`); integrate the tracking
       errors unless a command is saturated and its error would push it further
       (anti-windup).
    """

    action_mode = "flap"
    """The env action mode the policy's actions are meant for."""

    def __init__(
        self, params: RocketParams | None = None, weights: LQRWeights | None = None
    ) -> None:
        self.schedule: LQRSchedule = design_lqr_schedule(params, weights)
        w = self.schedule.weights
        # Prefilter step: the fraction of the remaining gap a first-order lag closes in T.
        self._blend = np.array(
            [-math.expm1(-_T / tau) if tau > 0.0 else 1.0
             for tau in (w.roll_prefilter_s, w.pitch_prefilter_s)]
        )  # fmt: skip
        self._slew = np.radians([w.roll_slew_deg_s, w.pitch_slew_deg_s])
        self._window = np.radians([w.roll_window_deg, w.pitch_window_deg])
        self.reset()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(weights={self.schedule.weights!r})"

    def reset(self) -> None:
        """Forget the episode: estimates, integrals, references and commands go to zero."""
        self._n: int | None = None  # the batch size, fixed by the first call
        self._single = True

    def _start(self, n: int, single: bool) -> None:
        """Zero the memory of a batch of ``n`` flights (1 for one observation)."""
        self._n, self._single = n, single
        self._x = [np.zeros((n, len(ROLL_STATES))), np.zeros((n, len(PITCH_STATES)))]
        self._integral = np.zeros((n, 2))  # rad s: integrals of (angle - reference)
        self._ref = np.zeros((n, 2))  # rad: the governed references
        self._u = np.zeros((n, 2))  # rad: the flap commands applied over the last period
        # The tables of the last period flown (its model predicts the next estimate);
        # `_fresh` marks the flights without a last period (after a reset, or on the rail).
        self._model: tuple[ChannelSchedule, ChannelSchedule] | None = None
        self._fresh = np.ones(n, dtype=bool)

    def _one(self, value: np.ndarray) -> np.ndarray:
        return value[0].copy() if self._single else value.copy()

    @property
    def state_estimate(self) -> np.ndarray:
        """The current estimate of the nine plant states, in ``rocket_env.plant.STATE_NAMES``
        order (rad, rad/s), as a copy (``(n, 9)`` for a batch)."""
        if self._n is None:
            return np.zeros(len(ROLL_STATES) + len(PITCH_STATES))
        return self._one(np.concatenate(self._x, axis=1))

    @property
    def error_integrals(self) -> np.ndarray:
        """The integrals of (angle − reference) of roll and pitch (rad s), as a copy."""
        return np.zeros(2) if self._n is None else self._one(self._integral)

    @property
    def references(self) -> np.ndarray:
        """The governed roll and pitch references the LQR tracks (rad), as a copy."""
        return np.zeros(2) if self._n is None else self._one(self._ref)

    def _law(
        self,
        t: np.ndarray,
        model: tuple[ChannelSchedule, ChannelSchedule],
        ref: np.ndarray,
        ref_rate: np.ndarray,
        cmd: np.ndarray,
        angle: np.ndarray,
        flying: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The flap commands of a batch: ``(u, saturated)``, both ``(n, 2)``.

        Parameters are the flight times ``(n,)`` (s), the tables at the period's midpoint,
        the governed references and their rates ``(n, 2)`` (rad, rad/s), the commands and
        the measured angles ``(n, 2)`` (rad) and the flights off the rail ``(n,)``; the
        estimates and integrals are ``self._x`` and ``self._integral``. ``u`` (rad) must lie
        within the flap limit; ``saturated`` marks the commands held at a limit (their
        integrals may only unwind).
        """
        raise NotImplementedError

    def __call__(self, obs: npt.ArrayLike) -> np.ndarray:
        """The flap action for one observation, or for a batch (one per flight).

        Parameters
        ----------
        obs : array_like
            Observation of ``RocketAttitude-v0``, shape ``(10,)``, or a batch ``(n, 10)``:
            each row is its own flight with its own estimates (elementwise the arithmetic of
            one observation, up to the summation order of the matrix products).

        Returns
        -------
        numpy.ndarray
            float32, shape ``(2,)`` (or ``(n, 2)``), in ``[-1, 1]``: roll and pitch flap
            commands as fractions of the flap limit.

        Raises
        ------
        ValueError
            If `obs` has another shape, holds a non-finite value, or its batch size differs
            from the calls since :meth:`reset`.
        """
        o, single = as_observations(obs)
        n = len(o)
        if self._n is None:
            self._start(n, single)
        elif self._n != n or self._single != single:
            raise ValueError(
                f"obs has shape {np.shape(obs)}, but the policy has flown a batch of "
                f"{self._n} since reset(); call reset() first"
            )
        s = self.schedule
        t = ScheduledGainPolicy.flight_time(o)
        rail = t < s.rail_exit_time_s  # on the rail: no command, the memory is cleared

        lim = s.flap_limit_rad
        sc = OBS_SCALES

        def pair(name_r: str, name_p: str, scale_r: float, scale_p: float) -> np.ndarray:
            return np.stack([o[:, _OBS[name_r]] * scale_r, o[:, _OBS[name_p]] * scale_p], axis=1)

        cmd = pair("roll_cmd", "pitch_cmd", sc["roll_error"], sc["pitch_error"])
        err = pair("roll_error", "pitch_error", sc["roll_error"], sc["pitch_error"])
        angle = cmd - err
        rate = pair("roll_rate", "pitch_rate", sc["roll_rate"], sc["pitch_rate"])
        flap = np.stack([o[:, _OBS["roll_flap"]], o[:, _OBS["pitch_flap"]]], axis=1) * lim
        y = [np.stack([flap[:, j], angle[:, j], rate[:, j]], axis=1) for j in range(2)]
        half = t + 0.5 * _T
        model = (s.roll.at(s.times_s, half), s.pitch.at(s.times_s, half))

        # Estimate: predict with the last period's model and command, correct with y; a
        # fresh flight starts from the measurements, its references at the measured angles.
        fresh = self._fresh
        for j in range(2):
            x = self._x[j]
            if self._model is not None:
                last = self._model[j]
                x = np.where(
                    fresh[:, None], x, _matvec(last.phi, x) + last.gamma * self._u[:, j : j + 1]
                )
            x[np.ix_(fresh, np.array(_MEASURED[j]))] = y[j][fresh]
            self._x[j] = x + _matvec(model[j].observer, y[j] - x[:, list(_MEASURED[j])])
        self._ref[fresh] = angle[fresh]

        # Reference governor: prefilter, slew limit, window about the measured angle.
        ref = self._ref + np.clip(
            (cmd - self._ref) * self._blend, -self._slew * _T, self._slew * _T
        )
        ref = np.clip(ref, angle - self._window, angle + self._window)
        ref_rate = np.clip((ref - self._ref) / _T, -self._slew, self._slew)
        self._ref = ref

        u, saturated = self._law(t, model, ref, ref_rate, cmd, angle, ~rail)
        for j in range(2):
            k_xi = model[j].gain[:, self._x[j].shape[1]]
            step = _T * (angle[:, j] - ref[:, j])
            # Conditional integration: a saturated command stops the integral from pushing
            # it further; integrating back out of saturation is allowed.
            free = ~saturated[:, j] | (np.sign(k_xi * step) == np.sign(u[:, j]))
            self._integral[:, j] += np.where(free, step, 0.0)
        action = np.clip((u / lim).astype(np.float32), -1.0, 1.0)
        action[rail] = 0.0
        self._u = action.astype(np.float64) * lim  # exactly what the env will apply
        if rail.any():
            for x in self._x:
                x[rail] = 0.0
            self._integral[rail] = 0.0
            self._ref[rail] = 0.0
        self._model = model
        self._fresh = rail.copy()
        return action[0] if single else action

    def applied(self, action: npt.ArrayLike) -> None:
        """Tell the policy the action the env applies after its last call, when it is not
        the policy's own (a residual added to it, :mod:`agents.es_policies`): the estimator
        predicts the next state with this command. `action` has the last call's shape, in
        ``[-1, 1]`` (float32, as the env takes it).

        Raises
        ------
        ValueError
            If the policy has not been called since :meth:`reset`, or `action` has another
            shape or is not finite.
        """
        if self._n is None:
            raise ValueError("applied() needs a call since reset(): there is no last action")
        a = np.asarray(action, dtype=np.float32).reshape(-1, 2)
        if len(a) != self._n or not np.all(np.isfinite(a)):
            raise ValueError(
                f"applied() needs {self._n} finite action pairs, got shape {np.shape(action)}"
            )
        self._u = np.clip(a, -1.0, 1.0).astype(np.float64) * self.schedule.flap_limit_rad

    def lqr_commands(
        self,
        model: tuple[ChannelSchedule, ChannelSchedule],
        ref: np.ndarray,
        ref_rate: np.ndarray,
    ) -> np.ndarray:
        """The LQR's unsaturated commands ``(n, 2)`` (rad) from the current estimates and
        integrals, the tables `model` and the references `ref` and rates `ref_rate`
        ``(n, 2)``: :math:`N_u r + M_u \\dot r - K_x(\\hat x - x^\\mathrm{ref}) - K_\\xi \\xi`."""
        u = np.empty((len(ref), 2))
        for j in range(2):
            ch, x = model[j], self._x[j]
            m = x.shape[1]
            target = (
                ch.trim[:, :, 0] * ref[:, j : j + 1] + ch.trim[:, :, 1] * ref_rate[:, j : j + 1]
            )
            k_x, k_xi = ch.gain[:, :m], ch.gain[:, m]
            u[:, j] = target[:, m] - _dot(k_x, x - target[:, :m]) - k_xi * self._integral[:, j]
        return u


class LQRPolicy(TrackingPolicy):
    """The gain-scheduled LQR as a policy for ``RocketAttitude-v0`` in ``action_mode="flap"``.

    The LQR's law saturated at the flap limit, on the estimator, governor and anti-windup of
    :class:`TrackingPolicy` (see there for the parameters, attributes and one call's steps).

    Examples
    --------
    >>> policy = LQRPolicy()
    >>> policy(np.zeros(10, dtype=np.float32))  # on the rail at t = 0
    array([0., 0.], dtype=float32)
    """

    def _law(
        self,
        t: np.ndarray,
        model: tuple[ChannelSchedule, ChannelSchedule],
        ref: np.ndarray,
        ref_rate: np.ndarray,
        cmd: np.ndarray,
        angle: np.ndarray,
        flying: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        lim = self.schedule.flap_limit_rad
        u_lin = self.lqr_commands(model, ref, ref_rate)
        u = np.minimum(np.maximum(u_lin, -lim), lim)
        return u, u != u_lin


def _matvec(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``a[i] @ x[i]`` for a batch: ``(n, p, q)`` times ``(n, q)``."""
    return np.einsum("npq,nq->np", a, x)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products of two ``(n, m)`` arrays."""
    return np.einsum("nm,nm->n", a, b)
