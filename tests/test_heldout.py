"""``evaluate --set``: a model on a held-out test set beside thesis-7.2 and the classical
controllers, scored as the benchmark scored the same flights in the published run."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from agents import pretrained  # noqa: E402
from experiments.benchmark_flying import Episode  # noqa: E402
from experiments.benchmark_scores import summarize  # noqa: E402
from experiments.heldout import DEFAULT_SIZES, score_model, write_scores  # noqa: E402
from experiments.report import worse_line  # noqa: E402

_PUBLISHED = Path(__file__).parents[1] / "docs" / "results" / "standard" / "results.json"
_MODEL = "cma-flap"  # a linear law: its flights cost little


def _published(set_name: str, flights: list[str], controllers: dict[str, int | None]) -> dict:
    """The published run's statistics of `controllers` (name to training seed) on those
    flights of `set_name`, each agent's seed a run of its own (as a single model is)."""
    results = json.loads(_PUBLISHED.read_text())
    episodes = [
        replace(e, seed=None)
        for e in (Episode(**d) for d in results["episodes"])
        if e.set == set_name
        and e.flight in flights
        and e.controller in controllers
        and e.seed == controllers[e.controller]
    ]
    return {c: s[set_name] for c, s in summarize(episodes, n_resamples=200).items()}


@pytest.mark.parametrize(("set_name", "size"), [("nominal", None), ("faults", 1)])
def test_a_model_on_a_set_scores_as_the_published_benchmark_did(set_name, size):
    card = pretrained.card(_MODEL)
    record = score_model(f"pretrained:{_MODEL}", set_name, size, ("lqr",), n_resamples=200)
    assert record["controller"] == "CMA-flap"
    assert list(record["statistics"]) == ["CMA-flap", "thesis-7.2", "lqr"]
    assert len(record["episodes"]) == 3 * len(record["flights"])
    expected = _published(
        set_name, record["flights"], {"CMA-flap": card.seed, "thesis-7.2": None, "lqr": None}
    )
    for controller, entry in record["statistics"].items():
        published = expected[controller]
        for key in ("flights", "runs", "beats_fraction", "lost_flights", "windows"):
            assert entry[key] == published[key], (controller, key)
        for key in ("p_improvement",):
            assert entry[key] == pytest.approx(published[key]), (controller, key)
        assert entry["metrics"]["iae_ratio"] == pytest.approx(
            published["metrics"]["iae_ratio"], rel=1e-6
        ), controller
    if set_name == "nominal":  # the model's card records the same share and ratio
        sets = card.held_out["sets"]["nominal"]
        assert record["statistics"]["CMA-flap"]["beats_fraction"] == sets["beats_fraction"]
        iqm = record["statistics"]["CMA-flap"]["metrics"]["iae_ratio"]["iqm"]
        assert iqm == pytest.approx(sets["iae_ratio_iqm"], rel=1e-6)


def test_default_sizes_are_the_published_sets():
    from agents.flightsets import held_out_set

    published = json.loads(_PUBLISHED.read_text())["sets"]
    assert list(published) == list(DEFAULT_SIZES)
    for name, size in DEFAULT_SIZES.items():
        assert [f.name for f in held_out_set(name, size)] == published[name]


def test_bad_sets_controllers_and_models_are_named(tmp_path):
    with pytest.raises(ValueError, match="set_name"):
        score_model(f"pretrained:{_MODEL}", "windy")
    with pytest.raises(ValueError, match="'thesis-7.2'"):
        score_model(f"pretrained:{_MODEL}", "nominal", against=("thesis-7.2",))
    with pytest.raises(ValueError, match="size"):
        score_model(f"pretrained:{_MODEL}", "randomized", 0)
    with pytest.raises(ValueError, match="nominal set is its two flights"):
        score_model(f"pretrained:{_MODEL}", "nominal", 2)
    with pytest.raises(FileNotFoundError):
        score_model(tmp_path / "missing.zip", "nominal")
    (tmp_path / "file").write_text("")
    with pytest.raises(NotADirectoryError):
        write_scores({}, tmp_path / "file")


def test_the_cli_prints_the_table_and_writes_scores(tmp_path, capsys):
    from experiments.cli import main

    out = tmp_path / "scores"
    args = ["evaluate", "--model", f"pretrained:{_MODEL}", "--set", "nominal", "--out", str(out)]
    assert main([*args, "--against", "none"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"pretrained:{_MODEL} on the nominal set (2 flights)"
    assert lines[1].split()[:3] == ["controller", "beats", "thesis-7.2"]
    assert [line.split()[0] for line in lines[2:4]] == ["CMA-flap", "thesis-7.2"]
    card = pretrained.card(_MODEL).held_out["sets"]["nominal"]  # what the benchmark recorded
    assert lines[2].split()[1] == f"{card['beats_fraction']:.0%}"
    assert lines[2].endswith(f"{card['lost_flights']}/2")
    record = json.loads((out / "scores.json").read_text())
    assert list(record["statistics"]) == ["CMA-flap", "thesis-7.2"]
    entry = record["statistics"]["CMA-flap"]  # what keeps it from beating thesis-7.2
    assert lines[4] == f"CMA-flap is worse than thesis-7.2 on: {worse_line(entry)}"
    assert (worse_line(entry) == "nowhere") == (entry["beats_fraction"] == 1.0)

    for extra, message in (
        (["--episodes", "3"], "--episodes go with --plan"),
        (["--randomize", "--seed", "1"], "--seed, --randomize go with --plan"),
        (["--against", "nope"], "against='nope'"),
        (["--against", "none", "lqr"], "--against none flies thesis-7.2 alone"),
        (["--size", "2"], "takes no size"),
    ):
        with pytest.raises(SystemExit):
            main([*args, *extra])
        assert message in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["evaluate", "--model", "m.zip", "--plan", "ramped", "--size", "3", "--out", "x"])
    assert "--size and --against go with --set" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # one of --plan and --set
        main(["evaluate", "--model", "m.zip", "--plan", "ramped", "--set", "nominal", "--out", "x"])
    assert "not allowed with argument" in capsys.readouterr().err
