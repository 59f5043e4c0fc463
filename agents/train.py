"""Train PPO, SAC or TD3 (stable-baselines3), ARS or recurrent PPO (sb3-contrib) on
``RocketAttitude-v0``, on the CPU.

The training flights are ``config.n_envs`` envs of the native vector env
(:class:`agents.vecenv.RocketVecEnv`, stepped as one array, disturbances and faults
included), whose infos carry each finished flight's window metrics for the TensorBoard logs.
Recurrent PPO carries its LSTM states through each rollout and restarts them at every
flight's start (sb3-contrib's ``RecurrentPPO``). ARS (:class:`agents.contrib.ARS`) flies
each candidate of an iteration on its own training flights, one at a time, on one env
(``n_envs=1``); its validations and checkpoints fall between iterations.

:func:`train` runs one :class:`~agents.config.TrainConfig` into a run directory:

=======================  ===============================================================
file                     content
=======================  ===============================================================
``config.json``          the config, its format tag and the package versions
``model.zip``            the final model (SB3 zip)
``best_model.zip``       the model with the best mean return on the validation set
                         (``agents.flightsets.validation_set``: flights drawn like the
                         training env's, from seeds of their own)
``evaluations.json``     every evaluation: steps, mean return, each validation flight's
                         window metrics, new best
``checkpoints/``         ``model_{steps}_steps.zip`` (all kept), the best model as it
                         was then, ``best_model_{steps}_steps.zip``, and, for SAC and
                         TD3, ``model_replay_buffer_{steps}_steps.pkl`` (the newest)
``tb/run_1/``            TensorBoard events: SB3's scalars, window metrics, HParams
``train_info.json``      env steps, wall time and versions of each session of the run
=======================  ===============================================================

Everything is written atomically (a temporary file in the same directory, then
:func:`os.replace`), SB3's zips included, so an interrupted run leaves no torn file; a
resumed run continues from its newest checkpoint (:func:`train` with ``resume=True``).

Every model file also carries the run's algorithm and env config as the model attribute
:data:`MODEL_META_ATTR`, so that a model found on its own still says what it flies.
"""

from __future__ import annotations

import datetime
import json
import os
import time
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from sb3_contrib import RecurrentPPO
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor

import rocket_env  # noqa: F401 -- registers RocketAttitude-v0
from agents.callbacks import (
    FlightEvalCallback,
    RunCheckpointCallback,
    WindowMetricsCallback,
    best_model_copy,
    list_checkpoints,
    replay_buffer_path,
    save_model_atomic,
)
from agents.config import (
    ENV_ID,
    RESUMABLE_FIELDS,
    EnvConfig,
    TrainConfig,
    load_config,
    save_config,
)
from agents.contrib import ARS
from agents.flightsets import validation_set
from agents.hyperparams import ARSParams, PPOParams, RecurrentPPOParams, SACParams, TD3Params
from agents.residual import ResidualGainsVecEnv
from agents.vecenv import RocketVecEnv
from rocket_env.io import atomic_open
from rocket_env.records import package_versions

__all__ = [
    "ALGORITHM_CLASSES",
    "MODEL_META_ATTR",
    "TB_RUN_NAME",
    "make_env",
    "train",
]

ALGORITHM_CLASSES: dict[str, type[BaseAlgorithm]] = {
    "ppo": PPO,
    "sac": SAC,
    "td3": TD3,
    "ars": ARS,
    "rppo": RecurrentPPO,
}
"""The stable-baselines3 (or sb3-contrib) class of each algorithm name; ``"ars"`` is
:class:`agents.contrib.ARS`, sb3-contrib's with callbacks that see each step."""

MODEL_META_ATTR = "rocket_attitude"
"""Attribute of a trained model (saved in its zip): ``{"algo", "env_id", "env"}``."""

TB_RUN_NAME = "run"
"""SB3's ``tb_log_name``: the events go to ``tb/run_1`` (a resumed run continues there)."""

_CHECKPOINT_PREFIX = "model"


def make_env(env: EnvConfig, plan: str | None = None, **extra: Any) -> gym.Env[Any, Any]:
    """``gym.make("RocketAttitude-v0", ...)`` for `env` (flying `plan` if given).

    Parameters
    ----------
    env : EnvConfig
        The env's configuration.
    plan : str, optional
        Another flight plan than ``env.plan``.
    **extra
        Further keyword arguments of the env.
    """
    return gym.make(ENV_ID, **env.make_kwargs(plan), **extra)


def _train_vec_env(env: EnvConfig, n_envs: int, seed: int) -> VecEnv:
    """The training envs: ``n_envs`` flights of the native vector env, env ``i`` seeded
    ``seed + i`` (its infos carry each flight's window metrics, for
    :class:`~agents.callbacks.WindowMetricsCallback`)."""
    vec = VecMonitor(RocketVecEnv(n_envs, flight_metrics=True, **env.make_kwargs()))
    vec.seed(seed)
    return _agent_actions(vec, env)


def _agent_actions(vec: VecEnv, env: EnvConfig) -> VecEnv:
    """`vec` taking the agent's actions: residuals of thesis-7.2's gains when
    ``env.gain_residual_octaves`` (:class:`agents.residual.ResidualGainsVecEnv`), else as
    they are."""
    if not env.gain_residual_octaves:
        return vec
    return ResidualGainsVecEnv(vec, env.gain_residual_octaves)


def _validation_env(config: TrainConfig) -> VecEnv:
    """One env per validation flight, each reset always with its flight's seed: an
    evaluation of ``len(flights)`` episodes flies each flight once (SB3's
    ``evaluate_policy`` shares the episodes out evenly over the envs)."""
    flights = validation_set(config.env, config.eval.flights)
    vec = DummyVecEnv(
        [lambda f=f: Monitor(f.make_env(config.env)) for f in flights]  # type: ignore[misc]
    )
    return _agent_actions(vec, config.env)


def _new_model(config: TrainConfig, env: VecEnv, tb_dir: Path) -> BaseAlgorithm:
    hp = config.hyperparams
    common: dict[str, Any] = {
        "env": env,
        "seed": config.seed,
        "device": "cpu",
        "verbose": config.verbose,
        "tensorboard_log": str(tb_dir),
    }
    if isinstance(hp, ARSParams):
        return ARS(
            "LinearPolicy" if hp.policy == "linear" else "MlpPolicy",
            n_delta=hp.n_delta,
            n_top=hp.top,
            learning_rate=hp.learning_rate,
            delta_std=hp.delta_std,
            zero_policy=hp.zero_policy,
            n_eval_episodes=hp.n_eval_episodes,
            policy_kwargs=None if hp.policy == "linear" else {"net_arch": list(hp.net_arch)},
            **common,
        )
    if isinstance(hp, PPOParams):  # PPO, and recurrent PPO: PPO's fields and an LSTM's
        policy_kwargs: dict[str, Any] = {
            "net_arch": list(hp.net_arch),
            "log_std_init": hp.log_std_init,
        }
        recurrent = isinstance(hp, RecurrentPPOParams)
        if isinstance(hp, RecurrentPPOParams):
            policy_kwargs.update(
                lstm_hidden_size=hp.lstm_hidden_size,
                n_lstm_layers=hp.n_lstm_layers,
                shared_lstm=hp.shared_lstm,
                enable_critic_lstm=hp.enable_critic_lstm,
            )
        return (RecurrentPPO if recurrent else PPO)(
            "MlpLstmPolicy" if recurrent else "MlpPolicy",
            learning_rate=(
                LinearSchedule(hp.learning_rate, 0.0, 1.0)
                if hp.lr_schedule == "linear"
                else hp.learning_rate
            ),
            n_steps=hp.n_steps,
            batch_size=hp.batch_size,
            n_epochs=hp.n_epochs,
            gamma=hp.gamma,
            gae_lambda=hp.gae_lambda,
            clip_range=hp.clip_range,
            ent_coef=hp.ent_coef,
            vf_coef=hp.vf_coef,
            max_grad_norm=hp.max_grad_norm,
            policy_kwargs=policy_kwargs,
            **common,
        )
    assert isinstance(hp, (SACParams, TD3Params)), "CMA-ES trains in agents.es"
    # The replay-buffer settings SAC and TD3 share.
    off_policy: dict[str, Any] = {
        "learning_rate": hp.learning_rate,
        "buffer_size": hp.buffer_size,
        "learning_starts": hp.learning_starts,
        "batch_size": hp.batch_size,
        "tau": hp.tau,
        "gamma": hp.gamma,
        "train_freq": hp.train_freq,
        "gradient_steps": hp.gradient_steps,
    }
    if isinstance(hp, SACParams):
        return SAC(
            "MlpPolicy",
            **off_policy,
            ent_coef=hp.ent_coef,
            target_entropy=hp.target_entropy,
            policy_kwargs={"net_arch": list(hp.net_arch)},
            **common,
        )
    assert isinstance(hp, TD3Params)
    n_actions = int(np.prod(env.action_space.shape or (1,)))
    noise = (
        NormalActionNoise(np.zeros(n_actions), np.full(n_actions, hp.action_noise_sigma))
        if hp.action_noise_sigma > 0
        else None
    )
    return TD3(
        "MlpPolicy",
        **off_policy,
        policy_delay=hp.policy_delay,
        target_policy_noise=hp.target_policy_noise,
        target_noise_clip=hp.target_noise_clip,
        action_noise=noise,
        policy_kwargs={"net_arch": list(hp.net_arch)},
        **common,
    )


def _check_resumable(config: TrainConfig, out: Path) -> None:
    config_path = out / "config.json"
    if not config_path.is_file():
        raise FileNotFoundError(
            f"cannot resume: {config_path} does not exist, so {out} holds no run; "
            "train without resume=True to start one"
        )
    saved = load_config(config_path)
    diff = saved.differences(config, ignore=RESUMABLE_FIELDS)
    if diff:
        listing = "; ".join(f"{k}: saved {a!r}, given {b!r}" for k, (a, b) in diff.items())
        raise ValueError(
            f"cannot resume the run in {out} with a config that differs from its saved "
            f"{config_path.name} ({listing}); only {', '.join(RESUMABLE_FIELDS)} may change"
        )


def _resume_point(config: TrainConfig, ckpt_dir: Path) -> tuple[int, Path, Path | None] | None:
    """The newest checkpoint: (steps, model file, replay buffer file or None), or None."""
    found = list_checkpoints(ckpt_dir, _CHECKPOINT_PREFIX)
    if not found:
        return None
    steps, model_path = found[-1]
    # ARS ends at the first iteration's end at or after its budget: its final checkpoint
    # may lie past it, and is then the end of a finished run.
    if steps > config.total_timesteps and config.algo != "ars":
        raise ValueError(
            f"cannot resume with total_timesteps={config.total_timesteps}: the run already "
            f"has a checkpoint at {steps} steps ({model_path}); the budget can only grow"
        )
    buffer: Path | None = None
    if config.off_policy:
        buffer = replay_buffer_path(ckpt_dir, steps, _CHECKPOINT_PREFIX)
        if not buffer.is_file():
            raise ValueError(
                f"cannot resume {config.algo.upper()} from {model_path}: its replay buffer "
                f"{buffer.name} is missing, and resuming without it would lose the "
                "experience collected so far"
            )
    return steps, model_path, buffer


def _load_checkpoint(
    config: TrainConfig,
    point: tuple[int, Path, Path | None],
    env: VecEnv,
    tb_dir: Path,
) -> BaseAlgorithm:
    steps, model_path, buffer = point
    cls = ALGORITHM_CLASSES[config.algo]
    try:
        model = cls.load(
            model_path,
            env=env,
            device="cpu",
            tensorboard_log=str(tb_dir),
            verbose=config.verbose,
        )
        if buffer is not None:
            assert isinstance(model, OffPolicyAlgorithm)
            model.load_replay_buffer(buffer)
    except Exception as exc:  # any failure to read the files: name them
        raise ValueError(
            f"cannot resume from checkpoint {model_path}"
            + (f" and replay buffer {buffer}" if buffer is not None else "")
            + f": {type(exc).__name__}: {exc}"
        ) from exc
    if model.num_timesteps != steps:
        raise ValueError(
            f"checkpoint {model_path} holds {model.num_timesteps} steps, its name says {steps}"
        )
    return model


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


class _TrainInfo:
    """``train_info.json``: written at the start, at each checkpoint and at the end."""

    def __init__(self, path: Path, config: TrainConfig, resumed_from: str | None, start: int):
        self.path = path
        self.config = config
        self.sessions: list[dict[str, Any]] = []
        if resumed_from is not None and path.is_file():
            try:
                self.sessions = list(json.loads(path.read_text(encoding="utf-8"))["sessions"])
            except (ValueError, KeyError, TypeError):
                self.sessions = []  # unreadable: the record starts again, the run does not
        self._t0 = time.perf_counter()
        self.session: dict[str, Any] = {
            "started_utc": _now(),
            "resumed_from": resumed_from,
            "start_timesteps": start,
            "end_timesteps": start,
            "wall_time_s": 0.0,
            "finished": False,
            "versions": package_versions(),
        }
        self.sessions.append(self.session)
        self.extra: dict[str, Any] = {}  # further entries of the record (ES: flown_steps)

    def update(self, num_timesteps: int, finished: bool = False) -> None:
        self.session["end_timesteps"] = int(num_timesteps)
        self.session["wall_time_s"] = round(time.perf_counter() - self._t0, 3)
        self.session["finished"] = finished
        if finished:
            self.session["finished_utc"] = _now()
        record = {
            "algo": self.config.algo,
            "action_mode": self.config.action_mode,
            "total_timesteps": self.config.total_timesteps,
            "env_steps": int(num_timesteps),
            "wall_time_s": round(sum(s["wall_time_s"] for s in self.sessions), 3),
            "finished": finished,
            "device": "cpu",
            "torch_threads": self.config.torch_threads,
            "n_envs": self.config.n_envs,
            "sessions": self.sessions,
            "versions": package_versions(),
            **self.extra,
        }
        with atomic_open(self.path) as f:
            json.dump(record, f, indent=2, allow_nan=False)
            f.write("\n")


def _read_history(path: Path, upto: int | None = None) -> list[dict[str, Any]]:
    """The entries of the evaluation history at `path` (``evaluations.json``): none if it is
    missing or unreadable; with `upto`, only those of at most `upto` steps
    (``num_timesteps``), so that a run resumed from its checkpoint at `upto` steps drops the
    evaluations flown after that checkpoint, which it flies again."""
    if not path.is_file():
        return []
    try:
        history = json.loads(path.read_text(encoding="utf-8"))["evaluations"]
    except (ValueError, KeyError, TypeError):
        return []
    entries = [h for h in history if isinstance(h, dict)]
    if upto is None:
        return entries
    return [
        h for h in entries if isinstance(h.get("num_timesteps"), int) and h["num_timesteps"] <= upto
    ]


def train(
    config: TrainConfig,
    out_dir: str | os.PathLike[str],
    resume: bool = False,
    after_eval: BaseCallback | None = None,
    workers: int = 1,
) -> Path:
    """Train `config`'s agent into `out_dir` and return `out_dir` as a path.

    Parameters
    ----------
    config : TrainConfig
        The run.
    out_dir : str or os.PathLike
        Run directory (created). It must not hold a run already, unless `resume`.
    resume : bool, optional
        Continue the interrupted (or finished) run in `out_dir` from its newest checkpoint,
        with its replay buffer for SAC and TD3, and step count, evaluation history (up to
        the checkpoint: later evaluations are flown again), best model, TensorBoard run and
        session record carried on, until the total reaches
        ``config.total_timesteps``. `config` must equal the saved config except in
        :data:`~agents.config.RESUMABLE_FIELDS`; raising ``total_timesteps`` extends a run.
        A run interrupted before its first checkpoint starts again from scratch.
        ``best_model.zip`` is put back to the checkpoint's copy, the best of the evaluations
        kept, or removed when no evaluation is kept (a run checkpointed before such copies
        were kept goes on with the one it has).
    after_eval : stable_baselines3.common.callbacks.BaseCallback, optional
        Called after every evaluation on the validation set, as ``EvalCallback``'s
        ``callback_after_eval`` (its ``parent.last_mean_reward`` is the validation mean
        return); returning False ends training there, and the run is saved as usual.
        SB3 algorithms only (``agents.tune`` prunes trials with it).
    workers : int, optional
        CMA-ES only: processes that fly a generation's training batches
        (:func:`agents.es.train`); the same search for any value. Default 1.

    Returns
    -------
    pathlib.Path
        The run directory (see the module's table of files).

    Raises
    ------
    TypeError
        If `config` is not a :class:`~agents.config.TrainConfig`.
    FileExistsError
        If `out_dir` already holds a run (``config.json``) and `resume` is False.
    FileNotFoundError
        If `resume` is True and `out_dir` holds no run.
    ValueError
        If `resume` is True and `config` differs from the saved one (naming the fields), the
        newest checkpoint is beyond ``total_timesteps``, or a checkpoint cannot be read.

    Notes
    -----
    A resumed run is not bit-identical to an uninterrupted one: SB3 reseeds its random
    generators from ``config.seed`` on loading, and the interrupted flight starts again.
    """
    if not isinstance(config, TrainConfig):
        raise TypeError(f"config must be a TrainConfig, got {type(config).__name__}")
    if config.algo == "cma":  # evolution strategies: their own loop, the same run directory
        from agents import es

        if after_eval is not None:
            raise ValueError("after_eval is for SB3 algorithms; CMA-ES validates in its own loop")
        return es.train(config, out_dir, resume=resume, workers=workers)
    if workers != 1:
        raise ValueError(
            f"workers={workers!r} is for CMA-ES (algo='cma'); {config.algo.upper()} steps its "
            "envs in this process (n_envs batches them)"
        )
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"out_dir {out} exists and is not a directory")
    config_path = out / "config.json"
    ckpt_dir = out / "checkpoints"
    tb_dir = out / "tb"
    if resume:
        _check_resumable(config, out)
        point = _resume_point(config, ckpt_dir)
    else:
        if config_path.exists():
            raise FileExistsError(
                f"{out} already holds a run ({config_path.name}); pass resume=True to "
                "continue it, or choose another out_dir"
            )
        point = None
    out.mkdir(parents=True, exist_ok=True)
    ckpt_dir.mkdir(exist_ok=True)
    save_config(config, config_path)

    previous_threads = torch.get_num_threads()
    torch.set_num_threads(config.torch_threads)
    train_env = _train_vec_env(config.env, config.n_envs, config.seed)
    # The evaluations fly the validation set, drawn like the training env's flights from
    # seeds of their own, the same flights at every evaluation (EvalConfig): best_model.zip
    # is chosen on flights neither trained on nor tested on.
    eval_env = _validation_env(config)
    try:
        if point is None:
            model = _new_model(config, train_env, tb_dir)
        else:
            model = _load_checkpoint(config, point, train_env, tb_dir)
        setattr(
            model,
            MODEL_META_ATTR,
            {"algo": config.algo, "env_id": ENV_ID, "env": config.env.to_dict()},
        )
        start = int(model.num_timesteps)
        kept = _read_history(out / "evaluations.json", upto=start) if point else []
        kept_best = best_model_copy(ckpt_dir, start, _CHECKPOINT_PREFIX)
        if point is not None and kept_best.exists():  # the best of the evaluations kept
            with atomic_open(out / "best_model.zip", "wb") as f:
                f.write(kept_best.read_bytes())
        elif point is not None and not kept:  # no evaluation kept: no best model yet
            (out / "best_model.zip").unlink(missing_ok=True)
        info = _TrainInfo(
            out / "train_info.json",
            config,
            None if point is None else str(point[1].relative_to(out)),
            start,
        )
        info.update(start)
        remaining = config.total_timesteps - start
        if remaining > 0:
            callbacks = CallbackList(
                [
                    WindowMetricsCallback(config.hparams(), verbose=config.verbose),
                    FlightEvalCallback(
                        eval_env,
                        every=config.eval.freq,
                        best_model_path=out / "best_model.zip",
                        history_path=out / "evaluations.json",
                        n_eval_episodes=eval_env.num_envs,
                        # the evaluations past the checkpoint are flown again: dropped
                        history=kept,
                        callback_after_eval=after_eval,
                        verbose=config.verbose,
                    ),
                    # after the evaluations: a checkpoint at a step that is also an
                    # evaluation's keeps that evaluation's best model (best_model_path), as
                    # the history a resume from it keeps (_read_history's upto) holds it
                    RunCheckpointCallback(
                        config.checkpoint_freq,
                        str(ckpt_dir),
                        name_prefix=_CHECKPOINT_PREFIX,
                        save_replay_buffer=config.off_policy,
                        on_save=info.update,
                        best_model_path=out / "best_model.zip",
                        verbose=config.verbose,
                    ),
                ]
            )
            with warnings.catch_warnings():
                # EvalCallback warns that the evaluation env (one Monitor'ed single env, for
                # the flight's own metrics and a float64 return) is not of the training
                # env's type (the native vector env); that is by design.
                warnings.filterwarnings("ignore", "Training and eval env are not of the same type")
                model.learn(
                    total_timesteps=remaining,
                    callback=callbacks,
                    log_interval=config.log_interval,
                    tb_log_name=TB_RUN_NAME,
                    reset_num_timesteps=point is None,
                    progress_bar=config.progress_bar,
                )
        save_model_atomic(model, out / "model.zip")
        if not (out / "best_model.zip").exists():
            # Only when resuming a finished run whose best model was deleted: no evaluation
            # ran, and the final model is the only candidate.
            save_model_atomic(model, out / "best_model.zip")
        # A run that after_eval stopped early is saved, but not finished.
        info.update(
            int(model.num_timesteps), finished=model.num_timesteps >= config.total_timesteps
        )
    finally:
        train_env.close()
        eval_env.close()
        torch.set_num_threads(previous_threads)
    return out
