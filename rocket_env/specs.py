"""What the compiled step (``rocket_env._kernel``) reads, by name: :class:`StepSpec` (the
flight's tables and the env's settings) and :class:`DisturbedSpec` (its disturbances and
fault). Both are plain dicts to the C side, which checks that every key is known and present
(``spec_keys`` in ``rocket_env/csrc/spec_parse.c``); here they are typed, so a misspelt or missing
entry is a type error before it is a run-time one. ``rocket_env.env.step_spec`` and
``rocket_env.disturbances.disturbed_spec`` build them; ``tests/test_kernel.py`` checks the C
side's key lists against these classes' fields."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypedDict

import numpy as np

import rocket_env._kernel as _kernel

__all__ = ["DisturbedSpec", "StepSpec"]

Pair = tuple[float, float]
"""A (roll, pitch) pair of floats."""


class StepSpec(TypedDict):
    """A flight's step: its plant table and tabulated rows, the env's settings.

    ``cmd``, ``obs_offset`` and ``info_table`` are ``FlightTables``' rows (a vector env's stack
    of them); the lead filter's coefficients are ``rocket_env.lead.Lead.discrete``'s, roll
    then pitch (zero with ``lead_continuous``, where the compiled step integrates the networks
    ``lead_gain (s + lead_zero)/(s + lead_pole)`` with the plant instead); ``reward_weights``
    is ``(roll, pitch, effort, band)`` of ``RewardWeights``."""

    table: _kernel.Table
    cmd: np.ndarray
    obs_offset: np.ndarray
    obs_matrix: np.ndarray
    info_table: np.ndarray
    info_keys: tuple[str, ...]
    check_actions: Callable[[Any, tuple[int, ...]], np.ndarray]
    flap_limit: float
    flap_drive: float
    gain_mode: bool
    lead_b0: Pair
    lead_b1: Pair
    lead_a1: Pair
    lead_continuous: bool
    lead_gain: Pair
    lead_zero: Pair
    lead_pole: Pair
    max_gain: float
    reward_scale: Pair
    reward_weights: tuple[float, float, float, float]
    reward_error_cap: float
    settling_band: float
    integral_scale: Pair
    error_integral: bool
    obs_bound: float
    loss_bounds: Pair
    terminate_on_loss: bool


class DisturbedSpec(TypedDict):
    """A flight's disturbances and fault (``rocket_env.disturbances``): the options, the
    fault's onset step and table and the per-env arrays of ``FlightDisturbances``, read and
    written in place."""

    delay_steps: int
    fin_mixing: bool
    deadband: float | None
    rate_limit: float
    fault: str | None
    fault_index: int
    fault_step: int
    slow_gain: float
    c0: float
    fault_table: _kernel.Table | None
    fixed_wind: np.ndarray | None
    turbulence_model: Pair | None
    gyro: tuple[float, float, float] | None
    period: float
    normals: np.ndarray
    turbulence: np.ndarray
    drift: np.ndarray
    meas: np.ndarray | None
    held_drive: np.ndarray
    stuck: np.ndarray
