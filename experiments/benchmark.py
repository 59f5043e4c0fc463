"""The benchmark: every controller, classical and learned, on the same flights, side by side.

``rocket-attitude benchmark [--budget quick|standard|full] --out DIR`` calls :func:`run`:

1. trains the budget's agents (stable-baselines3, :mod:`agents`), several seeds each, one job
   per run; each run keeps its model, config and TensorBoard logs under ``DIR/agents/``;
2. flies every controller on every flight, one job per controller and plan: both plans
   (Table 3.1 stepped, Table 7.1 ramped), the nominal flight, a fixed, seeded set of
   randomized flights (:func:`rocket_env.randomization.evaluation_flights`) and the fault
   flights, the nominal rocket with each named actuator fault of
   :data:`rocket_env.disturbances.FAULTS` (a stuck roll flap, a weak pitch flap, a slow pitch
   servo, each from burnout). Each agent flies in the env it was trained in (its observation,
   e.g. ``error_integral``). The classical controllers are designed for the nominal rocket and
   flown on every flight, as a real one would be, so robustness is a column of the report:
   nominal, randomized, fault;
3. writes ``results.json`` (every episode's metrics and the summaries), ``results.md`` (the
   tables) and figures: all controllers on the nominal ramped flight, in the style of the
   thesis's Figs. 6.4 and 6.6, and each metric's mean with its 95 % interval.

The jobs run on a backend (:mod:`experiments.grid`): local processes, two at a time on the
machine's two cores (default), or Ray tasks on a local instance or a cluster
(``--backend ray [--address ADDR]``, :mod:`experiments.ray_backend`, ``docs/scaling.md``).
Each finished job's result is kept in ``DIR/jobs/`` and a rerun skips it; a failing job is
retried, and one that keeps failing stops the run with its name and error. The same seeds give
the same tables on either backend.

Statistics: a metric's mean over the episodes of a controller (seeds × flights) with a 95 %
confidence interval from Student's t (``scipy.stats.t``). Settling time is averaged over the
episodes that settle, and the share that settle is reported beside it. A controller *beats*
another on a flight when it is no worse on overshoot, settling time and steady-state error in
every window (DESIGN.md §6; "not settled" is worse than any settling time).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import scipy.stats

import rocket_env  # noqa: F401  (registers RocketAttitude-v0)
from baselines import CONTROLLERS, atomic_open, make_controller, run_episode
from baselines.records import package_versions
from experiments.grid import Backend, Job, LocalBackend, make_backend, run_jobs
from rocket_env.fields import check_choice
from rocket_env.metrics import THESIS_WINDOWS, Trajectory
from rocket_env.params import RocketParams

__all__ = ["BUDGETS", "Budget", "Episode", "beats", "run", "summarize"]

CLASSICAL = ("thesis-6.1", "thesis-7.2", "designed", "pid", "lqr", "mpc")
REFERENCE = "thesis-7.2"  # the thesis's final design, the one to beat
PLANS = ("ramped", "stepped")
METRICS = (
    "overshoot_deg",
    "settling_time_s",
    "steady_state_error_deg",
    "iae_deg_s",
    "time_at_flap_limit_s",
)


@dataclass(frozen=True)
class Budget:
    """How much the benchmark trains and how many flights it flies.

    ``timesteps`` holds each agent's training budget in env steps, keyed by algorithm
    (``"ppo"``) or, for one action mode only, by algorithm and mode (``"ppo-flap"``), which
    takes precedence: :meth:`timesteps_of`.
    """

    name: str
    seeds: int  # training seeds per agent
    randomized_flights: int  # per plan, besides the nominal flight
    agents: tuple[tuple[str, str], ...]  # (algorithm, action mode)
    timesteps: Mapping[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.seeds < 1 or self.randomized_flights < 0:
            raise ValueError(f"budget {self.name}: seeds >= 1 and randomized_flights >= 0")
        missing = [
            f"{algo}-{mode}"
            for algo, mode in self.agents
            if f"{algo}-{mode}" not in self.timesteps and algo not in self.timesteps
        ]
        if missing:
            raise ValueError(f"budget {self.name}: no timesteps for {missing}")

    def timesteps_of(self, algo: str, mode: str) -> int:
        """The training budget (env steps) of agent ``algo`` in action mode ``mode``."""
        return self.timesteps.get(f"{algo}-{mode}", self.timesteps.get(algo, 0))


_FOUR = (("ppo", "gain"), ("ppo", "flap"), ("sac", "gain"), ("sac", "flap"))
BUDGETS: dict[str, Budget] = {
    "test": Budget("test", 1, 1, (("ppo", "gain"), ("sac", "flap")), {"ppo": 1500, "sac": 1600}),
    "quick": Budget("quick", 1, 4, _FOUR, {"ppo": 30_000, "sac": 6_000}),
    # PPO-flap beats thesis-7.2 with 600k steps, not with 150k (docs/benchmark.md, "What it took").
    "standard": Budget(
        "standard", 3, 8, _FOUR, {"ppo": 150_000, "ppo-flap": 600_000, "sac": 20_000}
    ),
    "full": Budget(
        "full",
        5,
        32,
        (*_FOUR, ("td3", "gain"), ("td3", "flap")),
        {"ppo": 600_000, "sac": 150_000, "td3": 150_000},
    ),
}


@dataclass(frozen=True)
class Episode:
    """One controller on one flight: its metrics per window."""

    controller: str
    plan: str
    flight: str  # "nominal", "randomized-<i>" or "fault-<scenario>"
    seed: int | None  # training seed of an agent, None for a classical controller
    metrics: dict[str, dict[str, Any]]  # window name -> WindowMetrics.as_dict()


# --- training -----------------------------------------------------------------------------


def _agent_name(algo: str, mode: str) -> str:
    return f"{algo.upper()}-{mode}"


def _train_one(config_dict: dict[str, Any], run_dir: str) -> dict[str, Any]:
    """One training job (a worker process or a Ray task): train, or resume, the agent of the
    config ``config_dict`` (``TrainConfig.to_dict``, as its job's spec holds it) into
    ``run_dir``; returns its cost."""
    import torch

    from agents.config import TrainConfig
    from agents.train import train

    torch.set_num_threads(1)  # one CPU per job, and the same arithmetic on every backend
    config = TrainConfig.from_dict(config_dict)
    timesteps = config.total_timesteps
    path = Path(run_dir)
    # A run interrupted before its job finished (its result file written) resumes here.
    resume = (path / "config.json").exists()
    start = time.perf_counter()
    train(config, path, resume=resume)
    info = json.loads((path / "train_info.json").read_text())
    return {
        "wall_time_s": info.get("wall_time_s", time.perf_counter() - start),
        "env_steps": info.get("env_steps", timesteps),
    }


def train_agents(
    budget: Budget, out: Path, workers: int = 2, backend: Backend | None = None
) -> list[dict[str, Any]]:
    """Train every agent of ``budget`` (all seeds) into ``out/agents``, one job per run.

    A rerun skips the runs whose job finished (``out/jobs/train-*.json``) and resumes the
    ones interrupted. ``backend`` defaults to local processes, ``workers`` at a time.
    """
    from agents.config import default_config

    backend = backend if backend is not None else LocalBackend(workers)
    root = out.resolve()  # workers (Ray tasks on other nodes) need absolute paths
    keys = [
        (algo, mode, seed, budget.timesteps_of(algo, mode))
        for algo, mode in budget.agents
        for seed in range(budget.seeds)
    ]
    configs = [
        default_config(algo, mode, seed=seed, total_timesteps=steps).to_dict()
        for algo, mode, seed, steps in keys
    ]
    jobs = [
        Job(
            f"train-{_run_name(algo, mode, seed)}",
            _train_one,
            (config, str(root / "agents" / _run_name(algo, mode, seed))),
            # The job trains the config its spec holds: a changed default reruns the job
            # (whose run directory then refuses to resume with a config that differs).
            {"algo": algo, "mode": mode, "seed": seed, "timesteps": steps, "config": config},
        )
        for (algo, mode, seed, steps), config in zip(keys, configs, strict=True)
    ]
    results = run_jobs(jobs, backend, out / "jobs")
    return [
        {
            "algo": algo,
            "mode": mode,
            "seed": seed,
            "run_dir": str(out / "agents" / _run_name(algo, mode, seed)),
            "wall_time_s": r["wall_time_s"],
            "env_steps": r["env_steps"],
        }
        for (algo, mode, seed, _), r in zip(keys, results, strict=True)
    ]


def _run_name(algo: str, mode: str, seed: int) -> str:
    return f"{algo}-{mode}-seed{seed}"


# --- flying -------------------------------------------------------------------------------


FLIGHT_SETS = ("nominal", "randomized", "fault")
Flight = tuple[str, RocketParams, str | None]  # (name, params, fault name or None)


def flight_set(flight: str) -> str:
    """The set an episode's flight belongs to: ``"nominal"``, ``"randomized"`` or ``"fault"``."""
    return flight.split("-", 1)[0]


def flights(budget: Budget) -> list[Flight]:
    """The nominal flight, the budget's randomized flights and the fault flights (the nominal
    rocket with each named fault), as ``(name, params, fault)``."""
    from rocket_env.disturbances import FAULTS
    from rocket_env.randomization import evaluation_flights

    nominal = RocketParams()
    out: list[Flight] = [("nominal", nominal, None)]
    out += [
        (f"randomized-{i}", p, None)
        for i, p in enumerate(evaluation_flights(budget.randomized_flights, seed=0))
    ]
    out += [(f"fault-{name}", nominal, name) for name in FAULTS]
    return out


def _fly(
    policy: Any,
    env_kwargs: Mapping[str, Any],
    plan: str,
    params: RocketParams,
    fault: str | None = None,
) -> tuple[Trajectory, dict[str, Any]]:
    env = gym.make("RocketAttitude-v0", **env_kwargs, flight_plan=plan, params=params, fault=fault)
    traj, metrics, _ = run_episode(env, policy, seed=0)
    return traj, {name: m.as_dict() for name, m in metrics.items()}


def _fly_one(
    name: str,
    seed: int | None,
    plan: str,
    env_kwargs: Mapping[str, Any],
    model: str | None,
    set_of_flights: Sequence[Flight],
) -> dict[str, Any]:
    """One evaluation job: a controller (a trained ``model`` if given) in the env of
    ``env_kwargs`` on every flight of one plan; returns the episodes and, for the figure, the
    nominal ramped trajectory."""
    if model is None:
        policy: Any = make_controller(name)
    else:
        import torch

        from agents.evaluate import ModelPolicy, load_model

        torch.set_num_threads(1)  # as in training: one CPU per job
        policy = ModelPolicy(load_model(Path(model), action_mode=env_kwargs["action_mode"]))
    episodes = []
    trajectory = None
    for flight, params, fault in set_of_flights:
        traj, metrics = _fly(policy, env_kwargs, plan, params, fault)
        episodes.append(asdict(Episode(name, plan, flight, seed, metrics)))
        if plan == "ramped" and flight == "nominal" and seed in (None, 0):
            trajectory = {f.name: getattr(traj, f.name).tolist() for f in fields(traj)}
    return {"episodes": episodes, "nominal_trajectory": trajectory}


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _flights_id(set_of_flights: Sequence[Flight]) -> str:
    """A hash of what the flights are, not only their names: the rockets and each fault's
    definition. A changed flight set flies again."""
    from rocket_env.disturbances import FAULTS

    described = [(n, p, None if f is None else FAULTS[f]) for n, p, f in set_of_flights]
    return hashlib.sha256(repr(described).encode()).hexdigest()


def _model_env_kwargs(model: Path, mode: str) -> dict[str, Any]:
    """``gym.make`` keywords, flight plan left out, of the env to fly the model at ``model``
    in: the env it was trained on without its training conditions (``randomize``,
    ``disturbances``, ``fault``: :meth:`agents.config.EnvConfig.flight`, as
    :func:`agents.evaluate.model_env_config` gives it), read by
    :func:`agents.evaluate.inspect_model` without loading its networks. The benchmark's
    flights add their own rockets and faults."""
    from agents.evaluate import inspect_model

    env_kwargs = inspect_model(model, action_mode=mode).flight_env.make_kwargs()
    del env_kwargs["flight_plan"]
    return env_kwargs


def fly_all(
    budget: Budget,
    runs: Sequence[Mapping[str, Any]],
    out: Path,
    backend: Backend | None = None,
) -> tuple[list[Episode], dict[str, Trajectory]]:
    """Fly every controller on every flight of both plans, one job per controller and plan.

    Each agent flies in the env it was trained on (its observation, e.g. ``error_integral``)
    without that env's training conditions (randomised rockets, disturbances, a fault: the
    benchmark's flights are the same for every controller), the classical controllers in
    the env's defaults. Returns the episodes, in the order
    controllers × plans × flights, and, for the figure, each controller's nominal ramped
    trajectory (seed 0 for agents). A rerun skips the jobs that finished
    (``out/jobs/fly-*.json``) for the same flights, env and model file. ``backend`` defaults
    to local processes, two at a time.
    """
    backend = backend if backend is not None else LocalBackend()
    set_of_flights = flights(budget)
    flights_id = _flights_id(set_of_flights)
    # (name, seed, env keywords, model file): the agents' env is the one they trained on,
    # training conditions left out.
    controllers: list[tuple[str, int | None, dict[str, Any], Path | None]] = [
        (name, None, {"action_mode": CONTROLLERS[name].action_mode}, None) for name in CLASSICAL
    ]
    for r in runs:
        model = (Path(r["run_dir"]) / "model.zip").resolve()
        name = _agent_name(r["algo"], r["mode"])
        controllers.append((name, r["seed"], _model_env_kwargs(model, r["mode"]), model))
    jobs = [
        Job(
            f"fly-{name}{'' if seed is None else f'-seed{seed}'}-{plan}",
            _fly_one,
            (name, seed, plan, env_kwargs, None if model is None else str(model), set_of_flights),
            {
                "controller": name,
                "seed": seed,
                "plan": plan,
                "env": env_kwargs,
                "flights": flights_id,
                "model_sha256": None if model is None else _sha256(model),
            },
        )
        for name, seed, env_kwargs, model in controllers
        for plan in PLANS
    ]
    episodes: list[Episode] = []
    nominal: dict[str, Trajectory] = {}
    for job, result in zip(jobs, run_jobs(jobs, backend, out / "jobs"), strict=True):
        episodes += [Episode(**e) for e in result["episodes"]]
        if result["nominal_trajectory"] is not None:
            nominal[job.spec["controller"]] = Trajectory(**result["nominal_trajectory"])
    return episodes, nominal


# --- statistics ---------------------------------------------------------------------------


def _ci95(values: Sequence[float]) -> tuple[float, float]:
    """Mean and half-width of its 95 % Student-t interval (0 for a single value)."""
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        return math.nan, math.nan
    if x.size == 1:
        return float(x[0]), 0.0
    half = scipy.stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size)
    return float(x.mean()), float(half)


def summarize(episodes: Sequence[Episode]) -> dict[str, Any]:
    """Mean and 95 % interval of every metric, per controller, plan, flight set and window."""
    out: dict[str, Any] = {}
    groups: dict[tuple[str, str, str], list[Episode]] = {}
    for e in episodes:
        kind = flight_set(e.flight)
        groups.setdefault((e.controller, e.plan, kind), []).append(e)
    for (controller, plan, kind), eps in groups.items():
        windows: dict[str, Any] = {}
        for w in THESIS_WINDOWS:
            rows = [e.metrics[w.name] for e in eps if w.name in e.metrics]
            entry: dict[str, Any] = {"episodes": len(rows)}
            for metric in METRICS:
                vals = [r[metric] for r in rows if r[metric] is not None]
                mean, half = _ci95(vals)
                entry[metric] = {"mean": mean, "ci95": half, "n": len(vals)}
            entry["settled_fraction"] = (
                sum(bool(r["settled"]) for r in rows) / len(rows) if rows else math.nan
            )
            windows[w.name] = entry
        out.setdefault(controller, {}).setdefault(plan, {})[kind] = windows
    return out


def _settle_key(m: Mapping[str, Any]) -> float:
    return float(m["settling_time_s"]) if m["settled"] else math.inf


def beats(a: Mapping[str, Mapping[str, Any]], b: Mapping[str, Mapping[str, Any]]) -> bool:
    """DESIGN.md §6: ``a`` is no worse than ``b`` on overshoot, settling time and steady-state
    error in every window both cover."""
    shared = set(a) & set(b)
    return bool(shared) and all(
        a[w]["overshoot_deg"] <= b[w]["overshoot_deg"] + 1e-9
        and _settle_key(a[w]) <= _settle_key(b[w]) + 1e-9
        and a[w]["steady_state_error_deg"] <= b[w]["steady_state_error_deg"] + 1e-9
        for w in shared
    )


def beats_reference(episodes: Sequence[Episode]) -> dict[str, dict[str, Any]]:
    """Per controller and plan, on the nominal flight: in how many seeds it beats thesis-7.2,
    and in which windows it is better on all three metrics."""
    ref = {
        e.plan: e.metrics for e in episodes if e.controller == REFERENCE and e.flight == "nominal"
    }
    out: dict[str, dict[str, Any]] = {}
    for e in episodes:
        if e.flight != "nominal" or e.controller == REFERENCE:
            continue
        entry = out.setdefault(e.controller, {}).setdefault(
            e.plan, {"beats": 0, "runs": 0, "windows_better": {}}
        )
        entry["runs"] += 1
        entry["beats"] += int(beats(e.metrics, ref[e.plan]))
        for w in e.metrics:
            if beats({w: e.metrics[w]}, {w: ref[e.plan][w]}):
                entry["windows_better"][w] = entry["windows_better"].get(w, 0) + 1
    return out


# --- report -------------------------------------------------------------------------------


def _fmt(entry: Mapping[str, Any], metric: str, digits: int = 1) -> str:
    m = entry[metric]
    if m["n"] == 0 or not math.isfinite(m["mean"]):
        return "not settled" if metric == "settling_time_s" else "n/a"
    text = f"{m['mean']:.{digits}f}"
    return text + (f" ± {m['ci95']:.{digits}f}" if m["ci95"] > 0 else "")


def results_markdown(
    summary: Mapping[str, Any],
    beat: Mapping[str, Any],
    cost: Mapping[str, Mapping[str, float]],
    budget: Budget,
) -> str:
    """The tables of ``results.md``."""
    lines = [f"# Benchmark results ({budget.name} budget)", ""]
    for plan in PLANS:
        for kind in FLIGHT_SETS:
            lines += [f"## {plan} plan, {kind} flight{'' if kind == 'nominal' else 's'}", ""]
            head = ["controller"]
            for w in THESIS_WINDOWS:
                head += [
                    f"{w.name} overshoot (°)",
                    f"{w.name} settling (s)",
                    f"{w.name} ss error (°)",
                ]
            head += ["IAE (°·s)", "at flap limit (s)", "beats thesis-7.2", "training"]
            lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
            for controller, plans in summary.items():
                if kind not in plans.get(plan, {}):
                    continue
                windows = plans[plan][kind]
                row = [controller]
                for w in THESIS_WINDOWS:
                    e = windows[w.name]
                    settle = _fmt(e, "settling_time_s")
                    if e["settled_fraction"] < 1 and e["settling_time_s"]["n"] > 0:
                        settle += f" ({e['settled_fraction']:.0%} settle)"
                    row += [_fmt(e, "overshoot_deg"), settle, _fmt(e, "steady_state_error_deg", 2)]
                iae = sum(windows[w.name]["iae_deg_s"]["mean"] for w in THESIS_WINDOWS)
                limit = sum(windows[w.name]["time_at_flap_limit_s"]["mean"] for w in THESIS_WINDOWS)
                b = beat.get(controller, {}).get(plan)
                beat_text = "—" if b is None else f"{b['beats']}/{b['runs']}"
                c = cost.get(controller)
                train_text = (
                    "—" if c is None else f"{c['wall_time_s']:.0f} s, {c['env_steps']:.0f} steps"
                )
                row += [
                    f"{iae:.1f}",
                    f"{limit:.1f}",
                    beat_text if kind == "nominal" else "",
                    train_text,
                ]
                lines.append("| " + " | ".join(row) + " |")
            lines.append("")
    return "\n".join(lines)


def _figures(nominal: Mapping[str, Trajectory], summary: Mapping[str, Any], out: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from baselines.plots import save_png

    fig = Figure(figsize=(10.0, 7.0))
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 1, sharex=True)
    first = next(iter(nominal.values()))
    axes[0].plot(first.time_s, first.roll_cmd_deg, "k--", lw=1.0, label="command")
    axes[1].plot(first.time_s, first.pitch_cmd_deg, "k--", lw=1.0, label="command")
    for name, tr in nominal.items():
        axes[0].plot(tr.time_s, tr.roll_deg, lw=1.3, label=name)
        axes[1].plot(tr.time_s, tr.pitch_deg, lw=1.3, label=name)
    # The thesis's scales: a flight that diverges (an untrained agent) leaves the plot
    # rather than flattening every other curve.
    axes[0].set_ylim(-30.0, 150.0)
    axes[1].set_ylim(-10.0, 25.0)
    axes[0].set_ylabel("roll (deg)")
    axes[1].set_ylabel("pitch (deg)")
    axes[1].set_xlabel("flight time (s)")
    axes[0].set_title("Every controller on the nominal flight, ramped plan (Table 7.1)")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=3)
    save_png(fig, out / "all_controllers_ramped.png")

    for metric in ("overshoot_deg", "settling_time_s", "steady_state_error_deg"):
        fig = Figure(figsize=(10.0, 4.5))
        FigureCanvasAgg(fig)
        axs = fig.subplots(1, len(THESIS_WINDOWS))
        names = list(summary)
        for ax, w in zip(axs, THESIS_WINDOWS, strict=True):
            for offset, kind in zip((-0.25, 0.0, 0.25), FLIGHT_SETS, strict=True):
                means, halves = [], []
                for name in names:
                    e = summary[name].get("ramped", {}).get(kind, {}).get(w.name)
                    m = e[metric] if e else {"mean": math.nan, "ci95": 0.0}
                    means.append(m["mean"])
                    halves.append(m["ci95"])
                ax.errorbar(
                    np.arange(len(names)) + offset,
                    means,
                    yerr=halves,
                    fmt="o",
                    capsize=3,
                    label=kind,
                )
            ax.set_xticks(np.arange(len(names)))
            ax.set_xticklabels(names, rotation=60, fontsize=7)
            ax.set_title(w.name, fontsize=9)
            ax.grid(alpha=0.3)
        axs[0].set_ylabel(metric.replace("_", " "))
        axs[0].legend(fontsize=7)
        fig.suptitle(f"{metric.replace('_', ' ')}: mean and 95 % interval, ramped plan")
        fig.subplots_adjust(bottom=0.3, wspace=0.3)
        save_png(fig, out / f"{metric}.png")


def run(
    budget: str | Budget,
    out_dir: str | os.PathLike[str],
    workers: int = 2,
    backend: str = "local",
    address: str | None = None,
) -> dict[str, Any]:
    """Run the benchmark at ``budget`` into ``out_dir`` and return ``results.json``'s content.

    Parameters
    ----------
    budget : str or Budget
        A name in :data:`BUDGETS`, or a budget of one's own.
    out_dir : str or os.PathLike
        Output directory (created): ``results.json``, ``results.md``, figures, the training
        runs in ``agents/`` and every finished job's result in ``jobs/``, which a rerun skips.
    workers : int, optional
        Jobs at a time: local processes, or the CPUs of the local Ray instance. Default 2.
    backend : {"local", "ray"}, optional
        Who runs the jobs (:mod:`experiments.grid`): plain local processes (default) or Ray
        tasks (:mod:`experiments.ray_backend`, the ``ray`` extra). Same seeds, same results.
    address : str, optional
        Ray only: the cluster to run on; default a new local Ray instance.

    Raises
    ------
    ValueError
        If ``budget`` or ``backend`` is unknown.
    gymnasium.error.DependencyNotInstalled
        If ``backend="ray"`` and Ray is not installed.
    experiments.grid.GridError
        If jobs failed on every retry (naming them); the finished ones are kept on disk.
    """
    if isinstance(budget, str):
        check_choice("budget", budget, sorted(BUDGETS))
        budget = BUDGETS[budget]
    grid = make_backend(backend, workers=workers, address=address)  # before any file is made
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    try:
        runs = train_agents(budget, out, backend=grid)
        episodes, nominal = fly_all(budget, runs, out, backend=grid)
    finally:
        grid.close()
    summary = summarize(episodes)
    beat = beats_reference(episodes)
    cost: dict[str, dict[str, float]] = {}
    for r in runs:
        c = cost.setdefault(
            _agent_name(r["algo"], r["mode"]), {"wall_time_s": 0.0, "env_steps": 0.0}
        )
        c["wall_time_s"] += r["wall_time_s"] / budget.seeds
        c["env_steps"] += r["env_steps"] / budget.seeds
    results = {
        "budget": asdict(budget),
        "summary": summary,
        "beats_thesis_7_2": beat,
        "training_cost_per_seed": cost,
        "training_runs": runs,
        "episodes": [asdict(e) for e in episodes],
        "wall_time_s": time.perf_counter() - start,
        "versions": package_versions(),
    }
    with atomic_open(out / "results.json", "w") as fh:
        json.dump(_finite(results), fh, indent=1, allow_nan=False)
    with atomic_open(out / "results.md", "w") as fh:
        fh.write(results_markdown(summary, beat, cost, budget))
    _figures(nominal, summary, out)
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
