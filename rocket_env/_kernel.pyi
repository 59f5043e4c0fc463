"""Types of the compiled integrator, ``rocket_env/_kernel.c`` (see its header comment)."""

from collections.abc import Callable
from typing import Any

import numpy as np

class Table:
    """A ``plant.StepTable``'s arrays for the compiled integrator."""

    def __init__(
        self,
        phi: np.ndarray,
        gamma: np.ndarray,
        uniform: np.ndarray,
        servo: np.ndarray,
        servo_clear: tuple[float, float, float, float],
        c0: float,
        c1: float,
        accel_bound: float,
        first: np.ndarray | None = None,
        h: np.ndarray | None = None,
        a: np.ndarray | None = None,
        piece_phi: np.ndarray | None = None,
        piece_gamma: np.ndarray | None = None,
        gamma_w: np.ndarray | None = None,
    ) -> None: ...
    def advance(
        self,
        x: np.ndarray,
        drive: np.ndarray,
        k: int | np.ndarray,
        limit: float,
        disturbance: np.ndarray | None = None,
    ) -> Any: ...

class Flight:
    """One flight's state and step for the nominal single env."""

    k: int
    def __init__(
        self,
        table: Table,
        x: np.ndarray,
        e_prev: np.ndarray,
        y_prev: np.ndarray,
        integral: np.ndarray,
        states: np.ndarray,
        cmd: np.ndarray,
        obs_offset: np.ndarray,
        obs_matrix: np.ndarray,
        info_table: np.ndarray,
        info_keys: tuple[str, ...],
        check_actions: Callable[[Any, tuple[int, ...]], np.ndarray],
        limit: float,
        flap_drive: float,
        gain_mode: bool,
        lead: tuple[tuple[float, float], tuple[float, float], tuple[float, float]],
        max_gain: float,
        reward: tuple[float, float, float, float, float, float, float, float],
        integral_scale: tuple[float, float],
        error_integral: bool,
        obs_bound: float,
    ) -> None: ...
    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]: ...
