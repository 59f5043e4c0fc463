"""agents/: configs, training runs, TensorBoard logs, resumption, evaluation, ModelPolicy."""

from __future__ import annotations

import csv
import dataclasses
import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("tensorboard")

import rocket_env  # noqa: E402,F401 -- registers RocketAttitude-v0
from agents import callbacks as agent_callbacks  # noqa: E402
from agents.config import (  # noqa: E402
    ACTION_MODES,
    SB3_ALGORITHMS,
    EnvConfig,
    TrainConfig,
    default_config,
    load_config,
    save_config,
)
from agents.evaluate import ModelPolicy, evaluate, load_model, model_env_config  # noqa: E402
from agents.hyperparams import PPOParams, SACParams  # noqa: E402
from agents.sections import EPISODE_STEPS  # noqa: E402
from agents.train import make_env, train  # noqa: E402
from baselines import run_episode  # noqa: E402
from rocket_env import Disturbances, RocketParams  # noqa: E402
from rocket_env.records import TRAJECTORY_COLUMNS  # noqa: E402

WINDOWS = ("roll", "pitch_up", "pitch_return")
COMBOS = [(algo, mode) for algo in SB3_ALGORITHMS for mode in ACTION_MODES]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
TINY_STEPS = 2 * EPISODE_STEPS


def tiny(algo: str, mode: str, total: int = TINY_STEPS, flights: int = 8, **changes) -> TrainConfig:
    """A run of two flights with tiny networks: checkpoints and evaluations every flight,
    each on `flights` validation flights."""
    hp: dict = {"net_arch": (8, 8)}
    if algo == "ppo":
        hp.update(n_steps=EPISODE_STEPS, batch_size=50, n_epochs=2)
    else:
        hp.update(learning_starts=100, batch_size=32, buffer_size=5_000)
    return default_config(
        algo,
        mode,
        total_timesteps=total,
        checkpoint_freq=EPISODE_STEPS,
        eval={"freq": EPISODE_STEPS},
        hyperparams=hp,
        **changes,
    )


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """One tiny training run of every algorithm in every action mode."""
    out = {}
    for algo, mode in COMBOS:
        config = tiny(algo, mode)
        path = train(config, tmp_path_factory.mktemp(f"{algo}-{mode}"))
        out[algo, mode] = (config, path)
    return out


def _history(run_dir):
    return json.loads((run_dir / "evaluations.json").read_text())["evaluations"]


def _scalars(tb_run_dir):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(tb_run_dir))
    acc.Reload()
    return acc


# --- configs ------------------------------------------------------------------------------


@pytest.mark.parametrize(("algo", "mode"), COMBOS)
def test_default_configs(algo, mode):
    cfg = default_config(algo, mode)
    assert cfg.algo == algo and cfg.action_mode == mode
    assert cfg.env.error_integral == (mode == "flap")  # flap policies need integral action
    hp = cfg.hyperparams
    assert hp.gamma == 0.99
    if algo == "ppo":
        assert hp.n_steps % EPISODE_STEPS == 0  # whole flights per rollout
        assert cfg.total_timesteps % hp.n_steps == 0
    else:
        assert 0 < hp.learning_starts < cfg.total_timesteps
        assert hp.buffer_size >= cfg.total_timesteps
    assert TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


@pytest.mark.parametrize(
    ("algo", "changes", "field", "value"),
    [
        ("sac", {"hyperparams": {"gamma": 1.5}}, "SACParams.gamma", "1.5"),
        ("td3", {"hyperparams": {"learning_rate": 0.0}}, "TD3Params.learning_rate", "0.0"),
        ("ppo", {"hyperparams": {"batch_size": 5000}}, "PPOParams.batch_size", "5000"),
        ("ppo", {"hyperparams": {"net_arch": (64, 0)}}, "PPOParams.net_arch", "(64, 0)"),
        ("sac", {"hyperparams": {"ent_coef": "autox"}}, "SACParams.ent_coef", "'autox'"),
        ("sac", {"hyperparams": {"ent_coef": -0.1}}, "SACParams.ent_coef", "-0.1"),
        ("td3", {"hyperparams": {"action_noise_sigma": 2.0}}, "action_noise_sigma", "2.0"),
        ("sac", {"total_timesteps": 0}, "TrainConfig.total_timesteps", "0"),
        ("ppo", {"total_timesteps": 1000}, "TrainConfig.total_timesteps", "1000"),
        ("sac", {"seed": -1}, "TrainConfig.seed", "-1"),
        ("sac", {"seed": True}, "TrainConfig.seed", "True"),
        ("sac", {"checkpoint_freq": 2.5}, "TrainConfig.checkpoint_freq", "2.5"),
        ("sac", {"torch_threads": 0}, "TrainConfig.torch_threads", "0"),
        ("sac", {"progress_bar": "yes"}, "TrainConfig.progress_bar", "'yes'"),
        ("sac", {"env": {"action_mode": "thrust"}}, "EnvConfig.action_mode", "'thrust'"),
        ("sac", {"env": {"plan": "zigzag"}}, "EnvConfig.plan", "'zigzag'"),
        ("sac", {"env": {"reward_effort": -1.0}}, "EnvConfig.reward_effort", "-1.0"),
        ("sac", {"env": {"substeps": 0}}, "EnvConfig.substeps", "0"),
        ("sac", {"eval": {"freq": 0}}, "EvalConfig.freq", "0"),
        ("sac", {"eval": {"flights": 0}}, "EvalConfig.flights", "0"),
        ("sac", {"seed": 1_000_000}, "TrainConfig.seed", "1000000"),
    ],
)
def test_bad_values_name_field_value_and_range(algo, changes, field, value):
    with pytest.raises(ValueError) as err:
        default_config(algo, **changes)
    message = str(err.value)
    assert field in message and value in message
    assert any(word in message for word in ("range", "[", "one of", "multiple", "bool", "auto"))


def test_unknown_keys_are_type_errors_naming_them():
    with pytest.raises(TypeError, match="bar, foo"):
        TrainConfig.from_dict({"algo": "sac", "foo": 1, "bar": 2})
    with pytest.raises(TypeError, match="SACParams.*n_steps"):
        TrainConfig.from_dict({"algo": "sac", "hyperparams": {"n_steps": 150}})
    with pytest.raises(TypeError, match="EnvConfig.*wind"):
        default_config("ppo").replace(env={"wind": 3.0})
    with pytest.raises(TypeError, match="bogus"):
        default_config("td3", bogus=1)


def test_hyperparams_must_match_the_algorithm():
    with pytest.raises(ValueError, match="TD3Params"):
        TrainConfig(algo="td3", hyperparams=SACParams())
    with pytest.raises(ValueError, match="algo"):
        TrainConfig.from_dict({"algo": "dqn"})
    assert isinstance(TrainConfig.from_dict({"algo": "ppo"}).hyperparams, PPOParams)


def test_configs_are_frozen_and_compare_by_field():
    cfg = default_config("sac")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.seed = 3  # type: ignore[misc]
    other = cfg.replace(hyperparams={"tau": 0.01}, seed=4)
    assert cfg.differences(other) == {"hyperparams.tau": (0.005, 0.01), "seed": (0, 4)}
    assert cfg.differences(other, ignore=("seed", "hyperparams")) == {}


def test_config_file_round_trip_and_errors(tmp_path):
    cfg = default_config("td3", "flap", seed=7)
    path = tmp_path / "config.json"
    save_config(cfg, path)
    record = json.loads(path.read_text())
    assert record["config"]["seed"] == 7
    for dist in ("rocket-attitude", "gymnasium", "stable-baselines3", "torch", "numpy", "python"):
        assert record["versions"][dist]
    assert load_config(path) == cfg
    path.write_text("{not json")
    with pytest.raises(ValueError, match="config.json"):
        load_config(path)
    path.write_text(json.dumps({"config": cfg.to_dict()}))  # no format tag
    with pytest.raises(ValueError, match="config.json"):
        load_config(path)
    with pytest.raises(FileNotFoundError, match="nowhere"):
        load_config(tmp_path / "nowhere.json")


def test_importing_agents_config_stays_light():
    code = (
        "import sys, agents, agents.config; "
        "print('torch' in sys.modules or 'stable_baselines3' in sys.modules)"
    )
    result = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        cwd=Path(__file__).resolve().parents[1],
    )
    assert result.stdout.strip() == "False"
    import agents

    for name in agents.__all__:
        assert getattr(agents, name) is not None


def test_env_passes_sb3_env_checker():
    from stable_baselines3.common.env_checker import check_env

    for mode in ACTION_MODES:
        check_env(gym.make("RocketAttitude-v0", action_mode=mode).unwrapped, warn=True)


# --- logging ------------------------------------------------------------------------------


def _flight(overshoot, settled, settling, sse):
    return {
        "overshoot_deg": overshoot,
        "settled": settled,
        "settling_time_s": settling,
        "steady_state_error_deg": sse,
        "iae_deg_s": 1.0,
    }


def test_window_metrics_are_averaged_and_settling_counts_settled_flights_only():
    from stable_baselines3.common.logger import Logger

    logger = Logger(folder=None, output_formats=[])
    agent_callbacks.log_window_metrics(logger, "rollout", {"roll": _flight(30.0, True, 2.5, 1.0)})
    agent_callbacks.log_window_metrics(logger, "rollout", {"roll": _flight(10.0, False, None, 3.0)})
    values = logger.name_to_value
    assert values["rollout/roll/overshoot_deg"] == pytest.approx(20.0)
    assert values["rollout/roll/steady_state_error_deg"] == pytest.approx(2.0)
    assert values["rollout/roll/settled"] == pytest.approx(0.5)
    assert values["rollout/roll/settling_time_s"] == pytest.approx(2.5)  # not (2.5 + x) / 2
    logger.dump(0)
    agent_callbacks.log_window_metrics(logger, "eval", {"pitch_up": _flight(1.0, False, None, 0.5)})
    assert "eval/pitch_up/settling_time_s" not in logger.name_to_value


# --- training runs ------------------------------------------------------------------------


@pytest.mark.parametrize(("algo", "mode"), COMBOS)
def test_training_run_writes_its_files(runs, algo, mode):
    config, out = runs[algo, mode]
    for name in ("config.json", "model.zip", "best_model.zip", "train_info.json"):
        assert (out / name).is_file(), name
    assert load_config(out / "config.json") == config
    ckpts = sorted(p.name for p in (out / "checkpoints").iterdir())
    expected = ["model_150_steps.zip", "model_300_steps.zip"]
    expected += ["best_model_150_steps.zip", "best_model_300_steps.zip"]  # as it was then
    if config.off_policy:  # only the newest replay buffer is kept
        expected.append("model_replay_buffer_300_steps.pkl")
    assert ckpts == sorted(expected)
    assert list((out / "tb").iterdir()) == [out / "tb" / "run_1"]
    assert any(p.name.startswith("events.out.tfevents") for p in (out / "tb" / "run_1").iterdir())
    assert not list(out.rglob("*.tmp"))  # no temporary file left behind
    model = load_model(out / "model.zip")
    assert model.num_timesteps == TINY_STEPS
    info = json.loads((out / "train_info.json").read_text())
    assert info["env_steps"] == TINY_STEPS and info["finished"] is True
    assert info["wall_time_s"] > 0 and len(info["sessions"]) == 1
    assert info["versions"]["stable-baselines3"] and info["versions"]["torch"]
    assert [h["num_timesteps"] for h in _history(out)] == [150, 300]


@pytest.mark.parametrize(("algo", "mode"), COMBOS)
def test_tensorboard_events_hold_window_metrics_and_hparams(runs, algo, mode):
    _, out = runs[algo, mode]
    acc = _scalars(out / "tb" / "run_1")
    tags = set(acc.Tags()["scalars"])
    assert {"rollout/ep_rew_mean", "eval/mean_reward"} <= tags
    for prefix in ("rollout", "eval"):
        for window in WINDOWS:
            for metric in ("overshoot_deg", "steady_state_error_deg", "settled"):
                assert f"{prefix}/{window}/{metric}" in tags
    # The logged evaluation flight is the one evaluations.json recorded, step by step
    # (a run on the thesis rocket: the validation set is that one flight).
    history = _history(out)
    for window in WINDOWS:
        logged = acc.Scalars(f"eval/{window}/steady_state_error_deg")
        assert [e.step for e in logged] == [h["num_timesteps"] for h in history]
        for event, entry in zip(logged, history, strict=True):
            expected = entry["flights"][0][window]["steady_state_error_deg"]  # its one flight
            assert event.value == pytest.approx(expected, rel=1e-6, abs=1e-9)
    hparams = acc.PluginTagToContent("hparams")
    assert "_hparams_/session_start_info" in hparams
    assert b"hyperparams.gamma" in hparams["_hparams_/session_start_info"]


def test_ppo_on_several_native_envs_rounds_rollouts_and_logs_their_flights(tmp_path):
    """n_envs=2: a PPO rollout is 150 × 2 = 300 steps, so checkpoints and evaluations fall at
    300 and 600; every training flight's window metrics reach TensorBoard (the native vector
    env computes them), and train_info records the envs."""
    config = tiny("ppo", "flap", total=4 * EPISODE_STEPS, n_envs=2)
    assert config.rollout_steps == 2 * EPISODE_STEPS
    out = train(config, tmp_path)
    ckpts = sorted(p.name for p in (out / "checkpoints").iterdir())
    assert [c for c in ckpts if c.startswith("model_")] == [
        "model_300_steps.zip",
        "model_600_steps.zip",
    ]
    assert [h["num_timesteps"] for h in _history(out)] == [300, 600]
    acc = _scalars(out / "tb" / "run_1")
    for window in WINDOWS:
        assert len(acc.Scalars(f"rollout/{window}/overshoot_deg")) == 2  # one per rollout
    info = json.loads((out / "train_info.json").read_text())
    assert info["n_envs"] == 2 and info["env_steps"] == 4 * EPISODE_STEPS
    with pytest.raises(ValueError, match=r"n_steps × n_envs = 150 × 2 = 300"):
        config.replace(total_timesteps=450)
    assert config.with_timesteps(450).total_timesteps == 600


def test_a_run_is_reproducible_from_its_seed(runs, tmp_path):
    import torch

    config, out = runs["sac", "gain"]
    again = train(config, tmp_path)
    assert _history(again) == _history(out)
    a = load_model(out / "model.zip").policy.state_dict()
    b = load_model(again / "model.zip").policy.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    other = train(config.replace(seed=1), tmp_path / "seed1")
    assert _history(other) != _history(out)


def test_ppo_linear_schedule_anneals_the_step_size_to_zero(runs, tmp_path):
    """SB3 sets the optimiser's step size from the schedule before each update; the last
    update of a run comes at progress 1, where ``"linear"`` reaches 0."""
    config, out = runs["ppo", "flap"]
    assert load_model(out / "model.zip").policy.optimizer.param_groups[0]["lr"] == 3e-4
    linear = config.replace(hyperparams={"lr_schedule": "linear"})
    model = load_model(train(linear, tmp_path) / "model.zip")
    assert model.lr_schedule(0.5) == pytest.approx(1.5e-4)
    assert model.policy.optimizer.param_groups[0]["lr"] == 0.0
    with pytest.raises(ValueError, match="lr_schedule='cosine'"):
        config.replace(hyperparams={"lr_schedule": "cosine"})


# --- resumption ---------------------------------------------------------------------------


class _Interrupted(Exception):
    pass


def test_resume_after_an_interruption_continues_steps_and_replay_buffer(tmp_path, monkeypatch):
    from stable_baselines3 import SAC

    config = tiny("sac", "gain", total=4 * EPISODE_STEPS)
    original = agent_callbacks.WindowMetricsCallback._on_step

    def crash_at_450(self):
        if self.num_timesteps == 450:
            raise _Interrupted
        return original(self)

    monkeypatch.setattr(agent_callbacks.WindowMetricsCallback, "_on_step", crash_at_450)
    with pytest.raises(_Interrupted):
        train(config, tmp_path)
    monkeypatch.undo()
    assert not (tmp_path / "model.zip").exists()
    ckpt = tmp_path / "checkpoints"
    assert sorted(p.name for p in ckpt.glob("model_*_steps.zip")) == [
        "model_150_steps.zip",
        "model_300_steps.zip",
    ]

    # An evaluation written after the newest checkpoint (an interrupt between the two) is
    # dropped on resume, and flown again: the history is the uninterrupted run's.
    history = json.loads((tmp_path / "evaluations.json").read_text())
    history["evaluations"].append({**history["evaluations"][-1], "num_timesteps": 450})
    (tmp_path / "evaluations.json").write_text(json.dumps(history))
    train(config, tmp_path, resume=True)
    model = load_model(tmp_path / "model.zip")
    assert model.num_timesteps == config.total_timesteps
    # The buffer saved at the end holds the 300 transitions restored and the 300 new ones:
    # without the restore it would hold 300.
    final = SAC.load(ckpt / "model_600_steps.zip", device="cpu")
    final.load_replay_buffer(ckpt / "model_replay_buffer_600_steps.pkl")
    assert final.replay_buffer is not None and final.replay_buffer.size() == 600
    assert (ckpt / "model_150_steps.zip").exists()  # nothing trained is lost
    info = json.loads((tmp_path / "train_info.json").read_text())
    first, second = info["sessions"]
    assert first["finished"] is False and first["end_timesteps"] == 300
    assert second["resumed_from"] == "checkpoints/model_300_steps.zip"
    assert second["start_timesteps"] == 300 and second["end_timesteps"] == 600
    assert [h["num_timesteps"] for h in _history(tmp_path)] == [150, 300, 450, 600]
    assert [p.name for p in (tmp_path / "tb").iterdir()] == ["run_1"]  # one TensorBoard run
    steps = [e.step for e in _scalars(tmp_path / "tb" / "run_1").Scalars("eval/mean_reward")]
    assert steps == [150, 300, 450, 600]


def _crash_at(monkeypatch, steps: int) -> list[int]:
    """Make training raise _Interrupted when its step count reaches `steps`; the returned
    one-item list holds that count, for the test to move."""
    stop_at = [steps]
    original = agent_callbacks.WindowMetricsCallback._on_step

    def crash(self):
        if self.num_timesteps == stop_at[0]:
            raise _Interrupted
        return original(self)

    monkeypatch.setattr(agent_callbacks.WindowMetricsCallback, "_on_step", crash)
    return stop_at


def test_checkpoints_share_one_copy_of_a_best_model_that_did_not_change(tmp_path):
    """Each checkpoint's copy of the best model is a hard link of the previous one while the
    best model is the same file, and a file of its own once a new best replaces it."""
    from rocket_env.io import atomic_open

    best, ckpt = tmp_path / "best_model.zip", tmp_path / "checkpoints"
    ckpt.mkdir()
    cb = agent_callbacks.RunCheckpointCallback(150, str(ckpt), best_model_path=best)
    with atomic_open(best, "wb") as f:
        f.write(b"first best")
    copies = [agent_callbacks.best_model_copy(ckpt, n) for n in (150, 300, 450)]
    cb._copy_best(best, copies[0])
    cb._copy_best(best, copies[1])
    assert copies[1].stat().st_ino == copies[0].stat().st_ino != best.stat().st_ino
    with atomic_open(best, "wb") as f:  # a new best: a new file
        f.write(b"second best")
    cb._copy_best(best, copies[2])
    assert [c.read_bytes() for c in copies] == [b"first best"] * 2 + [b"second best"]
    assert copies[2].stat().st_ino != copies[1].stat().st_ino
    assert not list(ckpt.glob("*.tmp"))


def test_a_resume_chooses_its_best_model_among_the_evaluations_it_keeps(tmp_path, monkeypatch):
    """Each checkpoint keeps the best model as it was then; a resume from it puts that back,
    so best_model.zip is not the model of an evaluation the resume drops (one written after
    the newest checkpoint: another checkpoint's model stands in for it)."""
    config = tiny("ppo", "flap", total=4 * EPISODE_STEPS)
    stop_at = _crash_at(monkeypatch, 450)
    with pytest.raises(_Interrupted):
        train(config, tmp_path)
    ckpt = tmp_path / "checkpoints"
    assert sorted(p.name for p in ckpt.glob("*.zip")) == [
        "best_model_150_steps.zip",
        "best_model_300_steps.zip",
        "model_150_steps.zip",
        "model_300_steps.zip",
    ]
    kept = (ckpt / "best_model_300_steps.zip").read_bytes()
    assert (tmp_path / "best_model.zip").read_bytes() == kept
    models = [(ckpt / f"model_{n}_steps.zip").read_bytes() for n in (150, 300)]
    dropped = next(m for m in models if m != kept)  # a model that is not the kept best
    (tmp_path / "best_model.zip").write_bytes(dropped)
    stop_at[0] = 301  # the resumed run's first step: nothing evaluated yet
    with pytest.raises(_Interrupted):
        train(config, tmp_path, resume=True)
    assert (tmp_path / "best_model.zip").read_bytes() == kept
    monkeypatch.undo()
    train(config, tmp_path, resume=True)
    best = [h for h in _history(tmp_path) if h["new_best"]][-1]
    model = load_model(tmp_path / "best_model.zip")
    assert model.num_timesteps == best["num_timesteps"]  # the history's newest best


def test_a_resume_with_no_evaluation_kept_has_no_best_model_yet(tmp_path, monkeypatch):
    """Checkpoints every 300 steps, evaluations every 450: interrupted at 500, the run resumes
    from its checkpoint at 300, before any evaluation, and the 450 evaluation's best model
    goes with the dropped evaluation; the resumed run's own evaluations choose it again."""
    config = tiny("ppo", "flap", total=4 * EPISODE_STEPS).replace(
        checkpoint_freq=2 * EPISODE_STEPS, eval={"freq": 3 * EPISODE_STEPS}
    )
    stop_at = _crash_at(monkeypatch, 500)
    with pytest.raises(_Interrupted):
        train(config, tmp_path)
    assert [h["num_timesteps"] for h in _history(tmp_path)] == [450]
    assert (tmp_path / "best_model.zip").exists()
    assert not list((tmp_path / "checkpoints").glob("best_*"))  # nothing evaluated by 300
    stop_at[0] = 301
    with pytest.raises(_Interrupted):
        train(config, tmp_path, resume=True)
    assert not (tmp_path / "best_model.zip").exists()
    monkeypatch.undo()
    train(config, tmp_path, resume=True)
    best = [h for h in _history(tmp_path) if h["new_best"]][-1]
    assert load_model(tmp_path / "best_model.zip").num_timesteps == best["num_timesteps"]


def test_resume_extends_a_finished_run_to_a_larger_budget(runs, tmp_path):
    config, finished = runs["ppo", "flap"]
    out = tmp_path / "run"
    shutil.copytree(finished, out)
    train(config.replace(total_timesteps=4 * EPISODE_STEPS), out, resume=True)
    assert load_model(out / "model.zip").num_timesteps == 600
    assert load_config(out / "config.json").total_timesteps == 600
    names = {p.name for p in (out / "checkpoints").iterdir()}
    assert {f"model_{n}_steps.zip" for n in (150, 300, 450, 600)} <= names


def test_resume_refuses_a_different_config_and_changes_nothing(runs):
    config, out = runs["sac", "gain"]
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(ValueError, match=r"hyperparams\.gamma: saved 0\.99, given 0\.98"):
        train(config.replace(hyperparams={"gamma": 0.98}), out, resume=True)
    with pytest.raises(ValueError, match=r"env\.action_mode"):
        train(
            config.replace(env={"action_mode": "flap", "gain_residual_octaves": 0}),
            out,
            resume=True,
        )
    with pytest.raises(ValueError, match="budget can only grow"):
        train(config.replace(total_timesteps=EPISODE_STEPS), out, resume=True)
    with pytest.raises(FileExistsError, match="resume=True"):
        train(config, out)
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def test_resume_needs_a_run(tmp_path):
    with pytest.raises(FileNotFoundError, match="config.json"):
        train(tiny("td3", "gain"), tmp_path, resume=True)


# --- evaluation ---------------------------------------------------------------------------


def _csv_rows(path):
    with path.open(newline="") as f:
        return list(csv.reader(f))


@pytest.mark.parametrize(("algo", "mode"), [("sac", "gain"), ("ppo", "flap"), ("td3", "flap")])
def test_evaluate_reproduces_the_flight_of_a_saved_model(runs, tmp_path, algo, mode):
    config, out = runs[algo, mode]
    first = evaluate(out / "model.zip", "ramped", 2, tmp_path / "a")
    second = evaluate(out / "model.zip", "ramped", 1, tmp_path / "b")
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == [
        "flight.png",
        "metrics.json",
        "trajectory.csv",
    ]
    assert json.loads((tmp_path / "a" / "metrics.json").read_text()) == first
    assert first["windows"] == second["windows"]
    assert first["episode_windows"][0] == first["episode_windows"][1]  # the nominal flight
    assert (first["algo"], first["action_mode"], first["plan"]) == (algo, mode, "ramped")
    for dist in ("rocket-attitude", "gymnasium", "stable-baselines3", "torch", "numpy", "python"):
        assert first["versions"][dist]
    assert (tmp_path / "a" / "flight.png").read_bytes()[:8] == PNG_SIGNATURE

    # The same model flown by baselines.run_episode through ModelPolicy, in its own env.
    model = load_model(out / "model.zip")
    assert model_env_config(model) == config.env
    env = make_env(model_env_config(model), "ramped")
    traj, metrics, infos = run_episode(env, ModelPolicy(model), seed=0)
    assert first["windows"] == {name: m.as_dict() for name, m in metrics.items()}
    rows = _csv_rows(tmp_path / "a" / "trajectory.csv")
    assert tuple(rows[0]) == TRAJECTORY_COLUMNS and len(rows) == 1 + traj.time_s.size
    roll = np.array([float(r[1]) for r in rows[1:]])
    pitch_flap = np.array([float(r[6]) for r in rows[1:]])
    np.testing.assert_array_equal(roll, traj.roll_deg)
    np.testing.assert_array_equal(pitch_flap, traj.pitch_flap_deg)

    if mode == "flap":  # a model that observes the error integrals, in an env without them
        plain = gym.make("RocketAttitude-v0", action_mode=mode)
        with pytest.raises(ValueError, match=r"observes shape \(12,\), got \(10,\)"):
            run_episode(plain, ModelPolicy(model), seed=0)

    # And the flight the training's final evaluation logged for the final model: the
    # training env has nothing random, so its validation set is its one flight.
    assert first["windows"] == _history(out)[-1]["flights"][0]
    assert len(_history(out)[-1]["flights"]) == 1
    assert first["episode_returns"][0] == pytest.approx(_history(out)[-1]["mean_reward"], abs=1e-5)


def test_best_model_is_the_best_evaluated_one(runs, tmp_path):
    _, out = runs["td3", "gain"]
    history = _history(out)
    best = max(history, key=lambda h: h["mean_reward"])
    record = evaluate(out / "best_model.zip", "ramped", 1, tmp_path)
    assert record["windows"] == best["flights"][0]


def test_evaluate_another_plan_and_a_checkpoint(runs, tmp_path):
    _, out = runs["sac", "flap"]
    record = evaluate(out / "checkpoints" / "model_150_steps.zip", "stepped", 1, tmp_path)
    assert record["plan"] == "stepped" and record["action_mode"] == "flap"
    assert record["windows"]["roll"]["target_deg"] == 90.0
    with pytest.raises(ValueError, match="plan"):
        evaluate(out / "model.zip", "loop", 1, tmp_path)
    with pytest.raises(ValueError, match="episodes"):
        evaluate(out / "model.zip", "ramped", 0, tmp_path)


def test_evaluate_randomized_flies_the_fixed_set_of_rockets(runs, tmp_path):
    from rocket_env.randomization import evaluation_flights

    _, out = runs["ppo", "gain"]
    first = evaluate(out / "model.zip", "ramped", 2, tmp_path / "a", randomize=True, seed=3)
    again = evaluate(out / "model.zip", "ramped", 2, tmp_path / "b", randomize=True, seed=3)
    assert first["episode_windows"] == again["episode_windows"]  # a fixed set
    assert first["episode_windows"][0] != first["episode_windows"][1]  # of different rockets
    nominal = evaluate(out / "model.zip", "ramped", 1, tmp_path / "c")
    assert first["windows"] != nominal["windows"]
    rocket = evaluation_flights(2, 3)[1]
    assert first["episode_params"][1]["thrust_lbf"] == rocket.thrust_lbf
    env = gym.make("RocketAttitude-v0", action_mode="gain", params=rocket)
    _, metrics, _ = run_episode(env, ModelPolicy(load_model(out / "model.zip")), seed=4)
    assert first["episode_windows"][1] == {n: m.as_dict() for n, m in metrics.items()}


def test_missing_and_corrupt_model_files(runs, tmp_path):
    _, out = runs["ppo", "gain"]
    missing = tmp_path / "nothing.zip"
    with pytest.raises(FileNotFoundError, match="nothing.zip"):
        evaluate(missing, "ramped", 1, tmp_path / "o")

    noise = tmp_path / "noise" / "model.zip"
    noise.parent.mkdir()
    noise.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(ValueError, match=r"noise.*not a readable zip"):
        evaluate(noise, "ramped", 1, tmp_path / "o", action_mode="gain")

    data = (out / "model.zip").read_bytes()
    truncated = tmp_path / "cut" / "model.zip"
    truncated.parent.mkdir()
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="cut"):
        load_model(truncated, action_mode="gain")

    not_sb3 = tmp_path / "other" / "model.zip"
    not_sb3.parent.mkdir()
    with zipfile.ZipFile(not_sb3, "w") as z:
        z.writestr("readme.txt", "hello")
    with pytest.raises(ValueError, match="not a stable-baselines3 model"):
        load_model(not_sb3, action_mode="gain")
    assert not (tmp_path / "o").exists()


def test_mismatched_model_files(runs, tmp_path):
    from stable_baselines3 import A2C, PPO

    _, out = runs["sac", "gain"]
    with pytest.raises(ValueError, match="action_mode='gain', not 'flap'"):
        evaluate(out / "model.zip", "ramped", 1, tmp_path / "o", action_mode="flap")

    # A SAC model beside the config of a TD3 run does not belong to it.
    stray = tmp_path / "stray"
    stray.mkdir()
    shutil.copy(out / "model.zip", stray / "model.zip")
    save_config(default_config("td3"), stray / "config.json")
    with pytest.raises(ValueError, match=r"SAC model.*TD3"):
        load_model(stray / "model.zip")
    # ... nor beside the config of a SAC run in the other mode.
    save_config(default_config("sac", "flap"), stray / "config.json")
    with pytest.raises(ValueError, match="does not belong"):
        load_model(stray / "model.zip")

    # Another env's model: Pendulum's observations are (3,), its actions (1,).
    pendulum = tmp_path / "pendulum.zip"
    PPO("MlpPolicy", "Pendulum-v1", n_steps=64, batch_size=32, device="cpu").save(pendulum)
    with pytest.raises(ValueError, match=r"pendulum\.zip.*observation space"):
        evaluate(pendulum, "ramped", 1, tmp_path / "o", action_mode="gain")
    with pytest.raises(ValueError, match="action mode"):
        load_model(pendulum)  # a model that says nothing needs action_mode

    a2c = tmp_path / "a2c.zip"
    A2C("MlpPolicy", gym.make("RocketAttitude-v0"), device="cpu").save(a2c)
    with pytest.raises(ValueError, match="none of PPO, SAC, TD3"):
        load_model(a2c, action_mode="flap")


def test_model_policy_flies_like_a_controller(runs):
    config, out = runs["td3", "flap"]
    model = load_model(out / "model.zip")
    policy = ModelPolicy(model)
    assert policy.action_mode == "flap"
    policy.reset()
    obs, _ = make_env(model_env_config(model)).reset(seed=0)
    action = policy(obs)
    assert action.shape == (2,) and action.dtype == np.float32
    assert np.all(np.abs(action) <= 1.0)
    with pytest.raises(ValueError, match="action_mode"):
        run_episode(gym.make("RocketAttitude-v0", action_mode="gain"), policy)
    with pytest.raises(ValueError, match="'flap', not action_mode='gain'"):
        ModelPolicy(model, action_mode="gain")
    assert EnvConfig.from_dict(model.rocket_attitude["env"]) == config.env


# --- training conditions (domain randomisation) -----------------------------------------

ROBUST = {
    "randomize": True,
    "disturbances": {"gust_deg": 2.0, "turbulence_deg": 0.5},
    "fault": "stuck-roll-flap",
}


@pytest.mark.parametrize(
    ("changes", "error", "message"),
    [
        ({"randomize": 1}, ValueError, r"EnvConfig.randomize=1 must be a bool"),
        ({"fault": "stuck-pitch-flap"}, ValueError, r"EnvConfig.fault='stuck-pitch-flap' is not"),
        ({"fault": ""}, ValueError, r"EnvConfig.fault='' is not one of"),
        ({"disturbances": "gust"}, ValueError, r"EnvConfig.disturbances='gust' must be None or"),
        ({"disturbances": {"gust": 1.0}}, TypeError, r"unknown Disturbances field\(s\): gust"),
        (
            {"disturbances": {"delay_steps": 1.5}},
            ValueError,
            r"EnvConfig.disturbances: delay_steps=1.5 must be an integer in \[0, 10\]",
        ),
        (
            {"disturbances": {"gust_deg": 20.0}},
            ValueError,
            r"gust_deg=20.0 is outside the allowed range \[-10.0, 10.0\] \(deg\)",
        ),
        ({"disturbances": {"fin_mixing": 1}}, ValueError, r"fin_mixing=1 must be a bool"),
        ({"lead_realization": "bilinear"}, ValueError, r"lead_realization='bilinear' is not"),
        (
            {"action_mode": "flap", "lead_realization": "tustin"},
            ValueError,
            r"EnvConfig.lead_realization='tustin' needs action_mode='gain'",
        ),
        (
            {"lead_realization": "continuous", "fault": "stuck-roll-flap"},
            ValueError,
            r"EnvConfig.lead_realization='continuous' trains without disturbances and fault",
        ),
    ],
)
def test_bad_training_conditions_fail_in_the_config(changes, error, message):
    with pytest.raises(error, match=message):
        EnvConfig(**changes)
    with pytest.raises(error, match=message):  # and through the run's config (absolute gains)
        default_config("td3", env=changes)


def test_the_lead_realization_is_part_of_the_agents_interface():
    """Kept by ``flight()``, passed to the env only when not the default (the kwargs of a
    config without it are those of before), and flown by the env made from it."""
    env = EnvConfig(lead_realization="continuous", randomize=True)
    assert env.flight().lead_realization == "continuous"
    assert env.make_kwargs()["lead_realization"] == "continuous"
    assert "lead_realization" not in EnvConfig().make_kwargs()
    made = gym.make("RocketAttitude-v0", **env.flight().make_kwargs())
    assert made.unwrapped.lead_realization == "continuous"
    assert EnvConfig.from_dict(env.to_dict()) == env


def test_training_conditions_round_trip_and_stay_hashable(tmp_path):
    config = default_config("ppo", "flap", env=ROBUST)
    env = config.env
    assert env.disturbances == Disturbances(gust_deg=2.0, turbulence_deg=0.5)
    same = EnvConfig(
        action_mode="flap",
        error_integral=True,
        randomize=True,
        disturbances={"turbulence_deg": 0.5, "gust_deg": 2.0},  # any order, same config
        fault="stuck-roll-flap",
    )
    assert env == same and hash(env) == hash(same) and len({config, config}) == 1
    assert EnvConfig(disturbances={}).disturbances is None
    data = config.to_dict()
    assert data["env"]["disturbances"] == {"gust_deg": 2.0, "turbulence_deg": 0.5}
    assert TrainConfig.from_dict(json.loads(json.dumps(data))) == config
    save_config(config, tmp_path / "config.json")
    assert load_config(tmp_path / "config.json") == config
    # replace, differences and the TensorBoard hparams see the new fields
    assert config.replace(env={"fault": None}).env.fault is None
    plain = default_config("ppo", "flap")
    assert plain.differences(config) == {
        "env.randomize": (False, True),
        "env.disturbances.gust_deg": (None, 2.0),
        "env.disturbances.turbulence_deg": (None, 0.5),
        "env.fault": (None, "stuck-roll-flap"),
    }
    hp = config.hparams()
    assert hp["env.randomize"] is True and hp["env.fault"] == "stuck-roll-flap"
    assert hp["env.disturbances.gust_deg"] == 2.0
    assert plain.hparams()["env.fault"] == "none" and plain.hparams()["env.disturbances"] == "none"
    assert all(isinstance(v, (bool, str, int, float)) for v in hp.values())
    # make_kwargs passes them to the env, flight() leaves them out
    base = gym.make("RocketAttitude-v0", **env.make_kwargs()).unwrapped
    assert base._sampler is not None and base.fault.name == "stuck-roll-flap"
    assert (base.disturbances.gust_deg, base.disturbances.turbulence_deg) == (2.0, 0.5)
    flown = env.flight()
    assert (flown.randomize, flown.disturbances, flown.fault) == (False, None, None)
    assert flown.action_mode == "flap" and flown.error_integral
    assert not {"randomize", "disturbances", "fault"} & set(flown.make_kwargs())
    assert plain.env.make_kwargs() == flown.make_kwargs()


@pytest.fixture(scope="module")
def robust_run(tmp_path_factory):
    """A tiny SAC run on randomised rockets under a gust, turbulence and a stuck roll flap,
    with the training envs it made recorded (the native vector env, ``agents.train``)."""
    import agents.train as agents_train

    made = []

    class RecordingVecEnv(agents_train.RocketVecEnv):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            made.append(self)

    config = tiny("sac", "gain", flights=2, env=ROBUST)
    mp = pytest.MonkeyPatch()
    mp.setattr(agents_train, "RocketVecEnv", RecordingVecEnv)
    try:
        out = train(config, tmp_path_factory.mktemp("robust"))
    finally:
        mp.undo()
    return config, out, made


def test_training_under_randomization_and_disturbances(robust_run):
    config, out, made = robust_run
    assert (out / "model.zip").is_file() and (out / "best_model.zip").is_file()
    saved = load_config(out / "config.json")
    assert saved == config
    assert saved.env.randomize and saved.env.fault == "stuck-roll-flap"
    assert saved.env.disturbance_options == {"gust_deg": 2.0, "turbulence_deg": 0.5}
    assert load_model(out / "model.zip").num_timesteps == TINY_STEPS
    # the training env (agents.train.train), one native vector env; the validation envs are
    # the flights' own single envs
    (trained,) = made
    single = trained.venv.single_env  # the vector env's settings, validated by the single env
    assert trained.num_envs == 1 and single._sampler is not None
    assert trained.venv.rocket(0) != single.nominal_params  # flown last: a drawn rocket
    assert single.disturbances.gust_deg == 2.0 and single.disturbances.turbulence_deg == 0.5
    assert single.fault is not None and single.fault.name == "stuck-roll-flap"
    history = _history(out)
    assert [h["num_timesteps"] for h in history] == [150, 300]


def test_the_evaluations_fly_the_validation_set(robust_run):
    """Each evaluation flies the validation flights, drawn like the training env's (a drawn
    rocket each, its disturbances and fault, from the validation seeds); the last one's
    metrics are those of the final model flown on each flight independently."""
    from agents.flightsets import SEED_RANGES, validation_set

    config, out, _ = robust_run
    flights = validation_set(config.env, 2)
    assert [f.seed for f in flights] == [SEED_RANGES["validation"].start + k for k in range(2)]
    assert flights[0].params != flights[1].params != RocketParams()
    assert all(
        f.fault == "stuck-roll-flap" and f.disturbances == config.env.disturbances for f in flights
    )
    model = load_model(out / "model.zip")
    history = _history(out)
    for k, flight in enumerate(flights):
        env = gym.make(
            "RocketAttitude-v0",
            **config.env.flight().make_kwargs(),
            params=flight.params,
            disturbances=config.env.disturbance_options,
            fault="stuck-roll-flap",
        )
        _, metrics, _ = run_episode(env, ModelPolicy(model), seed=flight.seed)
        logged = history[-1]["flights"][k]
        assert list(logged) == list(metrics)
        for name, m in metrics.items():
            # The evaluation predicts both flights' actions in one batch: the same network
            # to float32 rounding, which the unstable airframe amplifies to ~1e-7.
            want = m.as_dict()
            assert {k: v for k, v in logged[name].items() if v is None} == {
                k: v for k, v in want.items() if v is None
            }
            assert {k: v for k, v in logged[name].items() if v is not None} == pytest.approx(
                {k: v for k, v in want.items() if v is not None}, rel=1e-5, abs=1e-6
            )
    assert history[-1]["flights"][0] != history[-1]["flights"][1]


def _nominal_flight(model, mode):
    """The model flown, independently of evaluate and the benchmark, on the thesis rocket
    with no disturbance or fault."""
    env = gym.make("RocketAttitude-v0", action_mode=mode)
    _, metrics, infos = run_episode(env, ModelPolicy(model), seed=0)
    return {n: m.as_dict() for n, m in metrics.items()}, infos


def test_a_robust_model_is_flown_on_the_asked_flights_not_its_training_ones(robust_run, tmp_path):
    config, out, _ = robust_run
    model = load_model(out / "model.zip")
    nominal, _ = _nominal_flight(model, "gain")
    faulted = gym.make("RocketAttitude-v0", **config.env.make_kwargs())
    _, faulted_metrics, _ = run_episode(faulted, ModelPolicy(model), seed=0)
    assert {n: m.as_dict() for n, m in faulted_metrics.items()} != nominal  # conditions matter

    assert model_env_config(model) == config.env.flight()
    assert model_env_config(model, training=True) == config.env

    # evaluate: the nominal flight, the training conditions only recorded
    record = evaluate(out / "model.zip", "ramped", 1, tmp_path / "eval")
    assert record["windows"] == nominal
    assert record["env"]["config"] == config.env.flight().to_dict()
    assert record["env"]["trained_on"] == config.env.to_dict()

    # the benchmark's fly path: its own flights (nominal, and a fault it names)
    from agents.flightsets import Flight
    from experiments.benchmark_flying import _fly_set, _model_interface
    from rocket_env import RAMPED

    interface = _model_interface(out / "model.zip", "gain")
    assert EnvConfig.from_dict(interface) == config.env.flight()
    flights = [
        Flight("nominal", RAMPED, RocketParams(), 0),
        Flight("fault-weak", RAMPED, RocketParams(), 0, None, "weak-pitch-flap"),
    ]
    result = _fly_set("sac-gain", 0, interface, "model.zip", "x", flights, False, None, str(out))
    by_flight = {e["flight"]: e["metrics"] for e in result["episodes"]}
    assert by_flight["nominal"] == nominal
    weak = gym.make("RocketAttitude-v0", action_mode="gain", fault="weak-pitch-flap")
    _, weak_metrics, _ = run_episode(weak, ModelPolicy(model), seed=0)
    assert by_flight["fault-weak"] == {n: m.as_dict() for n, m in weak_metrics.items()}
