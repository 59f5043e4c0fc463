"""The compiled integrator and env step (``rocket_env._kernel``) against their references:
``plant.rk4_step`` piece by piece for a control period, the step's Python oracle
(``tests/python_step.py``) for the compiled step; and the errors its bad input gets."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
from fresh import fresh_python
from python_step import python_env

import rocket_env._kernel as _kernel
from rocket_env import FlightProfile, RocketParams, evaluation_flights, periods, plant
from rocket_env.env import FlightMetrics, RocketAttitudeEnv
from rocket_env.flights import DirectFlights, direct_flights
from rocket_env.vector import RocketAttitudeVectorEnv

LIM = RocketParams().flap_limit_rad


def _reference(x, drive, table, k, lim, w=None):
    """Period ``k`` by ``plant.rk4_step`` over its pieces (the stop split in Python)."""
    for j in range(table.first[k], table.first[k + 1]):
        a = table.a[j]
        x = plant.rk4_step(x, drive, a[0], a[1], a[2], float(table.h[j]), lim, w)
    return x


@pytest.mark.parametrize("disturbed", [False, True], ids=["plain", "disturbance"])
def test_compiled_periods_match_rk4_step_piece_by_piece(disturbed):
    """States on, near and far from the stops, drives that hold, cross and release them, at
    periods on the rail, through burnout (a split period) and in the coast: every way a
    period is integrated (composed map, held flap, pieces with the split) against the
    reference, and the stop holds exactly."""
    p = RocketParams(burn_time_s=3.175)
    table = periods.step_table(
        p, FlightProfile.cached(p), 0.1, 150, 10, disturbance_inputs=disturbed
    )
    rng = np.random.default_rng(7)
    seen_on_stop = 0
    for trial in range(300):
        k = int(rng.choice([0, 2, 31, 32, 60, 100, 149]))
        x = rng.normal(0.0, 0.02, plant.N_STATES)
        for i in plant.FLAPS:
            x[i] = rng.choice([rng.uniform(-LIM, LIM), LIM, -LIM, 0.97 * LIM])
            if abs(x[i]) == LIM and trial % 2:
                x[i + 1] = 0.0
        drive = rng.choice([0.3, 1.0, 3.0]) * rng.uniform(-40.0, 40.0, 2) * LIM
        w = rng.normal(0.0, 0.02, 2) if disturbed else None
        got = periods.advance(x, drive, table, k, LIM, w)
        want = _reference(x, drive, table, k, LIM, w)
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-13)
        assert np.abs(got[list(plant.FLAPS)]).max() <= LIM
        seen_on_stop += int(np.any(np.abs(got[list(plant.FLAPS)]) == LIM))
    assert seen_on_stop > 20


def test_a_batch_is_each_state_alone_bit_for_bit():
    p = RocketParams()
    table = periods.step_table(p, FlightProfile.cached(p), 0.1, 150, 10)
    rng = np.random.default_rng(2)
    x = rng.normal(0.0, 0.05, (40, plant.N_STATES))
    x[:, 0] = np.clip(x[:, 0], -LIM, LIM)
    drive = rng.uniform(-60.0, 60.0, (40, 2)) * LIM
    k = rng.integers(0, 150, 40)
    batch = periods.advance_batch(x, drive, table, k, LIM)
    alone = np.stack([periods.advance(x[i], drive[i], table, int(k[i]), LIM) for i in range(40)])
    np.testing.assert_array_equal(batch, alone)
    assert table.kernel.advance(x, drive, k, LIM)[1] is None  # the table holds every piece


@pytest.mark.parametrize(
    "mode", ["flap", "gain", "gain-tustin", "gain-continuous"], ids=lambda m: m
)
@pytest.mark.parametrize("integral", [False, True], ids=["", "integral"])
def test_compiled_env_step_is_the_python_step_bit_for_bit(mode, integral):
    """The nominal env's compiled step against the step's Python oracle on the same flight:
    observations, rewards (band term on), infos, ends, states and metrics identical; actions as
    float32, float64, lists and out of the box; in gain mode with each lead realisation."""
    mode, _, lead = mode.partition("-")
    kw = {"action_mode": mode, "error_integral": integral, "reward_weights": {"band": 0.5}}
    if lead:
        kw["lead_realization"] = lead
    fast, slow = RocketAttitudeEnv(**kw), python_env(RocketAttitudeEnv(**kw))
    rng = np.random.default_rng(0)
    for seed in (1, 2):
        a0, _ = fast.reset(seed=seed)
        b0, _ = slow.reset(seed=seed)
        np.testing.assert_array_equal(a0, b0)
        for t in range(fast.n_steps):
            action = rng.uniform(-1.5, 1.5, 2)
            act = [action.astype(np.float32), action, list(action)][t % 3]
            a, b = fast.step(act), slow.step(act)
            np.testing.assert_array_equal(a[0], b[0])
            assert a[0].dtype == b[0].dtype == np.float32
            assert a[1:4] == b[1:4] and type(a[1]) is float
            assert {k: v for k, v in a[4].items() if k != "metrics"} == {
                k: v for k, v in b[4].items() if k != "metrics"
            }
        assert a[2] and dict(a[4]["metrics"]) == dict(b[4]["metrics"])
        np.testing.assert_array_equal(fast.states, slow.states)
    with pytest.raises(RuntimeError, match="episode ended"):
        fast.step(np.zeros(2))


def test_compiled_env_step_rejects_bad_actions_with_the_envs_messages():
    env = RocketAttitudeEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([0.0, np.nan], dtype=np.float32))
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        env.step(np.zeros((1, 2)))
    with pytest.raises(ValueError, match="could not convert|finite|shape"):
        env.step(["a", "b"])
    assert env._k == 0 and not env._x.any()  # nothing was stepped


def test_flight_metrics_info_is_read_when_asked_and_kept_over_a_reset():
    env = RocketAttitudeEnv()
    env.reset(seed=0)
    for _ in range(env.n_steps):
        out = env.step(np.full(2, 0.3, dtype=np.float32))
    m = out[4]["metrics"]
    assert isinstance(m, FlightMetrics) and m._values is None  # not computed at the step
    want = {name: w.as_dict() for name, w in env.flight_metrics().items()}
    env.reset(seed=1)
    env.step(np.zeros(2))
    assert dict(m) == want and set(m) == {"roll", "pitch_up", "pitch_return"}
    assert json.loads(json.dumps(dict(m))) == json.loads(json.dumps(want))
    assert dict(pickle.loads(pickle.dumps(m))) == want


def _maps_only(table, **changes):
    """A kernel table of ``table``'s composed maps only (no pieces), with ``changes``."""
    args = {
        "phi": table.phi,
        "gamma": table.gamma,
        "uniform": table.uniform,
        "servo": table.servo,
        "servo_clear": table.servo_clear,
        "c0": table.servo_c0,
        "c1": table.servo_c1,
        "accel_bound": table.servo_accel_bound,
    }
    return _kernel.Table(**{**args, **changes})


def test_kernel_table_and_advance_name_their_bad_input():
    p = RocketParams()
    table = periods.step_table(p, FlightProfile.cached(p), 0.1, 20, 10)
    kern = table.kernel
    with pytest.raises(ValueError, match="x must have shape"):
        kern.advance(np.zeros((2, 8)), np.zeros((2, 2)), 0, LIM)
    with pytest.raises(ValueError, match="drive must have shape"):
        kern.advance(np.zeros((2, 9)), np.zeros((3, 2)), 0, LIM)
    with pytest.raises(IndexError, match="control period 20 outside"):
        kern.advance(np.zeros((1, 9)), np.zeros((1, 2)), 20, LIM)
    with pytest.raises(IndexError, match="control period -1 outside"):
        kern.advance(np.zeros((2, 9)), np.zeros((2, 2)), np.array([0, -1]), LIM)
    with pytest.raises(ValueError, match="disturbance_inputs"):
        periods.advance(np.zeros(9), np.zeros(2), table, 0, LIM, np.zeros(2))
    with pytest.raises(ValueError, match="phi has dimension 1"):
        _maps_only(table, phi=np.zeros((3, 8, 9)))
    with pytest.raises(ValueError, match="differ in length"):
        _maps_only(table, gamma=table.gamma[:3])
    bad_first = table.first.copy()
    bad_first[3] = 10**6
    pieces = {"h": table.h, "a": table.a, "piece_phi": table.piece_phi}
    with pytest.raises(ValueError, match="first must index the pieces"):
        _maps_only(table, first=bad_first, piece_gamma=table.piece_gamma, **pieces)
    # A table of composed maps only reports the states that need pieces.
    maps_only = _maps_only(table)
    x = np.zeros((2, 9))
    x[1, 0], x[1, 1] = 0.9 * LIM, 1.0  # running onto its stop
    drive = np.array([[0.0, 0.0], [60.0 * LIM, 0.0]])
    out, need = maps_only.advance(x, drive, 10, LIM)
    assert need.tolist() == [False, True] and not out[1].any()
    np.testing.assert_array_equal(out[0], periods.advance(x[0], drive[0], table, 10, LIM))


def test_byte_swapped_and_strided_actions_are_read_as_their_values():
    fast, slow = RocketAttitudeEnv(), python_env(RocketAttitudeEnv())
    fast.reset(seed=0)
    slow.reset(seed=0)
    wide = np.array([[0.5, 9.0], [-0.25, 9.0]])
    for action in (np.array([0.5, -0.25], ">f8"), wide[:, 0], np.array([0.5, -0.25], "<f4")):
        np.testing.assert_array_equal(fast.step(action)[0], slow.step(action)[0])
    np.testing.assert_array_equal(fast._x, slow._x)


def test_compiled_objects_refuse_a_second_init_and_uninitialised_use():
    env = RocketAttitudeEnv()
    with pytest.raises(TypeError, match="initialised once"):
        env._flight.__init__(("bad",), 1, 2, 3, 4, 5)
    with pytest.raises(TypeError, match="initialised once"):
        env._table.kernel.__init__(*[None] * 8)
    with pytest.raises(ValueError, match="not initialised"):
        _kernel.Flight.__new__(_kernel.Flight).step(np.zeros(2))
    with pytest.raises(ValueError, match="not initialised"):
        _kernel.Batch.__new__(_kernel.Batch).step(np.zeros((1, 2)))
    with pytest.raises(ValueError, match="not initialised"):
        _kernel.Table.__new__(_kernel.Table).advance(np.zeros((1, 9)), np.zeros((1, 2)), 0, LIM)
    env.reset(seed=0)
    assert env.step(np.zeros(2))[4]["time_s"] == pytest.approx(0.1)


def test_an_env_pickles_and_deep_copies_mid_flight_and_flies_on_alone():
    import copy

    import gymnasium as gym

    env = gym.make("RocketAttitude-v0", action_mode="gain", error_integral=True)
    env.reset(seed=0)
    action = np.array([0.2, -0.1], dtype=np.float32)
    for _ in range(40):
        env.step(action)
    twins = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    assert [t.unwrapped._k for t in twins] == [40, 40]
    for _ in range(5):
        want = env.step(action)
        for twin in twins:
            got = twin.step(action)
            np.testing.assert_array_equal(got[0], want[0])
            assert got[1] == want[1]
    assert [t.unwrapped._k for t in twins] == [45, 45] and env.unwrapped._k == 45
    twins[0].reset(seed=3)  # a twin's reset leaves the original where it is
    assert env.unwrapped._k == 45 and env.unwrapped._x.any()
    venv = RocketAttitudeVectorEnv(2, randomize=True)
    venv.reset(seed=1)
    venv.step(np.zeros((2, 2)))
    twin = pickle.loads(pickle.dumps(venv))
    np.testing.assert_array_equal(twin.step(np.ones((2, 2)))[0], venv.step(np.ones((2, 2)))[0])


def test_a_randomized_vector_env_is_freed():
    import gc
    import weakref

    venv = RocketAttitudeVectorEnv(4, randomize=True)
    venv.reset(seed=0)
    venv.step(np.ones((4, 2)))
    ref = weakref.ref(venv)
    del venv
    gc.collect()
    assert ref() is None


@pytest.mark.parametrize(
    "kwargs",
    [
        {"action_mode": "flap"},
        {"action_mode": "gain"},
        {"action_mode": "flap", "error_integral": True, "reward_weights": {"band": 0.5}},
    ],
    ids=["flap", "gain", "flap-integral-band"],
)
@pytest.mark.filterwarnings("ignore:gain-mode action far outside the box")  # clipping tested
def test_a_batch_steps_each_env_as_its_own_flight_bit_for_bit(kwargs):
    """The vector env's step runs its envs in runs of one row, lane by lane (``Batch``): out
    of step envs (runs of every length, more envs than a run holds), states on, near and far
    from the stops, the rail period that goes piece by piece, some envs not live; each env
    against its own ``Flight`` (the single env's compiled step), to the bit."""
    from rocket_env.env import step_spec
    from rocket_env.flights import INFO_KEYS

    env = RocketAttitudeEnv(**kwargs)
    t = env._tables
    spec = step_spec(t.table.kernel, t.cmd, t.obs_offset, t.info_table, env)
    n, rng = 300, np.random.default_rng(11)
    k = np.repeat(rng.integers(0, 6, 40), rng.integers(1, 16, 40))[:n].astype(np.int64)
    k = np.concatenate([k, np.full(n - len(k), 2, dtype=np.int64)])
    x = rng.normal(0.0, 0.02, (plant.N_STATES, n))
    for i in plant.FLAPS:
        x[i] = rng.choice([LIM, -LIM, 0.97 * LIM, 0.0], n) * rng.choice([1.0, 0.3], n)
        x[i + 1] = np.where(np.abs(x[i]) == LIM, 0.0, x[i + 1])
    memory = [rng.normal(0.0, 0.01, (n, 2)) for _ in range(3)]  # e_prev, y_prev, integral
    steps = np.zeros(n, dtype=np.int64)
    batch = _kernel.Batch(spec, x, k, steps, *memory, -1)
    flights = []
    for i in range(n):
        one = [x[:, i].copy(), *(m[i].copy() for m in memory)]
        flight = _kernel.Flight(spec, *one, np.zeros((t.cmd.shape[0], plant.N_STATES)))
        flight.k = int(k[i])
        flights.append((flight, one))
    live = rng.random(n) < 0.9
    hit = 0
    for step in range(6):
        actions = rng.choice([0.3, 3.0], (n, 2)) * rng.uniform(-1.0, 1.0, (n, 2))  # clipped
        mask = live if step % 2 else None
        obs, reward, terminated, truncated, values, ended = batch.step(actions, mask)
        assert ended == int(np.sum(terminated | truncated))
        for i, (flight, one) in enumerate(flights):
            if mask is not None and not mask[i]:
                assert reward[i] == 0.0 and not terminated[i]
            else:
                o, r, te, _, info = flight.step(actions[i])
                assert reward[i] == r and terminated[i] == te
                np.testing.assert_array_equal(obs[i], o)
                for j, key in enumerate(INFO_KEYS):
                    assert values[j][i] == info[key], key
            np.testing.assert_array_equal(x[:, i], one[0])
            for m, mine in zip(memory, one[1:], strict=True):
                np.testing.assert_array_equal(m[i], mine)
            assert k[i] == flight.k
        np.testing.assert_array_equal(obs, batch.observe()[0])
        hit += int(np.sum(np.abs(x[list(plant.FLAPS)]) == LIM))
    assert hit > 10  # flaps held on their stops and run onto them


# --- rockets flown directly (randomized flights) ---------------------------------------------


def _rockets(n: int) -> tuple[list[RocketParams], DirectFlights]:
    from rocket_env.plans import get_plan

    flights = evaluation_flights(n, seed=4) + [RocketParams(burn_time_s=3.175)]
    return flights, direct_flights(flights, get_plan("ramped"), 10)


def test_flight_rows_are_numpys_bit_for_bit():
    """The compiled rows of a flight's tables and its profile's slopes against their NumPy
    versions (tests/python_step.py): many rockets' profiles (of different lengths) read at the
    control times, at times on the profile's grid samples, between them, before it and past
    its end, with commands of both signs."""
    import python_step

    from rocket_env.flights import flight_rows, interp_slopes
    from rocket_env.profile import profile_lanes

    flights, _ = _rockets(24)
    profiles = profile_lanes(flights)
    rng = np.random.default_rng(3)
    dt = profiles.dt
    n = int(profiles.n_grid.max())
    on_grid = dt * np.arange(n + 20)  # through every lane's end and past the longest
    between = np.sort(rng.uniform(-0.5, dt * (n + 5), 400))
    far = np.array([-np.inf, -0.0, 1e17, np.inf, np.nan])  # np.interp's ends, and NaN
    for t in (0.1 * np.arange(170), on_grid, between, np.array([0.0]), np.array([-1.0]), far):
        cmd = rng.normal(0.0, 0.3, (len(t), 2))
        rho = np.array([p.air_density_slug_ft3 for p in flights])
        args = (t, cmd, profiles.altitude_ft, profiles.velocity_fps, profiles.n_grid, dt, rho)
        for got, want in zip(flight_rows(*args), python_step.flight_rows(*args), strict=True):
            np.testing.assert_array_equal(got, want)
    for values in (profiles.velocity_fps, profiles.altitude_ft[:7, :3].copy(), np.zeros((1, 2))):
        got = interp_slopes(values, dt)
        np.testing.assert_array_equal(got, python_step.interp_slopes(values, dt))
    one = (t, cmd[:, :1], profiles.altitude_ft, profiles.velocity_fps, profiles.n_grid, dt, rho)
    with pytest.raises(ValueError, match="cmd must be"):
        flight_rows(*one)
    one = profiles.n_grid.copy()
    one[:] = 1  # one sample: np.interp gives it for any time, NaN included
    args = (far, cmd[: len(far)], profiles.altitude_ft, profiles.velocity_fps, one, dt, rho)
    for got, want in zip(flight_rows(*args), python_step.flight_rows(*args), strict=True):
        np.testing.assert_array_equal(got, want)
    short = profiles.n_grid.copy()
    short[0] = 0
    with pytest.raises(ValueError, match="n_grid outside"):
        flight_rows(t, cmd, profiles.altitude_ft, profiles.velocity_fps, short, dt, rho)
    for bad in (0.0, -dt, np.inf, np.nan):
        with pytest.raises(ValueError, match="dt must be positive and finite"):
            flight_rows(
                t, cmd, profiles.altitude_ft, profiles.velocity_fps, profiles.n_grid, bad, rho
            )
        with pytest.raises(ValueError, match="dt must be positive and finite"):
            interp_slopes(profiles.velocity_fps, bad)


def test_profiles_of_many_rockets_are_appendix_a_bit_for_bit():
    """The compiled integrator, many lanes at once and one alone, against Appendix A's script
    in plain Python floats (tests/reference.py), every sample and the apogee and rail exit."""
    from reference import appendix_a_profile

    from rocket_env.profile import profile_lanes

    flights = [*evaluation_flights(20, seed=1), RocketParams(rail_length_ft=0.0)]
    lanes = profile_lanes(flights)
    for i, p in enumerate(flights):
        alt, vel, apogee, rail = appendix_a_profile(p)
        for profile in (lanes.profile(i), FlightProfile.from_params(p)):
            np.testing.assert_array_equal(profile.altitude_ft, alt)
            np.testing.assert_array_equal(profile.velocity_fps, vel)
            assert (profile.apogee_time_s, profile.rail_exit_time_s) == (apogee, rail)


def test_a_lanes_period_and_servo_speed_are_checked():
    """Rockets.stages, pieces_advance and advance refuse a period past the lane's profile and
    a speed that is not a pair, naming the problem."""
    _, direct = _rockets(2)
    rockets = direct.rockets
    x, drive = np.zeros(plant.N_STATES), np.zeros(2)
    for bad in (10**18, 10**4):
        with pytest.raises(IndexError, match="stages: lane or period out of range"):
            rockets.stages(0, bad)
        with pytest.raises(IndexError, match="pieces_advance: lane or period out of range"):
            rockets.pieces_advance(0, bad, x, drive, LIM)
        with pytest.raises(IndexError, match="advance: lane or period out of range"):
            rockets.advance(0, bad, x[:, None], drive[:, None], LIM)
    with pytest.raises(IndexError, match="stages: lane or period out of range"):
        rockets.stages(0, -1)
    with pytest.raises(IndexError, match="pieces_advance: lane or period out of range"):
        rockets.pieces_advance(0, -1, x, drive, LIM)
    with pytest.raises(ValueError, match="advance: x"):  # a negative period, as before
        rockets.advance(0, -1, x[:, None], drive[:, None], LIM)
    last = int(direct.n_steps.min()) - 1  # the last period of the shorter flight
    assert rockets.advance(0, last, x[:, None], drive[:, None], LIM).shape == (9, 1)
    c0 = RocketParams().servo_stiffness_per_s2  # the lanes' servo
    for speed in ([0.5, 1.0], np.array([0.5, 1.0]), (0.5, 1.0)):  # any pair
        _, a = rockets.stages(0, 3, speed)
        assert np.all(a[:, :, 1, 0] == -c0 * 0.5 * 0.5) and np.all(a[:, :, 5, 4] == -c0)
    for speed in ((0.5,), "ab", 2.0):
        with pytest.raises(TypeError, match="speed must be a pair of floats"):
            rockets.stages(0, 3, speed)


def test_direct_stages_are_the_plants_equations_bit_for_bit():
    """The compiled evaluation of A at every piece's stages (its constants and profile) is
    periods._layout's, itself plant.coefficients and plant.system_matrices: every period of the
    flights, the rail exit's and burnout's split ones included."""
    flights, direct = _rockets(6)
    split = 0
    for lane, p in enumerate(flights):
        profile = FlightProfile.from_params(p)
        for k in range(int(direct.n_steps[lane])):
            _, h, a, _ = periods._layout(p, profile, 0.1, 10, np.array([k]))
            h_c, a_c = direct.rockets.stages(lane, k)
            np.testing.assert_array_equal(h_c, h)
            np.testing.assert_array_equal(a_c, a)
            split += len(h) > 10
    assert split >= len(flights)  # each flight's burnout period at least


@pytest.mark.parametrize(
    ("windy", "speed"),
    [(False, None), (True, None), (True, (1.0, 0.4)), (False, (0.7, 1.0))],
    ids=["still", "wind", "wind-slow-pitch-servo", "slow-roll-servo"],
)
def test_direct_periods_match_rk4_step_and_are_lane_independent(windy, speed):
    """Lanes at one period, on, near and far from the stops, in still air or each in a wind of
    its own (alpha_w, delta_b held over the period), with the nominal servos or a slow one's
    speeds: each lane against plant.rk4_step over its pieces (the reference of a piece, A
    from plant.system_matrices with those speeds), and a lane alone equals the lane in a
    batch, bit for bit; the stop holds exactly."""
    flights, direct = _rockets(40)
    rng = np.random.default_rng(3)
    m = len(flights)
    on_stop = 0
    for k in (0, 3, 31, 60, 140):
        x = rng.normal(0.0, 0.02, (plant.N_STATES, m))
        for i in plant.FLAPS:
            x[i] = rng.choice([LIM, -LIM, 0.9 * LIM, 0.0], m)
        drive = rng.choice([0.5, 3.0], (1, m)) * rng.uniform(-40.0, 40.0, (2, m)) * LIM
        w = np.radians(rng.uniform(-5.0, 5.0, (2, m))) if windy else None
        together = direct.rockets.advance(0, k, x, drive, LIM, w, speed)
        for lane in range(m):
            one = slice(lane, lane + 1)
            alone = direct.rockets.advance(
                lane, k, x[:, one], drive[:, one], LIM, None if w is None else w[:, one], speed
            )
            np.testing.assert_array_equal(alone[:, 0], together[:, lane])
            h, a = direct.rockets.stages(lane, k, speed)
            want = x[:, lane].copy()
            for j in range(len(h)):
                want = plant.rk4_step(
                    want,
                    drive[:, lane],
                    a[j, 0],
                    a[j, 1],
                    a[j, 2],
                    float(h[j]),
                    LIM,
                    None if w is None else w[:, lane],
                )
            np.testing.assert_allclose(together[:, lane], want, rtol=1e-10, atol=1e-13)
        assert np.abs(together[list(plant.FLAPS)]).max() <= LIM
        on_stop += int(np.sum(np.abs(together[list(plant.FLAPS)]) == LIM))
    assert on_stop > 20


def test_a_randomized_flight_matches_the_reference():
    """A randomized rocket, its periods integrated directly, against the 1 ms reference
    integrator: the accuracy tolerances of tests/test_accuracy.py (0.1 deg roll, 0.05 deg
    pitch), random flap actions driving the flaps onto their stops."""
    from reference import reference_flight

    env = RocketAttitudeEnv(randomize=True)
    env.reset(seed=8)
    assert env._direct is not None  # flown directly
    rng = np.random.default_rng(7)
    actions = rng.uniform(-1, 1, (env.n_steps, 2))
    actions[::3] = np.sign(actions[::3])
    for a in actions:
        env.step(a)
    tr = env.trajectory()
    cmd = np.radians(np.stack([tr.roll_cmd_deg, tr.pitch_cmd_deg], -1))
    err = np.degrees(np.abs(env.states - reference_flight(env.params, cmd, actions, "flap")))
    assert err[:, 2].max() < 0.1 and err[:, 7].max() < 0.05


def test_the_compiled_steps_specs_are_read_by_the_names_of_their_typed_classes():
    """The C side's key lists are the fields of ``rocket_env.specs``' classes, every key
    required: a misspelt, extra or missing entry is an error that names it, not a value read
    from the wrong place."""
    from typing import get_type_hints

    from rocket_env.disturbances import disturbed_spec
    from rocket_env.env import step_spec
    from rocket_env.specs import DisturbedSpec, StepSpec

    assert tuple(get_type_hints(StepSpec)) == _kernel.STEP_KEYS
    assert tuple(get_type_hints(DisturbedSpec)) == _kernel.DIST_KEYS
    env = RocketAttitudeEnv(disturbances={"turbulence_deg": 1.0}, fault="stuck-roll-flap")
    env.reset(seed=0)
    spec = step_spec(env._table.kernel, env._cmd, env._obs_offset, env._info_table, env)
    assert set(spec) == set(_kernel.STEP_KEYS)
    buffers = (env._state, env._lead.e_prev, env._lead.y_prev, env._integral, env._states)
    _kernel.Flight(spec, *buffers)  # the spec as built flies
    with pytest.raises(TypeError, match="unknown key 'flap_limt'"):
        _kernel.Flight({**spec, "flap_limt": 1.0}, *buffers)
    for key in ("flap_limit", "lead_a1", "terminate_on_loss"):
        with pytest.raises(ValueError, match=f"spec: the spec has no '{key}'"):
            _kernel.Flight({k: v for k, v in spec.items() if k != key}, *buffers)
    with pytest.raises(TypeError, match="'loss_bounds' must be a tuple of two floats"):
        _kernel.Flight({**spec, "loss_bounds": (1.0,)}, *buffers)
    with pytest.raises(TypeError, match="'obs_bound' must be a float"):
        _kernel.Flight({**spec, "obs_bound": "100"}, *buffers)
    with pytest.raises(TypeError, match="spec must be a dict"):
        _kernel.Flight(tuple(spec.values()), *buffers)
    fault = env._fault_table
    disturbed = disturbed_spec(
        env.disturbances,
        env.fault,
        env._fault_k,
        env.params,
        env._dist,
        fault_kernel=None if fault is None else fault.kernel,
    )
    assert disturbed is not None and set(disturbed) == set(_kernel.DIST_KEYS)
    with pytest.raises(ValueError, match="disturbed: the spec has no 'normals'"):
        _kernel.Flight(
            spec, *buffers, disturbed={k: v for k, v in disturbed.items() if k != "normals"}
        )


def test_constants_known_to_both_sides_come_from_the_compiled_step():
    assert periods.MAX_SUBSTEPS == _kernel.MAX_SUBSTEPS == 1000
    assert (
        plant.N_LANE_CONSTANTS == _kernel.N_CONSTS == len(plant.lane_constants(RocketParams(), 0.3))
    )
    assert periods.STOP_MARGIN_FACTOR == _kernel.STOP_MARGIN_FACTOR
    with pytest.raises(ValueError, match="substeps"):
        RocketAttitudeEnv(substeps=periods.MAX_SUBSTEPS + 1)


def test_the_compiled_continuous_lead_refuses_what_it_cannot_fly():
    """A spec with the continuous lead needs gain mode and a table with its pieces; a Flight
    of it, no rockets flown directly; a Table's advance_lead, a state of 11."""
    from rocket_env.env import step_spec

    env = RocketAttitudeEnv(action_mode="gain", lead_realization="continuous")
    spec = step_spec(env._table.kernel, env._cmd, env._obs_offset, env._info_table, env)
    assert spec["lead_continuous"] and spec["lead_pole"] == (10.0, 20.0)
    buffers = (env._state, env._lead.e_prev, env._lead.y_prev, env._integral, env._states)
    with pytest.raises(ValueError, match="continuous lead needs gain mode"):
        _kernel.Flight({**spec, "gain_mode": False}, *buffers)
    rockets = direct_flights([RocketParams()], env.plan, 10).rockets
    with pytest.raises(ValueError, match="continuous lead flies undisturbed flights"):
        _kernel.Flight(spec, *buffers, rockets)
    loop = ((1.0, 1.0), (-9.8, -19.6), (10.0, 20.0), (0.0, 0.0))
    with pytest.raises(ValueError, match=r"z must have shape \(11,\)"):
        env._table.kernel.advance_lead(np.zeros(9), 0, LIM, *loop)
    with pytest.raises(IndexError, match="control period 999"):
        env._table.kernel.advance_lead(np.zeros(11), 999, LIM, *loop)


def test_compiled_continuous_lead_periods_are_the_python_periods_bit_for_bit():
    """``Table.advance_lead`` against ``tests/python_step.lead_period`` (the same arithmetic
    in plain floats) from states on, near and far from the stops, gains that hold, cross and
    release them, at periods on the rail, through burnout (a split period) and in the coast;
    the stop holds exactly."""
    from python_step import lead_period

    p = RocketParams(burn_time_s=3.175)
    table = periods.step_table(p, FlightProfile.cached(p), 0.1, 150, 10)
    rng = np.random.default_rng(11)
    on_stop = 0
    for trial in range(200):
        k = int(rng.choice([0, 2, 31, 32, 60, 100, 149]))
        z = rng.normal(0.0, 0.05, 11)
        for i in plant.FLAPS:
            z[i] = rng.choice([rng.uniform(-LIM, LIM), LIM, -LIM, 0.97 * LIM])
            if abs(z[i]) == LIM and trial % 2:
                z[i + 1] = 0.0
        kg = tuple(rng.uniform(0.0, 20.0, 2) * (4.0, 27.0))
        loop = (kg, (-9.8, -19.6), (10.0, 20.0), tuple(rng.normal(0.0, 0.3, 2)))
        got = table.kernel.advance_lead(z, k, LIM, *loop)
        want = lead_period(z.tolist(), loop, table, k, LIM)
        np.testing.assert_array_equal(got, want)
        assert np.abs(got[list(plant.FLAPS)]).max() <= LIM
        on_stop += int(np.any(np.abs(got[list(plant.FLAPS)]) == LIM))
    assert on_stop > 20


def _bisected(d0, m0, d1, m1):
    """plant._split_at_stop's 40 halvings on the Hermite interpolant, elementwise."""
    lo, hi = np.zeros_like(d0), np.ones_like(d0)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        below = plant._hermite(mid, d0, m0, d1, m1) < 0.0
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return hi


def test_the_stop_crossing_without_bisection_is_the_bisections_to_the_bit():
    """The stop split's crossing found without the 40 halvings (where it vouches for it) is
    the bisection's result bit for bit, on intervals like a flight's and on ones built so
    that the root sits on, beside or between the bisection's grid points (2^-40 apart), near
    the interval's ends, with slopes from steep to nearly flat, and at magnitudes near
    underflow and overflow (where it leaves them to the bisection)."""
    rng = np.random.default_rng(7)
    n = 40_000
    d0 = -rng.exponential(1e-3, n)  # like a flight's: 0.1 deg short of the stop, on
    d1 = rng.exponential(1e-3, n)
    m0, m1 = rng.normal(2e-3, 2e-3, n), rng.normal(2e-3, 2e-3, n)
    cases = [(d0, m0, d1, m1)]
    grid = 2.0**-40
    for offset in (0.0, 1e-9, -1e-9, 0.25, 0.5, -0.25, 1e-3):
        # the root at (k + offset) grid points: d1 so that the interpolant vanishes there
        k = rng.integers(1, 2**40, n).astype(float)
        k[:50], k[50:100] = rng.integers(1, 4, 50), 2.0**40 - rng.integers(1, 4, 50)
        r = (k + offset) * grid
        a0, b0 = rng.uniform(-1.0, -1e-6, n), rng.uniform(0.0, 2.0, n)
        b1 = rng.uniform(0.0, 2.0, n) * rng.choice([1.0, 1e-3, 1e-8], n)
        s2, s3 = r * r, r * r * r
        a1 = -((2 * s3 - 3 * s2 + 1) * a0 + (s3 - 2 * s2 + r) * b0 + (s3 - s2) * b1) / (
            -2 * s3 + 3 * s2
        )
        ok = a1 > 0.0
        cases.append((a0[ok], b0[ok], a1[ok], b1[ok]))
    for scale in (1e-300, 1e-170, 1e150, 1e306):  # near underflow and overflow: bisected
        cases.append(tuple(v * scale for v in cases[0]))
    for a0, b0, a1, b1 in cases:
        fast, slow = _kernel.crossings(np.stack([a0, a1]), np.stack([b0, b1]))
        np.testing.assert_array_equal(slow, _bisected(a0, b0, a1, b1))
        vouched = fast >= 0.0
        np.testing.assert_array_equal(fast[vouched], slow[vouched])
        assert np.all(fast[~vouched] == -1.0)
        scale = np.abs(a0) + np.abs(b0) + np.abs(a1) + np.abs(b1)
        if np.all((scale > 1e-150) & (scale < 1e150)):
            assert vouched.mean() > 0.25, vouched.mean()  # not only the bisection is held
        else:
            assert vouched.mean() < 0.5  # out of its range it bisects
    with pytest.raises(ValueError, match="d\\[0\\] < 0 < d\\[1\\]"):
        _kernel.crossings(np.array([[1e-3], [2e-3]]), np.zeros((2, 1)))


def test_randomized_envs_step_in_a_thread_with_a_small_stack():
    """The compiled step keeps no large buffer on the stack (a randomized rocket's direct
    periods took over 1 MiB, and crashed a thread with macOS's 512 KiB default): randomized
    envs, single and vector, the default and 50 substeps, step in such a thread."""
    code = """
import threading
import gymnasium as gym
import rocket_env

threading.stack_size(512 * 1024)
done = []

def run():
    for kwargs in ({"randomize": True}, {"randomize": True, "substeps": 50}):
        env = gym.make("RocketAttitude-v0", **kwargs)
        env.reset(seed=0)
        for _ in range(20):
            env.step(env.action_space.sample())
        envs = gym.make_vec("RocketAttitude-v0", num_envs=32,
                            vectorization_mode="vector_entry_point", **kwargs)
        envs.reset(seed=0)
        for _ in range(20):
            envs.step(envs.action_space.sample())
    done.append(True)

thread = threading.Thread(target=run)
thread.start()
thread.join()
print(bool(done))
"""
    assert fresh_python(code) == ["True"]
