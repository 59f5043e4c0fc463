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
from experiments.benchmark_budgets import VARIANTS, Budget
from experiments.grid import Backend, Job, Progress, run_jobs
from rocket_env.params import RocketParams

__all__ = [
    "DESIGN_JOB",
    "agent_name",
    "family_name",
    "run_dir_of",
    "run_folder",
    "run_of",
    "train_agents",
    "training_configs",
    "training_jobs",
    "training_runs",
]


def agent_name(algo: str, mode: str, variant: str = "") -> str:
    """The benchmark's name of agent `algo` in action mode `mode` (and its config's
    `variant`, ``experiments.benchmark_budgets.VARIANTS``), e.g. ``PPO-flap``,
    ``CMA-flap+faults``."""
    return f"{algo.upper()}-{mode}" + (f"+{variant}" if variant else "")


def family_name(algo: str, mode: str, variant: str = "") -> str:
    """The file name of an agent family: its runs' folders and its pretrained model's NAME,
    e.g. ``ppo-flap``, ``cma-flap-faults``."""
    return f"{algo}-{mode}" + (f"-{variant}" if variant else "")


def run_dir_of(algo: str, mode: str, seed: int, variant: str = "") -> str:
    """A training run's folder, relative to the benchmark's output directory."""
    return f"agents/{family_name(algo, mode, variant)}-seed{seed}"


def run_of(run: Mapping[str, Any]) -> tuple[str, str, str]:
    """The algorithm, action mode and variant of a ``training_runs`` entry (an entry of a run
    before variants has none: ``""``)."""
    return run["algo"], run["mode"], run.get("variant", "")


def run_folder(run: Mapping[str, Any]) -> str:
    """The folder of a ``training_runs`` entry `run`, relative to the benchmark's output
    directory (:func:`run_dir_of`)."""
    algo, mode, variant = run_of(run)
    return run_dir_of(algo, mode, run["seed"], variant)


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
    agent's default config (changed by its variant's, ``VARIANTS``) on the training
    distribution (:func:`agents.flightsets.training_env`), evaluated on the budget's
    validation flights."""
    return [config for _, config in _training_plan(budget)]


def _training_plan(budget: Budget) -> list[tuple[str, dict[str, Any]]]:
    """:func:`training_configs`, each with its agent's variant (``""``: none)."""
    from agents.config import default_config

    configs = []
    for algo, mode, variant in budget.agents:
        changes = {"hyperparams": VARIANTS[variant]} if variant else {}
        for seed in range(budget.seeds):
            base = default_config(
                algo,
                mode,
                seed=seed,
                total_timesteps=budget.timesteps_of(algo, mode, variant),
                eval={"flights": budget.validation_flights},
                **changes,
            )
            env = training_env(base.env, disturbances=budget.training_disturbances)
            configs.append((variant, base.replace(env=env).to_dict()))
    return configs


def training_jobs(budget: Budget) -> list[Job]:
    """One job per training run of ``budget`` (:func:`training_configs`), each writing its
    run's folder ``agents/<run>`` of the benchmark's directory (its output); each job's spec
    holds its whole config."""
    jobs = []
    for variant, config in _training_plan(budget):
        algo, mode, seed = config["algo"], config["env"]["action_mode"], config["seed"]
        # The job trains the config its spec holds: a changed default reruns the job (and its
        # old run directory, of the other config, is set aside: set_aside_stale_run). A
        # variant is in the spec only when there is one, so the others' specs stay as they
        # were (and their finished jobs are reused).
        spec = {
            "algo": algo,
            "mode": mode,
            "seed": seed,
            "timesteps": config["total_timesteps"],
            "config": config,
        } | ({"variant": variant} if variant else {})
        run_dir = run_dir_of(algo, mode, seed, variant)
        name = run_dir.removeprefix("agents/")
        jobs.append(Job(f"train-{name}", _train_one, (config, run_dir), spec, output=run_dir))
    return jobs


def training_runs(
    jobs: Sequence[Job], results: Sequence[Mapping[str, Any]], out: Path
) -> list[dict[str, Any]]:
    """Each training run of `jobs` (:func:`training_jobs`) with its job's result: its
    algorithm, mode, (variant, when it has one), seed, directory under `out`, wall time and
    env steps."""
    runs = []
    for job, r in zip(jobs, results, strict=True):
        variant = job.spec.get("variant", "")
        algo, mode, seed = job.spec["algo"], job.spec["mode"], job.spec["seed"]
        runs.append(
            {"algo": algo, "mode": mode}
            | ({"variant": variant} if variant else {})
            | {
                "seed": seed,
                "run_dir": str(out / run_dir_of(algo, mode, seed, variant)),
                "wall_time_s": r["wall_time_s"],
                "env_steps": r["env_steps"],
            }
        )
    return runs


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
