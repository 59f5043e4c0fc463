"""rocket-attitude: the attitude control of R. E. Jones's thesis rocket as a Gymnasium env.

Importing the package registers ``RocketAttitude-v0``::

    import gymnasium as gym
    import rocket_env  # noqa: F401

    env = gym.make("RocketAttitude-v0")
    env = gym.make("RocketAttitude-v0", randomize=True)  # a new rocket at each reset
    env = gym.make("RocketAttitude-v0", disturbances={"gust_deg": 2.0}, fault="weak-pitch-flap")
    envs = gym.make_vec("RocketAttitude-v0", num_envs=1024, vectorization_mode="vector_entry_point")

The package never imports torch or stable-baselines3.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from rocket_env.disturbances import FAULTS, Disturbances, Fault
from rocket_env.env import (
    CONTROL_PERIOD_S,
    FlightMetrics,
    RewardWeights,
    RocketAttitudeEnv,
    action_to_gain,
    gain_to_action,
)
from rocket_env.lead import PITCH_LEAD, ROLL_LEAD, Lead, LeadFilter
from rocket_env.linear import airframe_models, linearize, servo_tf, transfer_functions
from rocket_env.params import RocketParams
from rocket_env.plans import RAMPED, STEPPED, FlightPlan, get_plan
from rocket_env.profile import FlightProfile
from rocket_env.randomization import RandomizationConfig, evaluation_flights

__all__ = [
    "CONTROL_PERIOD_S",
    "FAULTS",
    "PITCH_LEAD",
    "RAMPED",
    "ROLL_LEAD",
    "STEPPED",
    "airframe_models",
    "Disturbances",
    "Fault",
    "FlightPlan",
    "FlightProfile",
    "Lead",
    "LeadFilter",
    "RandomizationConfig",
    "FlightMetrics",
    "RewardWeights",
    "RocketAttitudeEnv",
    "RocketParams",
    "action_to_gain",
    "evaluation_flights",
    "gain_to_action",
    "get_plan",
    "linearize",
    "servo_tf",
    "transfer_functions",
]

__version__ = "0.1.0"

if "RocketAttitude-v0" not in registry:
    register(
        id="RocketAttitude-v0",
        entry_point="rocket_env.env:RocketAttitudeEnv",
        vector_entry_point="rocket_env.vector:RocketAttitudeVectorEnv",
        max_episode_steps=300,
    )
