"""The benchmark: every controller, classical and learned, on the same held-out flights.

``rocket-attitude benchmark [--budget test|quick|standard|full] --out DIR`` calls :func:`run`:

1. trains the budget's agents (stable-baselines3, :mod:`agents`), several seeds each, one job
   per run, on the training distribution (:func:`agents.flightsets.training_env`: a new
   randomized rocket every episode, the training plan), choosing each run's
   ``best_model.zip`` on the validation set (:func:`agents.flightsets.validation_set`).
   Each run keeps its model, config and TensorBoard logs under ``DIR/agents/``;
2. flies every controller on every flight of the held-out test sets
   (:data:`agents.flightsets.TEST_SETS`: ``nominal``, ``randomized``, ``random-plans``,
   ``disturbed``, ``faults``), one job per controller (per training seed for an agent) and
   set. Each agent flies its best model in its own interface (action mode, observation),
   the classical controllers in the env's defaults, designed for the thesis rocket and
   flown on every rocket as a real one would be;
3. scores each flight (``docs/metrics.md``: overshoot, settling time, steady-state error per
   window, IAE), compares it with thesis-7.2's on the same flight
   (:func:`rocket_env.metrics.beats`, the IAE ratio), and summarises every controller and
   set (:func:`summarize`, with
   :mod:`experiments.stats`: IQMs with stratified bootstrap intervals, the fraction of
   flights that beat thesis-7.2, the probability of improvement);
4. writes ``results.json`` (every flight's metrics and the statistics), ``results.md`` (the
   report, :mod:`experiments.report`) and the figures.

The jobs run on a backend (:mod:`experiments.grid`): local processes, two at a time on the
machine's two cores (default), or Ray tasks on a local instance or a cluster
(``--backend ray [--address ADDR] [--ray-storage URI]``, :mod:`experiments.ray_backend`,
``docs/scaling.md``; no node needs ``DIR``: the models travel with the jobs). Each finished
job's result is kept in ``DIR/jobs/`` and a rerun reuses it; a failing job is retried (each
retry listed in ``results.json``'s ``retried``), and one that keeps failing stops the run with
its name and error. A progress bar on stderr counts the finished, reused and failed jobs. The
same seeds give the same results on either backend.

This module holds the run; its parts have their own modules: the budgets and test sets
(:mod:`experiments.benchmark_budgets`), the training and design jobs
(:mod:`experiments.benchmark_training`), the flying (:mod:`experiments.benchmark_flying`)
and the scores and statistics (:mod:`experiments.benchmark_scores`). The names of
``__all__`` are importable from here too.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import rocket_env  # noqa: F401  (registers RocketAttitude-v0)
from agents.pretrained import model_path
from experiments.backends import make_backend
from experiments.benchmark_budgets import BUDGETS, Budget, held_out_sets
from experiments.benchmark_flying import (
    CLASSICAL,
    Episode,
    fly_all,
    fly_job_count,
    pretrained_controller,
)
from experiments.benchmark_scores import REFERENCE, summarize, unit_metrics
from experiments.benchmark_training import (
    DESIGN_JOB,
    agent_name,
    run_of,
    train_agents,
    training_configs,
    training_jobs,
    training_runs,
)
from experiments.grid import Progress, run_jobs
from rocket_env.fields import check_choice
from rocket_env.io import atomic_open
from rocket_env.records import package_versions

__all__ = [
    "BUDGETS",
    "CLASSICAL",
    "REFERENCE",
    "Budget",
    "Episode",
    "held_out_sets",
    "run",
    "summarize",
    "train_agents",
    "training_configs",
    "unit_metrics",
]


def run(
    budget: str | Budget,
    out_dir: str | os.PathLike[str],
    workers: int = 2,
    backend: str = "local",
    address: str | None = None,
    storage: str | None = None,
    *,
    pretrained: Sequence[str] = (),
    progress: bool = True,
) -> dict[str, Any]:
    """Run the benchmark at ``budget`` into ``out_dir`` and return ``results.json``'s content.

    Parameters
    ----------
    budget : str or Budget
        A name in :data:`BUDGETS`, or a budget of one's own.
    out_dir : str or os.PathLike
        Output directory (created): ``results.json``, ``results.md``, figures, the training
        runs in ``agents/`` and every finished job's result in ``jobs/``, which a rerun
        reuses.
    workers : int, optional
        Jobs at a time: local processes, or the CPUs of the local Ray instance. Default 2.
    backend : {"local", "ray"}, optional
        Who runs the jobs (:mod:`experiments.grid`): plain local processes (default) or Ray
        tasks (:mod:`experiments.ray_backend`, the ``ray`` extra). Same seeds, same results.
    address : str, optional
        Ray only: the cluster to run on; default a new local Ray instance.
    storage : str, optional
        Ray only: where the jobs' files travel, a local path or a ``pyarrow.fs`` URI; default
        Ray's object store. Either way no node needs the output directory.
    pretrained : sequence of str, optional
        Names of pretrained models (:mod:`agents.pretrained`) to fly beside the budget's
        agents, without training them, as ``pretrained-NAME``, one run each. Default none.
    progress : bool, optional
        Show a progress bar over the jobs on stderr. Default True.

    Returns
    -------
    dict
        ``results.json``: ``budget``, ``sets`` (each set's flights), ``statistics``
        (:func:`summarize`), ``training_cost_per_seed``, ``training_runs``, ``episodes``,
        ``jobs`` (finished, reused and failed counts), ``wall_time_s``, ``versions``.

    Raises
    ------
    ValueError
        If ``budget``, ``backend`` or a pretrained model is unknown, or ``storage`` cannot be
        opened.
    gymnasium.error.DependencyNotInstalled
        If ``backend="ray"`` and Ray (or, for ``storage``, pyarrow) is not installed.
    experiments.grid.GridError
        If jobs failed on every retry (naming them); the finished ones are kept on disk.
    """
    from experiments.report import write_report

    if isinstance(budget, str):
        check_choice("budget", budget, sorted(BUDGETS))
        budget = BUDGETS[budget]
    for name in pretrained:
        model_path(name)  # an unknown name stops the run before any job
    # Made before any file is: a missing Ray or a bad storage URI stops the run first.
    grid = make_backend(backend, workers=workers, address=address, storage=storage)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    sets = held_out_sets(budget)
    n_train = len(budget.agents) * budget.seeds
    n_fly = fly_job_count(len(sets), n_train, len(pretrained))
    bar = Progress(n_train + 1 + n_fly, desc="benchmark", enabled=progress)
    try:
        # The designed schedule's design runs beside the training, then every flight.
        train = training_jobs(budget)
        done = run_jobs([*train, DESIGN_JOB], grid, out, bar)
        runs = training_runs(train, done[:-1], out)
        episodes, nominal = fly_all(
            budget,
            runs,
            out,
            backend=grid,
            progress=bar,
            designed=done[-1]["schedule"],
            pretrained=pretrained,
        )
    finally:
        grid.close()
        bar.close()
    statistics = summarize(episodes)
    cost: dict[str, dict[str, float]] = {}
    for r in runs:
        c = cost.setdefault(agent_name(*run_of(r)), {"wall_time_s": 0.0, "env_steps": 0.0})
        c["wall_time_s"] += r["wall_time_s"] / budget.seeds
        c["env_steps"] += r["env_steps"] / budget.seeds
    results = {
        "budget": asdict(budget),
        "reference": REFERENCE,
        "pretrained": [pretrained_controller(n) for n in pretrained],
        "sets": {name: [f.name for f in flights] for name, flights in sets.items()},
        "statistics": statistics,
        "training_cost_per_seed": cost,
        "training_runs": runs,
        # Every failed attempt that ran again (a job that raised, a lost worker or node).
        "retried": [asdict(r) for r in grid.retried],
        "episodes": [asdict(e) for e in episodes],
        "jobs": bar.counts(),
        "wall_time_s": time.perf_counter() - start,
        "versions": package_versions(),
    }
    with atomic_open(out / "results.json", "w") as fh:
        json.dump(_finite(results), fh, indent=1, allow_nan=False)
    write_report(results, nominal, out)
    return results


def _finite(x: Any) -> Any:
    """``x`` with every non-finite float replaced by None (valid, strict JSON)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, Mapping):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return x
