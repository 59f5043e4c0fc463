"""Fly one episode of ``RocketAttitude-v0`` with any controller and collect what it did."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np

from rocket_env import plant
from rocket_env.env import RocketAttitudeEnv, trajectory_of, window_metrics
from rocket_env.flights import OBS_NAMES
from rocket_env.metrics import Trajectory, WindowMetrics
from rocket_env.params import RocketParams
from rocket_env.plans import FlightPlan, RandomPlanConfig
from rocket_env.vector import RocketAttitudeVectorEnv

__all__ = ["Policy", "as_observations", "evaluate_flights", "run_episode"]


def as_observations(obs: Any) -> tuple[np.ndarray, bool]:
    """One observation ``(10,)`` or a batch ``(n, 10)`` as a float64 batch ``(n, 10)``, and
    whether it was a single one (a policy then returns the action ``[0]``).

    Raises
    ------
    ValueError
        If the shape is neither, or a value is not finite.
    """
    o = np.asarray(obs, dtype=np.float64)
    size = len(OBS_NAMES)
    if o.ndim not in (1, 2) or o.shape[-1] != size:
        raise ValueError(f"obs must have shape ({size},) or (n, {size}), got {o.shape}")
    if not np.all(np.isfinite(o)):
        raise ValueError(f"obs must be finite, got {o.tolist()}")
    return (o[None], True) if o.ndim == 1 else (o, False)


@runtime_checkable
class Policy(Protocol):
    """Anything that maps an observation to an action.

    A policy may also have ``reset()``, called before each episode, an ``action_mode``
    attribute (``"flap"`` or ``"gain"``) naming the env action mode its actions are meant
    for, a ``lead_realization`` attribute naming the gain mode's lead network it is meant
    for (None: any), and ``diagnostics()``, a dict of its own record of the episode (e.g. the MPC's
    solver statuses and fallbacks); :func:`run_episode` uses them when present.
    """

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Return the action for observation `obs`."""
        ...


def run_episode(
    env: gym.Env[Any, Any], policy: Policy, seed: int | None = None
) -> tuple[Trajectory, dict[str, WindowMetrics], list[dict[str, Any]]]:
    """Reset `env`, step it with `policy` until the episode ends, and score the flight.

    Parameters
    ----------
    env : gymnasium.Env
        A ``RocketAttitude-v0`` env, wrapped (``gym.make``) or not.
    policy : Policy
        ``policy(obs) -> action``. Its ``reset()``, if it has one, is called first. If it has
        an ``action_mode`` attribute, that must equal the env's; so must its
        ``lead_realization``, if it has one that is not None.
    seed : int, optional
        Passed to ``env.reset(seed=seed)``.

    Returns
    -------
    trajectory : rocket_env.metrics.Trajectory
        ``env.unwrapped.trajectory()`` at the episode's end: every control sample from
        t = 0 to the last step (151 samples, 0 to 15.0 s, for the thesis rocket).
    metrics : dict of str to rocket_env.metrics.WindowMetrics
        ``env.unwrapped.flight_metrics()``: the metrics (docs/metrics.md) per window covered.
    infos : list of dict
        The info dict of ``reset`` followed by that of every step, so ``infos[i]`` describes
        the same instant as sample ``i`` of `trajectory`. The last one holds ``metrics``,
        ``lost_control`` and ``lost_control_time_s`` (the env's ``## Info``); with
        ``flight_plan="random"`` the first holds the plan flown (``flight_plan``). If the
        policy has ``diagnostics()``, the last info holds its result at the episode's end
        under ``"controller"``.

    Raises
    ------
    TypeError
        If `env` is not a ``RocketAttitude-v0`` env.
    ValueError
        If the policy's ``action_mode`` differs from the env's: gain actions flown as flap
        commands (or the reverse) would give a meaningless flight without any error; or its
        ``lead_realization``.
    """
    base = env.unwrapped
    if not isinstance(base, RocketAttitudeEnv):
        raise TypeError(f"run_episode needs a RocketAttitude-v0 env, got {type(base).__name__}")
    wanted = getattr(policy, "action_mode", None)
    if wanted is not None and wanted != base.action_mode:
        raise ValueError(
            f"the policy's action_mode={wanted!r} differs from the env's "
            f"action_mode={base.action_mode!r}; make the env with action_mode={wanted!r}"
        )
    lead = getattr(policy, "lead_realization", None)
    if lead is not None and lead != base.lead_realization:
        raise ValueError(
            f"the policy's lead_realization={lead!r} differs from the env's "
            f"lead_realization={base.lead_realization!r}; make the env with "
            f"lead_realization={lead!r}"
        )
    reset = getattr(policy, "reset", None)
    if callable(reset):
        reset()
    obs, info = env.reset(seed=seed)
    infos = [info]
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy(obs))
        infos.append(info)
        done = terminated or truncated
    diagnostics = getattr(policy, "diagnostics", None)
    if callable(diagnostics):
        infos[-1] = {**infos[-1], "controller": diagnostics()}
    return base.trajectory(), base.flight_metrics(), infos


def evaluate_flights(
    policy: Policy,
    flights: Sequence[RocketParams],
    *,
    action_mode: str | None = None,
    flight_plan: str | FlightPlan | RandomPlanConfig = "ramped",
    substeps: int = 10,
) -> tuple[list[Trajectory], list[dict[str, WindowMetrics]]]:
    """Fly `policy` once on each rocket of `flights`, all at once through the vector env.

    The batched form of :func:`run_episode`: one ``RocketAttitudeVectorEnv`` with one rocket
    per env (``params=flights``), the policy called on the ``(n, 10)`` batch of observations
    each step (its ``reset()`` first), every flight flown to its apogee. Each flight's
    trajectory and metrics are those :func:`run_episode` gives on
    ``gym.make("RocketAttitude-v0", params=p)``, to rounding (``tests/test_rollout.py``).

    Parameters
    ----------
    policy : Policy
        Must accept a batch ``(n, 10)`` and return ``(n, 2)`` (the classical controllers do).
    flights : sequence of RocketParams
        The rockets, e.g. ``rocket_env.evaluation_flights(1000)``.
    action_mode : str, optional
        The env's; default the policy's ``action_mode`` (else ``"flap"``).
    flight_plan : str, FlightPlan or RandomPlanConfig, optional
        Default ``"ramped"``. With ``"random"`` (or a ``RandomPlanConfig``) flight ``i``
        flies the plan that ``reset(seed=i)`` of a single env on its rocket draws, scored on
        that plan's windows.
    substeps : int, optional
        RK4 steps per control period, default 10.

    Returns
    -------
    trajectories : list of rocket_env.metrics.Trajectory
        Per flight, every control sample from t = 0 to apogee. A policy's own record of the
        flights (``diagnostics()``, e.g. the MPC's fallbacks per flight) stays readable on
        the policy until its next ``reset()``.
    metrics : list of dict of str to rocket_env.metrics.WindowMetrics
        Per flight, the metrics (docs/metrics.md) per window (``RocketAttitudeEnv.flight_metrics``).
        Whether a flight lost control: ``rocket_env.metrics.lost_control_time(trajectory)``
        (the env's ``lost_control_time_s``, for the default ``LossBounds``).

    Raises
    ------
    ValueError
        If `flights` is empty, or the policy's ``action_mode`` differs from `action_mode`.
    """
    if not flights:
        raise ValueError("flights is empty")
    wanted = getattr(policy, "action_mode", None)
    mode = action_mode or wanted or "flap"
    if wanted is not None and wanted != mode:
        raise ValueError(f"the policy's action_mode={wanted!r} differs from action_mode={mode!r}")
    n = len(flights)
    env = RocketAttitudeVectorEnv(
        n,
        params=list(flights),
        action_mode=mode,
        flight_plan=flight_plan,
        substeps=substeps,
        max_episode_steps=None,
    )
    reset = getattr(policy, "reset", None)
    if callable(reset):
        reset()
    obs, _ = env.reset(seed=0)
    # Each flight's schedule and plan now: a flight that ends first is reset (a new plan).
    schedules = [env.flight_schedule(i) for i in range(n)]
    plans = [env.flight_plan(i) for i in range(n)]
    steps = np.array([len(time_s) - 1 for time_s, _ in schedules])
    states = np.zeros((int(steps.max()) + 1, n, plant.N_STATES))
    for k in range(1, int(steps.max()) + 1):
        obs, *_ = env.step(policy(obs))
        flying = steps >= k
        states[k, flying] = env.states[flying]
    trajectories, metrics = [], []
    for i, p in enumerate(flights):
        time_s, cmd = schedules[i]
        tr = trajectory_of(time_s, states[: steps[i] + 1, i], cmd)
        trajectories.append(tr)
        metrics.append(window_metrics(tr, True, p.flap_limit_deg, plans[i].windows))
    return trajectories, metrics
