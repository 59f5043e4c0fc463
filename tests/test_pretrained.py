"""Pretrained agents: exported from a benchmark run with their cards, loaded by name, flown
by the benchmark without training; and the shipped cards say what their models fly now."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents import pretrained  # noqa: E402
from agents.flightsets import TEST_SETS  # noqa: E402
from agents.pretrained import PREFIX  # noqa: E402
from experiments import benchmark, benchmark_flying  # noqa: E402
from experiments.benchmark import Budget, Episode  # noqa: E402
from experiments.grid import Job  # noqa: E402
from rocket_env.metrics import beats  # noqa: E402

# Two seeds of one family, so that the export has a choice to make; the smallest sets.
_BUDGET = Budget(
    "tiny",
    2,
    (("ppo", "gain"),),
    {"ppo": 1500},
    validation_flights=2,
    randomized_rockets=1,
    random_plans=1,
    disturbed_rockets=1,
    fault_rockets=1,
)
_ARGS = {"command": "pytest", "commit": "0" * 40, "report": "nowhere.md"}


def _thesis_72_schedule(root: str) -> dict:
    """The design job's stand-in."""
    from dataclasses import asdict

    from baselines.schedules import SCHEDULES

    return {"schedule": asdict(SCHEDULES["thesis-7.2"])}


def _small(patch: pytest.MonkeyPatch) -> None:
    """Only the reference among the classical controllers, a stand-in for the design job,
    and no report (both take long and are tested elsewhere): the run is the agents'."""
    import experiments.report

    patch.setattr(benchmark_flying, "CLASSICAL", ("thesis-7.2",))
    patch.setattr(experiments.report, "write_report", lambda *args: None)
    patch.setattr(
        benchmark,
        "DESIGN_JOB",
        Job("design-designed", _thesis_72_schedule, (), {"stand-in": True}),
    )


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    """A tiny benchmark run, its directory."""
    out = tmp_path_factory.mktemp("bench")
    patch = pytest.MonkeyPatch()
    _small(patch)
    try:
        benchmark.run(_BUDGET, out, workers=1, progress=False)
    finally:
        patch.undo()
    return out


@pytest.fixture
def shipped(bench, tmp_path, monkeypatch):
    """The tiny run's export, installed as the package's pretrained models."""
    root = tmp_path / "pretrained"
    monkeypatch.setattr(pretrained, "ROOT", root)
    from experiments.pretrained import export

    assert export(bench, dest=root, **_ARGS) == ["ppo-gain"]
    return root


def test_publish_writes_the_report_its_provenance_and_the_models(bench, tmp_path, capsys):
    from experiments.cli import main

    (bench / "results.md").write_text("the report\n")  # the fixture skipped the report
    docs, models = tmp_path / "docs", tmp_path / "models"
    shipped = {p: p.read_bytes() for p in sorted(pretrained.ROOT.rglob("*")) if p.is_file()}
    patch = pytest.MonkeyPatch()
    patch.setattr(pretrained, "ROOT", models)
    try:
        assert (
            main(
                [
                    "publish",
                    str(bench),
                    "--command",
                    "bench cmd",
                    "--commit",
                    "abc123",
                    "--docs",
                    str(docs),
                ]
            )
            == 0
        )
    finally:
        patch.undo()
    assert capsys.readouterr().out.endswith("pretrained agents: ppo-gain\n")
    # the package's own models are untouched
    assert {p: p.read_bytes() for p in shipped} == shipped
    assert (docs / "results.md").read_text() == "the report\n"
    assert json.loads((docs / "results.json").read_text()) == json.loads(
        (bench / "results.json").read_text()
    )
    readme = (docs / "README.md").read_text()
    results = json.loads((bench / "results.json").read_text())
    for text in ("`bench cmd`", "`abc123`", f"torch {results['versions']['torch']}"):
        assert text in readme
    assert "| PPO-gain | 0 | 1,500 |" in readme and "| PPO-gain | 1 | 1,500 |" in readme
    card = json.loads((models / "ppo-gain" / "card.json").read_text())
    assert card["held_out"]["benchmark"] == {
        "budget": "tiny",
        "command": "bench cmd",
        "commit": "abc123",
        "reused_commits": [],
        "report": str(docs / "results.md"),
    }
    assert "Reused commit" not in readme
    # A run finished at another commit than its reused jobs says so, in both places.
    patch.setattr(pretrained, "ROOT", models)
    try:
        args = ["publish", str(bench), "--command", "c", "--commit", "abc123"]
        assert main([*args, "--reused-commit", "def456", "--docs", str(docs)]) == 0
    finally:
        patch.undo()
    reused = results["jobs"]["reused"]
    readme = (docs / "README.md").read_text()
    assert f"- Reused commit: `def456`, of the earlier invocation that ran the {reused} " in readme
    assert "- Commit: `abc123`, of the last invocation" in readme
    assert f"{reused} were reused from an earlier one of the same command" in readme
    card = json.loads((models / "ppo-gain" / "card.json").read_text())
    assert card["held_out"]["benchmark"]["reused_commits"] == ["def456"]
    card_readme = (models / "ppo-gain" / "README.md").read_text()
    assert "commit abc123, its reused jobs from commit def456; report:" in card_readme
    # A run made in three invocations at three commits: --reused-commit twice, in order.
    patch.setattr(pretrained, "ROOT", models)
    try:
        more = ["--reused-commit", "def456", "--reused-commit", "789abc", "--docs", str(docs)]
        assert main([*args, *more]) == 0
    finally:
        patch.undo()
    readme = (docs / "README.md").read_text()
    assert (
        f"- Reused commits: `def456`, `789abc`, of the earlier invocations that ran the {reused} "
        "reused jobs." in readme
    )
    assert f"{reused} were reused from earlier ones of the same command" in readme
    card = json.loads((models / "ppo-gain" / "card.json").read_text())
    assert card["held_out"]["benchmark"]["reused_commits"] == ["def456", "789abc"]
    assert "reused_commit" not in card["held_out"]["benchmark"]
    card_readme = (models / "ppo-gain" / "README.md").read_text()
    assert "commit abc123, its reused jobs from commits def456 and 789abc; report:" in card_readme
    # A repeated commit, or the last invocation's own, is refused before anything is written.
    before = (docs / "README.md").read_text()
    for bad in (["def456", "def456"], ["abc123"]):
        with pytest.raises(SystemExit):
            main([*args, *(x for c in bad for x in ("--reused-commit", c)), "--docs", str(docs)])
        assert "reused commit" in capsys.readouterr().err
    assert (docs / "README.md").read_text() == before
    with pytest.raises(SystemExit):
        main(["publish", str(tmp_path / "nothing"), "--command", "c", "--commit", "c"])
    assert "is not a finished benchmark run: no results.md" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("stored", "commits", "words"),
    [
        ({"reused_commit": None}, [], ""),
        ({"reused_commit": "def456"}, ["def456"], ", its reused jobs from commit def456"),
        ({"reused_commits": []}, [], ""),
        (
            {"reused_commits": ["a1", "b2", "c3"]},
            ["a1", "b2", "c3"],
            ", its reused jobs from commits a1, b2 and c3",
        ),
    ],
)
def test_a_card_reads_its_reused_commits_old_single_field_or_list(shipped, stored, commits, words):
    """A card written with the single ``reused_commit`` reads as before; one with the list
    ``reused_commits`` reads it in order, in card.json and its README alike."""
    from experiments.pretrained import card_markdown

    path = shipped / "ppo-gain" / "card.json"
    data = json.loads(path.read_text())
    entry = data["held_out"]["benchmark"]
    del entry["reused_commits"]
    entry.update(stored)
    path.write_text(json.dumps(data))
    assert pretrained.reused_commits(pretrained.card("ppo-gain").held_out["benchmark"]) == commits
    text = card_markdown(data)
    assert f"commit {entry['commit']}{words}; report:" in text


def _validation_best(run_dir) -> float:
    history = json.loads((run_dir / "evaluations.json").read_text())["evaluations"]
    return max(h["mean_reward"] for h in history)


def test_export_takes_the_seed_best_on_validation_and_its_own_held_out_flights(bench, shipped):
    scores = {s: _validation_best(bench / "agents" / f"ppo-gain-seed{s}") for s in (0, 1)}
    card = pretrained.card("ppo-gain")
    assert card.seed == max(scores, key=scores.get)
    assert card.algo == "ppo" and card.mode == "gain"
    assert "validation" in card.chosen_by
    results = json.loads((bench / "results.json").read_text())
    run = next(r for r in results["training_runs"] if r["seed"] == card.seed)
    assert card.training["env_steps"] == run["env_steps"] == 1500
    assert card.training["config"]["env"]["randomize"]  # trained on the training distribution
    episodes = [Episode(**e) for e in results["episodes"]]
    ref = {(e.set, e.flight): e.metrics for e in episodes if e.controller == "thesis-7.2"}
    mine = [e for e in episodes if e.controller == "PPO-gain" and e.seed == card.seed]
    sets = card.held_out["sets"]
    assert list(sets) == list(TEST_SETS)
    for e in mine:
        recorded = sets[e.set]["per_flight"][e.flight]
        assert recorded["windows"] == e.metrics
        assert recorded["beats"] == beats(e.metrics, ref[e.set, e.flight])
    for name, entry in sets.items():
        flown = [e for e in mine if e.set == name]
        assert entry["flights"] == len(flown) == len(entry["per_flight"])
        assert entry["beats_fraction"] == np.mean(
            [f["beats"] for f in entry["per_flight"].values()]
        )
    readme = (shipped / "ppo-gain" / "README.md").read_text()
    assert "pretrained:ppo-gain" in readme and "| `faults` |" in readme


def test_the_exported_model_flies_as_the_run_did(bench, shipped):
    import torch

    from agents.evaluate import load_model

    card = pretrained.card("ppo-gain")
    source = bench / "agents" / f"ppo-gain-seed{card.seed}" / "best_model.zip"
    ours, theirs = load_model(f"{PREFIX}ppo-gain"), load_model(source)
    obs = np.random.default_rng(0).uniform(-1, 1, (64, *ours.observation_space.shape))
    torch.set_num_threads(1)
    np.testing.assert_array_equal(
        ours.predict(obs.astype(np.float32), deterministic=True)[0],
        theirs.predict(obs.astype(np.float32), deterministic=True)[0],
    )
    # the optimizers' moments are dropped: a smaller file
    assert (shipped / "ppo-gain" / "model.zip").stat().st_size < source.stat().st_size
    for set_name, entry in card.held_out["sets"].items():
        assert pretrained.fly("ppo-gain", set_name) == {
            f: v["windows"] for f, v in entry["per_flight"].items()
        }


def test_names_cards_and_their_errors(shipped):
    assert pretrained.names() == ["ppo-gain"]
    assert pretrained.resolve("pretrained:ppo-gain") == shipped / "ppo-gain" / "model.zip"
    assert str(pretrained.resolve("some/model.zip")) == "some/model.zip"
    with pytest.raises(ValueError, match="no pretrained model named 'nope'; known: ppo-gain"):
        pretrained.resolve("pretrained:nope")
    with pytest.raises(ValueError, match="no set 'bogus'"):
        pretrained.fly("ppo-gain", "bogus")
    with pytest.raises(ValueError, match="no flights"):
        pretrained.fly("ppo-gain", "nominal", ["nominal-sideways"])
    path = shipped / "ppo-gain" / "card.json"
    path.write_text(path.read_text()[:-20])
    with pytest.raises(ValueError, match="card.json is not valid JSON"):
        pretrained.card("ppo-gain")
    path.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(ValueError, match="is not a rocket-attitude-model-card-1 file"):
        pretrained.card("ppo-gain")


def test_the_cli_lists_shows_evaluates_and_benchmarks_them(bench, shipped, tmp_path, capsys):
    from experiments.cli import main

    assert main(["pretrained"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 1 and lines[0].startswith("ppo-gain  PPO gain mode, seed ")
    assert main(["pretrained", "ppo-gain"]) == 0
    assert capsys.readouterr().out.startswith("# Pretrained agent `ppo-gain`")
    with pytest.raises(SystemExit):
        main(["pretrained", "nope"])
    assert "no pretrained model named 'nope'" in capsys.readouterr().err

    out = tmp_path / "eval"
    assert (
        main(["evaluate", "--model", "pretrained:ppo-gain", "--plan", "ramped", "--out", str(out)])
        == 0
    )
    record = json.loads((out / "metrics.json").read_text())
    nominal = pretrained.card("ppo-gain").held_out["sets"]["nominal"]["per_flight"]
    assert record["windows"] == nominal["nominal-ramped"]["windows"]

    # the benchmark flies it beside the trained agents, reusing every other job
    again = tmp_path / "again"
    shutil.copytree(bench, again)
    patch = pytest.MonkeyPatch()
    _small(patch)
    try:
        results = benchmark.run(_BUDGET, again, workers=1, progress=False, pretrained=["ppo-gain"])
    finally:
        patch.undo()
    assert results["pretrained"] == ["pretrained-ppo-gain"]
    assert results["jobs"]["finished"] == len(TEST_SETS)  # only its flights flew
    stats = results["statistics"]["pretrained-ppo-gain"]
    card = pretrained.card("ppo-gain")
    for name, entry in card.held_out["sets"].items():
        assert stats[name]["runs"] == 1 and stats[name]["beats_fraction"] == entry["beats_fraction"]
    with pytest.raises(ValueError, match="no pretrained model named 'nope'"):
        benchmark.run(_BUDGET, again, workers=1, progress=False, pretrained=["nope"])


def test_each_shipped_card_is_the_published_standard_run():
    """Every shipped model's card holds the held-out scores of its run in the committed
    ``standard`` run (docs/results/standard/results.json), whose README names its commit."""
    from experiments.benchmark_training import agent_name, family_name, run_of
    from experiments.pretrained import _held_out

    published = Path(__file__).parents[1] / "docs" / "results" / "standard"
    results = json.loads((published / "results.json").read_text())
    episodes = [Episode(**e) for e in results["episodes"]]
    families = {family_name(*run_of(r)): agent_name(*run_of(r)) for r in results["training_runs"]}
    assert pretrained.names() == sorted(families)
    provenance = (published / "README.md").read_text()
    for name in pretrained.names():
        card = pretrained.card(name)
        benchmark_entry = card.held_out["benchmark"]
        assert benchmark_entry["budget"] == "standard"
        assert benchmark_entry["report"] == "docs/results/standard/results.md"
        assert isinstance(benchmark_entry["reused_commits"], list)
        for commit in [benchmark_entry["commit"], *benchmark_entry["reused_commits"]]:
            assert f"`{commit}`" in provenance
        sizes = {s: entry["size"] for s, entry in card.held_out["sets"].items()}
        controller = families[name]  # e.g. CMA-flap+faults for cma-flap-faults
        assert card.held_out["sets"] == _held_out(episodes, controller, card.seed, sizes)


@pytest.mark.parametrize("name", pretrained.names())
def test_each_shipped_card_is_what_its_model_flies_now_on_a_sample(name):
    """The nominal flights and the first flight of every other set; all of them: -m slow."""
    card = pretrained.card(name)
    for set_name, entry in card.held_out["sets"].items():
        first = list(entry["per_flight"])[: 2 if set_name == "nominal" else 1]
        flown = pretrained.fly(name, set_name, first)
        for flight in first:
            _close(flown[flight], entry["per_flight"][flight]["windows"])


@pytest.mark.slow
@pytest.mark.parametrize("name", pretrained.names())
def test_each_shipped_card_is_what_its_model_flies_now(name):
    card = pretrained.card(name)
    for set_name, entry in card.held_out["sets"].items():
        flown = pretrained.fly(name, set_name)
        assert list(flown) == list(entry["per_flight"])
        for flight, windows in flown.items():
            _close(windows, entry["per_flight"][flight]["windows"])


def _close(flown: dict, recorded: dict) -> None:
    """Window metrics equal up to float rounding (another machine's BLAS may round the
    network's last bits otherwise)."""
    assert list(flown) == list(recorded)
    for w, m in flown.items():
        for k, v in m.items():
            r = recorded[w][k]
            if isinstance(v, float) and isinstance(r, float):
                assert v == pytest.approx(r, rel=1e-6, abs=1e-9), (w, k)
            else:
                assert v == r, (w, k)


def test_a_cma_run_is_scored_by_the_rule_that_chose_its_best_model(tmp_path):
    """validation_score follows CMAParams.select_on: with "objective" the lowest validation
    objective wins, not the zero-weight start's flights beaten (a residual ties its reference
    everywhere at generation 0); with "beaten" the flights beaten, then the objective."""
    from experiments.pretrained import validation_score

    history = [
        {"generation": 0, "beaten": 62, "objective": 1.24},
        {"generation": 5, "beaten": 30, "objective": 1.05},
        {"generation": 10, "beaten": 34, "objective": 1.10},
    ]
    (tmp_path / "evaluations.json").write_text(json.dumps({"evaluations": history}))
    for select_on, score in (("objective", (-1.05,)), ("beaten", (62.0, -1.24))):
        config = {"config": {"hyperparams": {"select_on": select_on}}}
        (tmp_path / "config.json").write_text(json.dumps(config))
        assert validation_score(tmp_path, "cma") == score
