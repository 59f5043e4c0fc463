"""The benchmark's jobs that make its controllers: one training job per agent and seed
(:func:`training_jobs`, :func:`train_agents`), each on the training distribution and
choosing its best model on the validation set, and the design job of the ``designed``
schedule (:data:`DESIGN_JOB`)."""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from agents.flightsets import training_env
from experiments.backends import LocalBackend
from experiments.benchmark_budgets import Budget
from experiments.grid import Backend, Job, Progress, run_jobs
from rocket_env.params import RocketParams

__all__ = [
    "DESIGN_JOB",
    "agent_name",
    "run_dir_of",
    "train_agents",
    "training_configs",
    "training_jobs",
    "training_runs",
]


def agent_name(algo: str, mode: str) -> str:
    """The benchmark's name of agent `algo` in action mode `mode`, e.g. ``PPO-flap``."""
    return f"{algo.upper()}-{mode}"


def _run_name(algo: str, mode: str, seed: int) -> str:
    return f"{algo}-{mode}-seed{seed}"


def run_dir_of(algo: str, mode: str, seed: int) -> str:
    """A training run's folder, relative to the benchmark's output directory."""
    return f"agents/{_run_name(algo, mode, seed)}"


def _train_one(config_dict: dict[str, Any], run_dir: str, root: str) -> dict[str, Any]:
    """One training job (a worker process or a Ray task): train, or resume, the agent of the
    config ``config_dict`` (``TrainConfig.to_dict``, as its job's spec holds it) into
    ``root/run_dir`` (its output, :mod:`experiments.grid`); returns its cost."""
    import torch

    from agents.config import TrainConfig
    from agents.train import train

    torch.set_num_threads(1)  # one CPU per job, and the same arithmetic on every backend
    config = TrainConfig.from_dict(config_dict)
    timesteps = config.total_timesteps
    path = Path(root) / run_dir
    # A run interrupted before its job finished (its result file written) resumes here; a
    # folder of another config (the job reruns because a default changed) is kept aside.
    resume = (path / "config.json").exists() and not set_aside_stale_run(path, config)
    start = time.perf_counter()
    train(config, path, resume=resume)
    info = json.loads((path / "train_info.json").read_text())
    return {
        "wall_time_s": info.get("wall_time_s", time.perf_counter() - start),
        "env_steps": info.get("env_steps", timesteps),
    }


def set_aside_stale_run(path: Path, config: Any) -> bool:
    """When the run folder ``path`` holds a run of another config than ``config`` (a
    ``TrainConfig``; the fields a resume may change aside, ``agents.train.RESUMABLE_FIELDS``),
    rename it to ``<name>.stale-<n>`` (the first free ``n``), so that the job trains afresh
    and the old run is not lost; True when it did."""
    from agents.config import RESUMABLE_FIELDS, load_config

    saved = load_config(path / "config.json")
    if not saved.differences(config, ignore=RESUMABLE_FIELDS):
        return False
    n = 1
    while path.with_name(f"{path.name}.stale-{n}").exists():
        n += 1
    path.rename(path.with_name(f"{path.name}.stale-{n}"))
    return True


def training_configs(budget: Budget) -> list[dict[str, Any]]:
    """The ``TrainConfig.to_dict()`` of every training run of `budget`, agents × seeds: each
    agent's default config on the training distribution
    (:func:`agents.flightsets.training_env`), evaluated on the budget's validation flights."""
    from agents.config import default_config

    configs = []
    for algo, mode in budget.agents:
        for seed in range(budget.seeds):
            base = default_config(
                algo,
                mode,
                seed=seed,
                total_timesteps=budget.timesteps_of(algo, mode),
                eval={"flights": budget.validation_flights},
            )
            env = training_env(base.env, disturbances=budget.training_disturbances)
            configs.append(base.replace(env=env).to_dict())
    return configs


def training_jobs(budget: Budget) -> list[Job]:
    """One job per training run of ``budget`` (:func:`training_configs`), each writing its
    run's folder ``agents/<run>`` of the benchmark's directory (its output); each job's spec
    holds its whole config."""
    jobs = []
    for config in training_configs(budget):
        algo, mode, seed = config["algo"], config["env"]["action_mode"], config["seed"]
        name = _run_name(algo, mode, seed)
        # The job trains the config its spec holds: a changed default reruns the job (and its
        # old run directory, of the other config, is set aside: set_aside_stale_run).
        spec = {
            "algo": algo,
            "mode": mode,
            "seed": seed,
            "timesteps": config["total_timesteps"],
            "config": config,
        }
        run_dir = run_dir_of(algo, mode, seed)
        jobs.append(Job(f"train-{name}", _train_one, (config, run_dir), spec, output=run_dir))
    return jobs


def training_runs(
    jobs: Sequence[Job], results: Sequence[Mapping[str, Any]], out: Path
) -> list[dict[str, Any]]:
    """Each training run of `jobs` (:func:`training_jobs`) with its job's result: its
    algorithm, mode, seed, directory under `out`, wall time and env steps."""
    return [
        {
            "algo": job.spec["algo"],
            "mode": job.spec["mode"],
            "seed": job.spec["seed"],
            "run_dir": str(out / run_dir_of(*(job.spec[k] for k in ("algo", "mode", "seed")))),
            "wall_time_s": r["wall_time_s"],
            "env_steps": r["env_steps"],
        }
        for job, r in zip(jobs, results, strict=True)
    ]


def train_agents(
    budget: Budget,
    out: Path,
    workers: int = 2,
    backend: Backend | None = None,
    progress: Progress | None = None,
) -> list[dict[str, Any]]:
    """Train every agent of ``budget`` (all seeds) into ``out/agents``, one job per run
    (:func:`training_jobs`); return each run's algorithm, mode, seed, directory and cost.

    A rerun reuses the runs whose job finished (``out/jobs/train-*.json``) and resumes the
    ones interrupted. ``backend`` defaults to local processes, ``workers`` at a time.
    """
    backend = backend if backend is not None else LocalBackend(workers)
    jobs = training_jobs(budget)
    return training_runs(jobs, run_jobs(jobs, backend, out, progress), out)


def _design_one(root: str) -> dict[str, Any]:
    """The design job: the ``designed`` controller's gain schedule for the thesis rocket
    (``baselines.design.design_schedule``), as the fields of its ``GainSchedule``. It reads
    and writes no file of the run directory `root`."""
    from baselines.design import design_schedule

    return {"schedule": asdict(design_schedule(RocketParams()).schedule)}


DESIGN_JOB = Job("design-designed", _design_one, (), {"controller": "designed", "rocket": "thesis"})
"""The design of the ``designed`` schedule, once per benchmark (it takes far longer than
flying it), run beside the training jobs; its flying jobs take the schedule it returns."""
