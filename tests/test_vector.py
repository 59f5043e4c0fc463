"""The native vector env against N single envs (the single env is held to the fine-step
reference by tests/test_accuracy.py), and the batched plant against the single-state one.

Tolerance: states agree to 1e-9 of their scale (``|dx| <= 1e-9 (1 + |x|)``); the two differ
only in the summation order of the same matrix products (about 1e-14 seen).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import rocket_env  # noqa: F401
from rocket_env import FlightProfile, RocketParams, evaluation_flights, periods, plant
from rocket_env.flights import INFO_KEYS
from rocket_env.vector import RocketAttitudeVectorEnv

TOL = 1e-9


def _actions(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random actions, a third of them bang-bang (the flaps run onto their stops)."""
    a = rng.uniform(-1.0, 1.0, (n, 2))
    bang = rng.random((n, 1)) < 0.3
    return np.where(bang, np.sign(a), a).astype(np.float32)


def _close(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.all(np.abs(a - b) <= TOL * (1.0 + np.abs(b))))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"action_mode": "flap", "servo_damping_per_s": 8.0, "servo_stiffness_per_s2": 100.0},
        {"action_mode": "gain"},
        {"action_mode": "flap", "randomize": True},
        {"action_mode": "gain", "randomize": True, "flight_plan": "stepped"},
        {"action_mode": "flap", "error_integral": True, "reward_weights": {"band": 0.5}},
        {"action_mode": "gain", "randomize": True, "error_integral": True},
        {"action_mode": "gain", "flight_plan": "random"},
        {"action_mode": "flap", "randomize": True, "flight_plan": "random"},
        {"action_mode": "gain", "lead_realization": "tustin", "randomize": True},
        {"action_mode": "gain", "lead_realization": "continuous"},
        {"action_mode": "gain", "lead_realization": "continuous", "flight_plan": "random"},
    ],
    ids=[
        "flap-fast-servo",
        "gain",
        "flap-randomized",
        "gain-randomized-stepped",
        "flap-integral-band",
        "gain-randomized-integral",
        "gain-random-plans",
        "flap-randomized-random-plans",
        "gain-tustin-randomized",
        "gain-continuous",
        "gain-continuous-random-plans",
    ],
)
def test_vector_env_flies_the_flights_of_single_envs(kwargs):
    """NEXT_STEP autoreset over more than two episodes: the vector env and N single envs
    (reset with seed s + i, then without a seed) give the same trajectories, observations,
    rewards and infos, bit for bit."""
    n = 5
    venv = gym.make_vec(
        "RocketAttitude-v0", num_envs=n, vectorization_mode="vector_entry_point", **kwargs
    )
    singles = [gym.make("RocketAttitude-v0", **kwargs) for _ in range(n)]
    obs, info = venv.reset(seed=20)
    single_obs = [env.reset(seed=20 + i) for i, env in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.stack([o for o, _ in single_obs]))
    if kwargs.get("randomize"):
        scales = [i["velocity_scale"] for _, i in single_obs]
        np.testing.assert_array_equal(info["velocity_scale"], scales)
    if kwargs.get("flight_plan") == "random":  # each env's plan, drawn from seed s + i
        plans = [venv.unwrapped.flight_plan(i).as_dict() for i in range(n)]
        assert plans == [i["flight_plan"] for _, i in single_obs]
    rng = np.random.default_rng(5)
    done = [False] * n
    at_stop = 0
    episodes = 0
    for step in range(330):
        if step % 4 == 0:  # held for 0.4 s: long enough for the servo to overshoot
            actions = _actions(rng, n)
        obs, reward, terminated, truncated, info = venv.step(actions)
        x = venv.unwrapped.states
        for i, env in enumerate(singles):
            if done[i]:  # NEXT_STEP: this step resets env i
                o, one_info = env.reset()
                r, te, tr = 0.0, False, False
                episodes += 1
                if "flight_plan" in one_info:
                    assert info["_flight_plan"][i]  # batched as SyncVectorEnv batches it
                    assert info["flight_plan"]["name"][i] == one_info["flight_plan"]["name"]
                    assert venv.unwrapped.flight_plan(i).as_dict() == one_info["flight_plan"]
                    assert venv.unwrapped.flight_plan(i) == env.unwrapped.flight_plan
            else:
                o, r, te, tr, one_info = env.step(actions[i])
            done[i] = te or tr
            assert (terminated[i], truncated[i]) == (te, tr)
            assert reward[i] == r  # the same compiled code: bit for bit
            np.testing.assert_array_equal(x[i], env.unwrapped._x)
            np.testing.assert_array_equal(obs[i], o)
            for key in INFO_KEYS:
                assert info[key][i] == one_info[key], key
            if te:  # the final info's loss fields, beside the single env's
                assert info["lost_control"][i] == one_info["lost_control"]
        flaps = np.abs(x[:, list(plant.FLAPS)])
        assert flaps.max() <= venv.unwrapped.single_env.params.flap_limit_rad
        at_stop += int(np.sum(flaps == venv.unwrapped.single_env.params.flap_limit_rad))
    assert episodes >= 2 * n - 1  # every env autoreset at least once
    assert at_stop > 20  # the flaps sat on their stops


@pytest.mark.parametrize("integral", [False, True])
def test_same_step_autoreset_returns_the_final_observation(integral):
    n = 3
    kwargs = {"randomize": True, "error_integral": integral}
    venv = RocketAttitudeVectorEnv(n, autoreset_mode="SameStep", **kwargs)
    singles = [gym.make("RocketAttitude-v0", **kwargs) for _ in range(n)]
    venv.reset(seed=[3, 4, 5])
    for i, env in enumerate(singles):
        env.reset(seed=3 + i)
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(200):
        actions = _actions(rng, n)
        obs, _, terminated, truncated, info = venv.step(actions)
        for i, env in enumerate(singles):
            o, _, te, tr, _ = env.step(actions[i])
            assert (terminated[i], truncated[i]) == (te, tr)
            if te or tr:
                ended += 1
                assert info["_final_obs"][i]
                np.testing.assert_array_equal(info["final_obs"][i], o)
                o, reset_info = env.reset()
                assert info["velocity_scale"][i] == reset_info["velocity_scale"]
            np.testing.assert_array_equal(obs[i], o)
            np.testing.assert_array_equal(venv.states[i], env.unwrapped._x)
    assert ended == n


@pytest.mark.parametrize("disturbed", [False, True], ids=["plain", "disturbance-inputs"])
def test_batched_plant_matches_the_single_state_plant(disturbed):
    """advance_batch at mixed periods, drives far past the stops (and, with disturbance
    inputs, a wind angle and a roll-flap bias per state), against advance state by state;
    the flap limit holds exactly in both."""
    p = RocketParams()
    table = periods.step_table(
        p, FlightProfile.cached(p), 0.1, 150, 10, disturbance_inputs=disturbed
    )
    lim = p.flap_limit_rad
    rng = np.random.default_rng(1)
    n = 64
    xb = np.zeros((n, plant.N_STATES))
    xs = xb.copy()
    k = rng.integers(0, 40, n)
    for _ in range(100):
        drive = 40.0 * lim * _actions(rng, n) * rng.choice([1.0, 3.0], (n, 1))
        w = rng.normal(0.0, 0.03, (n, 2)) if disturbed else None
        xb = periods.advance_batch(xb, drive, table, k, lim, w)
        xs = np.stack(
            [
                periods.advance(xs[i], drive[i], table, int(k[i]), lim, None if w is None else w[i])
                for i in range(n)
            ]
        )
        assert _close(xb, xs)
        assert np.abs(xb[:, list(plant.FLAPS)]).max() <= lim
        k = k + 1
    assert np.any(np.abs(xb[:, list(plant.FLAPS)]) == lim)


@pytest.mark.parametrize("speed", [None, (0.5, 1.0), (1.0, 0.3)], ids=["nominal", "slow", "slow-p"])
def test_a_period_made_from_the_rocket_is_its_tables_bit_for_bit(speed):
    """The vector env's per-env rockets hold no pieces: the compiled step makes a period's
    from the env's rocket (``_kernel.Rockets``: its constants and profile) when a state needs
    them. Its pieces are the rocket's step table's, and its period is the table's own pieces'
    integration (tests/python_step.py), bit for bit, on, near and off the stops, with and
    without wind, at rail exit and burnout, and with a slow servo's speeds."""
    from python_step import table_period

    from rocket_env.flights import direct_flights
    from rocket_env.plans import get_plan

    flights = [*evaluation_flights(3, seed=4), RocketParams(burn_time_s=3.175)]
    rockets = direct_flights(flights, get_plan("ramped"), 10).rockets
    rng = np.random.default_rng(1)
    on_stop = split = 0
    for lane, p in enumerate(flights):
        table = periods.step_table(
            p, FlightProfile.cached(p), 0.1, 150, 10, disturbance_inputs=True, servo_speed=speed
        )
        lim = p.flap_limit_rad
        for k in (0, 1, 3, 31, 32, 60, 140):
            h, a = rockets.stages(lane, k, speed)
            sl = slice(table.first[k], table.first[k + 1])
            np.testing.assert_array_equal(h, table.h[sl])
            np.testing.assert_array_equal(a, table.a[sl])
            split += len(h) > 10
            for _ in range(8):
                x = rng.normal(0.0, 0.02, plant.N_STATES)
                for i in plant.FLAPS:
                    x[i] = rng.choice([lim, -lim, 0.9 * lim, 0.0])
                    x[i + 1] *= rng.choice([0.0, 1.0])
                drive = rng.choice([0.5, 3.0]) * rng.uniform(-40.0, 40.0, 2) * lim
                w = rng.normal(0.0, 0.01, 2) if rng.random() < 0.5 else None
                want = table_period(x, drive, table, k, lim, w)
                got = rockets.pieces_advance(lane, k, x, drive, lim, w, speed)
                np.testing.assert_array_equal(got, want)
                on_stop += int(np.any(np.abs(want[list(plant.FLAPS)]) == lim))
    assert on_stop > 25 and split >= len(flights)


def test_held_flap_period_takes_the_composed_map_and_stays_on_the_stop():
    """A flap on its stop, pushed outward, with the other flap free: the composed map with
    the holding drive equals the piece-by-piece integration with the flap frozen."""
    p = RocketParams()
    table = periods.step_table(p, FlightProfile.cached(p), 0.1, 150, 10)
    lim = p.flap_limit_rad
    x = np.zeros(plant.N_STATES)
    x[0], x[3], x[4], x[8] = lim, 0.2, 0.01, -0.05
    drive = np.array([60.0 * lim, 5.0 * lim])
    fast = periods.advance(x, drive, table, 60, lim)
    pieces = x.copy()  # the reference: rk4_step, piece by piece
    for j in range(table.first[60], table.first[61]):
        a = table.a[j]
        pieces = plant.rk4_step(pieces, drive, a[0], a[1], a[2], float(table.h[j]), lim)
    assert fast[0] == lim and fast[1] == 0.0
    np.testing.assert_allclose(fast, pieces, rtol=1e-12, atol=1e-14)


def test_unsupported_options_raise_clear_errors():
    with pytest.raises(ValueError, match="render_mode='human'"):
        RocketAttitudeVectorEnv(2, render_mode="human")
    with pytest.raises(ValueError, match="autoreset_mode"):
        RocketAttitudeVectorEnv(2, autoreset_mode=AutoresetMode.DISABLED)
    with pytest.raises(TypeError, match="wind"):
        RocketAttitudeVectorEnv(2, wind=3.0)
    venv = RocketAttitudeVectorEnv(2)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((2, 2)))
    with pytest.raises(TypeError, match="option"):
        venv.reset(options={"state": 1})
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros(2))
    with pytest.raises(ValueError, match="finite"):
        venv.step(np.array([[0.0, np.nan], [0.0, 0.0]]))
    with pytest.raises(ValueError, match="num_envs"):
        RocketAttitudeVectorEnv(0)


@pytest.mark.parametrize(
    "option",
    [{"disturbances": {"gust_deg": 2.0, "gyro_noise_dps": 0.3}}, {"fault": "stuck-roll-flap"}],
    ids=["disturbances", "fault"],
)
def test_disturbances_and_faults_fly_natively_as_the_single_env(option):
    """The native vector env flies them (tests/test_vector_api.py compares whole runs with
    SyncVectorEnv); env i is the single env seeded s + i, bit for bit."""
    venv = gym.make_vec(
        "RocketAttitude-v0", num_envs=2, vectorization_mode="vector_entry_point", **option
    )
    single = gym.make("RocketAttitude-v0", **option)
    venv.reset(seed=0)
    single.reset(seed=1)
    for _ in range(60):
        obs, *_ = venv.step(np.full((2, 2), 0.5, dtype=np.float32))
        o, *_ = single.step(np.full(2, 0.5, dtype=np.float32))
    np.testing.assert_array_equal(obs[1], o)
    assert not np.array_equal(obs[0], obs[1]) or "fault" in option  # each env its own draws
    # every option off is the env without them
    venv = RocketAttitudeVectorEnv(2, disturbances={"gust_deg": 0.0}, fault=None)
    assert venv._dist is None and venv.reset(seed=0)[0].shape == (2, 10)


def test_make_vec_declares_its_autoreset_mode_and_spaces():
    venv = gym.make_vec("RocketAttitude-v0", num_envs=3, vectorization_mode="vector_entry_point")
    assert venv.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert venv.observation_space.shape == (3, 10)
    assert venv.action_space.shape == (3, 2)
    assert venv.unwrapped.max_episode_steps == 300


def test_reset_without_a_seed_keeps_each_envs_generator():
    """reset() (or a None in a list) continues each env's generator, as a single env's reset
    without a seed does: the same rockets in every process, not OS entropy."""
    n = 3

    def scales(venv: RocketAttitudeVectorEnv) -> list[list[float]]:
        out = [venv.reset(seed=7)[1]["velocity_scale"].tolist()]
        out.append(venv.reset()[1]["velocity_scale"].tolist())
        out.append(venv.reset(seed=[None, 11, None])[1]["velocity_scale"].tolist())
        return out

    first = scales(RocketAttitudeVectorEnv(n, randomize=True))
    assert first == scales(RocketAttitudeVectorEnv(n, randomize=True))
    singles = [gym.make("RocketAttitude-v0", randomize=True) for _ in range(n)]
    expected = [[e.reset(seed=7 + i)[1]["velocity_scale"] for i, e in enumerate(singles)]]
    expected.append([e.reset()[1]["velocity_scale"] for e in singles])
    expected.append(
        [
            e.reset(seed=s)[1]["velocity_scale"]
            for e, s in zip(singles, [None, 11, None], strict=True)
        ]
    )
    assert first == expected


def test_per_env_rockets_share_the_flap_limit_and_servo():
    """Per-env rockets may differ in anything but the stop and the servo (their maps decide
    the composed-map periods of every env); a mapping is accepted as a RocketParams."""
    venv = RocketAttitudeVectorEnv(2, params=[RocketParams(), {"thrust_lbf": 240.0}])
    assert venv.reset(seed=0)[0].shape == (2, 10)
    for field, value in [
        ("flap_limit_deg", 5.0),
        ("servo_stiffness_per_s2", 25.0),
        ("servo_damping_per_s", 8.0),
    ]:
        with pytest.raises(ValueError, match=rf"params\[1\]\.{field}="):
            RocketAttitudeVectorEnv(2, params=[RocketParams(), RocketParams(**{field: value})])
    with pytest.raises(ValueError, match=r"params\[1\] is a float"):
        RocketAttitudeVectorEnv(2, params=[RocketParams(), 3.0])  # type: ignore[list-item]
    with pytest.raises(ValueError, match="num_envs=2 rockets, got 1"):
        RocketAttitudeVectorEnv(2, params=[RocketParams()])


def test_time_limit_on_the_last_step_reports_terminated_and_truncated():
    """As Gymnasium's TimeLimit does: a limit that lands on the terminal step sets both."""
    single = gym.make("RocketAttitude-v0", max_episode_steps=150)
    single.reset(seed=0)
    venv = RocketAttitudeVectorEnv(1, max_episode_steps=150)
    venv.reset(seed=0)
    action = np.zeros(2, dtype=np.float32)
    for _ in range(150):
        _, _, te, tr, _ = single.step(action)
        _, _, terminated, truncated, _ = venv.step(action[None])
        assert (bool(terminated[0]), bool(truncated[0])) == (te, tr)
    assert te and tr


def test_a_bad_action_at_an_autoreset_step_raises_and_changes_nothing():
    """NEXT_STEP: the step after the episodes end resets them; a non-finite action there
    raises before any env is reset or stepped, and the next good step goes on as usual."""
    venv = RocketAttitudeVectorEnv(3, randomize=True)
    venv.reset(seed=0)
    good = np.zeros((3, 2), dtype=np.float32)
    ended = np.zeros(3, dtype=bool)
    while not ended.all():
        _, _, terminated, _, _ = venv.step(good)
        ended |= terminated
    before, k = venv.states, venv.step_index
    bad = good.copy()
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        venv.step(bad)
    np.testing.assert_array_equal(venv.states, before)
    np.testing.assert_array_equal(venv.step_index, k)
    obs, reward, terminated, truncated, info = venv.step(good)
    assert "velocity_scale" in info and not terminated.any()


@pytest.mark.parametrize(
    ("order", "mode"),
    [((0, 1, 2), "flap"), ((0, 1, 0, 0, 2, 1), "flap"), ((1, 1, 0, 1, 0), "gain")],
    ids=["distinct", "shared-flap", "shared-gain"],
)
def test_per_env_rockets_fly_the_flights_of_single_envs(order, mode):
    """One rocket per env (params=[...], flown at every episode): the vector env and a single
    env per rocket give the same states, observations and rewards, bit for bit, over more than
    one episode, the flaps on their stops; also when envs fly the same rocket (they share its
    tables, and the copies side by side step together, their stop periods' pieces made once)."""
    rockets = rocket_env.evaluation_flights(3, seed=2)
    flights = [rockets[r] for r in order]
    n = len(flights)
    venv = RocketAttitudeVectorEnv(n, params=flights, action_mode=mode)
    singles = [gym.make("RocketAttitude-v0", params=p, action_mode=mode) for p in flights]
    venv.reset(seed=0)
    for env in singles:
        env.reset(seed=0)
    rng = np.random.default_rng(9)
    done = [False] * n
    episodes = on_stop = 0
    for step in range(170):
        if step % 4 == 0:
            actions = _actions(rng, n)
        obs, reward, terminated, truncated, _ = venv.step(actions)
        for i, env in enumerate(singles):
            if done[i]:
                o, _ = env.reset()
                r, done[i] = 0.0, False
                episodes += 1
            else:
                o, r, te, tr, _ = env.step(actions[i])
                done[i] = te or tr
            assert reward[i] == r
            np.testing.assert_array_equal(obs[i], o)
            np.testing.assert_array_equal(venv.states[i], env.unwrapped._x)
        flaps = np.abs(venv.states[:, list(plant.FLAPS)])
        on_stop += int(np.sum(flaps == RocketParams().flap_limit_rad))
    assert episodes == n  # every env flew to apogee and started again
    assert on_stop > 10


@pytest.mark.parametrize("rockets", ["randomized", "per-env"])
def test_the_continuous_lead_with_rockets_of_their_own_flies_the_single_envs(rockets):
    """The continuous lead integrates each period piece by piece with the plant: the vector env's
    randomized or per-env rockets (tabulated as the single env tabulates them, composed maps
    only) have their pieces made from each env's rocket, so every env flies its single env's
    flight bit for bit, through its resets, the flaps on and off their stops."""
    from rocket_env import RocketAttitudeEnv

    n = 3
    kwargs = {"action_mode": "gain", "lead_realization": "continuous"}
    flights = evaluation_flights(n)
    own = [{"randomize": True} if rockets == "randomized" else {"params": p} for p in flights]
    venv = RocketAttitudeVectorEnv(
        n, **kwargs, **({"randomize": True} if rockets == "randomized" else {"params": flights})
    )
    singles = [RocketAttitudeEnv(**kwargs, **o) for o in own]
    obs, _ = venv.reset(seed=3)
    for i, env in enumerate(singles):
        np.testing.assert_array_equal(obs[i], env.reset(seed=3 + i)[0])
    rng = np.random.default_rng(0)
    done = [False] * n
    episodes = on_stop = 0
    for _ in range(330):
        actions = rng.uniform(-1.0, 1.0, (n, 2))
        obs, reward, _, _, _ = venv.step(actions)
        for i, env in enumerate(singles):
            if done[i]:
                o, r = env.reset()[0], 0.0
                done[i], episodes = False, episodes + 1
            else:
                o, r, te, tr, _ = env.step(actions[i])
                done[i] = te or tr
            assert reward[i] == r
            np.testing.assert_array_equal(obs[i], o)
            np.testing.assert_array_equal(venv.states[i], env._x)
        flaps = np.abs(venv.states[:, list(plant.FLAPS)])
        on_stop += int(np.sum(flaps == RocketParams().flap_limit_rad))
    assert episodes >= n and on_stop > 20


def test_kept_pieces_past_their_budget_are_made_again_to_the_same_bits(monkeypatch):
    """Envs sharing rockets keep the pieces made for a period (``keep_pieces``, up to a budget
    of bytes for the batch): with no budget, a budget for a few periods only and the vector
    env's, the same flights to the bit, the flaps on and off their stops (gain mode)."""
    rockets = rocket_env.evaluation_flights(2, seed=5)
    flights = [rockets[r] for r in (0, 0, 1, 0, 1)]
    runs = []
    for budget in (0, 60_000, rocket_env._kernel.KEPT_PIECES_BYTES):
        monkeypatch.setattr(rocket_env._kernel, "KEPT_PIECES_BYTES", budget)
        venv = RocketAttitudeVectorEnv(5, params=flights, action_mode="gain")
        venv.reset(seed=1)
        rng = np.random.default_rng(3)
        states = []
        for step in range(320):  # two episodes each: the second flies the kept pieces
            if step % 3 == 0:
                actions = _actions(rng, 5)
            venv.step(actions)
            states.append(venv.states)
        runs.append(np.array(states))
    np.testing.assert_array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[0], runs[2])
    flaps = np.abs(runs[0][:, :, list(plant.FLAPS)])
    assert np.sum(flaps == RocketParams().flap_limit_rad) > 50


def test_a_batch_refuses_a_slot_outside_its_envs():
    """The compiled step's env-to-slot map: each entry one of the envs' slots, 0..n-1."""
    venv = RocketAttitudeVectorEnv(3, params=rocket_env.evaluation_flights(1) * 3)
    venv.reset(seed=0)
    batch = venv._kernel_batch()
    assert batch is venv._kernel_batch()  # made once
    st = venv._stack
    assert st is not None and st.cmd.shape[0] == 1  # one slot for the three envs
    rows = st.cmd.shape[1]
    spec = rocket_env.env.step_spec(
        st.kernel(venv._nominal.table),
        st.cmd.reshape(-1, 2),
        st.obs_offset.reshape(-1, st.obs_offset.shape[2]),
        st.info_table.reshape(-1, st.info_table.shape[2]),
        venv.single_env,
    )
    lead = venv._lead
    buffers = (venv._x, venv._k, venv._steps, lead.e_prev, lead.y_prev, venv._integral)
    zeros = np.zeros(3, dtype=np.int64)
    own, _ = st.slots(venv.single_env.substeps)

    def batch(slot: list[int], **extra: int) -> None:
        rocket_env._kernel.Batch(
            spec, *buffers, 300, zeros.copy(), zeros.copy(), st.n_steps[zeros], slots=own,
            slot=np.array(slot, dtype=np.int64), **extra,
        )  # fmt: skip

    batch([0, 0, 0], keep_pieces=0)  # the vector env's own map: accepted
    with pytest.raises(ValueError, match=r"slot\[1\] = -1 is not in 0\.\.2"):
        batch([0, -1, 0])
    with pytest.raises(ValueError, match=r"slot\[2\] = 3 is not in 0\.\.2"):
        batch([0, 0, 3])
    with pytest.raises(ValueError, match="keep_pieces"):
        batch([0, 0, 0], keep_pieces=-1)
    assert rows > 100
