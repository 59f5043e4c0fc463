/* A part of rocket_env/_kernel.c, which includes its parts in order into one translation
 * unit: not compiled alone. */

/* ---------------------------------------------------------------------------------------- */
/* One RK4 piece with the stop (plant.rk4_step, plant._split_at_stop)                       */

static inline double side_of(double v) { return copysign(1.0, v); }

/* out = a x; `blocked` (BLOCKED or PLANT): a's entries outside the blocks, or the pattern,
 * are zero, and their terms are left out (a sum that starts at +0 is never -0, so adding a
 * zero term changes nothing: the same result, the terms left in added in the same order). */
static inline void matvec(const double *a, const double *x, double *out, int blocked) {
    if (blocked == PLANT) {
        UNROLLED
        for (int i = 0; i < NS; i++) {
            double s = 0.0;
            UNROLLED
            for (int c = 0; c < PLANT_COUNT[i]; c++) {
                int j = PLANT_COLS[i][c];
                s += a[i * NS + j] * x[j];
            }
            out[i] = s;
        }
        return;
    }
    if (blocked) {
        for (int i = 0; i < 4; i++) {
            double s = 0.0;
            for (int j = 0; j < 4; j++) s += a[i * NS + j] * x[j];
            out[i] = s;
        }
        for (int i = 4; i < NS; i++) {
            double s = 0.0;
            for (int j = 4; j < NS; j++) s += a[i * NS + j] * x[j];
            out[i] = s;
        }
        return;
    }
    for (int i = 0; i < NS; i++) {
        double s = 0.0;
        for (int j = 0; j < NS; j++) s += a[i * NS + j] * x[j];
        out[i] = s;
    }
}

/* 1 when flap (d, r) is on or past its stop and pushed outward: not moving inward, and its
 * acceleration a_d d + a_r r + e (the servo's row of A) not inward (plant.held_at_stop;
 * np.sign(d) is copysign(1, d) there, |d| >= lim > 0). */
static inline int pushed_out(double a_d, double a_r, double d, double r, double e, double lim) {
    double side = side_of(d);
    return (fabs(d) >= lim) & (side * r >= 0.0) & (side * (a_d * d + a_r * r + e) >= 0.0);
}

/* plant.held_at_stop for one state: held[j] for flap j. */
static void held_at_stop(const double *x, const double *drive, const double *a0, double lim,
                         int *held) {
    for (int j = 0; j < 2; j++) {
        int i = FLAPS[j];
        held[j] = pushed_out(a0[(i + 1) * NS + i], a0[(i + 1) * NS + i + 1], x[i], x[i + 1],
                             drive[j], lim);
    }
}

/* plant.derivative (`blocked`: matvec's) */
static void derivative(const double *x, const double *drive, const double *a, const int *held,
                       const double *w, double *k, int blocked) {
    matvec(a, x, k, blocked);
    k[1] += drive[0];
    k[5] += drive[1];
    if (w != NULL)
        for (int c = 0; c < 3; c++)
            k[DCOL[c][0]] += a[DCOL[c][0] * NS + DCOL[c][1]] * w[DCOL[c][2]];
    for (int j = 0; j < 2; j++)
        if (held[j]) k[FLAPS[j]] = k[FLAPS[j] + 1] = 0.0;
}

/* plant._rk4: one RK4 step of length h, A at start a0, middle ah, end a1. */
static void rk4(const double *x, const double *drive, const double *a0, const double *ah,
                const double *a1, double h, double lim, const double *w, double *out,
                int blocked) {
    int held[2];
    double k1[NS], k2[NS], k3[NS], k4[NS], y[NS];
    double hh = 0.5 * h;
    held_at_stop(x, drive, a0, lim, held);
    derivative(x, drive, a0, held, w, k1, blocked);
    for (int i = 0; i < NS; i++) y[i] = x[i] + hh * k1[i];
    derivative(y, drive, ah, held, w, k2, blocked);
    for (int i = 0; i < NS; i++) y[i] = x[i] + hh * k2[i];
    derivative(y, drive, ah, held, w, k3, blocked);
    for (int i = 0; i < NS; i++) y[i] = x[i] + h * k3[i];
    derivative(y, drive, a1, held, w, k4, blocked);
    double h6 = h / 6.0;
    for (int i = 0; i < NS; i++) out[i] = x[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}

/* plant.stage_matrix: A at fraction tau of the step, the quadratic through start, middle, end;
 * `blocked`: only the entries of the roll and pitch blocks, or of the plant's pattern (the
 * only ones matvec reads). */
static void a_at(const double *stages, double tau, double *out, int blocked) {
    double c0 = 2.0 * (tau - 0.5) * (tau - 1.0);
    double ch = 4.0 * tau * (tau - 1.0);
    double c1 = 2.0 * tau * (tau - 0.5);
    const double *a0 = stages, *ah = stages + NN, *a1 = stages + 2 * NN;
    if (blocked == PLANT) {
        UNROLLED
        for (int i = 0; i < NS; i++)
            UNROLLED
            for (int c = 0; c < PLANT_COUNT[i]; c++) {
                int j = i * NS + PLANT_COLS[i][c];
                out[j] = c0 * a0[j] - ch * ah[j] + c1 * a1[j];
            }
        return;
    }
    if (!blocked) {
        for (int j = 0; j < NN; j++) out[j] = c0 * a0[j] - ch * ah[j] + c1 * a1[j];
        return;
    }
    for (int i = 0; i < 4; i++)
        for (int j = i * NS; j < i * NS + 4; j++) out[j] = c0 * a0[j] - ch * ah[j] + c1 * a1[j];
    for (int i = 4; i < NS; i++)
        for (int j = i * NS + 4; j < i * NS + NS; j++)
            out[j] = c0 * a0[j] - ch * ah[j] + c1 * a1[j];
}

/* plant._stop_flaps, in place */
static void stop_flaps(double *x, double lim) {
    for (int j = 0; j < 2; j++) {
        int i = FLAPS[j];
        if (fabs(x[i]) >= lim * (1.0 - 1e-12)) {
            double side = side_of(x[i]);
            x[i] = side * lim;
            if (side * x[i + 1] > 0.0) x[i + 1] = 0.0;
        }
    }
}

static inline double hermite(double tau, double d0, double m0, double d1, double m1) {
    double s2 = tau * tau, s3 = tau * tau * tau;
    return (2 * s3 - 3 * s2 + 1) * d0 + (s3 - 2 * s2 + tau) * m0 + (-2 * s3 + 3 * s2) * d1 +
           (s3 - s2) * m1;
}

static inline int flaps_inside(const double *x, double lim) {
    return fabs(x[0]) <= lim && fabs(x[4]) <= lim;
}

/* The bisection of stop_crossing: the root of the cubic Hermite interpolant with values
 * d0 < 0 < d1 and scaled slopes m0, m1 on [0, 1], to 1e-12 of the interval (40 halvings,
 * two at a time: the second halving's two candidate midpoints evaluated beside the first's):
 * the right end of the last interval, the first point of the bisection's grid (multiples of
 * 2^-40) at which the interpolant, as hermite computes it, is not below zero. */
static double bisect_crossing(double d0, double m0, double d1, double m1) {
    double lo = 0.0, hi = 1.0;
    for (int it = 0; it < 20; it++) {
        double mid = 0.5 * (lo + hi);
        double below = 0.5 * (lo + mid), above = 0.5 * (mid + hi);
        double h_mid = hermite(mid, d0, m0, d1, m1);
        double h_below = hermite(below, d0, m0, d1, m1);
        double h_above = hermite(above, d0, m0, d1, m1);
        if (h_mid < 0.0) {
            lo = mid;
            if (h_above < 0.0)
                lo = above;
            else
                hi = above;
        } else {
            hi = mid;
            if (h_below < 0.0)
                lo = below;
            else
                hi = below;
        }
    }
    return hi;
}

#define CROSSING_GRID 1099511627776.0 /* 2^40: the bisection's grid points per interval */

/* bisect_crossing's result without its 40 halvings, the same number, or -1 where this
 * cannot vouch for it (then bisect). The interpolant h(s) = c3 s^3 + c2 s^2 + m0 s + d0 has
 * h' >= S / 32 on [0, 1] (S = |d0| + |m0| + |d1| + |m1|: a bound checked below, far above
 * its own rounding), so it rises through one root. hermite's rounding is under 16 u S
 * (u = 2^-53; a first-order bound of its operations on [0, 1]), so it can flip hermite's
 * sign only within 16 u S / (S / 32) = 2^-44 of the root (within 2^-41 even for 8 times that
 * rounding): on at most one point of the bisection's grid (2^-40 apart). Along the grid,
 * hermite's signs are then negative up to one point and not negative from it on, and the
 * bisection ends at that point. Newton's method locates the root; hermite itself, at the
 * grid points around it, finds the sign change, and a window whose ends do not bracket it
 * (Newton not converged) goes to the bisection. Grid points 0 and 1 are the bisection's
 * starting ends, never evaluated (h(0) = d0 < 0 < d1 = h(1)). For S in [2^-500, 2^500] (far
 * from underflow and overflow), else it bisects. tests/test_kernel.py holds it to the
 * bisection on roots placed on and between grid points, and at extreme magnitudes. */
static double fast_crossing(double d0, double m0, double d1, double m1) {
    const double size = fabs(d0) + fabs(m0) + fabs(d1) + fabs(m1);
    /* magnitudes where the bounds below hold: no underflow in c2^2 or hermite, no overflow
     * in 3 c3 (a flight's S is 1e-19 or more; non-finite data fails here too) */
    if (!(size >= 0x1p-500 && size <= 0x1p500)) return -1.0;
    const double c3 = 2.0 * d0 + m0 - 2.0 * d1 + m1, c2 = -3.0 * d0 - 2.0 * m0 + 3.0 * d1 - m1;
    double slope = m0 < m1 ? m0 : m1; /* h' at the ends, then at its minimum inside */
    if (c3 > 0.0 && -c2 > 0.0 && -c2 < 3.0 * c3) {
        double inner = m0 - c2 * c2 / (3.0 * c3);
        slope = inner < slope ? inner : slope;
    }
    if (!(slope >= 0.03125 * size)) return -1.0;
    double r = d0 / (d0 - d1); /* the chord's root, in (0, 1) */
    for (int it = 0; it < 8; it++) { /* until a step is well inside a grid interval */
        double f = ((c3 * r + c2) * r + m0) * r + d0;
        double fp = (3.0 * c3 * r + 2.0 * c2) * r + m0;
        double step = f / fp;
        r -= step;
        r = r < 0.0 ? 0.0 : (r > 1.0 ? 1.0 : r);
        if (fabs(step) < 0x1p-44) break;
    }
    const double top = CROSSING_GRID;
    double n0 = floor(r * top) - 1.0; /* the window n0 .. n0 + 3 of grid points */
    int below[4];
    for (int j = 0; j < 4; j++) {
        double n = n0 + (double)j;
        below[j] = n <= 0.0 ? 1 : (n >= top ? 0 : hermite(n / top, d0, m0, d1, m1) < 0.0);
    }
    if (!below[0] || below[3]) return -1.0;
    int j = 1;
    while (below[j]) j++;
    return (n0 + (double)j) / top;
}

/* The fraction of an interval (of length `span` s, from state x0 to its unsplit RK4 result x1)
 * at which a flap first meets its stop: the root of each flap's cubic Hermite interpolant of
 * its distance to the stop, by bisection to 1e-12 of the interval (bisect_crossing, whose
 * result fast_crossing gives without the halvings where it can); 0 for a flap already past
 * its stop at x0, 1 when none crosses. The states may be a plant state or the continuous
 * lead's augmented one (the flaps at the same indices). */
static double stop_crossing(const double *x0, const double *x1, double span, double lim) {
    double tau_hit = 1.0;
    for (int j = 0; j < 2; j++) {
        int i = FLAPS[j];
        if (fabs(x1[i]) <= lim) continue;
        double side = side_of(x1[i]);
        double d0 = side * x0[i] - lim, d1 = side * x1[i] - lim;
        double m0 = side * x0[i + 1] * span, m1 = side * x1[i + 1] * span;
        if (d0 >= 0.0) return 0.0;
        double hi = fast_crossing(d0, m0, d1, m1);
        if (hi < 0.0) hi = bisect_crossing(d0, m0, d1, m1);
        if (hi < tau_hit) tau_hit = hi;
    }
    return tau_hit;
}

/* One interval of a split piece: from x over fractions [t0, t1] of the piece, into out; ctx
 * is what it integrates with (split_loop). */
typedef void (*SplitInterval)(const double *x, const void *ctx, double t0, double t1,
                              double *out);

/* The stop split of a piece of length h, for any state whose flaps are at FLAPS (the plant's
 * 9 numbers, or the continuous lead's augmented 11): from x0, whose unsplit result over
 * fractions [t0, t1] is x1, split at the first stop crossing (stop_crossing), the flap put on
 * its stop there and the rest integrated again, split once more if it runs past a stop again,
 * to `depth` 4; each sub-interval by `interval`. The result in out (n numbers). */
static void split_loop(const double *x0, const double *x1, int n, SplitInterval interval,
                       const void *ctx, double t0, double t1, double h, double lim, int depth,
                       double *out) {
    double xs0[NA], xs1[NA], x_hit[NA], x_end[NA];
    const size_t size = (size_t)n * sizeof(double);
    memcpy(xs0, x0, size);
    memcpy(xs1, x1, size);
    for (;; depth++) {
        double t_hit = t0 + stop_crossing(xs0, xs1, (t1 - t0) * h, lim) * (t1 - t0);
        if (depth >= 4 || t_hit >= t1) {
            memcpy(out, xs1, size);
            stop_flaps(out, lim);
            return;
        }
        if (t_hit > t0)
            interval(xs0, ctx, t0, t_hit, x_hit);
        else
            memcpy(x_hit, xs0, size);
        stop_flaps(x_hit, lim);
        interval(x_hit, ctx, t_hit, t1, x_end);
        if (flaps_inside(x_end, lim)) {
            memcpy(out, x_end, size);
            return;
        }
        memcpy(xs0, x_hit, size); /* the rest of the interval, once more split */
        memcpy(xs1, x_end, size);
        t0 = t_hit;
    }
}

/* What a plant piece's sub-intervals are integrated with: the held drive, A at the piece's
 * stages, the wind (or NULL), its length, the flap limit, whether A is blocked. */
typedef struct {
    const double *drive, *stages, *w;
    double h, lim;
    int blocked;
} PlantPiece;

/* The plant's sub-interval: rk4 with A at its start, middle and end (a_at). */
static void plant_interval(const double *x, const void *ctx, double t0, double t1,
                           double *out) {
    const PlantPiece *p = ctx;
    double ma[NN], mb[NN], mc[NN];
    a_at(p->stages, t0, ma, p->blocked);
    a_at(p->stages, 0.5 * (t0 + t1), mb, p->blocked);
    a_at(p->stages, t1, mc, p->blocked);
    rk4(x, p->drive, ma, mb, mc, (t1 - t0) * p->h, p->lim, p->w, out, p->blocked);
}

/* plant._split_at_stop: integrate x0 over fractions [t0, t1] of a step of length h whose
 * unsplit RK4 result is x1, splitting at the first stop crossing; result in out. `blocked`:
 * the stages' A is blocked (matvec). */
static void split_at_stop(const double *x0, const double *x1, const double *drive,
                          const double *stages, double t0, double t1, double h, double lim,
                          int depth, const double *w, double *out, int blocked) {
    const PlantPiece piece = {drive, stages, w, h, lim, blocked};
    split_loop(x0, x1, NS, plant_interval, &piece, t0, t1, h, lim, depth, out);
}

/* plant.rk4_step: one piece with the stop split (`blocked`: split_at_stop's) */
static void rk4_step(const double *x, const double *drive, const double *stages, double h,
                     double lim, const double *w, double *out, int blocked) {
    double x_new[NS];
    rk4(x, drive, stages, stages + NN, stages + 2 * NN, h, lim, w, x_new, blocked);
    if (flaps_inside(x_new, lim)) {
        memcpy(out, x_new, sizeof x_new);
        return;
    }
    split_at_stop(x, x_new, drive, stages, 0.0, 1.0, h, lim, 0, w, out, blocked);
}

/* crossings(d, m): the stop crossing of each interpolant d0 = d[0, j] < 0 < d1 = d[1, j],
 * slopes m[:, j] -> (fast_crossing's result or -1, bisect_crossing's), each (n,). */
static PyObject *kernel_crossings(PyObject *Py_UNUSED(module), PyObject *args) {
    PyObject *d_o, *m_o;
    if (!PyArg_ParseTuple(args, "OO", &d_o, &m_o)) return NULL;
    PyArrayObject *d = (PyArrayObject *)PyArray_FROMANY(d_o, NPY_DOUBLE, 2, 2, NPY_ARRAY_IN_ARRAY);
    PyArrayObject *m = d ? (PyArrayObject *)PyArray_FROMANY(m_o, NPY_DOUBLE, 2, 2,
                                                            NPY_ARRAY_IN_ARRAY)
                         : NULL;
    PyObject *result = NULL;
    if (m == NULL) goto done;
    npy_intp n = PyArray_DIM(d, 1);
    if (PyArray_DIM(d, 0) != 2 || PyArray_DIM(m, 0) != 2 || PyArray_DIM(m, 1) != n) {
        PyErr_SetString(PyExc_ValueError, "crossings: d and m must be (2, n)");
        goto done;
    }
    const double *dd = (const double *)PyArray_DATA(d), *md = (const double *)PyArray_DATA(m);
    for (npy_intp j = 0; j < n; j++)
        if (!(dd[j] < 0.0 && dd[n + j] > 0.0)) {
            PyErr_SetString(PyExc_ValueError, "crossings: each needs d[0] < 0 < d[1]");
            goto done;
        }
    npy_intp dims[1] = {n};
    PyArrayObject *fast = (PyArrayObject *)PyArray_SimpleNew(1, dims, NPY_DOUBLE);
    PyArrayObject *slow = fast ? (PyArrayObject *)PyArray_SimpleNew(1, dims, NPY_DOUBLE) : NULL;
    if (slow == NULL) {
        Py_XDECREF(fast);
        goto done;
    }
    double *fd = (double *)PyArray_DATA(fast), *sd = (double *)PyArray_DATA(slow);
    for (npy_intp j = 0; j < n; j++) {
        fd[j] = fast_crossing(dd[j], md[j], dd[n + j], md[n + j]);
        sd[j] = bisect_crossing(dd[j], md[j], dd[n + j], md[n + j]);
    }
    result = Py_BuildValue("(NN)", fast, slow);
done:
    Py_XDECREF(d);
    Py_XDECREF(m);
    return result;
}
