"""stable-baselines3 callbacks of a training run: flight metrics, evaluation, checkpoints.

* :class:`WindowMetricsCallback` logs, for every finished training flight, the metrics
  (docs/metrics.md) of each maneuver window (``info["metrics"]`` at the episode's last step:
  the single env's, or the one :class:`agents.vecenv.RocketVecEnv` computes from the flight it
  recorded with ``flight_metrics=True``) and, once, the run's hyperparameters (TensorBoard
  HParams).
* :class:`FlightEvalCallback` is SB3's ``EvalCallback`` on the validation set (one env per
  validation flight, ``agents.flightsets.validation_set``): it also logs the evaluated
  flights' window metrics, keeps the best model with an atomic write, keeps the evaluation
  history in a JSON file, evaluates at rollout boundaries and once more at the end, and can
  carry its history over when a run is resumed.
* :class:`RunCheckpointCallback` is SB3's ``CheckpointCallback`` with atomic writes, taken at
  rollout boundaries (so a checkpoint holds every update of the steps it counts), a final
  checkpoint at the end, and only the newest replay buffer kept.

Metric tags, with ``W`` a window (``roll``, ``pitch_up``, ``pitch_return``):

============================================  ======================================
tag                                           value
============================================  ======================================
``rollout/W/overshoot_deg``                   overshoot (deg)
``rollout/W/settling_time_s``                 settling time (s), settled flights only
``rollout/W/settled``                         fraction of the flights that settled
``rollout/W/steady_state_error_deg``          steady-state error (deg)
``eval/W/...``                                the same, for the validation flights
============================================  ======================================

Each is the mean over the flights finished since the previous log dump: with
``log_interval=1`` that is one flight for SAC and TD3 and one rollout's flights for PPO.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback
from stable_baselines3.common.logger import HParam
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from rocket_env.io import atomic_open

__all__ = [
    "WINDOW_METRICS",
    "FlightEvalCallback",
    "RunCheckpointCallback",
    "WindowMetricsCallback",
    "best_model_copy",
    "list_checkpoints",
    "log_window_metrics",
    "replay_buffer_path",
    "save_model_atomic",
    "write_history",
]

WINDOW_METRICS = ("overshoot_deg", "settling_time_s", "settled", "steady_state_error_deg")
"""The per-window metrics logged to TensorBoard (keys of ``WindowMetrics.as_dict()``)."""

# TensorBoard's HParams need a metric that is logged as a scalar elsewhere.
_HPARAM_METRICS = {"eval/mean_reward": 0.0, "rollout/ep_rew_mean": 0.0}
_ONLY_TENSORBOARD = ("stdout", "log", "json", "csv")


def log_window_metrics(logger: Any, prefix: str, metrics: Mapping[str, Mapping[str, Any]]) -> None:
    """Add one flight's window metrics to `logger`'s running means (``record_mean``).

    Parameters
    ----------
    logger : stable_baselines3.common.logger.Logger
        The logger.
    prefix : str
        Tag prefix, ``"rollout"`` or ``"eval"``.
    metrics : mapping of str to mapping
        ``info["metrics"]``: window name to ``WindowMetrics.as_dict()``. A settling time is
        logged only when the window settled (it is ``None`` otherwise).
    """
    for window, m in metrics.items():
        logger.record_mean(f"{prefix}/{window}/overshoot_deg", float(m["overshoot_deg"]))
        logger.record_mean(
            f"{prefix}/{window}/steady_state_error_deg", float(m["steady_state_error_deg"])
        )
        settled = bool(m["settled"])
        logger.record_mean(f"{prefix}/{window}/settled", float(settled))
        if settled and m["settling_time_s"] is not None:
            logger.record_mean(f"{prefix}/{window}/settling_time_s", float(m["settling_time_s"]))


def save_model_atomic(model: Any, path: str | os.PathLike[str]) -> None:
    """``model.save`` into a temporary file that replaces `path` only once complete."""
    with atomic_open(path, "wb") as f:
        model.save(f)


def write_history(path: str | os.PathLike[str], history: Sequence[Mapping[str, Any]]) -> None:
    """Write a run's validation `history` atomically as its ``evaluations.json``
    (``{"evaluations": [...]}``), the SB3 runs' and the CMA-ES runs' alike."""
    with atomic_open(path) as f:
        json.dump({"evaluations": list(history)}, f, indent=2, allow_nan=False)
        f.write("\n")


class WindowMetricsCallback(BaseCallback):
    """Log each finished training flight's window metrics, and the run's hyperparameters.

    Parameters
    ----------
    hparams : mapping of str to bool, str, int or float, optional
        Recorded once, at the start of training, as TensorBoard HParams (with
        ``eval/mean_reward`` and ``rollout/ep_rew_mean`` as its metrics).
    verbose : int, optional
        SB3's verbosity.

    Attributes
    ----------
    episodes : int
        Flights finished since this callback was made.
    """

    def __init__(
        self, hparams: Mapping[str, bool | str | int | float] | None = None, verbose: int = 0
    ) -> None:
        super().__init__(verbose)
        self.hparams = dict(hparams) if hparams is not None else None
        self.episodes = 0

    def _on_training_start(self) -> None:
        if self.hparams is not None:
            self.logger.record(
                "hparams",
                HParam(self.hparams, _HPARAM_METRICS),
                exclude=_ONLY_TENSORBOARD,
            )

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", ()):
            metrics = info.get("metrics")
            if metrics is not None:
                log_window_metrics(self.logger, "rollout", metrics)
                self.episodes += 1
        return True


class _SaveBest(BaseCallback):
    """Child of :class:`FlightEvalCallback`: save the model atomically on a new best."""

    def __init__(self, path: Path) -> None:
        super().__init__(0)
        self.path = path

    def _on_step(self) -> bool:
        save_model_atomic(self.model, self.path)
        return True


class FlightEvalCallback(EvalCallback):
    """SB3's ``EvalCallback`` on the validation flights, with their metrics and history.

    Differences from ``EvalCallback``: evaluations run at the first rollout boundary at or
    after every `every` env steps (not inside a rollout, where PPO's model would be one
    update behind the step count) and at the end of training; the evaluated flights' window
    metrics are logged under ``eval/``; ``best_model.zip`` is written atomically; the history
    (steps, mean return, the window metrics of each env's first episode, whether it was a
    new best) goes to `history_path` as JSON, atomically, instead of ``evaluations.npz``.

    Parameters
    ----------
    eval_env : gymnasium.Env or VecEnv
        The evaluation env (``Monitor``-wrapped): one env per validation flight, each
        reset with its flight's seed (``agents.flightsets.FixedSeed``), and
        `n_eval_episodes` its number of envs, so that an evaluation flies each once.
    every : int
        Env steps between evaluations.
    best_model_path : pathlib.Path
        Where the best model is kept.
    history_path : pathlib.Path
        The JSON history file.
    n_eval_episodes : int, optional
        Episodes per evaluation. Default 1.
    history : sequence of dict, optional
        Entries of an earlier session of the same run (resume): they stay in the history and
        the best of them stays the best to beat.
    callback_after_eval : BaseCallback, optional
        As for ``EvalCallback``: called after every evaluation (its ``parent`` is this
        callback, with ``last_mean_reward``); returning False stops training at the next
        step, e.g. for pruning (``agents.tune``).
    verbose : int, optional
        SB3's verbosity.
    """

    def __init__(
        self,
        eval_env: gym.Env[Any, Any] | VecEnv,
        every: int,
        best_model_path: Path,
        history_path: Path,
        n_eval_episodes: int = 1,
        history: Sequence[Mapping[str, Any]] = (),
        callback_after_eval: BaseCallback | None = None,
        verbose: int = 0,
    ) -> None:
        # eval_freq=1: EvalCallback evaluates whenever its _on_step runs; this class decides
        # when that is.
        super().__init__(
            eval_env,
            callback_on_new_best=_SaveBest(best_model_path),
            callback_after_eval=callback_after_eval,
            n_eval_episodes=n_eval_episodes,
            eval_freq=1,
            log_path=None,
            best_model_save_path=None,
            deterministic=True,
            verbose=verbose,
        )
        self.every = every
        self.best_model_path = best_model_path
        self.history_path = history_path
        self.history: list[dict[str, Any]] = [dict(h) for h in history]
        rewards = [h["mean_reward"] for h in self.history if h.get("mean_reward") is not None]
        if rewards and best_model_path.exists():
            self.best_mean_reward = float(max(rewards))
        self._next_eval = every
        self._flights: dict[int, dict[str, Any]] = {}  # env index -> its flight's metrics
        self._last_eval_steps: int | None = None
        self._go_on = True  # the last evaluation's verdict: whether training goes on

    def _on_training_start(self) -> None:
        self._next_eval = (self.num_timesteps // self.every + 1) * self.every

    def _on_step(self) -> bool:
        # Evaluations happen at rollout boundaries, in evaluate(); a rollout boundary cannot
        # stop SB3's training, so the verdict of the last one stops it here.
        return self._go_on

    def _on_rollout_start(self) -> None:
        if self.num_timesteps >= self._next_eval:
            self.evaluate()

    def _on_training_end(self) -> None:
        # The final evaluation, unless an evaluation's verdict stopped the training.
        if self._go_on and self._last_eval_steps != self.num_timesteps:
            self.evaluate()

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        super()._log_success_callback(locals_, globals_)
        if locals_["done"]:
            metrics = locals_["info"].get("metrics")
            if metrics is not None:
                # evaluate_policy's locals: env i finished an episode; its first one counts.
                self._flights.setdefault(int(locals_["i"]), dict(metrics))  # plain, for JSON
                log_window_metrics(self.logger, "eval", metrics)

    def evaluate(self) -> bool:
        """Evaluate the model now, log the results and keep the model if it is the best.

        Returns
        -------
        bool
            Whether training should go on (from the child callbacks).
        """
        self._flights = {}
        before = self.best_mean_reward
        go_on = bool(super()._on_step())
        self._go_on = self._go_on and go_on
        self._last_eval_steps = self.num_timesteps
        self._next_eval = (self.num_timesteps // self.every + 1) * self.every
        self.history.append(
            {
                "num_timesteps": int(self.num_timesteps),
                "mean_reward": float(self.last_mean_reward),
                "new_best": bool(self.best_mean_reward > before),
                "flights": [self._flights[i] for i in sorted(self._flights)],
            }
        )
        write_history(self.history_path, self.history)
        return go_on


_CHECKPOINT = re.compile(r"^(?P<prefix>.+)_(?P<steps>\d+)_steps\.zip$")


class RunCheckpointCallback(CheckpointCallback):
    """SB3's ``CheckpointCallback``, atomic, at rollout boundaries, and with a final save.

    Files in `save_path`: ``{name_prefix}_{steps}_steps.zip`` (every one is kept) and, for an
    off-policy model with `save_replay_buffer`, ``{name_prefix}_replay_buffer_{steps}_steps.pkl``
    (only the newest is kept: each is the whole buffer, and only the newest is needed to
    resume). The buffer is written before its model, so a model checkpoint whose buffer is
    missing can only be one whose buffer was deleted.

    A checkpoint is taken at the first rollout boundary at or after every `save_freq` env
    steps, when the model has made every update of the steps it counts (SB3's callback saves
    inside a rollout: PPO's model there is one update behind its step count and SAC's buffer
    one transition short), and at the end of training. With `best_model_path`, a copy of the
    best model as it is then goes with each checkpoint, ``best_{name_prefix}_{steps}_steps.zip``
    (:func:`best_model_copy`), so that a run resumed from it chooses among the evaluations it
    keeps; while the best model does not change, the copies are hard links of one file (where
    the file system has them).

    Parameters
    ----------
    save_freq : int
        Env steps between checkpoints, counted over all the run's envs (not callback calls
        as in SB3).
    save_path : str
        Folder of the checkpoints (created).
    name_prefix : str, optional
        File name prefix. Default ``"model"``.
    save_replay_buffer : bool, optional
        Also save the replay buffer of an off-policy model. Default False.
    on_save : callable, optional
        Called with the step count after each checkpoint.
    best_model_path : pathlib.Path, optional
        The run's best model (:class:`FlightEvalCallback`'s), copied with each checkpoint
        when it exists.
    verbose : int, optional
        2 prints each save.
    """

    def __init__(
        self,
        save_freq: int,
        save_path: str,
        name_prefix: str = "model",
        save_replay_buffer: bool = False,
        on_save: Callable[[int], None] | None = None,
        best_model_path: Path | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(
            save_freq,
            save_path,
            name_prefix=name_prefix,
            save_replay_buffer=save_replay_buffer,
            verbose=verbose,
        )
        self.on_save = on_save
        self.best_model_path = best_model_path
        self._next_save = save_freq
        self._last_saved: int | None = None
        self._best_copied: tuple[tuple[int, int, int, int], Path] | None = None

    def _on_training_start(self) -> None:
        self._next_save = (self.num_timesteps // self.save_freq + 1) * self.save_freq

    def _on_step(self) -> bool:
        return True  # checkpoints happen at rollout boundaries

    def _on_rollout_start(self) -> None:
        if self.num_timesteps >= self._next_save:
            self.save()

    def _on_training_end(self) -> None:
        if self._last_saved != self.num_timesteps:
            self.save()

    def _copy_best(self, best: Path, copy: Path) -> None:
        """Write `copy` of the best model atomically: a hard link to the previous
        checkpoint's copy when the best model is still the file that copy was made from (a
        new best is a new file, saved atomically), else its bytes."""
        st = best.stat()
        key = (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
        if self._best_copied is not None and self._best_copied[0] == key:
            tmp = copy.with_name(copy.name + ".link.tmp")
            try:
                os.link(self._best_copied[1], tmp)
                os.replace(tmp, copy)
                self._best_copied = (key, copy)
                return
            except OSError:  # gone, or no hard links here: write the bytes
                with contextlib.suppress(OSError):
                    tmp.unlink()
        with atomic_open(copy, "wb") as f:
            f.write(best.read_bytes())
        self._best_copied = (key, copy)

    def save(self) -> Path:
        """Checkpoint the model (and replay buffer) now; return the model's path."""
        model = self.model
        if self.save_replay_buffer and isinstance(model, OffPolicyAlgorithm):
            buffer_path = Path(self._checkpoint_path("replay_buffer_", extension="pkl"))
            with atomic_open(buffer_path, "wb") as f:
                model.save_replay_buffer(f)  # type: ignore[arg-type]
            for old in Path(self.save_path).glob(f"{self.name_prefix}_replay_buffer_*_steps.pkl"):
                if old != buffer_path:
                    with contextlib.suppress(FileNotFoundError):
                        old.unlink()
            if self.verbose >= 2:
                print(f"Saving model replay buffer checkpoint to {buffer_path}")
        model_path = Path(self._checkpoint_path(extension="zip"))
        if self.best_model_path is not None and self.best_model_path.exists():
            # before the model: a checkpoint is complete once its model file exists
            copy = best_model_copy(Path(self.save_path), self.num_timesteps, self.name_prefix)
            self._copy_best(self.best_model_path, copy)
        save_model_atomic(model, model_path)
        if self.verbose >= 2:
            print(f"Saving model checkpoint to {model_path}")
        self._last_saved = self.num_timesteps
        self._next_save = (self.num_timesteps // self.save_freq + 1) * self.save_freq
        if self.on_save is not None:
            self.on_save(self.num_timesteps)
        return model_path


def list_checkpoints(save_path: Path, name_prefix: str = "model") -> list[tuple[int, Path]]:
    """The model checkpoints in `save_path` as ``(steps, path)``, oldest first."""
    found = []
    for path in save_path.glob(f"{name_prefix}_*_steps.zip"):
        match = _CHECKPOINT.match(path.name)
        if match and match["prefix"] == name_prefix:
            found.append((int(match["steps"]), path))
    return sorted(found)


def best_model_copy(save_path: Path, steps: int, name_prefix: str = "model") -> Path:
    """The copy of the best model that goes with the checkpoint at `steps` in `save_path`
    (:class:`RunCheckpointCallback` with ``best_model_path``); it need not exist (no
    evaluation before the checkpoint, or a run from before such copies were kept)."""
    return save_path / f"best_{name_prefix}_{steps}_steps.zip"


def replay_buffer_path(save_path: Path, steps: int, name_prefix: str = "model") -> Path:
    """Where :class:`RunCheckpointCallback` keeps the replay buffer of checkpoint `steps`."""
    return save_path / f"{name_prefix}_replay_buffer_{steps}_steps.pkl"
