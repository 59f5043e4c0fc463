"""Disturbances, sensor realism and actuator faults, each against an oracle."""

from __future__ import annotations

import math

import control
import gymnasium as gym
import numpy as np
import pytest
import rate_limit
import scipy.integrate
import scipy.linalg
from fresh import fresh_python
from hypothesis import given, settings
from hypothesis import strategies as st
from reference import reference_flight

import rocket_env  # noqa: F401  (registers the env)
from baselines import SCHEDULES
from rocket_env import linear, periods, plant
from rocket_env.disturbances import (
    FAULTS,
    Disturbances,
    Fault,
    FlightDisturbances,
    gust_averages,
    turbulence_model,
)
from rocket_env.params import RocketParams

NOMINAL = RocketParams()
LIM = NOMINAL.flap_limit_rad
T = 0.1


def _make(**kwargs):
    return gym.make("RocketAttitude-v0", **kwargs).unwrapped


def _fly(env, actions, seed=0):
    """Observations, rewards and the last info of a flight under ``actions`` (cycled)."""
    obs, info = env.reset(seed=seed)
    out, rewards = [obs], []
    for k in range(env.n_steps):
        obs, reward, terminated, _, info = env.step(actions[k % len(actions)])
        out.append(obs)
        rewards.append(reward)
        if terminated:
            break
    return np.array(out), np.array(rewards), info


def _bang(n=150, seed=7):
    rng = np.random.default_rng(seed)
    a = rng.uniform(-1, 1, (n, 2))
    a[::3] = np.sign(a[::3])
    return a


def _commands(env):
    tr = env.trajectory()
    return np.radians(np.stack([tr.roll_cmd_deg, tr.pitch_cmd_deg], -1))


# --- everything off is the env without options ---------------------------------------------


@pytest.mark.parametrize(
    "kwargs",
    [
        {"disturbances": None, "fault": None},
        {"disturbances": {}},
        {"disturbances": Disturbances(gust_start_s=7.0, turbulence_time_s=3.0)},
    ],
)
def test_all_options_off_is_bit_identical(kwargs):
    base = _fly(_make(action_mode="gain"), _bang())
    other_env = _make(action_mode="gain", **kwargs)
    assert other_env.disturbances is None
    other = _fly(other_env, _bang())
    assert np.array_equal(base[0], other[0]) and np.array_equal(base[1], other[1])


# --- wind and fin misalignment -------------------------------------------------------------


def _gust_oracle(t0, amplitude, start, duration):
    def shape(t):
        if start <= t <= start + duration:
            return 0.5 * amplitude * (1.0 - math.cos(2.0 * math.pi * (t - start) / duration))
        return 0.0

    return scipy.integrate.quad(shape, t0, t0 + T, points=[start, start + duration])[0] / T


def test_flights_of_different_lengths_draw_what_their_single_flights_draw():
    """A vector env's runtime holds flights of different lengths (randomized rockets): an env
    of a shorter flight draws the normals a single flight of its length draws, from the same
    generator, laid out where the compiled step reads them; growing the grid for a longer
    flight keeps every env's draws, measurements and its gust where they were."""
    d = Disturbances(gust_deg=2.0, gust_start_s=1.0, turbulence_deg=1.0, gyro_noise_dps=0.5)
    period = 0.1
    time = np.arange(151) * period
    both = FlightDisturbances(d, 2, time, period)
    both.reset([0, 1], [np.random.default_rng(3), np.random.default_rng(4)], [151, 141])
    both.meas[:, 5] = 7.0  # a measurement made before the grid grows
    longer = np.arange(156) * period
    both.grow(longer)
    for env, (seed, samples) in enumerate([(3, 151), (4, 141)]):
        one = FlightDisturbances(d, 1, time[:samples], period)
        one.reset([0], [np.random.default_rng(seed)])
        n = len(longer)
        np.testing.assert_array_equal(both.normals[env, :samples], one.normals[0, :samples])
        np.testing.assert_array_equal(
            both.normals[env, n : n + 2 * samples], one.normals[0, samples:]
        )
        np.testing.assert_array_equal(both.meas[env, 0], one.meas[0, 0])
        assert both.turbulence[env] == one.turbulence[0]
        assert one.fixed_wind is not None and both.fixed_wind is not None
        np.testing.assert_array_equal(both.fixed_wind[: samples - 1], one.fixed_wind)
    assert both.meas.shape == (2, 156, 4) and (both.meas[:, 5] == 7.0).all()
    assert not both.meas[:, 151:].any()


def test_gust_is_the_period_average_of_the_one_cosine_shape():
    times = np.arange(0.0, 8.0, T)
    got = gust_averages(times, T, 2.0, 5.03, 0.77)
    want = [_gust_oracle(t, 2.0, 5.03, 0.77) for t in times]
    np.testing.assert_allclose(got, want, atol=1e-12)
    long = gust_averages(np.arange(0.0, 20.0, T), T, 3.0, 2.0, 10.0)
    assert long.max() == pytest.approx(3.0, rel=1e-3) and long[:20].max() == 0.0


def test_wind_and_misalignment_match_the_shifted_alpha_reference():
    """A gust and a fin misalignment on a flight with bang-bang flaps against the reference,
    whose aerodynamics see alpha + alpha_w and delta_r + delta_b."""
    d = Disturbances(gust_deg=2.0, gust_start_s=4.0, gust_duration_s=2.0, roll_misalignment_deg=0.5)
    env = _make(disturbances=d)
    actions = _bang()
    _fly(env, actions)
    n = env.n_steps
    wind = np.zeros((n, 2))
    wind[:, 0] = np.radians([_gust_oracle(k * T, 2.0, 4.0, 2.0) for k in range(n)])
    wind[:, 1] = math.radians(0.5)
    ref = reference_flight(env.params, _commands(env), actions[:n], "flap", wind=wind)
    err = np.degrees(np.abs(env.states - ref))
    assert err[:, 2].max() < 0.1 and err[:, 7].max() < 0.05
    # and the wind did something: the same flight without it differs by degrees
    calm = reference_flight(env.params, _commands(env), actions[:n], "flap")
    assert np.degrees(np.abs(calm - ref)[:, 7]).max() > 1.0


def test_misalignment_gives_the_analytic_roll_acceleration():
    """Flaps held at zero: p' = L_delta(t) delta_b + L_p(t) p off the rail, pitch untouched."""
    bias = math.radians(0.3)
    env = _make(disturbances={"roll_misalignment_deg": 0.3})
    _fly(env, [np.zeros(2)])
    profile = env.profile

    def rhs(t, y):
        c = plant.coefficients(NOMINAL, profile, t)
        f = float(c.free)
        return [f * y[1], f * (float(c.l_delta) * bias + float(c.l_p) * y[1])]

    t_eval = np.arange(env.n_steps + 1) * T
    jumps = [0.0, profile.rail_exit_time_s, NOMINAL.burn_time_s, t_eval[-1]]
    y, out = np.zeros(2), []
    for a, b in zip(jumps[:-1], jumps[1:], strict=True):  # the coefficients jump there
        sel = t_eval[(t_eval >= a) & (t_eval < b)]
        sol = scipy.integrate.solve_ivp(
            rhs, (a, b), y, t_eval=np.append(sel, b), rtol=1e-11, atol=1e-13, method="DOP853"
        )
        out.append(sol.y.T[:-1])
        y = sol.y[:, -1]
    want = np.concatenate([*out, y[None]])
    np.testing.assert_allclose(env.states[:, [2, 3]], want, rtol=1e-5, atol=1e-9)
    assert not env.states[:, [4, 5, 6, 7, 8]].any()


def test_turbulence_discretisation_and_statistics():
    rms, tau = math.radians(1.5), 0.4
    phi, q = turbulence_model(rms, tau, T)
    assert phi == pytest.approx(math.exp(-T / tau), rel=1e-12)  # analytic, first order
    assert q == pytest.approx(rms**2 * (1 - phi**2), rel=1e-10)
    env = _make(disturbances={"turbulence_deg": 1.5, "turbulence_time_s": tau})
    series = []
    for seed in range(200):
        env.reset(seed=seed)
        series.append(env._dist.wind_of(0)[:, 0].copy())
    s = np.array(series)
    n_eff = s.size * (1 - phi) / (1 + phi)  # effective sample size of an AR(1) series
    assert s.var() == pytest.approx(rms**2, rel=5 * math.sqrt(2 / n_eff))
    lag1 = np.mean(s[:, 1:] * s[:, :-1]) / s.var()
    assert lag1 == pytest.approx(phi, abs=5 / math.sqrt(n_eff))
    assert abs(s[:, 0].mean()) < 5 * rms / math.sqrt(200)  # stationary from the first sample


# --- gyros and delay -----------------------------------------------------------------------


def test_gyro_bias_drifts_the_measured_angle_linearly():
    env = _make(
        disturbances={"gyro_bias_roll_dps": 2.0, "gyro_bias_pitch_dps": -0.5},
        error_integral=True,
    )
    env.reset(seed=0)
    integral = np.zeros(2)
    for k in range(1, 60):
        obs = env.step(np.array([0.3, -0.2]))[0]
        roll, pitch, p, q = env._sensed()
        x = env._x
        # the error integrals integrate the measured error
        integral += T * (env._cmd[k] - np.array([roll, pitch])) / np.radians([90.0, 10.0])
        np.testing.assert_allclose(obs[10:], np.clip(integral, -100, 100), rtol=1e-6, atol=1e-6)
        assert roll - x[2] == pytest.approx(math.radians(2.0) * k * T, rel=1e-12)
        assert pitch - x[7] == pytest.approx(math.radians(-0.5) * k * T, rel=1e-12)
        assert p - x[3] == pytest.approx(math.radians(2.0), rel=1e-12)
        assert q - x[8] == pytest.approx(math.radians(-0.5), rel=1e-12)


def test_gyro_noise_is_white_with_its_deviation_and_integrates_to_a_random_walk():
    sigma = math.radians(0.8)
    env = _make(disturbances={"gyro_noise_dps": 0.8})
    rate_err, walk = [], []
    for seed in range(40):
        env.reset(seed=seed)
        rate_err.append(env._dist.gyro_of(0)[:, 2:])
        walk.append(env._dist.gyro_of(0)[-1, :2])
        e = env._dist.gyro_of(0)
        np.testing.assert_allclose(e[1:, :2], T * np.cumsum(e[:-1, 2:], axis=0), atol=1e-15)
    r = np.concatenate(rate_err)
    assert r.std() == pytest.approx(sigma, rel=5 / math.sqrt(2 * r.size))
    assert abs(np.corrcoef(r[1:, 0], r[:-1, 0])[0, 1]) < 5 / math.sqrt(r.shape[0])


@pytest.mark.parametrize("mode", ["flap", "gain"])
def test_delay_shifts_the_measurements_by_whole_steps(mode):
    d = 3
    actions = _bang()
    if mode == "flap":  # the flight does not depend on the observations
        env = _make(disturbances={"delay_steps": d})
        obs, _, _ = _fly(env, actions)
        plain = _make()
        obs0, _, _ = _fly(plain, actions)
        np.testing.assert_array_equal(obs[d:, 2:4], obs0[:-d, 2:4])
        np.testing.assert_array_equal(obs[:d, 2:4], np.repeat(obs0[:1, 2:4], d, axis=0))
        cmd = _commands(env)
        want = (cmd[d:, 0] - env.states[:-d, 2]) / math.radians(90.0)
        np.testing.assert_allclose(obs[d:, 0], want.astype(np.float32), rtol=1e-6, atol=1e-7)
    else:  # the loop's error uses the delayed angle: it equals a loop fed by hand
        env = _make(action_mode="gain", disturbances={"delay_steps": d})
        env.reset(seed=0)
        lead = rocket_env.LeadFilter(T)
        for k in range(40):
            x_then = env.states[max(k - d, 0)]
            error = env._cmd[k] - x_then[[2, 7]]
            drive = 10.0 * (actions[k] + 1.0) * lead.step(error)
            x_next = periods.advance(env._x, drive, env._table, k, LIM)
            env.step(actions[k])
            np.testing.assert_array_equal(env._x, x_next)


# --- servos and mixing ---------------------------------------------------------------------


def test_exact_servo_solution_equals_the_matrix_exponential():
    for c0, c1 in ((40.0, 10.0), (40.0, 2.0 * math.sqrt(40.0)), (10.0, 30.0)):
        tau = np.linspace(0.0, 0.3, 7)
        m = np.array([[0.0, 1.0], [-c0, -c1]])
        for t in tau:
            d, r = rate_limit.free_servo(0.05, -0.3, 2.0, c0, c1, float(t))
            z = scipy.linalg.expm(m * t) @ np.array([0.05 - 2.0 / c0, -0.3])
            assert d == pytest.approx(z[0] + 2.0 / c0, abs=1e-12)
            assert r == pytest.approx(z[1], abs=1e-11)


def _servo_reference(d, r, e, duration, rate, h=2e-5, c0=40.0, c1=10.0):
    """One servo by RK4 at 20 us, its rate clipped and its deflection stopped each step."""
    for _ in range(round(duration / h)):

        def f(d, r):
            acc = e - c1 * r - c0 * d
            if abs(r) >= rate and math.copysign(1.0, r) * acc > 0:
                acc = 0.0
            return r, acc

        k1 = f(d, r)
        k2 = f(d + h / 2 * k1[0], r + h / 2 * k1[1])
        k3 = f(d + h / 2 * k2[0], r + h / 2 * k2[1])
        k4 = f(d + h * k3[0], r + h * k3[1])
        d += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        r = max(-rate, min(rate, r + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])))
        if abs(d) > LIM:
            d = math.copysign(LIM, d)
            r = 0.0 if d * r > 0 else r
    return d, r


def test_servo_path_matches_a_fine_clipped_reference():
    """Releases from the rate limit, stops on the deflection limit, and back."""
    rate = math.radians(40.0)
    d, r = 0.0, 0.0
    for e in (3 * 40 * LIM, 3 * 40 * LIM, 40 * LIM * 0.2, -5 * 40 * LIM, 0.0, 40 * LIM):
        path = rate_limit.servo_path(d, r, e, 40.0, 10.0, LIM, rate, T)
        got = rate_limit.servo_state(path, T, e, 40.0, 10.0)
        want = _servo_reference(d, r, e, T, rate)
        assert got[0] == pytest.approx(want[0], abs=2e-6)
        assert got[1] == pytest.approx(want[1], abs=2e-4)
        fine = np.array(
            [rate_limit.servo_state(path, t, e, 40.0, 10.0) for t in np.linspace(0, T, 201)]
        )
        assert np.abs(fine[:, 1]).max() <= rate * (1 + 1e-12)
        assert np.abs(fine[:, 0]).max() <= LIM * (1 + 1e-12)
        d, r = got
    modes = {
        seg[1]
        for e in (3 * 40 * LIM,)
        for seg in rate_limit.servo_path(0, 0, e, 40, 10, LIM, rate, 1)
    }
    assert modes == {rate_limit.SERVO_FREE, rate_limit.SERVO_RATE_HELD, rate_limit.SERVO_STOPPED}


def test_a_servo_leaving_a_limit_meets_the_other_within_the_first_grid_step():
    """A free segment may start on a limit (a flap leaving its stop), where the distance to the
    limits is rounding noise about zero; an event in its first grid step (1.6 ms) is still
    found by bisection, so the rate never runs past its limit."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        c0 = float(rng.choice([40.0, 1e4]))
        c1 = 2.0 * 0.7 * math.sqrt(c0)
        rate = math.radians(float(rng.uniform(1.0, 60.0)))
        side = float(rng.choice([-1.0, 1.0]))
        e = -side * c0 * LIM * float(rng.uniform(0.5, 3.0))  # pulls it off its stop
        path = rate_limit.servo_path(side * LIM, 0.0, e, c0, c1, LIM, rate, T)
        fine = [rate_limit.servo_state(path, t, e, c0, c1) for t in np.linspace(0.0, T, 801)]
        assert max(abs(r) for _, r in fine) <= rate * (1 + 1e-9)
        assert max(abs(d) for d, _ in fine) <= LIM * (1 + 1e-12)


def test_rate_limited_flight_matches_the_reference():
    """The thesis's loop (gain mode, Table 7.2) with a 20 deg/s servo: the limit binds on one
    sample in nine, and the flight stays within the small-angle model's reach."""
    rate = math.radians(20.0)
    env = _make(action_mode="gain", disturbances={"servo_rate_limit_dps": 20.0})
    actions = SCHEDULES["thesis-7.2"].sample(np.arange(150) * T) / 10.0 - 1.0
    _fly(env, actions)
    rates = np.abs(env.states[:, [1, 5]])
    assert rates.max() <= rate * (1 + 1e-12)
    assert np.mean(np.isclose(rates, rate)) > 0.05  # the limit binds
    ref = reference_flight(env.params, _commands(env), actions, "gain", rate_limit=rate)
    err = np.degrees(np.abs(env.states - ref))
    assert err[:, 2].max() < 0.1 and err[:, 7].max() < 0.05
    assert err[:, [0, 4]].max() < 1e-3


def test_deadband_keeps_the_command_until_it_moves_past_the_band():
    band = 1.0  # deg; action changes of 0.05 are 0.5 deg
    small = [np.array([0.5, -0.3]) + 0.05 * math.sin(k) for k in range(150)]
    held = _fly(_make(disturbances={"servo_deadband_deg": band}), small)
    const = _fly(_make(), [np.array([0.5, -0.3])])
    assert np.array_equal(held[0], const[0])
    # a move past the band is taken, in full
    jump = [np.array([0.5, -0.3])] * 20 + [np.array([0.62, -0.3])] * 130
    a = _make(disturbances={"servo_deadband_deg": band})
    b = _make()
    assert np.array_equal(_fly(a, jump)[0], _fly(b, jump)[0])


def _servo_l1_norm():
    """L1 norm of the unit-DC-gain servo's impulse response (python-control)."""
    c0 = NOMINAL.servo_stiffness_per_s2
    t = np.linspace(0.0, 5.0, 50001)
    resp = control.impulse_response(c0 * linear.servo_tf(), t)
    return float(np.trapezoid(np.abs(np.squeeze(resp.outputs)), t))


@pytest.mark.parametrize("mode", ["flap", "gain"])
def test_fin_mixing_keeps_each_fin_within_the_limit(mode):
    bound = _servo_l1_norm() * LIM
    assert 1.0 < bound / LIM < 1.05
    env = _make(action_mode=mode, disturbances={"fin_mixing": True})
    _fly(env, np.repeat(_bang(15, seed=3), 10, axis=0))  # held for 1 s: the servos settle
    fins = np.abs(env.states[:, 0]) + np.abs(env.states[:, 4])
    assert fins.max() <= bound * (1 + 1e-9)
    assert fins.max() > 0.9 * LIM  # the commands do reach the diamond's edge
    # pitch has priority: a full pitch command leaves no roll
    env = _make(disturbances={"fin_mixing": True})
    _fly(env, [np.array([1.0, 1.0])])
    assert np.abs(env.states[:, 0]).max() == 0.0 and env.states[-1, 4] == pytest.approx(LIM)


@pytest.mark.parametrize("channel", ["roll", "pitch"])
def test_fin_mixing_leaves_the_other_channel_only_what_a_stuck_flap_does_not_take(channel):
    """A stuck flap's channel keeps its share of the four fins: the other channel is allocated
    the room left, so the fins stay in the diamond (up to the servo's overshoot)."""
    bound = _servo_l1_norm() * LIM
    onset = 2.0
    fault = Fault("stuck", channel, onset)
    # 0.6 of the limit on the channel that sticks, then the other channel at full command
    first = np.array([0.6, 0.0]) if channel == "roll" else np.array([0.0, 0.6])
    k_on = round(onset / T)
    actions = [first] * k_on + [np.ones(2) - first / 0.6] * 150
    env = _make(disturbances={"fin_mixing": True}, fault=fault)
    _fly(env, actions)
    stuck = env.states[k_on, 0 if channel == "roll" else 4]
    assert abs(stuck) > 0.5 * LIM  # it stuck well off centre
    fins = np.abs(env.states[k_on:, 0]) + np.abs(env.states[k_on:, 4])
    assert fins.max() <= bound * (1 + 1e-9)
    other = env.states[k_on:, 4 if channel == "roll" else 0]
    assert np.abs(other).max() > 0.9 * (LIM - abs(stuck))  # and it gets the room that is left


# --- faults --------------------------------------------------------------------------------


@pytest.mark.parametrize(("channel", "onset"), [("roll", 2.0), ("pitch", 6.0)])
def test_stuck_flap_stays_exactly_where_it_stuck(channel, onset):
    fault = Fault("stuck", channel, onset)
    env = _make(action_mode="gain", fault=fault)
    _fly(env, _bang())
    i = 0 if channel == "roll" else 4
    k_on = round(onset / T)
    free = _make(action_mode="gain")
    _fly(free, _bang())
    np.testing.assert_array_equal(env.states[: k_on + 1], free.states[: k_on + 1])
    assert env.states[k_on, i] != 0.0
    assert np.all(env.states[k_on:, i] == env.states[k_on, i])
    assert np.all(env.states[k_on + 1 :, i + 1] == 0.0)


def test_weak_flap_is_a_params_change_from_onset():
    fault = Fault("weak", "pitch", 5.0, 0.4)
    weak = NOMINAL.replace(cm_delta=NOMINAL.cm_delta * 0.4, cz_delta=NOMINAL.cz_delta * 0.4)
    actions = _bang()
    env = _make(fault=fault)
    _fly(env, actions)
    nominal = _make()
    _fly(nominal, actions)
    k_on = 50
    np.testing.assert_array_equal(env.states[: k_on + 1], nominal.states[: k_on + 1])
    other = _make(params=weak)  # the weak rocket, started from the state at the onset
    other.reset(seed=0)
    other._x, other._k = env.states[k_on].copy(), k_on
    for k in range(k_on, env.n_steps):
        other.step(actions[k])
    np.testing.assert_allclose(other._x, env.states[-1], rtol=0, atol=1e-15)
    assert not np.allclose(env.states[-1], nominal.states[-1])
    # a weak roll flap from launch is the params change, bit for bit
    roll = _fly(_make(fault=Fault("weak", "roll", 0.0, 0.5)), actions)
    changed = _fly(_make(cl_delta=NOMINAL.cl_delta * 0.5), actions)
    assert np.array_equal(roll[0], changed[0])


def test_slow_servo_follows_the_slowed_transfer_function():
    s = 0.5
    env = _make(fault=Fault("slow", "pitch", 0.0, s))
    _fly(env, [np.array([0.2, 0.6])])
    c0, c1 = NOMINAL.servo_stiffness_per_s2, NOMINAL.servo_damping_per_s
    slowed = control.tf([s * s * c0], [1.0, s * c1, s * s * c0])
    t = np.arange(env.n_steps + 1) * T
    want = 0.6 * LIM * np.squeeze(control.step_response(slowed, t).outputs)
    np.testing.assert_allclose(env.states[:, 4], want, atol=1e-7)
    fast = 0.2 * LIM * np.squeeze(control.step_response(c0 * linear.servo_tf(), t).outputs)
    np.testing.assert_allclose(env.states[:, 0], fast, atol=1e-7)  # the roll servo as it was


def test_named_faults_fly_and_start_at_burnout():
    for name, fault in FAULTS.items():
        assert fault.onset_s == pytest.approx(3.17) and fault.name == name
        env = gym.make("RocketAttitude-v0", fault=name)
        obs, rewards, info = _fly(env.unwrapped, _bang())
        assert np.isfinite(obs).all() and np.isfinite(rewards).all()
        assert env.unwrapped._fault_k == 32  # the first control instant after 3.17 s


# --- bad input -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"disturbances": {"gust": 1.0}}, TypeError, "gust"),
        (
            {"disturbances": {"gust_deg": 12.0}},
            ValueError,
            r"gust_deg=12.0 is outside the allowed range \[-10.0, 10.0\] \(deg\)",
        ),
        ({"disturbances": {"gyro_noise_dps": float("nan")}}, ValueError, "gyro_noise_dps=nan"),
        (
            {"disturbances": {"delay_steps": 11}},
            ValueError,
            r"delay_steps=11 is outside the allowed range \[0, 10\] \(control steps\)",
        ),
        ({"disturbances": {"delay_steps": 2.0}}, ValueError, "delay_steps=2.0"),
        ({"disturbances": {"fin_mixing": 1}}, ValueError, "fin_mixing=1 must be a bool"),
        ({"disturbances": 3}, ValueError, "disturbances=3 must be"),
        ({"fault": "stuck-flap"}, ValueError, r"fault='stuck-flap' is not one of"),
        ({"fault": {"kind": "stuck", "channel": "roll", "when": 1}}, TypeError, "when"),
        ({"fault": {"kind": "jammed", "channel": "roll"}}, ValueError, "kind='jammed'"),
        ({"fault": {"kind": "weak", "channel": "yaw"}}, ValueError, "channel='yaw'"),
        ({"fault": {"kind": "stuck", "channel": "roll", "factor": 0.5}}, ValueError, "factor 0"),
        ({"fault": {"kind": "slow", "channel": "roll"}}, ValueError, "use kind='stuck'"),
        (
            {"fault": {"kind": "weak", "channel": "roll", "onset_s": -1.0}},
            ValueError,
            r"onset_s=-1.0 is outside the allowed range \[0.0, 60.0\] \(s\)",
        ),
        ({"fault": 1.0}, ValueError, "fault=1.0 must be"),
    ],
)
def test_bad_options_raise_naming_them(kwargs, error, match):
    with pytest.raises(error, match=match):
        gym.make("RocketAttitude-v0", **kwargs)


# --- properties ----------------------------------------------------------------------------


@st.composite
def options(draw: st.DrawFn) -> dict:
    d = {}
    for name, (low, high) in (
        ("gust_deg", (-10.0, 10.0)),
        ("gust_start_s", (0.0, 16.0)),
        ("gust_duration_s", (0.01, 10.0)),
        ("turbulence_deg", (0.0, 5.0)),
        ("turbulence_time_s", (0.01, 100.0)),
        ("roll_misalignment_deg", (-2.0, 2.0)),
        ("gyro_bias_roll_dps", (-10.0, 10.0)),
        ("gyro_bias_pitch_dps", (-10.0, 10.0)),
        ("gyro_noise_dps", (0.0, 10.0)),
        ("servo_deadband_deg", (0.0, 5.0)),
    ):
        if draw(st.booleans()):
            d[name] = draw(st.floats(low, high))
    if draw(st.booleans()):
        d["delay_steps"] = draw(st.integers(0, 10))
    if draw(st.booleans()):
        d["servo_rate_limit_dps"] = draw(st.floats(1.0, 10_000.0))
    d["fin_mixing"] = draw(st.booleans())
    fault = draw(st.none() | st.sampled_from(sorted(FAULTS)))
    return {"disturbances": d, "fault": fault}


actions_st = st.one_of(
    st.lists(st.tuples(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6)), min_size=1, max_size=20),
    st.sampled_from([[(1.0, 1.0), (-1.0, -1.0)], [(1.0, -1.0)], [(-1.0, 1.0), (1.0, -1.0)]]),
)


FLIGHTS = {
    "opts": options(),
    "actions": actions_st,
    "mode": st.sampled_from(["flap", "gain"]),
    "seed": st.integers(0, 2**31),
}


def _check_flight(opts, actions, mode, seed):
    """No NaN or inf anywhere, the flaps within their limit, metrics finite or not settled."""
    env = _make(action_mode=mode, error_integral=seed % 2 == 0, **opts)
    obs, rewards, info = _fly(env, [np.array(a) for a in actions], seed)
    assert np.isfinite(obs).all() and np.isfinite(rewards).all()
    assert np.isfinite(env.states).all()
    assert np.abs(env.states[:, [0, 4]]).max() <= LIM * (1 + 1e-12)
    for key, value in info.items():
        if key == "lost_control_time_s":  # None while control is kept, else a flight time
            assert value is None or 0.0 < value <= info["time_s"], value
        elif key != "metrics":
            assert math.isfinite(value), key
    for window in info["metrics"].values():
        for key, value in window.items():
            if key == "settling_time_s" and not window["settled"]:
                assert value is None
            elif not isinstance(value, bool):
                assert value is not None and math.isfinite(value), key


# Actions far outside the box are drawn on purpose: the env's warning about them is expected.
_FAR_OUTSIDE = "ignore:gain-mode action far outside the box"


@pytest.mark.filterwarnings(_FAR_OUTSIDE)
@settings(max_examples=30, deadline=None, database=None)
@given(**FLIGHTS)
def test_any_options_and_actions_stay_finite_and_within_the_flap_limit(opts, actions, mode, seed):
    _check_flight(opts, actions, mode, seed)


@pytest.mark.slow
@pytest.mark.filterwarnings(_FAR_OUTSIDE)
@settings(max_examples=300, deadline=None, database=None)
@given(**FLIGHTS)
def test_many_options_and_actions_stay_finite_and_within_the_flap_limit(opts, actions, mode, seed):
    _check_flight(opts, actions, mode, seed)


# --- seeding -------------------------------------------------------------------------------

_OPTIONS = (
    "dict(disturbances=dict(turbulence_deg=1.0, gyro_noise_dps=0.5, gyro_bias_roll_dps=0.2, "
    "delay_steps=1, gust_deg=1.0, servo_rate_limit_dps=60.0), fault='slow-pitch-servo', "
    "randomize=True, action_mode='gain')"
)
_FRESH = f"""
import hashlib, numpy as np, gymnasium as gym, rocket_env
env = gym.make("RocketAttitude-v0", **{_OPTIONS})
obs, info = env.reset(seed=21)
rng = np.random.default_rng(21)
h = hashlib.sha256(obs.tobytes())
for _ in range(200):
    obs, r, term, trunc, _ = env.step(rng.uniform(-1, 1, 2))
    h.update(obs.tobytes()); h.update(np.float64(r).tobytes())
    if term or trunc:
        break
print(h.hexdigest())
"""


def _digest(seed: int) -> str:
    namespace: dict = {}
    code = _FRESH.replace("seed=21", f"seed={seed}")
    exec(code.replace("print(h.hexdigest())", "digest = h.hexdigest()"), namespace)
    return namespace["digest"]


def test_same_seed_same_disturbed_flight_in_a_fresh_process():
    digest = _digest(21)
    assert fresh_python(_FRESH) == [digest]
    assert _digest(22) != digest  # another seed, another flight
