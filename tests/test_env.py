"""RocketAttitude-v0 through the Gymnasium API: spaces, checkers, errors, seeding, info."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from fresh import fresh_python

import rocket_env
from rocket_env import RocketParams

INFO_KEYS = {
    "time_s",
    "altitude_ft",
    "velocity_fps",
    "qbar_psf",
    "roll_deg",
    "pitch_deg",
    "roll_cmd_deg",
    "pitch_cmd_deg",
    "roll_flap_deg",
    "pitch_flap_deg",
}


def _run(env, actions) -> list:
    out = []
    for a in actions:
        out.append(env.step(a))
    return out


def test_importing_the_package_imports_neither_python_control_nor_matplotlib():
    """``import rocket_env`` and its modules cost little: python-control and matplotlib are
    imported where they are used (the lead networks' discretisation when an env is made, the
    metrics, the linear models, the renderer), not at import."""
    code = (
        "import sys, rocket_env\n"
        "print('control' in sys.modules, 'matplotlib' in sys.modules)\n"
        "import rocket_env.env, rocket_env.vector, rocket_env.plant, rocket_env.metrics\n"
        "print('control' in sys.modules, 'matplotlib' in sys.modules)"
    )
    assert fresh_python(code) == ["False False", "False False"]


@pytest.mark.parametrize("mode", ["flap", "gain"])
def test_gymnasium_and_sb3_checkers_pass_without_warnings(mode):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check(gym.make("RocketAttitude-v0", action_mode=mode).unwrapped)
        sb3_check(gym.make("RocketAttitude-v0", action_mode=mode), warn=True)


def test_episode_runs_ignition_to_apogee_and_ends_terminated():
    env = gym.make("RocketAttitude-v0")
    obs, info = env.reset(seed=0)
    assert set(info) == INFO_KEYS and info["time_s"] == 0.0
    steps = _run(env, [np.zeros(2, np.float32)] * 150)
    assert all(not s[2] for s in steps[:-1]) and steps[-1][2] and not steps[-1][3]
    last = steps[-1][4]
    assert last["time_s"] == pytest.approx(15.0)
    assert last["altitude_ft"] == pytest.approx(3654.8, abs=0.1)
    assert set(last["metrics"]) == {"roll", "pitch_up", "pitch_return"}
    assert set(last["metrics"]["roll"]) >= {
        "overshoot_deg",
        "settling_time_s",
        "steady_state_error_deg",
    }
    with pytest.raises(RuntimeError, match="reset"):
        env.unwrapped.step(np.zeros(2))


def test_observation_is_documented_float32_and_finite():
    env = gym.make("RocketAttitude-v0", flight_plan="stepped")
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (10,)
    assert obs[0] == pytest.approx(1.0)  # roll error 90 deg at launch (stepped)
    assert obs[6] == pytest.approx(1.0)  # roll command 90 deg
    rng = np.random.default_rng(0)
    for step in _run(env, rng.uniform(-1, 1, (150, 2)).astype(np.float32)):
        assert np.all(np.isfinite(step[0])) and math.isfinite(step[1])
        assert all(math.isfinite(v) for k, v in step[4].items() if k != "metrics")


def test_flap_mode_servo_settles_at_the_commanded_angle():
    env = gym.make("RocketAttitude-v0")
    env.reset(seed=0)
    info = {}
    for _ in range(30):
        _, _, _, _, info = env.step(np.array([0.5, -0.25], np.float32))
    assert info["roll_flap_deg"] == pytest.approx(5.0, abs=1e-3)
    assert info["pitch_flap_deg"] == pytest.approx(-2.5, abs=1e-3)


def test_flaps_never_pass_their_limit():
    env = gym.make("RocketAttitude-v0", action_mode="gain", flight_plan="stepped")
    env.reset(seed=0)
    for _, _, _, _, info in _run(env, [np.ones(2, np.float32)] * 150):
        assert abs(info["roll_flap_deg"]) <= 10.0 + 1e-9
        assert abs(info["pitch_flap_deg"]) <= 10.0 + 1e-9


def test_gain_mode_zero_gain_moves_nothing():
    env = gym.make("RocketAttitude-v0", action_mode="gain", flight_plan="stepped")
    env.reset(seed=0)
    for _, _, _, _, info in _run(env, [-np.ones(2, np.float32)] * 20):
        assert info["roll_flap_deg"] == 0.0 and info["roll_deg"] == 0.0


def test_out_of_range_actions_are_clipped_and_non_finite_rejected():
    a = gym.make("RocketAttitude-v0")
    b = gym.make("RocketAttitude-v0")
    a.reset(seed=0)
    b.reset(seed=0)
    ra = a.step(np.array([7.0, -3.0]))
    rb = b.step(np.array([1.0, -1.0]))
    np.testing.assert_array_equal(ra[0], rb[0])
    for bad in (np.array([np.nan, 0.0]), np.array([0.0, np.inf])):
        with pytest.raises(ValueError, match="finite"):
            a.step(bad)
    with pytest.raises(ValueError, match="shape"):
        a.step(np.zeros(3))


def test_same_seed_same_trajectory_bit_for_bit():
    def flight(seed: int) -> np.ndarray:
        env = gym.make("RocketAttitude-v0", action_mode="gain")
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        out = [obs]
        for _ in range(150):
            out.append(env.step(env.action_space.sample())[0])
        return np.array(out)

    assert np.array_equal(flight(3), flight(3))


def test_unknown_keyword_is_a_type_error_naming_it():
    with pytest.raises(TypeError, match="thrust_lbs"):
        gym.make("RocketAttitude-v0", thrust_lbs=250.0)


def test_every_param_field_can_be_overridden_through_make():
    env = gym.make("RocketAttitude-v0", thrust_lbf=260.0, rail_length_ft=4.0)
    assert env.unwrapped.params.thrust_lbf == 260.0
    assert env.unwrapped.params.rail_length_ft == 4.0
    env = gym.make("RocketAttitude-v0", params=RocketParams(cl_delta=0.2))
    assert env.unwrapped.params.cl_delta == 0.2
    env = gym.make("RocketAttitude-v0", params={"cm_alpha": -0.46})
    assert env.unwrapped.params.cm_alpha == -0.46


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"burn_time_s": -1.0}, r"burn_time_s=-1.0 is outside the allowed range \[0.1, 20.0\]"),
        ({"flap_limit_deg": float("nan")}, "flap_limit_deg"),
        ({"fuel_mass_slug": 5.0}, "fuel_mass_slug"),
        ({"action_mode": "torque"}, "action_mode"),
        ({"flight_plan": "loop"}, "flight_plan"),
        ({"flight_plan": [(0, 0, 0), (0, 1, 1)]}, "strictly increasing"),
        ({"reward_weights": {"roll": -1.0}}, "roll"),
        ({"substeps": 0}, "substeps"),
        ({"action_mode": "gain", "lead_realization": "bilinear"}, "lead_realization='bilinear'"),
        ({"lead_realization": "tustin"}, r"lead_realization='tustin' needs action_mode='gain'"),
        (
            {"action_mode": "gain", "lead_realization": "continuous", "fault": "stuck-roll-flap"},
            "lead_realization='continuous' flies without disturbances and faults",
        ),
        (
            {
                "action_mode": "gain",
                "lead_realization": "continuous",
                "disturbances": {"delay_steps": 1},
            },
            "lead_realization='continuous' flies without disturbances and faults",
        ),
    ],
)
def test_bad_values_raise_value_errors_naming_them(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("RocketAttitude-v0", **kwargs)


def test_user_flight_plan_from_rows():
    env = gym.make("RocketAttitude-v0", flight_plan=[(0.0, 0.0, 0.0), (2.0, 45.0, 4.0)])
    _, info = env.reset()
    _, _, _, _, info = env.step(np.zeros(2, np.float32))
    assert info["roll_cmd_deg"] == pytest.approx(2.25)
    assert info["pitch_cmd_deg"] == pytest.approx(0.2)


def test_reward_weights_shape_the_reward():
    def total(**weights) -> float:
        env = gym.make("RocketAttitude-v0", reward_weights=weights)
        env.reset(seed=0)
        return sum(s[1] for s in _run(env, [np.full(2, 0.3, np.float32)] * 150))

    base = total(roll=1.0, pitch=1.0, effort=0.0)
    assert total(roll=2.0, pitch=2.0, effort=0.0) == pytest.approx(2 * base)
    assert total(roll=1.0, pitch=1.0, effort=1.0) < base


def test_band_reward_pays_per_channel_inside_the_settling_band():
    """The band term, recomputed from the info's angles and commands (docs/metrics.md's 5 % band:
    4.5 deg roll, 0.5 deg pitch on the ramped plan)."""
    weights = {"roll": 0.0, "pitch": 0.0, "effort": 0.0, "band": 2.0}
    env = gym.make("RocketAttitude-v0", reward_weights=weights)
    env.reset(seed=0)
    action = np.array([0.4, -0.2], np.float32)
    seen = set()
    for _ in range(150):
        _, reward, *_, info = env.step(action)
        inside = (abs(info["roll_deg"] - info["roll_cmd_deg"]) < 4.5) + (
            abs(info["pitch_deg"] - info["pitch_cmd_deg"]) < 0.5
        )
        assert reward == pytest.approx(2.0 * inside / 2)
        seen.add(inside)
    assert seen == {0, 1, 2}  # the flight visits every case, so the check can fail


@pytest.mark.parametrize("mode", ["flap", "gain"])
def test_error_integral_observation_integrates_the_errors(mode):
    env = gym.make("RocketAttitude-v0", action_mode=mode, error_integral=True)
    assert env.observation_space.shape == (12,)
    assert env.unwrapped.obs_names[10:] == rocket_env.flights.INTEGRAL_OBS_NAMES
    obs, _ = env.reset(seed=0)
    assert obs[10:].tolist() == [0.0, 0.0]
    rng = np.random.default_rng(1)
    errors = []
    for _ in range(150):
        obs, _, terminated, _, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        errors.append(
            [info["roll_cmd_deg"] - info["roll_deg"], info["pitch_cmd_deg"] - info["pitch_deg"]]
        )
        expected = 0.1 * np.sum(errors, axis=0) / np.array([90.0, 10.0])
        np.testing.assert_allclose(obs[10:], np.clip(expected, -100, 100), rtol=1e-5, atol=1e-6)
    assert terminated
    # the first ten entries are the plain env's, action for action
    plain = gym.make("RocketAttitude-v0", action_mode=mode)
    plain.reset(seed=0)
    env.reset(seed=0)
    for a in rng.uniform(-1, 1, (20, 2)).astype(np.float32):
        np.testing.assert_array_equal(plain.step(a)[0], env.step(a)[0][:10])
    with pytest.raises(ValueError, match="error_integral"):
        gym.make("RocketAttitude-v0", error_integral=1)


def test_rgb_array_render_without_a_display():
    env = gym.make("RocketAttitude-v0", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8


def test_package_does_not_import_torch():
    import subprocess
    import sys

    code = (
        "import sys, rocket_env; print('torch' in sys.modules, 'stable_baselines3' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
    assert rocket_env.__version__


def test_a_flight_that_reaches_apogee_early_ends_its_last_window_there():
    env = gym.make("RocketAttitude-v0", thrust_lbf=230.0)  # a slower rocket
    env.reset(seed=0)
    assert env.unwrapped.n_steps < 150
    info = {}
    for _ in range(env.unwrapped.n_steps):
        info = env.step(np.zeros(2, np.float32))[4]
    assert set(info["metrics"]) == {"roll", "pitch_up", "pitch_return"}
    # Mid-flight, a window not flown to its end is left out.
    env.reset(seed=0)
    for _ in range(120):
        env.step(np.zeros(2, np.float32))
    assert set(env.unwrapped.flight_metrics()) == {"roll", "pitch_up"}


def test_gain_to_action_and_back_is_the_documented_map():
    gains = np.array([[0.0, 20.0], [5.0, 13.0]])
    actions = rocket_env.gain_to_action(gains)
    np.testing.assert_allclose(actions, gains / 10.0 - 1.0)  # K = 10 (a + 1)
    np.testing.assert_allclose(rocket_env.action_to_gain(actions), gains)
    # the env clips actions to the box, and action_to_gain says what it then flies
    np.testing.assert_allclose(rocket_env.action_to_gain([5.0, -3.0]), [20.0, 0.0])
    for bad in ([-1.0, 5.0], [5.0, 21.0], [np.nan, 5.0]):
        with pytest.raises(ValueError, match=r"gain must be finite and in \[0, 20\]"):
            rocket_env.gain_to_action(bad)
    with pytest.raises(ValueError, match="finite"):
        rocket_env.action_to_gain([np.inf, 0.0])


@pytest.mark.parametrize("kwargs", [{}, {"disturbances": {"gust_deg": 1.0}}])
def test_gain_mode_flies_the_gain_that_gain_to_action_names(kwargs):
    """K = 0.25 through gain_to_action flies the thesis loop at K = 0.25: the flaps move half as
    far as at K = 0.5 (e_a = K Lead(z) e, linear while the flaps are off their stops)."""
    flaps = {}
    for k in (0.25, 0.5):
        env = gym.make("RocketAttitude-v0", action_mode="gain", flight_plan="stepped", **kwargs)
        env.reset(seed=0)
        action = rocket_env.gain_to_action([k, k])  # float64: exact enough for rel=1e-9
        for _ in range(3):  # past the rail
            *_, info = env.step(action)
        flaps[k] = info["roll_flap_deg"]
    assert 0.0 < flaps[0.25] == pytest.approx(flaps[0.5] / 2.0, rel=1e-9)


@pytest.mark.parametrize("kwargs", [{}, {"disturbances": {"gust_deg": 1.0}}])
def test_raw_gains_as_gain_mode_actions_warn_once(kwargs):
    env = gym.make("RocketAttitude-v0", action_mode="gain", **kwargs)
    env.reset(seed=0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env.step(np.array([0.3, 1.4], np.float32))  # inside the warning's margin: silent
        assert not caught
        env.step(np.array([5.0, 5.0], np.float32))
        env.step([5.0, 5.0])
    assert len(caught) == 1 and "gain_to_action" in str(caught[0].message)
    flap = gym.make("RocketAttitude-v0")  # flap mode clips without a word
    flap.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        flap.step(np.array([5.0, 5.0], np.float32))


def test_vector_env_warns_of_raw_gains_once():
    envs = gym.make_vec(
        "RocketAttitude-v0", num_envs=3, vectorization_mode="vector_entry_point", action_mode="gain"
    )
    envs.reset(seed=0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        envs.step(np.full((3, 2), 0.3, np.float32))
        envs.step(np.full((3, 2), 13.0, np.float32))
        envs.step(np.full((3, 2), 13.0, np.float32))
    assert len(caught) == 1 and "gain_to_action" in str(caught[0].message)


@pytest.mark.parametrize("kwargs", [{}, {"fault": "weak-pitch-flap"}])
def test_a_bare_env_stepped_before_reset_raises(kwargs):
    from rocket_env.env import NO_EPISODE

    env = rocket_env.RocketAttitudeEnv(**kwargs)
    with pytest.raises(RuntimeError, match=r"before reset\(\)") as exc:
        env.step(np.zeros(2, np.float32))
    assert str(exc.value) == NO_EPISODE  # the compiled and the Python step say the same
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))


def test_tustin_lead_coefficients_are_the_bilinear_transforms():
    """``Lead.discrete(T, "tustin")`` against python-control's ``sample_system`` and against
    the transform by hand, s = w (z - 1)/(z + 1), w = 2/T: ``g (s + a)/(s + b)`` becomes
    ``(g (w + a) z + g (a - w)) / ((w + b) z + (b - w))``. The default stays ZOH."""
    import control

    from rocket_env.lead import PITCH_LEAD, ROLL_LEAD

    for lead in (ROLL_LEAD, PITCH_LEAD):
        d = control.sample_system(lead.tf(), 0.1, method="tustin")
        num, den = np.squeeze(d.num[0][0]), np.squeeze(d.den[0][0])
        np.testing.assert_allclose(
            lead.discrete(0.1, "tustin"),
            (num[0] / den[0], num[1] / den[0], den[1] / den[0]),
            rtol=1e-14,
        )
        g, a, b, w = lead.gain, lead.zero, lead.pole, 2.0 / 0.1
        by_hand = (g * (w + a) / (w + b), g * (a - w) / (w + b), (b - w) / (w + b))
        np.testing.assert_allclose(lead.discrete(0.1, "tustin"), by_hand, rtol=1e-12)
        assert lead.discrete(0.1) == lead.discrete(0.1, "zoh")
        assert lead.discrete(0.1, "tustin") != lead.discrete(0.1)
    with pytest.raises(ValueError, match="method='foh'"):
        ROLL_LEAD.discrete(0.1, "foh")


def test_each_lead_realization_flies_its_own_loop():
    """The env's filter is the realisation asked for: Tustin's coefficients in the step, the
    continuous lead's networks integrated (their states move, no difference equation), and
    the three flights differ."""
    from rocket_env.lead import ROLL_LEAD

    envs = {
        lead: gym.make("RocketAttitude-v0", action_mode="gain", lead_realization=lead).unwrapped
        for lead in ("zoh", "tustin", "continuous")
    }
    assert envs["tustin"]._lead.b0[0] == ROLL_LEAD.discrete(0.1, "tustin")[0]
    with pytest.raises(RuntimeError, match="no difference equation"):
        envs["continuous"]._lead.step(np.zeros(2))
    finals = {}
    for lead, env in envs.items():
        env.reset(seed=0)
        for _ in range(20):
            env.step(np.zeros(2))
        finals[lead] = env.states[-1]
    assert np.any(envs["continuous"]._lead.y_prev != 0.0)  # the networks' states
    assert not np.array_equal(finals["zoh"], finals["tustin"])
    assert not np.array_equal(finals["zoh"], finals["continuous"])
