"""Random flight plans (rocket_env.plans.random_plan, the env's flight_plan="random"): the
documented ranges, determinism across processes, the windows, the reset's info, bad configs."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import rocket_env  # noqa: F401
from rocket_env.env import RocketAttitudeEnv
from rocket_env.metrics import THESIS_WINDOWS, flight_metrics
from rocket_env.plans import (
    RAMPED,
    STEPPED,
    FlightPlan,
    RandomPlanConfig,
    get_plan,
    random_plan,
)
from rocket_env.vector import RocketAttitudeVectorEnv

T = 0.1  # the control period (s): the env samples the commands at k * T


def _on_grid(t: float) -> bool:
    return abs(t / T - round(t / T)) < 1e-9


def _check_plan(plan: FlightPlan, c: RandomPlanConfig) -> None:
    """Every documented property of a drawn plan, read off its commands at the control
    samples (as the env reads them), not off the generator's internals."""
    w = plan.windows
    assert c.min_maneuvers <= len(w) <= c.max_maneuvers
    if len(w) >= 2:
        assert {x.channel for x in w} == {"roll", "pitch"}
    for i, x in enumerate(w):
        assert c.earliest_start_s - 1e-9 <= x.start_s <= c.latest_start_s + 1e-9
        assert _on_grid(x.start_s) and _on_grid(x.end_s)
        assert x.end_s - x.start_s >= c.min_window_s - 1e-9
        assert x.end_s == (w[i + 1].start_s if i + 1 < len(w) else c.end_s)  # they tile
    counts: dict[str, int] = {}
    for x in w:  # names: channel_1, channel_2, ... in order per channel
        counts[x.channel] = counts.get(x.channel, 0) + 1
        assert x.name == f"{x.channel}_{counts[x.channel]}"
    t = np.arange(round(c.end_s / T) + 1) * T
    roll, pitch = plan.commands(t)
    assert np.abs(roll).max() <= c.roll_limit_deg + 1e-9
    assert np.abs(pitch).max() <= c.pitch_limit_deg + 1e-9
    assert roll[t < w[0].start_s - 1e-9].tolist() == pitch[t < w[0].start_s - 1e-9].tolist()
    assert not np.any(roll[t < w[0].start_s - 1e-9])  # nothing before the first maneuver
    for x in w:
        cmd, other = (roll, pitch) if x.channel == "roll" else (pitch, roll)
        inside = (t >= x.start_s - 1e-9) & (t < x.end_s - 1e-9)
        k0 = int(np.flatnonzero(inside)[0])
        before = cmd[k0 - 1] if k0 > 0 else 0.0
        target = cmd[inside][-1]
        size = abs(target - before)
        low, high = (
            (c.roll_min_deg, c.roll_max_deg)
            if x.channel == "roll"
            else (c.pitch_min_deg, c.pitch_max_deg)
        )
        assert low - 1e-9 <= size <= high + 1e-9
        # the other channel holds; this one moves monotonically to its target (a step or a
        # ramp of at most ramp_max_s) and holds it at least the window's last second
        seg = cmd[inside]
        assert np.all(other[inside] == other[k0])
        assert np.all(np.diff(seg) * np.sign(target - before) >= -1e-12)
        reached = t[inside][np.flatnonzero(seg == target)[0]]
        assert reached - x.start_s <= c.ramp_max_s + 1e-9
        assert reached <= x.end_s - 1.0 + 1e-9
        if reached > x.start_s + 1e-9:  # a ramp, at least ramp_min_s long
            assert reached - x.start_s >= c.ramp_min_s - 1e-9
        else:  # a step: the sample before the window still has the old command
            assert k0 == 0 or cmd[k0 - 1] == before
    assert plan.maneuver_sizes_deg == (90.0, 10.0)


CONFIGS = [
    RandomPlanConfig(),
    RandomPlanConfig(
        min_maneuvers=1,
        max_maneuvers=4,
        earliest_start_s=0.0,
        latest_start_s=10.0,
        min_window_s=3.0,
        roll_max_deg=180.0,
        ramp_probability=0.9,
    ),
]


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), which=st.sampled_from([0, 1]))
def test_every_drawn_plan_is_inside_the_documented_ranges(seed, which):
    c = CONFIGS[which]
    _check_plan(random_plan(np.random.default_rng(seed), c), c)


def test_plans_vary_over_seeds():
    plans = [random_plan(np.random.default_rng(s)) for s in range(200)]
    assert len({p for p in plans}) == 200
    counts = {len(p.windows) for p in plans}
    assert counts == {2, 3}
    kinds = {p.windows[0].channel for p in plans}
    assert kinds == {"roll", "pitch"}
    # both steps and ramps: some maneuver reaches its target after its window's start
    ramps = [len(p.times_s) for p in plans]
    assert min(ramps) < max(ramps)


def test_same_seed_same_plan_in_another_process():
    """The plan depends only on the generator's seed: a fresh interpreter draws the same."""
    code = (
        "import json, numpy as np; from rocket_env.plans import random_plan; "
        "rng = np.random.default_rng; "
        "print(json.dumps([random_plan(rng(s)).as_dict() for s in (0, 7, 2**31)]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    there = json.loads(out.stdout)
    here = [random_plan(np.random.default_rng(s)).as_dict() for s in (0, 7, 2**31)]
    assert there == here
    assert [FlightPlan(**d) for d in there] == [get_plan(d) for d in here]


def test_env_draws_the_plan_from_its_seed_and_puts_it_in_the_reset_info():
    env = gym.make("RocketAttitude-v0", flight_plan="random")
    _, info = env.reset(seed=11)
    plan = env.unwrapped.flight_plan
    # reset(seed) seeds np_random as numpy's default_rng(seed) does
    assert plan == random_plan(np.random.default_rng(11))
    assert env.unwrapped.plan is plan
    assert info["flight_plan"] == plan.as_dict()
    assert FlightPlan(**json.loads(json.dumps(info["flight_plan"]))) == plan
    _, again = env.reset()  # no seed: the next plan of the same generator
    assert again["flight_plan"] != info["flight_plan"]
    _, same = env.reset(seed=11)
    assert same["flight_plan"] == info["flight_plan"]
    # the commands the env flies are the plan's, at every control sample
    obs, info = env.reset(seed=3)
    plan = env.unwrapped.flight_plan
    roll, pitch = plan.commands(np.arange(env.unwrapped.n_steps + 1) * T)
    for k in range(env.unwrapped.n_steps):
        _, _, _, _, info = env.step(np.zeros(2, np.float32))
        assert info["roll_cmd_deg"] == pytest.approx(roll[k + 1], abs=1e-12)
        assert info["pitch_cmd_deg"] == pytest.approx(pitch[k + 1], abs=1e-12)


def test_a_random_plan_with_randomized_rockets_draws_both_from_the_seed():
    a = RocketAttitudeEnv(flight_plan="random", randomize=True)
    b = RocketAttitudeEnv(flight_plan="random", randomize=True)
    _, ia = a.reset(seed=4)
    _, ib = b.reset(seed=4)
    assert ia["flight_plan"] == ib["flight_plan"] and ia["params"] == ib["params"]
    # the rocket is drawn first: the same rocket as without a random plan
    c = RocketAttitudeEnv(randomize=True)
    _, ic = c.reset(seed=4)
    assert ic["params"] == ia["params"]
    for env in (a, c):
        for _ in range(env.n_steps):
            env.step(np.zeros(2))
    assert a.n_steps == c.n_steps


def test_a_random_plan_is_scored_on_its_own_windows():
    """The final info's metrics are the plan's windows, each scored on the window's channel
    with the window's final command as its target (rocket_env.metrics on the trajectory)."""
    from baselines import make_controller
    from baselines.rollout import run_episode

    env = gym.make("RocketAttitude-v0", flight_plan="random")
    traj, metrics, infos = run_episode(env, make_controller("lqr"), seed=5)
    plan = env.unwrapped.flight_plan
    assert list(metrics) == [w.name for w in plan.windows] == list(infos[-1]["metrics"])
    expected = flight_metrics(traj, plan.windows)
    assert metrics == expected
    for w in plan.windows:
        cmd = getattr(traj, f"{w.channel}_cmd_deg")
        inside = (traj.time_s >= w.start_s - 1e-9) & (traj.time_s < w.end_s - 1e-9)
        assert metrics[w.name].target_deg == cmd[inside][-1]


def test_thesis_plans_keep_the_thesis_windows():
    assert STEPPED.windows == RAMPED.windows == THESIS_WINDOWS
    assert [(w.name, w.channel, w.start_s, w.end_s) for w in THESIS_WINDOWS] == [
        ("roll", "roll", 0.0, 5.0),
        ("pitch_up", "pitch", 5.0, 10.0),
        ("pitch_return", "pitch", 10.0, 15.0),
    ]
    assert STEPPED.maneuver_sizes_deg == RAMPED.maneuver_sizes_deg == (90.0, 10.0)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"min_maneuvers": 0}, r"RandomPlanConfig\.min_maneuvers=0"),
        ({"max_maneuvers": 2.0}, r"RandomPlanConfig\.max_maneuvers=2\.0 must be an integer"),
        ({"min_maneuvers": 3, "max_maneuvers": 2}, r"min_maneuvers=3 is larger"),
        ({"earliest_start_s": -1.0}, r"RandomPlanConfig\.earliest_start_s=-1\.0"),
        ({"earliest_start_s": 0.55}, r"earliest_start_s=0\.55 must be a multiple"),
        ({"roll_max_deg": 400.0}, r"RandomPlanConfig\.roll_max_deg=400\.0"),
        ({"roll_min_deg": 150.0}, r"roll_min_deg=150\.0 is larger than roll_max_deg"),
        ({"pitch_max_deg": 12.0}, r"pitch_max_deg=12\.0 is larger than pitch_limit_deg"),
        ({"pitch_limit_deg": 30.0}, r"RandomPlanConfig\.pitch_limit_deg=30\.0"),
        ({"ramp_probability": 1.5}, r"RandomPlanConfig\.ramp_probability=1\.5"),
        ({"ramp_max_s": 3.5}, r"ramp_max_s=3\.5 must leave"),
        ({"max_maneuvers": 4}, r"max_maneuvers=4 windows"),
        ({"end_s": 10.0}, r"end_s=10\.0 leaves the last window"),
        ({"min_window_s": math.nan}, r"RandomPlanConfig\.min_window_s=nan"),
    ],
)
def test_bad_config_values_raise_value_errors_naming_the_field(changes, match):
    with pytest.raises(ValueError, match=match):
        RandomPlanConfig(**changes)


def test_bad_generator_arguments_raise_type_errors():
    with pytest.raises(TypeError, match="numpy.random.Generator"):
        random_plan(np.random.RandomState(0))  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="RandomPlanConfig"):
        random_plan(np.random.default_rng(0), {"max_maneuvers": 2})  # type: ignore[arg-type]


def test_env_takes_a_config_and_rejects_an_unknown_plan_name():
    c = RandomPlanConfig(min_maneuvers=1, max_maneuvers=1)
    env = RocketAttitudeEnv(flight_plan=c)
    env.reset(seed=0)
    assert len(env.flight_plan.windows) == 1
    with pytest.raises(ValueError, match="'random'"):
        RocketAttitudeEnv(flight_plan="randm")
    with pytest.raises(ValueError, match="window names must be distinct"):
        FlightPlan((0.0,), (0.0,), (0.0,), windows=(THESIS_WINDOWS[0], THESIS_WINDOWS[0]))
    with pytest.raises(ValueError, match=r"reward_sizes_deg\[1\]=0\.0"):
        FlightPlan((0.0,), (0.0,), (0.0,), reward_sizes_deg=(1.0, 0.0))


def test_a_randomized_rocket_flown_directly_flies_the_plan_drawn_with_it():
    """randomize with random plans: the rocket flown directly (its periods integrated, no
    tables) follows the plan drawn at that reset, the plan's own commands at every step, in
    the single env and in each env of the vector env."""
    env = RocketAttitudeEnv(flight_plan="random", randomize=True)
    names = set()
    for seed in range(3):
        _, info = env.reset(seed=seed)
        assert info["params"] and env._direct is not None  # flown directly
        plan = env.flight_plan
        assert info["flight_plan"] == plan.as_dict()
        names.add(json.dumps(plan.as_dict(), sort_keys=True))
        for k in range(1, env.n_steps + 1):
            one = env.step(np.zeros(2, np.float32))[4]
            roll, pitch = plan.commands(np.array([k * T]))
            assert one["roll_cmd_deg"] == pytest.approx(roll[0], abs=1e-9)
            assert one["pitch_cmd_deg"] == pytest.approx(pitch[0], abs=1e-9)
    assert len(names) > 1  # a new plan at each reset
    venv = RocketAttitudeVectorEnv(3, flight_plan="random", randomize=True)
    venv.reset(seed=7)
    assert venv._lanes is not None and venv._lanes.direct.all()
    for i in range(3):
        time, cmd = venv.flight_schedule(i)
        roll, pitch = venv.flight_plan(i).commands(time)
        np.testing.assert_allclose(np.degrees(cmd), np.stack([roll, pitch], axis=1), atol=1e-9)


def test_as_dict_is_the_dataclass_dict_in_plain_types():
    """``as_dict`` against ``dataclasses.asdict`` (the columns and windows as lists): the
    thesis plans, a custom plan with reward sizes, and drawn plans; ``FlightPlan(**d)`` and
    JSON give the plan back."""
    import dataclasses

    custom = FlightPlan([0, 2.5], [0, 45], [0.0, -5.0], "previous", "x", reward_sizes_deg=(9, 2))
    drawn = [random_plan(np.random.default_rng(s)) for s in range(5)]
    for plan in (STEPPED, RAMPED, custom, *drawn):
        expected = dataclasses.asdict(plan)
        for key in ("times_s", "roll_deg", "pitch_deg", "windows"):
            expected[key] = list(expected[key])
        if plan.reward_sizes_deg is not None:
            expected["reward_sizes_deg"] = list(plan.reward_sizes_deg)
        assert plan.as_dict() == expected
        assert list(plan.as_dict()) == list(expected)  # the fields' order
        assert (
            FlightPlan(**plan.as_dict()) == plan == FlightPlan(**json.loads(json.dumps(expected)))
        )


@pytest.mark.parametrize(
    ("columns", "match"),
    [
        (
            ((0.0, 1.0), (0.0, math.nan), (0.0, 0.0)),
            r"roll_deg holds a non-finite value: \[0.0, nan\]",
        ),
        (((0.0, math.inf), (0.0, 1.0), (0.0, 0.0)), r"times_s holds a non-finite value"),
        (([0, 1], [0, 1], [0, "x"]), r"could not convert"),
        (((), (), ()), r"times_s must be a non-empty 1-D sequence"),
        ((((0.0, 1.0),), (0.0,), (0.0,)), r"times_s must be a non-empty 1-D sequence"),
        (((0.0, 1.0, 1.0), (0.0,) * 3, (0.0,) * 3), r"times_s must be strictly increasing"),
        (((0.0, 1.0), (0.0, 1.0), (0.0,)), r"columns differ in length"),
    ],
)
def test_a_malformed_table_is_refused_whatever_its_types(columns, match):
    """Plain float tuples (the plans the env draws) and other sequences are checked alike."""
    with pytest.raises(ValueError, match=match):
        FlightPlan(*columns)


def test_a_negative_zero_command_is_held_as_zero():
    """Equal plans hold the same bits (their commands are computed once for both,
    ``flights.control_samples``): a -0.0 in a plan's table is held as +0.0, so whichever of two
    equal plans is flown first, the commands' signs are the same."""
    from rocket_env.flights import control_samples

    signed = FlightPlan((0.0, 5.0), (-0.0, 10.0), (0.0, -0.0), "linear", "signed")
    plain = FlightPlan((0.0, 5.0), (0.0, 10.0), (0.0, 0.0), "linear", "signed")
    assert signed == plain
    assert [math.copysign(1.0, v) for v in signed.roll_deg + signed.pitch_deg] == [1.0] * 4
    for plan in (signed, plain):
        _, cmd = control_samples(plan, 3)
        assert not np.signbit(cmd[0]).any()
