"""The thesis's gain schedules (baselines.schedules) against the thesis's own text.

The oracles are typed in here again from the thesis, independently of the module: Tables 6.1
and 7.2 in the two column blocks they are printed in, Appendix D's ``Kr_i``/``Kp_i`` arrays,
and Appendix D's MATLAB interpolation loop, reimplemented with its 1-based indices.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import rocket_env  # noqa: F401  (registers RocketAttitude-v0)
from baselines import SCHEDULES, GainSchedule, ScheduledGainPolicy, run_episode

# Table 6.1 as printed: left block 0.0-7.5 s, right block 8.0-15.0 s; (time, roll, pitch/yaw).
TABLE_6_1 = [
    (0.0, 20.0, 20.0), (0.5, 15.3, 20.0), (1.0, 10.7, 17.0), (1.5, 4.3, 8.3),
    (2.0, 2.8, 5.2), (2.5, 1.8, 3.2), (3.0, 1.2, 2.2), (3.5, 1.4, 2.2),
    (4.0, 1.6, 2.6), (4.5, 1.9, 3.2), (5.0, 2.2, 3.8), (5.5, 2.5, 4.4),
    (6.0, 2.8, 5.1), (6.5, 3.3, 5.7), (7.0, 3.8, 6.7), (7.5, 4.6, 7.6),
] + [
    (8.0, 5.7, 8.8), (8.5, 6.8, 10.8), (9.0, 8.5, 12.8), (9.5, 10.0, 16.0),
    (10.0, 11.8, 20.0), (10.5, 14.0, 20.0), (11.0, 20.0, 20.0), (11.5, 20.0, 20.0),
    (12.0, 20.0, 20.0), (12.5, 20.0, 20.0), (13.0, 20.0, 20.0), (13.5, 20.0, 20.0),
    (14.0, 20.0, 20.0), (14.5, 20.0, 20.0), (15.0, 20.0, 20.0),
]  # fmt: skip
# Table 7.2 as printed: Table 6.1 with the roll gain at 0.0 s and 0.5 s reduced (§7.1); every
# other printed row is the same.
TABLE_7_2 = [(0.0, 1.0, 20.0), (0.5, 5.3, 20.0)] + TABLE_6_1[2:]
# Appendix D, "GAIN SELECTION", as printed.
KR_I = [1.0, 2.0, 3.7, 4.3, 2.8, 1.8, 1.2, 1.4, 1.6, 1.9, 2.2,
        2.5, 2.8, 3.3, 3.8, 4.6, 5.7, 6.8, 8.5, 10.0, 11.8,
        14.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0]  # fmt: skip
KP_I = [20.0, 20.0, 17.0, 8.3, 5.2, 3.2, 2.2, 2.2, 2.6, 3.2, 3.8,
        4.4, 5.1, 5.7, 6.7, 7.6, 8.8, 10.8, 12.8, 16.0, 20.0,
        20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0]  # fmt: skip

# The printed columns each schedule must hold: (roll, pitch) at the 31 half-second nodes.
PRINTED = {
    "thesis-6.1": ([r[1] for r in TABLE_6_1], [r[2] for r in TABLE_6_1]),
    "thesis-7.2": ([r[1] for r in TABLE_7_2], [r[2] for r in TABLE_7_2]),
    "thesis-appendix-d": (KR_I, KP_I),
}


def appendix_d_loop(k_i: list[float]) -> list[float]:
    """Appendix D's interpolation, statement for statement, with MATLAB's 1-based indices.

    ``Kr = zeros(1,30*5); for i = 1:30, Kr(1+5*(i-1)) = Kr_i(i);
    Kr(2+5*(i-1)) = Kr_i(i) + (Kr_i(i+1)-Kr_i(i))*(1)/5; ... (4)/5; end``
    """
    k = [0.0] * (30 * 5 + 1)  # index 0 unused: k[m] is MATLAB's Kr(m)
    ki = [math.nan, *k_i]  # ki[i] is MATLAB's Kr_i(i)
    for i in range(1, 31):
        k[1 + 5 * (i - 1)] = ki[i]
        k[2 + 5 * (i - 1)] = ki[i] + (ki[i + 1] - ki[i]) * (1) / 5
        k[3 + 5 * (i - 1)] = ki[i] + (ki[i + 1] - ki[i]) * (2) / 5
        k[4 + 5 * (i - 1)] = ki[i] + (ki[i + 1] - ki[i]) * (3) / 5
        k[5 + 5 * (i - 1)] = ki[i] + (ki[i + 1] - ki[i]) * (4) / 5
    return k[1:]  # Kr(1) .. Kr(150): the gains at t = 0.0, 0.1, ..., 14.9 s


def test_the_three_schedules_are_named():
    assert sorted(SCHEDULES) == ["thesis-6.1", "thesis-7.2", "thesis-appendix-d"]
    for name, schedule in SCHEDULES.items():
        assert schedule.name == name
        assert schedule.times_s == tuple(0.5 * i for i in range(31))


@pytest.mark.parametrize("name", sorted(PRINTED))
def test_nodes_equal_the_printed_columns(name):
    roll, pitch = PRINTED[name]
    assert len(roll) == len(pitch) == 31
    assert SCHEDULES[name].roll_gain == tuple(roll)
    assert SCHEDULES[name].pitch_gain == tuple(pitch)


@pytest.mark.parametrize("name", sorted(PRINTED))
def test_interpolation_at_0_1_s_equals_appendix_d_loop(name):
    roll, pitch = PRINTED[name]
    kr, kp = appendix_d_loop(roll), appendix_d_loop(pitch)
    schedule = SCHEDULES[name]
    for m in range(1, 151):  # Kr(m) is the gain at t = (m - 1) * 0.1 s
        t = (m - 1) * 0.1
        got_r, got_p = schedule.gains(t)
        assert got_r == pytest.approx(kr[m - 1], abs=1e-12), (name, t)
        assert got_p == pytest.approx(kp[m - 1], abs=1e-12), (name, t)
    vector = schedule.sample(np.arange(150) * 0.1)
    np.testing.assert_allclose(vector, np.stack([kr, kp], axis=-1), rtol=0, atol=1e-12)


@pytest.mark.parametrize("t", [0.0, 0.5, 3.0, 7.5, 8.0, 15.0])
@pytest.mark.parametrize(("name", "table"), [("thesis-6.1", TABLE_6_1), ("thesis-7.2", TABLE_7_2)])
def test_values_at_printed_times_equal_the_tables(name, table, t):
    row = next(r for r in table if r[0] == t)
    assert SCHEDULES[name].gains(t) == (row[1], row[2])


def test_appendix_d_differs_from_both_tables_only_in_its_first_second():
    d = SCHEDULES["thesis-appendix-d"]
    assert [d.gains(t)[0] for t in (0.0, 0.5, 1.0)] == [1.0, 2.0, 3.7]
    for other in ("thesis-6.1", "thesis-7.2"):
        o = SCHEDULES[other]
        assert d.pitch_gain == o.pitch_gain  # Kp_i equals the tables' pitch column
        assert d.roll_gain[3:] == o.roll_gain[3:]  # from 1.5 s on all agree
        assert d.roll_gain[:3] != o.roll_gain[:3]


def test_gains_hold_the_end_rows_outside_the_table():
    s = SCHEDULES["thesis-6.1"]
    assert s.gains(-1.0) == (20.0, 20.0)
    assert s.gains(16.0) == (20.0, 20.0)
    with pytest.raises(ValueError, match="finite"):
        s.gains(math.nan)


def test_csv_round_trip(tmp_path):
    for schedule in SCHEDULES.values():
        path = tmp_path / f"{schedule.name}.csv"
        schedule.to_csv(path)
        assert path.read_text().splitlines()[0] == "time_s,roll_gain,pitch_gain"
        back = GainSchedule.from_csv(path)
        assert back == schedule  # the name comes from the file name
    odd = GainSchedule("odd", (0.0, 0.1 + 0.2, 1 / 3), (0.1, 2 / 3, 19.999999999999996), (0, 0, 0))
    odd.to_csv(tmp_path / "odd.csv")
    assert GainSchedule.from_csv(tmp_path / "odd.csv") == odd  # floats survive bit for bit
    assert not [p for p in tmp_path.iterdir() if p.suffix == ".tmp"]  # no temp file left


def test_csv_with_wrong_columns_is_rejected_naming_them(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("time,roll_gain,yaw_gain\n0.0,1.0,2.0\n")
    with pytest.raises(ValueError, match="time_s,roll_gain,pitch_gain") as exc:
        GainSchedule.from_csv(path)
    message = str(exc.value)
    assert "'time_s'" in message and "'pitch_gain'" in message  # missing
    assert "'time'" in message and "'yaw_gain'" in message  # unexpected
    path.write_text("time_s,roll_gain,pitch_gain\n0.0,1.0\n")
    with pytest.raises(ValueError, match="line 2"):
        GainSchedule.from_csv(path)
    path.write_text("time_s,roll_gain,pitch_gain\n0.0,1.0,lots\n")
    with pytest.raises(ValueError, match="line 2"):
        GainSchedule.from_csv(path)


def test_validation_names_the_problem():
    with pytest.raises(ValueError, match=r"strictly increasing.*times_s\[1\]=1.0 then"):
        GainSchedule("s", (0.0, 1.0, 1.0), (1, 1, 1), (1, 1, 1))
    with pytest.raises(ValueError, match=r"roll_gain\[1\]=20.5 .*outside .*\[0, 20\]"):
        GainSchedule("s", (0.0, 1.0), (1.0, 20.5), (1.0, 1.0))
    with pytest.raises(ValueError, match=r"pitch_gain\[0\]=-0.1"):
        GainSchedule("s", (0.0, 1.0), (1.0, 1.0), (-0.1, 1.0))
    with pytest.raises(ValueError, match="differ in length.*roll_gain has 1"):
        GainSchedule("s", (0.0, 1.0), (1.0,), (1.0, 1.0))
    with pytest.raises(ValueError, match="not finite"):
        GainSchedule("s", (0.0, math.inf), (1.0, 1.0), (1.0, 1.0))
    with pytest.raises(ValueError, match="no rows"):
        GainSchedule("s", (), (), ())
    with pytest.raises(ValueError, match="name"):
        GainSchedule("", (0.0,), (1.0,), (1.0,))


def test_policy_actions_are_appendix_d_gains_scaled():
    """Run a flight; every action the policy took is Appendix D's gain at that step, K/10 - 1."""
    env = gym.make("RocketAttitude-v0", action_mode="gain", flight_plan="ramped")
    policy = ScheduledGainPolicy("thesis-appendix-d")
    obs, _ = env.reset(seed=0)
    kr, kp = appendix_d_loop(KR_I), appendix_d_loop(KP_I)
    for k in range(150):
        action = policy(obs)
        assert action.dtype == np.float32 and action.shape == (2,)
        expected = np.array([kr[k], kp[k]]) / 10.0 - 1.0
        np.testing.assert_allclose(action, expected, rtol=0, atol=1e-6)
        obs, _, terminated, _, _ = env.step(action)
    assert terminated


def test_policy_needs_no_reset_and_takes_batches():
    """Stateless: a second episode without policy.reset() flies the same, and a batch of
    observations gives each its own time's gains."""
    env = gym.make("RocketAttitude-v0", action_mode="gain", flight_plan="ramped")
    policy = ScheduledGainPolicy(SCHEDULES["thesis-7.2"])
    flights = []
    for _ in range(2):
        obs, _ = env.reset(seed=0)
        done = False
        while not done:
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            done = terminated or truncated
        flights.append(env.unwrapped.states)
    np.testing.assert_array_equal(flights[0], flights[1])
    batch = np.zeros((3, 10), np.float32)
    batch[:, 8] = np.array([0.0, 0.2, 1.0]) / 15.0
    actions = policy(batch)
    assert actions.shape == (3, 2)
    np.testing.assert_allclose(actions[:, 0], np.array([1.0, 2.72, 10.7]) / 10 - 1, atol=1e-6)
    with pytest.raises(ValueError, match="shape"):
        policy(np.zeros(9))
    with pytest.raises(ValueError, match="one of"):
        ScheduledGainPolicy("thesis-9.9")


def test_run_episode_rejects_a_policy_for_the_other_action_mode():
    env = gym.make("RocketAttitude-v0")  # flap mode
    with pytest.raises(ValueError, match="action_mode"):
        run_episode(env, ScheduledGainPolicy("thesis-7.2"))


def test_a_controller_for_one_lead_realization_refuses_another():
    """A thesis controller made for a realisation flies only in an env that realises the
    lead so; made without one, in any; a flap-mode controller has no lead to realise."""
    from baselines.registry import controller_env_kwargs, make_controller

    policy = make_controller("thesis-7.2", lead_realization="tustin")
    assert repr(policy) == "ScheduledGainPolicy('thesis-7.2', 'tustin')"
    kwargs = controller_env_kwargs("thesis-7.2", "tustin")
    assert kwargs == {"action_mode": "gain", "lead_realization": "tustin"}
    traj, _, _ = run_episode(gym.make("RocketAttitude-v0", **kwargs), policy, seed=0)
    assert len(traj.time_s) == 151
    zoh = gym.make("RocketAttitude-v0", action_mode="gain")
    with pytest.raises(ValueError, match="lead_realization='tustin' differs from the env's"):
        run_episode(zoh, policy)
    run_episode(zoh, make_controller("thesis-7.2"))  # no realisation named: any env
    with pytest.raises(ValueError, match="'pid' flies in action_mode='flap'"):
        make_controller("pid", lead_realization="continuous")
    with pytest.raises(ValueError, match="lead_realization='sampled' is not one of"):
        ScheduledGainPolicy("thesis-7.2", "sampled")
    assert controller_env_kwargs("lqr") == {"action_mode": "flap"}


@pytest.mark.parametrize(
    ("lead", "roll_overshoot", "pitch_up_overshoot"),
    [("zoh", 18.654, 4.907), ("tustin", 5.542, 3.374), ("continuous", 3.334, 3.214)],
)
def test_thesis_7_2_on_the_ramped_plan_with_each_lead(lead, roll_overshoot, pitch_up_overshoot):
    """The numbers docs/thesis-reproduction.md gives for Fig. 6.4 under each realisation."""
    env = gym.make(
        "RocketAttitude-v0", action_mode="gain", flight_plan="ramped", lead_realization=lead
    )
    _, metrics, _ = run_episode(env, ScheduledGainPolicy("thesis-7.2", lead), seed=0)
    assert metrics["roll"].overshoot_deg == pytest.approx(roll_overshoot, abs=0.005)
    assert metrics["pitch_up"].overshoot_deg == pytest.approx(pitch_up_overshoot, abs=0.005)


def test_thesis_7_2_on_the_ramped_plan():
    """Table 7.2 with Table 7.1's plan: thesis Fig. 6.4 shows about 30 deg roll overshoot and
    a 10 deg roll error; this env's plant (docs/thesis-notes.md, §2: it follows §4.3's
    equations, not §5.1's plant) gives 18.7 deg overshoot and 14.3 deg steady-state error."""
    env = gym.make("RocketAttitude-v0", action_mode="gain", flight_plan="ramped")
    traj, metrics, infos = run_episode(env, ScheduledGainPolicy("thesis-7.2"), seed=0)
    assert len(traj.time_s) == len(infos) == 151
    assert list(metrics) == ["roll", "pitch_up", "pitch_return"]
    roll = metrics["roll"]
    assert 5.0 < roll.overshoot_deg < 60.0
    assert roll.overshoot_deg == pytest.approx(18.65, abs=0.05)
    assert roll.steady_state_error_deg == pytest.approx(14.32, abs=0.05)
    assert not roll.settled  # still swinging by +-15 deg at 5 s
    assert metrics["pitch_up"].overshoot_deg == pytest.approx(4.91, abs=0.05)
    assert infos[-1]["metrics"]["roll"] == roll.as_dict()
