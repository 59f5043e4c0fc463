"""Load a trained agent, fly it like a classical controller, and score the flight.

* :func:`inspect_model` reads what a model file is (algorithm, action mode, env) without
  running it, from the ``config.json`` of its run and from the file itself, and checks that
  the two agree.
* :func:`load_model` loads it, refusing a missing, corrupt or mismatched file with an error
  that names the file and the problem.
* :class:`ModelPolicy` makes a model a :class:`baselines.Policy`, so that
  :func:`baselines.run_episode` flies it exactly as it flies a gain schedule; a recurrent
  PPO policy keeps its LSTM state from step to step, restarted at each flight's start.
* :func:`evaluate` writes ``metrics.json``, ``trajectory.csv`` and ``flight.png`` as
  ``rocket-attitude simulate`` does for a classical controller.

The files are written by :mod:`rocket_env.records` and the figure by :mod:`rocket_env.figures`,
as for a classical controller.
"""

from __future__ import annotations

import dataclasses
import json
import zipfile
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium.wrappers import RecordEpisodeStatistics
from sb3_contrib import RecurrentPPO
from stable_baselines3.common.base_class import BaseAlgorithm

from agents import es
from agents.config import ACTION_MODES, ENV_ID, EnvConfig, load_config
from agents.pretrained import resolve
from agents.residual import residual_to_action
from agents.train import ALGORITHM_CLASSES, MODEL_META_ATTR, make_env
from baselines.rollout import run_episode
from rocket_env.env import CONTROL_PERIOD_S, RocketAttitudeEnv
from rocket_env.fields import check_choice, check_int
from rocket_env.params import RocketParams
from rocket_env.plans import PLANS
from rocket_env.randomization import evaluation_flights
from rocket_env.records import flight_summary, package_versions, write_json, write_trajectory_csv

Model = BaseAlgorithm | es.ESModel
"""A trained model: a stable-baselines3 algorithm or an ES policy (:class:`agents.es.ESModel`)."""

__all__ = [
    "Model",
    "ModelInfo",
    "ModelPolicy",
    "evaluate",
    "inspect_model",
    "load_model",
    "model_env_config",
]

"""Columns of ``trajectory.csv``: degrees, feet, seconds, lbf/ft^2."""


@dataclass(frozen=True)
class ModelInfo:
    """What a model file is.

    Attributes
    ----------
    path : pathlib.Path
        The model file.
    algo : {"ppo", "sac", "td3", "ars", "rppo", "cma"}
        Its algorithm.
    env : EnvConfig
        The env it was trained on (its action mode is ``env.action_mode``).
    config_path : pathlib.Path or None
        The run's ``config.json`` it was found beside, if any.
    """

    path: Path
    algo: str
    env: EnvConfig
    config_path: Path | None

    @property
    def action_mode(self) -> str:
        """The action mode the model's actions are meant for."""
        return self.env.action_mode

    @property
    def flight_env(self) -> EnvConfig:
        """The env to fly the model in: :attr:`env` without its training conditions
        (:meth:`~agents.config.EnvConfig.flight`)."""
        return self.env.flight()


def _config_beside(path: Path) -> Path | None:
    """The run's ``config.json``: beside the model, or one up for ``checkpoints/``."""
    candidates = [path.parent / "config.json"]
    if path.parent.name == "checkpoints":
        candidates.append(path.parent.parent / "config.json")
    return next((c for c in candidates if c.is_file()), None)


def _read_zip_data(path: Path) -> dict[str, Any]:
    """The ``data`` entry (JSON) of an SB3 model zip, after checking every member's CRC."""
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
            if "data" not in names or "policy.pth" not in names:
                raise ValueError(
                    f"model file {path} is a zip archive but not a stable-baselines3 model "
                    "(no 'data' or 'policy.pth' entry)"
                )
            damaged = archive.testzip()
            if damaged is not None:
                raise ValueError(f"model file {path} is corrupt: entry {damaged!r} fails its CRC")
            raw = archive.read("data")
    except (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError) as exc:
        raise ValueError(
            f"model file {path} is not a readable zip archive (corrupt or truncated?): {exc}"
        ) from exc
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"model file {path} is corrupt: its 'data' entry is not JSON") from exc
    if not isinstance(data, dict):
        raise ValueError(f"model file {path} is corrupt: its 'data' entry is not a JSON object")
    return data


def _algo_of(path: Path, data: Mapping[str, Any]) -> str:
    policy = data.get("policy_class")
    module = policy.get("__module__", "") if isinstance(policy, Mapping) else ""
    if module.startswith("stable_baselines3.sac."):
        return "sac"
    if module.startswith("stable_baselines3.td3."):
        return "td3"
    if module.startswith("sb3_contrib.ars."):
        return "ars"
    if module.startswith("sb3_contrib.common.recurrent."):  # RecurrentPPO's LSTM policies
        return "rppo"
    if "clip_range" in data and "n_epochs" in data:  # ActorCriticPolicy is PPO's and A2C's
        return "ppo"
    raise ValueError(
        f"model file {path} is a stable-baselines3 model of none of PPO, SAC, TD3, ARS, "
        f"recurrent PPO (policy from {module or 'an unknown module'})"
    )


def inspect_model(path: str | Path, *, action_mode: str | None = None) -> ModelInfo:
    """Tell what the model file at `path` is, without loading its networks.

    The algorithm comes from the run's ``config.json`` beside the file (or beside its
    ``checkpoints/`` folder) or else from the file; the env from the config or from the
    file's :data:`~agents.train.MODEL_META_ATTR`. Where both exist they must agree.

    Parameters
    ----------
    path : str or pathlib.Path
        The model file (``model.zip``, ``best_model.zip``, a checkpoint), or
        ``"pretrained:NAME"`` for a pretrained model (:mod:`agents.pretrained`).
    action_mode : {"gain", "flap"}, optional
        The action mode the caller means to fly. Required for a model that does not say its
        own (trained outside :func:`agents.train.train`); checked against it otherwise.

    Returns
    -------
    ModelInfo

    Raises
    ------
    FileNotFoundError
        If `path` does not exist.
    ValueError
        If `path` names an unknown pretrained model, or the file is not a readable SB3
        model (corrupt, truncated, not a zip), is of
        another algorithm, disagrees with its ``config.json``, or was trained in another
        action mode than `action_mode`; or if its action mode cannot be told.
    """
    p = resolve(path)
    if not p.is_file():
        raise FileNotFoundError(f"model file {p} does not exist")
    if action_mode is not None:
        check_choice("action_mode", action_mode, ACTION_MODES)
    meta: Any
    if es.is_es_file(p):  # an ES model (agents.es): its own zip format
        meta = es.read_meta(p)
        algo = "cma"
    else:
        data = _read_zip_data(p)
        algo = _algo_of(p, data)
        meta = data.get(MODEL_META_ATTR)
    env: EnvConfig | None = None
    if isinstance(meta, Mapping):
        if meta.get("algo") != algo:
            raise ValueError(
                f"model file {p} is corrupt: it says algo={meta.get('algo')!r} but holds a "
                f"{algo.upper()} model"
            )
        try:
            env = EnvConfig.from_dict(meta.get("env", {}))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"model file {p} holds an invalid env config: {exc}") from exc
    config_path = _config_beside(p)
    if config_path is not None:
        config = load_config(config_path)
        if config.algo != algo:
            raise ValueError(
                f"model file {p} is a {algo.upper()} model, but its run's {config_path} is "
                f"for {config.algo.upper()}: the file does not belong to that run"
            )
        if env is not None and env != config.env:
            raise ValueError(
                f"model file {p} was trained on {env}, but its run's {config_path} says "
                f"{config.env}: the file does not belong to that run"
            )
        env = config.env
    if env is None:
        if action_mode is None:
            raise ValueError(
                f"model file {p} does not say which action mode it was trained in and has "
                "no config.json beside it; pass action_mode='gain' or 'flap'"
            )
        env = EnvConfig(action_mode=action_mode)
    elif action_mode is not None and action_mode != env.action_mode:
        raise ValueError(
            f"model file {p} was trained in action_mode={env.action_mode!r}, "
            f"not {action_mode!r}: its actions would be misread"
        )
    return ModelInfo(path=p, algo=algo, env=env, config_path=config_path)


def load_model(path: str | Path, *, action_mode: str | None = None) -> Model:
    """Load a trained model for prediction on the CPU, after :func:`inspect_model`'s checks.

    The loaded model carries :data:`~agents.train.MODEL_META_ATTR` (algorithm and env), so
    that ``ModelPolicy(load_model(path))`` knows its action mode.

    Parameters
    ----------
    path : str or pathlib.Path
        The model file, or ``"pretrained:NAME"`` (:mod:`agents.pretrained`).
    action_mode : {"gain", "flap"}, optional
        As for :func:`inspect_model`.

    Returns
    -------
    Model
        The PPO, SAC, TD3, ARS or recurrent PPO model (without a replay buffer or env), or
        the ES policy (:class:`agents.es.ESModel`) of a CMA-ES run.

    Raises
    ------
    FileNotFoundError
        If `path` does not exist.
    ValueError
        For a corrupt or mismatched file (see :func:`inspect_model`), one that SB3 cannot
        load, or one whose observation or action space is not ``RocketAttitude-v0``'s.
    """
    return _load(path, action_mode)[0]


def model_env_config(model: Model, *, training: bool = False) -> EnvConfig:
    """The env to fly a model from :func:`load_model` (or :func:`agents.train.train`) in:
    ``agents.train.make_env(model_env_config(model), plan)`` has the action mode and the
    observation the model expects (``error_integral``, for one).

    Parameters
    ----------
    model : Model
        The model.
    training : bool, optional
        Return the env it was trained on, training conditions (``randomize``,
        ``disturbances``, ``fault``) included. Default False: that env's
        :meth:`~agents.config.EnvConfig.flight`, the agent's interface on the nominal
        flight, to which a caller adds the rockets, disturbances or faults it means to fly.

    Raises
    ------
    ValueError
        If the model carries no env (:data:`~agents.train.MODEL_META_ATTR`).
    """
    meta = getattr(model, MODEL_META_ATTR, None)
    if not (isinstance(meta, Mapping) and isinstance(meta.get("env"), Mapping)):
        raise ValueError("the model does not say which env it was trained on")
    env = EnvConfig.from_dict(meta["env"])
    return env if training else env.flight()


def _load(path: str | Path, action_mode: str | None) -> tuple[Model, ModelInfo]:
    info = inspect_model(path, action_mode=action_mode)
    model: Model
    try:
        if info.algo == "cma":
            model = es.load_model(info.path)
            if model.env != info.env:
                raise ValueError(f"it was trained on {model.env}, its run says {info.env}")
        else:
            model = ALGORITHM_CLASSES[info.algo].load(info.path, device="cpu")
    except Exception as exc:  # SB3 raises many kinds; name the file and keep the cause
        raise ValueError(
            f"model file {info.path} could not be loaded as a {info.algo.upper()} model: "
            f"{type(exc).__name__}: {exc}"
        ) from exc
    env = make_env(info.flight_env)
    try:
        for what, theirs, ours in (
            ("observation", model.observation_space, env.observation_space),
            ("action", model.action_space, env.action_space),
        ):
            if theirs != ours:
                raise ValueError(
                    f"model file {info.path} was trained on the {what} space {theirs}, but "
                    f"{ENV_ID} has {ours}: it is not a model of this env"
                )
    finally:
        env.close()
    setattr(
        model, MODEL_META_ATTR, {"algo": info.algo, "env_id": ENV_ID, "env": info.env.to_dict()}
    )
    return model, info


class ModelPolicy:
    """A trained SB3 model as a :class:`baselines.Policy`, for :func:`baselines.run_episode`.

    A recurrent PPO policy is called as SB3's ``evaluate_policy`` calls it: with the LSTM
    state its previous call returned and ``episode_start`` True on the first step after
    :meth:`reset` (which restarts the state at zero), False after; an ES residual on the LQR
    keeps the LQR's memory, which :meth:`reset` clears. One policy flies one flight at a
    time; :func:`baselines.run_episode` calls :meth:`reset` before each.

    Parameters
    ----------
    model : Model
        The model (from :func:`load_model`, or one being trained).
    action_mode : {"gain", "flap"}, optional
        The env action mode its actions are for. Default: the one the model carries
        (:data:`~agents.train.MODEL_META_ATTR`); required if it carries none.
    deterministic : bool, optional
        Take the policy's mean (or deterministic) action rather than sample. Default True.

    Raises
    ------
    ValueError
        If `action_mode` is not allowed, disagrees with the model's, or cannot be told.

    Examples
    --------
    >>> import gymnasium as gym
    >>> import torch
    >>> from stable_baselines3 import PPO
    >>> from baselines import run_episode
    >>> torch.set_num_threads(1)  # small networks: one thread is fastest (agents.vecenv)
    >>> env = gym.make("RocketAttitude-v0", action_mode="gain")
    >>> policy = ModelPolicy(PPO("MlpPolicy", env, seed=0, device="cpu"), action_mode="gain")
    >>> traj, metrics, infos = run_episode(env, policy, seed=0)
    >>> len(traj.time_s), sorted(metrics)
    (151, ['pitch_return', 'pitch_up', 'roll'])
    """

    def __init__(
        self, model: Model, action_mode: str | None = None, deterministic: bool = True
    ) -> None:
        meta = getattr(model, MODEL_META_ATTR, None)
        env = meta.get("env") if isinstance(meta, Mapping) else None
        trained: Mapping[str, Any] = env if isinstance(env, Mapping) else {}
        own: str | None = trained.get("action_mode")
        if action_mode is None:
            action_mode = own
        elif own is not None and own != action_mode:
            raise ValueError(
                f"the model was trained in action_mode={own!r}, not action_mode={action_mode!r}"
            )
        if action_mode is None:
            raise ValueError("the model does not say its action mode; pass action_mode=")
        check_choice("action_mode", action_mode, ACTION_MODES)
        self.model = model
        self.action_mode: str = action_mode
        self.deterministic = deterministic
        self.gain_residual_octaves = float(trained.get("gain_residual_octaves", 0.0))
        """The model's actions are residuals of thesis-7.2's gains in octaves (0: they are
        the env's actions; :mod:`agents.residual`)."""
        self.state: tuple[np.ndarray, ...] | None = None
        """The LSTM state after the last step (hidden and cell), None at a flight's start."""
        self._episode_start = True

    @property
    def recurrent(self) -> bool:
        """Whether the policy keeps a state between steps (recurrent PPO's LSTM)."""
        return isinstance(self.model, RecurrentPPO)

    def reset(self) -> None:
        """Start a new episode: the next step starts from a zero LSTM state (recurrent PPO)
        or a cleared LQR memory (an ES residual on the LQR, :meth:`agents.es.ESModel.reset`);
        the other policies keep no state."""
        self.state = None
        self._episode_start = True
        if isinstance(self.model, es.ESModel):
            self.model.reset()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The model's action for observation `obs`, as ``float32`` in ``[-1, 1]``.

        Raises
        ------
        ValueError
            If `obs` is not the shape the model observes (an env made with other options
            than the model's: fly it in ``make_env(model_env_config(model))``).
        """
        expected = self.model.observation_space.shape
        if np.shape(obs) != expected:
            raise ValueError(
                f"the model observes shape {expected}, got {np.shape(obs)}: fly it in the env "
                "it was trained on, agents.train.make_env(agents.evaluate.model_env_config(model))"
            )
        model = self.model
        if isinstance(model, RecurrentPPO):
            action, self.state = model.predict(
                obs,
                state=self.state,
                episode_start=np.array([self._episode_start]),
                deterministic=self.deterministic,
            )
            self._episode_start = False
        else:
            action, _ = model.predict(obs, deterministic=self.deterministic)
        if self.gain_residual_octaves:
            return residual_to_action(action, obs, self.gain_residual_octaves)
        return np.asarray(action, dtype=np.float32)


def _changed_fields(params: Any, nominal: Any) -> dict[str, Any]:
    """The fields of dataclass `params` that differ from `nominal`'s, JSON-friendly."""
    return {
        f.name: getattr(params, f.name)
        for f in dataclasses.fields(params)
        if getattr(params, f.name) != getattr(nominal, f.name)
        and isinstance(getattr(params, f.name), (bool, int, float, str))
    }


def evaluate(
    model_path: str | Path,
    plan: str,
    episodes: int,
    out_dir: str | Path,
    randomize: bool = False,
    *,
    seed: int = 0,
    action_mode: str | None = None,
) -> dict[str, Any]:
    """Fly a trained model on `plan` with deterministic actions and write its results.

    The model flies its env's :meth:`~agents.config.EnvConfig.flight` (its action mode,
    observation and reward weights) on the flights asked for here: the nominal rocket, or
    the fixed randomised set with `randomize`; never the training conditions
    (``randomize``, ``disturbances``, ``fault`` of its config), which ``metrics.json``
    records under ``env.trained_on``.

    Writes into `out_dir` (created), atomically, the files of ``rocket-attitude simulate``:
    ``metrics.json`` (the returned record), ``trajectory.csv`` and ``flight.png`` of the first
    episode.

    Parameters
    ----------
    model_path : str or pathlib.Path
        The model file, or ``"pretrained:NAME"`` (:mod:`agents.pretrained`); its algorithm
        and env come from the run's ``config.json`` beside it, or from the file
        (:func:`inspect_model`).
    plan : {"ramped", "stepped", "random"}
        The flight plan to fly (it may differ from the one trained on); ``"random"``: each
        episode flies the plan its reset draws from its seed (``docs/flight-plans.md``).
    episodes : int
        Episodes to fly, >= 1, reset with seeds ``seed, seed + 1, ...``. On the nominal
        flight every episode is the same.
    out_dir : str or pathlib.Path
        Output directory.
    randomize : bool, optional
        Fly the benchmark's fixed set of randomised rockets,
        ``rocket_env.randomization.evaluation_flights(episodes, seed)``: episode ``i`` flies
        rocket ``i``. Default False, the nominal rocket every episode.
    seed : int, optional
        Seed of the first episode's ``reset`` and of the randomised set. Default 0.
    action_mode : {"gain", "flap"}, optional
        Checked against the model's (see :func:`inspect_model`).

    Returns
    -------
    dict
        The ``metrics.json`` record: ``model``, ``algo``, ``action_mode``, ``plan``,
        ``episodes``, ``seed``, ``randomize``, ``env``; of the first episode
        ``flight_plan`` (the plan flown, ``FlightPlan.as_dict()``), ``lost_control``,
        ``lost_control_time_s`` (the env's final info), ``window_definitions`` and
        ``windows`` (per window ``WindowMetrics.as_dict()``); of every episode
        ``episode_returns``, ``episode_windows``, ``episode_lost_control``,
        ``episode_lost_control_time_s``, ``episode_flight_plans`` and ``episode_params``
        (the fields of each episode's rocket that differ from the thesis's; empty on the
        nominal flight); ``versions``.

    Raises
    ------
    FileNotFoundError
        If the model file does not exist.
    ValueError
        If the model file is corrupt or mismatched (see :func:`load_model`), or `plan`,
        `episodes` or `seed` is not allowed.
    NotADirectoryError
        If `out_dir` exists and is not a directory.
    """
    check_choice("plan", plan, (*PLANS, "random"))
    check_int("episodes", episodes, 1, 10_000)
    check_int("seed", seed, 0, 2**32 - 1 - episodes)  # the episodes' seeds, seed + i, are 32-bit
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"out_dir {out} exists and is not a directory")
    # One env per episode: the nominal rocket, or rocket i of the fixed randomised set.
    rockets = list(evaluation_flights(episodes, seed)) if randomize else [None] * episodes

    model, info = _load(model_path, action_mode)
    policy = ModelPolicy(model)
    flights = []
    plans = []
    facts: dict[str, Any] = {}
    for i, rocket in enumerate(rockets):
        extra = {} if rocket is None else {"params": rocket}
        # The flight's conditions are evaluate's, never the training ones (EnvConfig.flight).
        env = RecordEpisodeStatistics(make_env(info.flight_env, plan, **extra))
        try:
            flights.append(run_episode(env, policy, seed=seed + i))
            base = env.unwrapped
            assert isinstance(base, RocketAttitudeEnv)
            plans.append(base.flight_plan)
            if i == 0:  # the flight of trajectory.csv and flight.png
                facts = {
                    "steps": base.n_steps,
                    "apogee_time_s": base.profile.apogee_time_s,
                    "burnout_time_s": base.profile.burnout_time_s,
                    "flap_limit_deg": base.params.flap_limit_deg,
                }
        finally:
            env.close()

    traj, metrics, infos = flights[0]
    record: dict[str, Any] = {
        "model": str(info.path),
        "algo": info.algo,
        "action_mode": info.action_mode,
        "plan": plan,
        "episodes": episodes,
        "seed": seed,
        "randomize": randomize,
        "deterministic": True,
        "env": {
            "id": ENV_ID,
            "action_mode": info.action_mode,
            "control_period_s": CONTROL_PERIOD_S,
            **facts,
            "config": info.flight_env.to_dict(),
            "trained_on": info.env.to_dict(),
        },
        **flight_summary(plans[0], metrics, infos[-1]),
        "windows": {name: m.as_dict() for name, m in metrics.items()},
        "episode_returns": [float(f[2][-1]["episode"]["r"]) for f in flights],
        "episode_windows": [{n: m.as_dict() for n, m in f[1].items()} for f in flights],
        "episode_lost_control": [bool(f[2][-1]["lost_control"]) for f in flights],
        "episode_lost_control_time_s": [f[2][-1]["lost_control_time_s"] for f in flights],
        "episode_flight_plans": [p.as_dict() for p in plans],
        "episode_params": [
            {} if rocket is None else _changed_fields(rocket, RocketParams()) for rocket in rockets
        ],
        "versions": package_versions(),
    }
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "metrics.json", record)
    write_trajectory_csv(out / "trajectory.csv", traj, infos)

    # until the figure code moves down a layer.
    from rocket_env.figures import flight_figure, save_png

    fig = flight_figure(
        traj,
        title=f"{info.algo.upper()} agent ({info.action_mode} mode), {plan} flight plan",
        flap_limit_deg=facts["flap_limit_deg"],
        windows=plans[0].windows,
        metrics=metrics,
        burnout_s=facts["burnout_time_s"],
    )
    save_png(fig, out / "flight.png")
    return record
