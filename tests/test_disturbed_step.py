"""The compiled step of disturbed and faulted flights (``rocket_env._kernel``, through
``rocket_env.disturbances.disturbed_spec``) against the step's Python oracle
(``tests/python_step.py``): the same flights period by period, bit for bit, for every kind of
disturbance and fault, in both action modes; and the bad input it gets."""

from __future__ import annotations

import numpy as np
import pytest
from python_step import python_env

import rocket_env._kernel as _kernel
from rocket_env import RocketParams, evaluation_flights
from rocket_env.disturbances import FAULT_KINDS, Fault, disturbed_spec
from rocket_env.env import RocketAttitudeEnv, step_spec
from rocket_env.vector import RocketAttitudeVectorEnv

LIM = RocketParams().flap_limit_rad
RAIL_STEPS = 3  # the thesis rocket leaves the rail at 0.26 s: periods 0-2 start on it
BURNOUT_STEP = 31  # the period that holds burnout (3.17 s)

KINDS = {
    "wind-and-gyros": lambda rng: {
        "disturbances": {
            "gust_deg": rng.uniform(-5.0, 5.0),
            "gust_start_s": rng.uniform(0.0, 12.0),
            "gust_duration_s": rng.uniform(0.05, 3.0),
            "turbulence_deg": rng.uniform(0.0, 3.0),
            "turbulence_time_s": rng.uniform(0.05, 2.0),
            "roll_misalignment_deg": rng.uniform(-1.0, 1.0),
            "gyro_bias_roll_dps": rng.uniform(-3.0, 3.0),
            "gyro_bias_pitch_dps": rng.uniform(-3.0, 3.0),
            "gyro_noise_dps": rng.uniform(0.0, 2.0),
            "delay_steps": int(rng.integers(0, 4)),
        }
    },
    # a randomized rocket, its periods integrated directly with the wind (no fault, no rate
    # limit: those fly by the rocket's table)
    "randomized-wind-gyros-mixing": lambda rng: {
        "randomize": True,
        "disturbances": {
            "gust_deg": rng.uniform(-5.0, 5.0),
            "gust_start_s": rng.uniform(0.0, 12.0),
            "turbulence_deg": rng.uniform(0.0, 3.0),
            "roll_misalignment_deg": rng.uniform(-1.0, 1.0),
            "gyro_noise_dps": rng.uniform(0.0, 2.0),
            "delay_steps": int(rng.integers(0, 4)),
            "servo_deadband_deg": rng.uniform(0.0, 0.5),
            "fin_mixing": bool(rng.random() < 0.5),
        },
    },
    "randomized-stuck-noise": lambda rng: {
        "randomize": True,
        "fault": Fault("stuck", str(rng.choice(["roll", "pitch"])), rng.uniform(0.0, 12.0)),
        "disturbances": {"gyro_noise_dps": rng.uniform(0.0, 2.0), "gust_deg": 3.0},
    },
    "randomized-weak-turbulence": lambda rng: {
        "randomize": True,
        "fault": Fault(
            "weak", str(rng.choice(["roll", "pitch"])), rng.uniform(0.0, 12.0), rng.uniform()
        ),
        "disturbances": {"turbulence_deg": 1.0},
    },
    "randomized-slow-delay": lambda rng: {
        "randomize": True,
        "fault": Fault(
            "slow",
            str(rng.choice(["roll", "pitch"])),
            rng.uniform(0.0, 12.0),
            rng.uniform(0.2, 1.0),
        ),
        "disturbances": {"delay_steps": int(rng.integers(0, 3)), "gust_deg": 2.0},
    },
    "randomized-rate-limit": lambda rng: {
        "randomize": True,
        "disturbances": {
            "servo_rate_limit_dps": rng.uniform(20.0, 200.0),
            "gust_deg": 2.0,
            "gyro_noise_dps": 0.3,
        },
        "fault": "weak-pitch-flap" if rng.random() < 0.5 else "slow-pitch-servo",
    },
    "deadband-and-mixing": lambda rng: {
        "disturbances": {"servo_deadband_deg": rng.uniform(0.0, 2.0), "fin_mixing": True}
    },
    "stuck": lambda rng: {
        "fault": Fault("stuck", str(rng.choice(["roll", "pitch"])), rng.uniform(0.0, 12.0)),
        "disturbances": {"fin_mixing": bool(rng.random() < 0.5)},
    },
    "weak": lambda rng: {
        "fault": Fault(
            "weak", str(rng.choice(["roll", "pitch"])), rng.uniform(0.0, 12.0), rng.uniform()
        ),
        "disturbances": {"turbulence_deg": 1.0},
    },
    "slow": lambda rng: {
        "fault": Fault(
            "slow",
            str(rng.choice(["roll", "pitch"])),
            rng.uniform(0.0, 12.0),
            rng.uniform(0.2, 1.0),
        )
    },
    "rate-limit": lambda rng: {
        "disturbances": {
            "servo_rate_limit_dps": rng.uniform(20.0, 200.0),
            "gust_deg": 2.0,
            "gyro_noise_dps": 0.3,
        },
        "fault": "slow-pitch-servo" if rng.random() < 0.5 else None,
    },
}


def _fly_both(kwargs, seed, rng, counts, metrics):
    """One flight of the compiled env and of the Python step, the same random actions (held
    for 2 to 5 periods, a third of them bang-bang: on and across the stops); every return and
    the state equal at every period (and with ``metrics`` the last info's metrics)."""
    fast, slow = RocketAttitudeEnv(**kwargs), python_env(RocketAttitudeEnv(**kwargs))
    a, b = fast.reset(seed=seed), slow.reset(seed=seed)
    np.testing.assert_array_equal(a[0], b[0])
    direct = kwargs.get("randomize", False)
    assert (fast._direct is not None) == direct
    action = np.zeros(2)
    for k in range(fast.n_steps):
        if k % int(rng.integers(2, 6)) == 0:
            action = rng.uniform(-1.2, 1.2, 2)
            if rng.random() < 0.35:
                action = np.sign(action)
        x0 = fast._x.copy()
        got, want = fast.step(action), slow.step(action)
        np.testing.assert_array_equal(got[0], want[0])
        assert got[1:4] == want[1:4], k
        info = {key: v for key, v in got[4].items() if key != "metrics"}
        assert info == {key: v for key, v in want[4].items() if key != "metrics"}, k
        np.testing.assert_array_equal(fast._x, slow._x)
        flaps = np.abs(np.concatenate([x0[[0, 4]], fast._x[[0, 4]]]))
        counts["periods"] += 1
        counts["on a stop"] += bool(np.any(flaps == LIM))
        counts["rail"] += k < RAIL_STEPS
        counts["burnout"] += k == BURNOUT_STEP
    assert got[2]
    if metrics:
        assert dict(got[4]["metrics"]) == dict(want[4]["metrics"])


def _compare(kind, mode, flights):
    """``flights`` random flights of ``kind`` (random disturbances or faults, custom ones:
    random channel, onset and factor, drawn per flight): among their periods some on and
    across the flap stops, on the rail and through burnout."""
    rng = np.random.default_rng([list(KINDS).index(kind), mode == "gain", flights])
    counts = dict.fromkeys(("periods", "on a stop", "rail", "burnout"), 0)
    for seed in range(flights):
        kwargs = {"action_mode": mode, "error_integral": seed % 2 == 0, **KINDS[kind](rng)}
        _fly_both(kwargs, seed, rng, counts, metrics=seed == 0)
    assert counts["periods"] >= 140 * flights
    assert counts["on a stop"] >= 4 * flights and counts["rail"] == RAIL_STEPS * flights
    assert counts["burnout"] == flights


@pytest.mark.parametrize("mode", ["flap", "gain"])
@pytest.mark.parametrize("kind", list(KINDS))
def test_compiled_disturbed_step_is_the_python_step_bit_for_bit(kind, mode):
    """About 500 periods a kind and mode (1,000 a kind), bit for bit."""
    _compare(kind, mode, 3 if kind.endswith("rate-limit") else 4)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["flap", "gain"])
@pytest.mark.parametrize("kind", list(KINDS))
def test_many_compiled_disturbed_periods_are_the_python_steps_bit_for_bit(kind, mode):
    """About 4,500 periods a kind and mode."""
    _compare(kind, mode, 30)


def test_the_compiled_step_knows_the_fault_kinds_by_their_names():
    """The kinds come from one place (rocket_env.disturbances.FAULT_KINDS): the C parses them
    by name and refuses any other."""
    assert _kernel.FAULT_KINDS == FAULT_KINDS
    env = RocketAttitudeEnv(fault="weak-pitch-flap")
    spec = disturbed_spec(
        env.disturbances,
        env.fault,
        env._fault_k,
        env.params,
        env._dist,
        fault_kernel=env._fault_table.kernel,
    )
    assert spec is not None
    args = (env._state, env._lead.e_prev, env._lead.y_prev, env._integral, env._states)
    with pytest.raises(ValueError, match="fault 'jammed' is not one of"):
        _kernel.Flight(_step_spec(env), *args, None, {**spec, "fault": "jammed"})
    with pytest.raises(TypeError, match="unknown key 'wind'"):
        _kernel.Flight(_step_spec(env), *args, None, {**spec, "wind": None})
    missing = dict(spec)
    del missing["c0"]
    with pytest.raises(ValueError, match="no 'c0'"):
        _kernel.Flight(_step_spec(env), *args, None, missing)


def _step_spec(env):
    return step_spec(env._tables.table.kernel, env._cmd, env._obs_offset, env._info_table, env)


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"disturbances": {"turbulence_deg": 1.0}},
        {"fault": "stuck-roll-flap"},
        {"randomize": True, "disturbances": {"gyro_noise_dps": 1.0}},
        {"params": evaluation_flights(3), "fault": "weak-pitch-flap"},
    ],
    ids=["nominal", "disturbed", "faulted", "randomized-disturbed", "per-env-rockets-faulted"],
)
def test_vector_env_bad_actions_name_the_env(kwargs):
    venv = RocketAttitudeVectorEnv(3, **kwargs)
    venv.reset(seed=0)
    bad = np.zeros((3, 2))
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"action of env 2 must be finite, got \[0.0, nan\]"):
        venv.step(bad)
    with pytest.raises(ValueError, match=r"shape \(3, 2\)"):
        venv.step(np.zeros((2, 2)))
    assert not venv.step_index.any()  # nothing was stepped


def test_a_vector_step_that_fails_part_way_changes_nothing(monkeypatch):
    """A step that fails after some envs have stepped (here: env 1's burnout period needs its
    pieces, made from its rocket, and the rockets are taken away) puts every env's state,
    step, filter memory and disturbance state back, so the step then flies as if the failed
    one had not been."""
    from rocket_env.vector_rows import Stack

    kwargs = {
        # burnouts between substep edges: env 0's in period 33, env 1's in period 31
        "params": [RocketParams(burn_time_s=3.375), RocketParams(burn_time_s=3.175)],
        "disturbances": {"turbulence_deg": 1.0, "gyro_noise_dps": 1.0},
    }
    venv, twin = RocketAttitudeVectorEnv(2, **kwargs), RocketAttitudeVectorEnv(2, **kwargs)
    venv.reset(seed=4)
    twin.reset(seed=4)
    actions = np.zeros((2, 2))  # the flaps stay clear of their stops
    for _ in range(31):
        venv.step(actions)
        twin.step(actions)
    before = [a.copy() for a in (venv._x, venv._k, venv._dist.turbulence, venv._dist.drift)]
    monkeypatch.setattr(Stack, "slots", lambda self, substeps: (None, None))
    venv._batch = None  # made again, without the rockets
    with pytest.raises(RuntimeError, match="needs pieces; no rockets"):
        venv.step(actions)
    monkeypatch.undo()
    venv._batch = None
    after = (venv._x, venv._k, venv._dist.turbulence, venv._dist.drift)
    for b, a in zip(before, after, strict=True):
        np.testing.assert_array_equal(b, a)
    for _ in range(5):
        got, want = venv.step(actions), twin.step(actions)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
