"""The benchmark: statistics and the DESIGN §6 "beats" rule, and an end-to-end run at the test
budget."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines import make_controller  # noqa: E402
from experiments.benchmark import (  # noqa: E402
    BUDGETS,
    Budget,
    Episode,
    _ci95,
    _fly,
    beats,
    flight_set,
    flights,
    run,
    summarize,
)
from rocket_env import FAULTS, RocketParams  # noqa: E402


def _w(overshoot: float, settling: float | None, error: float) -> dict:
    return {
        "overshoot_deg": overshoot,
        "settled": settling is not None,
        "settling_time_s": settling,
        "steady_state_error_deg": error,
        "iae_deg_s": 1.0,
        "time_at_flap_limit_s": 0.0,
    }


def test_beats_is_no_worse_on_all_three_metrics_in_every_window():
    ref = {"roll": _w(18.0, None, 14.0), "pitch_up": _w(5.0, None, 1.0)}
    assert beats({"roll": _w(2.0, 4.0, 0.7), "pitch_up": _w(0.0, 3.0, 0.1)}, ref)
    # Settling where the reference does not is better; not settling where it does is worse.
    assert not beats(
        {"roll": _w(2.0, 4.0, 0.7), "pitch_up": _w(0.0, None, 0.1)},
        {"roll": ref["roll"], "pitch_up": _w(5.0, 4.9, 1.0)},
    )
    # Worse on one metric in one window is enough to lose.
    assert not beats({"roll": _w(2.0, 4.0, 0.7), "pitch_up": _w(6.0, 3.0, 0.1)}, ref)
    assert beats(ref, ref)  # no worse: a tie beats


def test_confidence_interval_is_students_t():
    x = [1.0, 2.0, 4.0, 7.0]
    mean, half = _ci95(x)
    sd = float(np.std(x, ddof=1))
    assert mean == pytest.approx(3.5)
    assert half == pytest.approx(3.182446305284263 * sd / 2.0)  # t(0.975, 3), sqrt(4) = 2
    assert _ci95([5.0]) == (5.0, 0.0)


def test_summary_averages_settling_over_settled_episodes_only():
    eps = [
        Episode(
            "c",
            "ramped",
            f"randomized-{i}",
            None,
            {
                "roll": _w(1.0, s, 0.5),
                "pitch_up": _w(0.0, 2.0, 0.1),
                "pitch_return": _w(0.0, 2.0, 0.1),
            },
        )
        for i, s in enumerate([2.0, 4.0, None])
    ]
    roll = summarize(eps)["c"]["ramped"]["randomized"]["roll"]
    assert roll["settling_time_s"]["mean"] == pytest.approx(3.0)
    assert roll["settling_time_s"]["n"] == 2
    assert roll["settled_fraction"] == pytest.approx(2 / 3)


def test_flight_sets_are_nominal_randomized_and_the_named_faults():
    named = flights(BUDGETS["quick"])
    assert [n for n, _, _ in named][:1] == ["nominal"]
    assert [flight_set(n) for n, _, _ in named].count("randomized") == 4
    faults = [(n, p, f) for n, p, f in named if flight_set(n) == "fault"]
    assert [f for _, _, f in faults] == list(FAULTS)
    assert all(p == RocketParams() and n == f"fault-{f}" for n, p, f in faults)
    # the fault reaches the env: a stuck roll flap does not move after burnout
    traj, _ = _fly(
        make_controller("thesis-7.2"),
        {"action_mode": "gain"},
        "ramped",
        RocketParams(),
        "stuck-roll-flap",
    )
    after = traj.roll_flap_deg[traj.time_s >= 3.2 - 1e-9]
    assert np.all(after == after[0])


def test_budgets_are_valid_and_whole_ppo_rollouts():
    for budget in BUDGETS.values():
        for algo, mode in budget.agents:
            assert budget.timesteps_of(algo, mode) > 0
            if algo == "ppo":
                assert budget.timesteps_of(algo, mode) % 1500 == 0
    with pytest.raises(ValueError, match=r"no timesteps for \['td3-gain'\]"):
        Budget("bad", 1, 1, (("td3", "gain"),), {"ppo": 1500})
    mixed = Budget("mixed", 1, 1, (("ppo", "gain"), ("ppo", "flap")), {"ppo": 1, "ppo-flap": 2})
    assert (mixed.timesteps_of("ppo", "gain"), mixed.timesteps_of("ppo", "flap")) == (1, 2)
    with pytest.raises(ValueError, match="budget"):
        run("enormous", "unused")


def test_training_jobs_train_each_agent_for_its_own_budget(tmp_path, monkeypatch):
    import experiments.benchmark as benchmark
    from experiments.grid import LocalBackend

    calls = []

    def fake_training(config, run_dir):  # what the job would train
        calls.append((config["algo"], config["env"]["action_mode"], config["total_timesteps"]))
        return {"wall_time_s": 0.0, "env_steps": config["total_timesteps"]}

    monkeypatch.setattr(benchmark, "_train_one", fake_training)
    agents = (("ppo", "gain"), ("ppo", "flap"))
    budget = Budget("mixed", 1, 0, agents, {"ppo": 1500, "ppo-flap": 3000})
    runs = benchmark.train_agents(budget, tmp_path, backend=LocalBackend(1))
    assert calls == [("ppo", "gain", 1500), ("ppo", "flap", 3000)]
    assert [r["env_steps"] for r in runs] == [1500, 3000]
    record = json.loads((tmp_path / "jobs" / "train-ppo-flap-seed0.json").read_text())
    assert record["spec"]["timesteps"] == 3000
    assert record["spec"]["config"]["total_timesteps"] == 3000
    assert record["spec"]["config"]["env"]["error_integral"]  # the flap-mode default


def test_a_changed_training_config_reruns_the_job_and_the_same_one_is_skipped(
    tmp_path, monkeypatch
):
    """The training job's spec holds the whole config: a rerun with the same defaults skips
    the job, a changed default runs it again."""
    import agents.config
    import experiments.benchmark as benchmark
    from experiments.grid import LocalBackend

    calls = []

    def fake_training(config, run_dir):
        calls.append(config)
        return {"wall_time_s": 0.0, "env_steps": config["total_timesteps"]}

    monkeypatch.setattr(benchmark, "_train_one", fake_training)
    budget = Budget("one", 1, 0, (("ppo", "flap"),), {"ppo": 1500})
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


def test_benchmark_runs_end_to_end_at_the_test_budget(tmp_path):
    results = run("test", tmp_path, workers=1)
    on_disk = json.loads((tmp_path / "results.json").read_text())
    assert on_disk["budget"]["name"] == "test"
    controllers = {
        "thesis-6.1",
        "thesis-7.2",
        "designed",
        "pid",
        "lqr",
        "mpc",
        "PPO-gain",
        "SAC-flap",
    }
    assert set(results["summary"]) == controllers
    for plans in results["summary"].values():
        assert set(plans) == {"ramped", "stepped"}
        for kinds in plans.values():
            assert set(kinds) == {"nominal", "randomized", "fault"}
    md = (tmp_path / "results.md").read_text()
    for name in controllers:
        assert f"| {name} |" in md
    for section in ("nominal flight", "randomized flights", "fault flights"):
        assert f"## ramped plan, {section}" in md
    faulted = {e["flight"] for e in on_disk["episodes"] if e["flight"].startswith("fault-")}
    assert faulted == {f"fault-{name}" for name in FAULTS}
    # Each fly job carries every flight set, and an agent's job the env it trained in: SAC-flap
    # observes the error integrals (its model refuses any other observation).
    sac = json.loads((tmp_path / "jobs" / "fly-SAC-flap-seed0-stepped.json").read_text())
    assert sac["spec"]["env"]["action_mode"] == "flap" and sac["spec"]["env"]["error_integral"]
    assert [e["flight"] for e in sac["result"]["episodes"]] == [
        n for n, _, _ in flights(BUDGETS["test"])
    ]
    # LQR beats the thesis's design on the nominal ramped flight (DESIGN §6).
    assert results["beats_thesis_7_2"]["lqr"]["ramped"]["beats"] == 1
    for figure in (
        "all_controllers_ramped.png",
        "overshoot_deg.png",
        "settling_time_s.png",
        "steady_state_error_deg.png",
    ):
        assert (tmp_path / figure).read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "agents" / "ppo-gain-seed0" / "model.zip").exists()
    assert all(math.isfinite(r["wall_time_s"]) for r in results["training_runs"])
    # A rerun skips every finished job: no training (the models are not rewritten), no
    # flight, the same tables.
    models = sorted((tmp_path / "agents").glob("*/model.zip"))
    written = [m.stat().st_mtime_ns for m in models]
    jobs = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "jobs").iterdir()}
    assert len(jobs) == 2 + 8 * 2  # two training runs; eight controllers on two plans
    again = run("test", tmp_path, workers=1)
    assert [m.stat().st_mtime_ns for m in models] == written
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "jobs").iterdir()} == jobs
    for key in ("summary", "training_runs", "episodes"):
        assert again[key] == results[key]
    # An interrupted run without its job result resumes from its checkpoints to the same steps.
    (tmp_path / "jobs" / "train-ppo-gain-seed0.json").unlink()
    resumed = run("test", tmp_path, workers=1)
    assert resumed["training_runs"][0]["env_steps"] == results["training_runs"][0]["env_steps"]
    # Its flights are of the model now on disk (flown again if resuming changed it).
    model = (tmp_path / "agents" / "ppo-gain-seed0" / "model.zip").read_bytes()
    flown = json.loads((tmp_path / "jobs" / "fly-PPO-gain-seed0-ramped.json").read_text())
    assert flown["spec"]["model_sha256"] == hashlib.sha256(model).hexdigest()
