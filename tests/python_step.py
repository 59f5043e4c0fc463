"""The env's step in Python: the oracle of the compiled step (``rocket_env._kernel``).

The package flies every flight by the compiled step. This module holds the same step written
out in NumPy from the env's definitions (``rocket_env.env``: the observation, the reward of
``docs/model.md``, the info, the loss bounds; ``rocket_env.disturbances``: fin mixing, the
deadband, the faults, the gyros), so the tests can fly both on the same flight and compare
them bit for bit (``tests/test_kernel.py``, ``tests/test_disturbed_step.py``,
``tests/test_loss.py``). A period of the plant is ``periods.advance`` (the compiled
integrator, itself checked against ``plant.rk4_step`` piece by piece and against the
fine-step reference of ``tests/reference.py``) or ``rate_limit.advance_rate_limited``.

``python_env(env)`` makes ``env.step`` this step; reset stays the env's own.
"""

from __future__ import annotations

import math
import types
import warnings
from typing import Any

import numpy as np

import rocket_env._kernel as _kernel
from rocket_env import periods, plant, rate_limit
from rocket_env.disturbances import rate_limit_rad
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
    if rate:
        x = rate_limit.advance_rate_limited(env._x, drive, table, k, env._limit, rate, w)
    else:
        x = periods.advance(env._x, drive, table, k, env._limit, w)
    if fault is not None and fault.kind == "stuck" and k >= env._fault_k:
        flap = plant.FLAPS[fault.index]  # exactly where it stuck (the map's round-off off)
        x[flap], x[flap + 1] = env._dist.stuck[0], 0.0
    return x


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
    if env.action_mode == "flap":
        drive = env._flap_drive * a
    else:
        error = tracking_error(env._measured_state(), env._cmd[k])
        drive = gain_drive(a, env._lead.step(error))
    if env.disturbances is None and env.fault is None:
        env._x = x = periods.advance(env._x, drive, env._table, k, env._limit)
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
