"""The env's trajectories against the independent 1 ms reference integrator (tests/reference.py).

Tolerances of the core issue: 0.1 deg roll, 0.05 deg pitch over whole flights.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from reference import reference_flight

import rocket_env  # noqa: F401
from baselines import SCHEDULES


def _schedule_actions(name: str, n: int) -> np.ndarray:
    """The thesis schedule's gain actions at the n control instants (baselines/schedules.py,
    itself tested against Appendix D's loop)."""
    return SCHEDULES[name].sample(np.arange(n) * 0.1) / 10.0 - 1.0


def _compare(mode: str, plan: str, actions_for, lead: str = "zoh", **kwargs) -> tuple[float, float]:
    env = gym.make(
        "RocketAttitude-v0", action_mode=mode, flight_plan=plan, lead_realization=lead, **kwargs
    ).unwrapped
    env.reset(seed=0)
    actions = actions_for(env.n_steps)
    for a in actions:
        env.step(a)
    ref = reference_flight(
        env.params,
        np.radians(np.stack([env.trajectory().roll_cmd_deg, env.trajectory().pitch_cmd_deg], -1)),
        actions,
        mode,
        lead=lead,
    )
    err = np.degrees(np.abs(env.states - ref))
    return float(err[:, 2].max()), float(err[:, 7].max())


def _random_flaps(n: int) -> np.ndarray:
    rng = np.random.default_rng(7)
    a = rng.uniform(-1, 1, (n, 2))
    a[::3] = np.sign(a[::3])  # bang-bang steps drive the flaps onto their stops
    return a


def test_random_flap_actions_match_the_reference():
    roll, pitch = _compare("flap", "ramped", _random_flaps)
    assert roll < 0.1 and pitch < 0.05


def test_thesis_schedule_ramped_matches_the_reference():
    roll, pitch = _compare("gain", "ramped", lambda n: _schedule_actions("thesis-7.2", n))
    assert roll < 0.1 and pitch < 0.05


@pytest.mark.slow
def test_thesis_initial_schedule_stepped_matches_the_reference():
    roll, pitch = _compare("gain", "stepped", lambda n: _schedule_actions("thesis-6.1", n))
    assert roll < 0.1 and pitch < 0.05


def test_random_gains_held_for_a_second_match_the_reference():
    """Random gain schedules (held 1 s) in gain mode: high gains at high dynamic pressure make
    the sampled loop chatter between the flap stops, every step a stop event."""
    rng = np.random.default_rng(1)
    roll, pitch = _compare(
        "gain", "ramped", lambda n: np.repeat(rng.uniform(-1, 1, (16, 2)), 10, axis=0)[:n]
    )
    assert roll < 0.1 and pitch < 0.05


@pytest.mark.parametrize("lead", ["tustin", "continuous"])
def test_each_lead_realization_matches_the_reference(lead):
    """Table 7.2 on the ramped plan, and random gains held for a second (the flaps on their
    stops), with the Tustin and the continuous lead: the continuous network's state
    integrated with the plant in the compiled step's pieces against the reference's at 1 ms,
    its drive evaluated at every stage of both."""
    roll, pitch = _compare(
        "gain", "ramped", lambda n: _schedule_actions("thesis-7.2", n), lead=lead
    )
    assert roll < 0.1 and pitch < 0.05
    rng = np.random.default_rng(1)
    roll, pitch = _compare(
        "gain",
        "ramped",
        lambda n: np.repeat(rng.uniform(-1, 1, (16, 2)), 10, axis=0)[:n],
        lead=lead,
    )
    assert roll < 0.1 and pitch < 0.05


def test_a_randomized_rocket_with_the_continuous_lead_matches_the_reference():
    """A randomized rocket is tabulated for the continuous lead (its periods need the table's
    pieces), not flown directly; its flight against the reference."""
    env = gym.make(
        "RocketAttitude-v0", action_mode="gain", lead_realization="continuous", randomize=True
    ).unwrapped
    env.reset(seed=3)
    assert env._direct is None and env.params != env.nominal_params
    actions = _schedule_actions("thesis-6.1", env.n_steps)
    for a in actions:
        env.step(a)
    tr = env.trajectory()
    cmd = np.radians(np.stack([tr.roll_cmd_deg, tr.pitch_cmd_deg], -1))
    ref = reference_flight(env.params, cmd, actions, "gain", lead="continuous")
    err = np.degrees(np.abs(env.states - ref))
    assert err[:, 2].max() < 0.1 and err[:, 7].max() < 0.05


def test_overridden_servo_matches_the_reference():
    """A faster, less damped servo (c1 = 8, c0 = 100) overshoots onto the stops: the env's
    fast path must see that from the servo's own parameters."""
    env = gym.make(
        "RocketAttitude-v0", servo_damping_per_s=8.0, servo_stiffness_per_s2=100.0
    ).unwrapped
    env.reset(seed=0)
    actions = _random_flaps(env.n_steps)
    for a in actions:
        env.step(a)
        assert abs(env.states[-1, 0]) <= env.params.flap_limit_rad
    tr = env.trajectory()
    cmd = np.radians(np.stack([tr.roll_cmd_deg, tr.pitch_cmd_deg], -1))
    err = np.degrees(np.abs(env.states - reference_flight(env.params, cmd, actions, "flap")))
    assert err[:, 2].max() < 0.1 and err[:, 7].max() < 0.05
