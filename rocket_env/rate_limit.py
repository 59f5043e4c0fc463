"""The servo rate limit (``Disturbances.servo_rate_limit_dps``): each servo integrated
exactly over a control period with its deflection stopped at the flap limit and its rate at
the rate limit (:func:`servo_path`), and the airframe integrated by the period's RK4 pieces
split where a servo changes mode (:func:`advance_rate_limited`). The compiled step calls it
back for a rate-limited flight's periods."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.optimize import brentq

from rocket_env.periods import StepTable, advance
from rocket_env.plant import FLAPS, derivative, stage_matrix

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
    ``A`` at their stages, a table's or ``_kernel.Rockets.stages``'), ``free()`` giving the period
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
        mats = [stage_matrix(stages, (u - p0) / (p1 - p0)) for u in stage_times]
        hh = u1 - u0
        ks: list[np.ndarray] = []
        for stage, frac in ((0, 0.0), (1, 0.5), (1, 0.5), (2, 1.0)):
            xs = x + (frac * hh) * ks[-1] if ks else x.copy()
            xs[rows] = stage_servo[stage]
            ks.append(derivative(xs, drive, mats[stage], None, disturbance))
        x = x + (hh / 6.0) * (ks[0] + 2.0 * ks[1] + 2.0 * ks[2] + ks[3])
        x[rows] = stage_servo[2]
    return x
