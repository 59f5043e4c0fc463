"""The benchmark: the "beats" rule, its statistics on hand-made flights, the training and
flying jobs, and an end-to-end run at the test budget."""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.flightsets import SEED_RANGES, TEST_SETS  # noqa: E402
from experiments.benchmark import (  # noqa: E402
    BUDGETS,
    CLASSICAL,
    Budget,
    Episode,
    held_out_sets,
    run,
    summarize,
    training_configs,
)
from experiments.benchmark_budgets import VARIANTS  # noqa: E402
from experiments.benchmark_training import agent_name, training_jobs  # noqa: E402
from experiments.report import worse_line  # noqa: E402
from rocket_env.metrics import beats  # noqa: E402

_WINDOWS = {
    "roll": {"channel": "roll", "length_s": 5.0},
    "pitch_up": {"channel": "pitch", "length_s": 5.0},
}


def _w(overshoot: float, settling: float | None, error: float, iae: float = 1.0) -> dict:
    return {
        "overshoot_deg": overshoot,
        "settled": settling is not None,
        "settling_time_s": settling,
        "steady_state_error_deg": error,
        "iae_deg_s": iae,
        "time_at_flap_limit_s": 0.0,
    }


def _episode(controller, flight, seed, roll, pitch, lost=None):
    return Episode(
        controller, "s", flight, "ramped", seed, {"roll": roll, "pitch_up": pitch}, _WINDOWS, lost
    )


def test_statistics_of_hand_made_flights():
    """thesis-7.2 and an agent of two seeds on two flights, every number by hand."""
    ref = [
        _episode("thesis-7.2", "a", None, _w(10.0, None, 1.0, 30.0), _w(2.0, None, 1.0, 10.0)),
        _episode("thesis-7.2", "b", None, _w(10.0, 4.0, 1.0, 60.0), _w(2.0, 3.0, 1.0, 20.0)),
    ]
    agent = [
        # seed 0 beats on both flights, with half the IAE (ratio 0.5)
        _episode("A", "a", 0, _w(1.0, 2.0, 0.1, 15.0), _w(0.0, 2.0, 0.1, 5.0), lost=False),
        _episode("A", "b", 0, _w(1.0, 2.0, 0.1, 30.0), _w(0.0, 2.0, 0.1, 10.0), lost=False),
        # seed 1 does not settle in pitch on flight a (worse than nothing? no: both unsettled,
        # no worse), overshoots on b, IAE ratios 2 and 1 (a tie)
        _episode("A", "a", 1, _w(1.0, 2.0, 0.1, 60.0), _w(0.0, None, 0.1, 20.0), lost=True),
        _episode("A", "b", 1, _w(20.0, 2.0, 0.1, 60.0), _w(0.0, 2.0, 0.1, 20.0), lost=False),
    ]
    out = summarize(ref + agent, n_resamples=500)
    a = out["A"]["s"]
    assert (a["runs"], a["flights"], a["windows"]) == (2, 2, ["roll", "pitch_up"])
    assert a["beats_fraction"] == pytest.approx(3 / 4)  # all but seed 1 on flight b
    # P(IAE < reference's): flight a: seed 0 lower (1), seed 1 higher (0) -> 1/2;
    # flight b: seed 0 lower (1), seed 1 tied (1/2) -> 3/4; the mean 5/8
    assert a["p_improvement"] == pytest.approx(5 / 8)
    assert a["lost_flights"] == 1
    assert out["thesis-7.2"]["s"]["lost_flights"] is None  # not reported: not counted
    # what keeps A from it: seed 1's roll overshoot on flight b, 1 unit of 4; the reference
    # is worse than itself nowhere
    assert {k: v for k, v in a["worse_fraction"].items() if v} == {"roll.overshoot_deg": 0.25}
    assert list(a["worse_fraction"])[:3] == [
        "roll.overshoot_deg",
        "roll.settling_time_s",
        "roll.steady_state_error_deg",
    ]
    assert len(a["worse_fraction"]) == 6
    assert not any(out["thesis-7.2"]["s"]["worse_fraction"].values())
    # IAE ratios 0.5, 0.5, 2, 1: IQM of the middle two, (0.5 + 1) / 2
    assert a["metrics"]["iae_ratio"]["iqm"] == pytest.approx(0.75)
    assert a["iae_ratios"] == [[0.5, 0.5], [2.0, 1.0]]
    # pitch settling 2, 2, 5 (not settled: the window's length), 2 -> IQM (2 + 2) / 2;
    # settled 3 of 4
    assert a["metrics"]["pitch_up.settling_time_s"]["iqm"] == pytest.approx(2.0)
    assert a["settled_fraction"]["pitch_up"] == pytest.approx(0.75)
    ref_pitch = out["thesis-7.2"]["s"]["metrics"]["pitch_up.settling_time_s"]
    assert ref_pitch["iqm"] == pytest.approx(4.0)  # (5 + 3) / 2: the unsettled one counts
    assert out["thesis-7.2"]["s"]["settled_fraction"]["pitch_up"] == 0.5
    for entry in out["A"]["s"]["metrics"].values():
        assert entry["ci_low"] <= entry["iqm"] <= entry["ci_high"]
    assert a["metrics"]["roll.overshoot_deg"]["ci_low"] >= 0.0
    with pytest.raises(ValueError, match="misses flights"):
        summarize(ref + agent[:3])
    with pytest.raises(ValueError, match="thesis-7.2 did not fly"):
        summarize(agent)


def test_sets_with_different_windows_are_scored_by_channel():
    windows_b = {"roll_1": {"channel": "roll", "length_s": 4.0}}
    ref = [
        _episode("thesis-7.2", "a", None, _w(10.0, None, 1.0), _w(2.0, None, 1.0)),
        Episode("thesis-7.2", "s", "b", "random", None, {"roll_1": _w(4.0, None, 3.0)}, windows_b),
    ]
    out = summarize(ref, n_resamples=200)["thesis-7.2"]["s"]
    assert out["windows_are"] == "channels" and out["windows"] == ["roll", "pitch"]
    # roll: flight a's roll window (10) and flight b's roll_1 (4); pitch: flight a only
    assert out["metrics"]["roll.overshoot_deg"]["iqm"] == pytest.approx(7.0)
    # unsettled: each window at its own length, 5 and 4
    assert out["metrics"]["roll.settling_time_s"]["iqm"] == pytest.approx(4.5)
    assert out["metrics"]["pitch.overshoot_deg"]["iqm"] == pytest.approx(2.0)
    # by channel: flight a is worse in its roll window's error, b in roll_1's overshoot (both
    # unsettled: a tie), and in pitch nowhere; a flight counts once per channel and metric
    agent = [
        _episode("A", "a", None, _w(10.0, None, 2.0), _w(2.0, None, 1.0)),
        Episode("A", "s", "b", "random", None, {"roll_1": _w(5.0, None, 3.0)}, windows_b),
    ]
    a = summarize(ref + agent, n_resamples=200)["A"]["s"]
    assert worse_line(a) == "roll overshoot 50%, roll ss error 50%"
    assert a["worse_fraction"] == {
        "roll.overshoot_deg": 0.5,
        "roll.settling_time_s": 0.0,
        "roll.steady_state_error_deg": 0.5,
        "pitch.overshoot_deg": 0.0,
        "pitch.settling_time_s": 0.0,
        "pitch.steady_state_error_deg": 0.0,
    }
    # a flight that does not reach a window counts there as "missed", not nowhere
    short = [agent[0], replace(agent[1], metrics={})]
    a = summarize(ref + short, n_resamples=200)["A"]["s"]
    assert a["beats_fraction"] == 0.0
    assert a["worse_fraction"]["roll.missed"] == 0.5
    assert worse_line(a) == "roll ss error 50%, roll not reached 50%"  # b reached nothing
    assert worse_line({}) == "not counted"


def test_budgets_are_valid_and_whole_rollouts():
    """A budget that is not a whole number of rollouts (PPO's 1500 steps, a CMA-ES
    generation of the flap-mode defaults: population x flights x 150 steps, 230 400 by
    docs/learners.md) would be rounded up, and the benchmark would train more than it says."""
    from agents.config import default_config

    hp = default_config("cma", "flap").hyperparams
    assert hp.population * (hp.train_rockets + 1) * len(hp.plans) * 150 == 230_400
    for budget in BUDGETS.values():
        for algo, mode, variant in budget.agents:
            steps = budget.timesteps_of(algo, mode, variant)
            assert steps > 0
            if algo == "ppo":
                assert steps % 1500 == 0
            if algo == "cma":  # the agent's own generation: population x flights x 150
                changes = {"hyperparams": VARIANTS[variant]} if variant else {}
                own = default_config(algo, mode, **changes).rollout_steps
                assert steps % own == 0, (budget.name, algo, mode, variant)
    assert BUDGETS["standard"].timesteps_of("cma", "flap", "lqr") == 100 * 345_600
    assert BUDGETS["standard"].timesteps_of("cma", "flap", "faults") == 600 * 230_400
    assert ("cma", "flap", "") in BUDGETS["quick"].agents
    assert ("cma", "flap", "faults") in BUDGETS["standard"].agents
    with pytest.raises(ValueError, match="variant='windy'"):
        Budget("bad", 1, (("cma", "flap", "windy"),), {"cma": 1})
    with pytest.raises(ValueError, match=r"variant 'faults' changes \['faults', 'lost_penalty'\]"):
        Budget("bad", 1, (("ppo", "flap", "faults"),), {"ppo": 1500})
    with pytest.raises(ValueError, match="agent 'cma' is not"):
        Budget("bad", 1, ("cma",), {"cma": 1})
    with pytest.raises(ValueError, match=r"no timesteps for \['td3-gain'\]"):
        Budget("bad", 1, (("td3", "gain"),), {"ppo": 1500})
    with pytest.raises(ValueError, match="seeds"):
        Budget("bad", 0, (("ppo", "gain"),), {"ppo": 1500})
    with pytest.raises(ValueError, match=r"timesteps keys \['ppo-falp'\] name no agent"):
        Budget("bad", 1, (("ppo", "flap"),), {"ppo": 1500, "ppo-falp": 3000})
    for steps in (0, -1500, 1500.0, True):  # a budget key's steps name the key
        with pytest.raises(ValueError, match=r"timesteps\['ppo-flap'\]="):
            Budget("bad", 1, (("ppo", "flap"),), {"ppo": 1500, "ppo-flap": steps})
    mixed = Budget("mixed", 1, (("ppo", "gain"), ("ppo", "flap")), {"ppo": 1, "ppo-flap": 2})
    assert (mixed.timesteps_of("ppo", "gain"), mixed.timesteps_of("ppo", "flap")) == (1, 2)
    with pytest.raises(ValueError, match="budget"):
        run("enormous", "unused")
    # the sets grow with the budget; standard has at least 32 randomized rockets
    sizes = [
        sum(len(f) for f in held_out_sets(BUDGETS[b]).values())
        for b in ("test", "quick", "standard")
    ]
    assert sizes == sorted(sizes)
    assert len(held_out_sets(BUDGETS["standard"])["randomized"]) >= 2 * 32


def test_every_agent_trains_on_the_training_distribution():
    for budget in BUDGETS.values():
        for config in training_configs(budget):
            env = config["env"]
            assert env["randomize"] and env["fault"] is None
            assert env["plan"] == "random"
            assert config["seed"] in SEED_RANGES["training"]
            assert config["eval"]["flights"] == budget.validation_flights
    # the faults variant: CMA-ES's flap defaults but for the faults and the loss's cost
    from agents.config import default_config
    from rocket_env.disturbances import FAULTS

    jobs = {job.name: job for job in training_jobs(BUDGETS["standard"])}
    plain = jobs["train-cma-flap-seed1"].spec["config"]["hyperparams"]
    faulted = jobs["train-cma-flap-faults-seed1"].spec
    assert faulted["variant"] == "faults" and "variant" not in jobs["train-cma-flap-seed1"].spec
    assert faulted["config"]["hyperparams"] == {
        **plain,
        "faults": list(FAULTS),
        "lost_penalty": 10.0,
    }
    assert plain == default_config("cma", "flap").hyperparams.to_dict()


def test_training_jobs_train_each_agent_for_its_own_budget(tmp_path, monkeypatch):
    import experiments.benchmark as benchmark
    import experiments.benchmark_training
    from experiments.backends import LocalBackend

    calls = []

    def fake_training(config, run_dir, root):  # what the job would train
        calls.append((config["algo"], config["env"]["action_mode"], config["total_timesteps"]))
        return {"wall_time_s": 0.0, "env_steps": config["total_timesteps"]}

    monkeypatch.setattr(experiments.benchmark_training, "_train_one", fake_training)
    agents = (("ppo", "gain"), ("ppo", "flap"))
    budget = Budget("mixed", 1, agents, {"ppo": 1500, "ppo-flap": 3000})
    runs = benchmark.train_agents(budget, tmp_path, backend=LocalBackend(1))
    assert calls == [("ppo", "gain", 1500), ("ppo", "flap", 3000)]
    assert [r["env_steps"] for r in runs] == [1500, 3000]
    record = json.loads((tmp_path / "jobs" / "train-ppo-flap-seed0.json").read_text())
    assert record["spec"]["timesteps"] == 3000
    assert record["spec"]["config"]["total_timesteps"] == 3000
    assert record["spec"]["config"]["env"]["error_integral"]  # the flap-mode default


def test_a_changed_training_config_reruns_the_job_and_the_same_one_is_reused(tmp_path, monkeypatch):
    """The training job's spec holds the whole config: a rerun with the same defaults reuses
    the job, a changed default runs it again."""
    import agents.config
    import experiments.benchmark as benchmark
    import experiments.benchmark_training
    from experiments.backends import LocalBackend

    calls = []

    def fake_training(config, run_dir, root):
        calls.append(config)
        return {"wall_time_s": 0.0, "env_steps": config["total_timesteps"]}

    monkeypatch.setattr(experiments.benchmark_training, "_train_one", fake_training)
    budget = Budget("one", 1, (("ppo", "flap"),), {"ppo": 1500})
    benchmark.train_agents(budget, tmp_path, backend=LocalBackend(1))
    benchmark.train_agents(budget, tmp_path, backend=LocalBackend(1))
    assert len(calls) == 1
    record = json.loads((tmp_path / "jobs" / "train-ppo-flap-seed0.json").read_text())
    assert calls[0] == record["spec"]["config"]  # the job trains the config its spec holds
    original = agents.config.default_config
    monkeypatch.setattr(
        agents.config,
        "default_config",
        lambda *a, **k: original(*a, **k).replace(hyperparams={"gamma": 0.95}),
    )
    benchmark.train_agents(budget, tmp_path, backend=LocalBackend(1))
    assert len(calls) == 2 and calls[1]["hyperparams"]["gamma"] == 0.95


def test_benchmark_runs_end_to_end_at_the_test_budget(tmp_path, capsys):
    from experiments.cli import main

    results = run("test", tmp_path, workers=1)
    captured = capsys.readouterr()
    assert captured.out == ""  # the progress bar goes to stderr
    assert "finished=" in captured.err and "reused=" in captured.err and "failed=0" in captured.err
    on_disk = json.loads((tmp_path / "results.json").read_text())
    sets = list(TEST_SETS)
    assert list(on_disk["sets"]) == sets
    controllers = [*CLASSICAL, "PPO-gain", "SAC-flap"]
    assert list(on_disk["statistics"]) == controllers
    for controller in controllers:
        assert list(on_disk["statistics"][controller]) == sets
        for entry in on_disk["statistics"][controller].values():
            assert 0.0 <= entry["beats_fraction"] <= 1.0
            assert 0.0 <= entry["p_improvement"] <= 1.0
            assert 0 <= entry["lost_flights"] <= entry["runs"] * entry["flights"]
            assert {"iae_ratio", "iae_deg_s", "time_at_flap_limit_s"} <= set(entry["metrics"])
            for m in entry["metrics"].values():
                assert set(m) == {"iqm", "ci_low", "ci_high"}
                assert m["ci_low"] <= m["iqm"] <= m["ci_high"]
                assert m["ci_low"] >= 0.0  # every metric is non-negative
    # thesis-7.2 against itself: a tie on every flight
    ref = on_disk["statistics"]["thesis-7.2"]["nominal"]
    assert ref["p_improvement"] == 0.5 and ref["beats_fraction"] == 1.0
    assert ref["lost_flights"] == 0
    assert ref["metrics"]["iae_ratio"] == {"iqm": 1.0, "ci_low": 1.0, "ci_high": 1.0}
    # LQR beats the thesis's design on the nominal ramped flight (docs/metrics.md)
    lqr = [
        e
        for e in on_disk["episodes"]
        if e["controller"] == "lqr" and e["flight"] == "nominal-ramped"
    ]
    t72 = [
        e
        for e in on_disk["episodes"]
        if e["controller"] == "thesis-7.2" and e["flight"] == "nominal-ramped"
    ]
    assert beats(lqr[0]["metrics"], t72[0]["metrics"])
    # every agent trained on the training distribution, and flew its best model
    for r in results["training_runs"]:
        config = json.loads(
            (tmp_path / "agents" / f"{r['algo']}-{r['mode']}-seed0" / "config.json").read_text()
        )
        assert config["config"]["env"]["randomize"]
    model = (tmp_path / "agents" / "ppo-gain-seed0" / "best_model.zip").read_bytes()
    flown = json.loads((tmp_path / "jobs" / "fly-PPO-gain-seed0-nominal.json").read_text())
    assert flown["spec"]["model_sha256"] == hashlib.sha256(model).hexdigest()
    sac = json.loads((tmp_path / "jobs" / "fly-SAC-flap-seed0-faults.json").read_text())
    assert sac["spec"]["env"]["action_mode"] == "flap" and sac["spec"]["env"]["error_integral"]

    md = (tmp_path / "results.md").read_text()
    sections = [line for line in md.splitlines() if line.startswith("## ")]
    assert sections[:2] == ["## How to read this report", "## Headline"]
    headline = md.split("## Headline")[1]
    assert headline.lstrip().startswith("| test set | controller | beats thesis-7.2 |")
    for name in controllers:
        assert f"| {name} |" in headline
    for name in sets:
        assert f"`{name}`" in headline
    for word in ("not settled", "beats thesis-7.2", "P(improvement)", "IQM", "[low, high]"):
        assert word in md.split("## Headline")[0]
    assert sections[-2:] == ["## Where they lose to thesis-7.2", "## Training"]
    worse = md.split("## Where they lose to thesis-7.2")[1].split("\n## ")[0]
    for name in controllers:  # a row each, but for the reference
        assert (f"| {name} |" in worse) == (name != "thesis-7.2")
    row = next(line for line in worse.splitlines() if line.startswith("| pid |"))
    cells = [c.strip() for c in row.strip("|").split("|")][1:]
    assert cells == [
        worse_line(on_disk["statistics"]["pid"][name]).replace(", ", "<br>") for name in sets
    ]
    figures = ["trajectories_nominal.png", "iae_ratio.png", "performance_profile.png"]
    figures += [f"window_metrics_{name}.png" for name in sets]
    for figure in figures:
        assert (tmp_path / figure).read_bytes()[:4] == b"\x89PNG"
    assert all(math.isfinite(r["wall_time_s"]) for r in results["training_runs"])

    # A rerun through the CLI reuses every finished job (no model rewritten), says so on
    # stderr, and prints a short summary with the report's path on stdout.
    models = sorted((tmp_path / "agents").glob("*/model.zip"))
    written = [m.stat().st_mtime_ns for m in models]
    jobs = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "jobs").iterdir()}
    assert len(jobs) == 2 + 1 + (len(CLASSICAL) + 2) * len(sets)  # training, design, flights
    assert main(["benchmark", "--budget", "test", "--workers", "1", "--out", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    assert "reusing 3 of 3 finished jobs" in captured.err  # the training runs and the design
    assert f"reusing {len(jobs) - 3} of {len(jobs) - 3} finished jobs" in captured.err  # flights
    lines = captured.out.strip().splitlines()
    assert len(lines) <= 20 and lines[-1] == f"report: {tmp_path / 'results.md'}"
    assert f"{len(jobs)} reused" in lines[0]
    assert [m.stat().st_mtime_ns for m in models] == written
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "jobs").iterdir()} == jobs
    again = json.loads((tmp_path / "results.json").read_text())
    for key in ("statistics", "episodes"):
        assert again[key] == on_disk[key]
    assert np.isfinite(again["wall_time_s"])


def test_the_budget_table_of_the_docs_is_the_code():
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / "docs" / "benchmark.md").read_text()
    rows = [line for line in doc.splitlines() if line.startswith("| `")]
    table = {}
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        table[cells[0].strip("`")] = [int(c) for c in cells[1:]]
    assert table == {
        name: [
            b.seeds,
            b.validation_flights,
            b.randomized_rockets,
            b.random_plans,
            b.disturbed_rockets,
            b.fault_rockets,
        ]
        for name, b in BUDGETS.items()
    }
    sizes = [len(f) for f in held_out_sets(BUDGETS["standard"]).values()]
    assert "hold " + ", ".join(map(str, sizes[:-1])) + f" and {sizes[-1]} flights" in " ".join(
        doc.split()
    )


def test_the_agents_table_of_the_docs_is_the_code():
    """docs/benchmark.md's table of each budget's agents and steps, cell by cell."""
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / "docs" / "benchmark.md").read_text()
    lines = doc.splitlines()
    start = lines.index("| agent | `test` | `quick` | `standard` | `full` |")
    header = [c.strip().strip("`") for c in lines[start].strip("|").split("|")][1:]
    assert header == list(BUDGETS)
    table = {}
    for row in lines[start + 2 :]:
        if not row.startswith("|"):
            break
        cells = [c.strip() for c in row.strip("|").split("|")]
        table[cells[0]] = [None if c == "—" else int(c.replace(",", "")) for c in cells[1:]]
    agents = {agent for b in BUDGETS.values() for agent in b.agents}
    assert table == {
        agent_name(*agent): [
            b.timesteps_of(*agent) if agent in b.agents else None for b in BUDGETS.values()
        ]
        for agent in agents
    }


def test_a_rerun_sets_aside_a_run_folder_of_another_config(tmp_path):
    """A job reruns when its config changed (a new default): its old run folder, of the other
    config, is renamed aside (``<name>.stale-<n>``, nothing lost) so the job trains afresh; a
    folder of the same config (an interrupted run) stays, to be resumed, and so does one
    whose config differs only in what a resume may change."""
    from agents.config import default_config, save_config
    from experiments.benchmark_training import set_aside_stale_run

    config = default_config("cma", "flap", seed=0)
    run = tmp_path / "agents" / "cma-flap-seed0"
    run.mkdir(parents=True)
    save_config(config, run / "config.json")
    assert not set_aside_stale_run(run, config)
    assert not set_aside_stale_run(run, config.replace(total_timesteps=2 * config.total_timesteps))
    assert run.is_dir()
    for n in (1, 2):
        assert set_aside_stale_run(run, config.replace(seed=n))
        assert not run.exists()
        assert (tmp_path / "agents" / f"cma-flap-seed0.stale-{n}" / "config.json").is_file()
        run.mkdir()
        save_config(config, run / "config.json")
