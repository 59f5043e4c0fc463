"""Types of the compiled integrator, ``rocket_env/_kernel.c`` (see its header comment)."""

from typing import Any

import numpy as np

from rocket_env.specs import DisturbedSpec, StepSpec

class Table:
    """A ``periods.StepTable``'s arrays for the compiled integrator."""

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
    ) -> tuple[np.ndarray, np.ndarray | None]: ...

class Flight:
    """One flight's state and step for the single env: ``spec`` and ``disturbed`` (its
    disturbances and fault, or None) are ``rocket_env.specs``' named specs."""

    k: int
    lost: int  # the first step at which control was lost, -1 while it is not
    def __init__(
        self,
        spec: StepSpec,
        x: np.ndarray,
        e_prev: np.ndarray,
        y_prev: np.ndarray,
        integral: np.ndarray,
        states: np.ndarray,
        rockets: Rockets | None = None,
        disturbed: DisturbedSpec | None = None,
        fault_rockets: Rockets | None = None,
        fault_speed: tuple[float, float] | None = None,
    ) -> None: ...
    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]: ...

class Batch:
    """The vector env's flights and step: ``x`` is state-major, ``(9, n)`` (env ``i``'s state
    is ``x[:, i]``); ``k``, ``steps`` ``(n,)`` int64; ``e_prev``, ``y_prev``, ``integral``
    ``(n, 2)``; ``lost`` ``(n,)`` int64, each env's first step out of the loss bounds (-1:
    none; set -1 at a reset). A period the table holds no pieces of is made from env ``i``'s
    rocket, lane ``slot[i]`` (default ``i``) of ``slots`` (of ``fault_slots``, with the servos'
    ``fault_speed``, for the fault's table) and integrated piece by piece
    (``Rockets.pieces_advance``), a rate-limited servo's period too; once for the envs of a
    step at one plant period (the envs of one slot: ``rows``, ``periods`` and ``slot`` agree),
    and with ``keep_pieces`` > 0 kept for the next time, up to that many bytes in all (for
    slots whose rockets do not change; the vector env gives ``KEPT_PIECES_BYTES``). Envs
    flown directly (``rockets``, ``direct``) take a weak flap's faulted rockets
    (``fault_rockets``) and a slow servo's ``fault_speed`` from the fault's onset.
    ``step`` returns ``(obs, reward, terminated, truncated, values, ended)``."""

    def __init__(
        self,
        spec: StepSpec,
        x: np.ndarray,
        k: np.ndarray,
        steps: np.ndarray,
        e_prev: np.ndarray,
        y_prev: np.ndarray,
        integral: np.ndarray,
        max_steps: int,
        rows: np.ndarray | None = None,
        periods: np.ndarray | None = None,
        n_steps: np.ndarray | None = None,
        slots: Rockets | None = None,
        lost: np.ndarray | None = None,
        rockets: Rockets | None = None,
        direct: np.ndarray | None = None,
        disturbed: DisturbedSpec | None = None,
        fault_slots: Rockets | None = None,
        fault_speed: tuple[float, float] | None = None,
        slot: np.ndarray | None = None,
        keep_pieces: int = 0,
        fault_rockets: Rockets | None = None,
    ) -> None: ...
    def step(
        self, actions: Any, live: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple[np.ndarray, ...], int]: ...
    def observe(self) -> tuple[np.ndarray, tuple[np.ndarray, ...]]: ...

FAULT_KINDS: tuple[str, ...]
"""The fault kinds the compiled step knows by name (rocket_env.disturbances.FAULT_KINDS)."""
FAR_ACTION: float
"""An action beyond +-FAR_ACTION is far outside the box [-1, 1] (a raw gain, in gain mode)."""
RAW_GAIN_WARNING: str
"""The warning of a gain-mode action beyond +-FAR_ACTION, given once per env."""
MAX_SUBSTEPS: int
"""The most RK4 substeps a control period may take (the env's ``substeps`` bound)."""
N_CONSTS: int
"""The constants of a lane (``plant.lane_constants``)."""
KEPT_PIECES_BYTES: int
"""The vector env's ``keep_pieces``: the most bytes of pieces its ``Batch`` keeps (beyond that
they are made each time)."""
STOP_MARGIN_FACTOR: float
"""The safety factor on the between-substep excursion bound of the flap-stop test."""
STEP_KEYS: tuple[str, ...]
"""The keys of a step spec (``rocket_env.specs.StepSpec``), every one required."""
DIST_KEYS: tuple[str, ...]
"""The keys of a disturbed spec (``rocket_env.specs.DisturbedSpec``), every one required."""

class Rockets:
    """Rockets flown directly, one per lane: ``consts`` ``(N_CONSTS, n)``
    (``plant.lane_constants``, one column a lane), the profiles' velocity and its slopes
    ``(N, n)`` (with ``lane_major``: ``(n, N)``, lane ``l``'s profile in row ``l``) and their
    samples ``n_grid`` ``(n,)`` int64, read in place."""

    def __init__(
        self,
        consts: np.ndarray,
        vel: np.ndarray,
        slope: np.ndarray,
        n_grid: np.ndarray,
        period: float,
        substeps: int,
        dt: float,
        lane_major: bool = False,
    ) -> None: ...
    def stages(
        self, lane: int, k: int, speed: tuple[float, float] | None = None, /
    ) -> tuple[np.ndarray, np.ndarray]: ...
    def pieces_advance(
        self,
        lane: int,
        k: int,
        x: np.ndarray,
        drive: np.ndarray,
        limit: float,
        disturbance: np.ndarray | None = None,
        speed: tuple[float, float] | None = None,
        /,
    ) -> np.ndarray: ...
    def advance(
        self,
        l0: int,
        k: int,
        x: np.ndarray,
        drive: np.ndarray,
        limit: float,
        disturbance: np.ndarray | None = None,
        speed: tuple[float, float] | None = None,
        /,
    ) -> np.ndarray: ...

def rk4_maps(z: np.ndarray, h: np.ndarray) -> np.ndarray: ...
def crossings(d: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...
def profiles(
    consts: np.ndarray, dt: float, n_max: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]: ...
def flight_rows(
    t_ctrl: np.ndarray,
    cmd: np.ndarray,
    altitude: np.ndarray,
    velocity: np.ndarray,
    n_grid: np.ndarray,
    dt: float,
    scales: tuple[float, float, float, float],
    rho: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]: ...
def interp_slopes(values: np.ndarray, dt: float) -> np.ndarray: ...
