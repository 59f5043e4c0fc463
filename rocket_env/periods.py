"""A control period's integration: the step tables and the compiled integrator's glue.

:func:`step_table` tabulates every control period of a flight of the equations of
:mod:`rocket_env.plant` (its RK4 pieces, their maps and each period's composed map);
:class:`StepTable` hands them to the compiled integrator (``rocket_env._kernel``), and
:func:`advance` integrates a period by it, the flap stop exact (:func:`rocket_env.plant.rk4_step`
is its reference form, the tests' oracle for a piece).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

import rocket_env._kernel as _kernel
from rocket_env.params import RocketParams
from rocket_env.plant import (
    N_DISTURBANCES,
    N_STATES,
    coefficients,
    disturbance_matrix,
    system_matrices,
)
from rocket_env.profile import FlightProfile

# The compiled step's constants, from one place (rocket_env/_kernel.c): the safety factor on
# the between-substep excursion bound (advance) and the most substeps a period may take.
STOP_MARGIN_FACTOR = _kernel.STOP_MARGIN_FACTOR
MAX_SUBSTEPS = _kernel.MAX_SUBSTEPS
_SAFE = 1.0 + 1e-9  # relative allowance for rounding in the cheap clearance bound


@dataclass(frozen=True)
class StepTable:
    """Precomputed integration of every control period of a flight.

    Control period ``k`` is integrated as the pieces ``first[k]`` to ``first[k + 1] - 1``:
    ``substeps`` equal RK4 steps, split once more where the rocket leaves the rail or the motor
    burns out, so that those jumps fall on a step boundary. ``a[j]`` holds ``A`` at the
    start, middle and end of piece ``j`` (evaluated just inside the piece: one-sided at a jump).

    Away from the flap stops the pieces are linear maps, so each period also has its composed
    map ``x -> phi[k] x + gamma[k] e_a`` (the same RK4 arithmetic, multiplied out once).
    ``servo[j]`` maps ``(delta, ddelta, e_a)`` of one servo to its ``(delta, ddelta)`` after
    ``j + 1`` of the equal substeps; :func:`advance` uses it to see whether a period can touch a
    stop, and takes the composed map when it cannot. ``servo_clear`` is a cheaper, looser form
    of the same test: with ``y = delta - e_a / c0`` the distance from the servo's equilibrium,
    ``servo[j] (delta, ddelta, e_a) = P_j (y, ddelta, e_a)``; bounding the deflection and the
    rate at every substep end by ``max_j |P_j|`` (entrywise) turns the test into
    ``w_y |y| + w_r |ddelta| + w_e |e_a| < limit (1 - m c0)``, and ``servo_clear`` holds
    ``(w_y, w_r, w_e, m c0)`` (``m`` the between-substep margin), rounding allowance included.
    ``gamma_w[k]`` (tabulated on request) is the composed map's column for the disturbance
    inputs ``w`` held over the period.
    """

    h: np.ndarray  # (n_pieces,) piece lengths (s)
    a: np.ndarray  # (n_pieces, 3, 9, 9)
    piece_phi: np.ndarray  # (n_pieces, 9, 9) each piece's RK4 map
    piece_gamma: np.ndarray  # (n_pieces, 9, 2)
    first: np.ndarray  # (n_periods + 1,)
    phi: np.ndarray  # (n_periods, 9, 9)
    gamma: np.ndarray  # (n_periods, 9, 2)
    uniform: np.ndarray  # (n_periods,) bool: the period is `substeps` equal pieces
    servo: np.ndarray  # (substeps, 2, 3)
    servo_accel_bound: float  # h^2/8 factor for the excursion between substep ends
    servo_c1: float  # servo coefficients (1/s, 1/s^2), for that bound
    servo_c0: float
    servo_clear: tuple[float, float, float, float]  # the cheap clearance bound, see below
    gamma_w: np.ndarray | None = None  # (n_periods, 9, 2) disturbance columns, if tabulated

    def __getstate__(self) -> dict[str, Any]:
        """Pickled (and copied) without the compiled view, which is made again on use."""
        state = self.__dict__.copy()
        state.pop("kernel", None)
        return state

    @cached_property
    def kernel(self) -> _kernel.Table:
        """These arrays for the compiled integrator (:func:`advance`), made on first use."""
        return _kernel.Table(
            self.phi,
            self.gamma,
            self.uniform,
            self.servo,
            self.servo_clear,
            self.servo_c0,
            self.servo_c1,
            self.servo_accel_bound,
            self.first,
            self.h,
            self.a,
            self.piece_phi,
            self.piece_gamma,
            self.gamma_w,
        )


def _rk4_maps(a: np.ndarray, b: np.ndarray, h: np.ndarray) -> np.ndarray:
    """The RK4 step of ``z' = [[A, B], [0, 0]] z`` as matrices, batched over pieces.

    ``a`` is ``(n, 3, m, m)`` (start, middle, end), ``b`` ``(m, r)`` or, for an input matrix
    that varies like ``A``, ``(n, 3, m, r)``; ``h`` is ``(n,)``; returns
    ``(n, m + r, m + r)``, the exact linear map that one RK4 step applies to ``(x, e)``. The
    arithmetic is the compiled ``rocket_env._kernel.rk4_maps``', the one the vector env uses
    for the periods it integrates without a table, so both make the same maps to the bit.
    """
    n, _, m, _ = a.shape
    r = b.shape[-1]
    aug = np.zeros((n, 3, m + r, m + r))
    aug[:, :, :m, :m] = a
    aug[:, :, :m, m:] = b
    out: np.ndarray = _kernel.rk4_maps(aug, np.ascontiguousarray(h, dtype=float))
    return out


def _layout(
    params: RocketParams,
    profile: FlightProfile,
    period: float,
    substeps: int,
    periods: np.ndarray,
    servo_speed: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The pieces of control periods ``periods`` (indices): ``(first, h, a, b)`` as in
    :class:`StepTable` (``first`` indexes ``h`` and ``a`` per period) and ``B``;
    ``servo_speed`` as in :func:`system_matrices`."""
    jumps = np.array([profile.rail_exit_time_s, params.burn_time_s])
    # Every period's substep edges at once (the same floating-point operations, period by
    # period, as k * period + period * j / substeps); only a period that holds a jump is split.
    grid = periods[:, None] * period + period * np.arange(substeps + 1) / substeps
    inside = (jumps[None, :] > grid[:, :1] + 1e-9) & (jumps[None, :] < grid[:, -1:] - 1e-9)
    edges = list(grid)
    for k in np.flatnonzero(inside.any(axis=1)):
        edges[k] = np.unique(np.concatenate([grid[k], jumps[inside[k]]]))
    counts = np.array([e.size - 1 for e in edges])
    first = np.concatenate([[0], np.cumsum(counts)])
    t0 = np.concatenate([e[:-1] for e in edges])
    t1 = np.concatenate([e[1:] for e in edges])
    eps = 1e-9 * period
    t_stage = np.stack([t0 + eps, 0.5 * (t0 + t1), t1 - eps], axis=-1)
    a, b = system_matrices(params, coefficients(params, profile, t_stage), servo_speed)
    return first, t1 - t0, a, b


_CHANNELS = (np.arange(0, 4), np.arange(4, 9))  # roll's states (driven by e_r), pitch's (e_p)


def _block_maps(
    a: np.ndarray, b: np.ndarray, h: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The pieces' RK4 maps (:func:`_rk4_maps`) channel by channel: ``(states, inputs,
    maps)`` per block of the plant that does not couple to the others.

    Roll and pitch do not couple (``system_matrices``), so each channel's map is that of its
    own 4 (5) states and the inputs that enter them: a quarter of the arithmetic of the whole
    plant's, the same numbers (the whole map's other entries are exactly zero). ``b`` is
    ``(9, r)`` or, varying like ``A``, ``(n, 3, 9, r)``; each input belongs to the channel
    whose rows it enters (the drives ``e_r``, ``e_p``; of the disturbance inputs,
    ``DISTURBANCE_COLUMNS``, the roll-flap bias the roll channel's, the wind the pitch
    channel's). Should ``A`` couple the channels, or an input enter both, the whole plant is
    one block.
    """
    roll, pitch = _CHANNELS
    enters = np.any(b != 0.0, axis=tuple(range(b.ndim - 2)))  # (9, r): rows each input enters
    in_roll, in_pitch = enters[roll].any(axis=0), enters[pitch].any(axis=0)
    coupled = (
        np.any(a[..., roll[:, None], pitch])
        or np.any(a[..., pitch[:, None], roll])
        or np.any(in_roll & in_pitch)
    )
    inputs = np.arange(b.shape[-1])
    blocks = (
        [(np.arange(N_STATES), inputs)]
        if coupled
        else [(roll, inputs[~in_pitch]), (pitch, inputs[in_pitch])]
    )
    return [
        (states, cols, _rk4_maps(a[..., states[:, None], states], b[..., states[:, None], cols], h))
        for states, cols in blocks
    ]


def step_table(
    params: RocketParams,
    profile: FlightProfile,
    period: float,
    n_periods: int,
    substeps: int,
    *,
    disturbance_inputs: bool = False,
    servo_speed: tuple[float, float] | None = None,
) -> StepTable:
    """Tabulate the integration of ``n_periods`` control periods of length ``period`` (s).

    ``disturbance_inputs`` also tabulates ``gamma_w``; ``servo_speed`` slows the servos (see
    :func:`system_matrices`) and turns the composed map off (its stop check assumes the
    nominal servo for both channels), so every period is integrated piece by piece.
    """
    first, h, a, b = _layout(params, profile, period, substeps, np.arange(n_periods), servo_speed)
    counts = np.diff(first)
    uniform = counts == substeps
    piece_phi = np.zeros((len(h), N_STATES, N_STATES))
    piece_gamma = np.zeros((len(h), N_STATES, 2))
    phi = np.zeros((n_periods, N_STATES, N_STATES))
    gamma = np.zeros((n_periods, N_STATES, 2))
    for states, inputs, maps in _block_maps(a, b, h):
        m = len(states)
        rows = states[:, None]
        piece_phi[:, rows, states] = maps[:, :m, :m]
        piece_gamma[:, rows, inputs] = maps[:, :m, m:]
        composed = _compose(maps, first, uniform, substeps)
        phi[:, rows, states] = composed[:, :m, :m]
        gamma[:, rows, inputs] = composed[:, :m, m:]
    gamma_w = None
    if disturbance_inputs:  # the same composition with B_w as the input matrix
        gamma_w = np.zeros((n_periods, N_STATES, N_DISTURBANCES))
        for states, inputs, maps in _block_maps(a, disturbance_matrix(a), h):
            m = len(states)
            gamma_w[:, states[:, None], inputs] = _compose(maps, first, uniform, substeps)[
                :, :m, m:
            ]
    # One servo's own map over j equal substeps (its rows of A do not vary in time).
    hs = period / substeps
    servo_a = a[0, 0][np.ix_([0, 1], [0, 1])]
    one = _rk4_maps(np.broadcast_to(servo_a, (1, 3, 2, 2)), b[[0, 1]][:, [0]], np.array([hs]))[0]
    servo = np.empty((substeps, 2, 3))
    acc = np.eye(3)
    for j in range(substeps):
        acc = one @ acc
        servo[j] = acc[:2]
    c0 = params.servo_stiffness_per_s2
    about_rest = servo.copy()  # the same maps on (y, ddelta, e_a), y = delta - e_a / c0
    about_rest[:, :, 2] += servo[:, :, 0] / c0
    peak = np.abs(about_rest).max(axis=0) * _SAFE  # (2, 3): rows deflection, rate
    margin = STOP_MARGIN_FACTOR * hs * hs / 8.0
    c1 = params.servo_damping_per_s
    weights = peak[0] + margin * c1 * peak[1]
    weights[2] += margin
    return StepTable(
        h=h,
        a=a,
        piece_phi=piece_phi,
        piece_gamma=piece_gamma,
        first=first,
        phi=phi,
        gamma=gamma,
        uniform=uniform if servo_speed is None else np.zeros_like(uniform),
        servo=servo,
        servo_accel_bound=hs * hs / 8.0,
        servo_c1=params.servo_damping_per_s,
        servo_c0=c0,
        servo_clear=(float(weights[0]), float(weights[1]), float(weights[2]), margin * c0),
        gamma_w=gamma_w,
    )


def _compose(maps: np.ndarray, first: np.ndarray, uniform: np.ndarray, substeps: int) -> np.ndarray:
    """Each period's pieces' maps multiplied out: the periods of ``substeps`` equal pieces all
    at once (a stack of the same matrix products), the split ones one by one."""
    composed = np.empty((uniform.size, *maps.shape[1:]))
    starts = first[:-1][uniform]
    m = maps[starts]
    for j in range(1, substeps):
        m = maps[starts + j] @ m
    composed[uniform] = m
    for k in np.flatnonzero(~uniform):
        m = maps[first[k]]
        for j in range(first[k] + 1, first[k + 1]):
            m = maps[j] @ m
        composed[k] = m
    return composed


def advance(
    x: np.ndarray,
    drive: np.ndarray,
    table: StepTable,
    k: int,
    limit_rad: float,
    disturbance: np.ndarray | None = None,
) -> np.ndarray:
    """Integrate control period ``k`` of ``table`` from state ``x`` with ``e_a = drive`` held.

    A period in which no flap can reach its stop takes the composed linear map (one
    matrix-vector product): the servo's own maps bound each flap's path over the period
    (``StepTable.servo_clear``, then the substep ends). So does one in which a flap sits still
    on its stop, pushed outward, for all of it: its drive replaced by ``c0 delta``, which holds
    the free servo where it is, and the flap put back on the stop. The others are integrated
    piece by piece, each piece by its RK4 map unless a flap is on or crosses its stop, where
    :func:`rk4_step`'s exact split is made. The compiled integrator
    (``rocket_env._kernel``, through ``table.kernel``) does all of it; :func:`rk4_step` is
    its reference form, the tests' oracle for a piece.

    A batch ``x`` of shape ``(n, 9)`` goes to :func:`advance_batch`. ``disturbance`` (``w =
    (alpha_w, delta_b)``, rad, held over the period) needs a table built with
    ``disturbance_inputs=True`` (``ValueError`` otherwise).
    """
    if x.ndim == 2:
        return advance_batch(x, drive, table, k, limit_rad, disturbance)
    w = None if disturbance is None else disturbance[None]
    out: np.ndarray = table.kernel.advance(x[None], drive[None], k, limit_rad, w)[0][0]
    return out


def advance_batch(
    x: np.ndarray,
    drive: np.ndarray,
    table: StepTable,
    k: int | np.ndarray,
    limit_rad: float,
    disturbance: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`advance` for a batch of states ``(n, 9)`` sharing one ``table``, all at period
    ``k`` (an int) or each at its own (``k`` of shape ``(n,)``); ``disturbance`` ``(n, 2)``.
    Each state gets exactly what :func:`advance` gives it alone (the same compiled code)."""
    out: np.ndarray = table.kernel.advance(x, drive, k, limit_rad, disturbance)[0]
    return out
