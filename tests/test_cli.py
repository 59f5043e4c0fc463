"""The ``rocket-attitude`` command line (experiments.cli) and its atomic writes."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import pytest

from experiments.cli import main
from rocket_env.io import atomic_open
from rocket_env.records import TRAJECTORY_COLUMNS

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    code = main(["simulate", "--controller", "thesis-7.2", "--plan", "ramped", "--out", str(out)])
    return code, out


def test_simulate_writes_the_three_files(simulated):
    code, out = simulated
    assert code == 0
    assert sorted(p.name for p in out.iterdir()) == ["flight.png", "metrics.json", "trajectory.csv"]


def test_metrics_json(simulated):
    _, out = simulated
    record = json.loads((out / "metrics.json").read_text())
    assert record["controller"] == "thesis-7.2"
    assert record["plan"] == "ramped"
    assert record["seed"] == 0
    assert list(record["windows"]) == ["roll", "pitch_up", "pitch_return"]
    roll = record["windows"]["roll"]
    assert set(roll) >= {
        "overshoot_deg",
        "settled",
        "settling_time_s",
        "steady_state_error_deg",
        "iae_deg_s",
        "time_at_flap_limit_s",
    }
    assert roll["target_deg"] == 90.0
    assert roll["settled"] is False and roll["settling_time_s"] is None  # not NaN: valid JSON
    assert 5.0 < roll["overshoot_deg"] < 60.0  # thesis Fig. 6.4: about 30 deg
    for dist in ("rocket-attitude", "numpy", "gymnasium", "python"):
        assert record["versions"][dist]
    assert record["lost_control"] is False and record["lost_control_time_s"] is None
    assert record["flight_plan"]["name"] == "ramped"
    assert record["window_definitions"]["pitch_up"] == {
        "channel": "pitch",
        "start_s": 5.0,
        "end_s": 10.0,
    }


def test_simulate_a_random_plan_writes_the_plan_its_windows_and_the_loss(tmp_path, capsys):
    """--plan random flies the plan that reset(seed) draws, scored on its windows; a schedule
    whose sampled pitch loop is unstable during the burn may lose control: its time is the
    trajectory's first sample out of the bounds."""
    import numpy as np

    from rocket_env.plans import random_plan

    argv = ["simulate", "--controller", "thesis-7.2", "--plan", "random", "--seed", "2"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    record = json.loads((tmp_path / "metrics.json").read_text())
    plan = random_plan(np.random.default_rng(2))
    assert record["flight_plan"] == plan.as_dict()
    assert list(record["window_definitions"]) == [w.name for w in plan.windows]
    assert list(record["windows"]) == [w.name for w in plan.windows]
    with (tmp_path / "trajectory.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    out = [
        float(r["time_s"])
        for r in rows[1:]
        if abs(float(r["pitch_cmd_deg"]) - float(r["pitch_deg"])) > 20.0
        or abs(float(r["roll_cmd_deg"]) - float(r["roll_deg"])) > 360.0
    ]
    assert record["lost_control"] == bool(out)
    if out:
        assert record["lost_control_time_s"] == pytest.approx(out[0], abs=1e-6)
    text = capsys.readouterr().out
    assert "lost control" in text or "did not lose control" in text


def test_trajectory_csv(simulated):
    _, out = simulated
    with (out / "trajectory.csv").open(newline="") as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == TRAJECTORY_COLUMNS
    data = rows[1:]
    assert len(data) == 151  # t = 0.0, 0.1, ..., 15.0 s
    first, at_3s, last = (dict(zip(rows[0], r, strict=True)) for r in (data[0], data[30], data[-1]))
    assert float(first["time_s"]) == 0.0 and float(last["time_s"]) == pytest.approx(15.0)
    # Table 3.1 at 3.0 s: 821.3 ft, 535.4 ft/s; Table 7.1 commands 90 deg roll there.
    assert float(at_3s["altitude_ft"]) == pytest.approx(821.3, abs=0.05)
    assert float(at_3s["velocity_fps"]) == pytest.approx(535.4, abs=0.05)
    assert float(at_3s["qbar_psf"]) == pytest.approx(0.5 * 0.002377 * 535.4**2, rel=1e-3)
    assert float(at_3s["roll_cmd_deg"]) == pytest.approx(90.0)
    assert all(abs(float(r[5])) <= 10.0 + 1e-9 for r in data)  # roll flap within its limit


def test_flight_png(simulated):
    _, out = simulated
    data = (out / "flight.png").read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert len(data) > 10_000  # a drawn figure, not an empty canvas


def test_simulate_prints_one_row_per_window(tmp_path, capsys):
    out = tmp_path / "new" / "dir"  # created, parents too
    argv = ["simulate", "--controller", "thesis-6.1", "--plan", "stepped", "--out", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    for window in ("roll", "pitch_up", "pitch_return"):
        assert any(line.startswith(window) for line in text.splitlines())
    assert "not settled" in text


def test_profile_prints_table_3_1(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["profile"]) == 0
    lines = capsys.readouterr().out.splitlines()
    row = next(line for line in lines if line.split()[:1] == ["3.0"])
    assert row.count("821.3") == 2  # model and Table 3.1
    assert row.count("535.4") == 2
    assert sum(line.split()[:1] == [f"{t:.1f}"] for line in lines for t in range(16)) == 16
    assert list(tmp_path.iterdir()) == []  # no files


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--controller", "bang-bang", "--plan", "ramped", "--out", "x"],
        ["simulate", "--controller", "thesis-7.2", "--plan", "spiral", "--out", "x"],
        ["simulate", "--controller", "thesis-7.2", "--plan", "ramped"],
        ["simulate", "--controller", "pid", "--plan", "ramped", "--lead", "tustin", "--out", "x"],
        ["simulate", "--controller", "thesis-7.2", "--plan", "ramped", "--lead", "foh"],
        ["reproduce", "--lead", "bilinear", "--out", "x"],
        ["fly"],
        [],
    ],
)
def test_bad_command_lines_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "error" in capsys.readouterr().err


def test_atomic_open_leaves_the_old_file_when_writing_fails(tmp_path):
    target = tmp_path / "result.json"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_open(target) as f:
        f.write("half of the new")
        raise RuntimeError("interrupted")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["result.json"]  # no temp file left
    with atomic_open(target) as f:
        f.write("new")
    assert target.read_text() == "new"


@pytest.mark.parametrize("name", ["pid", "lqr", "designed", "thesis-appendix-d"])
def test_simulate_flies_every_registered_controller(tmp_path, name):
    from baselines import CONTROLLERS

    assert (
        main(["simulate", "--controller", name, "--plan", "stepped", "--out", str(tmp_path)]) == 0
    )
    record = json.loads((tmp_path / "metrics.json").read_text())
    assert record["env"]["action_mode"] == CONTROLLERS[name].action_mode
    assert record["controller"] == name and set(record["windows"]) == {
        "roll",
        "pitch_up",
        "pitch_return",
    }
    assert ("schedule" in record) == (CONTROLLERS[name].action_mode == "gain")


def test_design_writes_the_schedule_and_the_section_5_figures(tmp_path):
    assert main(["design", "--out", str(tmp_path)]) == 0
    from baselines import GainSchedule

    schedule = GainSchedule.from_csv(tmp_path / "schedule.csv")
    assert schedule.gains(3.0)[0] == pytest.approx(1.2, abs=0.3)  # §5.1's 3 s roll gain
    assert len(list(tmp_path.glob("fig5_*.png"))) == 7


def test_train_evaluate_and_resume_through_the_cli(tmp_path, capsys):
    run = tmp_path / "run"
    argv = ["train", "--algo", "ppo", "--mode", "gain", "--timesteps", "1500", "--out", str(run)]
    assert main(argv) == 0
    assert (run / "model.zip").exists() and (run / "config.json").exists()
    with pytest.raises(SystemExit) as exc:  # a second run into the same directory
        main(argv)
    assert exc.value.code == 2 and "already holds a run" in capsys.readouterr().err
    assert main([*argv[:-4], "--timesteps", "3000", "--resume", "--out", str(run)]) == 0
    info = json.loads((run / "train_info.json").read_text())
    assert info["env_steps"] == 3000
    out = tmp_path / "eval"
    assert (
        main(["evaluate", "--model", str(run / "model.zip"), "--plan", "ramped", "--out", str(out)])
        == 0
    )
    assert set(json.loads((out / "metrics.json").read_text())["windows"]) == {
        "roll",
        "pitch_up",
        "pitch_return",
    }
    with pytest.raises(SystemExit) as exc:
        main(
            [
                "evaluate",
                "--model",
                str(tmp_path / "missing.zip"),
                "--plan",
                "ramped",
                "--out",
                str(out),
            ]
        )
    assert exc.value.code == 2 and "does not exist" in capsys.readouterr().err


def test_perf_prints_ratios_to_cartpole(capsys):
    assert main(["perf", "--seconds", "0.05", "--repeats", "1", "--num-envs", "8"]) == 0
    lines = capsys.readouterr().out.splitlines()
    single, vector = lines[2:5], lines[8:11]
    for rows, reference, n in ((single, "CartPole-v1", "1"), (vector, "CartPoleVectorEnv", "8")):
        assert rows[0].split()[0] == reference and rows[0].split()[-2] == "1.00"
        assert [row.split()[1] for row in rows[1:]] == ["flap", "gain"]
        assert all(row.split()[2] == n and float(row.split()[-2]) > 0 for row in rows)


def test_train_flags_set_the_training_conditions(tmp_path, monkeypatch):
    import agents.train

    seen, workers_seen = [], []

    def fake_train(config, out, resume=False, workers=1):
        seen.append(config)
        workers_seen.append(workers)
        return Path(out)

    monkeypatch.setattr(agents.train, "train", fake_train)
    argv = ["train", "--algo", "sac", "--mode", "flap", "--timesteps", "300", "--out"]
    assert main([*argv, str(tmp_path / "plain")]) == 0
    plain = seen[-1].env
    assert (plain.randomize, plain.disturbances, plain.fault) == (False, None, None)
    robust = [
        "--randomize",
        "--disturbances",
        '{"turbulence_deg": 1.0, "delay_steps": 1}',
        "--fault",
        "weak-pitch-flap",
    ]
    assert main([*argv, str(tmp_path / "robust"), *robust]) == 0
    env = seen[-1].env
    assert env.randomize is True and env.fault == "weak-pitch-flap"
    assert env.disturbance_options == {"turbulence_deg": 1.0, "delay_steps": 1}
    assert env.error_integral  # the flap-mode default is kept beside them
    kwargs = env.make_kwargs()
    assert kwargs["randomize"] is True and kwargs["fault"] == "weak-pitch-flap"
    assert kwargs["disturbances"] == {"turbulence_deg": 1.0, "delay_steps": 1}
    cma = ["train", "--algo", "cma", "--timesteps", "1", "--workers", "2", "--out"]
    assert main([*cma, str(tmp_path / "cma")]) == 0
    assert workers_seen == [1, 1, 2]  # the default, and --workers as given


@pytest.mark.parametrize(
    ("flag", "value", "message"),
    [
        ("--disturbances", "{gust", "argument --disturbances: '{gust' is not valid JSON"),
        ("--disturbances", "[1, 2]", r"argument --disturbances: '\[1, 2\]' is not a JSON object"),
        ("--disturbances", '{"gust": 1}', "argument --disturbances: .*unknown.*field.*gust"),
        (
            "--disturbances",
            '{"delay_steps": 1.5}',
            r"argument --disturbances: .*delay_steps=1.5 must be an integer in \[0, 10\]",
        ),
        ("--disturbances", '{"gust_deg": 20}', r"gust_deg=20 is outside the allowed range"),
        ("--fault", "stuck-pitch-flap", "argument --fault: invalid choice: 'stuck-pitch-flap'"),
    ],
)
def test_train_refuses_bad_training_conditions_naming_the_option(
    tmp_path, capsys, flag, value, message
):
    with pytest.raises(SystemExit) as exc:
        main(["train", "--out", str(tmp_path / "run"), flag, value])
    assert exc.value.code == 2
    assert re.search(message, capsys.readouterr().err)
    assert not (tmp_path / "run").exists()


def test_perf_action_rows_measure_both_modes_with_fixed_and_random_actions():
    from experiments.perf import action_rows

    rows = action_rows(seconds=0.02, repeats=1, num_envs=4)
    assert [row[1] for row in rows] == ["flap/0.3", "flap/U", "gain/0.3", "gain/U", "rand/U"]
    assert all(row[2] == 4 and row[3] > 0 and row[4] > 0 for row in rows)


def test_perf_disturbed_rows_fly_the_disturbances_and_named_faults(capsys):
    from experiments.perf import disturbed_rows

    single, vector = disturbed_rows(seconds=0.02, repeats=1, num_envs=4)
    assert [row[1] for row in single] == [
        "-",
        "dist",
        "turb",
        "gyro",
        "gust",
        "stuck",
        "weak",
        "slow",
        "rate",
        "rand+dist",
        "rand+weak",
        "rand+rate",
    ]
    assert [row[1] for row in vector] == [
        "-",
        "dist/U",
        "turb/U",
        "gyro/U",
        "gust/U",
        "stuck/U",
        "weak/U",
        "slow/U",
        "rate/U",
        "rand+dist/U",
        "rand+weak/U",
        "rand+rate/U",
    ]
    assert single[0][0] == "CartPole-v1" and vector[0][:3] == ("CartPoleVectorEnv", "-", 4)
    assert all(row[3] > 0 and row[4] > 0 for row in single + vector)
    assert (
        main(["perf", "--disturbed", "--seconds", "0.02", "--repeats", "1", "--num-envs", "2"]) == 0
    )
    out = capsys.readouterr().out
    assert "vector env with disturbances or a fault" in out and "flap " not in out


def test_perf_lead_rows_fly_each_realisation_against_the_sampled_lead():
    from experiments.perf import lead_rows

    single, vector = lead_rows(seconds=0.02, repeats=1, num_envs=4)
    assert [row[1] for row in single] == ["zoh", "tustin", "continuous"]
    assert [row[1] for row in vector] == ["zoh/U", "tustin/U", "continuous/U"]
    assert vector[0][:3] == ("RocketAttitude-v0", "zoh/U", 4)
    assert all(row[3] > 0 and row[4] > 0 for row in single + vector)


def test_perf_per_env_rows_measure_one_rocket_per_env_against_the_nominal():
    from experiments.perf import per_env_rows

    reference, row, shared = per_env_rows(seconds=0.02, num_envs=5, rockets=2)
    assert reference[1:3] == ("flap", 5) and reference[4] == 1.0
    assert row[1:3] == ("flap/per", 5) and row[3] > 0 and row[4] > 0
    assert shared[1:3] == ("flap/shared", 5) and shared[3] > 0 and shared[4] > 0


def test_perf_pairs_each_row_with_rounds_of_its_reference_in_turn():
    from experiments.perf import paired

    calls: list[str] = []
    subject, reference = iter([1.0, 3.0, 2.0]), iter([5.0, 4.0, 6.0])

    def one(name, rates):
        def measure():
            calls.append(name)
            return next(rates)

        return measure

    assert paired(one("subject", subject), one("reference", reference), 3) == (3.0, 6.0)
    assert calls == ["reference", "subject"] * 3


@pytest.mark.parametrize(
    "argv",
    [
        ["perf", "--seconds", "-1"],
        ["perf", "--repeats", "0"],
        ["perf", "--num-envs", "0"],
        ["perf", "--seconds", "nan"],
        ["train", "--timesteps", "0", "--out", "x"],
        ["train", "--timesteps", "1e3", "--out", "x"],
        ["train", "--seed", "-1", "--out", "x"],
        ["evaluate", "--model", "m", "--plan", "ramped", "--episodes", "0", "--out", "x"],
        ["benchmark", "--workers", "0", "--out", "x"],
    ],
)
def test_out_of_range_values_are_one_line_errors(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    message = err.strip().splitlines()[-1]
    flag = next(
        a
        for a in argv
        if a
        in (
            "--seconds",
            "--repeats",
            "--num-envs",
            "--timesteps",
            "--seed",
            "--episodes",
            "--workers",
        )
    )
    assert message.startswith(f"rocket-attitude {argv[0]}: error: argument {flag}: ")


def _option_helps(subcommand: str) -> dict[str, str]:
    """Each option of `subcommand`'s parser and its help text."""
    from experiments.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    sp = sub.choices[subcommand]
    return {a.option_strings[-1]: a.help or "" for a in sp._actions if a.option_strings}


@pytest.mark.parametrize(
    "subcommand",
    [
        "simulate",
        "design",
        "reproduce",
        "train",
        "evaluate",
        "benchmark",
        "perf",
        "pretrained",
        "publish",
    ],
)
def test_every_option_has_help_and_shows_its_default(subcommand, capsys):
    for option, text in _option_helps(subcommand).items():
        assert text.strip(), (subcommand, option)
    with pytest.raises(SystemExit):
        main([subcommand, "--help"])
    out = capsys.readouterr().out
    if subcommand in ("train", "benchmark", "perf", "evaluate"):
        assert "(default:" in out
    if subcommand == "benchmark":
        flowing = " ".join(out.split())  # argparse wraps the help text anywhere
        for budget in ("test", "quick", "standard", "full"):
            assert f"{budget}: " in flowing  # each budget's contents and rough wall time
    if subcommand == "perf":
        assert "CartPole" in out.split("options:")[0]  # a description, not just a usage


def test_train_timesteps_rounds_up_to_whole_ppo_rollouts(tmp_path, monkeypatch, capsys):
    import agents.train
    from agents.config import load_config, save_config

    seen = []

    def fake_train(config, out, resume=False, workers=1):
        seen.append(config)
        save_config(config, Path(out) / "config.json")
        return Path(out)

    monkeypatch.setattr(agents.train, "train", fake_train)
    (tmp_path / "ppo").mkdir()
    assert (
        main(["train", "--algo", "ppo", "--timesteps", "4000", "--out", str(tmp_path / "ppo")]) == 0
    )
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == (
        "PPO trains whole rollouts of 1,500 steps: --timesteps 4,000 rounded up to 4,500 "
        "(both recorded in config.json)"
    )
    saved = load_config(tmp_path / "ppo" / "config.json")
    assert (saved.total_timesteps, saved.requested_timesteps) == (4500, 4000)
    (tmp_path / "sac").mkdir()
    assert (
        main(["train", "--algo", "sac", "--timesteps", "4001", "--out", str(tmp_path / "sac")]) == 0
    )
    assert (seen[-1].total_timesteps, seen[-1].requested_timesteps) == (4001, None)
    assert "rounded" not in capsys.readouterr().out


def test_train_n_envs_sets_the_envs_and_rounds_to_their_rollouts(tmp_path, monkeypatch, capsys):
    """--n-envs 3: PPO's rollout is 1,500 × 3 = 4,500 steps; --timesteps 5,000 becomes 9,000,
    and without --timesteps the default budget (900,000 for ppo-flap) is rounded too."""
    import agents.train

    seen = []
    monkeypatch.setattr(
        agents.train, "train", lambda config, out, resume=False, workers=1: seen.append(config)
    )
    argv = ["train", "--algo", "ppo", "--mode", "flap", "--n-envs", "3"]
    assert main([*argv, "--timesteps", "5000", "--out", str(tmp_path / "a")]) == 0
    assert (seen[-1].n_envs, seen[-1].total_timesteps, seen[-1].requested_timesteps) == (
        3,
        9000,
        5000,
    )
    assert (
        "rollouts of 4,500 steps: --timesteps 5,000 rounded up to 9,000" in capsys.readouterr().out
    )
    assert main([*argv[:-1], "7", "--out", str(tmp_path / "b")]) == 0
    assert seen[-1].n_envs == 7 and seen[-1].total_timesteps == 903_000  # 86 × 10,500
    assert "the budget 900,000 rounded up to 903,000" in capsys.readouterr().out


def test_simulate_flies_the_lead_realization_asked_for(tmp_path, capsys):
    """``--lead`` flies a gain-mode controller with that realisation and records it: the
    metrics are the env's with it."""
    import gymnasium as gym

    from baselines import ScheduledGainPolicy, run_episode

    argv = ["simulate", "--controller", "thesis-7.2", "--plan", "ramped", "--lead"]
    assert main([*argv, "continuous", "--out", str(tmp_path)]) == 0
    assert "continuous lead" in capsys.readouterr().out
    record = json.loads((tmp_path / "metrics.json").read_text())
    assert record["env"]["lead_realization"] == "continuous"
    env = gym.make(
        "RocketAttitude-v0", action_mode="gain", flight_plan="ramped", lead_realization="continuous"
    )
    _, metrics, _ = run_episode(env, ScheduledGainPolicy("thesis-7.2"), seed=0)
    assert record["windows"]["roll"] == metrics["roll"].as_dict()
