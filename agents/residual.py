"""Residual gains: a gain-mode agent that corrects thesis-7.2's schedule instead of choosing
the gains from scratch.

With ``EnvConfig.gain_residual_octaves = s > 0`` the agent's action ``r`` in ``[-1, 1]``
(per channel) scales Table 7.2's gain at the flight time the observation carries:
``K = clip(K_7.2(t) · 2^(s r), 0, 20)``, flown as the env's gain action ``K / 10 - 1``
(``rocket_env.gain_to_action``). ``r = 0`` flies thesis-7.2 exactly; ``r = ±1`` halves or
doubles its gain when ``s = 1``. The env is unchanged: the conversion sits between the agent
and the env, in training (:class:`ResidualGainsVecEnv` around the training and validation
envs) and whenever a model flies (``agents.evaluate.ModelPolicy``), the same function
(:func:`residual_to_action`) in both.

Why: in plain gain mode the action's box maps linearly onto ``K`` in [0, 20], so PPO's
initial exploration (a standard deviation of about 0.6 in action units) spreads the gains by
about ±6 around 10 and Table 7.2's schedule sits near the box's edges
(``docs/learners.md``, "Gain mode: why it did not learn"). A residual in octaves starts the
search at the thesis's design and explores it multiplicatively.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from baselines.schedules import SCHEDULES, ScheduledGainPolicy
from rocket_env.env import MAX_GAIN, gain_to_action
from rocket_env.flights import OBS_NAMES

__all__ = ["REFERENCE_SCHEDULE", "ResidualGainsVecEnv", "reference_gains", "residual_to_action"]

REFERENCE_SCHEDULE = "thesis-7.2"
"""The schedule a residual corrects (``baselines.SCHEDULES``)."""


def reference_gains(obs: npt.ArrayLike) -> np.ndarray:
    """Table 7.2's gains ``(K_R, K_P)`` at the flight time of each observation (shape
    ``(..., 2)``); the observation may carry the error integrals after its first 10 entries."""
    o = np.asarray(obs)
    t = ScheduledGainPolicy.flight_time(o[..., : len(OBS_NAMES)])
    gains: np.ndarray = SCHEDULES[REFERENCE_SCHEDULE].sample(t)
    return gains


def residual_to_action(residual: npt.ArrayLike, obs: npt.ArrayLike, octaves: float) -> np.ndarray:
    """The env's gain action for the residual action `residual` (``(..., 2)``, clipped to
    ``[-1, 1]``) taken at observation `obs`: ``K = clip(K_7.2(t) · 2^(octaves · r), 0, 20)``,
    as ``K / 10 - 1`` (float32).

    Raises
    ------
    ValueError
        If `octaves` is not positive, or a residual is not finite.
    """
    if not octaves > 0.0:
        raise ValueError(f"octaves must be > 0, got {octaves!r}")
    r = np.asarray(residual, dtype=np.float64)
    if not np.all(np.isfinite(r)):
        raise ValueError(f"residual action must be finite, got {r.tolist()}")
    gains = reference_gains(obs) * np.exp2(octaves * np.clip(r, -1.0, 1.0))
    action: np.ndarray = gain_to_action(np.clip(gains, 0.0, MAX_GAIN)).astype(np.float32)
    return action


class ResidualGainsVecEnv(VecEnvWrapper):
    """An SB3 ``VecEnv`` of gain-mode envs whose actions are residuals
    (:func:`residual_to_action` at each env's last observation, ``octaves`` per action)."""

    def __init__(self, venv: VecEnv, octaves: float) -> None:
        super().__init__(venv)
        if not octaves > 0.0:
            raise ValueError(f"octaves must be > 0, got {octaves!r}")
        self.octaves = float(octaves)
        self._obs: np.ndarray | None = None

    def reset(self) -> VecEnvObs:
        """Reset every env; the observations are those the next residuals are taken at."""
        obs = self.venv.reset()
        self._obs = np.asarray(obs)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Step every env with the gain actions of `actions`, residuals at the last
        observations."""
        if self._obs is None:
            raise RuntimeError("reset() the ResidualGainsVecEnv before stepping it")
        self.venv.step_async(residual_to_action(actions, self._obs, self.octaves))

    def step_wait(self) -> VecEnvStepReturn:
        """The step's results; a finished env's observation is its next episode's first,
        as SB3's ``VecEnv`` gives it, so the next residual is taken there."""
        obs, rewards, dones, infos = self.venv.step_wait()
        self._obs = np.asarray(obs)
        return obs, rewards, dones, infos
