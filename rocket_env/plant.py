r"""The rocket's attitude dynamics: one pure description shared by every user.

The single env, the linear models (:mod:`rocket_env.linear`), the classical baselines and the
tests' reference integrator all call the functions here; the equations exist nowhere else.
Their integration over a control period lives in :mod:`rocket_env.periods` (the step tables
and the compiled integrator, ``rocket_env/_kernel.c``, which also integrates the servo rate
limit's periods).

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
its own rate would be a train of impulses). A servo rate limit (``Disturbances``) holds the
flap rate at the limit as the stop holds the deflection (``docs/model.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from rocket_env.params import RocketParams
from rocket_env.profile import FlightProfile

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
# Disturbance inputs: (row of x', column of A, index in the disturbance vector). The wind
# angle alpha_w (index 0) enters as alpha does in the aerodynamic rows; the roll-flap bias
# delta_b (index 1) as delta_r does in the roll moment.
DISTURBANCE_COLUMNS = ((6, 6, 0), (8, 6, 0), (3, 0, 1))
N_DISTURBANCES = 2
N_LANE_CONSTANTS = 25  # the constants of lane_constants (the compiled step's N_CONSTS)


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


def stage_matrix(
    stages: tuple[np.ndarray, np.ndarray, np.ndarray], tau: float | np.ndarray
) -> np.ndarray:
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
        a = (
            stage_matrix(stages, t0),
            stage_matrix(stages, 0.5 * (t0 + t_hit)),
            stage_matrix(stages, t_hit),
        )
        x_hit = _rk4(x0, drive, *a, (t_hit - t0) * h, limit_rad, w)
    else:
        x_hit = x0.copy()
    x_hit = _stop_flaps(x_hit, limit_rad)
    a = (
        stage_matrix(stages, t_hit),
        stage_matrix(stages, 0.5 * (t_hit + t1)),
        stage_matrix(stages, t1),
    )
    x_end = _rk4(x_hit, drive, *a, (t1 - t_hit) * h, limit_rad, w)
    if np.all(np.abs(x_end[list(FLAPS)]) <= limit_rad):
        return x_end
    return _split_at_stop(x_hit, x_end, drive, stages, t_hit, t1, h, limit_rad, depth + 1, w)
