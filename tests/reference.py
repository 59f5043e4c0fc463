"""An independent fine-step reference integrator of the plant, for the accuracy tests.

It shares the equations with the env (``rocket_env.plant.coefficients``,
``system_matrices`` and ``derivative``: one description of the plant) and nothing
of its integration: its own RK4 loop at 1 ms with the coefficients evaluated at every stage
time, its own breakpoints at rail exit and burnout, its own handling of the flap stop (a 1 ms
step that crosses the stop is split where its own RK4 deflection meets it, found by the
secant method), and its own lead filter and drive, recomputed at each 0.1 s control instant from its
own state. The lead's three realisations (``rocket_env.lead``) have their own forms: the two
difference equations with coefficients worked out by hand, and the continuous network as two
more states integrated with the plant by the same 1 ms RK4, its drive evaluated from the
state at every stage.

Disturbances and the servo rate limit (rocket_env.disturbances) have their own forms here:
the wind angle and the fin misalignment by evaluating the airframe's rows of the derivative
at a state whose angle of attack and roll flap are shifted by them ("the aerodynamics see
alpha + alpha_w, delta_r + delta_b"), the servo rows at the true state; the rate limit by
zeroing an outward flap acceleration at the limit (decided once per fine step) and clipping
the rate after each step.
"""

from __future__ import annotations

import numpy as np

from rocket_env import plant
from rocket_env.lead import PITCH_LEAD, ROLL_LEAD
from rocket_env.params import RocketParams
from rocket_env.profile import FlightProfile

H_REF = 1e-3  # s
PERIOD = 0.1  # s


def _a(params: RocketParams, profile: FlightProfile, t: float) -> np.ndarray:
    a, _ = plant.system_matrices(params, plant.coefficients(params, profile, t))
    return a


SERVO_ROWS = [0, 1, 4, 5]


class _LeadLoop:
    """The continuous lead networks and the held gains and commands over one period: the
    state is ``(x, xi_roll, xi_pitch)``, ``xi' = -p xi + e``, drive ``K g (e + (z - p) xi)``
    with ``e = cmd - angle``."""

    def __init__(self, gain, cmd):
        self.g = np.array([ROLL_LEAD.gain, PITCH_LEAD.gain])
        self.z = np.array([ROLL_LEAD.zero, PITCH_LEAD.zero])
        self.p = np.array([ROLL_LEAD.pole, PITCH_LEAD.pole])
        self.gain, self.cmd = np.asarray(gain), np.asarray(cmd)

    def error(self, x):
        return self.cmd - x[[2, 7]]

    def drive(self, x):
        return self.gain * self.g * (self.error(x) + (self.z - self.p) * x[9:])


def _drive_at(drive, x):
    """The drive at state ``x``: held, or the continuous lead's."""
    return drive.drive(x) if isinstance(drive, _LeadLoop) else drive


def _deriv(x, drive, a, held, wind, rate_held):
    if isinstance(drive, _LeadLoop):  # the plant's rows, then the lead networks'
        k = _deriv(x[:9], drive.drive(x), a, held, wind, rate_held)
        return np.concatenate([k, -drive.p * x[9:] + drive.error(x)])
    k = plant.derivative(x, drive, a, held)
    if wind is not None:
        shifted = x.copy()
        shifted[6] += wind[0]  # the aerodynamics see alpha + alpha_w
        shifted[0] += wind[1]  # and delta_r + delta_b
        servo = k[SERVO_ROWS]
        k = plant.derivative(shifted, drive, a, held)
        k[SERVO_ROWS] = servo
    for j, i in enumerate((0, 4)):
        if rate_held[j]:
            k[i + 1] = 0.0
    return k


def _rk4(params, profile, x, drive, t0, t1, lim, wind=None, rate=np.inf):
    eps = 1e-12
    h = t1 - t0
    a0 = _a(params, profile, t0 + eps)
    d0 = _drive_at(drive, x)
    held = plant.held_at_stop(x[:9], d0, a0, lim)  # decided once per step, like the env
    rate_held = [
        abs(x[i + 1]) >= rate and np.sign(x[i + 1]) * (a0[i + 1] @ x[:9] + d0[j]) > 0
        for j, i in enumerate((0, 4))
    ]
    k1 = _deriv(x, drive, a0, held, wind, rate_held)
    am = _a(params, profile, t0 + h / 2)
    k2 = _deriv(x + h / 2 * k1, drive, am, held, wind, rate_held)
    k3 = _deriv(x + h / 2 * k2, drive, am, held, wind, rate_held)
    k4 = _deriv(x + h * k3, drive, _a(params, profile, t1 - eps), held, wind, rate_held)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _stop(x: np.ndarray, lim: float) -> np.ndarray:
    for i in (0, 4):
        if abs(x[i]) >= lim:
            side = np.sign(x[i])
            x[i] = side * lim
            x[i + 1] = min(side * x[i + 1], 0.0) * side
    return x


def _limit(x: np.ndarray, lim: float, rate: float) -> np.ndarray:
    x[[1, 5]] = np.clip(x[[1, 5]], -rate, rate)
    return _stop(x, lim)


def _interval(params, profile, x, drive, t0, t1, lim, wind=None, rate=np.inf):
    """One fine step, split where a flap meets its stop or its rate meets the rate limit
    (the earliest): the meeting time is found by the secant method on the deflection (rate)
    integrated by RK4 over shortened steps."""
    x1 = _rk4(params, profile, x, drive, t0, t1, lim, wind, rate)
    first = None
    for idx, bound in ((0, lim), (4, lim), (1, rate), (5, rate)):
        if not (abs(x1[idx]) > bound and abs(x[idx]) < bound):
            continue
        side = np.sign(x1[idx])

        def gap(tm: float, idx: int = idx, side: float = side, bound: float = bound) -> float:
            return side * _rk4(params, profile, x, drive, t0, tm, lim, wind, rate)[idx] - bound

        lo, hi = t0, t1
        g_lo, g_hi = side * x[idx] - bound, side * x1[idx] - bound
        for _ in range(30):
            tm = hi - g_hi * (hi - lo) / (g_hi - g_lo)
            g = gap(tm)
            if abs(g) < 1e-13:
                break
            if g < 0:
                lo, g_lo = tm, g
            else:
                hi, g_hi = tm, g
        if first is None or tm < first[0]:
            first = (tm, idx, side * bound)
    if first is None:
        return _limit(x1, lim, rate)
    tm, idx, value = first
    xm = _rk4(params, profile, x, drive, t0, tm, lim, wind, rate)
    xm[idx] = value  # on its stop or at its rate limit at tm (to 1e-13)
    xm = _limit(xm, lim, rate)
    return _limit(_interval(params, profile, xm, drive, tm, t1, lim, wind, rate), lim, rate)


def _discrete_lead(lead, method: str = "zoh") -> tuple[float, float, float]:
    """ZOH of gain (s + z)/(s + p) at 0.1 s, by hand: g + g(z - p)/(s + p), pole exp(-p T);
    or Tustin's, s = w (q - 1)/(q + 1) with w = 2 / T: g (w + z)/(w + p) and so on."""
    g, z, p = lead.gain, lead.zero, lead.pole
    if method == "tustin":
        w = 2.0 / PERIOD
        return g * (w + z) / (w + p), g * (z - w) / (w + p), (p - w) / (p + w)
    pole = np.exp(-p * PERIOD)
    b1 = g * (z / p * (1 - pole) - 1)
    return g, b1, -pole


def reference_flight(
    params: RocketParams,
    commands_rad: np.ndarray,
    actions: np.ndarray,
    mode: str,
    wind: np.ndarray | None = None,
    rate_limit: float = np.inf,
    lead: str = "zoh",
) -> np.ndarray:
    """Integrate a flight under a recorded action sequence.

    ``commands_rad`` has shape ``(n + 1, 2)`` (roll, pitch commands at the control instants),
    ``actions`` shape ``(n, 2)`` in [-1, 1]. ``wind``, shape ``(n, 2)``, holds the wind angle
    of attack and the roll-flap bias (rad) of each period; ``rate_limit`` the flap rate limit
    (rad/s); ``lead`` the gain mode's lead realisation (``"zoh"``, ``"tustin"`` or
    ``"continuous"``). Returns the states at the control instants, shape ``(n + 1, 9)``.
    """
    n = len(actions)
    profile = FlightProfile.from_params(params)
    lim = params.flap_limit_rad
    if lead != "continuous":
        leads = np.array([_discrete_lead(ROLL_LEAD, lead), _discrete_lead(PITCH_LEAD, lead)])
    xi = np.zeros(2)  # the continuous lead networks' states
    e_prev, y_prev = np.zeros(2), np.zeros(2)
    jumps = [profile.rail_exit_time_s, params.burn_time_s]
    x = np.zeros(plant.N_STATES)
    out = np.zeros((n + 1, plant.N_STATES))
    for k in range(n):
        a = np.clip(actions[k], -1.0, 1.0)
        if mode == "flap":
            drive = params.servo_stiffness_per_s2 * lim * a
        elif lead == "continuous":
            drive = _LeadLoop(10.0 * (a + 1.0), commands_rad[k])
            x = np.concatenate([x, xi])
        else:
            error = commands_rad[k] - x[[2, 7]]
            y = leads[:, 0] * error + leads[:, 1] * e_prev - leads[:, 2] * y_prev
            e_prev, y_prev = error, y
            drive = 10.0 * (a + 1.0) * y
        t_start = k * PERIOD
        edges = list(t_start + H_REF * np.arange(round(PERIOD / H_REF) + 1))
        edges += [t for t in jumps if edges[0] < t < edges[-1]]
        edges = sorted(edges)
        for t0, t1 in zip(edges[:-1], edges[1:], strict=True):
            if t1 - t0 > 1e-12:
                w = None if wind is None else wind[k]
                x = _interval(params, profile, x, drive, t0, t1, lim, w, rate_limit)
        if isinstance(drive, _LeadLoop):
            x, xi = x[:9], x[9:]
        out[k + 1] = x
    return out


def appendix_a_profile(params: RocketParams, dt: float = 0.01) -> tuple[np.ndarray, ...]:
    """Appendix A's vertical flight in plain Python floats (its MATLAB script line for line:
    RK4 at ``dt``, the mass from ``linspace`` one sample per step, stopped once the velocity
    turns negative): ``(altitude, velocity, apogee, rail_exit)``, the oracle of the compiled
    integrator (``rocket_env.profile.profile_lanes``)."""
    p = params
    g, s, cd = p.gravity_ft_s2, p.reference_area_ft2, p.drag_coefficient
    half_rho = 0.5 * p.air_density_slug_ft3
    n_burn = int(np.floor(p.burn_time_s / dt + 1e-9))
    burn_mass = np.linspace(p.total_mass_slug, p.burnout_mass_slug, n_burn).tolist()
    h = v = 0.0
    alt, vel = [0.0, 0.0], [0.0, 0.0]
    for i in range(1, 30000):
        m, thrust = (burn_mass[i - 1], p.thrust_lbf) if i <= n_burn else (p.burnout_mass_slug, 0.0)

        def accel(u: float, m: float = m, thrust: float = thrust) -> float:
            return -g - half_rho * u * u * s * cd / m + thrust / m

        k1 = accel(v)
        v2 = v + dt * k1 / 2
        k2 = accel(v2)
        v3 = v + dt * k2 / 2
        k3 = accel(v3)
        v4 = v + dt * k3
        k4 = accel(v4)
        h += dt * (v + 2 * v2 + 2 * v3 + v4) / 6
        v += dt * (k1 + 2 * k2 + 2 * k3 + k4) / 6
        alt.append(h)
        vel.append(v)
        if v < 0.0:
            break
    time = dt * np.arange(len(alt))
    apogee = time[-2] + dt * vel[-2] / (vel[-2] - vel[-1])
    rail = np.interp(p.rail_length_ft, alt[1:], time[1:]) if p.rail_length_ft > 0 else 0.0
    return np.array(alt), np.array(vel), float(apogee), float(rail)
