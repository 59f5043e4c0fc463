"""Randomised flights: ranges, seeding, the evaluation set, the env's API."""

from __future__ import annotations

import dataclasses
import hashlib
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from fresh import fresh_python
from gymnasium.utils import seeding
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import rocket_env  # noqa: F401  (registers the env)
from rocket_env import FlightProfile, RandomizationConfig, RocketParams, evaluation_flights
from rocket_env.randomization import FlightSampler, range_names

NOMINAL = RocketParams()
# The fields each range draws (the module docstring's table), read independently of the code.
RANGE_FIELDS = {
    "velocity": ("thrust_lbf",),
    "burn_time": ("burn_time_s",),
    "mass": ("total_mass_slug",),
    "roll_inertia": ("ixx_initial_slug_ft2", "ixx_final_slug_ft2"),
    "pitch_inertia": ("iyy_initial_slug_ft2", "iyy_final_slug_ft2"),
    "drag_coefficient": ("drag_coefficient",),
    "cl_p": ("cl_p",),
    "cl_delta": ("cl_delta",),
    "cm_q": ("cm_q",),
    "cm_alpha": ("cm_alpha",),
    "cm_alphadot": ("cm_alphadot",),
    "cm_delta": ("cm_delta",),
    "cz_alpha": ("cz_alpha",),
    "cz_delta": ("cz_delta",),
    "jet_damping": ("jet_damping_scale",),
}
PARAM_RANGES = {
    f.name: f.metadata["range"] for f in dataclasses.fields(RocketParams) if "range" in f.metadata
}


def _v3(params: RocketParams) -> float:
    """Velocity at 3 s (ft/s), from the profile integration (the Table 3.1 integrator)."""
    return float(FlightProfile.from_params(params).velocity(3.0))


def _flight(env: gym.Env, seed: int, steps: int = 200) -> tuple[np.ndarray, np.ndarray, dict]:
    """Observations and rewards of a seeded random-action flight, and the reset's info."""
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out, rewards = [obs], []
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        out.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            break
    return np.array(out), np.array(rewards), info


def test_the_table_of_ranges_is_the_config():
    assert set(RANGE_FIELDS) == set(range_names())
    assert RandomizationConfig().velocity == 0.10  # §5.1's ±10 %


def test_different_seeds_draw_different_rockets():
    env = gym.make("RocketAttitude-v0", randomize=True)
    drawn = [env.reset(seed=s)[1]["params"] for s in range(5)]
    for i in range(5):
        for j in range(i):
            assert drawn[i] != drawn[j]
    # every range is active by default: each field of the table is drawn
    assert set(drawn[0]) == {f for fields in RANGE_FIELDS.values() for f in fields}


def test_reset_info_and_the_flown_rocket_agree():
    env = gym.make("RocketAttitude-v0", randomize=True)
    _, info = env.reset(seed=4)
    base = env.unwrapped
    assert base.nominal_params == NOMINAL
    for name, value in info["params"].items():
        assert getattr(base.params, name) == value != getattr(NOMINAL, name)
    assert base.params == NOMINAL.replace(**info["params"])
    # the flight was tabulated for the drawn rocket: its profile, to the bit
    profile = FlightProfile.from_params(base.params)
    np.testing.assert_array_equal(base.profile.velocity_fps, profile.velocity_fps)
    np.testing.assert_array_equal(base.profile.altitude_ft, profile.altitude_ft)
    assert base.profile.apogee_time_s == profile.apogee_time_s
    assert base.profile.rail_exit_time_s == profile.rail_exit_time_s
    # the env draws with its np_random, through the shared sampler
    expected = FlightSampler().sample(seeding.np_random(4)[0])
    assert expected.params == base.params and expected.velocity_scale == info["velocity_scale"]


def test_same_seed_same_flight_bit_for_bit():
    a = gym.make("RocketAttitude-v0", randomize=True, action_mode="gain")
    b = gym.make("RocketAttitude-v0", randomize=True, action_mode="gain")
    obs_a, rew_a, info_a = _flight(a, 11)
    obs_b, rew_b, info_b = _flight(b, 11)
    assert info_a["params"] == info_b["params"]
    assert np.array_equal(obs_a, obs_b) and np.array_equal(rew_a, rew_b)
    # unseeded resets continue the seeded stream identically
    assert a.reset()[1]["params"] == b.reset()[1]["params"]
    # and a drawn rocket, flown as params= without randomising, is the same flight: to
    # rounding, its periods by their composed maps where the randomized flight integrates
    # them directly (the same RK4 pieces, multiplied out in another order)
    c = gym.make(
        "RocketAttitude-v0", params=NOMINAL.replace(**info_a["params"]), action_mode="gain"
    )
    obs_c, rew_c, info_c = _flight(c, 11)
    assert "params" not in info_c
    np.testing.assert_allclose(obs_c, obs_a, rtol=1e-6, atol=1e-6)  # float32 observations
    np.testing.assert_allclose(rew_c, rew_a, rtol=1e-10, atol=1e-12)


_FRESH = """
import hashlib, numpy as np, gymnasium as gym, rocket_env
env = gym.make("RocketAttitude-v0", randomize=True)
obs, info = env.reset(seed=11)
rng = np.random.default_rng(11)
h = hashlib.sha256(obs.tobytes())
for _ in range(200):
    obs, r, term, trunc, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
    h.update(obs.tobytes()); h.update(np.float64(r).tobytes())
    if term or trunc:
        break
print(h.hexdigest())
print(repr(sorted(info["params"].items())))
print(repr(rocket_env.evaluation_flights(4, seed=3)))
"""


def test_fresh_process_same_flight_and_same_evaluation_set():
    env = gym.make("RocketAttitude-v0", randomize=True)
    obs, info = env.reset(seed=11)
    rng = np.random.default_rng(11)
    h = hashlib.sha256(obs.tobytes())
    for _ in range(200):
        obs, r, term, trunc, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        h.update(obs.tobytes())
        h.update(np.float64(r).tobytes())
        if term or trunc:
            break
    out = fresh_python(_FRESH)
    assert out[0] == h.hexdigest()
    assert out[1] == repr(sorted(info["params"].items()))
    assert out[2] == repr(evaluation_flights(4, seed=3))


def test_evaluation_set_is_fixed_prefix_stable_and_its_own_stream():
    flights = evaluation_flights(6, seed=0)
    assert flights == evaluation_flights(6, seed=0)
    assert flights[:3] == evaluation_flights(3, seed=0)
    assert len(set(flights)) == 6 and NOMINAL not in flights
    assert set(flights).isdisjoint(evaluation_flights(6, seed=1))
    assert evaluation_flights(0) == []
    # training with reset(seed=0), the usual choice, does not replay the evaluation set
    env = gym.make("RocketAttitude-v0", randomize=True)
    trained_on = set()
    for i in range(6):
        env.reset(seed=0 if i == 0 else None)
        trained_on.add(env.unwrapped.params)
    assert len(trained_on) == 6 and trained_on.isdisjoint(flights)
    # a config reaches the set, and the set flies through params=
    only_cl_p = evaluation_flights(2, config=RandomizationConfig.disabled().replace(cl_p=0.2))
    for p in only_cl_p:
        assert p != NOMINAL and p.replace(cl_p=NOMINAL.cl_p) == NOMINAL
    env = gym.make("RocketAttitude-v0", params=flights[0])
    assert env.unwrapped.params == flights[0]


@pytest.mark.parametrize("bad", [-1, 1.5, True, "3"])
def test_evaluation_flights_rejects_bad_counts_and_seeds(bad):
    with pytest.raises(
        ValueError, match=r"n=.* (must be an integer in|is outside the allowed range) "
    ):
        evaluation_flights(bad)
    with pytest.raises(ValueError, match="seed"):
        evaluation_flights(2, seed=bad)


VELOCITY_WIDTHS = (0.0, 0.05, 0.1, 0.3)


@st.composite
def configs(draw: st.DrawFn) -> RandomizationConfig:
    widths = {}
    for f in dataclasses.fields(RandomizationConfig):
        high = f.metadata["range"][1]
        widths[f.name] = draw(st.floats(0.0, high))
    widths["velocity"] = draw(st.sampled_from(VELOCITY_WIDTHS))  # each costs a calibration
    return RandomizationConfig(**widths)


@settings(
    max_examples=100, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow]
)
@given(seed=st.integers(0, 2**32 - 1), config=configs())
def test_drawn_rockets_stay_in_the_configured_and_the_allowed_ranges(seed, config):
    sampler = FlightSampler(config)
    drawn = sampler.sample(seeding.np_random(seed)[0])
    p = drawn.params
    for rng_name, fields in RANGE_FIELDS.items():
        w = getattr(config, rng_name)
        for name in fields:
            value, nominal = getattr(p, name), getattr(NOMINAL, name)
            low, high = PARAM_RANGES[name]
            assert low <= value <= high, (name, value)
            if rng_name == "velocity":
                continue
            if rng_name == "mass":  # the dry mass is drawn, the propellant is held
                value, nominal = value - p.fuel_mass_slug, nominal - NOMINAL.fuel_mass_slug
            assert abs(value / nominal - 1.0) <= w * (1 + 1e-12) + 1e-15, (name, value, w)
            assert math.copysign(1.0, value) == math.copysign(1.0, nominal) or value == 0.0
    w = config.velocity
    assert abs(drawn.velocity_scale - 1.0) <= w
    # the thrust lies between those for velocity 1 - w and 1 + w (checked by integration)
    if w:
        assert _v3(NOMINAL.replace(thrust_lbf=p.thrust_lbf)) / _v3(NOMINAL) == pytest.approx(
            drawn.velocity_scale, rel=1e-3
        )
    assert p.fuel_mass_slug == NOMINAL.fuel_mass_slug < p.total_mass_slug
    assert p.thrust_lbf > p.total_mass_slug * p.gravity_ft_s2  # it lifts off
    assert drawn.changes == {
        f.name: getattr(p, f.name)
        for f in dataclasses.fields(p)
        if getattr(p, f.name) != getattr(NOMINAL, f.name)
    }


@settings(max_examples=12, deadline=None, database=None)
@given(seed=st.integers(0, 2**32 - 1), mode=st.sampled_from(["flap", "gain"]))
def test_random_action_flights_stay_finite_and_reach_apogee(seed, mode):
    env = gym.make("RocketAttitude-v0", randomize=True, action_mode=mode)
    obs, rewards, info = _flight(env, seed, steps=300)
    assert np.isfinite(obs).all() and np.isfinite(rewards).all()
    assert all(math.isfinite(v) for v in info["params"].values())
    assert math.isfinite(info["velocity_scale"])
    base = env.unwrapped
    assert base._k == base.n_steps  # ended terminated at apogee, not truncated
    assert base.profile.apogee_time_s == pytest.approx(15.07, abs=1.5)
    for _, value in base._info().items():
        assert math.isfinite(value)


def test_draws_past_the_params_ranges_are_clipped_not_raised():
    edge = RocketParams(jet_damping_scale=90.0, cl_p=-9.0, cm_alpha=99.0)  # near their bounds
    config = RandomizationConfig(jet_damping=0.9, cl_p=1.0, cm_alpha=1.0)
    sampler = FlightSampler(config, edge)
    drawn = [sampler.sample(seeding.np_random(seed)[0]).params for seed in range(40)]
    for name in ("jet_damping_scale", "cl_p", "cm_alpha"):
        values = np.array([getattr(p, name) for p in drawn])
        low, high = PARAM_RANGES[name]
        assert values.min() >= low and values.max() <= high
        assert np.isin([low, high], values).any()  # some draws were clipped onto a bound


@pytest.mark.parametrize("off", sorted(RANGE_FIELDS))
def test_a_disabled_range_keeps_its_fields_nominal_and_the_others_draws(off):
    full = FlightSampler()
    part = FlightSampler(RandomizationConfig().replace(**{off: 0.0}))
    for seed in range(5):
        a = full.sample(seeding.np_random(seed)[0]).params
        b = part.sample(seeding.np_random(seed)[0]).params
        for name in RANGE_FIELDS[off]:
            assert getattr(b, name) == getattr(NOMINAL, name)
            assert getattr(a, name) != getattr(NOMINAL, name)
        others = {f for k, fields in RANGE_FIELDS.items() if k != off for f in fields}
        for name in others:
            assert getattr(b, name) == getattr(a, name)


def test_velocity_spread_at_3s_spans_about_ten_percent():
    nominal = _v3(NOMINAL)
    assert nominal == pytest.approx(535.4, abs=0.05)  # Table 3.1
    ratios = np.array([_v3(p) / nominal for p in evaluation_flights(200, seed=0)])
    # the velocity range alone gives ±10 %; mass, burn time and drag add a little
    assert ratios.min() < 0.92 and ratios.max() > 1.08
    assert ratios.min() > 0.85 and ratios.max() < 1.15
    assert np.mean(np.abs(ratios - 1.0) <= 0.10) > 0.9
    # the velocity range alone: §5.1's 481.9 and 588.9 ft/s at the ends, s in between
    only = RandomizationConfig.disabled().replace(velocity=0.1)
    sampler = FlightSampler(only)
    rng = seeding.np_random(0)[0]
    for _ in range(15):
        drawn = sampler.sample(rng)
        assert _v3(drawn.params) / nominal == pytest.approx(drawn.velocity_scale, rel=5e-4)
    for s, v in ((0.9, 481.9), (1.1, 588.9)):  # the thesis scaled its rounded 535.4
        thrust = sampler.thrust_for_velocity(s)
        assert _v3(NOMINAL.replace(thrust_lbf=thrust)) == pytest.approx(v, abs=0.1)


def _nominal_flight(**kwargs):
    env = gym.make("RocketAttitude-v0", **kwargs)
    obs, rewards, info = _flight(env, 5)
    return obs, rewards, info, env.unwrapped


def test_randomize_false_and_disabled_ranges_fly_the_nominal_rocket_exactly():
    obs0, rew0, info0, env0 = _nominal_flight()
    assert env0.params == NOMINAL and "params" not in info0
    assert env0._alt[-1] == pytest.approx(3654.8, abs=0.1)  # Table 3.1 at 15 s
    for randomize in (False, None, RandomizationConfig.disabled(), {f: 0 for f in RANGE_FIELDS}):
        obs, rew, info, env = _nominal_flight(randomize=randomize)
        assert env.params == NOMINAL
        assert np.array_equal(obs, obs0) and np.array_equal(rew, rew0)
        if randomize:
            assert info["params"] == {} and info["velocity_scale"] == 1.0


@pytest.mark.parametrize(
    ("randomize", "error", "match"),
    [
        (
            {"velocity": -0.1},
            ValueError,
            r"velocity=-0.1 is outside the allowed range \[0.0, 0.5\]",
        ),
        ({"cm_alpha": 1.2}, ValueError, r"cm_alpha=1.2 is outside the allowed range \[0.0, 1.0\]"),
        ({"mass": float("nan")}, ValueError, "mass=nan"),
        ({"cl_p": "0.1"}, ValueError, "cl_p='0.1' must be a number"),
        ({"thrust": 0.1}, TypeError, "thrust"),
        ("yes", ValueError, "randomize='yes' must be a bool"),
        (0.1, ValueError, "randomize=0.1"),
    ],
)
def test_bad_configs_raise_naming_the_field(randomize, error, match):
    with pytest.raises(error, match=match):
        gym.make("RocketAttitude-v0", randomize=randomize)
    if isinstance(randomize, dict) and error is ValueError:
        with pytest.raises(ValueError, match=match):
            RandomizationConfig(**randomize)


def test_a_config_that_may_not_lift_off_is_refused_when_made():
    heavy = {"total_mass_slug": 6.0}  # 193 lbf against 247 lbf of thrust
    config = RandomizationConfig.disabled().replace(velocity=0.1, mass=0.2)
    env = gym.make("RocketAttitude-v0", **heavy, randomize=config)
    for seed in range(3):  # it flies: thrust 241.8 lbf at s = 0.9, weight up to 231 lbf
        env.reset(seed=seed)
        assert env.unwrapped.params.thrust_lbf > env.unwrapped.params.total_mass_slug * 32.2
    with pytest.raises(ValueError, match=r"velocity=0.1, mass=0.3\) can draw a rocket that does"):
        gym.make("RocketAttitude-v0", **heavy, randomize=config.replace(mass=0.3))


@pytest.mark.parametrize("mode", ["flap", "gain"])
def test_gymnasium_and_sb3_checkers_pass_with_randomized_flights(mode):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check(gym.make("RocketAttitude-v0", action_mode=mode, randomize=True).unwrapped)
        sb3_check(gym.make("RocketAttitude-v0", action_mode=mode, randomize=True), warn=True)


def _numpy_draws(sampler: FlightSampler, rngs: list) -> list[tuple[dict, float]]:
    """The draws of ``sampler.sample_lanes`` computed by NumPy array operations over all the
    lanes at once (the package's previous version, kept as the oracle of its plain-float
    one): each lane's ``(changes, velocity_scale)``."""
    from rocket_env.randomization import _FIELD_RANGES, _SCALED_FIELDS

    names = range_names()
    widths = np.array([getattr(sampler.config, name) for name in names])
    fields, of_range = [], []
    for key, scaled in _SCALED_FIELDS.items():
        fields += scaled
        of_range += [names.index(key)] * len(scaled)
    fields += ["total_mass_slug", "thrust_lbf"]
    of_range += [names.index("mass"), names.index("velocity")]
    ranges = np.array([_FIELD_RANGES[name] for name in fields])
    low, high = ranges[:, 0], ranges[:, 1]
    p = sampler.nominal
    nominal = np.array([getattr(p, name) for name in fields])
    u = np.array([rng.uniform(-1.0, 1.0, size=len(names)) for rng in rngs])
    factor = 1.0 + widths * u
    f = factor[:, of_range]
    values = np.minimum(np.maximum(nominal * f, low), high)
    values[:, -2] = np.minimum(
        np.maximum(
            p.fuel_mass_slug + p.burnout_mass_slug * factor[:, names.index("mass")], low[-2]
        ),
        high[-2],
    )
    scale = factor[:, names.index("velocity")]
    if sampler._thrust_nodes is not None:
        values[:, -1] = np.minimum(
            np.maximum(sampler.thrust_for_velocity(scale), low[-1]), high[-1]
        )
    else:
        f[:, -1] = 1.0
    values = np.where(f != 1.0, values, nominal)
    changed = values != nominal
    return [
        ({n: v for n, v, c in zip(fields, row, mask, strict=True) if c}, s)
        for row, mask, s in zip(values.tolist(), changed.tolist(), scale.tolist(), strict=True)
    ]


@pytest.mark.parametrize(
    "config",
    [
        {},
        {"velocity": 0.0},
        {"mass": 0.0, "cl_p": 0.0, "burn_time": 0.0},
        {"velocity": 0.5, "mass": 0.3, "cm_alpha": 1.0, "drag_coefficient": 0.5},
        "disabled",
    ],
    ids=["default", "no-velocity", "some-off", "wide", "disabled"],
)
def test_draws_in_plain_floats_are_numpys_bit_for_bit(config):
    """``FlightSampler.sample_lanes`` draws each rocket in plain floats: against the same
    draws by NumPy array operations over every lane (the oracle), for one lane and several,
    every drawn value, its type, the changes' order and the velocity scale."""
    cfg = RandomizationConfig.disabled() if config == "disabled" else RandomizationConfig(**config)
    sampler = FlightSampler(cfg)
    for seed in range(40):
        for lanes in (1, 5):
            got = sampler.sample_lanes([np.random.default_rng([seed, i]) for i in range(lanes)])
            want = _numpy_draws(sampler, [np.random.default_rng([seed, i]) for i in range(lanes)])
            for drawn, (changes, scale) in zip(got, want, strict=True):
                assert list(drawn.changes.items()) == list(changes.items())
                assert all(type(v) is float for v in drawn.changes.values())
                assert drawn.velocity_scale == scale and type(drawn.velocity_scale) is float
                assert drawn.params == sampler.nominal.replace(**changes)
