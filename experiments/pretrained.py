"""Export a benchmark run's best agents as the package's pretrained models, with their cards.

:func:`export`, which ``rocket-attitude publish`` calls (:mod:`experiments.publish`), picks
for every agent family (algorithm and action mode) of the run the seed whose
``best_model.zip`` did best on the validation set (:func:`validation_score`; a test set never
chooses), and writes its model, config and model card into
``agents/pretrained_models/<algo>-<mode>/``
(:mod:`agents.pretrained` gives the files). The card's held-out scores are that run's own
flights in the benchmark's ``results.json``, with thesis-7.2's on the same flights.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from agents import pretrained as shipped
from agents.pretrained import CARD_FORMAT, card, reused_commits
from experiments.benchmark_budgets import VARIANTS
from experiments.benchmark_flying import Episode, sha256_of
from experiments.benchmark_scores import REFERENCE, summarize
from experiments.benchmark_training import agent_name, family_name, run_folder, run_of
from rocket_env.io import atomic_open
from rocket_env.metrics import beats

__all__ = ["card_markdown", "export", "validation_score"]

_DISTRIBUTION = (
    "the benchmark's training distribution (agents.flightsets.training_env, "
    "docs/benchmark.md): a new randomized rocket every episode on the training plan, "
    "best model chosen on the validation set"
)


def _selection_rule(run_dir: Path, algo: str) -> str:
    """The rule that chose the best model of the run at `run_dir`: an SB3 run's
    ``"mean return"``; a CMA-ES run's ``"objective"`` or ``"flights beaten, then
    objective"`` (``CMAParams.select_on`` in its ``config.json``; the latter for a run from
    before the field)."""
    if algo != "cma":
        return "mean return"
    config = json.loads((run_dir / "config.json").read_text())["config"]
    objective = config["hyperparams"].get("select_on", "beaten") == "objective"
    return "objective" if objective else "flights beaten, then objective"


def validation_score(run_dir: Path, algo: str) -> tuple[float, ...]:
    """How well the run's ``best_model.zip`` did on the validation set, higher is better, by
    the rule that chose it (``evaluations.json``): an SB3 run's best validation mean
    return; a CMA-ES run's (flights beaten, -objective), or with ``select_on="objective"``
    its -objective (the zero-weight start of a residual ties the reference on every flight,
    so the flights beaten would pick it).

    Raises
    ------
    ValueError
        If the run has no validation record.
    """
    path = run_dir / "evaluations.json"
    try:
        history = json.loads(path.read_text())["evaluations"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"run {run_dir} has no readable validation record {path}") from exc
    if not history:
        raise ValueError(f"run {run_dir} has no validation in {path}")
    rule = _selection_rule(run_dir, algo)
    if rule == "objective":
        return max((-float(h["objective"]),) for h in history)
    if algo == "cma":
        return max((float(h["beaten"]), -float(h["objective"])) for h in history)
    return (max(float(h["mean_reward"]) for h in history),)


def _strip_optimizers(src: Path, dest: Path, algo: str) -> None:
    """Save the SB3 model at `src` to `dest` without its optimizers' running moments (a
    third of a SAC file, useless for flying); its policy is unchanged."""
    from agents.callbacks import save_model_atomic
    from agents.train import ALGORITHM_CLASSES

    model = ALGORITHM_CLASSES[algo].load(src, device="cpu")
    for name in model._get_torch_save_params()[0]:
        if name.endswith("optimizer"):
            obj: Any = model
            for part in name.split("."):
                obj = getattr(obj, part)
            obj.state.clear()
    save_model_atomic(model, dest)


def _held_out(
    episodes: Sequence[Episode], controller: str, seed: int, sizes: Mapping[str, int]
) -> dict[str, Any]:
    """The held-out scores of one run: per set its statistics and every flight's metrics."""
    mine = [e for e in episodes if e.controller == controller and e.seed == seed]
    reference = {(e.set, e.flight): e.metrics for e in episodes if e.controller == REFERENCE}
    stats = summarize([*mine, *(e for e in episodes if e.controller == REFERENCE)])[controller]
    sets: dict[str, Any] = {}
    for e in mine:
        entry = sets.setdefault(
            e.set,
            {
                "size": sizes[e.set],
                "flights": stats[e.set]["flights"],
                "beats_fraction": stats[e.set]["beats_fraction"],
                "iae_ratio_iqm": stats[e.set]["metrics"]["iae_ratio"]["iqm"],
                "lost_flights": stats[e.set]["lost_flights"],
                "per_flight": {},
            },
        )
        entry["per_flight"][e.flight] = {
            "windows": e.metrics,
            "beats": beats(e.metrics, reference[e.set, e.flight]),
        }
    return sets


def card_markdown(data: Mapping[str, Any]) -> str:
    """The card for people (``README.md``) from ``card.json``'s content."""
    t, h = data["training"], data["held_out"]
    reused = reused_commits(h["benchmark"])
    lines = [
        f"# Pretrained agent `{data['name']}`",
        "",
        f"{data['algo'].upper()} in {data['mode']} mode, training seed {data['seed']}. "
        f"Load it as `pretrained:{data['name']}` (`rocket-attitude evaluate --model "
        f"pretrained:{data['name']} ...`, or `agents.evaluate.load_model`).",
        "",
        "## Training",
        "",
        f"- Trained on {t['distribution']}.",
        f"- {t['env_steps']:,} env steps in {t['wall_time_s']:.0f} s of wall time "
        "(2 shared cores).",
        f"- Chosen: {data['chosen_by']}.",
        "- Versions: " + ", ".join(f"{k} {v}" for k, v in t["versions"].items()) + ".",
        f"- The config is `config.json` beside this file; the run's `best_model.zip` had "
        f"SHA-256 `{t['source_sha256']}`.",
        "",
        "## Held-out scores",
        "",
        f"From the `{h['benchmark']['budget']}` benchmark run (`{h['benchmark']['command']}`, "
        f"commit {h['benchmark']['commit']}"
        + (
            ""
            if not reused
            else f", its reused jobs from commit{'s' if len(reused) > 1 else ''} " + _and(reused)
        )
        + f"; report: `{h['benchmark']['report']}`). "
        "Each flight is compared with thesis-7.2's on the same flight "
        "(docs/metrics.md).",
        "",
        "| test set | flights | beats thesis-7.2 | IQM IAE ratio | lost control |",
        "|---|---|---|---|---|",
    ]
    for name, s in h["sets"].items():
        lost = "—" if s["lost_flights"] is None else str(s["lost_flights"])
        lines.append(
            f"| `{name}` | {s['flights']} | {s['beats_fraction']:.0%} | "
            f"{s['iae_ratio_iqm']:.3f} | {lost} |"
        )
    lines += [
        "",
        "`card.json` holds every flight's window metrics; the test suite flies the model "
        "and checks them.",
        "",
    ]
    return "\n".join(lines)


def export(
    bench_dir: str | os.PathLike[str],
    *,
    command: str,
    commit: str,
    report: str,
    reused_commits: Sequence[str] = (),
    dest: str | os.PathLike[str] | None = None,
) -> list[str]:
    """Export the best run of every agent family of the benchmark run in `bench_dir` as a
    pretrained model into `dest`; return the names written.

    Parameters
    ----------
    bench_dir : str or os.PathLike
        A finished benchmark run's directory (``results.json``, ``agents/``).
    command, commit, report : str
        The command that ran the benchmark, the commit it ran at, and where its committed
        report is: recorded in every card.
    reused_commits : sequence of str, optional
        The commits of the earlier invocations whose jobs the benchmark's last one reused,
        if others than `commit`: recorded in every card as ``reused_commits``, a list.
        Default none.
    dest : str or os.PathLike, optional
        Where the models go. Default :data:`agents.pretrained.ROOT`, the package's, read
        when called.

    Raises
    ------
    FileNotFoundError
        If `bench_dir` has no ``results.json``.
    ValueError
        If a run has no validation record.
    """
    bench = Path(bench_dir)
    results = json.loads((bench / "results.json").read_text())
    episodes = [Episode(**e) for e in results["episodes"]]
    budget = results["budget"]
    sizes = {
        "nominal": 1,
        "randomized": budget["randomized_rockets"],
        "random-plans": budget["random_plans"],
        "disturbed": budget["disturbed_rockets"],
        "faults": budget["fault_rockets"],
    }
    families: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for r in results["training_runs"]:
        families.setdefault(run_of(r), []).append(r)
    written = []
    for (algo, mode, variant), runs in families.items():
        scored = [(validation_score(bench / run_folder(r), algo), r) for r in runs]
        best = max(scored, key=lambda x: x[0])[1]
        run_dir = bench / run_folder(best)
        name = family_name(algo, mode, variant)
        info = json.loads((run_dir / "train_info.json").read_text())
        config = json.loads((run_dir / "config.json").read_text())
        data = {
            "format": CARD_FORMAT,
            "name": name,
            "algo": algo,
            "mode": mode,
            "seed": best["seed"],
            "chosen_by": (
                f"the best validation score of its {len(runs)} seeds (seeds "
                f"{sorted(r['seed'] for r in runs)}; "
                + _selection_rule(run_dir, algo)
                + " on the validation flights)"
            ),
            "training": {
                "config": config["config"],
                "distribution": _DISTRIBUTION
                + (
                    f"; the variant {variant!r} of its default config "
                    f"(experiments.benchmark_budgets.VARIANTS: {VARIANTS[variant]})"
                    if variant
                    else ""
                ),
                "env_steps": int(best["env_steps"]),
                "wall_time_s": float(best["wall_time_s"]),
                "versions": info["versions"],
                "source_sha256": sha256_of(run_dir / "best_model.zip"),
            },
            "held_out": {
                "benchmark": {
                    "budget": budget["name"],
                    "command": command,
                    "commit": commit,
                    "reused_commits": list(reused_commits),
                    "report": report,
                },
                "sets": _held_out(episodes, agent_name(algo, mode, variant), best["seed"], sizes),
            },
        }
        _write_model(run_dir, Path(shipped.ROOT if dest is None else dest) / name, algo, data)
        written.append(name)
    return written


def _write_model(run_dir: Path, folder: Path, algo: str, data: Mapping[str, Any]) -> None:
    """Write one pretrained model's folder whole: built beside it, then swapped in."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}-", dir=folder.parent))
    tmp.chmod(0o755)  # mkdtemp's folder is its owner's alone; a package's is everyone's
    try:
        if algo == "cma":
            shutil.copyfile(run_dir / "best_model.zip", tmp / "model.zip")
        else:
            _strip_optimizers(run_dir / "best_model.zip", tmp / "model.zip", algo)
        shutil.copyfile(run_dir / "config.json", tmp / "config.json")
        with atomic_open(tmp / "card.json", "w") as f:
            json.dump(data, f, indent=1, allow_nan=False)
            f.write("\n")
        with atomic_open(tmp / "README.md", "w") as f:
            f.write(card_markdown(data))
        old = folder.with_name(f".{folder.name}-old")
        if folder.exists():
            folder.rename(old)
        tmp.rename(folder)
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if folder.parent.resolve() == shipped.ROOT.resolve():
        card(folder.name)  # it reads back


def _and(items: Sequence[str]) -> str:
    """`items` in words: ``a``, ``a and b``, ``a, b and c``."""
    return items[0] if len(items) == 1 else f"{', '.join(items[:-1])} and {items[-1]}"
