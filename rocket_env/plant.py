r"""The rocket's attitude dynamics: one pure description shared by every user.

The single env, the linearisation (:func:`linearize`, :func:`transfer_functions`), the
classical baselines and the tests' reference integrator all call the functions here; the
equations exist nowhere else.

State (rad, rad/s), the servo's in the thesis's own form :math:`\delta'' + c_1\delta' +
c_0\delta = e_a`:

=====  ============  ==========================================
index  name          meaning
=====  ============  ==========================================
0      ``delta_r``   roll flap deflection (rad)
1      ``ddelta_r``  roll flap rate (rad/s)
2      ``phi``       roll angle (rad)
3      ``p``         roll rate (rad/s)
4      ``delta_p``   pitch flap deflection (rad)
5      ``ddelta_p``  pitch flap rate (rad/s)
6      ``alpha``     angle of attack (rad)
7      ``theta``     pitch angle from vertical (rad)
8      ``q``         pitch rate (rad/s)
=====  ============  ==========================================

Inputs: the servo drives :math:`e_{a,r}, e_{a,p}` (rad; the servo's DC gain is
:math:`1/c_0`, so :math:`e_a = c_0\delta_{cmd}` holds a flap at :math:`\delta_{cmd}`).

Equations (thesis §4.3, §4.4 and Appendix D, multiplied through by :math:`S\bar q`; they
stay finite as :math:`U \to 0` except the gravity term, see below):

.. math::

    I_{xx}\dot p &= \bar q S d\,[C_{l_\delta}\delta_r + \tfrac{d}{2U} C_{l_p} p] - J_r(t)\,p \\
    \dot\alpha &= q + \tfrac{\bar q S}{m U}(C_{z_\alpha}\alpha + C_{z_\delta}\delta_p)
                 - \tfrac{g}{U}\sin\Theta_0\,\theta \\
    I_{yy}\dot q &= \bar q S d\,[C_{m_\delta}\delta_p + C_{m_\alpha}\alpha
                 + \tfrac{d}{2U}(C_{m_{\dot\alpha}}\dot\alpha + C_{m_q} q)] - J_p(t)\,q

with :math:`\dot\phi = p`, :math:`\dot\theta = q`. :math:`J_r, J_p` are the jet-damping
coefficients, the momentum flux of the exhaust: :math:`\dot m k^2` in roll (:math:`k` the
exhaust's radius of gyration) and :math:`\dot m l^2` in pitch (:math:`l` the nozzle-to-CG
arm) during the burn, zero after burnout. Their magnitudes are this project's estimate, not
the thesis's (``docs/thesis-notes.md``, jet damping). On the launch rail
the attitude is held (its derivatives are zero); the servos move. :math:`g/U` is evaluated with
:math:`U \ge` ``MIN_AIRSPEED_FPS``, which only matters in the last hundredths of a second before
apogee, where the episode ends.

The flap stop: after every integration step a deflection past the limit is put back on the
limit and an outward flap rate is zeroed, so the servo state never passes the limit.

Disturbance inputs (:mod:`rocket_env.disturbances`, all zero unless asked for): a wind angle
of attack :math:`\alpha_w` (rad) that the aerodynamic terms see added to :math:`\alpha`, and
a roll-flap bias :math:`\delta_b` (rad, fin misalignment) that the roll moment sees added to
:math:`\delta_r`. Both enter through columns of ``A`` itself (``DISTURBANCE_COLUMNS``):

.. math::

    \dot\alpha \mathrel{+}= Z_\alpha \alpha_w, \quad
    \dot q \mathrel{+}= (M_\alpha + M_{\dot\alpha} Z_\alpha)\,\alpha_w, \quad
    \dot p \mathrel{+}= L_\delta \delta_b

so the :math:`C_{m_{\dot\alpha}}` term sees the :math:`\dot\alpha` that the wind's normal force
causes, not the rate of the wind angle itself (the disturbance is held over a control period,
its own rate would be a train of impulses). :func:`servo_path` and :func:`advance_rate_limited`
add a servo rate limit: the flap rate is held at the limit as the stop holds the deflection.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.optimize import brentq

import rocket_env._kernel as _kernel
from rocket_env.params import RocketParams
from rocket_env.profile import FlightProfile

if TYPE_CHECKING:
    import control

N_STATES = 9
STATE_NAMES = (
    "delta_r",
    "ddelta_r",
    "phi",
    "p",
    "delta_p",
    "ddelta_p",
    "alpha",
    "theta",
    "q",
)
ROLL, PITCH = 2, 7  # indices of the two attitude angles
FLAPS = (0, 4)  # indices of the two flap deflections
MIN_AIRSPEED_FPS = 1.0  # floor on U in the g/U gravity term only
# The compiled step's constants, from one place (rocket_env/_kernel.c): the safety factor on
# the between-substep excursion bound (advance) and the most substeps a period may take.
STOP_MARGIN_FACTOR = _kernel.STOP_MARGIN_FACTOR
MAX_SUBSTEPS = _kernel.MAX_SUBSTEPS
_SAFE = 1.0 + 1e-9  # relative allowance for rounding in the cheap clearance bound
# Disturbance inputs: (row of x', column of A, index in the disturbance vector). The wind
# angle alpha_w (index 0) enters as alpha does in the aerodynamic rows; the roll-flap bias
# delta_b (index 1) as delta_r does in the roll moment.
DISTURBANCE_COLUMNS = ((6, 6, 0), (8, 6, 0), (3, 0, 1))
N_DISTURBANCES = 2
N_LANE_CONSTANTS = _kernel.N_CONSTS  # the constants of lane_constants


@dataclass(frozen=True)
class Coefficients:
    """The time-varying coefficients of the linear equations, as arrays over time.

    Each attribute has the shape of the times it was evaluated at.
    ``free`` is 1 once the rocket has left the launch rail, 0 before.
    """

    l_delta: np.ndarray  # roll acceleration per flap, qbar S d Cl_delta / Ixx (1/s^2)
    l_p: np.ndarray  # roll damping, aerodynamic plus jet (1/s)
    z_alpha: np.ndarray  # qbar S Cz_alpha / (m U) (1/s)
    z_delta: np.ndarray  # qbar S Cz_delta / (m U) (1/s)
    g_theta: np.ndarray  # g sin(Theta0) / U (1/s)
    m_alpha: np.ndarray  # qbar S d Cm_alpha / Iyy (1/s^2)
    m_delta: np.ndarray  # qbar S d Cm_delta / Iyy (1/s^2)
    m_q: np.ndarray  # pitch damping, aerodynamic plus jet (1/s)
    m_alphadot: np.ndarray  # qbar S d (d / 2U) Cm_alphadot / Iyy (dimensionless)
    free: np.ndarray  # 1 off the rail, 0 on it


def mass(params: RocketParams, t: float | np.ndarray) -> np.ndarray:
    """Mass (slug) at flight time ``t``: linear during the burn, constant after."""
    frac = np.clip(np.asarray(t, dtype=float) / params.burn_time_s, 0.0, 1.0)
    return params.total_mass_slug - params.fuel_mass_slug * frac


def inertias(params: RocketParams, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Ixx, Iyy) in slug ft^2 at flight time ``t``: linear during the burn (Table 2.1)."""
    frac = np.clip(np.asarray(t, dtype=float) / params.burn_time_s, 0.0, 1.0)
    ixx = (
        params.ixx_initial_slug_ft2
        + (params.ixx_final_slug_ft2 - params.ixx_initial_slug_ft2) * frac
    )
    iyy = (
        params.iyy_initial_slug_ft2
        + (params.iyy_final_slug_ft2 - params.iyy_initial_slug_ft2) * frac
    )
    return ixx, iyy


def jet_damping(params: RocketParams, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(J_roll, J_pitch) in ft lbf s/rad: mdot k^2 and mdot l^2 while the motor burns, zero
    after (``RocketParams.jet_damping_roll``, ``jet_damping_pitch``)."""
    burning = (np.asarray(t, dtype=float) < params.burn_time_s).astype(float)
    return params.jet_damping_roll * burning, params.jet_damping_pitch * burning


def coefficients(
    params: RocketParams, profile: FlightProfile, t: float | np.ndarray
) -> Coefficients:
    """Evaluate the equations' coefficients at flight time(s) ``t`` (s)."""
    t = np.asarray(t, dtype=float)
    p = params
    rho, s, d = p.air_density_slug_ft3, p.reference_area_ft2, p.diameter_ft
    u = profile.velocity(t)
    qsd = 0.5 * rho * u * u * s * d  # qbar S d (ft lbf)
    half_rho_u_s = 0.5 * rho * u * s  # qbar S / U, finite at U = 0 (slug/s)
    quarter_rho_u_s_d2 = 0.25 * rho * u * s * d * d  # qbar S d * d / (2U) (slug ft^2/s)
    m = mass(p, t)
    ixx, iyy = inertias(p, t)
    j_roll, j_pitch = jet_damping(p, t)
    return Coefficients(
        l_delta=qsd * p.cl_delta / ixx,
        l_p=(quarter_rho_u_s_d2 * p.cl_p - j_roll) / ixx,
        z_alpha=half_rho_u_s * p.cz_alpha / m,
        z_delta=half_rho_u_s * p.cz_delta / m,
        g_theta=p.gravity_ft_s2
        * math.sin(math.radians(p.initial_pitch_deg))
        / np.maximum(u, MIN_AIRSPEED_FPS),
        m_alpha=qsd * p.cm_alpha / iyy,
        m_delta=qsd * p.cm_delta / iyy,
        m_q=(quarter_rho_u_s_d2 * p.cm_q - j_pitch) / iyy,
        m_alphadot=quarter_rho_u_s_d2 * p.cm_alphadot / iyy,
        free=(t >= profile.rail_exit_time_s).astype(float),
    )


def lane_constants(params: RocketParams, rail_exit_s: float) -> tuple[float, ...]:
    """What :func:`coefficients` and :func:`system_matrices` read of a rocket, each computed as
    they compute it, in the order of ``rocket_env._kernel``'s constants (``R_*``): the compiled
    integrator's direct periods evaluate ``A`` from these and the flight profile with the same
    operations, to the bit (``tests/test_kernel.py``). ``rail_exit_s`` is the profile's."""
    p = params
    rho = p.air_density_slug_ft3
    return (
        0.5 * rho,
        0.25 * rho,
        p.reference_area_ft2,
        p.diameter_ft,
        p.gravity_ft_s2 * math.sin(math.radians(p.initial_pitch_deg)),
        p.burn_time_s,
        p.total_mass_slug,
        p.fuel_mass_slug,
        p.ixx_initial_slug_ft2,
        p.ixx_final_slug_ft2 - p.ixx_initial_slug_ft2,
        p.iyy_initial_slug_ft2,
        p.iyy_final_slug_ft2 - p.iyy_initial_slug_ft2,
        p.jet_damping_roll,
        p.jet_damping_pitch,
        p.cl_delta,
        p.cl_p,
        p.cz_alpha,
        p.cz_delta,
        p.cm_alpha,
        p.cm_delta,
        p.cm_q,
        p.cm_alphadot,
        rail_exit_s,
        p.servo_stiffness_per_s2,
        p.servo_damping_per_s,
    )


def system_matrices(
    params: RocketParams, c: Coefficients, servo_speed: tuple[float, float] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The plant as ``x' = A x + B e_a``: ``A`` of shape ``(*t.shape, 9, 9)``, ``B`` ``(9, 2)``.

    ``alpha'`` appears in the pitch-moment equation (through ``Cm_alphadot``); it is
    substituted, so ``A`` is explicit. ``servo_speed`` scales each servo's natural frequency
    (roll, pitch), its damping ratio kept: ``c0 -> s^2 c0``, ``c1 -> s c1`` (a slowed servo).
    """
    shape = np.shape(c.free)
    a = np.zeros((*shape, N_STATES, N_STATES))
    c0, c1 = params.servo_stiffness_per_s2, params.servo_damping_per_s
    speeds = (1.0, 1.0) if servo_speed is None else servo_speed
    for i, s in zip(FLAPS, speeds, strict=True):  # delta'' = e - c1 delta' - c0 delta
        a[..., i, i + 1] = 1.0
        a[..., i + 1, i] = -c0 * s * s  # exact for s = 1
        a[..., i + 1, i + 1] = -c1 * s
    f = c.free
    a[..., 2, 3] = f  # phi' = p
    a[..., 3, 0] = f * c.l_delta
    a[..., 3, 3] = f * c.l_p
    # alpha' = q + Za alpha + Zd delta_p - G theta
    a[..., 6, 4] = f * c.z_delta
    a[..., 6, 6] = f * c.z_alpha
    a[..., 6, 7] = -f * c.g_theta
    a[..., 6, 8] = f
    a[..., 7, 8] = f  # theta' = q
    # q' = Ma alpha + Md delta_p + Mq q + Mad alpha'
    a[..., 8, 4] = f * (c.m_delta + c.m_alphadot * c.z_delta)
    a[..., 8, 6] = f * (c.m_alpha + c.m_alphadot * c.z_alpha)
    a[..., 8, 7] = -f * c.m_alphadot * c.g_theta
    a[..., 8, 8] = f * (c.m_q + c.m_alphadot)
    b = np.zeros((N_STATES, 2))
    b[1, 0] = 1.0
    b[5, 1] = 1.0
    return a, b


def held_at_stop(
    x: np.ndarray, drive: np.ndarray, a: np.ndarray, limit_rad: float
) -> np.ndarray | None:
    """Which flaps sit on their stop and are pushed outward, shape ``(..., 2)``; ``None`` when
    no flap is on its stop (the common case, checked cheaply). ``a`` is ``A`` (its servo rows).

    A held flap stays on the stop for as long as the drive is held: its own dynamics do not
    involve the airframe, and on the stop its rate is zero, so its outward acceleration
    ``e_a - c0 limit`` does not change. Integrators decide this once, at the start of a step,
    and pass it to :func:`derivative`; deciding it again at the RK4 stages would stop a flap
    that is only crossing the stop within the step, which the step split handles instead.
    """
    if x.ndim == 1:  # one state: plain float checks are cheaper than array ones
        if abs(x[0]) < limit_rad and abs(x[4]) < limit_rad:
            return None
    elif not np.any(np.abs(x[..., FLAPS]) >= limit_rad):
        return None
    held = []
    for j, i in enumerate(FLAPS):
        side = np.sign(x[..., i])
        accel = a[..., i + 1, i] * x[..., i] + a[..., i + 1, i + 1] * x[..., i + 1] + drive[..., j]
        held.append(
            (np.abs(x[..., i]) >= limit_rad) & (side * x[..., i + 1] >= 0.0) & (side * accel >= 0.0)
        )
    return np.stack(held, axis=-1)


def derivative(
    x: np.ndarray,
    drive: np.ndarray,
    a: np.ndarray,
    held: np.ndarray | None = None,
    disturbance: np.ndarray | None = None,
) -> np.ndarray:
    """``x' = A x + B e_a (+ B_w w)``, with the deflection and rate of ``held`` flaps frozen
    (see :func:`held_at_stop`); ``disturbance`` is ``w = (alpha_w, delta_b)`` (rad), entering
    through ``DISTURBANCE_COLUMNS``."""
    k = _matvec(a, x)
    k[..., 1] += drive[..., 0]
    k[..., 5] += drive[..., 1]
    if disturbance is not None:
        for row, col, j in DISTURBANCE_COLUMNS:
            k[..., row] += a[..., row, col] * disturbance[..., j]
    if held is not None:
        for j, i in enumerate(FLAPS):
            k[..., i] = np.where(held[..., j], 0.0, k[..., i])
            k[..., i + 1] = np.where(held[..., j], 0.0, k[..., i + 1])
    return k


def disturbance_matrix(a: np.ndarray) -> np.ndarray:
    """``B_w`` of ``x' = A x + B e_a + B_w w`` for ``A`` of shape ``(..., 9, 9)``: shape
    ``(..., 9, 2)``, the entries of ``DISTURBANCE_COLUMNS``."""
    bw = np.zeros((*a.shape[:-2], N_STATES, N_DISTURBANCES))
    for row, col, j in DISTURBANCE_COLUMNS:
        bw[..., row, j] = a[..., row, col]
    return bw


def _matvec(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A x`` for one matrix (shared by a batch of states) or one matrix per state."""
    if a.ndim == 2:
        return x @ a.T
    return np.einsum("...ij,...j->...i", a, x)


def _rk4(
    x: np.ndarray,
    drive: np.ndarray,
    a0: np.ndarray,
    ah: np.ndarray,
    a1: np.ndarray,
    h: float | np.ndarray,
    limit_rad: float,
    w: np.ndarray | None = None,
) -> np.ndarray:
    held = held_at_stop(x, drive, a0, limit_rad)
    k1 = derivative(x, drive, a0, held, w)
    k2 = derivative(x + 0.5 * h * k1, drive, ah, held, w)
    k3 = derivative(x + 0.5 * h * k2, drive, ah, held, w)
    k4 = derivative(x + h * k3, drive, a1, held, w)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4_step(
    x: np.ndarray,
    drive: np.ndarray,
    a0: np.ndarray,
    a_half: np.ndarray,
    a1: np.ndarray,
    h: float,
    limit_rad: float,
    disturbance: np.ndarray | None = None,
) -> np.ndarray:
    """One RK4 step of length ``h`` of :func:`derivative`, ``e_a = drive`` (and the
    ``disturbance``, if any) held.

    ``a0, a_half, a1`` are ``A`` at the step's start, middle and end (one matrix, or one per
    state of a batch ``x`` of shape ``(n, 9)``). A step in which a flap would run past its
    stop is split where it reaches the stop (located on the step's cubic Hermite interpolant),
    the flap is stopped there (outward rate zeroed), and the rest of the step is integrated
    from there, so the stop is met at the right time whatever ``h`` is.
    """
    x_new = _rk4(x, drive, a0, a_half, a1, h, limit_rad, disturbance)
    return _stop_split(x, x_new, drive, (a0, a_half, a1), h, limit_rad, disturbance)


def _stop_split(
    x: np.ndarray,
    x_new: np.ndarray,
    drive: np.ndarray,
    stages: tuple[np.ndarray, np.ndarray, np.ndarray],
    h: float,
    limit_rad: float,
    w: np.ndarray | None = None,
) -> np.ndarray:
    """``x_new``, the unsplit step from ``x`` (one state), integrated again split at the stop
    (:func:`_split_at_stop`) if a flap runs past it; ``w`` the disturbance."""
    if not (np.abs(x_new[list(FLAPS)]) > limit_rad).any():
        return x_new
    return _split_at_stop(x, x_new, drive, stages, 0.0, 1.0, h, limit_rad, 0, w)


def _a_at(stages: tuple[np.ndarray, np.ndarray, np.ndarray], tau: float | np.ndarray) -> np.ndarray:
    """``A`` at fraction ``tau`` of the step: the quadratic through its start, middle, end."""
    a0, ah, a1 = stages
    return (
        (2.0 * (tau - 0.5) * (tau - 1.0)) * a0
        - (4.0 * tau * (tau - 1.0)) * ah
        + (2.0 * tau * (tau - 0.5)) * a1
    )


def _stop_flaps(x: np.ndarray, limit_rad: float) -> np.ndarray:
    """Put a flap past (or at) its stop on the stop and zero its outward rate, in place."""
    for i in FLAPS:
        if abs(x[i]) >= limit_rad * (1.0 - 1e-12):
            side = math.copysign(1.0, x[i])
            x[i] = side * limit_rad
            if side * x[i + 1] > 0.0:
                x[i + 1] = 0.0
    return x


def _hermite(tau: Any, d0: Any, m0: Any, d1: Any, m1: Any) -> Any:
    """The cubic Hermite interpolant at ``tau`` in [0, 1] of values ``d0, d1`` and scaled
    slopes ``m0, m1`` (floats, or arrays elementwise)."""
    s2, s3 = tau * tau, tau * tau * tau
    return (
        (2 * s3 - 3 * s2 + 1) * d0
        + (s3 - 2 * s2 + tau) * m0
        + (-2 * s3 + 3 * s2) * d1
        + (s3 - s2) * m1
    )


def _split_at_stop(
    x0: np.ndarray,
    x1: np.ndarray,
    drive: np.ndarray,
    stages: tuple[np.ndarray, np.ndarray, np.ndarray],
    t0: float,
    t1: float,
    h: float,
    limit_rad: float,
    depth: int,
    w: np.ndarray | None = None,
) -> np.ndarray:
    """Integrate one state over fractions ``[t0, t1]`` of a step, splitting at flap stops.

    ``x1`` is the unsplit RK4 result over the interval. The first crossing of a stop is found
    by bisection on the cubic Hermite interpolant of the deflection; the interval is then
    integrated up to it, the flap stopped, and the remainder integrated the same way.
    """
    span = (t1 - t0) * h
    tau_hit = 1.0
    for i in FLAPS:
        if abs(x1[i]) <= limit_rad:
            continue
        side = math.copysign(1.0, x1[i])
        d0, d1 = side * x0[i] - limit_rad, side * x1[i] - limit_rad
        m0, m1 = side * x0[i + 1] * span, side * x1[i + 1] * span
        lo, hi = 0.0, 1.0
        if d0 < 0.0:
            for _ in range(40):  # bisection: 1e-12 of the interval
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if _hermite(mid, d0, m0, d1, m1) < 0.0 else (lo, mid)
            tau_hit = min(tau_hit, hi)
        else:
            tau_hit = 0.0
    t_hit = t0 + tau_hit * (t1 - t0)
    if depth >= 4 or t_hit >= t1:
        return _stop_flaps(x1.copy(), limit_rad)
    if t_hit > t0:
        a = (_a_at(stages, t0), _a_at(stages, 0.5 * (t0 + t_hit)), _a_at(stages, t_hit))
        x_hit = _rk4(x0, drive, *a, (t_hit - t0) * h, limit_rad, w)
    else:
        x_hit = x0.copy()
    x_hit = _stop_flaps(x_hit, limit_rad)
    a = (_a_at(stages, t_hit), _a_at(stages, 0.5 * (t_hit + t1)), _a_at(stages, t1))
    x_end = _rk4(x_hit, drive, *a, (t1 - t_hit) * h, limit_rad, w)
    if np.all(np.abs(x_end[list(FLAPS)]) <= limit_rad):
        return x_end
    return _split_at_stop(x_hit, x_end, drive, stages, t_hit, t1, h, limit_rad, depth + 1, w)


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
    ``(n, m + r, m + r)``, the exact linear map that one RK4 step applies to ``(x, e)``.
    """
    n, _, m, _ = a.shape
    r = b.shape[-1]
    aug = np.zeros((n, 3, m + r, m + r))
    aug[:, :, :m, :m] = a
    aug[:, :, :m, m:] = b
    eye = np.eye(m + r)
    hh = h[:, None, None]
    k1 = aug[:, 0]
    k2 = aug[:, 1] @ (eye + 0.5 * hh * k1)
    k3 = aug[:, 1] @ (eye + 0.5 * hh * k2)
    k4 = aug[:, 2] @ (eye + hh * k3)
    return eye + (hh / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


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


def period_pieces(
    params: RocketParams,
    profile: FlightProfile,
    period: float,
    substeps: int,
    k: int,
    servo_speed: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(h, a, piece_phi, piece_gamma)`` of control period ``k``'s pieces, bit for bit those
    of :func:`step_table`'s table of the flight with the same ``servo_speed`` (for
    :func:`integrate_pieces`)."""
    _, h, a, b = _layout(params, profile, period, substeps, np.array([k]), servo_speed)
    piece_phi = np.zeros((len(h), N_STATES, N_STATES))
    piece_gamma = np.zeros((len(h), N_STATES, 2))
    for states, inputs, maps in _block_maps(a, b, h):
        m = len(states)
        piece_phi[:, states[:, None], states] = maps[:, :m, :m]
        piece_gamma[:, states[:, None], inputs] = maps[:, :m, m:]
    return h, a, piece_phi, piece_gamma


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


def integrate_pieces(
    x: np.ndarray,
    drive: np.ndarray,
    pieces: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    table: StepTable,
    limit_rad: float,
    disturbance: np.ndarray | None = None,
) -> np.ndarray:
    """One control period of state ``x`` integrated piece by piece from its pieces ``(h, a,
    piece_phi, piece_gamma)`` (:func:`period_pieces`), exactly as :func:`advance` integrates a
    period that needs its pieces (with ``disturbance`` held over it, as there); ``table``
    gives the servo's data."""
    h, a, piece_phi, piece_gamma = pieces
    one = dataclasses.replace(  # a table of that one period: its pieces, no composed map
        table,
        h=h,
        a=a,
        piece_phi=piece_phi,
        piece_gamma=piece_gamma,
        first=np.array([0, len(h)]),
        phi=np.zeros((1, N_STATES, N_STATES)),
        gamma=np.zeros((1, N_STATES, 2)),
        uniform=np.zeros(1, dtype=bool),
        gamma_w=None if disturbance is None else np.zeros((1, N_STATES, N_DISTURBANCES)),
    ).kernel
    w = None if disturbance is None else disturbance[None]
    out: np.ndarray = one.advance(x[None], drive[None], 0, limit_rad, w)[0][0]
    return out


# --- servo rate limit ------------------------------------------------------------------

SERVO_FREE, SERVO_RATE_HELD, SERVO_STOPPED = 0, 1, 2
_EVENT_GRID = 64  # points per control period on which a free servo's events are looked for


def _free_servo(
    d0: float, r0: float, e: float, c0: float, c1: float, tau: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Deflection and rate of the linear servo ``d'' = e - c1 d' - c0 d`` a time ``tau`` after
    ``(d0, r0)``, exactly: ``exp(M tau)`` of its matrix ``M`` about the equilibrium ``e / c0``
    by Sylvester's formula over the eigenvalues ``l1, l2`` (the repeated-root form when they
    meet), checked against ``scipy.linalg.expm`` in the tests."""
    tau = np.atleast_1d(np.asarray(tau, dtype=float))
    z0 = np.array([d0 - e / c0, r0])
    root = np.sqrt(complex(c1 * c1 - 4.0 * c0))
    l1, l2 = 0.5 * (-c1 + root), 0.5 * (-c1 - root)
    if abs(root) > 1e-6 * max(1.0, abs(l1)):
        e1, e2 = np.exp(l1 * tau), np.exp(l2 * tau)
        f0 = (l1 * e2 - l2 * e1) / (l1 - l2)  # exp(M tau) = f0 I + f1 M
        f1 = (e1 - e2) / (l1 - l2)
    else:
        lam = -0.5 * c1
        f1 = tau * np.exp(lam * tau)
        f0 = np.exp(lam * tau) - lam * f1
    f0, f1 = np.real(f0), np.real(f1)
    d = f0 * z0[0] + f1 * z0[1]
    r = f0 * z0[1] + f1 * (-c0 * z0[0] - c1 * z0[1])
    return d + e / c0, r


def _servo_mode(
    d: float, r: float, e: float, c0: float, c1: float, limit: float, rate_limit: float
) -> tuple[int, float, float]:
    """The mode a servo at ``(d, r)`` moves on in, and the state snapped onto its limits."""
    if abs(d) >= limit * (1.0 - 1e-12):
        side = math.copysign(1.0, d)
        d, r = side * limit, (0.0 if side * r > 0.0 else r)
        if r == 0.0 and side * (e - c0 * d) >= 0.0:
            return SERVO_STOPPED, d, 0.0
    if abs(r) >= rate_limit * (1.0 - 1e-12):
        side = math.copysign(1.0, r)
        r = side * rate_limit
        if side * (e - c1 * r - c0 * d) > 0.0:  # at zero, the jerk -c0 r turns it inward
            return SERVO_RATE_HELD, d, r
    return SERVO_FREE, d, r


def servo_path(
    d: float,
    r: float,
    e: float,
    c0: float,
    c1: float,
    limit: float,
    rate_limit: float,
    duration: float,
) -> list[tuple[float, int, float, float]]:
    """One servo over ``duration`` (s) from deflection ``d`` (rad) and rate ``r`` (rad/s) under
    the held drive ``e``, with its deflection stopped at ``±limit`` and its rate at
    ``±rate_limit``: the segments ``(t_start, mode, d_start, r_start)``.

    The rate limit is modelled as the stop is, one derivative down: a servo whose rate
    reaches the limit while still accelerating outward keeps that rate (``d'' = 0``) until
    its acceleration ``e - c1 r - c0 d`` turns inward, which happens at the deflection
    ``(e - c1 r) / c0``, found in closed form, as is the stop on that ramp. Free segments
    are the exact linear solution; their events (the deflection at the stop, the rate at
    the limit) are found on a grid of ``duration / 64`` and refined by Brent's method, so an
    excursion that comes and goes within one grid interval (1.6 ms at 0.1 s) is missed.
    """
    mode, d, r = _servo_mode(d, max(-rate_limit, min(rate_limit, r)), e, c0, c1, limit, rate_limit)
    t = 0.0
    path = [(t, mode, d, r)]
    for _ in range(64):
        t_next = duration
        released = False
        if mode == SERVO_RATE_HELD:
            release = ((e - c1 * r) / c0 - d) / r
            stop = (math.copysign(limit, r) - d) / r
            t_next = min(duration, t + max(min(release, stop), 0.0))
            if t_next < duration:
                d = d + r * (t_next - t)
                released = release < stop
                if not released:
                    d = math.copysign(limit, r)
        elif mode == SERVO_FREE:
            grid = np.linspace(
                0.0, duration - t, max(2, math.ceil(_EVENT_GRID * (duration - t) / duration) + 1)
            )
            dg, rg = _free_servo(d, r, e, c0, c1, grid)
            gap = np.maximum(np.abs(dg) - limit, np.abs(rg) - rate_limit)
            past = np.flatnonzero(gap[1:] > 0.0)
            if past.size:
                i = int(past[0]) + 1

                def gap_at(tau: float, d0: float = d, r0: float = r) -> float:
                    dd, rr = _free_servo(d0, r0, e, c0, c1, np.array([tau]))
                    return float(max(abs(dd[0]) - limit, abs(rr[0]) - rate_limit))

                lo = float(grid[i - 1])
                if gap_at(lo) < 0.0:
                    tau = brentq(gap_at, lo, float(grid[i]), xtol=1e-14)
                else:  # on a limit already (round-off): take the grid point past it
                    tau = lo if i > 1 else float(grid[i])
                dd, rr = _free_servo(d, r, e, c0, c1, np.array([tau]))
                d, r = float(dd[0]), float(rr[0])
                if abs(d) - limit >= abs(r) - rate_limit:
                    d = math.copysign(limit, d)
                else:
                    r = math.copysign(rate_limit, r)
                t_next = t + float(tau)
        if t_next >= duration:
            return path
        t = t_next
        if released:  # its acceleration is zero and turning inward: free
            mode = SERVO_FREE
        else:
            mode, d, r = _servo_mode(d, r, e, c0, c1, limit, rate_limit)
        path.append((t, mode, d, r))
    return path


def servo_state(
    path: list[tuple[float, int, float, float]], t: np.ndarray, e: float, c0: float, c1: float
) -> tuple[np.ndarray, np.ndarray]:
    """Deflection and rate of a :func:`servo_path` at the times ``t`` (s, from its start)."""
    t = np.asarray(t, dtype=float)
    starts = np.array([seg[0] for seg in path])
    which = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(path) - 1)
    d_out, r_out = np.empty_like(t), np.empty_like(t)
    for n in np.unique(which):
        t0, mode, d, r = path[n]
        sel = which == n
        tau = t[sel] - t0
        if mode == SERVO_FREE:
            d_out[sel], r_out[sel] = _free_servo(d, r, e, c0, c1, tau)
        else:  # held rate (zero when stopped)
            d_out[sel], r_out[sel] = d + r * tau, r
    return d_out, r_out


def advance_rate_limited(
    x: np.ndarray,
    drive: np.ndarray,
    table: StepTable,
    k: int,
    limit_rad: float,
    rate_limit: float,
    disturbance: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`advance` with each servo's rate limited to ``±rate_limit`` (rad/s), one state.

    The servos do not involve the airframe, so each is integrated exactly over the period
    (:func:`servo_path`, its coefficients read from the table's ``A``). A period in which
    neither servo meets a limit is the plain linear one and takes :func:`advance`. Otherwise
    the airframe is integrated by the table's RK4 pieces, each split again where a servo
    changes mode (its deflection has a kink there), with the flap deflections at the stages
    taken from the exact servo solution.
    """
    j0, j1 = int(table.first[k]), int(table.first[k + 1])
    return rate_limited_pieces(
        x,
        drive,
        (table.h[j0:j1], table.a[j0:j1]),
        limit_rad,
        rate_limit,
        disturbance,
        lambda: advance(x, drive, table, k, limit_rad, disturbance),
    )


def rate_limited_pieces(
    x: np.ndarray,
    drive: np.ndarray,
    pieces: tuple[np.ndarray, np.ndarray],
    limit_rad: float,
    rate_limit: float,
    disturbance: np.ndarray | None,
    free: Callable[[], np.ndarray],
) -> np.ndarray:
    """:func:`advance_rate_limited` of one period from its pieces ``(h, a)`` (their lengths and
    ``A`` at their stages, a table's or :func:`period_pieces`'), ``free()`` giving the period
    without the rate limit (taken when neither servo meets a limit)."""
    h, a = pieces
    edges = np.concatenate([[0.0], np.cumsum(h)])
    paths, coeffs = [], []
    for n, i in enumerate(FLAPS):
        c0, c1 = -float(a[0, 0, i + 1, i]), -float(a[0, 0, i + 1, i + 1])
        e = float(drive[n])
        path = servo_path(
            float(x[i]), float(x[i + 1]), e, c0, c1, limit_rad, rate_limit, float(edges[-1])
        )
        paths.append(path)
        coeffs.append((e, c0, c1))
    if all(len(p) == 1 and p[0][1] == SERVO_FREE for p in paths):
        return free()
    events = sorted({seg[0] for path in paths for seg in path[1:]})
    intervals = []  # (piece, start, end), times from the period's start
    for j in range(len(h)):
        p0, p1 = float(edges[j]), float(edges[j + 1])
        cuts = [p0, *[t for t in events if p0 < t < p1], p1]
        intervals += [(j, u0, u1) for u0, u1 in zip(cuts[:-1], cuts[1:], strict=True)]
    times = np.array([[u0, 0.5 * (u0 + u1), u1] for _, u0, u1 in intervals])
    servo = np.empty((*times.shape, 4))  # (interval, stage, delta_r ddelta_r delta_p ddelta_p)
    for n, (path, (e, c0, c1)) in enumerate(zip(paths, coeffs, strict=True)):
        d, r = servo_state(path, times.ravel(), e, c0, c1)
        servo[..., 2 * n], servo[..., 2 * n + 1] = d.reshape(times.shape), r.reshape(times.shape)
    rows = [FLAPS[0], FLAPS[0] + 1, FLAPS[1], FLAPS[1] + 1]
    x = x.copy()
    for (j, u0, u1), stage_times, stage_servo in zip(intervals, times, servo, strict=True):
        p0, p1 = float(edges[j]), float(edges[j + 1])
        stages = (a[j][0], a[j][1], a[j][2])
        mats = [_a_at(stages, (u - p0) / (p1 - p0)) for u in stage_times]
        hh = u1 - u0
        ks: list[np.ndarray] = []
        for stage, frac in ((0, 0.0), (1, 0.5), (1, 0.5), (2, 1.0)):
            xs = x + (frac * hh) * ks[-1] if ks else x.copy()
            xs[rows] = stage_servo[stage]
            ks.append(derivative(xs, drive, mats[stage], None, disturbance))
        x = x + (hh / 6.0) * (ks[0] + 2.0 * ks[1] + 2.0 * ks[2] + ks[3])
        x[rows] = stage_servo[2]
    return x


# --- frozen-time linear models ------------------------------------------------------------


def _frozen(
    params: RocketParams | None, t: float, profile: FlightProfile | None = None
) -> tuple[RocketParams, np.ndarray, np.ndarray]:
    """(params, A, B) frozen at ``t``, for the rocket off the rail whatever ``t`` is."""
    params = RocketParams() if params is None else params
    profile = FlightProfile.cached(params) if profile is None else profile
    c = coefficients(params, profile, float(t))
    c = dataclasses.replace(c, free=np.ones_like(c.free))
    a, b = system_matrices(params, c)
    return params, a, b


def linearize(t: float, params: RocketParams | None = None) -> control.StateSpace:
    """The whole plant (servos included) frozen at flight time ``t`` (s), for state feedback.

    Returns a continuous-time :class:`control.StateSpace` with the nine states of this module
    (named as in ``STATE_NAMES``), inputs ``e_r, e_p`` (servo drives, rad) and outputs
    ``phi, theta`` (rad). The flap stop is not part of a linear model.

    Examples
    --------
    >>> sys = linearize(3.0)
    >>> sys.nstates, sys.ninputs, sys.noutputs
    (9, 2, 2)
    """
    import control  # imported on use: `import rocket_env` does without it

    _, a, b = _frozen(params, t)
    c_out = np.zeros((2, N_STATES))
    c_out[0, ROLL] = 1.0
    c_out[1, PITCH] = 1.0
    return control.ss(
        a,
        b,
        c_out,
        np.zeros((2, 2)),
        states=list(STATE_NAMES),
        inputs=["e_r", "e_p"],
        outputs=["phi", "theta"],
    )


def airframe_models(
    t: float, params: RocketParams | None = None, profile: FlightProfile | None = None
) -> tuple[control.StateSpace, control.StateSpace]:
    """The airframe blocks of the plant frozen at flight time ``t`` (s), servos excluded.

    Returns ``(roll, pitch)`` state-space models: flap deflection (rad) to roll angle (rad),
    states ``phi, p``; flap deflection (rad) to pitch angle (rad), states ``alpha, theta, q``.
    ``profile`` defaults to the flight of ``params``; pass another (e.g. with its velocity
    scaled, as the design routine's +-10 % check does) to freeze the rocket in other flight
    conditions.
    """
    import control  # imported on use: `import rocket_env` does without it

    _, a, _ = _frozen(params, t, profile)
    roll = control.ss(
        a[2:4, 2:4], a[2:4, 0:1], [[1.0, 0.0]], [[0.0]], inputs=["delta_r"], outputs=["phi"]
    )
    pitch = control.ss(
        a[6:9, 6:9],
        a[6:9, 4:5],
        [[0.0, 1.0, 0.0]],
        [[0.0]],
        inputs=["delta_p"],
        outputs=["theta"],
    )
    return roll, pitch


def transfer_functions(
    t: float, params: RocketParams | None = None
) -> tuple[control.TransferFunction, control.TransferFunction]:
    """Airframe transfer functions at frozen flight time ``t`` (s), servos excluded.

    Returns ``(roll_tf, pitch_tf)``: flap deflection (rad) to roll angle (rad), and flap
    deflection (rad) to pitch angle (rad), as :class:`control.TransferFunction`.

    With the default parameters these are *not* Appendix D's during the burn
    (``t < params.burn_time_s``): jet damping is on (``jet_damping_scale=1``, the project's
    model; the thesis gives no number) and adds to the ``s`` terms of the denominators.
    After burnout jet damping is zero and the two agree. Appendix D's ``roll_NUM/roll_DEN``
    and ``pitch_NUM/pitch_DEN`` at any time are
    ``transfer_functions(t, RocketParams(jet_damping_scale=0.0))``.

    Examples
    --------
    >>> roll, pitch = transfer_functions(3.0)
    >>> roll.den[0][0].size, pitch.den[0][0].size  # second and third order
    (3, 4)

    The roll denominator's ``s`` coefficient (1/s) at 3 s, by default and as Appendix D has
    it (``docs/thesis-notes.md``, item 2), and after burnout, where the two agree:

    >>> from rocket_env.params import RocketParams
    >>> appendix_d = RocketParams(jet_damping_scale=0.0)
    >>> def roll_damping(t, params=None):
    ...     return round(float(transfer_functions(t, params)[0].den[0][0][1]), 4)
    >>> roll_damping(3.0), roll_damping(3.0, appendix_d)
    (0.0337, 0.0281)
    >>> roll_damping(5.0) == roll_damping(5.0, appendix_d)
    True
    """
    import control  # imported on use: `import rocket_env` does without it

    roll, pitch = airframe_models(t, params)
    return (
        trimmed_tf(control.ss2tf(roll), inputs="delta_r", outputs="phi"),
        trimmed_tf(control.ss2tf(pitch), inputs="delta_p", outputs="theta"),
    )


def trimmed_tf(tf: control.TransferFunction, **names: str) -> control.TransferFunction:
    """A SISO transfer function without the round-off leading numerator terms that a
    state-space conversion leaves (``1e-17 s`` beside ``203``): they are not zeros."""
    import control  # imported on use: `import rocket_env` does without it

    num = np.asarray(tf.num[0][0], dtype=float)
    if num.any():
        num = num[int(np.argmax(np.abs(num) > 1e-12 * np.abs(num).max())) :]
    return control.tf(num, np.asarray(tf.den[0][0], dtype=float), **names)


def servo_tf(params: RocketParams | None = None) -> control.TransferFunction:
    """The servo ``1 / (s^2 + c1 s + c0)`` from drive ``e_a`` to deflection (thesis §2)."""
    import control  # imported on use: `import rocket_env` does without it

    params = RocketParams() if params is None else params
    return control.tf(
        [1.0],
        [1.0, params.servo_damping_per_s, params.servo_stiffness_per_s2],
        inputs="e_a",
        outputs="delta",
    )
