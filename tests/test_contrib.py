"""sb3-contrib's ARS and recurrent PPO as agents: configs, training runs, resumption,
evaluation, and the LSTM state that flying a recurrent policy must carry."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

pytest.importorskip("sb3_contrib")
pytest.importorskip("tensorboard")

import torch  # noqa: E402

from agents import callbacks as agent_callbacks  # noqa: E402
from agents.config import (  # noqa: E402
    CONTRIB_ALGORITHMS,
    TrainConfig,
    default_config,
    load_config,
)
from agents.evaluate import (  # noqa: E402
    ModelPolicy,
    evaluate,
    inspect_model,
    load_model,
    model_env_config,
)
from agents.hyperparams import ARSParams, PPOParams, RecurrentPPOParams  # noqa: E402
from agents.sections import EPISODE_STEPS  # noqa: E402
from agents.train import ALGORITHM_CLASSES, make_env, train  # noqa: E402
from baselines import run_episode  # noqa: E402

WINDOWS = ("roll", "pitch_up", "pitch_return")
# A measurement delay: the flights on which the policy's memory matters.
DELAYED = {"disturbances": {"delay_steps": 2}}
# ARS with n_delta=2 flies 4 flights of 150 steps per iteration on the thesis rocket.
ARS_ITERATION = 4 * EPISODE_STEPS


def tiny(algo: str, mode: str, total: int, **changes) -> TrainConfig:
    """A run of a few flights with tiny networks, checkpointed and evaluated every flight."""
    if algo == "ars":
        hp: dict = {"n_delta": 2}
    else:
        hp = {"n_steps": EPISODE_STEPS, "batch_size": 50, "n_epochs": 2, "net_arch": (8,)}
        hp["lstm_hidden_size"] = 8
    hp.update(changes.pop("hyperparams", {}))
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
    """Tiny runs: ARS in gain mode (linear) and flap mode (MLP), recurrent PPO in flap mode
    under a measurement delay and in gain mode."""
    configs = {
        "ars-gain": tiny("ars", "gain", 2 * ARS_ITERATION),
        "ars-flap": tiny("ars", "flap", ARS_ITERATION, hyperparams={"policy": "mlp"}),
        "rppo-flap": tiny("rppo", "flap", 2 * EPISODE_STEPS, env=DELAYED),
        "rppo-gain": tiny("rppo", "gain", 2 * EPISODE_STEPS),
    }
    return {
        name: (config, train(config, tmp_path_factory.mktemp(name)))
        for name, config in configs.items()
    }


def _history(run_dir):
    return json.loads((run_dir / "evaluations.json").read_text())["evaluations"]


# --- configs ------------------------------------------------------------------------------


@pytest.mark.parametrize("algo", CONTRIB_ALGORITHMS)
@pytest.mark.parametrize("mode", ["gain", "flap"])
def test_default_configs_round_trip(algo, mode):
    cfg = default_config(algo, mode)
    assert type(cfg.hyperparams) is {"ars": ARSParams, "rppo": RecurrentPPOParams}[algo]
    assert cfg.env.error_integral == (mode == "flap")
    assert TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    assert cfg.total_timesteps % cfg.rollout_steps == 0


def test_recurrent_ppo_keeps_ppo_defaults_and_rollouts():
    ppo, rppo = PPOParams(), RecurrentPPOParams()
    assert {k: v for k, v in rppo.to_dict().items() if k in ppo.to_dict()} == ppo.to_dict()
    cfg = default_config("rppo", "flap")
    assert cfg.rollout_steps == rppo.n_steps
    with pytest.raises(ValueError, match=r"n_steps × n_envs = 1500 × 1 = 1500 \(RPPO"):
        cfg.replace(total_timesteps=1000)


@pytest.mark.parametrize(
    ("algo", "changes", "message"),
    [
        ("ars", {"n_delta": 0}, r"ARSParams.n_delta=0 is outside the allowed range \[1, 1024\]"),
        ("ars", {"n_delta": 4, "n_top": 5}, r"ARSParams.n_top=5 is outside .*\[1, 4\]"),
        ("ars", {"n_top": 0}, r"ARSParams.n_top=0 is outside the allowed range \[1, 8\]"),
        ("ars", {"n_top": 2.0}, r"ARSParams.n_top=2.0 must be an integer"),
        ("ars", {"delta_std": 0.0}, r"ARSParams.delta_std=0.0 is outside .*\(0.0, 10.0\]"),
        ("ars", {"learning_rate": -1.0}, r"ARSParams.learning_rate=-1.0 is outside"),
        ("ars", {"policy": "tree"}, r"ARSParams.policy='tree' is not one of"),
        ("ars", {"net_arch": (16, 0)}, r"ARSParams.net_arch=\(16, 0\) is not a tuple"),
        ("ars", {"zero_policy": 1}, r"ARSParams.zero_policy=1 must be a bool"),
        ("ars", {"n_eval_episodes": 0}, r"ARSParams.n_eval_episodes=0 is outside"),
        ("rppo", {"lstm_hidden_size": 0}, r"RecurrentPPOParams.lstm_hidden_size=0 is outside"),
        ("rppo", {"n_lstm_layers": 5}, r"RecurrentPPOParams.n_lstm_layers=5 is outside .*4\]"),
        ("rppo", {"shared_lstm": True}, r"shared_lstm=True and enable_critic_lstm=True"),
        ("rppo", {"enable_critic_lstm": "no"}, r"enable_critic_lstm='no' must be a bool"),
        ("rppo", {"batch_size": 5000}, r"RecurrentPPOParams.batch_size=5000 is outside"),
        ("rppo", {"gamma": 1.5}, r"RecurrentPPOParams.gamma=1.5 is outside"),
    ],
)
def test_bad_hyperparameters_name_field_value_and_range(algo, changes, message):
    with pytest.raises(ValueError, match=message):
        default_config(algo, hyperparams=changes)
    with pytest.raises(ValueError, match=message):  # and read from a file
        TrainConfig.from_dict({"algo": algo, "hyperparams": changes})


def test_hyperparams_must_be_exactly_the_algorithms():
    with pytest.raises(ValueError, match="is not PPOParams, which algo='ppo' needs"):
        TrainConfig(algo="ppo", hyperparams=RecurrentPPOParams())
    with pytest.raises(ValueError, match="is not RecurrentPPOParams"):
        TrainConfig(algo="rppo", hyperparams=PPOParams())
    with pytest.raises(TypeError, match="ARSParams.*n_steps"):
        TrainConfig.from_dict({"algo": "ars", "hyperparams": {"n_steps": 150}})
    assert ARSParams(n_delta=5).top == 5 and ARSParams(n_delta=5, n_top=2).top == 2


def test_ars_trains_on_one_env():
    with pytest.raises(ValueError, match=r"TrainConfig.n_envs=2: ARS needs n_envs=1"):
        default_config("ars", n_envs=2)
    assert default_config("rppo").with_timesteps(4000, n_envs=2).rollout_steps == 3000


# --- training runs ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "checkpoints"),
    [
        ("ars-gain", [ARS_ITERATION, 2 * ARS_ITERATION]),
        ("ars-flap", [ARS_ITERATION]),
        ("rppo-flap", [EPISODE_STEPS, 2 * EPISODE_STEPS]),
        ("rppo-gain", [EPISODE_STEPS, 2 * EPISODE_STEPS]),
    ],
)
def test_training_run_writes_its_files(runs, name, checkpoints):
    """ARS validates and checkpoints between iterations, whatever checkpoint_freq asks;
    recurrent PPO between rollouts, as PPO."""
    config, out = runs[name]
    for file in ("config.json", "model.zip", "best_model.zip", "train_info.json"):
        assert (out / file).is_file(), file
    assert load_config(out / "config.json") == config
    names = sorted(p.name for p in (out / "checkpoints").iterdir())
    kept = [f"model_{n}_steps.zip" for n in checkpoints]
    assert names == sorted([*kept, *(f"best_{k}" for k in kept)])  # with the best as it was
    assert [h["num_timesteps"] for h in _history(out)] == checkpoints
    info = json.loads((out / "train_info.json").read_text())
    assert info["env_steps"] == checkpoints[-1] and info["finished"] is True
    assert info["versions"]["sb3-contrib"]
    for file in ("model.zip", "best_model.zip", f"checkpoints/model_{checkpoints[0]}_steps.zip"):
        assert inspect_model(out / file).algo == config.algo
    model = load_model(out / "model.zip")
    assert model.num_timesteps == checkpoints[-1]
    assert model_env_config(model, training=True) == config.env


@pytest.mark.parametrize("name", ["ars-gain", "rppo-flap"])
def test_tensorboard_holds_the_training_flights_window_metrics(runs, name):
    """ARS flies its candidates inside sb3-contrib's evaluate_policy; agents.contrib.ARS
    hands its infos to the callbacks, so the training flights' metrics are logged."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    _, out = runs[name]
    acc = EventAccumulator(str(out / "tb" / "run_1"))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert "eval/mean_reward" in tags
    for prefix in ("rollout", "eval"):
        for window in WINDOWS:
            assert f"{prefix}/{window}/overshoot_deg" in tags


def test_ars_linear_policy_is_clip_of_w_x(runs):
    """The ARS linear policy (no bias) flown by ModelPolicy is clip(W x, -1, 1) of its
    weights, computed here by hand, on every step of a flight: in gain mode a correction of
    thesis-7.2's gains (ARS-gain's default residual gains, agents.residual)."""
    from agents.residual import residual_to_action

    config, out = runs["ars-gain"]
    octaves = config.env.gain_residual_octaves
    assert octaves == 1.0
    model = load_model(out / "best_model.zip")
    (weight,) = [p.detach().numpy() for p in model.policy.parameters()]
    assert weight.shape == (2, 10) and np.any(weight != 0)  # the search moved the weights
    env = make_env(model_env_config(model))
    seen = []
    policy = ModelPolicy(model)

    def recording(obs):
        action = policy(obs)
        seen.append((obs.astype(np.float64), action))
        return action

    recording.action_mode = "gain"  # type: ignore[attr-defined]
    run_episode(env, recording, seed=0)
    assert len(seen) == EPISODE_STEPS
    for obs, action in seen:
        expected = np.clip(weight.astype(np.float64) @ obs, -1.0, 1.0)
        expected = residual_to_action(expected, obs, octaves)
        np.testing.assert_allclose(action, expected, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("name", ["ars-gain", "ars-flap", "rppo-flap", "rppo-gain"])
def test_model_policy_flies_what_the_validation_flew(runs, name):
    """ModelPolicy through run_episode and the training's final validation (SB3's
    evaluate_policy, with its own handling of the LSTM state) fly the final model on the
    same validation flight (the delayed one for rppo-flap): returns and metrics agree."""
    from gymnasium.wrappers import RecordEpisodeStatistics

    from agents.flightsets import validation_set

    config, out = runs[name]
    final = _history(out)[-1]
    (flight,) = validation_set(config.env, config.eval.flights)  # nothing random: one
    env = RecordEpisodeStatistics(flight.make_env(config.env))
    _, metrics, infos = run_episode(env, ModelPolicy(load_model(out / "model.zip")), seed=0)
    assert {n: m.as_dict() for n, m in metrics.items()} == final["flights"][0]
    assert infos[-1]["episode"]["r"] == pytest.approx(final["mean_reward"], abs=1e-5)


@pytest.mark.parametrize("name", ["ars-gain", "rppo-gain"])
def test_evaluate_flies_what_the_validation_flew(runs, tmp_path, name):
    """evaluate() flies the nominal flight, the validation flight of these runs."""
    config, out = runs[name]
    record = evaluate(out / "model.zip", "ramped", 2, tmp_path)
    assert record["algo"] == config.algo and record["action_mode"] == config.action_mode
    assert record["episode_windows"][0] == record["episode_windows"][1]  # state reset
    final = _history(out)[-1]
    assert record["windows"] == final["flights"][0]
    assert record["episode_returns"][0] == pytest.approx(final["mean_reward"], abs=1e-5)


# --- the recurrent state ------------------------------------------------------------------


def _lstm_actions(model, observations):
    """The deterministic actions of a recurrent PPO policy on one flight's observations,
    computed from its torch modules: one LSTM step per observation from a zero state, the
    actor's MLP and action head, clipped to the box. Independent of ``predict``'s state
    handling."""
    policy = model.policy
    lstm = policy.lstm_actor
    h = torch.zeros(lstm.num_layers, 1, lstm.hidden_size)
    c = torch.zeros_like(h)
    actions = []
    with torch.no_grad():
        for obs in observations:
            x = torch.as_tensor(obs, dtype=torch.float32).reshape(1, 1, -1)
            out, (h, c) = lstm(x, (h, c))
            latent = policy.mlp_extractor.forward_actor(out[0])
            actions.append(np.clip(policy.action_net(latent).numpy()[0], -1.0, 1.0))
    return np.array(actions)


def _fly_recording(policy, env, seed):
    observations, actions = [], []

    def recording(obs):
        action = policy(obs)
        observations.append(np.array(obs))
        actions.append(action)
        return action

    recording.action_mode = policy.action_mode  # type: ignore[attr-defined]
    recording.reset = policy.reset  # type: ignore[attr-defined]
    run_episode(env, recording, seed=seed)
    return np.array(observations), np.array(actions)


def test_model_policy_carries_the_lstm_state_and_resets_it_per_flight(runs):
    config, out = runs["rppo-flap"]
    model = load_model(out / "model.zip")
    policy = ModelPolicy(model)
    assert (
        policy.recurrent
        and not ModelPolicy(load_model(runs["ars-flap"][1] / "model.zip")).recurrent
    )
    # A delayed, turbulent flight: the observations differ from step to step.
    env = make_env(model_env_config(model), disturbances={"delay_steps": 2, "turbulence_deg": 1})
    obs_a, act_a = _fly_recording(policy, env, seed=3)
    assert policy.state is not None and len(policy.state) == 2  # hidden and cell
    np.testing.assert_allclose(act_a, _lstm_actions(model, obs_a), rtol=1e-5, atol=1e-6)

    # Flown again, the state restarts at the flight's start: the same flight, action for
    # action. Carried over (no reset), the first actions would differ.
    obs_b, act_b = _fly_recording(policy, env, seed=3)
    np.testing.assert_array_equal(obs_b, obs_a)
    np.testing.assert_array_equal(act_b, act_a)
    start = {"episode_start": np.array([False]), "deterministic": True}
    carried = model.predict(obs_a[0], state=policy.state, **start)[0]
    assert not np.allclose(carried, act_a[0], atol=1e-6)

    # The memory matters: a policy whose state restarted at every step acts otherwise.
    memoryless = np.array(
        [
            model.predict(o, state=None, episode_start=np.array([True]), deterministic=True)[0]
            for o in obs_a
        ]
    )
    np.testing.assert_allclose(memoryless[0], act_a[0], rtol=1e-5, atol=1e-6)
    assert not np.allclose(memoryless[1:], act_a[1:], atol=1e-6)


# --- resumption and stopping --------------------------------------------------------------


class _Interrupted(Exception):
    pass


@pytest.mark.parametrize(
    ("algo", "total", "crash_at", "checkpoints"),
    [
        ("ars", 3 * ARS_ITERATION, 2 * ARS_ITERATION + 10, [1, 2, 3]),
        ("rppo", 4 * EPISODE_STEPS, 3 * EPISODE_STEPS + 10, [1, 2, 3, 4]),
    ],
)
def test_resume_after_an_interruption(tmp_path, monkeypatch, algo, total, crash_at, checkpoints):
    unit = ARS_ITERATION if algo == "ars" else EPISODE_STEPS
    config = tiny(algo, "flap", total)
    original = agent_callbacks.WindowMetricsCallback._on_step

    def crash(self):
        if self.num_timesteps == crash_at:
            raise _Interrupted
        return original(self)

    monkeypatch.setattr(agent_callbacks.WindowMetricsCallback, "_on_step", crash)
    with pytest.raises(_Interrupted):
        train(config, tmp_path)
    monkeypatch.undo()
    assert not (tmp_path / "model.zip").exists()
    _, resumed_from = agent_callbacks.list_checkpoints(tmp_path / "checkpoints")[-1]
    assert resumed_from.name == f"model_{crash_at // unit * unit}_steps.zip"

    train(config, tmp_path, resume=True)
    model = load_model(tmp_path / "model.zip")
    assert model.num_timesteps == total
    names = sorted(p.name for p in (tmp_path / "checkpoints").glob("model_*"))
    assert names == sorted(f"model_{k * unit}_steps.zip" for k in checkpoints)
    if algo == "ars":  # the search resumes from the checkpoint's weights, not from zero
        start = ALGORITHM_CLASSES["ars"].load(resumed_from, device="cpu")
        vector = torch.nn.utils.parameters_to_vector(start.policy.parameters())
        assert torch.any(start.weights != 0) and torch.equal(start.weights, vector.detach())
    info = json.loads((tmp_path / "train_info.json").read_text())
    first, second = info["sessions"]
    assert first["finished"] is False
    assert second["resumed_from"] == f"checkpoints/{resumed_from.name}"
    assert second["end_timesteps"] == total and info["finished"] is True
    assert [h["num_timesteps"] for h in _history(tmp_path)] == [k * unit for k in checkpoints]


def test_ars_run_past_its_budget_resumes_and_extends(runs, tmp_path):
    """ARS ends at the first iteration's end at or after its budget: a finished run whose
    last checkpoint lies past the budget resumes as finished, and extends."""
    config, finished = runs["ars-flap"]
    out = tmp_path / "run"
    shutil.copytree(finished, out)
    before = load_model(out / "model.zip")
    # A budget below the last checkpoint: the run is finished, nothing is trained.
    train(config.replace(total_timesteps=ARS_ITERATION - 100), out, resume=True)
    after = load_model(out / "model.zip")
    assert after.num_timesteps == ARS_ITERATION and torch.equal(after.weights, before.weights)
    train(config.replace(total_timesteps=ARS_ITERATION + 1), out, resume=True)
    assert load_model(out / "model.zip").num_timesteps == 2 * ARS_ITERATION


def test_after_eval_returning_false_stops_ars_at_the_iterations_end(tmp_path):
    from stable_baselines3.common.callbacks import BaseCallback

    class Stop(BaseCallback):
        def _on_step(self) -> bool:
            return False

    config = tiny("ars", "gain", 4 * ARS_ITERATION)
    out = train(config, tmp_path, after_eval=Stop())
    info = json.loads((out / "train_info.json").read_text())
    # The first validation, at the start of the second iteration, said stop: that
    # iteration is flown to its end, and no further one.
    assert info["env_steps"] == 2 * ARS_ITERATION and not info["finished"]
    assert [h["num_timesteps"] for h in _history(out)] == [ARS_ITERATION]


# --- the command line ---------------------------------------------------------------------


def test_cli_trains_and_evaluates_ars(tmp_path, capsys):
    from experiments.cli import main

    run = tmp_path / "ars"
    # --timesteps 1: one iteration of the default 16 flights of the thesis rocket.
    assert (
        main(["train", "--algo", "ars", "--mode", "gain", "--timesteps", "1", "--out", str(run)])
        == 0
    )
    printed = capsys.readouterr().out
    assert "trained ARS (gain mode) for 1 steps" in printed
    assert "ARS flies whole iterations: 2,400 steps flown" in printed
    info = json.loads((run / "train_info.json").read_text())
    assert info["env_steps"] == 16 * EPISODE_STEPS and info["finished"] is True
    out = tmp_path / "eval"
    argv = ["evaluate", "--model", str(run / "best_model.zip"), "--plan", "stepped"]
    assert main([*argv, "--out", str(out)]) == 0
    assert json.loads((out / "metrics.json").read_text())["algo"] == "ars"
    with pytest.raises(SystemExit):
        main(["train", "--algo", "ars", "--n-envs", "2", "--out", str(tmp_path / "no")])
    assert "ARS needs n_envs=1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train", "--algo", "a2c", "--out", str(tmp_path / "no")])
    assert "invalid choice: 'a2c'" in capsys.readouterr().err
