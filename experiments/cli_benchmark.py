"""The subcommands of the comparison and its measurements: ``benchmark`` (train the agents and
fly every controller on the same flights), ``publish`` (a finished run's report and best
agents) and ``perf`` (env steps per second against Gymnasium's CartPole)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from experiments.argtypes import int_in
from experiments.cli_options import AddCommand, out_option

__all__ = ["add_benchmark", "add_perf", "add_publish"]


def _pretrained_names(given: list[str] | None) -> list[str]:
    """``benchmark --pretrained``'s models: none if absent, all if given without names."""
    from agents.pretrained import names

    return [] if given is None else (given or names())


def _benchmark(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from gymnasium.error import DependencyNotInstalled

    from experiments.benchmark import run
    from experiments.grid import GridError

    try:
        results = run(
            args.budget,
            args.out,
            workers=args.workers,
            backend=args.backend,
            address=args.address,
            storage=args.ray_storage,
            pretrained=_pretrained_names(args.pretrained),
        )
    except (DependencyNotInstalled, ValueError) as exc:
        parser.error(str(exc))
    except GridError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 1
    from experiments.report import summary_lines

    print("\n".join(summary_lines(results, Path(args.out))))
    return 0


def _publish(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from experiments.publish import publish

    try:
        docs, written = publish(
            args.run,
            command=args.command,
            commit=args.commit,
            reused_commits=args.reused_commit or (),
            docs=args.docs,
        )
    except (FileNotFoundError, ValueError) as exc:
        parser.error(str(exc))
    print(f"wrote the report into {docs}; pretrained agents: {', '.join(written) or 'none'}")
    return 0


def _perf(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from experiments.perf import run

    return run(args)


def _budget_help() -> str:
    """``benchmark --budget``'s help: what each budget trains and flies, and how long."""
    from experiments.benchmark_budgets import BUDGETS
    from experiments.benchmark_training import family_name

    parts = []
    for name, b in BUDGETS.items():
        agents = ", ".join(
            f"{family_name(algo, mode, variant)} {b.timesteps_of(algo, mode, variant):,}"
            for algo, mode, variant in b.agents
        )
        parts.append(
            f"{name}: {b.seeds} seed{'s' if b.seeds > 1 else ''} of {agents} steps, "
            f"{_BUDGET_WALL_TIME[name]}"
        )
    return "what to train and fly. " + "; ".join(parts)


# Wall time of each budget on this project's 2-core machines (the benchmark's results.json
# records each run's own wall_time_s; docs/benchmark.md and docs/scaling.md hold real runs).
_BUDGET_WALL_TIME = {
    "test": "under a minute on 2 cores",
    "quick": "a few minutes on 2 cores",
    "standard": "about 75 minutes on 2 cores (the published run's invocations and their wall "
    "times: docs/benchmark.md)",
    "full": "not timed yet, several times standard",
}


def add_benchmark(add: AddCommand) -> None:
    """Register ``benchmark``: every controller on the same held-out flights."""
    bench = add(
        "benchmark",
        _benchmark,
        "train the agents and compare every controller on the same flights",
        "Train the budget's agents on randomized rockets, fly every controller (thesis-6.1, "
        "thesis-7.2, designed, PID, LQR, MPC, agents) on the held-out test sets (nominal, "
        "randomized, random-plans, disturbed, faults), and write results.md, results.json and "
        "figures into --out. A progress bar goes to stderr, a short summary to stdout. A "
        "rerun into the same --out reuses its finished jobs.",
    )
    bench.add_argument(
        "--budget",
        choices=("test", "quick", "standard", "full"),
        default="quick",
        help=_budget_help(),
    )
    bench.add_argument(
        "--workers",
        type=int_in(1, 1024),
        default=2,
        help="jobs at a time: local processes, or the CPUs of the local Ray instance",
    )
    bench.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="run the training and evaluation jobs as local processes or as Ray tasks (needs "
        'pip install -e ".[ray]"; see docs/scaling.md)',
    )
    bench.add_argument(
        "--address",
        default=None,
        metavar="ADDR",
        help="with --backend ray: the Ray cluster this machine is a node of (auto, or "
        "HEAD:6379) (default: a new local Ray instance)",
    )
    bench.add_argument(
        "--ray-storage",
        default=None,
        metavar="URI",
        help="with --backend ray: send the jobs' models through this file system (a local "
        "path, s3://bucket/prefix, anything pyarrow.fs opens) instead of Ray's object store; "
        "either way no node needs --out",
    )
    bench.add_argument(
        "--pretrained",
        nargs="*",
        default=None,
        metavar="NAME",
        help="also fly these pretrained models (rocket-attitude pretrained lists them) on the "
        "test sets, without training them, as pretrained-NAME; --pretrained alone: all of them",
    )
    out_option(bench)


def add_publish(add: AddCommand) -> None:
    """Register ``publish``: a finished run's report and its best agents."""
    pub = add(
        "publish",
        _publish,
        "publish a finished benchmark run: its report into docs/, its best agents as pretrained",
        "Copy a finished benchmark run's results.md, figures and results.json into --docs with "
        "a README.md saying where they come from (command, commit, machine, versions, wall "
        "time), and make the best run (on the validation set) of each agent family the "
        "pretrained agent of that family, with its model card.",
    )
    pub.add_argument("run", metavar="RUN_DIR", help="the benchmark run's --out directory")
    pub.add_argument(
        "--command", required=True, help="the command that ran the benchmark, for the record"
    )
    pub.add_argument("--commit", required=True, help="the commit it ran at, for the record")
    pub.add_argument(
        "--reused-commit",
        action="append",
        default=None,
        metavar="SHA",
        help="the commit of an earlier invocation whose finished jobs the last one reused, "
        "if another than --commit, for the record; repeat it for each such commit",
    )
    pub.add_argument(
        "--docs",
        default=None,
        metavar="DIR",
        help="where the report goes (default: docs/results/BUDGET)",
    )


def add_perf(add: AddCommand) -> None:
    """Register ``perf``: env steps per second against CartPole."""
    from experiments import perf

    pf = add(
        "perf",
        _perf,
        "env steps per second against Gymnasium's CartPole-v1 and CartPoleVectorEnv, "
        "measured in the same run",
        perf.DESCRIPTION,
    )
    perf.add_arguments(pf)
