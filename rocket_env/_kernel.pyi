"""Types of the compiled integrator, ``rocket_env/_kernel.c`` (see its header comment)."""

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
