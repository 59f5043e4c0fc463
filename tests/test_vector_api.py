"""The native vector env against Gymnasium's own vectorizers of the same single envs.

``SyncVectorEnv`` (and ``AsyncVectorEnv``) of ``N`` single envs, built and seeded alike, are the
oracle: Gymnasium's batching of the single envs' infos (``VectorEnv._add_info``), its autoreset
and its ``render``. Compared with Gymnasium's ``data_equivalence(..., exact=True)``: structure,
masks, dtypes and values, filler values included. The one documented difference is
``metrics`` (the single env's last info holds it; the vector env keeps no trajectories), which
:func:`_without_metrics` drops from the oracle's infos, and nothing else.
"""

from __future__ import annotations

import sys
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AsyncVectorEnv, AutoresetMode, SyncVectorEnv

import rocket_env  # noqa: F401
from rocket_env import evaluation_flights
from rocket_env.randomization import RandomizationConfig

N = 3
STEPS = 330  # past every env's second episode end (flights run 140 to 160 steps)

FLIGHTS = {
    "flap": {},
    "gain-integral": {"action_mode": "gain", "error_integral": True},
    "flap-randomized": {"randomize": True},
    "gain-randomized-stepped-integral": {
        "action_mode": "gain",
        "randomize": True,
        "flight_plan": "stepped",
        "error_integral": True,
    },
    # seeds 20, 21, 22 fly 151, 150 and 144 steps first: truncated, both, terminated
    "flap-randomized-time-limit": {"randomize": True, "max_episode_steps": 150},
    "per-env-rockets": {"params": evaluation_flights(N)},
    "gain-continuous-lead-randomized": {
        "action_mode": "gain",
        "lead_realization": "continuous",
        "randomize": True,
    },
    "randomized-random-plans": {"randomize": True, "flight_plan": "random"},
    # each env draws its own turbulence and gyro noise (seeds 20, 21, 22)
    "turbulence-noise-delay": {
        "disturbances": {"turbulence_deg": 1.0, "gyro_noise_dps": 0.5, "delay_steps": 1}
    },
    "gain-integral-gust-bias-mixing-stuck": {
        "action_mode": "gain",
        "error_integral": True,
        "disturbances": {
            "gust_deg": 2.0,
            "roll_misalignment_deg": 0.5,
            "gyro_bias_pitch_dps": 1.0,
            "delay_steps": 2,
            "fin_mixing": True,
        },
        "fault": "stuck-roll-flap",
    },
    "weak-flap-terminate-on-loss": {"fault": "weak-pitch-flap", "terminate_on_loss": True},
    "gain-slow-servo-rate-limit-deadband-random-plans": {
        "action_mode": "gain",
        "fault": "slow-pitch-servo",
        "disturbances": {
            "servo_rate_limit_dps": 60.0,
            "servo_deadband_deg": 0.2,
            "turbulence_deg": 0.5,
        },
        "flight_plan": "random",
    },
    # randomized rockets with disturbances and any fault: flown directly, each env with its
    # own wind (a weak flap by its faulted rocket, a slow servo by its speeds, from the
    # onset), as its single env; with a servo rate limit, and one rocket per env, each env's
    # rocket tabulated (with the wind's columns and its fault's table)
    "randomized-turbulence-noise-delay": {
        "randomize": True,
        "disturbances": {"turbulence_deg": 1.0, "gyro_noise_dps": 0.5, "delay_steps": 1},
    },
    "randomized-slow-roll-servo-noise-mixing": {
        "randomize": True,
        "disturbances": {"gyro_noise_dps": 0.5, "fin_mixing": True},
        "fault": {"kind": "slow", "channel": "roll", "onset_s": 3.0, "factor": 0.5},
    },
    "gain-randomized-gust-deadband-stuck-random-plans": {
        "action_mode": "gain",
        "randomize": True,
        "disturbances": {"gust_deg": 3.0, "gust_start_s": 2.0, "servo_deadband_deg": 0.2},
        "fault": "stuck-roll-flap",
        "flight_plan": "random",
    },
    "gain-randomized-gust-weak-flap-random-plans": {
        "action_mode": "gain",
        "randomize": True,
        "disturbances": {"gust_deg": 2.0, "gust_start_s": 4.0, "roll_misalignment_deg": 0.3},
        "fault": "weak-pitch-flap",
        "flight_plan": "random",
    },
    "per-env-rockets-turbulence-mixing-stuck": {
        "params": evaluation_flights(N),
        "disturbances": {"turbulence_deg": 1.0, "fin_mixing": True},
        "fault": "stuck-roll-flap",
    },
    # envs that fly the same rocket share its tables (the first two step together)
    "per-env-rockets-shared-weak-flap-noise": {
        "params": [evaluation_flights(2)[r] for r in (1, 1, 0)],
        "disturbances": {"gyro_noise_dps": 0.5},
        "fault": "weak-pitch-flap",
    },
    "gain-per-env-rockets-shared": {
        "action_mode": "gain",
        "params": [evaluation_flights(2)[r] for r in (0, 0, 1)],
    },
    "per-env-rockets-slow-roll-servo-noise": {
        "params": evaluation_flights(N),
        "disturbances": {"gyro_noise_dps": 0.5, "servo_deadband_deg": 0.2},
        "fault": {"kind": "slow", "channel": "roll", "onset_s": 5.0, "factor": 0.5},
    },
}


def _actions(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random actions, a third of them bang-bang (the flaps run onto their stops)."""
    a = rng.uniform(-1.0, 1.0, (n, 2))
    bang = rng.random((n, 1)) < 0.3
    return np.where(bang, np.sign(a), a).astype(np.float32)


def _native(n: int, kwargs: dict[str, Any], **options: Any) -> gym.vector.VectorEnv:
    return gym.make_vec(
        "RocketAttitude-v0",
        num_envs=n,
        vectorization_mode="vector_entry_point",
        **kwargs,
        **options,
    )


def _single_makers(n: int, kwargs: dict[str, Any], **options: Any) -> list[Any]:
    """Makers of the ``n`` single envs the native vector env flies (``gym.make``, so with the
    registration's wrappers, ``TimeLimit`` at ``max_episode_steps`` among them)."""
    per_env = kwargs.get("params")
    kw = {k: v for k, v in kwargs.items() if k != "params"}

    def maker(i: int) -> Any:
        params = {} if per_env is None else {"params": per_env[i]}
        return lambda: gym.make("RocketAttitude-v0", **kw, **params, **options)

    return [maker(i) for i in range(n)]


def _without_metrics(info: dict[str, Any]) -> tuple[dict[str, Any], int]:
    """``info`` without ``metrics`` and ``_metrics`` (top level and in ``final_info``), and how
    many envs had them."""
    out = {k: v for k, v in info.items() if k not in ("metrics", "_metrics")}
    had = int(np.sum(info.get("_metrics", 0)))
    if "final_info" in out:
        out["final_info"], more = _without_metrics(out["final_info"])
        had += more
    return out, had


def _mixed(info: dict[str, Any]) -> bool:
    """Whether some mask of ``info`` (nested ones too) is True for some envs only."""
    for key, value in info.items():
        if isinstance(value, dict) and _mixed(value):
            return True
        if key.startswith("_") and 0 < np.sum(value) < len(value):
            return True
    return False


def _same(got: Any, want: Any) -> bool:
    """``data_equivalence(..., exact=True)``, or failing it (a NaN is not equal to itself),
    the same structure with float arrays equal bit for bit: the NaN that ``_add_info`` fills
    in for a ``lost_control_time_s`` of None beside a float one."""
    if data_equivalence(got, want, exact=True):
        return True
    if isinstance(got, dict) and isinstance(want, dict):
        return got.keys() == want.keys() and all(_same(got[k], want[k]) for k in got)
    if isinstance(got, np.ndarray) and isinstance(want, np.ndarray) and got.dtype.kind == "f":
        return (
            got.dtype == want.dtype and got.shape == want.shape and got.tobytes() == want.tobytes()
        )
    return False


def _assert_same_run(venv: Any, oracle: Any, steps: int) -> dict[str, int]:
    """Reset both with seed 20 and step them with the same actions; every return must be
    ``data_equivalence``-equal, bit for bit. Counts the steps with a mixed mask, the envs whose
    ``metrics`` the oracle had and the truncated episodes."""
    obs, info = venv.reset(seed=20)
    want_obs, want_info = oracle.reset(seed=20)
    assert data_equivalence(obs, want_obs, exact=True)
    want_info, metrics = _without_metrics(want_info)
    assert data_equivalence(info, want_info, exact=True), (info, want_info)
    rng = np.random.default_rng(5)
    mixed = truncations = 0
    for step in range(steps):
        if step % 4 == 0:  # held for 0.4 s: long enough for the servo to overshoot
            actions = _actions(rng, venv.num_envs)
        got = venv.step(actions)
        want = oracle.step(actions)
        names = ("obs", "reward", "terminated", "truncated")
        for name, a, b in zip(names, got[:4], want[:4], strict=True):
            assert data_equivalence(a, b, exact=True), (step, name, a, b)
        want_info, had = _without_metrics(want[4])
        metrics += had
        assert _same(got[4], want_info), (step, got[4], want_info)
        mixed += _mixed(got[4])
        truncations += int(np.sum(got[3]))
    return {"mixed": mixed, "metrics": metrics, "truncated": truncations}


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize("kwargs", list(FLIGHTS.values()), ids=list(FLIGHTS))
def test_returns_equal_sync_vector_envs(kwargs, mode):
    """Whole episodes with autoresets: observations, rewards, stops and infos (the reset's
    ``params`` and ``velocity_scale``, ``final_obs`` and ``final_info``, every mask) are
    SyncVectorEnv's of the same single envs with the same seeds."""
    venv = _native(N, kwargs, autoreset_mode=mode)
    sync = SyncVectorEnv(_single_makers(N, kwargs), autoreset_mode=mode)
    assert venv.metadata == sync.metadata
    seen = _assert_same_run(venv, sync, STEPS)
    if "max_episode_steps" in kwargs:  # some episodes truncated (no metrics), some not
        assert seen["truncated"] >= 2 and seen["metrics"] >= 1
    else:  # the one difference was there to drop, at least once an env
        assert seen["metrics"] >= N and seen["truncated"] == 0
    if kwargs.get("randomize") or "params" in kwargs or kwargs.get("terminate_on_loss"):
        # flights of different lengths
        # so masks that hold for some envs only were compared: the terminating envs'
        # lost_control entries, and the reset's draws (randomize) or final_info (SAME_STEP)
        assert seen["mixed"] >= 2


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize(
    "kwargs",
    [
        {"randomize": True, "fault": "slow-pitch-servo", "flight_plan": "random"},
        {"randomize": True, "fault": "weak-pitch-flap", "action_mode": "gain"},
        # every draw the nominal rocket: the envs fly its table, the rate limit too
        {"randomize": RandomizationConfig.disabled(), "flight_plan": "random"},
        {"params": evaluation_flights(2), "disturbances": {"gust_deg": 2.0}},
        {"params": evaluation_flights(1) * 2, "fault": "slow-pitch-servo"},
    ],
    ids=[
        "randomized-slow-servo-random-plans",
        "gain-randomized-weak-flap",
        "randomized-nominal-draws-random-plans",
        "per-env-rockets-gust",
        "shared-rocket-slow",
    ],
)
def test_rate_limited_servo_of_own_rockets_equals_sync_vector_envs(kwargs, mode):
    """The rate-limited servo's periods of each env's own rocket (and its fault's), flown
    from the pieces the compiled step makes from it (a randomized rocket's the periods that
    meet no limit directly): a first episode and an autoreset into the
    second, bit for bit SyncVectorEnv's (two envs: each rate-limited period solves both servos
    exactly, which costs more than a plain one)."""
    rate = {"servo_rate_limit_dps": 60.0, "turbulence_deg": 0.5}
    kwargs = {**kwargs, "disturbances": {**kwargs.get("disturbances", {}), **rate}}
    venv = _native(2, kwargs, autoreset_mode=mode)
    sync = SyncVectorEnv(_single_makers(2, kwargs), autoreset_mode=mode)
    seen = _assert_same_run(venv, sync, 165)
    assert seen["metrics"] >= 2


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_returns_equal_async_vector_envs(mode):
    """The same against AsyncVectorEnv (worker processes; its infos pass through pipes)."""
    kwargs = {"randomize": True, "error_integral": True}
    venv = _native(2, kwargs, autoreset_mode=mode)
    oracle = AsyncVectorEnv(_single_makers(2, kwargs), autoreset_mode=mode)
    try:
        seen = _assert_same_run(venv, oracle, 170)
    finally:
        oracle.close()
    assert seen["mixed"] >= 2


@pytest.mark.parametrize(
    "mode",
    [AutoresetMode.NEXT_STEP, pytest.param(AutoresetMode.SAME_STEP, marks=pytest.mark.slow)],
)
def test_render_gives_the_single_envs_frames(mode):
    """render() is SyncVectorEnv's: a tuple of each env's frame, equal pixel for pixel. At
    step 155 env 1's flight (seed 1: 155 steps, longer than the thesis rocket's 150) has just
    ended and env 0 (seed 0: 148 steps) flies its second episode."""
    kwargs = {"randomize": True}
    venv = _native(2, kwargs, autoreset_mode=mode, render_mode="rgb_array")
    sync = SyncVectorEnv(_single_makers(2, kwargs, render_mode="rgb_array"), autoreset_mode=mode)
    assert venv.render_mode == sync.render_mode == "rgb_array"
    assert venv.metadata == sync.metadata
    venv.reset(seed=0)
    sync.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(155):
        actions = _actions(rng, 2)
        venv.step(actions)
        _, _, terminated, _, _ = sync.step(actions)
    assert terminated[1]  # env 1's long flight ends here: its whole flight is drawn
    frames = venv.render()
    assert type(frames) is tuple and len(frames) == 2
    assert data_equivalence(frames, sync.render(), exact=True)


def test_render_without_a_render_mode_warns_and_gives_nones():
    venv = _native(2, {})
    venv.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert venv.render() == (None, None)  # as SyncVectorEnv's envs each give None
    with pytest.raises(ValueError, match="render_mode='human'"):
        _native(2, {}, render_mode="human")


def test_rendering_vector_env_imports_the_renderer_only_in_render(monkeypatch):
    """A render mode costs nothing until render(): the renderer (rocket_env.render, and with
    it matplotlib's drawing) is imported there, not when the env is made, reset or stepped."""
    monkeypatch.setitem(sys.modules, "rocket_env.render", None)  # importing it now raises
    venv = _native(2, {"randomize": True}, render_mode="rgb_array")
    venv.reset(seed=0)
    for _ in range(3):
        venv.step(np.zeros((2, 2), np.float32))
    with pytest.raises(ImportError, match="rocket_env.render"):
        venv.render()


def test_batched_infos_are_gymnasiums_add_info_env_by_env():
    """The vector env batches its envs' reset entries key by key at once: against Gymnasium's
    ``VectorEnv._add_info`` applied env after env (the oracle) on infos with floats, ints,
    bools, NumPy scalars and arrays, objects, nested dicts, keys some envs lack and a key
    whose values change type, in structure, dtypes, values and masks."""
    from gymnasium.utils.env_checker import data_equivalence

    from rocket_env.vector import _batch_infos

    rng = np.random.default_rng(0)
    n = 7
    infos = []
    for i in sorted(rng.choice(n, 5, replace=False).tolist()):
        info: dict[str, Any] = {
            "velocity_scale": float(rng.normal()),
            "count": int(i),
            "height": float(rng.normal()),  # batched beside velocity_scale (same envs)
        }
        if i % 2:
            info["params"] = {"thrust_lbf": float(rng.normal()), "flag": bool(i % 3)}
        else:
            info["params"] = {"mass_lb": np.float32(rng.normal())}
        info["plan"] = {"name": f"p{i}", "times_s": [0.0, float(i)], "w": rng.normal(size=3)}
        info["mixed"] = 1 if i < 3 else 2.5  # int first: later floats truncated, as there
        infos.append((i, info))
    oracle: dict[str, Any] = {}
    sync = SyncVectorEnv([lambda: gym.make("CartPole-v1")] * n)
    for i, info in infos:
        oracle = sync._add_info(oracle, info, i)
    batched = _batch_infos(infos, n)
    assert data_equivalence(batched, oracle, exact=True)
    assert list(batched) == list(oracle)
    assert batched["mixed"].dtype == oracle["mixed"].dtype == np.int64
    for a, b in (("velocity_scale", "height"), ("_velocity_scale", "_height")):
        assert not np.shares_memory(batched[a], batched[b])  # a write to one leaves the other
    sync.close()
