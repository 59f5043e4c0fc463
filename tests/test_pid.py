"""The PID baseline (baselines.pid): its control law, anti-windup, schedule and flights.

The oracles: the control law written out again here from the module's equations, the plant's
own flap authority (``rocket_env.plant.coefficients``) for the gain schedule, and the thesis's
Table 7.2 schedule flown in the real env for the steady-state claim.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import rocket_env  # noqa: F401  (registers RocketAttitude-v0)
from baselines import ScheduledGainPolicy, run_episode
from baselines.pid import PIDGains, PIDPolicy
from rocket_env import RocketParams, plant
from rocket_env.flights import OBS_NAMES, OBS_SCALES
from rocket_env.profile import FlightProfile

DT = 0.1
# Explicit gains for the unit tests, so that retuning the defaults does not change them.
UNIT = PIDGains(
    roll_kp=0.5,
    roll_ki=0.2,
    roll_kd=0.1,
    roll_integral_band_deg=1e4,
    pitch_kp=1.0,
    pitch_ki=0.5,
    pitch_kd=0.2,
    pitch_integral_band_deg=1e4,
)


def make_obs(
    roll_err: float = 0.0,
    pitch_err: float = 0.0,
    roll_rate: float = 0.0,
    pitch_rate: float = 0.0,
    qbar: float = 100.0,
) -> np.ndarray:
    """An observation from physical values (deg, deg/s, lbf/ft^2), scaled as the env does."""
    values = {
        "roll_error": math.radians(roll_err) / OBS_SCALES["roll_error"],
        "pitch_error": math.radians(pitch_err) / OBS_SCALES["pitch_error"],
        "roll_rate": math.radians(roll_rate) / OBS_SCALES["roll_rate"],
        "pitch_rate": math.radians(pitch_rate) / OBS_SCALES["pitch_rate"],
        "qbar": qbar / OBS_SCALES["qbar"],
    }
    return np.array([values.get(name, 0.0) for name in OBS_NAMES], dtype=np.float32)


# --- the control law ------------------------------------------------------------------------


def test_proportional_and_rate_terms_at_the_reference_pressure():
    policy = PIDPolicy(UNIT)
    # roll: 0.5*4 - 0.1*6 = 1.4 deg; pitch: 1.0*(-2) - 0.2*(-3) = -1.4 deg; limit 10 deg
    a = policy(make_obs(roll_err=4.0, pitch_err=-2.0, roll_rate=6.0, pitch_rate=-3.0))
    assert a.dtype == np.float32 and a.shape == (2,)
    np.testing.assert_allclose(a, [0.14, -0.14], rtol=1e-5)


def test_no_derivative_kick_a_command_step_moves_only_the_p_term():
    """The D term acts on the gyro rate: a jump of the error changes the action by kp only."""
    policy = PIDPolicy(UNIT.replace(roll_ki=0.0, pitch_ki=0.0))
    before = policy(make_obs(pitch_err=0.0, pitch_rate=1.0))
    after = policy(make_obs(pitch_err=5.0, pitch_rate=1.0))
    assert after[1] - before[1] == pytest.approx(1.0 * 5.0 / 10.0, rel=1e-5)


def test_integral_adds_ki_e_dt_per_sample_after_the_output():
    policy = PIDPolicy(UNIT)
    obs = make_obs(roll_err=1.0, pitch_err=-1.0)
    first = policy(obs)
    np.testing.assert_allclose(first, [0.05, -0.1], rtol=1e-5)  # kp e only: z was 0
    for _ in range(9):
        policy(obs)
    np.testing.assert_allclose(policy.integral_deg, [10 * 0.2 * DT, -10 * 0.5 * DT], rtol=1e-5)
    np.testing.assert_allclose(policy(obs), [(0.5 + 0.2) / 10, -(1.0 + 0.5) / 10], rtol=1e-5)


def test_integration_band_holds_the_integrator_for_large_errors():
    policy = PIDPolicy(UNIT.replace(pitch_integral_band_deg=2.0))
    for _ in range(5):
        policy(make_obs(roll_err=3.0, pitch_err=3.0, qbar=1000.0))  # unsaturated both
    z = policy.integral_deg
    assert z[0] == pytest.approx(5 * 0.2 * 3.0 * DT)  # roll band 1e4: integrates
    assert z[1] == 0.0  # pitch: 3 deg is outside its 2 deg band


def test_integral_term_is_bounded():
    policy = PIDPolicy(UNIT.replace(roll_integral_limit_deg=0.3))
    for _ in range(50):
        policy(make_obs(roll_err=1.0, qbar=1e4))  # far from saturation
    assert policy.integral_deg[0] == pytest.approx(0.3)


# --- anti-windup ----------------------------------------------------------------------------


def test_integrator_does_not_grow_while_the_commanded_flap_is_saturated():
    policy = PIDPolicy(UNIT)
    # qbar 1 lbf/ft^2 is below the 2 lbf/ft^2 floor: gains x50, so 2 deg of error asks for
    # 50 * 1.0 * 2 = 100 deg of pitch flap and 50 * 0.5 * 2 = 50 deg of roll flap.
    saturating = make_obs(roll_err=2.0, pitch_err=2.0, qbar=1.0)
    for _ in range(30):
        action = policy(saturating)
        np.testing.assert_array_equal(action, [1.0, 1.0])
    np.testing.assert_array_equal(policy.integral_deg, [0.0, 0.0])  # without: 6 and 3 deg
    # The same error without saturation integrates: the hold was the saturation's doing.
    policy(make_obs(roll_err=2.0, pitch_err=2.0, qbar=1e4))
    np.testing.assert_allclose(policy.integral_deg, [0.2 * 2 * DT, 0.5 * 2 * DT], rtol=1e-5)


def test_saturated_integrator_unwinds_when_the_error_reverses():
    policy = PIDPolicy(UNIT)
    for _ in range(10):
        policy(make_obs(pitch_err=1.0, qbar=1e4))
    z0 = policy.integral_deg[1]
    assert z0 > 0.0
    # Saturated at +1 by the rate term (the rocket pitching down fast), while the error is
    # negative: integrating reduces the saturation, so it must go on.
    obs = make_obs(pitch_err=-1.0, pitch_rate=-50.0, qbar=1.0)
    assert policy(obs)[1] == 1.0
    assert policy.integral_deg[1] == pytest.approx(z0 - 0.5 * 1.0 * DT)


def test_no_windup_on_saturated_samples_of_a_real_flight():
    """Stepped plan, integration band off: the 90 deg roll step saturates the roll flap after
    rail exit; at every saturated sample where the error pushes outward, z stays put."""
    policy = PIDPolicy(PIDGains(roll_integral_band_deg=1e4, pitch_integral_band_deg=1e4))
    env = gym.make("RocketAttitude-v0", flight_plan="stepped")
    policy.reset()
    obs, _ = env.reset()
    held = 0
    done = False
    while not done:
        z_before = policy.integral_deg
        action = policy(obs)
        error = obs[[0, 1]]
        for j in range(2):
            if abs(action[j]) == 1.0 and np.sign(error[j]) == np.sign(action[j]) != 0:
                assert policy.integral_deg[j] == z_before[j]
                held += 1
        obs, _, terminated, truncated, _ = env.step(action)
        done = terminated or truncated
    assert held >= 2  # the case was really constructed


# --- reset ----------------------------------------------------------------------------------


def test_reset_clears_the_integrators_and_replays_an_episode_exactly():
    env = gym.make("RocketAttitude-v0", flight_plan="ramped")
    policy = PIDPolicy()
    first, _, _ = run_episode(env, policy)
    assert np.any(policy.integral_deg != 0.0)
    policy.reset()
    np.testing.assert_array_equal(policy.integral_deg, [0.0, 0.0])
    second, _, _ = run_episode(env, policy)  # run_episode resets the policy itself
    np.testing.assert_array_equal(first.roll_deg, second.roll_deg)
    np.testing.assert_array_equal(first.pitch_deg, second.pitch_deg)
    # and a policy that is not reset remembers the last flight's integral
    stale = PIDPolicy()
    for _ in range(20):
        stale(make_obs(roll_err=1.0, pitch_err=1.0))
    fresh = PIDPolicy()
    obs = make_obs(roll_err=1.0, pitch_err=1.0)
    assert not np.array_equal(stale(obs), fresh(obs))
    stale.reset()
    fresh.reset()
    np.testing.assert_array_equal(stale(obs), fresh(obs))


# --- gain scheduling ------------------------------------------------------------------------


def test_schedule_is_reference_over_floored_pressure():
    g = PIDGains(roll_qbar_ref_psf=100.0, roll_qbar_min_psf=2.0, pitch_qbar_ref_psf=50.0)
    policy = PIDPolicy(g)
    np.testing.assert_allclose(policy.schedule(100.0), [1.0, 0.5])
    np.testing.assert_allclose(policy.schedule(25.0), [4.0, 2.0])
    for q in (0.0, 1.0, 2.0):  # at or below the floor: capped
        np.testing.assert_allclose(policy.schedule(q), [50.0, 25.0])
    with pytest.raises(ValueError, match="qbar_psf"):
        policy.schedule(math.nan)


@pytest.mark.parametrize("channel", [0, 1])
def test_scheduled_loop_gain_is_constant_through_the_flight(channel):
    """Flap per degree of error times the plant's flap authority (``l_delta``, ``m_delta``,
    prop. to qbar / I) is the same at every time after burnout, where I is constant, and
    within the inertia's 1.7 % change during the burn; below the floor it falls with qbar."""
    params = RocketParams()
    profile = FlightProfile.from_params(params)
    times = np.array([1.0, 2.0, 4.0, 6.0, 9.0, 12.0, 14.5])
    qbar = profile.dynamic_pressure(times, params)
    coeff = plant.coefficients(params, profile, times)
    authority = coeff.l_delta if channel == 0 else coeff.m_delta
    loop_gain = []
    for q, b in zip(qbar, authority, strict=True):
        policy = PIDPolicy(PIDGains(roll_ki=0.0, pitch_ki=0.0))
        err = {"roll_err": 1.0} if channel == 0 else {"pitch_err": 0.1}
        a = policy(make_obs(qbar=float(q), **err))[channel]
        loop_gain.append(a * b)
    loop_gain = np.array(loop_gain)
    after_burnout = (times > params.burn_time_s) & (qbar > 2.0)
    assert np.ptp(loop_gain[after_burnout]) <= 1e-5 * abs(loop_gain[after_burnout]).max()
    np.testing.assert_allclose(loop_gain[:2], loop_gain[2], rtol=0.02)
    assert qbar[-1] < 2.0  # 14.5 s: below the floor, the loop gain falls with qbar
    assert loop_gain[-1] == pytest.approx(loop_gain[2] * qbar[-1] / 2.0, rel=1e-4)


# --- validation -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "value", "match"),
    [
        (
            "roll_kp",
            -0.1,
            r"roll_kp=-0\.1 is outside the allowed range \[0\.0, 100\.0\] \(deg/deg\)",
        ),
        ("pitch_ki", math.nan, r"pitch_ki=nan is outside the allowed range"),
        ("pitch_kd", math.inf, r"pitch_kd=inf is outside"),
        ("roll_qbar_min_psf", 0.0, r"roll_qbar_min_psf=0\.0 is outside .*\(lbf/ft\^2\)"),
        ("pitch_qbar_ref_psf", 0.5, r"pitch_qbar_ref_psf=0\.5 is outside"),
        ("roll_integral_limit_deg", -1.0, r"roll_integral_limit_deg=-1\.0 is outside"),
        ("pitch_kp", "0.2", r"pitch_kp='0\.2' must be a number"),
        ("roll_kd", True, r"roll_kd=True must be a number"),
    ],
)
def test_bad_gains_raise_naming_field_value_and_range(name, value, match):
    with pytest.raises(ValueError, match=match):
        PIDGains(**{name: value})


def test_unknown_fields_and_bad_arguments_are_rejected():
    with pytest.raises(TypeError, match="roll_kq"):
        PIDGains().replace(roll_kq=1.0)
    with pytest.raises(TypeError, match="gains must be a PIDGains"):
        PIDPolicy({"roll_kp": 1.0})  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="params must be a RocketParams"):
        PIDPolicy(params={"flap_limit_deg": 5.0})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"shape \(10,\)"):
        PIDPolicy()(np.zeros((2, 5), dtype=np.float32))
    bad = make_obs()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        PIDPolicy()(bad)
    assert PIDGains().loop("pitch")["kp"] == PIDGains().pitch_kp
    with pytest.raises(ValueError, match="channel='yaw'"):
        PIDGains().loop("yaw")


def test_flap_limit_comes_from_the_params():
    obs = make_obs(roll_err=4.0)
    a10 = PIDPolicy(UNIT)(obs)[0]
    a5 = PIDPolicy(UNIT, RocketParams(flap_limit_deg=5.0))(obs)[0]
    assert a5 == pytest.approx(2.0 * a10, rel=1e-6)


# --- flights --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def flights():
    """PID and thesis-7.2 on both plans: (trajectory, metrics, actions) per (controller, plan)."""
    out = {}
    for plan in ("ramped", "stepped"):
        for name, mode, policy in (
            ("pid", "flap", PIDPolicy()),
            ("thesis-7.2", "gain", ScheduledGainPolicy("thesis-7.2")),
        ):
            actions: list[np.ndarray] = []

            def record(obs, policy=policy, actions=actions):
                a = policy(obs)
                actions.append(a)
                return a

            record.action_mode = mode  # type: ignore[attr-defined]
            record.reset = policy.reset  # type: ignore[attr-defined]
            env = gym.make("RocketAttitude-v0", action_mode=mode, flight_plan=plan)
            traj, metrics, _ = run_episode(env, record)
            out[name, plan] = (traj, metrics, np.array(actions))
    return out


@pytest.mark.parametrize("plan", ["ramped", "stepped"])
def test_actions_finite_and_in_the_box_over_whole_flights(flights, plan):
    traj, _, actions = flights["pid", plan]
    assert actions.shape == (150, 2) and actions.dtype == np.float32  # pad to apogee
    assert np.all(np.isfinite(actions)) and np.all(np.abs(actions) <= 1.0)
    assert traj.time_s[-1] == pytest.approx(15.0)  # through launch, burnout and apogee
    # the attitude stays where the small-angle model holds
    assert np.abs(traj.pitch_deg).max() < 15.0
    assert np.abs(traj.roll_deg - traj.roll_cmd_deg).max() < 95.0


def test_actions_finite_anywhere_in_the_observation_space():
    space = gym.make("RocketAttitude-v0").observation_space
    space.seed(0)
    policy = PIDPolicy()
    for _ in range(300):
        a = policy(space.sample())
        assert np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0)
    corners = [make_obs(qbar=0.0), np.full(10, 100.0, np.float32), np.full(10, -100.0, np.float32)]
    for obs in corners:
        assert np.all(np.isfinite(policy(obs)))


@pytest.mark.parametrize("window", ["pitch_up", "pitch_return"])
def test_pid_pitch_steady_state_error_is_clearly_below_thesis_7_2_on_the_ramped_plan(
    flights, window
):
    """The thesis's §7.2 prediction: PID control reduces the steady-state error."""
    pid = flights["pid", "ramped"][1][window].steady_state_error_deg
    thesis = flights["thesis-7.2", "ramped"][1][window].steady_state_error_deg
    assert thesis > 0.5  # the schedule's error is real: 1.0 and 2.3 deg
    assert pid < 0.1 * thesis


@pytest.mark.parametrize("window", ["roll", "pitch_up", "pitch_return"])
def test_pid_beats_thesis_7_2_in_every_window_of_the_ramped_plan(flights, window):
    """docs/metrics.md: no worse on overshoot, settling time and steady-state error."""
    pid = flights["pid", "ramped"][1][window]
    thesis = flights["thesis-7.2", "ramped"][1][window]
    assert pid.overshoot_deg <= thesis.overshoot_deg
    assert pid.steady_state_error_deg <= thesis.steady_state_error_deg
    assert pid.settled
    if thesis.settled:
        assert pid.settling_time_s <= thesis.settling_time_s


def test_roll_tracking_on_the_ramped_plan(flights):
    m = flights["pid", "ramped"][1]["roll"]
    assert m.settled and m.settling_time_s <= 4.5  # within 4.5 deg of 90 from 4.5 s on
    assert m.overshoot_deg < 5.0 and m.steady_state_error_deg < 2.0
