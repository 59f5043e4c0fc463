"""Loss of control: the final info's lost_control and lost_control_time_s, the
terminate_on_loss option, the compiled and the Python step alike, the vector env."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from python_step import python_env

import rocket_env  # noqa: F401
from baselines import make_controller
from baselines.rollout import run_episode
from rocket_env.env import RocketAttitudeEnv
from rocket_env.metrics import THESIS_WINDOWS, LossBounds, lost_control_time
from rocket_env.vector import RocketAttitudeVectorEnv


class Held:
    """A flap held at ``action`` for the whole flight (flap mode)."""

    action_mode = "flap"

    def __init__(self, action: tuple[float, float]) -> None:
        self.action = np.array(action, dtype=np.float32)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.action


def _first_out(traj, roll_bound: float, pitch_bound: float) -> float | None:
    """The oracle: a plain loop over the trajectory's samples after ignition."""
    for k in range(1, len(traj.time_s)):
        if (
            abs(traj.roll_cmd_deg[k] - traj.roll_deg[k]) > roll_bound
            or abs(traj.pitch_cmd_deg[k] - traj.pitch_deg[k]) > pitch_bound
        ):
            return float(traj.time_s[k])
    return None


@pytest.mark.parametrize(
    ("action", "channel"), [((0.0, 1.0), "pitch"), ((1.0, 0.0), "roll"), ((0.0, -0.3), "pitch")]
)
def test_a_flap_held_over_loses_control_when_the_error_passes_its_bound(action, channel):
    env = gym.make("RocketAttitude-v0", flight_plan="stepped")
    traj, _, infos = run_episode(env, Held(action))
    last = infos[-1]
    expected = _first_out(traj, 360.0, 20.0)
    assert expected is not None and last["lost_control"] is True
    assert last["lost_control_time_s"] == pytest.approx(expected, abs=1e-12)
    assert lost_control_time(traj) == pytest.approx(expected, abs=1e-12)
    assert "lost_control" not in last["metrics"]  # beside the metrics, not in them
    k = round(expected / 0.1)
    err = abs(getattr(traj, f"{channel}_cmd_deg")[k] - getattr(traj, f"{channel}_deg")[k])
    assert err > (360.0 if channel == "roll" else 20.0)
    assert last["time_s"] == pytest.approx(15.0)  # the default flies on to apogee


@pytest.mark.parametrize("plan", ["stepped", "ramped"])
def test_the_thesis_schedule_keeps_control_on_the_thesis_plans(plan):
    env = gym.make("RocketAttitude-v0", flight_plan=plan, action_mode="gain")
    traj, _, infos = run_episode(env, make_controller("thesis-7.2"))
    assert infos[-1]["lost_control"] is False and infos[-1]["lost_control_time_s"] is None
    assert _first_out(traj, 360.0, 20.0) is None


def test_bounds_are_a_documented_parameter():
    env = gym.make(
        "RocketAttitude-v0",
        flight_plan="stepped",
        action_mode="gain",
        loss_bounds={"pitch_deg": 5.0},
    )
    traj, _, infos = run_episode(env, make_controller("thesis-7.2"))
    expected = _first_out(traj, 360.0, 5.0)  # Table 7.2 overshoots 5 deg in pitch here
    assert expected is not None
    assert infos[-1]["lost_control_time_s"] == pytest.approx(expected, abs=1e-12)
    assert lost_control_time(traj, LossBounds(pitch_deg=5.0)) == infos[-1]["lost_control_time_s"]
    with pytest.raises(ValueError, match=r"LossBounds\.pitch_deg=0\.0"):
        LossBounds(pitch_deg=0.0)
    with pytest.raises(ValueError, match=r"LossBounds\.roll_deg=inf"):
        LossBounds(roll_deg=math.inf)
    with pytest.raises(ValueError, match="terminate_on_loss"):
        RocketAttitudeEnv(terminate_on_loss=1)


@pytest.mark.parametrize("fast", [True, False], ids=["compiled", "python"])
def test_terminate_on_loss_ends_the_episode_there(fast):
    """The compiled step and its Python oracle (``tests/python_step.py``) end the flight at the same
    step, the first out of bounds, with the same final info."""
    env = RocketAttitudeEnv(flight_plan="stepped", terminate_on_loss=True)
    if not fast:
        python_env(env)
    ref = RocketAttitudeEnv(flight_plan="stepped")
    env.reset(seed=0)
    ref.reset(seed=0)
    a = np.array([0.0, 1.0], dtype=np.float32)
    for _ in range(ref.n_steps):
        _, r, terminated, truncated, info = env.step(a)
        ref.step(a)
        if terminated:
            break
    expected = _first_out(ref.trajectory(), 360.0, 20.0)
    assert terminated and not truncated
    assert info["time_s"] == pytest.approx(expected, abs=1e-12) and expected < 15.0
    assert info["lost_control"] and info["lost_control_time_s"] == info["time_s"]
    flown = {w.name for w in THESIS_WINDOWS if w.end_s <= expected + 1e-9}
    assert set(info["metrics"]) == flown  # the windows flown before the loss
    with pytest.raises(RuntimeError, match="episode ended"):
        env.step(a)
    env.reset(seed=0)  # a reset starts a new flight, not lost
    _, _, terminated, _, info = env.step(np.zeros(2, np.float32))
    assert not terminated and "lost_control" not in info


def test_compiled_and_python_steps_report_the_same_loss_on_random_plans():
    """LQR (keeps control) and a pitch flap held at half (loses it), on drawn plans."""
    lost = 0
    for seed in range(4):
        fast = RocketAttitudeEnv(flight_plan="random", terminate_on_loss=True)
        slow = python_env(RocketAttitudeEnv(flight_plan="random", terminate_on_loss=True))
        policy = make_controller("lqr") if seed % 2 else Held((0.0, 0.5))
        getattr(policy, "reset", lambda: None)()
        obs, _ = fast.reset(seed=seed)
        slow.reset(seed=seed)
        while True:
            action = policy(obs)
            a, b = fast.step(action), slow.step(action)
            assert a[1:4] == b[1:4]
            obs = a[0]
            if a[2]:
                break
        keys = ("lost_control", "lost_control_time_s", "time_s")
        assert [a[4][k] for k in keys] == [b[4][k] for k in keys]
        assert a[4]["lost_control"] == (seed % 2 == 0)
        lost += a[4]["lost_control"]
    assert lost == 2


@pytest.mark.parametrize(
    ("plan", "randomize"), [("stepped", False), ("random", False), ("random", True)]
)
def test_vector_env_reports_the_single_envs_loss(plan, randomize):
    """terminate_on_loss in the vector env: the same ends and final loss fields as single
    envs seeded s + i, episode after episode (NEXT_STEP autoreset); with randomize, rockets
    flown directly in both."""
    n = 4
    kw = {"flight_plan": plan, "terminate_on_loss": True, "randomize": randomize}
    venv = RocketAttitudeVectorEnv(n, **kw)
    singles = [RocketAttitudeEnv(**kw) for _ in range(n)]
    venv.reset(seed=30)
    for i, env in enumerate(singles):
        env.reset(seed=30 + i)
    rng = np.random.default_rng(1)
    done = [False] * n
    ended = 0
    for _ in range(250):
        actions = np.clip(rng.normal(0.0, 0.5, (n, 2)), -1, 1).astype(np.float32)
        _, reward, terminated, truncated, info = venv.step(actions)
        for i, env in enumerate(singles):
            if done[i]:
                env.reset()
                te = False
            else:
                _, r, te, _, one = env.step(actions[i])
                assert reward[i] == r
            assert terminated[i] == te
            done[i] = te
            if te:
                ended += 1
                assert info["_lost_control"][i] and info["_lost_control_time_s"][i]
                assert info["lost_control"][i] == one["lost_control"]
                t = info["lost_control_time_s"][i]
                assert (None if np.isnan(t) else t) == one["lost_control_time_s"]
            np.testing.assert_array_equal(venv.states[i], env._x)
    assert ended >= n


def test_a_randomized_rocket_flown_directly_loses_control_where_its_trajectory_does():
    """The loss check on the direct path (randomize: the rocket's periods integrated, no
    tables), single env: the first sample out of bounds of its own trajectory, found by a
    plain loop, ends the flight with terminate_on_loss."""
    env = RocketAttitudeEnv(flight_plan="stepped", randomize=True, terminate_on_loss=True)
    keep = RocketAttitudeEnv(flight_plan="stepped", randomize=True)
    for seed in range(2):
        env.reset(seed=seed)
        keep.reset(seed=seed)
        assert env._direct is not None and keep._direct is not None  # flown directly
        a = np.array([0.0, 1.0], dtype=np.float32)
        for _ in range(keep.n_steps):
            keep.step(a)
        expected = _first_out(keep.trajectory(), 360.0, 20.0)
        assert expected is not None and expected < 15.0
        while True:
            _, _, terminated, _, info = env.step(a)
            if terminated:
                break
        assert info["time_s"] == pytest.approx(expected, abs=1e-12)
        assert info["lost_control"] and info["lost_control_time_s"] == info["time_s"]
