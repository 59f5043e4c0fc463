"""The servo rate limit in plain Python floats: the oracle of the compiled step's
(``rocket_env/csrc/rate_limit.c``: ``free_servo``, ``servo_path``, ``rate_limited``).

``Disturbances.servo_rate_limit_dps`` limits each flap's rate. Each servo is integrated exactly
over a control period with its deflection stopped at the flap limit and its rate at the rate
limit (:func:`servo_path`), and the airframe by the period's RK4 pieces, each split again where
a servo changes mode (its deflection has a kink there), with the flap deflections at the stages
taken from the exact servo solution (:func:`rate_limited`). The arithmetic is the compiled
step's, operation for operation (the same libm functions, the same order of every sum), so the
two agree bit for bit (``tests/test_disturbed_step.py``); ``tests/test_disturbances.py`` holds
this one to the matrix exponential and to a fine clipped reference.
"""

from __future__ import annotations

import math

import numpy as np

from rocket_env import periods, plant
from rocket_env.periods import StepTable

SERVO_FREE, SERVO_RATE_HELD, SERVO_STOPPED = 0, 1, 2
EVENT_GRID = 64  # points per control period on which a free servo's events are sought
Segment = tuple[float, int, float, float]  # (start s, mode, deflection, rate)


def free_servo(
    d0: float, r0: float, e: float, c0: float, c1: float, tau: float
) -> tuple[float, float]:
    """Deflection and rate of the linear servo ``d'' = e - c1 d' - c0 d`` a time ``tau`` after
    ``(d0, r0)``, exactly: ``exp(M tau) = f0 I + f1 M`` of its matrix ``M`` about the
    equilibrium ``e / c0``, from its eigenvalues (real, complex, or repeated when they meet)."""
    y0 = d0 - e / c0
    disc = c1 * c1 - 4.0 * c0
    root = math.sqrt(abs(disc))
    size = math.sqrt(c0) if disc < 0.0 else abs(0.5 * (-c1 + root))  # |l1|
    if root > 1e-6 * (size if size > 1.0 else 1.0):
        if disc > 0.0:
            l1, l2 = 0.5 * (-c1 + root), 0.5 * (-c1 - root)
            e1, e2 = math.exp(l1 * tau), math.exp(l2 * tau)
            f0 = (l1 * e2 - l2 * e1) / (l1 - l2)
            f1 = (e1 - e2) / (l1 - l2)
        else:  # l = sigma +- i omega
            sigma, omega = -0.5 * c1, 0.5 * root
            es = math.exp(sigma * tau)
            sn = math.sin(omega * tau) / omega
            f1 = es * sn
            f0 = es * (math.cos(omega * tau) - sigma * sn)
    else:
        lam = -0.5 * c1
        el = math.exp(lam * tau)
        f1 = tau * el
        f0 = el - lam * f1
    return f0 * y0 + f1 * r0 + e / c0, f0 * r0 + f1 * (-c0 * y0 - c1 * r0)


def _servo_mode(
    d: float, r: float, e: float, c0: float, c1: float, limit: float, rate: float
) -> tuple[int, float, float]:
    """The mode a servo at ``(d, r)`` moves on in, and the state snapped onto its limits."""
    if abs(d) >= limit * (1.0 - 1e-12):
        side = math.copysign(1.0, d)
        d = side * limit
        r = 0.0 if side * r > 0.0 else r
        if r == 0.0 and side * (e - c0 * d) >= 0.0:
            return SERVO_STOPPED, d, r
    if abs(r) >= rate * (1.0 - 1e-12):
        side = math.copysign(1.0, r)
        r = side * rate
        if side * (e - c1 * r - c0 * d) > 0.0:  # at zero, the jerk -c0 r turns it inward
            return SERVO_RATE_HELD, d, r
    return SERVO_FREE, d, r


def _gap(d: float, r: float, e: float, c0: float, c1: float, limit: float, rate: float, tau: float):
    dd, rr = free_servo(d, r, e, c0, c1, tau)
    gd, gr = abs(dd) - limit, abs(rr) - rate
    return gd if gd > gr else gr


def servo_path(
    d: float,
    r: float,
    e: float,
    c0: float,
    c1: float,
    limit: float,
    rate: float,
    duration: float,
) -> list[Segment]:
    """One servo over ``duration`` (s) from deflection ``d`` (rad) and rate ``r`` (rad/s) under
    the held drive ``e``, its deflection stopped at ``±limit`` and its rate at ``±rate``: the
    segments ``(t_start, mode, d_start, r_start)``.

    A servo whose rate reaches the limit while still accelerating outward keeps that rate
    (``d'' = 0``) until its acceleration ``e - c1 r - c0 d`` turns inward, which happens at the
    deflection ``(e - c1 r) / c0``, found in closed form, as is the stop on that ramp. Free
    segments are the exact solution; their events (the deflection at the stop, the rate at the
    limit) are sought on a grid of ``duration / 64`` and found by bisection to 1e-14 s, so an
    excursion that comes and goes within one grid interval (1.6 ms at 0.1 s) is missed.
    """
    r = -rate if r < -rate else (rate if r > rate else r)
    mode, d, r = _servo_mode(d, r, e, c0, c1, limit, rate)
    t = 0.0
    path = [(t, mode, d, r)]
    for _ in range(EVENT_GRID):
        t_next = duration
        released = False
        if mode == SERVO_RATE_HELD:
            release = ((e - c1 * r) / c0 - d) / r
            stop = (math.copysign(limit, r) - d) / r
            first = release if release < stop else stop
            step_to = t + (first if first > 0.0 else 0.0)
            t_next = step_to if step_to < duration else duration
            if t_next < duration:
                d = d + r * (t_next - t)
                released = release < stop
                if not released:
                    d = math.copysign(limit, r)
        elif mode == SERVO_FREE:
            span = duration - t
            n = max(math.ceil(EVENT_GRID * span / duration) + 1, 2)
            step = span / (n - 1)
            hi = -1.0
            for g in range(1, n):
                at = span if g == n - 1 else g * step
                if _gap(d, r, e, c0, c1, limit, rate, at) > 0.0:
                    lo, hi = (g - 1) * step, at
                    # bisected, unless already past a limit at lo (round-off), the point
                    # past it then taken; from the segment's start always: it may start on a
                    # limit, where the gap is rounding noise about zero
                    if g == 1 or _gap(d, r, e, c0, c1, limit, rate, lo) < 0.0:
                        for _ in range(200):
                            if not hi - lo > 1e-14:
                                break
                            mid = 0.5 * (lo + hi)
                            if _gap(d, r, e, c0, c1, limit, rate, mid) > 0.0:
                                hi = mid
                            else:
                                lo = mid
                    else:
                        hi = lo
                    break
            if hi >= 0.0:
                d, r = free_servo(d, r, e, c0, c1, hi)
                if abs(d) - limit >= abs(r) - rate:
                    d = math.copysign(limit, d)
                else:
                    r = math.copysign(rate, r)
                t_next = t + hi
        if t_next >= duration:
            return path
        t = t_next
        if released:  # its acceleration is zero and turning inward: free
            mode = SERVO_FREE
        else:
            mode, d, r = _servo_mode(d, r, e, c0, c1, limit, rate)
        path.append((t, mode, d, r))
    return path


def servo_state(
    path: list[Segment], t: float, e: float, c0: float, c1: float
) -> tuple[float, float]:
    """Deflection and rate of a :func:`servo_path` at time ``t`` (s, from its start)."""
    n = 0
    while n + 1 < len(path) and path[n + 1][0] <= t:
        n += 1
    t0, mode, d, r = path[n]
    tau = t - t0
    if mode == SERVO_FREE:
        return free_servo(d, r, e, c0, c1, tau)
    return d + r * tau, r  # a held rate (zero when stopped)


def _a_at(stages: np.ndarray, tau: float) -> np.ndarray:
    """``plant.stage_matrix``: A at fraction ``tau`` of the piece (elementwise, as the C)."""
    return plant.stage_matrix((stages[0], stages[1], stages[2]), tau)


def _derivative(y: list[float], drive: np.ndarray, a: np.ndarray, w: np.ndarray | None):
    """``plant.derivative`` with the compiled step's sums: over the roll (0-3) and pitch (4-8)
    blocks, each from +0, in column order; then the drives and the disturbance's terms."""
    k = [0.0] * plant.N_STATES
    for block in (range(0, 4), range(4, plant.N_STATES)):
        for i in block:
            s = 0.0
            for j in block:
                s += float(a[i, j]) * y[j]
            k[i] = s
    k[1] += float(drive[0])
    k[5] += float(drive[1])
    if w is not None:
        for row, col, j in plant.DISTURBANCE_COLUMNS:
            k[row] += float(a[row, col]) * float(w[j])
    return k


_ROWS = (0, 1, 4, 5)  # each flap's deflection and rate


def rate_limited(
    h: np.ndarray,
    a: np.ndarray,
    x: np.ndarray,
    drive: np.ndarray,
    limit_rad: float,
    rate: float,
    w: np.ndarray | None = None,
) -> np.ndarray | None:
    """One control period of pieces ``(h, a)`` (their lengths and ``A`` at their stages) from
    ``x`` under ``drive`` with each servo's rate limited to ``±rate`` (rad/s), the wind ``w``
    held: the new state, or None when neither servo meets a limit (the plain period)."""
    edges = [0.0]
    for hj in h.tolist():
        edges.append(edges[-1] + hj)
    coef = []
    for c, i in enumerate(plant.FLAPS):
        coef.append((float(drive[c]), -float(a[0, 0, i + 1, i]), -float(a[0, 0, i + 1, i + 1])))
    paths = [
        servo_path(float(x[i]), float(x[i + 1]), *coef[c], limit_rad, rate, edges[-1])
        for c, i in enumerate(plant.FLAPS)
    ]
    if all(len(p) == 1 and p[0][1] == SERVO_FREE for p in paths):
        return None
    events = sorted({seg[0] for path in paths for seg in path[1:]})
    y = [float(v) for v in x]
    for j in range(len(h)):
        p0, p1 = edges[j], edges[j + 1]
        cuts = [p0, *[t for t in events if p0 < t < p1], p1]
        for u0, u1 in zip(cuts[:-1], cuts[1:], strict=True):
            hh = u1 - u0
            times = (u0, 0.5 * (u0 + u1), u1)
            servo = []
            for t in times:
                values = []
                for path, (e, c0, c1) in zip(paths, coef, strict=True):
                    values.extend(servo_state(path, t, e, c0, c1))
                servo.append(values)
            mats = [_a_at(a[j], (t - p0) / (p1 - p0)) for t in times]
            ks: list[list[float]] = []
            for stage, frac in ((0, 0.0), (1, 0.5), (1, 0.5), (2, 1.0)):
                ys = list(y) if not ks else [y[i] + (frac * hh) * ks[-1][i] for i in range(9)]
                for v, row in enumerate(_ROWS):
                    ys[row] = servo[stage][v]
                ks.append(_derivative(ys, drive, mats[stage], w))
            h6 = hh / 6.0
            y = [
                y[i] + h6 * (ks[0][i] + 2.0 * ks[1][i] + 2.0 * ks[2][i] + ks[3][i])
                for i in range(plant.N_STATES)
            ]
            for v, row in enumerate(_ROWS):
                y[row] = servo[2][v]
    return np.array(y)


def advance_rate_limited(
    x: np.ndarray,
    drive: np.ndarray,
    table: StepTable,
    k: int,
    limit_rad: float,
    rate: float,
    w: np.ndarray | None = None,
) -> np.ndarray:
    """Period ``k`` of ``table`` with the servo rate limit: :func:`rate_limited` over the
    table's pieces, the plain period (``periods.advance``) when neither servo meets a limit."""
    sl = slice(int(table.first[k]), int(table.first[k + 1]))
    out = rate_limited(table.h[sl], table.a[sl], x, drive, limit_rad, rate, w)
    return periods.advance(x, drive, table, k, limit_rad, w) if out is None else out
