"""Publish a finished benchmark run into the repository: its report under ``docs/`` and its best
agents as the package's pretrained models.

``rocket-attitude publish RUN_DIR --command CMD --commit SHA`` calls :func:`publish`, which
writes into ``docs/results/<budget>/``:

=====================  =====================================================================
file                   content
=====================  =====================================================================
``README.md``          where the run came from: the command, the commit, the machine, the
                       package versions, the wall time and each training run's cost
``results.md``         the run's report (:mod:`experiments.report`), figures beside it
``*.png``              the report's figures
``results.json``       every flight's metrics and the statistics, from which the report and
                       the figures are made
=====================  =====================================================================

and exports the best run of every agent family (on the validation set) as a pretrained model
with its card (:func:`experiments.pretrained.export`), its card pointing at that report.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from experiments.benchmark_training import agent_name, run_of
from experiments.pretrained import export
from experiments.report import overview_table
from rocket_env.io import atomic_open

__all__ = ["check_reused_commits", "provenance_markdown", "publish"]

_FILES = ("results.md", "results.json")


def _machine() -> str:
    return (
        f"{platform.system()} {platform.release()}, {platform.machine()}, "
        f"{os.cpu_count()} CPUs ({platform.processor() or 'processor not reported'})"
    )


def provenance_markdown(
    results: Mapping[str, Any],
    *,
    command: str,
    commit: str,
    machine: str,
    reused_commits: Sequence[str] = (),
) -> str:
    """The ``README.md`` of a published run: where its numbers come from. `reused_commits`
    are the commits of the earlier invocations whose jobs the last one reused, if those were
    others than `commit` (:func:`check_reused_commits`)."""
    budget = results["budget"]["name"]
    jobs = results["jobs"]
    reused = check_reused_commits(commit, reused_commits)
    several = len(reused) > 1
    commits = (
        [f"- Commit: `{commit}`"]
        if not reused
        else [
            f"- Commit: `{commit}`, of the last invocation: the jobs it ran, the statistics, "
            "the report and the figures.",
            f"- Reused commit{'s' if several else ''}: "
            + ", ".join(f"`{c}`" for c in reused)
            + f", of the earlier invocation{'s' if several else ''} that ran the "
            f"{jobs['reused']} reused jobs.",
        ]
    )
    lines = [
        f"# The `{budget}` benchmark run",
        "",
        "[results.md](results.md) is the report of this run, with its figures beside it; "
        "[results.json](results.json) holds every flight's metrics and the statistics. "
        "[docs/benchmark.md](../../benchmark.md) describes the method and how to read the "
        "report, [docs/metrics.md](../../metrics.md) every metric.",
        "",
        "## At a glance",
        "",
        f"Per test set, the share of flights that beat {results['reference']} and the IQM "
        f"IAE ratio to it (below 1 is better); results.md has the intervals and the rest.",
        "",
        *overview_table(results),
        "",
        "## Where it comes from",
        "",
        f"- Command: `{command}`",
        *commits,
        f"- Machine: {machine}, shared with other work while it ran.",
        "- Versions: "
        + ", ".join(f"{k} {v}" for k, v in results["versions"].items() if v is not None)
        + ".",
        f"- Jobs: {sum(jobs.values())}, of which {jobs['finished']} ran in the last "
        f"invocation and {jobs['reused']} were reused from "
        f"{'earlier ones' if several else 'an earlier one'} of the same "
        f"command (a rerun reuses finished jobs); {jobs['failed']} failed. The last "
        f"invocation took {results['wall_time_s']:.0f} s of wall time.",
        "- Published with `rocket-attitude publish` (`experiments/publish.py`); the "
        "pretrained agents exported from it are in `agents/pretrained_models/` "
        "([docs/pretrained.md](../../pretrained.md)).",
        "",
        "## Training runs",
        "",
        "Each run's own cost, as its `train_info.json` recorded it (wall time on the shared "
        "machine, two jobs at a time):",
        "",
        "| agent | seed | env steps | wall time |",
        "|---|---|---|---|",
    ]
    for r in results["training_runs"]:
        lines.append(
            f"| {agent_name(*run_of(r))} | {r['seed']} | {int(r['env_steps']):,} | "
            f"{r['wall_time_s']:.0f} s |"
        )
    lines.append("")
    return "\n".join(lines)


def check_reused_commits(commit: str, reused_commits: Sequence[str]) -> list[str]:
    """`reused_commits` as a list, checked: each given once, none of them `commit`.

    Raises
    ------
    ValueError
        If a commit repeats, is `commit`, or `reused_commits` is a single string (a sequence
        of its characters).

    Examples
    --------
    >>> check_reused_commits("c", ["a", "b"])
    ['a', 'b']
    >>> check_reused_commits("c", ["a", "c"])
    Traceback (most recent call last):
    ...
    ValueError: reused commit 'c' is the commit of the last invocation
    """
    if isinstance(reused_commits, str):
        raise ValueError(f"reused commits must be a list of commits, not {reused_commits!r}")
    out: list[str] = []
    for c in reused_commits:
        if c == commit:
            raise ValueError(f"reused commit {c!r} is the commit of the last invocation")
        if c in out:
            raise ValueError(f"reused commit {c!r} is given twice")
        out.append(c)
    return out


def publish(
    run_dir: str | os.PathLike[str],
    *,
    command: str,
    commit: str,
    reused_commits: Sequence[str] = (),
    docs: str | os.PathLike[str] | None = None,
    models: str | os.PathLike[str] | None = None,
) -> tuple[Path, list[str]]:
    """Publish the benchmark run in `run_dir`; return the docs folder and the models written.

    Parameters
    ----------
    run_dir : str or os.PathLike
        A finished benchmark run's directory (its ``results.json``, report and ``agents/``).
    command, commit : str
        The command that ran it and the commit it ran at, recorded in ``README.md`` and in
        every model card.
    reused_commits : sequence of str, optional
        The commits of the earlier invocations whose finished jobs the last one reused, when
        those were other commits than `commit` (a run made in three invocations at three
        commits has two); recorded beside it, in order. Default: none.
    docs : str or os.PathLike, optional
        Where the report goes. Default ``docs/results/<budget>`` of the working directory.
    models : str or os.PathLike, optional
        Where the pretrained models go. Default :data:`agents.pretrained.ROOT`, read when
        called.

    Raises
    ------
    FileNotFoundError
        If `run_dir` has no ``results.json`` or ``results.md``.
    ValueError
        If a training run has no validation record, or `reused_commits` repeats a commit or
        holds `commit`.
    """
    reused = check_reused_commits(commit, reused_commits)
    src = Path(run_dir)
    for name in _FILES:
        if not (src / name).is_file():
            raise FileNotFoundError(f"{src} is not a finished benchmark run: no {name}")
    results = json.loads((src / "results.json").read_text())
    dest = Path(docs) if docs is not None else Path("docs/results") / results["budget"]["name"]
    dest.mkdir(parents=True, exist_ok=True)
    for path in [*(src / n for n in _FILES), *sorted(src.glob("*.png"))]:
        shutil.copyfile(path, dest / f".{path.name}.tmp")
        os.replace(dest / f".{path.name}.tmp", dest / path.name)
    with atomic_open(dest / "README.md", "w") as f:
        f.write(
            provenance_markdown(
                results,
                command=command,
                commit=commit,
                machine=_machine(),
                reused_commits=reused,
            )
        )
    written = export(
        src,
        command=command,
        commit=commit,
        reused_commits=reused,
        report=str(dest / "results.md"),
        dest=models,
    )
    return dest, written
