"""Evolution strategies: CMA-ES over a policy's weights, each generation one vector-env batch.

``rocket-attitude train --algo cma`` (:func:`train`) searches the weights of a small policy
(:class:`~agents.hyperparams.CMAParams`: linear, scheduled linear or a torch MLP, in flap or gain
mode) with the CMA-ES of the ``cmaes`` library. Every generation flies the whole population
on every training flight at once: per plan one ``RocketAttitudeVectorEnv`` of
``population × rockets`` envs (env ``p · R + r`` flies candidate ``p`` on rocket ``r``),
stepped as one array, each candidate's actions computed for all its flights in one call.

The objective (lower is better) asks each candidate to beat the thesis's Table 7.2
controller (``thesis-7.2``, flown once on the same flights): per flight and window,
the hinge of how much worse than thesis-7.2 it is on overshoot, settling time and
steady-state error, with a small margin, plus a small share of its IAE, and with
``CMAParams.lost_penalty`` a cost for a flight on which it loses control
(``docs/learners.md`` gives the formula). Validation never counts a flight that lost control
as beaten. The window metrics of the objective are computed
for the whole batch at once (:func:`agents.es_flights.batch_window_metrics`, the definitions of
``rocket_env.metrics.window_metrics``, which ``tests/test_es.py`` checks it against).

This module holds the model and its file, the search and the run; the policy families are
:mod:`agents.es_policies`, the flights and the objective :mod:`agents.es_flights`.

The run directory is that of the SB3 agents (:mod:`agents.train`):

=======================  ===============================================================
file                     content
=======================  ===============================================================
``config.json``          the config (``algo="cma"``), its format tag and the versions
``model.zip``            the search's final mean (the format of :func:`save_model`)
``best_model.zip``       the mean that beat thesis-7.2 on the most validation flights,
                         control kept (ties: the lower validation objective); with
                         ``CMAParams.select_on="objective"``, the lowest objective
``evaluations.json``     every validation: steps, generation, flights beaten and lost,
                         objective
``checkpoints/``         ``model_{steps}_steps.zip`` and ``es_state_{steps}_steps.pkl``
                         (the CMA state, pickled, and the run's counters)
``tb/run_1/``            TensorBoard scalars (``torch.utils.tensorboard``)
``train_info.json``      env steps, wall time and versions of each session of the run
=======================  ===============================================================

A step count is in the budget's unit: a generation counts ``population × flights × 150``
steps (each flight as long as the nominal flight); ``train_info.json`` also records the
steps actually flown (``flown_steps``).
"""

from __future__ import annotations

import copy
import json
import math
import os
import pickle
import time
import zipfile
import zlib
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from cmaes import CMA
from gymnasium import spaces

from agents.config import EnvConfig, TrainConfig, save_config
from agents.es_flights import (
    _Batch,
    _beaten,
    _exact,
    _Flown,
    _objective,
    _window_arrays,
    batch_lost_share,
    fault_groups,
    training_rockets,
    training_seeds,
    validation_rockets,
    validation_seeds,
)
from agents.es_policies import Flier, make_family
from agents.hyperparams import CMAParams
from baselines.registry import make_controller
from rocket_env.env import OBS_BOUND
from rocket_env.flights import OBS_NAMES
from rocket_env.io import atomic_open
from rocket_env.metrics import (
    LossBounds,
    WindowMetrics,
    beats,
    lost_control_time,
    worse_metrics,
)
from rocket_env.params import RocketParams

__all__ = [
    "ESModel",
    "MODEL_FORMAT",
    "REFERENCE",
    "beaten_flights",
    "load_model",
    "save_model",
    "train",
    "validation_beaten",
]

MODEL_FORMAT = "rocket-attitude/es-model/1"
"""The ``format`` tag of an ES model file's ``model.json`` entry."""
REFERENCE = "thesis-7.2"
"""The controller the objective and the validation compare with."""

_META = "model.json"
_WEIGHTS = "weights.npy"
_CHECKPOINT_PREFIX = "model"
_STATE_PREFIX = "es_state"
_TB_RUN = "run_1"


def _obs_dim(env: EnvConfig) -> int:
    """The size of the observation a policy of the env `env` reads: the env's, with its two
    error integrals when ``error_integral`` is on."""
    return len(OBS_NAMES) + (2 if env.error_integral else 0)


# --- the model ----------------------------------------------------------------------------


class ESModel:
    """A trained ES policy: its family, weights and env, with SB3's ``predict`` interface, so
    that :class:`agents.evaluate.ModelPolicy` flies it like an SB3 model.

    Parameters
    ----------
    hyperparams : CMAParams
        The search's config (the policy's family).
    env : EnvConfig
        The env it was trained on.
    weights : numpy.ndarray
        The policy's weights ``(n_params,)``.
    num_timesteps : int, optional
        Budget steps of the search that produced it.

    Raises
    ------
    ValueError
        If `weights` is not a finite vector of the family's size.
    """

    def __init__(
        self, hyperparams: CMAParams, env: EnvConfig, weights: np.ndarray, num_timesteps: int = 0
    ) -> None:
        self.hyperparams = hyperparams
        self.env = env
        obs_dim = _obs_dim(env)
        self.family = make_family(hyperparams, obs_dim)
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (self.family.n_params,) or not np.all(np.isfinite(w)):
            raise ValueError(
                f"weights must be {self.family.n_params} finite numbers for a "
                f"{hyperparams.policy} policy on {obs_dim} observations, got shape {w.shape}"
            )
        self.weights = w
        self._flier = Flier(self.family, w[None], hyperparams.base)  # predict's
        self.num_timesteps = int(num_timesteps)
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (obs_dim,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        from agents.train import MODEL_META_ATTR  # the SB3 models' attribute, for ModelPolicy

        setattr(
            self,
            MODEL_META_ATTR,
            {"algo": "cma", "env_id": "RocketAttitude-v0", "env": env.to_dict()},
        )

    def batch_policy(self) -> Flier:
        """The policy for one batch of flights flown together (:mod:`agents.es_flights`):
        observations ``(1, F, d)`` to actions ``(1, F, 2)``, with a memory of its own."""
        return Flier(self.family, self.weights[None], self.hyperparams.base)

    def reset(self) -> None:
        """Start new flights: clear the memory of a residual on the LQR (``base="lqr"``); the
        next :meth:`predict` fixes the batch size until the next reset."""
        self._flier.reset()

    def predict(
        self, observation: np.ndarray, deterministic: bool = True
    ) -> tuple[np.ndarray, None]:
        """The action for one observation ``(d,)`` or a batch ``(n, d)`` (SB3's signature;
        the policy is deterministic either way). With ``base="lqr"`` the calls between two
        :meth:`reset` calls are one flight (or batch of flights), step by step."""
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        batch = obs[None, None] if single else obs[None]
        action = self._flier(batch)[0].astype(np.float32)
        return (action[0] if single else action), None


def save_model(model: ESModel, path: str | os.PathLike[str]) -> None:
    """Write `model` atomically as a zip: ``model.json`` (format, algorithm, env, search
    config, size) and ``weights.npy``."""
    meta = {
        "format": MODEL_FORMAT,
        "algo": "cma",
        "env_id": "RocketAttitude-v0",
        "env": model.env.to_dict(),
        "hyperparams": model.hyperparams.to_dict(),
        "n_params": model.family.n_params,
        "num_timesteps": model.num_timesteps,
    }
    with atomic_open(path, "wb") as f, zipfile.ZipFile(f, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr(_META, json.dumps(meta, indent=2))
        with z.open(_WEIGHTS, "w") as w:  # an entry of the atomically written zip
            np.lib.format.write_array(w, model.weights, allow_pickle=False)  # as np.save


def is_es_file(path: Path) -> bool:
    """Whether `path` is a zip with an ES model's ``model.json`` entry."""
    try:
        with zipfile.ZipFile(path) as z:
            return _META in z.namelist()
    except (zipfile.BadZipFile, OSError):
        return False


def read_meta(path: Path) -> dict[str, Any]:
    """The checked ``model.json`` of the ES model file at `path`.

    Raises
    ------
    ValueError
        If the file is corrupt (CRC, JSON) or not an ES model of this format.
    """
    try:
        with zipfile.ZipFile(path) as z:
            damaged = z.testzip()
            if damaged is not None:
                raise ValueError(f"model file {path} is corrupt: entry {damaged!r} fails its CRC")
            meta = json.loads(z.read(_META).decode("utf-8"))
    except (zipfile.BadZipFile, zlib.error, EOFError, KeyError) as exc:
        raise ValueError(f"model file {path} is not a readable ES model: {exc}") from exc
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"model file {path} is corrupt: its {_META} is not JSON") from exc
    if not isinstance(meta, dict) or meta.get("format") != MODEL_FORMAT:
        raise ValueError(f"model file {path} is not a {MODEL_FORMAT} file")
    if meta.get("algo") != "cma":
        raise ValueError(f"model file {path} says algo={meta.get('algo')!r}, not 'cma'")
    return meta


def load_model(path: str | os.PathLike[str]) -> ESModel:
    """Load an ES model written by :func:`save_model`.

    Raises
    ------
    FileNotFoundError
        If `path` does not exist.
    ValueError
        If it is corrupt, of another format, or its weights do not fit its policy.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"model file {p} does not exist")
    meta = read_meta(p)
    try:
        hp = CMAParams.from_dict(meta["hyperparams"])
        env = EnvConfig.from_dict(meta["env"])
        with zipfile.ZipFile(p) as z, z.open(_WEIGHTS) as f:
            weights = np.load(f, allow_pickle=False)
        return ESModel(hp, env, weights, int(meta.get("num_timesteps", 0)))
    except (KeyError, TypeError, ValueError, OSError) as exc:
        raise ValueError(f"model file {p} holds an invalid ES model: {exc}") from exc


# --- the search ---------------------------------------------------------------------------


def _batch_kwargs(env: EnvConfig) -> dict[str, Any]:
    """The env keywords of a search's batches (:class:`agents.es_flights._Batch`) for the
    training env `env`: its interface with its disturbances and fault, without
    ``randomize`` (the batches fly their own rockets) and the plan (each batch's own)."""
    kwargs = env.replace(randomize=False).make_kwargs()
    del kwargs["flight_plan"]
    return kwargs


def _with_fault(env: Mapping[str, Any], fault: str | None) -> dict[str, Any]:
    """The env keywords `env` with the actuator fault `fault` (None: as they are)."""
    return dict(env) if fault is None else {**env, "fault": fault}


def _reference(
    env: Mapping[str, Any],
) -> tuple[dict[str, Any], Callable[[np.ndarray], np.ndarray]]:
    """The env keywords and the batched policy ``(C, R, d) -> (C, R, 2)`` of thesis-7.2 (a
    gain schedule: gain mode, the plain observation) beside an agent's env keywords."""
    reference = make_controller(REFERENCE)

    def policy(obs: np.ndarray) -> np.ndarray:
        flat = np.asarray(reference(obs.reshape(-1, obs.shape[-1])))
        return flat.reshape(*obs.shape[:-1], 2)

    return {**env, "action_mode": "gain", "error_integral": False}, policy


def _group_batch(
    flights: Sequence[RocketParams],
    flight_seeds: Sequence[int],
    group: Sequence[int],
    fault: str | None,
    plan: str,
    copies: int,
    env: Mapping[str, Any],
) -> tuple[_Batch, _Flown]:
    """The batch of `copies` per flight of the fault group `group` (indices into `flights`,
    flown with `fault`; ``agents.es_flights.fault_groups``) on `plan`, and thesis-7.2 flown
    on its flights."""
    gain, ref_policy = _reference(env)
    own = [flights[i] for i in group]
    own_seeds = [flight_seeds[i] for i in group]
    batch = _Batch(own, plan, copies, _with_fault(env, fault), own_seeds)
    ref = _Batch(own, plan, 1, _with_fault(gain, fault), own_seeds).fly(ref_policy)
    return batch, ref


def _training_items(config: TrainConfig) -> list[tuple[str, list[int], str | None]]:
    """The training batches of the search `config`, in the order the objective reads them:
    one per plan and fault group, as ``(plan, rockets, fault)`` (the group's indices into
    the nominal and randomized training rockets; ``agents.es_flights.fault_groups``)."""
    hp = config.hyperparams
    assert isinstance(hp, CMAParams)
    groups = fault_groups(1 + hp.train_rockets, hp.faults)
    return [(plan, group, fault) for plan in hp.plans for group, fault in groups]


class _Training:
    """The training flights of a search, or the share of them one worker flies (items
    ``part``, ``part + parts``, ... of :func:`_training_items`), with thesis-7.2's windows
    on each, and what the candidates score on them."""

    def __init__(self, config: TrainConfig, part: int = 0, parts: int = 1) -> None:
        hp = config.hyperparams
        assert isinstance(hp, CMAParams)
        self.hp = hp
        env = _batch_kwargs(config.env)
        self.family = make_family(hp, _obs_dim(config.env))
        rockets = training_rockets(hp.train_rockets, config.seed)
        seeds = training_seeds(len(rockets), config.seed)
        self.bounds = LossBounds()  # the env's (EnvConfig has no loss bounds of its own)
        self.items: list[tuple[int, str, _Batch, dict[str, np.ndarray]]] = []
        for index, (plan, group, fault) in enumerate(_training_items(config)):
            if index % parts == part:
                batch, ref = _group_batch(rockets, seeds, group, fault, plan, hp.population, env)
                self.items.append((index, plan, batch, _window_arrays(ref)))

    def scores(self, weights: np.ndarray) -> tuple[list[tuple[int, np.ndarray, np.ndarray]], int]:
        """Each own batch's objective and flights beaten ``(P, rockets)`` for the candidates
        `weights` ``(P, n_params)``, by item index, and the env steps flown."""
        out, flown_steps = [], 0
        for index, _, batch, ref in self.items:
            flown = batch.fly(Flier(self.family, weights, self.hp.base))  # a fresh memory
            flown_steps += int(flown.steps.sum())
            m = {
                k: v.reshape(batch.copies, len(batch.rockets), -1)
                for k, v in _window_arrays(flown).items()
            }
            lost = batch_lost_share(flown.data, flown.steps, self.bounds)
            lost = lost.reshape(batch.copies, len(batch.rockets))
            cost = _objective(m, ref, lost, self.hp.lost_penalty, self.hp.iae_weight)
            out.append((index, cost, _beaten(m, ref, lost)))
        return out, flown_steps


class _Problem:
    """The training and validation flights of a run, with thesis-7.2's results on them; the
    training flights flown here (``workers=1``) or by `workers` processes
    (:class:`agents.es_workers.Workers`), the same scores either way."""

    def __init__(self, config: TrainConfig, workers: int = 1) -> None:
        from agents.es_workers import Workers

        hp = config.hyperparams
        assert isinstance(hp, CMAParams)
        self.hp = hp
        self.items = _training_items(config)
        # the workers first: they build their flights while this process builds its own
        self._workers = Workers(config, workers) if workers > 1 else None
        try:
            env = _batch_kwargs(config.env)
            self.env_kwargs = env
            self.family = make_family(hp, _obs_dim(config.env))
            valid = validation_rockets(hp.validation_rockets)
            valid_seeds = validation_seeds(hp.validation_rockets)
            self.limit = RocketParams().flap_limit_deg  # the nominal training rocket's
            self.bounds = LossBounds()  # the env's (EnvConfig has no loss bounds of its own)
            self._training = _Training(config) if self._workers is None else None
            # Each plan's validation flights: one batch per fault group, rockets in order.
            self.valid: dict[str, list[_Batch]] = {}
            self.valid_ref: dict[
                str, list[tuple[dict[str, np.ndarray], list[dict[str, WindowMetrics]]]]
            ] = {}
            for plan in hp.plans:
                self.valid[plan], self.valid_ref[plan] = [], []
                for group, fault in fault_groups(len(valid), hp.faults):
                    batch, ref = _group_batch(valid, valid_seeds, group, fault, plan, 1, env)
                    exact = [_exact(ref, i, self.limit) for i in range(len(group))]
                    self.valid[plan].append(batch)
                    self.valid_ref[plan].append((_window_arrays(ref), exact))
            if self._workers is not None:
                self._workers.wait_ready()
        except BaseException:
            self.close()
            raise
        self.flown_steps = 0
        self._sent: np.ndarray | None = None  # the candidates flying (send, receive)

    @property
    def train(self) -> dict[str, list[_Batch]]:
        """Each plan's training batches (flown in this process: ``workers=1``)."""
        if self._training is None:
            raise RuntimeError("the training batches are the workers'")
        out: dict[str, list[_Batch]] = {}
        for _, plan, batch, _ in self._training.items:
            out.setdefault(plan, []).append(batch)
        return out

    def close(self) -> None:
        """Stop the workers, if any."""
        if self._workers is not None:
            self._workers.close()

    def _policy(self, weights: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        return Flier(self.family, weights, self.hp.base)  # a fresh memory for each batch

    def send(self, weights: np.ndarray) -> None:
        """Start flying the candidates `weights` ``(P, n_params)`` on the training flights:
        the workers start at once (:meth:`receive` gathers their scores), this process's
        own batches fly in :meth:`receive`."""
        if self._workers is not None:
            self._workers.send(weights)
        self._sent = weights

    def receive(self) -> tuple[np.ndarray, np.ndarray]:
        """The scores of the candidates last sent (:meth:`scores`')."""
        weights, self._sent = self._sent, None
        if weights is None:
            raise RuntimeError("receive() without send()")
        if self._workers is not None:
            results, flown_steps = self._workers.receive()
        else:
            assert self._training is not None
            results, flown_steps = self._training.scores(weights)
        self.flown_steps += flown_steps
        by_index = {index: (costs, wins) for index, costs, wins in results}
        total = np.zeros(weights.shape[0])
        beaten = np.zeros(weights.shape[0])
        for plan in self.hp.plans:
            own = [by_index[i] for i, item in enumerate(self.items) if item[0] == plan]
            total += np.concatenate([costs for costs, _ in own], axis=1).mean(axis=1)
            beaten += np.concatenate([wins for _, wins in own], axis=1).mean(axis=1)
        return total / len(self.hp.plans), beaten / len(self.hp.plans)

    def scores(self, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Objective ``(P,)`` of each candidate on the training flights, and the share of
        them it beats thesis-7.2 on ``(P,)``: the mean over each plan's flights, then over
        the plans."""
        self.send(weights)
        return self.receive()

    def validate(self, weights: np.ndarray) -> dict[str, Any]:
        """The policy `weights` on the validation flights: flights beaten (exact metrics,
        ``rocket_env.metrics``; a flight that lost control is never beaten), flights lost,
        the objective, and its mean window metrics per plan."""
        beaten = flights = lost_flights = 0
        objective = 0.0
        windows: dict[str, dict[str, dict[str, float]]] = {}
        for plan, batches in self.valid.items():
            exact, costs = [], []
            for batch, (ref_arrays, ref_exact) in zip(batches, self.valid_ref[plan], strict=True):
                flown = batch.fly(self._policy(weights[None]))
                lost = batch_lost_share(flown.data, flown.steps, self.bounds)
                costs.append(
                    _objective(
                        _window_arrays(flown),
                        ref_arrays,
                        lost,
                        self.hp.lost_penalty,
                        self.hp.iae_weight,
                    )
                )
                mine = [_exact(flown, i, self.limit) for i in range(len(batch.rockets))]
                kept = [
                    lost_control_time(flown.trajectory(i), self.bounds) is None
                    for i in range(len(mine))
                ]
                beaten += sum(
                    k and beats(m, r) for m, r, k in zip(mine, ref_exact, kept, strict=True)
                )
                lost_flights += kept.count(False)
                exact += mine
            objective += float(np.concatenate(costs, axis=-1).mean())
            flights += len(exact)
            names = list(dict.fromkeys(name for m in exact for name in m))  # plans' windows
            windows[plan] = {
                name: {
                    key: float(np.mean([getattr(m[name], key) for m in exact if name in m]))
                    for key in ("overshoot_deg", "steady_state_error_deg", "iae_deg_s")
                }
                | {"settled": float(np.mean([m[name].settled for m in exact if name in m]))}
                for name in names
            }
        return {
            "beaten": beaten,
            "flights": flights,
            "beaten_fraction": beaten / flights,
            "lost": lost_flights,
            "objective": objective / len(self.valid),
            "windows": windows,
        }


# --- the run ------------------------------------------------------------------------------

_STATE_FORMAT = "rocket-attitude/es-state/1"


@dataclass(frozen=True)
class _Snapshot:
    """The search after a generation, kept to be validated and checkpointed while the next
    generation flies: its mean, counters and (a checkpoint due) the optimizer's state."""

    mean: np.ndarray
    steps: int
    generation: int
    flown_steps: int
    validate: bool = True
    optimizer: dict[str, Any] | None = None  # a checkpoint due: _optimizer_state's


def _optimizer_state(optimizer: CMA) -> dict[str, Any]:
    """A copy of `optimizer`'s whole state, as a checkpoint's record holds it. cmaes pickles
    (and copies) a CMA without its random generator (a fresh one on load) and with its
    covariance's upper triangle only (which rounding had left not quite symmetric): both are
    kept beside it, so that a resumed search is the run's, bit for bit."""
    return {
        "optimizer": copy.deepcopy(optimizer),
        "rng_state": optimizer._rng.get_state(),
        "covariance": optimizer._C.copy(),
    }


def _state_path(ckpt_dir: Path, steps: int) -> Path:
    return ckpt_dir / f"{_STATE_PREFIX}_{steps}_steps.pkl"


def _newest_state(config: TrainConfig, ckpt_dir: Path) -> dict[str, Any] | None:
    """The newest checkpoint's state, checked, or None if there is none."""
    found = sorted(
        (int(p.name[len(_STATE_PREFIX) + 1 : -len("_steps.pkl")]), p)
        for p in ckpt_dir.glob(f"{_STATE_PREFIX}_*_steps.pkl")
        if p.name[len(_STATE_PREFIX) + 1 : -len("_steps.pkl")].isdigit()
    )
    if not found:
        return None
    steps, path = found[-1]
    try:
        with path.open("rb") as f:
            state = pickle.load(f)
    except Exception as exc:  # a torn or foreign pickle: name the file
        raise ValueError(f"cannot resume from {path}: {type(exc).__name__}: {exc}") from exc
    if not isinstance(state, dict) or state.get("format") != _STATE_FORMAT:
        raise ValueError(f"cannot resume from {path}: it is not a {_STATE_FORMAT} file")
    if state["steps"] != steps:
        raise ValueError(f"checkpoint {path} holds {state['steps']} steps, its name says {steps}")
    if steps > config.total_timesteps:
        raise ValueError(
            f"cannot resume with total_timesteps={config.total_timesteps}: the run already "
            f"has a checkpoint at {steps} steps ({path}); the budget can only grow"
        )
    state["path"] = path
    return state


def train(
    config: TrainConfig,
    out_dir: str | os.PathLike[str],
    resume: bool = False,
    workers: int = 1,
) -> Path:
    """Run the CMA-ES search of `config` (``algo="cma"``) into `out_dir` (see the module's
    table of files); :func:`agents.train.train` calls this for ``"cma"``.

    Parameters
    ----------
    config : TrainConfig
        The run; ``config.hyperparams`` is a :class:`~agents.hyperparams.CMAParams`.
    out_dir : str or os.PathLike
        Run directory (created). It must not hold a run already, unless `resume`.
    resume : bool, optional
        Continue the run in `out_dir` from its newest checkpoint (the CMA state, the
        generation, the best validation so far) to ``config.total_timesteps``. The resumed
        search is the uninterrupted one: the same candidates, the same model, the same
        ``evaluations.json`` (the validations written after the checkpoint, by generations
        flown before an interrupt, are dropped from it at once and flown again).
    workers : int, optional
        Processes that fly the training batches (:mod:`agents.es_workers`), from 2 to the
        batches' count (plans × fault groups); 1, the default, flies them in this process.
        The search is the same for any value, bit for bit; recorded per session in
        ``train_info.json``.

    Returns
    -------
    pathlib.Path
        The run directory.

    Raises
    ------
    FileExistsError, FileNotFoundError, ValueError
        As :func:`agents.train.train`.
    """
    from torch.utils.tensorboard import SummaryWriter

    from agents.callbacks import write_history
    from agents.train import _check_resumable, _read_history, _TrainInfo

    hp = config.hyperparams
    if not isinstance(hp, CMAParams):
        raise TypeError(f"agents.es.train needs algo='cma', got algo={config.algo!r}")
    from agents.es_workers import check_workers

    workers = check_workers(config, workers)  # before the run directory is made
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"out_dir {out} exists and is not a directory")
    config_path, ckpt_dir, history_path = (
        out / "config.json",
        out / "checkpoints",
        out / "evaluations.json",
    )
    state: dict[str, Any] | None = None
    if resume:
        _check_resumable(config, out)
        state = _newest_state(config, ckpt_dir)
    elif config_path.exists():
        raise FileExistsError(
            f"{out} already holds a run ({config_path.name}); pass resume=True to "
            "continue it, or choose another out_dir"
        )
    out.mkdir(parents=True, exist_ok=True)
    ckpt_dir.mkdir(exist_ok=True)
    save_config(config, config_path)

    previous_threads = torch.get_num_threads()
    torch.set_num_threads(config.torch_threads)
    problem: _Problem | None = None
    try:
        problem = _Problem(config, workers)
        if state is None:
            optimizer = CMA(
                mean=problem.family.initial(config.seed),
                sigma=hp.sigma,
                population_size=hp.population,
                seed=config.seed,
            )
            steps = generation = 0
            best: tuple[float, ...] | None = None
            history: list[dict[str, Any]] = []
        else:
            optimizer = state["optimizer"]
            optimizer._rng.set_state(state["rng_state"])
            optimizer._C = state["covariance"]
            steps, generation, best = state["steps"], state["generation"], state["best"]
            problem.flown_steps = state["flown_steps"]
            # Validations written after the checkpoint (by generations flown before an
            # interrupt) are flown again from it: drop them now.
            history = _read_history(history_path, upto=steps)
            write_history(history_path, history)
        info = _TrainInfo(
            out / "train_info.json",
            config,
            None if state is None else str(Path(state["path"]).relative_to(out)),
            steps,
        )
        info.session["workers"] = workers
        info.extra["flown_steps"] = problem.flown_steps
        info.update(steps)
        # A resumed run drops the scalars logged after its checkpoint's step, not at it.
        writer = SummaryWriter(str(out / "tb" / _TB_RUN), purge_step=steps + 1 if state else None)

        def model_now() -> ESModel:
            return ESModel(hp, config.env, np.asarray(optimizer.mean), steps)

        def validate(at: _Snapshot) -> None:
            nonlocal best
            v = problem.validate(at.mean)
            key: tuple[float, ...] = (-float(v["objective"]),)  # CMAParams.select_on
            if hp.select_on == "beaten":
                key = (int(v["beaten"]), *key)
            new_best = best is None or key > best
            if new_best:
                best = key
                save_model(ESModel(hp, config.env, at.mean, at.steps), out / "best_model.zip")
            history.append(
                {"num_timesteps": at.steps, "generation": at.generation, **v, "new_best": new_best}
            )
            write_history(history_path, history)
            writer.add_scalar("eval/beaten_fraction", v["beaten_fraction"], at.steps)
            writer.add_scalar("eval/objective", v["objective"], at.steps)
            for plan, per in v["windows"].items():
                for window, metrics in per.items():
                    for key_, value in metrics.items():
                        writer.add_scalar(f"eval/{plan}/{window}/{key_}", value, at.steps)

        def checkpoint(at: _Snapshot) -> None:
            assert at.optimizer is not None
            model = ESModel(hp, config.env, at.mean, at.steps)
            save_model(model, ckpt_dir / f"{_CHECKPOINT_PREFIX}_{at.steps}_steps.zip")
            record = {
                "format": _STATE_FORMAT,
                **at.optimizer,  # optimizer, rng_state, covariance
                "steps": at.steps,
                "generation": at.generation,
                "best": best,
                "flown_steps": at.flown_steps,
            }
            with atomic_open(_state_path(ckpt_dir, at.steps), "wb") as f:
                pickle.dump(record, f)
            info.extra["flown_steps"] = at.flown_steps
            info.update(at.steps)

        def settle(at: _Snapshot) -> None:
            """The validation and checkpoint due after generation ``at.generation``."""
            if at.validate:
                validate(at)
            if at.optimizer is not None:
                checkpoint(at)

        if state is None:
            writer.add_text("config", json.dumps(config.to_dict(), indent=2), 0)
            validate(_Snapshot(np.asarray(optimizer.mean), 0, 0, 0))  # the search's baseline
        rollout = config.rollout_steps
        next_eval = (steps // config.eval.freq + 1) * config.eval.freq
        next_ckpt = (steps // config.checkpoint_freq + 1) * config.checkpoint_freq
        pending: _Snapshot | None = None  # settled while the next generation flies
        while steps < config.total_timesteps:
            t0 = time.perf_counter()
            try:
                candidates = np.stack([optimizer.ask() for _ in range(hp.population)])
                problem.send(candidates)  # the workers fly it from now
            except BaseException:  # interrupted, or a worker has ended: keep what is due
                if pending is not None:
                    settle(pending)
                raise
            settling = 0.0
            if pending is not None:
                t1 = time.perf_counter()
                settle(pending)
                pending, settling = None, time.perf_counter() - t1
            objective, beaten = problem.receive()
            optimizer.tell(list(zip(candidates, objective.tolist(), strict=True)))
            generation += 1
            steps += rollout
            best_i = int(np.argmin(objective))
            writer.add_scalar("train/objective_best", float(objective[best_i]), steps)
            writer.add_scalar("train/objective_mean", float(objective.mean()), steps)
            writer.add_scalar("train/beaten_fraction_best", float(beaten[best_i]), steps)
            writer.add_scalar("train/sigma", float(getattr(optimizer, "_sigma", math.nan)), steps)
            generation_s = time.perf_counter() - t0 - settling
            writer.add_scalar("time/generation_s", generation_s, steps)
            done = steps >= config.total_timesteps
            due_eval, due_ckpt = steps >= next_eval or done, steps >= next_ckpt or done
            if due_eval or due_ckpt:  # of the search as it is now, before the next ask
                pending = _Snapshot(
                    np.array(optimizer.mean),
                    steps,
                    generation,
                    problem.flown_steps,
                    validate=due_eval,
                    optimizer=_optimizer_state(optimizer) if due_ckpt else None,
                )
                next_eval = (steps // config.eval.freq + 1) * config.eval.freq
                next_ckpt = (steps // config.checkpoint_freq + 1) * config.checkpoint_freq
        if pending is not None:
            settle(pending)
        writer.close()
        save_model(model_now(), out / "model.zip")
        if not (out / "best_model.zip").exists():
            save_model(model_now(), out / "best_model.zip")
        info.extra["flown_steps"] = problem.flown_steps
        info.update(steps, finished=True)
    finally:
        if problem is not None:
            problem.close()
        torch.set_num_threads(previous_threads)
    return out


def _against_reference(
    model: ESModel, rockets: Sequence[RocketParams], seeds: Sequence[int], plan: str
) -> tuple[list[bool], list[bool], list[list[str]]]:
    """Per flight of `rockets` (reset with `seeds`) on `plan`, in their order: whether
    `model` beats thesis-7.2 there (exact metrics, the rule of :func:`beats`), whether
    it lost control (:func:`rocket_env.metrics.lost_control_time`) and where it is worse
    (``"window.metric"`` of :func:`rocket_env.metrics.worse_metrics`). The flights are the
    model's training env's (its disturbances and fault), the rockets dealt to its
    ``CMAParams.faults`` as its validation deals them (:func:`_group_batch` per group of
    :func:`agents.es_flights.fault_groups`, thesis-7.2 under the same fault)."""
    env = _batch_kwargs(model.env)
    limit = rockets[0].flap_limit_deg
    won, lost = [False] * len(rockets), [False] * len(rockets)
    worse: list[list[str]] = [[] for _ in rockets]
    for group, fault in fault_groups(len(rockets), model.hyperparams.faults):
        batch, ref = _group_batch(rockets, seeds, group, fault, plan, 1, env)
        mine = batch.fly(model.batch_policy())  # a fresh memory for each batch
        for j, i in enumerate(group):
            theirs, ours = _exact(ref, j, limit), _exact(mine, j, limit)
            won[i] = beats(ours, theirs)
            lost[i] = lost_control_time(mine.trajectory(j)) is not None
            worse[i] = [f"{w}.{m}" for w, m in worse_metrics(ours, theirs)]
    return won, lost, worse


def beaten_flights(
    model_path: str | os.PathLike[str],
    n: int = 32,
    plans: Sequence[str] = ("ramped", "stepped", "random"),
) -> dict[str, dict[str, int]]:
    """On how many flights the model at `model_path` beats thesis-7.2, per plan: the nominal
    flight and the benchmark's randomized set ``rocket_env.evaluation_flights(n)`` (exact
    metrics, ``rocket_env.metrics``; the rule of :func:`beats`), both flown in batches, with
    the model's training disturbances and fault. A model trained with ``CMAParams.faults``
    flies them as its validation does: the randomized set's rockets dealt in turn to healthy
    flight and to each fault (:func:`agents.es_flights.fault_groups`, rocket 0 healthy),
    thesis-7.2 under the same fault; the nominal flight flies healthy. On ``"random"``,
    flight ``i`` of the set flies the plan its reset with seed ``i`` draws (as
    ``baselines.evaluate_flights`` does; the nominal flight seed 0), scored on that plan's
    windows.

    Returns
    -------
    dict
        ``{plan: {"nominal": 0 or 1, "randomized": k, "randomized_flights": n}}``.
    """
    from rocket_env.randomization import evaluation_flights

    model = load_model(model_path)
    out: dict[str, dict[str, int]] = {}
    for plan in plans:
        counts = {}
        for name, rockets in (("nominal", [RocketParams()]), ("randomized", evaluation_flights(n))):
            won, _, _ = _against_reference(model, rockets, range(len(rockets)), plan)
            counts[name] = sum(won)
        out[plan] = {**counts, "randomized_flights": n}
    return out


def validation_beaten(
    model_path: str | os.PathLike[str],
    n: int = 64,
    start: int = 48,
    plans: Sequence[str] = ("ramped", "stepped"),
) -> dict[str, dict[str, int]]:
    """On how many validation flights the model at `model_path` beats thesis-7.2, per plan,
    and on how many it loses control: the rockets and reset seeds of flights `start` to
    ``start + n - 1`` of the validation set (:func:`agents.flightsets.validation_set` of a
    randomized env, the stream of :func:`agents.es_flights.validation_rockets`; the default
    `start` is past the first 32, which runs validate on), each flown on every plan of
    `plans` with the model's training disturbances and fault. A model trained with
    ``CMAParams.faults`` flies them as its validation does: the `n` rockets dealt in turn to
    healthy flight and to each fault (:func:`agents.es_flights.fault_groups`, the first of
    them healthy), thesis-7.2 under the same fault; so with ``start=0`` and `n` its
    ``validation_rockets`` these are the flights its run validated on. A choice between
    searches made on these flights leaves the test sets held out.

    Returns
    -------
    dict
        ``{plan: {"beaten": k, "lost": l, "beaten_kept": m, "flights": n, "worse": {...}}}``:
        the rule of :func:`beats` (``beaten``), the flights where the model lost control
        (:func:`rocket_env.metrics.lost_control_time`), those it beats without losing
        control, and ``worse``, for each ``"window.metric"`` in which the model is worse
        than thesis-7.2 on some flight (:func:`rocket_env.metrics.worse_metrics`), on how
        many, the most first: what keeps the others from being beaten.
    """
    from agents.flightsets import validation_set

    model = load_model(model_path)
    flights = validation_set(EnvConfig(randomize=True), start + n)[start:]
    rockets, seeds = [f.params for f in flights], [f.seed for f in flights]
    out: dict[str, dict[str, Any]] = {}
    for plan in plans:
        won, lost, worse = _against_reference(model, rockets, seeds, plan)
        out[plan] = {
            "beaten": sum(won),
            "lost": sum(lost),
            "beaten_kept": sum(w and not k for w, k in zip(won, lost, strict=True)),
            "flights": n,
            "worse": dict(Counter(key for keys in worse for key in keys).most_common()),
        }
    return out
