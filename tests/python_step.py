"""The env's step in Python: the oracle of the compiled step (``rocket_env._kernel``).

The package flies every flight by the compiled step. This module holds the same step written
out in NumPy from the env's definitions (``rocket_env.env``: the observation, the reward of
``docs/model.md``, the info, the loss bounds; ``rocket_env.disturbances``: fin mixing, the
deadband, the faults, the gyros), so the tests can fly both on the same flight and compare
them bit for bit (``tests/test_kernel.py``, ``tests/test_disturbed_step.py``,
``tests/test_loss.py``). A period of the plant is ``periods.advance`` (the compiled
integrator, itself checked against ``plant.rk4_step`` piece by piece and against the
fine-step reference of ``tests/reference.py``), a randomized rocket's direct period
(:func:`plant_period`) or ``tests/rate_limit.py``'s;
with ``lead_realization="continuous"`` the period of the plant and the lead networks
together is written out here in plain floats (:func:`lead_period`), the compiled step's
arithmetic operation for operation, so that the two agree bit for bit.

``python_env(env)`` makes ``env.step`` this step; reset stays the env's own.
:func:`flight_rows` and :func:`interp_slopes` are the rows of a flight's tables and its
profile's slopes in NumPy, the oracles of the compiled ``rocket_env.flights.flight_rows`` and
``interp_slopes``.
"""

from __future__ import annotations

import dataclasses
import math
import types
import warnings
from typing import Any

import numpy as np
import rate_limit

import rocket_env._kernel as _kernel
from rocket_env import periods, plant
from rocket_env.disturbances import direct_fault, rate_limit_rad
from rocket_env.env import (
    _INTEGRAL_SCALE,
    FAR_ACTION,
    MAX_GAIN,
    NO_EPISODE,
    REWARD_ERROR_CAP,
    SETTLING_BAND,
    RewardWeights,
    RocketAttitudeEnv,
    check_actions,
    loss_info,
)
from rocket_env.flights import OBS_NAMES, OBS_SCALES
from rocket_env.metrics import LossBounds


def gain_drive(action: np.ndarray, lead_output: np.ndarray) -> np.ndarray:
    """The servo drive of ``action_mode="gain"``: ``e_a = K Lead(z)(cmd - angle)`` with
    ``K = 10 (a + 1)``."""
    drive: np.ndarray = (MAX_GAIN / 2.0) * (action + 1.0) * lead_output
    return drive


def tracking_error(x: np.ndarray, cmd: np.ndarray) -> np.ndarray:
    """Command minus angle, roll and pitch (rad)."""
    return cmd - x[..., (plant.ROLL, plant.PITCH)]


def integral_increment(error: np.ndarray) -> np.ndarray:
    """One control period's share of the ``error_integral`` observations, ``T e / S``."""
    increment: np.ndarray = error * _INTEGRAL_SCALE
    return increment


def step_reward(
    roll_error: float,
    pitch_error: float,
    roll_flap: float,
    pitch_flap: float,
    scale: tuple[float, float],
    weights: RewardWeights,
) -> float:
    """The reward (docs/model.md) from a step's end: the tracking errors (rad), the flaps as
    fractions of the limit, ``scale = (1 / S_roll, 1 / S_pitch)``."""
    roll_rel = abs(roll_error) * scale[0]
    pitch_rel = abs(pitch_error) * scale[1]
    roll = min(roll_rel, REWARD_ERROR_CAP)
    pitch = min(pitch_rel, REWARD_ERROR_CAP)
    effort = 0.5 * (roll_flap * roll_flap + pitch_flap * pitch_flap)
    reward = -(weights.roll * roll + weights.pitch * pitch) - weights.effort * effort
    if weights.band:  # 1 per channel inside the settling band (a bool times 1.0)
        inside = (roll_rel < SETTLING_BAND) * 1.0 + (pitch_rel < SETTLING_BAND) * 1.0
        reward = reward + weights.band * 0.5 * inside
    return reward


def out_of_bounds(info: dict[str, Any], bounds: LossBounds) -> bool:
    """Whether ``|command - angle|`` (deg) is past the roll or the pitch bound."""
    roll = abs(info["roll_cmd_deg"] - info["roll_deg"]) > bounds.roll_deg
    return roll or abs(info["pitch_cmd_deg"] - info["pitch_deg"]) > bounds.pitch_deg


def realization(env: RocketAttitudeEnv) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The flight's wind inputs ``(n_steps, 2)`` (rad; None without wind) and gyro errors
    ``(n_steps + 1, 4)`` (None without sensor errors), made whole from the draws of its reset
    (``FlightDisturbances.wind_of``, ``gyro_of``), where the compiled step makes them as it
    goes."""
    key = id(env._dist), env._dist.normals[0].tobytes()  # the draws of this reset
    cached = getattr(env, "_oracle_realization", None)
    if cached is None or cached[0] != key:
        cached = key, (env._dist.wind_of(0), env._dist.gyro_of(0))
        env._oracle_realization = cached  # type: ignore[attr-defined]
    return cached[1]


def wind(env: RocketAttitudeEnv) -> np.ndarray | None:
    """The flight's wind inputs (:func:`realization`)."""
    return realization(env)[0]


def gyro_errors(env: RocketAttitudeEnv) -> np.ndarray | None:
    """The flight's gyro errors (:func:`realization`)."""
    return realization(env)[1]


def _measure(env: RocketAttitudeEnv, k: int) -> None:
    """Record what the gyros give at step ``k``: (roll, pitch, roll rate, pitch rate)."""
    gyro = gyro_errors(env)
    assert env._meas is not None and gyro is not None
    env._meas[k] = env._x[[plant.ROLL, plant.PITCH, 3, 8]] + gyro[k]


def _actuate(env: RocketAttitudeEnv, drive: np.ndarray, k: int) -> np.ndarray:
    """The drives the servos get: fin mixing, deadband and the fault applied."""
    d, c0 = env.disturbances, env.params.servo_stiffness_per_s2
    fault = env.fault if env.fault is not None and k >= env._fault_k else None
    stuck = fault.index if fault is not None and fault.kind == "stuck" else None
    runtime = env._dist
    held = runtime.held[0]
    if stuck is not None:
        if k == env._fault_k:  # frozen: rate zeroed, held by c0 delta
            flap = plant.FLAPS[stuck]
            runtime.stuck[0] = float(env._x[flap])
            x = env._x.copy()
            x[flap + 1] = 0.0
            env._x = x
        drive = drive.copy()
        drive[stuck] = c0 * runtime.stuck[0]
    if d is not None and d.fin_mixing:  # the diamond |e_r| + |e_p| <= c0 lim
        # Pitch first; a stuck flap's channel holds its share of the fins first.
        first = 1 if stuck is None else stuck
        lead = float(np.clip(drive[first], -env._flap_drive, env._flap_drive))
        room = max(env._flap_drive - abs(lead), 0.0)
        drive = drive.copy()
        drive[first] = lead
        drive[1 - first] = float(np.clip(drive[1 - first], -room, room))
    if d is not None and d.servo_deadband_deg:
        moved = np.abs(drive - held) > c0 * math.radians(d.servo_deadband_deg)
        held[:] = np.where(moved, drive, held)
        drive = held.copy()
    if fault is not None:
        drive = drive.copy()
        if stuck is not None:
            drive[stuck] = c0 * runtime.stuck[0]
        elif fault.kind == "slow":
            drive[fault.index] *= fault.factor**2  # the DC gain kept: e_a scaled as c0 is
    return drive


def direct_plant(env: RocketAttitudeEnv, k: int) -> tuple[Any, tuple[float, float] | None]:
    """The rocket a randomized flight flown directly flies at step ``k`` (``Rockets`` of one
    lane) and its servos' speeds: its own, or from a weak flap's or a slow servo's onset the
    faulted rocket's constants or the slow servo's speeds (``disturbances.direct_fault``)."""
    assert env._direct is not None
    rockets, speed = env._direct.rockets, None
    if env.fault is not None and k >= env._fault_k:
        consts, speed = direct_fault(env.fault, [env.params], [env.profile.rail_exit_time_s])
        if consts is not None:
            rockets = env._direct.rockets_with(consts)
    return rockets, speed


def plant_period(
    env: RocketAttitudeEnv,
    drive: np.ndarray,
    k: int,
    w: np.ndarray | None = None,
    table: periods.StepTable | None = None,
) -> np.ndarray:
    """Period ``k`` of the env's plant from its state with ``drive`` (and the wind ``w``)
    held: by ``table`` (default the env's; ``periods.advance``), or for a randomized rocket
    flown directly by its direct period (``_kernel.Rockets.advance``, checked against
    ``plant.rk4_step`` piece by piece in ``tests/test_kernel.py``), from a weak flap's or a
    slow servo's onset with the faulted rocket's constants or the servos' speeds
    (``rocket_env.disturbances.direct_fault``)."""
    if env._direct is None:
        t = env._table if table is None else table
        out: np.ndarray = periods.advance(env._x, drive, t, k, env._limit, w)
        return out
    rockets, speed = direct_plant(env, k)
    wind = None if w is None else np.asarray(w, dtype=float)[:, None]
    x = rockets.advance(0, k, env._x[:, None], drive[:, None], env._limit, wind, speed)
    return np.asarray(x[:, 0])


def _advance_disturbed(env: RocketAttitudeEnv, drive: np.ndarray, k: int) -> np.ndarray:
    """One control period with the disturbances and the fault (:func:`_actuate`, then the
    plant with the wind inputs, the fault's table and the servo rate limit)."""
    drive = _actuate(env, drive, k)
    fault = env.fault
    table = env._table
    if env._fault_table is not None and k >= env._fault_k:
        table = env._fault_table
    w_all = wind(env)
    w = None if w_all is None else w_all[k]
    rate = rate_limit_rad(env.disturbances)
    if rate and env._direct is not None:  # the rocket's pieces, the direct period past no limit
        rockets, speed = direct_plant(env, k)
        h, a = rockets.stages(0, k, speed)
        x = rate_limit.rate_limited(h, a, env._x, drive, env._limit, rate, w)
        x = plant_period(env, drive, k, w) if x is None else x
    elif rate:
        x = rate_limit.advance_rate_limited(env._x, drive, table, k, env._limit, rate, w)
    else:
        x = plant_period(env, drive, k, w, table)
    if fault is not None and fault.kind == "stuck" and k >= env._fault_k:
        flap = plant.FLAPS[fault.index]  # exactly where it stuck (the map's round-off off)
        x[flap], x[flap + 1] = env._dist.stuck[0], 0.0
    return x


_ANGLES = (plant.ROLL, plant.PITCH)


def _lead_derivative(z: list[float], loop: tuple, a: list, held: list[bool]) -> list[float]:
    """The augmented system's derivative: the plant's rows (``plant.derivative``) with the
    lead's drive ``K g (e + (z - p) xi)``, then the networks' ``xi' = -p xi + e``."""
    kg, zp, pole, cmd = loop
    drive = [kg[j] * ((cmd[j] - z[_ANGLES[j]]) + zp[j] * z[9 + j]) for j in range(2)]
    k = []
    for i in range(plant.N_STATES):
        acc = 0.0
        for j in range(plant.N_STATES):
            acc += a[i][j] * z[j]
        k.append(acc)
    k[1] += drive[0]
    k[5] += drive[1]
    for j, i in enumerate(plant.FLAPS):
        if held[j]:
            k[i] = k[i + 1] = 0.0
    k += [-pole[j] * z[9 + j] + (cmd[j] - z[_ANGLES[j]]) for j in range(2)]
    return k


def _lead_drive(z: list[float], loop: tuple) -> list[float]:
    kg, zp, _, cmd = loop
    return [kg[j] * ((cmd[j] - z[_ANGLES[j]]) + zp[j] * z[9 + j]) for j in range(2)]


def _push(z: list[float], loop: tuple, a: list, j: int) -> float:
    """Flap ``j``'s outward acceleration at ``z``, ``side (a_d d + a_r r + e_a)``."""
    i = plant.FLAPS[j]
    accel = a[i + 1][i] * z[i] + a[i + 1][i + 1] * z[i + 1] + _lead_drive(z, loop)[j]
    return math.copysign(1.0, z[i]) * accel


def _held(z: list[float], loop: tuple, a: list, lim: float) -> list[bool]:
    """``plant.held_at_stop`` with the lead's drive at ``z``."""
    drive = _lead_drive(z, loop)
    held = []
    for j, i in enumerate(plant.FLAPS):
        d, r = z[i], z[i + 1]
        side = math.copysign(1.0, d)
        accel = a[i + 1][i] * d + a[i + 1][i + 1] * r + drive[j]
        held.append(abs(d) >= lim and side * r >= 0.0 and side * accel >= 0.0)
    return held


def _lead_rk4(z: list[float], loop: tuple, a0: list, ah: list, a1: list, h: float, held: list):
    """One RK4 step of the augmented system, the flaps ``held`` on their stops."""
    hh = 0.5 * h
    k1 = _lead_derivative(z, loop, a0, held)
    k2 = _lead_derivative([z[i] + hh * k1[i] for i in range(11)], loop, ah, held)
    k3 = _lead_derivative([z[i] + hh * k2[i] for i in range(11)], loop, ah, held)
    k4 = _lead_derivative([z[i] + h * k3[i] for i in range(11)], loop, a1, held)
    h6 = h / 6.0
    return [z[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) for i in range(11)]


def _a_at(stages: np.ndarray, tau: float) -> list:
    """``plant.stage_matrix``: A at fraction ``tau`` of a piece (the quadratic)."""
    c0 = 2.0 * (tau - 0.5) * (tau - 1.0)
    ch = 4.0 * tau * (tau - 1.0)
    c1 = 2.0 * tau * (tau - 0.5)
    return (c0 * stages[0] - ch * stages[1] + c1 * stages[2]).tolist()


def _lead_interval(z, loop, stages, t0: float, t1: float, h: float, lim: float) -> list[float]:
    """Fractions ``[t0, t1]`` of a piece by one RK4 step; a flap held on its stop at the
    start whose push has turned inward by the end is held up to where the push, interpolated
    linearly, crosses zero, and free after."""
    ma, mb, mc = (_a_at(stages, t) for t in (t0, 0.5 * (t0 + t1), t1))
    held = _held(z, loop, ma, lim)
    out = _lead_rk4(z, loop, ma, mb, mc, (t1 - t0) * h, held)
    if not any(held):
        return out
    tau, released = 1.0, [False, False]
    for j in range(2):
        if held[j]:
            p0, p1 = _push(z, loop, ma, j), _push(out, loop, mc, j)
            if p1 < 0.0:
                tau = min(tau, p0 / (p0 - p1))
                released[j] = True
    if not any(released):
        return out
    t_rel = t0 + tau * (t1 - t0)
    mb, mc = _a_at(stages, 0.5 * (t0 + t_rel)), _a_at(stages, t_rel)
    z_rel = _lead_rk4(z, loop, ma, mb, mc, (t_rel - t0) * h, held)
    ma, mb, mc = (_a_at(stages, t) for t in (t_rel, 0.5 * (t_rel + t1), t1))
    held = [h_ and not r for h_, r in zip(_held(z_rel, loop, ma, lim), released, strict=True)]
    return _lead_rk4(z_rel, loop, ma, mb, mc, (t1 - t_rel) * h, held)


def _stop_flaps(z: list[float], lim: float) -> list[float]:
    """``plant._stop_flaps`` on a copy (plain float operations, the C's)."""
    out: list[float] = plant._stop_flaps(list(z), lim)  # type: ignore[arg-type]
    return out


def _inside(z: list[float], lim: float) -> bool:
    return abs(z[0]) <= lim and abs(z[4]) <= lim


def _lead_split(z0, z1, loop, stages, h: float, lim: float) -> list[float]:
    """A piece whose RK4 result runs past a stop, split where the flap meets it (located on
    the piece's cubic Hermite interpolant by 40 bisection steps), up to four times."""
    t0, t1 = 0.0, 1.0
    for depth in range(5):
        span = (t1 - t0) * h
        tau_hit = 1.0
        for i in plant.FLAPS:
            if abs(z1[i]) <= lim:
                continue
            side = math.copysign(1.0, z1[i])
            d0, d1 = side * z0[i] - lim, side * z1[i] - lim
            m0, m1 = side * z0[i + 1] * span, side * z1[i + 1] * span
            if d0 < 0.0:
                lo, hi = 0.0, 1.0
                for _ in range(40):
                    mid = 0.5 * (lo + hi)
                    if plant._hermite(mid, d0, m0, d1, m1) < 0.0:
                        lo = mid
                    else:
                        hi = mid
                tau_hit = min(tau_hit, hi)
            else:
                tau_hit = 0.0
        t_hit = t0 + tau_hit * (t1 - t0)
        if depth >= 4 or t_hit >= t1:
            return _stop_flaps(z1, lim)
        z_hit = _lead_interval(z0, loop, stages, t0, t_hit, h, lim) if t_hit > t0 else list(z0)
        z_hit = _stop_flaps(z_hit, lim)
        z_end = _lead_interval(z_hit, loop, stages, t_hit, t1, h, lim)
        if _inside(z_end, lim):
            return z_end
        z0, z1, t0 = z_hit, z_end, t_hit
    raise AssertionError("unreachable")


def lead_period(z: list[float], loop: tuple, table: periods.StepTable, k: int, lim: float):
    """Control period ``k`` of the plant and the continuous lead networks from ``z = (x,
    xi_roll, xi_pitch)``: each of the table's pieces by RK4 of the augmented system
    (:func:`_lead_interval`), split where a flap meets its stop. ``loop`` is ``(K g, z - p,
    p, cmd)``, pairs held over the period."""
    for j in range(int(table.first[k]), int(table.first[k + 1])):
        stages, h = table.a[j], float(table.h[j])
        new = _lead_interval(z, loop, stages, 0.0, 1.0, h, lim)
        z = new if _inside(new, lim) else _lead_split(z, new, loop, stages, h, lim)
    return z


def _continuous_step(env: RocketAttitudeEnv, a: np.ndarray, k: int) -> np.ndarray:
    """The plant's period with the continuous lead: the gains from the actions, the error at
    the control instant kept, the networks' states (``y_prev``) integrated with the plant."""
    lead = env._lead
    cmd = env._cmd[k].tolist()
    x = env._x.tolist()
    kg = [(MAX_GAIN / 2.0) * (float(a[j]) + 1.0) * float(lead.gain[j]) for j in range(2)]
    zp = [float(lead.zero[j]) - float(lead.pole[j]) for j in range(2)]
    loop = (kg, zp, lead.pole.tolist(), cmd)
    lead.e_prev[...] = [cmd[j] - x[_ANGLES[j]] for j in range(2)]
    z = lead_period(x + lead.y_prev.tolist(), loop, env._table, k, env._limit)
    lead.y_prev[...] = z[9:]
    return np.array(z[:9])


def python_step(
    env: RocketAttitudeEnv, action: Any
) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
    """``env.step(action)`` in Python, the same arithmetic as the compiled step."""
    if env._k >= env.n_steps or (env.terminate_on_loss and env._flight.lost >= 0):
        raise RuntimeError(NO_EPISODE)
    raw = check_actions(action, (2,))
    warned = getattr(env, "_oracle_warned", False)
    if env.action_mode == "gain" and not warned and np.any(np.abs(raw) > FAR_ACTION):
        env._oracle_warned = True  # type: ignore[attr-defined]
        warnings.warn(_kernel.RAW_GAIN_WARNING, UserWarning, stacklevel=2)
    a = np.clip(raw, -1.0, 1.0)
    k = env._k
    drive = None
    if env.action_mode == "flap":
        drive = env._flap_drive * a
    elif env.lead_realization != "continuous":
        error = tracking_error(env._measured_state(), env._cmd[k])
        drive = gain_drive(a, env._lead.step(error))
    if drive is None:  # the continuous lead: never disturbed (the env refuses it)
        env._x = x = _continuous_step(env, a, k)
    elif env.disturbances is None and env.fault is None:
        env._x = x = plant_period(env, drive, k)
    else:
        env._x = x = _advance_disturbed(env, drive, k)
    env._k = k = k + 1
    env._states[k] = x
    if env._meas is not None:
        _measure(env, k)
    xl = x.tolist()
    lim = env._limit
    roll_cmd, pitch_cmd = env._cmd[k].tolist()
    reward = step_reward(
        roll_cmd - xl[plant.ROLL],
        pitch_cmd - xl[plant.PITCH],
        xl[plant.FLAPS[0]] / lim,
        xl[plant.FLAPS[1]] / lim,
        env._reward_scale,
        env.reward_weights,
    )
    if env.error_integral:  # the flight computer integrates the error it measures
        env._integral += integral_increment(tracking_error(env._measured_state(), env._cmd[k]))
    info = env._info()
    lost = out_of_bounds(info, env.loss_bounds)
    if lost and env._flight.lost < 0:
        env._flight.lost = k
    terminated = k >= env.n_steps or (lost and env.terminate_on_loss)
    if terminated:
        info["metrics"] = env._metrics_info()
        info.update(loss_info(env._flight.lost))
    return env._observation(), float(reward), terminated, False, info


def python_env(env: RocketAttitudeEnv) -> RocketAttitudeEnv:
    """``env`` with its ``step`` replaced by :func:`python_step` (returned for chaining)."""
    env.step = types.MethodType(python_step, env)  # type: ignore[method-assign]
    return env


def table_period(
    x: np.ndarray,
    drive: np.ndarray,
    table: periods.StepTable,
    k: int,
    limit_rad: float,
    disturbance: np.ndarray | None = None,
) -> np.ndarray:
    """Period ``k`` of ``table`` from ``x``, piece by piece by the table's own pieces (never its
    composed map), as ``periods.advance`` integrates a period that needs them: the oracle of a
    period the vector env integrates from an env's rocket (``_kernel.Rockets.pieces_advance``),
    which holds no pieces."""
    sl = slice(int(table.first[k]), int(table.first[k + 1]))
    h = table.h[sl]
    one = dataclasses.replace(  # a table of that one period: its pieces, no composed map
        table,
        h=h,
        a=table.a[sl],
        piece_phi=table.piece_phi[sl],
        piece_gamma=table.piece_gamma[sl],
        first=np.array([0, len(h)]),
        phi=np.zeros((1, plant.N_STATES, plant.N_STATES)),
        gamma=np.zeros((1, plant.N_STATES, 2)),
        uniform=np.zeros(1, dtype=bool),
        gamma_w=None if disturbance is None else np.zeros((1, plant.N_STATES, 2)),
    ).kernel
    w = None if disturbance is None else disturbance[None]
    out: np.ndarray = one.advance(x[None], drive[None], 0, limit_rad, w)[0][0]
    return out


def flight_rows(
    t_ctrl: np.ndarray,
    cmd: np.ndarray,
    altitude: np.ndarray,
    velocity: np.ndarray,
    n_grid: np.ndarray,
    dt: float,
    rho: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """``rocket_env.flights.flight_rows`` in NumPy: each lane's ``FlightProfile.altitude``,
    ``.velocity`` and ``.dynamic_pressure`` at the control times, then the rows' columns."""
    lanes = len(n_grid)
    grid = dt * np.arange(altitude.shape[0])
    alt = np.empty((lanes, len(t_ctrl)))
    vel = np.empty_like(alt)
    for lane, n in enumerate(n_grid.tolist()):
        alt[lane] = np.interp(t_ctrl, grid[:n], altitude[:n, lane])
        vel[lane] = np.maximum(np.interp(t_ctrl, grid[:n], velocity[:n, lane]), 0.0)
    qbar = 0.5 * rho[:, None] * vel * vel
    s = OBS_SCALES
    offset = np.zeros((lanes, len(t_ctrl), len(OBS_NAMES)))
    offset[..., 8] = t_ctrl / s["time"]
    offset[..., 9] = qbar / s["qbar"]
    offset[..., 0] = offset[..., 6] = cmd[:, 0] / s["roll_error"]
    offset[..., 1] = offset[..., 7] = cmd[:, 1] / s["pitch_error"]
    deg = 180.0 / math.pi
    columns = (t_ctrl, alt, vel, qbar, cmd[:, 0] * deg, cmd[:, 1] * deg)
    info = np.stack(np.broadcast_arrays(*columns), axis=-1)
    return offset, info


def interp_slopes(values: np.ndarray, dt: float) -> np.ndarray:
    """``rocket_env.flights.interp_slopes`` in NumPy: ``np.diff`` of the values over that of
    the grid ``dt * i``, 0 on the last row."""
    time = dt * np.arange(values.shape[0])
    slope = np.zeros_like(values)
    slope[:-1] = np.diff(values, axis=0) / np.diff(time)[:, None]
    return slope
