"""Residual gains (agents.residual): a gain-mode agent's action as a correction of
thesis-7.2's gains, the same conversion in training and whenever the model flies."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from agents.config import EnvConfig, default_config  # noqa: E402
from agents.evaluate import ModelPolicy, load_model  # noqa: E402
from agents.residual import ResidualGainsVecEnv, residual_to_action  # noqa: E402
from agents.train import make_env, train  # noqa: E402
from baselines import make_controller  # noqa: E402
from baselines.rollout import run_episode  # noqa: E402
from rocket_env.env import RocketAttitudeEnv, action_to_gain  # noqa: E402


def _thesis_flight_observations() -> np.ndarray:
    env = RocketAttitudeEnv(action_mode="gain", flight_plan="stepped")
    policy = make_controller("thesis-7.2")
    obs, _ = env.reset(seed=0)
    seen = [obs]
    done = False
    while not done:
        obs, _, done, _, _ = env.step(policy(obs))
        seen.append(obs)
    return np.array(seen)


def test_a_zero_residual_is_thesis_7_2_and_an_octave_doubles_or_halves_its_gains():
    """Against the thesis-7.2 controller itself (baselines.SCHEDULES' Table 7.2) on the
    observations of one of its flights."""
    obs = _thesis_flight_observations()
    thesis = make_controller("thesis-7.2")(obs)
    np.testing.assert_array_equal(residual_to_action(np.zeros((len(obs), 2)), obs, 1.0), thesis)
    k = action_to_gain(thesis)
    up = action_to_gain(residual_to_action(np.ones((len(obs), 2)), obs, 1.0))
    down = action_to_gain(residual_to_action(-np.ones((len(obs), 2)), obs, 1.0))
    np.testing.assert_allclose(up, np.minimum(2.0 * k, 20.0), rtol=1e-6)
    np.testing.assert_allclose(down, 0.5 * k, rtol=1e-6)
    # out of the box: clipped, as the env clips its own actions
    np.testing.assert_array_equal(
        residual_to_action(np.full((1, 2), 7.0), obs[:1], 1.0),
        residual_to_action(np.ones((1, 2)), obs[:1], 1.0),
    )
    # with the error integrals after the ten entries the time is the same entry
    wide = np.concatenate([obs, np.zeros((len(obs), 2), np.float32)], axis=1)
    np.testing.assert_array_equal(residual_to_action(np.zeros((len(obs), 2)), wide, 1.0), thesis)
    with pytest.raises(ValueError, match="finite"):
        residual_to_action([np.nan, 0.0], obs[0], 1.0)
    with pytest.raises(ValueError, match="octaves must be > 0"):
        residual_to_action([0.0, 0.0], obs[0], 0.0)


def test_the_wrapped_vec_env_with_zero_residuals_flies_thesis_7_2():
    """A VecEnv of gain-mode envs stepped with zero residuals gives the rewards of the same
    envs stepped by thesis-7.2 (its own controller, unwrapped)."""
    plain = DummyVecEnv([lambda: make_env(EnvConfig(plan="ramped"))])
    wrapped = ResidualGainsVecEnv(DummyVecEnv([lambda: make_env(EnvConfig(plan="ramped"))]), 1.5)
    thesis = make_controller("thesis-7.2")
    a, b = plain.reset(), wrapped.reset()
    for _ in range(150):
        ra = plain.step(thesis(a))
        rb = wrapped.step(np.zeros((1, 2), np.float32))
        np.testing.assert_array_equal(ra[1], rb[1])
        a, b = ra[0], rb[0]
        np.testing.assert_array_equal(a, b)
    with pytest.raises(RuntimeError, match="reset"):
        ResidualGainsVecEnv(DummyVecEnv([lambda: make_env(EnvConfig())]), 1.0).step(
            np.zeros((1, 2))
        )


def test_a_residual_agent_trains_records_its_octaves_and_flies_through_them(tmp_path):
    config = default_config("ppo", "gain", env={"gain_residual_octaves": 1.0}).with_timesteps(1)
    out = train(config.replace(eval={"freq": 10**6}), tmp_path / "run")
    saved = json.loads((out / "config.json").read_text())["config"]
    assert saved["env"]["gain_residual_octaves"] == 1.0
    model = load_model(out / "model.zip")
    policy = ModelPolicy(model)
    assert policy.gain_residual_octaves == 1.0
    obs = _thesis_flight_observations()[:20]
    for o in obs:
        raw, _ = model.predict(o, deterministic=True)
        np.testing.assert_array_equal(policy(o), residual_to_action(raw, o, 1.0))
    env = make_env(EnvConfig(plan="ramped"))
    trajectory, _, _ = run_episode(env, policy, seed=0)
    assert len(trajectory.time_s) == 151


def test_residual_octaves_are_checked():
    with pytest.raises(ValueError, match=r"gain_residual_octaves=1.0 needs action_mode='gain'"):
        EnvConfig(action_mode="flap", gain_residual_octaves=1.0)
    with pytest.raises(ValueError, match="gain_residual_octaves"):
        EnvConfig(gain_residual_octaves=5.0)
    with pytest.raises(ValueError, match="CMA-ES"):
        default_config("cma", "gain", env={"gain_residual_octaves": 1.0})


def test_ppo_sac_and_ars_default_to_residual_gains_in_gain_mode():
    """docs/learners.md, "Residual gains", "SAC on residual gains" and "TD3 and ARS on
    residual gains": PPO-gain's, SAC-gain's and ARS-gain's defaults correct thesis-7.2's gains
    at one octave; TD3 and recurrent PPO keep absolute gains (CMA-ES corrects them by its own
    base)."""
    octaves = {
        algo: default_config(algo, "gain").env.gain_residual_octaves
        for algo in ("ppo", "sac", "td3", "ars", "rppo", "cma")
    }
    assert octaves == {"ppo": 1.0, "sac": 1.0, "td3": 0.0, "ars": 1.0, "rppo": 0.0, "cma": 0.0}
    assert default_config("cma", "gain").hyperparams.base == "thesis-7.2"
    assert default_config("sac", "flap").env.gain_residual_octaves == 0.0


def test_the_train_command_takes_the_octaves(tmp_path, capsys):
    from experiments.cli import main

    out = tmp_path / "cli"
    argv = ["train", "--algo", "ppo", "--mode", "gain", "--timesteps", "1", "--gain-residual"]
    assert main([*argv, "1.5", "--out", str(out)]) == 0
    saved = json.loads((out / "config.json").read_text())["config"]
    assert saved["env"]["gain_residual_octaves"] == 1.5
    with pytest.raises(SystemExit) as exc:
        main(
            [
                "train",
                "--algo",
                "ppo",
                "--mode",
                "flap",
                "--gain-residual",
                "1",
                "--out",
                str(tmp_path / "x"),
            ]
        )
    assert exc.value.code == 2
    assert "needs action_mode='gain'" in capsys.readouterr().err
