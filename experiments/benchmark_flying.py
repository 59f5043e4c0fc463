"""The benchmark's flying: every controller (the classical ones, each agent's best model per
seed, pretrained models) on every flight of the held-out test sets, one job per controller
and set (:func:`fly_jobs`, :func:`fly_all`), each flight an :class:`Episode`."""

from __future__ import annotations

import functools
import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from agents.config import EnvConfig
from agents.flightsets import Flight
from agents.pretrained import PREFIX, model_path, resolve
from baselines import CONTROLLERS, make_controller, run_episode
from experiments.backends import LocalBackend
from experiments.benchmark_budgets import Budget, held_out_sets
from experiments.benchmark_training import DESIGN_JOB, agent_name, run_folder, run_of
from experiments.grid import Backend, Job, Progress, run_jobs
from rocket_env.metrics import Trajectory

__all__ = [
    "CLASSICAL",
    "Episode",
    "fly_all",
    "fly_flights",
    "fly_job_count",
    "fly_jobs",
    "pretrained_controller",
    "sha256_of",
]

CLASSICAL = ("thesis-6.1", "thesis-7.2", "designed", "pid", "lqr", "mpc")
_FLY_FORMAT = 2  # of a fly job's result (an Episode per flight): a new one flies again


@dataclass(frozen=True)
class Episode:
    """One controller (one training run of an agent) on one flight of a test set."""

    controller: str
    set: str  # a name of agents.flightsets.TEST_SETS
    flight: str  # the flight's name, unique in its set
    plan: str  # the flight plan's name
    seed: int | None  # training seed of an agent, None for a classical controller
    metrics: dict[str, dict[str, Any]]  # window name -> WindowMetrics.as_dict()
    windows: dict[str, dict[str, Any]]  # window name -> {"channel", "length_s"} of the plan
    lost_control: bool | None = None  # the env's final info["lost_control"], if it has one
    lost_control_time_s: float | None = None


@functools.cache
def _classical(name: str) -> Any:
    """The classical controller `name`, built once per worker process (MPC's set-up takes
    seconds, and each test set is a job); ``run_episode`` resets a controller before each
    flight, so one serves every job."""
    return make_controller(name)


def _fly_set(
    name: str,
    seed: int | None,
    interface: dict[str, Any],
    model: str | None,
    set_name: str,
    flights: Sequence[Flight],
    keep_trajectories: bool,
    schedule: Mapping[str, Any] | None,
    root: str,
) -> dict[str, Any]:
    """One evaluation job: a controller (a trained ``model``, its path relative to ``root``,
    the job's input, or ``pretrained:NAME``; or a gain ``schedule``'s ``GainSchedule``
    fields, if given) in the env
    of ``interface`` (``EnvConfig.to_dict``) on every flight of one test set; returns the
    episodes and, with `keep_trajectories`, each flight's trajectory (for the figures)."""
    if schedule is not None:
        from baselines.schedules import GainSchedule, ScheduledGainPolicy

        policy: Any = ScheduledGainPolicy(GainSchedule(**schedule))
    elif model is None:
        policy = _classical(name)
    else:
        import torch

        from agents.evaluate import ModelPolicy, load_model

        torch.set_num_threads(1)  # as in training: one CPU per job
        # A pretrained model is installed with the package on every node; a trained one
        # is the job's input, under root.
        path = resolve(model) if model.startswith(PREFIX) else Path(root) / model
        policy = ModelPolicy(load_model(path, action_mode=interface["action_mode"]))
    episodes, trajectories = fly_flights(
        name, seed, policy, EnvConfig.from_dict(interface), set_name, flights, keep_trajectories
    )
    return {"episodes": [asdict(e) for e in episodes], "trajectories": trajectories}


def fly_flights(
    name: str,
    seed: int | None,
    policy: Any,
    interface: EnvConfig,
    set_name: str,
    flights: Sequence[Flight],
    keep_trajectories: bool = False,
) -> tuple[list[Episode], dict[str, dict[str, list[float]]]]:
    """Fly `policy` (a controller or :class:`agents.evaluate.ModelPolicy`, reset by
    ``run_episode`` before each flight) in the env of `interface` on every flight of the test
    set `set_name`, each reset with its own seed.

    Returns
    -------
    tuple
        An :class:`Episode` per flight (named `name`, of training seed `seed`), and with
        `keep_trajectories` each flight's trajectory by flight name (``Trajectory``'s fields
        as lists; empty otherwise).
    """
    episodes = []
    trajectories = {}
    for flight in flights:
        env = flight.make_env(interface)
        try:
            traj, metrics, infos = run_episode(env, policy, seed=flight.seed)
        finally:
            env.close()
        final = infos[-1]
        lost = final.get("lost_control")
        lost_time = final.get("lost_control_time_s")
        episodes.append(
            Episode(
                name,
                set_name,
                flight.name,
                flight.plan.name,
                seed,
                {w: m.as_dict() for w, m in metrics.items()},
                {
                    w.name: {"channel": w.channel, "length_s": w.end_s - w.start_s}
                    for w in flight.plan.windows
                },
                None if lost is None else bool(lost),
                None if lost_time is None or not math.isfinite(lost_time) else float(lost_time),
            )
        )
        if keep_trajectories:
            trajectories[flight.name] = {
                f.name: getattr(traj, f.name).tolist() for f in fields(traj)
            }
    return episodes, trajectories


def sha256_of(path: Path) -> str:
    """The SHA-256 of the file at `path`, in hex."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _flights_id(flights: Sequence[Flight]) -> str:
    """A hash of what the flights are, not only their names: plans, rockets, conditions,
    seeds. A changed flight set flies again."""
    from rocket_env.disturbances import FAULTS

    described = [(f, None if f.fault is None else FAULTS[f.fault]) for f in flights]
    return hashlib.sha256(repr(described).encode()).hexdigest()


def _model_interface(model: Path, mode: str | None) -> dict[str, Any]:
    """The interface (``EnvConfig.to_dict`` of :meth:`agents.config.EnvConfig.flight`) of the
    model at ``model``: the env it was trained on without its training conditions, read by
    :func:`agents.evaluate.inspect_model` without loading its networks. The test sets' flights
    add their own plans, rockets and conditions."""
    from agents.evaluate import inspect_model

    return inspect_model(model, action_mode=mode).flight_env.to_dict()


@dataclass(frozen=True)
class _Controller:
    """A controller to fly: its name, training seed (None for one run), interface
    (``EnvConfig.to_dict``), and for an agent its model (a path relative to the benchmark's
    directory, or ``pretrained:NAME``), the model file's hash and the files its job reads."""

    name: str
    seed: int | None
    interface: dict[str, Any]
    model: str | None = None
    model_sha256: str | None = None
    inputs: tuple[str, ...] = ()


def pretrained_controller(name: str) -> str:
    """The benchmark's name of the pretrained model `name` (:mod:`agents.pretrained`)."""
    return f"pretrained-{name}"


def _controllers(
    runs: Sequence[Mapping[str, Any]], pretrained: Sequence[str] = ()
) -> list[_Controller]:
    """Every controller to fly: the classical ones, each agent's best model (chosen on the
    validation set) per seed, then the `pretrained` models, one run each."""
    out = [
        _Controller(name, None, EnvConfig(action_mode=CONTROLLERS[name].action_mode).to_dict())
        for name in CLASSICAL
    ]
    for r in runs:
        model = Path(r["run_dir"]) / "best_model.zip"
        run_dir = run_folder(r)
        out.append(
            _Controller(
                agent_name(*run_of(r)),
                r["seed"],
                _model_interface(model, r["mode"]),
                f"{run_dir}/best_model.zip",
                sha256_of(model),
                # The job reads its model and its run's config (which load_model checks).
                (f"{run_dir}/best_model.zip", f"{run_dir}/config.json"),
            )
        )
    for name in pretrained:
        path = model_path(name)
        out.append(
            _Controller(
                pretrained_controller(name),
                None,
                _model_interface(path, None),
                f"{PREFIX}{name}",
                sha256_of(path),
            )
        )
    return out


def fly_job_count(sets: int, runs: int, pretrained: int = 0) -> int:
    """How many jobs :func:`fly_jobs` makes for `sets` test sets, `runs` training runs and
    `pretrained` pretrained models: one per controller (per run for an agent) and set."""
    return (len(CLASSICAL) + runs + pretrained) * sets


def fly_jobs(
    sets: Mapping[str, Sequence[Flight]],
    runs: Sequence[Mapping[str, Any]],
    designed: Mapping[str, Any],
    pretrained: Sequence[str] = (),
) -> list[Job]:
    """One job per controller (per seed for an agent) and test set; a job's spec holds the
    flights' hash, the interface and the model file's hash (or the designed schedule), so a
    rerun reuses it only for the same flights of the same controller. `designed` is the
    ``designed`` controller's schedule (:data:`DESIGN_JOB`'s); `pretrained` names pretrained
    models to fly beside the trained agents."""
    ids = {name: _flights_id(flights) for name, flights in sets.items()}
    return [
        Job(
            f"fly-{c.name}{'' if c.seed is None else f'-seed{c.seed}'}-{set_name}",
            _fly_set,
            (
                c.name,
                c.seed,
                c.interface,
                c.model,
                set_name,
                flights,
                set_name == "nominal" and c.seed in (None, 0),
                designed if c.name == "designed" else None,
            ),
            {
                "format": _FLY_FORMAT,
                "controller": c.name,
                "seed": c.seed,
                "set": set_name,
                "env": c.interface,
                "flights": ids[set_name],
                "model_sha256": c.model_sha256,
                "schedule": designed if c.name == "designed" else None,
            },
            inputs=c.inputs,
        )
        for c in _controllers(runs, pretrained)
        for set_name, flights in sets.items()
    ]


def fly_all(
    budget: Budget,
    runs: Sequence[Mapping[str, Any]],
    out: Path,
    backend: Backend | None = None,
    progress: Progress | None = None,
    designed: Mapping[str, Any] | None = None,
    pretrained: Sequence[str] = (),
) -> tuple[list[Episode], dict[str, dict[str, Trajectory]]]:
    """Fly every controller on every flight of the budget's test sets (:func:`fly_jobs`),
    the ``designed`` one with the schedule `designed` (default: :data:`DESIGN_JOB` run here),
    and the `pretrained` models beside the trained agents.

    Returns the episodes, in the order controllers × sets × flights, and, for the figures,
    each controller's trajectories on the nominal set (seed 0 for agents), by controller and
    flight. A rerun reuses the jobs that finished (``out/jobs/fly-*.json``) for the same
    flights, env and model file. ``backend`` defaults to local processes, two at a time.
    """
    backend = backend if backend is not None else LocalBackend()
    if designed is None:
        designed = run_jobs([DESIGN_JOB], backend, out, progress)[0]["schedule"]
    jobs = fly_jobs(held_out_sets(budget), runs, designed, pretrained)
    episodes: list[Episode] = []
    nominal: dict[str, dict[str, Trajectory]] = {}
    for job, result in zip(jobs, run_jobs(jobs, backend, out, progress), strict=True):
        episodes += [Episode(**e) for e in result["episodes"]]
        for flight, traj in result["trajectories"].items():
            nominal.setdefault(job.spec["controller"], {})[flight] = Trajectory(**traj)
    return episodes, nominal
