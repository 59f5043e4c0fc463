/* rocket_env._kernel: the compiled integration of a control period and the env's step.
 *
 * This is the one integrator of the plant's control periods (rocket_env.periods.advance and
 * advance_batch, the single env, the vector env): it applies the tables that
 * rocket_env.periods.step_table builds from the equations (plant.system_matrices); it holds no
 * model of its own. Its arithmetic follows plant.rk4_step (the reference form of one RK4
 * piece with the exact flap-stop split, kept in Python for the tests) operation for
 * operation, except the order of the matrix-vector sums, so the two agree to rounding.
 *
 * A control period k of a Table is integrated in one of three ways (periods.advance's
 * docstring): the composed map when neither flap can reach a stop (a cheap bound from the
 * servo's own maps, then the substep ends); the composed map with a held flap's drive
 * replaced by c0 delta when a flap sits still on its stop pushed outward; else piece by
 * piece, each piece by its RK4 map unless a flap is on or crosses a stop, a crossing found on
 * the piece's cubic Hermite interpolant by bisection and the piece split there.
 *
 * Flight (below) is one flight's env step, Batch the vector env's: action check and scaling,
 * the gain-mode lead filter, the period, the observation, reward and info, with the same
 * arithmetic as the step's Python oracle, tests/python_step.py (tests/test_kernel.py holds
 * the two to the bit). Both read their settings by name (rocket_env.specs).
 *
 * Both run the same lane functions (the *_lanes below). A lane is one env; its state is held
 * state-major, state s of lane l at x[s * xs + l]: the vector env's (9, n) buffer, or one
 * state (xs = 1, one lane). The vector env steps its envs in runs of consecutive envs at one
 * control step, every lane of a run through the same arithmetic, which the compiler turns
 * into vector instructions (the functions marked VECTOR_CLONES are compiled for AVX-512 and
 * AVX2 as well, picked when the module loads). Nothing is reordered or fused (setup.py:
 * -ffp-contract=off), so a lane's result does not depend on the instructions or on its
 * neighbours, and a vector env's env equals the single env to the bit. A lane whose period
 * needs a piece integrated or split takes that piece alone, by the same functions.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

/* No multiply and add is fused (contracted) anywhere: setup.py gives gcc and clang
 * -ffp-contract=off, and these say it to the compilers that read them. */
#if defined(_MSC_VER)
#pragma fp_contract(off)
#elif defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

/* Functions compiled for the machine's vector instructions too, picked when the module loads
 * (the same arithmetic: nothing contracted). glibc's ifunc picks them; elsewhere (musl, other
 * systems and machines) they are compiled once, for the build's target. */
#if defined(__x86_64__) && defined(__linux__) && defined(__GLIBC__) && defined(__has_attribute)
#if __has_attribute(target_clones)
#define VECTOR_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#endif
#endif
#ifndef VECTOR_CLONES
#define VECTOR_CLONES
#endif

/* The vector env steps its envs in runs: up to RUN consecutive envs at one row and plant
 * period (all of them, when the flights are nominal and started together), lane by lane. */
#define RUN 128
/* The lane functions (below) are inlined where they are called, so that each is compiled
 * for the vector instructions of the clone that calls it. */
#if defined(__GNUC__)
#define LANES static inline __attribute__((always_inline))
#elif defined(_MSC_VER)
#define LANES static __forceinline
#else
#define LANES static inline
#endif

#define NS 9           /* states */
#define NN (NS * NS)   /* entries of A */
#define NA (NS + 2)    /* the continuous lead's augmented state: the plant's and two networks' */
#define MAX_SUBSTEPS 1000
#define MAX_PIECE_EDGES (MAX_SUBSTEPS + 3) /* a period's substep edges, a jump or two more */
#define STOP_MARGIN_FACTOR 8.0 /* periods.STOP_MARGIN_FACTOR */

static const int FLAPS[2] = {0, 4};
/* plant.DISTURBANCE_COLUMNS: (row of x', column of A, index in w) */
static const int DCOL[3][3] = {{6, 6, 0}, {8, 6, 0}, {3, 0, 1}};

/* ---------------------------------------------------------------------------------------- */
/* Table                                                                                    */

typedef struct {
    PyObject_HEAD
    PyObject *arrays; /* tuple: keeps every array below alive */
    const double *phi, *gamma, *gamma_w; /* (P, 9, 9), (P, 9, 2), (P, 9, 2) or NULL */
    const npy_bool *uniform;             /* (P,) */
    Py_ssize_t n_periods;
    const npy_int64 *first; /* (P + 1,) or NULL: no pieces tabulated */
    const double *h, *a, *piece_phi, *piece_gamma; /* (n, ), (n, 3, 9, 9), (n, 9, 9), (n, 9, 2) */
    Py_ssize_t n_pieces;
    const double *servo; /* (substeps, 2, 3) */
    Py_ssize_t substeps;
    double w_y, w_r, w_e, mc0, c0, c1, margin, inv_c0;
    int blocked, pieces_blocked; /* the maps do not couple roll and pitch (periods._block_maps) */
    int stages_blocked;          /* nor the pieces' A */
} TableObject;

/* The pieces of one period: a table's (t, period p: its h and a), or made from lane l's
 * rocket (r, its period k, the servos' `speed`: lane_piece), one at a time (piece_at), or
 * those made before and kept (h, a and the maps phi, gamma: batch_pieces); `blocked`: their
 * A is (stages_blocked). */
struct RocketsObject;
typedef struct {
    const TableObject *t;
    Py_ssize_t p;
    const struct RocketsObject *r;
    Py_ssize_t l, k;
    const double *speed;
    const double *h, *a, *phi, *gamma; /* kept pieces (count each), or NULL */
    double edges[MAX_PIECE_EDGES];
    Py_ssize_t count;
    int blocked;
} Pieces;

static void pieces_of_table(Pieces *q, const TableObject *t, Py_ssize_t p) {
    q->t = t, q->p = p, q->r = NULL, q->blocked = t->stages_blocked;
    q->h = q->a = q->phi = q->gamma = NULL;
    q->count = (Py_ssize_t)(t->first[p + 1] - t->first[p]);
}

/* Piece j: its length, and A at its stages (3 NN) in `stages` or, for a table's, *stages
 * pointed at the table's. */
static double piece_at(const Pieces *q, Py_ssize_t j, double *buf, const double **stages);

static void Table_dealloc(TableObject *self) {
    Py_XDECREF(self->arrays);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* A C-contiguous array of `type` with `ndim` dims whose trailing dims are `tail`. */
static PyArrayObject *as_array(PyObject *obj, int type, int ndim, const npy_intp *tail,
                               const char *name) {
    PyArrayObject *arr = (PyArrayObject *)PyArray_FROMANY(obj, type, ndim, ndim,
                                                          NPY_ARRAY_IN_ARRAY);
    if (arr == NULL) {
        PyErr_Format(PyExc_ValueError, "Table: %s must be a %d-d array of %s", name, ndim,
                     type == NPY_DOUBLE ? "float64" : type == NPY_BOOL ? "bool" : "int64");
        return NULL;
    }
    for (int i = 1; i < ndim; i++) {
        if (PyArray_DIM(arr, i) != tail[i - 1]) {
            PyErr_Format(PyExc_ValueError, "Table: %s has dimension %d of size %zd, not %zd",
                         name, i, (Py_ssize_t)PyArray_DIM(arr, i), (Py_ssize_t)tail[i - 1]);
            Py_DECREF(arr);
            return NULL;
        }
    }
    return arr;
}

/* 1 when every map of `m` (9 x 9 each) and its inputs `g` (9 x 2 each, or NULL; column 0 the roll
 * channel's, 1 the pitch channel's, `swap` for the disturbance columns, whose wind enters
 * pitch and bias roll) stays within the roll (states 0-3) and pitch (4-8) blocks. */
static int within_blocks(const double *m, const double *g, Py_ssize_t count, int swap) {
    for (Py_ssize_t n = 0; n < count; n++)
        for (int i = 0; i < NS; i++) {
            int roll_row = i < 4;
            for (int j = 0; m != NULL && j < NS; j++)
                if (m[n * NN + i * NS + j] != 0.0 && (j < 4) != roll_row) return 0;
            if (g != NULL && g[n * 2 * NS + 2 * i + (roll_row != swap ? 1 : 0)] != 0.0) return 0;
        }
    return 1;
}

static int Table_init(TableObject *self, PyObject *args, PyObject *kwds) {
    if (self->arrays != NULL) {
        PyErr_SetString(PyExc_TypeError, "a Table is initialised once");
        return -1;
    }
    static char *kwlist[] = {"phi", "gamma", "uniform", "servo", "servo_clear", "c0", "c1",
                             "accel_bound", "first", "h", "a", "piece_phi", "piece_gamma",
                             "gamma_w", NULL};
    PyObject *phi_o, *gamma_o, *uniform_o, *servo_o, *first_o = Py_None, *h_o = Py_None,
             *a_o = Py_None, *pphi_o = Py_None, *pgamma_o = Py_None, *gw_o = Py_None;
    double clear[4], c0, c1, accel_bound;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OOOO(dddd)ddd|OOOOOO", kwlist, &phi_o,
                                     &gamma_o, &uniform_o, &servo_o, &clear[0], &clear[1],
                                     &clear[2], &clear[3], &c0, &c1, &accel_bound, &first_o,
                                     &h_o, &a_o, &pphi_o, &pgamma_o, &gw_o))
        return -1;
    npy_intp t99[2] = {NS, NS}, t92[2] = {NS, 2}, t399[3] = {3, NS, NS}, t23[2] = {2, 3};
    PyArrayObject *arr[10] = {NULL};
    int n = 0;
#define TAKE(obj, type, nd, tail, name)                                                        \
    (arr[n] = as_array(obj, type, nd, tail, name), arr[n] == NULL ? NULL : arr[n++])
    PyArrayObject *phi = TAKE(phi_o, NPY_DOUBLE, 3, t99, "phi");
    PyArrayObject *gamma = phi ? TAKE(gamma_o, NPY_DOUBLE, 3, t92, "gamma") : NULL;
    PyArrayObject *uniform = gamma ? TAKE(uniform_o, NPY_BOOL, 1, NULL, "uniform") : NULL;
    PyArrayObject *servo = uniform ? TAKE(servo_o, NPY_DOUBLE, 3, t23, "servo") : NULL;
    if (servo == NULL) goto fail;
    Py_ssize_t periods = PyArray_DIM(phi, 0);
    if (PyArray_DIM(gamma, 0) != periods || PyArray_DIM(uniform, 0) != periods) {
        PyErr_SetString(PyExc_ValueError, "Table: phi, gamma and uniform differ in length");
        goto fail;
    }
    if (PyArray_DIM(servo, 0) < 1 || PyArray_DIM(servo, 0) > MAX_SUBSTEPS) {
        PyErr_SetString(PyExc_ValueError, "Table: servo needs 1 to 1000 substep maps");
        goto fail;
    }
    const double *gamma_w = NULL;
    if (gw_o != Py_None) {
        PyArrayObject *gw = TAKE(gw_o, NPY_DOUBLE, 3, t92, "gamma_w");
        if (gw == NULL) goto fail;
        if (PyArray_DIM(gw, 0) != periods) {
            PyErr_SetString(PyExc_ValueError, "Table: gamma_w differs from phi in length");
            goto fail;
        }
        gamma_w = (const double *)PyArray_DATA(gw);
    }
    const npy_int64 *first_d = NULL;
    const double *h_d = NULL, *a_d = NULL, *pphi_d = NULL, *pgam_d = NULL;
    Py_ssize_t n_pieces = 0;
    if (first_o != Py_None) {
        PyArrayObject *first = TAKE(first_o, NPY_INT64, 1, NULL, "first");
        PyArrayObject *h = first ? TAKE(h_o, NPY_DOUBLE, 1, NULL, "h") : NULL;
        PyArrayObject *a = h ? TAKE(a_o, NPY_DOUBLE, 4, t399, "a") : NULL;
        PyArrayObject *pphi = a ? TAKE(pphi_o, NPY_DOUBLE, 3, t99, "piece_phi") : NULL;
        PyArrayObject *pgam = pphi ? TAKE(pgamma_o, NPY_DOUBLE, 3, t92, "piece_gamma") : NULL;
        if (pgam == NULL) goto fail;
        Py_ssize_t pieces = PyArray_DIM(h, 0);
        const npy_int64 *f = (const npy_int64 *)PyArray_DATA(first);
        int ok = PyArray_DIM(first, 0) == periods + 1 && PyArray_DIM(a, 0) == pieces &&
                 PyArray_DIM(pphi, 0) == pieces && PyArray_DIM(pgam, 0) == pieces && f[0] == 0;
        for (Py_ssize_t k = 0; ok && k < periods; k++) /* 1 to MAX_PIECE_EDGES - 1 a period */
            ok = f[k] < f[k + 1] && f[k + 1] - f[k] < MAX_PIECE_EDGES && f[k + 1] <= pieces;
        if (!ok) {
            PyErr_SetString(PyExc_ValueError,
                            "Table: first must index the pieces (first[0] = 0, increasing, "
                            "at most the number of pieces, 1 to 1002 a period; one entry more "
                            "than periods)");
            goto fail;
        }
        first_d = f;
        h_d = (const double *)PyArray_DATA(h);
        a_d = (const double *)PyArray_DATA(a);
        pphi_d = (const double *)PyArray_DATA(pphi);
        pgam_d = (const double *)PyArray_DATA(pgam);
        n_pieces = pieces;
    }
#undef TAKE
    self->gamma_w = gamma_w;
    self->first = first_d;
    self->h = h_d;
    self->a = a_d;
    self->piece_phi = pphi_d;
    self->piece_gamma = pgam_d;
    self->n_pieces = n_pieces;
    self->phi = (const double *)PyArray_DATA(phi);
    self->gamma = (const double *)PyArray_DATA(gamma);
    self->uniform = (const npy_bool *)PyArray_DATA(uniform);
    self->n_periods = periods;
    self->servo = (const double *)PyArray_DATA(servo);
    self->substeps = PyArray_DIM(servo, 0);
    self->w_y = clear[0];
    self->w_r = clear[1];
    self->w_e = clear[2];
    self->mc0 = clear[3];
    self->c0 = c0;
    self->inv_c0 = 1.0 / c0;
    self->c1 = c1;
    self->margin = STOP_MARGIN_FACTOR * accel_bound;
    self->blocked = within_blocks(self->phi, self->gamma, periods, 0) &&
                    (self->gamma_w == NULL || within_blocks(NULL, self->gamma_w, periods, 1));
    self->pieces_blocked =
        self->first != NULL &&
        within_blocks(self->piece_phi, self->piece_gamma, self->n_pieces, 0);
    self->stages_blocked =
        self->first != NULL && within_blocks(self->a, NULL, 3 * self->n_pieces, 0);
    PyObject *keep = PyTuple_New(n);
    if (keep == NULL) goto fail;
    for (int i = 0; i < n; i++) PyTuple_SET_ITEM(keep, i, (PyObject *)arr[i]);
    Py_XSETREF(self->arrays, keep);
    return 0;
fail:
    for (int i = 0; i < n; i++) Py_XDECREF(arr[i]);
    return -1;
}

/* ---------------------------------------------------------------------------------------- */
/* One RK4 piece with the stop (plant.rk4_step, plant._split_at_stop)                       */

static inline double side_of(double v) { return copysign(1.0, v); }

/* out = a x; `blocked`: a's entries outside the roll and pitch blocks are zero, and their
 * terms are left out (a sum that starts at +0 is never -0, so adding a zero term changes
 * nothing: the same result). */
static inline void matvec(const double *a, const double *x, double *out, int blocked) {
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
 * `blocked`: only the entries of the roll and pitch blocks (the only ones matvec reads). */
static void a_at(const double *stages, double tau, double *out, int blocked) {
    double c0 = 2.0 * (tau - 0.5) * (tau - 1.0);
    double ch = 4.0 * tau * (tau - 1.0);
    double c1 = 2.0 * tau * (tau - 0.5);
    const double *a0 = stages, *ah = stages + NN, *a1 = stages + 2 * NN;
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

/* The fraction of an interval (of length `span` s, from state x0 to its unsplit RK4 result x1)
 * at which a flap first meets its stop: the root of each flap's cubic Hermite interpolant of
 * its distance to the stop, by bisection to 1e-12 of the interval (40 halvings, two at a time:
 * the second halving's two candidate midpoints evaluated beside the first's); 0 for a flap
 * already past its stop at x0, 1 when none crosses. The states may be a plant state or the
 * continuous lead's augmented one (the flaps at the same indices). */
static double stop_crossing(const double *x0, const double *x1, double span, double lim) {
    double tau_hit = 1.0;
    for (int j = 0; j < 2; j++) {
        int i = FLAPS[j];
        if (fabs(x1[i]) <= lim) continue;
        double side = side_of(x1[i]);
        double d0 = side * x0[i] - lim, d1 = side * x1[i] - lim;
        double m0 = side * x0[i + 1] * span, m1 = side * x1[i + 1] * span;
        if (d0 >= 0.0) return 0.0;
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

/* ---------------------------------------------------------------------------------------- */
/* A piece's RK4 map (periods._rk4_maps)                                                    */

#define MAX_AUG (NS + 2) /* the largest augmented system: the plant's states and 2 inputs */

/* The RK4 step of z' = Z z as a matrix, for one piece of length h: z the M numbers of
 * (x, e) with e held, `z3` its Z at the stage start, middle and end (3 x M x M, row-major);
 * out = I + h/6 (k1 + 2 k2 + 2 k3 + k4), k1 = Z0, k2 = Z1 (I + h/2 k1), k3 = Z1 (I + h/2 k2),
 * k4 = Z2 (I + h k3): the one arithmetic of every piece's map, whether tabulated
 * (periods.step_table) or made for a period when it is flown (stack_period). */
static void rk4_map(const double *z3, int M, double h, double *out) {
    double k1[MAX_AUG * MAX_AUG], k2[MAX_AUG * MAX_AUG], k3[MAX_AUG * MAX_AUG],
        k4[MAX_AUG * MAX_AUG], y[MAX_AUG * MAX_AUG];
    const int MM = M * M;
    const double half = 0.5 * h;
    const double *z0 = z3, *zh = z3 + MM, *z1 = z3 + 2 * MM;
    double *ks[3] = {k2, k3, k4};
    const double *zs[3] = {zh, zh, z1}, *prev[3] = {k1, k2, k3};
    const double steps[3] = {half, half, h};
    memcpy(k1, z0, MM * sizeof(double));
    for (int q = 0; q < 3; q++) {
        for (int i = 0; i < M; i++) /* y = I + step * k_prev */
            for (int j = 0; j < M; j++)
                y[i * M + j] = (i == j ? 1.0 : 0.0) + steps[q] * prev[q][i * M + j];
        for (int i = 0; i < M; i++) /* k = Z y */
            for (int j = 0; j < M; j++) {
                double s = 0.0;
                for (int p = 0; p < M; p++) s += zs[q][i * M + p] * y[p * M + j];
                ks[q][i * M + j] = s;
            }
    }
    const double h6 = h / 6.0;
    for (int i = 0; i < M; i++)
        for (int j = 0; j < M; j++) {
            int e = i * M + j;
            out[e] = (i == j ? 1.0 : 0.0) + h6 * (k1[e] + 2.0 * k2[e] + 2.0 * k3[e] + k4[e]);
        }
}

/* rk4_maps(z, h): rk4_map of each piece, z (n, 3, M, M) and h (n,) -> (n, M, M). */
static PyObject *kernel_rk4_maps(PyObject *Py_UNUSED(module), PyObject *args) {
    PyObject *z_o, *h_o;
    if (!PyArg_ParseTuple(args, "OO", &z_o, &h_o)) return NULL;
    PyArrayObject *z = (PyArrayObject *)PyArray_FROMANY(z_o, NPY_DOUBLE, 4, 4, NPY_ARRAY_IN_ARRAY);
    PyArrayObject *h = z ? (PyArrayObject *)PyArray_FROMANY(h_o, NPY_DOUBLE, 1, 1,
                                                            NPY_ARRAY_IN_ARRAY)
                         : NULL;
    PyArrayObject *out = NULL;
    if (h == NULL) goto done;
    npy_intp n = PyArray_DIM(z, 0), M = PyArray_DIM(z, 2);
    if (PyArray_DIM(z, 1) != 3 || PyArray_DIM(z, 3) != M || M < 1 || M > MAX_AUG ||
        PyArray_DIM(h, 0) != n) {
        PyErr_SetString(PyExc_ValueError, "rk4_maps: z must be (n, 3, M, M) with M <= 11, h (n,)");
        goto done;
    }
    npy_intp dims[3] = {n, M, M};
    out = (PyArrayObject *)PyArray_SimpleNew(3, dims, NPY_DOUBLE);
    if (out == NULL) goto done;
    const double *zd = (const double *)PyArray_DATA(z), *hd = (const double *)PyArray_DATA(h);
    double *od = (double *)PyArray_DATA(out);
    for (npy_intp j = 0; j < n; j++) rk4_map(zd + j * 3 * M * M, (int)M, hd[j], od + j * M * M);
done:
    Py_XDECREF(z);
    Py_XDECREF(h);
    return (PyObject *)out;
}

/* ---------------------------------------------------------------------------------------- */
/* The continuous lead network (rocket_env.lead, lead_realization="continuous")             */

/* The lead networks integrated with the plant: the state z = (x, xi_r, xi_p), each network
 * gain (s + zero)/(s + pole) = gain (1 + (zero - pole)/(s + pole)) with state
 * xi' = -pole xi + e, e = cmd - angle, and the drive e_a = K gain (e + (zero - pole) xi),
 * K and cmd held over the period. Within a period the drive follows the state, so a period
 * is integrated piece by piece (the table's pieces, A at their stages) by RK4 of the
 * augmented system, the flap stop as rk4_step does it: a flap on its stop and pushed
 * outward (by the drive at the piece's start) is held there, until the push turns inward
 * (lead_interval splits the piece there), and a piece in which a flap runs past its stop is
 * split where it meets it. */

typedef struct {
    double kg[2];  /* K gain */
    double zp[2];  /* zero - pole */
    double pole[2];
    double cmd[2];
} LeadLoop;

static const int ANGLES[2] = {2, 7}; /* roll, pitch */

static inline void lead_drive(const LeadLoop *c, const double *z, double *drive) {
    for (int j = 0; j < 2; j++)
        drive[j] = c->kg[j] * ((c->cmd[j] - z[ANGLES[j]]) + c->zp[j] * z[NS + j]);
}

static void lead_derivative(const double *z, const LeadLoop *c, const double *a,
                            const int *held, double *k, int blocked) {
    double drive[2];
    lead_drive(c, z, drive);
    derivative(z, drive, a, held, NULL, k, blocked);
    for (int j = 0; j < 2; j++) k[NS + j] = -c->pole[j] * z[NS + j] + (c->cmd[j] - z[ANGLES[j]]);
}

/* The push of held flap j at state z (A `a`): its acceleration outward, side (a_d d + a_r r
 * + e_a), the drive the lead's at z. */
static inline double lead_push(const double *z, const LeadLoop *c, const double *a, int j) {
    double drive[2];
    int i = FLAPS[j];
    lead_drive(c, z, drive);
    return side_of(z[i]) * (a[(i + 1) * NS + i] * z[i] + a[(i + 1) * NS + i + 1] * z[i + 1] +
                            drive[j]);
}

/* rk4 of the augmented system: A at start a0, middle ah, end a1, the flaps `held` on their
 * stops for the step. */
static void lead_rk4(const double *z, const LeadLoop *c, const double *a0, const double *ah,
                     const double *a1, double h, const int *held, double *out, int blocked) {
    double k1[NA], k2[NA], k3[NA], k4[NA], y[NA];
    double hh = 0.5 * h;
    lead_derivative(z, c, a0, held, k1, blocked);
    for (int i = 0; i < NA; i++) y[i] = z[i] + hh * k1[i];
    lead_derivative(y, c, ah, held, k2, blocked);
    for (int i = 0; i < NA; i++) y[i] = z[i] + hh * k2[i];
    lead_derivative(y, c, ah, held, k3, blocked);
    for (int i = 0; i < NA; i++) y[i] = z[i] + h * k3[i];
    lead_derivative(y, c, a1, held, k4, blocked);
    double h6 = h / 6.0;
    for (int i = 0; i < NA; i++) out[i] = z[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}

/* Fractions [t0, t1] of a piece of length h (A at its stages) by one RK4 step, A at the
 * interval's start, middle and end. A flap on its stop and pushed outward at the start
 * (held_at_stop, by the lead's drive there) is held; as the drive follows the state, the
 * push may turn inward within the interval: then the interval is split where it does (the
 * push interpolated linearly between the ends), held up to there and the flap free after. */
static void lead_interval(const double *z, const LeadLoop *c, const double *stages, double t0,
                          double t1, double h, double lim, double *out, int blocked) {
    double ma[NN], mb[NN], mc[NN], drive[2];
    int held[2];
    a_at(stages, t0, ma, blocked);
    a_at(stages, 0.5 * (t0 + t1), mb, blocked);
    a_at(stages, t1, mc, blocked);
    lead_drive(c, z, drive);
    held_at_stop(z, drive, ma, lim, held);
    lead_rk4(z, c, ma, mb, mc, (t1 - t0) * h, held, out, blocked);
    if (!(held[0] | held[1])) return;
    double tau = 1.0;
    int released[2] = {0, 0};
    for (int j = 0; j < 2; j++) {
        if (!held[j]) continue;
        double p0 = lead_push(z, c, ma, j), p1 = lead_push(out, c, mc, j);
        if (p1 < 0.0) {
            double r = p0 / (p0 - p1);
            if (r < tau) tau = r;
            released[j] = 1;
        }
    }
    if (!(released[0] | released[1])) return;
    double t_rel = t0 + tau * (t1 - t0), z_rel[NA];
    a_at(stages, 0.5 * (t0 + t_rel), mb, blocked);
    a_at(stages, t_rel, mc, blocked);
    lead_rk4(z, c, ma, mb, mc, (t_rel - t0) * h, held, z_rel, blocked);
    a_at(stages, t_rel, ma, blocked);
    a_at(stages, 0.5 * (t_rel + t1), mb, blocked);
    a_at(stages, t1, mc, blocked);
    lead_drive(c, z_rel, drive);
    held_at_stop(z_rel, drive, ma, lim, held);
    for (int j = 0; j < 2; j++)
        if (released[j]) held[j] = 0;
    lead_rk4(z_rel, c, ma, mb, mc, (t1 - t_rel) * h, held, out, blocked);
}

/* PlantPiece's counterpart for the continuous lead's augmented state. */
typedef struct {
    const LeadLoop *c;
    const double *stages;
    double h, lim;
    int blocked;
} LeadPiece;

/* The augmented state's sub-interval (lead_interval). */
static void lead_piece_interval(const double *z, const void *ctx, double t0, double t1,
                                double *out) {
    const LeadPiece *p = ctx;
    lead_interval(z, p->c, p->stages, t0, t1, p->h, p->lim, out, p->blocked);
}

/* split_at_stop of the augmented system (split_loop, from depth 0), each sub-interval by
 * lead_interval */
static void lead_split_at_stop(const double *z0, const double *z1, const LeadLoop *c,
                               const double *stages, double t0, double t1, double h, double lim,
                               double *out, int blocked) {
    const LeadPiece piece = {c, stages, h, lim, blocked};
    split_loop(z0, z1, NA, lead_piece_interval, &piece, t0, t1, h, lim, 0, out);
}

/* The period of `q`'s pieces (a table's, or a lane's rocket's) from the augmented state z,
 * in place. */
static void lead_period(const Pieces *q, const LeadLoop *c, double lim, double *z) {
    double nz[NA], buf[3 * NN];
    const double *stages;
    for (Py_ssize_t j = 0; j < q->count; j++) {
        double h = piece_at(q, j, buf, &stages);
        lead_interval(z, c, stages, 0.0, 1.0, h, lim, nz, q->blocked);
        if (flaps_inside(nz, lim))
            memcpy(z, nz, sizeof nz);
        else
            lead_split_at_stop(z, nz, c, stages, 0.0, 1.0, h, lim, z, q->blocked);
    }
}

/* The blocked composed map of lanes 0..m-1: out = phi x + gamma e, only the roll and pitch
 * blocks' entries, the others being zero (the same sums without their zero terms). Lane l's
 * state s is at x[s * xs + l], its drive c at e[c * es + l], its result at out[s * os + l]. */
LANES void map_lanes(const double *phi, const double *gamma, const double *restrict x,
                     Py_ssize_t xs, const double *restrict e, Py_ssize_t es,
                     double *restrict out, Py_ssize_t os, Py_ssize_t m) {
    for (int i = 0; i < 4; i++) { /* roll: states 0..3, drive 0 */
        const double *row = phi + i * NS;
        double g = gamma[2 * i];
        for (Py_ssize_t l = 0; l < m; l++) {
            double s = 0.0;
            for (int j = 0; j < 4; j++) s += row[j] * x[j * xs + l];
            out[i * os + l] = s + g * e[l];
        }
    }
    for (int i = 4; i < NS; i++) { /* pitch: states 4..8, drive 1 */
        const double *row = phi + i * NS;
        double g = gamma[2 * i + 1];
        for (Py_ssize_t l = 0; l < m; l++) {
            double s = 0.0;
            for (int j = 4; j < NS; j++) s += row[j] * x[j * xs + l];
            out[i * os + l] = s + g * e[es + l];
        }
    }
}

/* phi x + gamma e (+ gamma_w w) of one state; `blocked`: the maps do not couple roll and
 * pitch (map_lanes, then the disturbance's terms, the sums' last). */
static inline void apply_map(const double *phi, const double *gamma, const double *gw,
                             const double *x, const double *e, const double *w, double *out,
                             int blocked) {
    if (blocked) {
        map_lanes(phi, gamma, x, 1, e, 1, out, 1, 1);
        if (gw != NULL)
            for (int i = 0; i < NS; i++) {
                int c = i < 4 ? 0 : 1;
                out[i] += gw[2 * i + 1 - c] * w[1 - c];
            }
        return;
    }
    for (int i = 0; i < NS; i++) {
        const double *row = phi + i * NS;
        double s = 0.0;
        for (int j = 0; j < NS; j++) s += row[j] * x[j];
        s += gamma[2 * i] * e[0] + gamma[2 * i + 1] * e[1];
        if (gw != NULL) s += gw[2 * i] * w[0] + gw[2 * i + 1] * w[1];
        out[i] = s;
    }
}

/* The map (phi, gamma; + gamma_w w, lane l's disturbance j at w[j * ws + l]) of lanes
 * 0..m-1 (the layout of map_lanes), with a held flap's drive taken from eff (c0 delta; lane
 * l's at eff[c * RUN + l]) and the flap put back on its stop at rest. Unless the maps are
 * blocked, one lane only: m = xs = os = 1. */
LANES void held_map_lanes(const double *phi, const double *gamma, const double *gw,
                          const double *w, Py_ssize_t ws, int blocked,
                          const double *restrict x, Py_ssize_t xs, const double *drive,
                          Py_ssize_t ds, const double *eff, unsigned char (*held)[RUN],
                          int any_held, double *restrict out, Py_ssize_t os, Py_ssize_t m) {
    const double *e = any_held ? eff : drive;
    Py_ssize_t es = any_held ? RUN : ds;
    if (!blocked) {
        double e1[2] = {e[0], e[es]}, w1[2] = {0.0, 0.0};
        if (gw != NULL) w1[0] = w[0], w1[1] = w[ws];
        apply_map(phi, gamma, gw, x, e1, gw != NULL ? w1 : NULL, out, blocked);
    } else {
        map_lanes(phi, gamma, x, xs, e, es, out, os, m);
        if (gw != NULL) /* apply_map's blocked sums: the disturbance's term last */
            for (int i = 0; i < NS; i++) {
                int c = i < 4 ? 0 : 1;
                double g = gw[2 * i + 1 - c];
                const double *wc = w + (1 - c) * ws;
                for (Py_ssize_t l = 0; l < m; l++) out[i * os + l] += g * wc[l];
            }
    }
    if (!any_held) return;
    for (int c = 0; c < 2; c++) {
        const double *d = x + FLAPS[c] * xs;
        double *od = out + FLAPS[c] * os, *orate = od + os;
        for (Py_ssize_t l = 0; l < m; l++) {
            od[l] = held[c][l] ? d[l] : od[l];
            orate[l] = held[c][l] ? 0.0 : orate[l];
        }
    }
}

/* plant.piece_step's first path, lane by lane (the layout of map_lanes): the piece's RK4 map
 * (phi, gamma; `stages` its A at start, middle and end), a flap held still on its stop by its
 * drive replaced with c0 delta and put back there. code[l] = 0 when that is lane l's piece,
 * in `out`; 1 when a flap is on its stop, pushed outward but not still (rk4_step integrates
 * the piece); 2 when the map runs past a stop (split_at_stop splits it at the crossing).
 * Unless the maps are blocked, one lane only: m = xs = os = 1. */
LANES void piece_lanes(const double *stages, const double *phi, const double *gamma,
                       int blocked, const double *restrict x, Py_ssize_t xs,
                       const double *restrict drive, Py_ssize_t ds, Py_ssize_t m,
                       double lim, double *restrict out, Py_ssize_t os,
                       unsigned char *restrict code) {
    unsigned char held[2][RUN], any_held = 0;
    double eff[2 * RUN];
    for (Py_ssize_t l = 0; l < m; l++) code[l] = 0;
    for (int c = 0; c < 2; c++) {
        int i = FLAPS[c];
        const double *d = x + i * xs, *r = d + xs, *e = drive + c * ds;
        double a_d = stages[(i + 1) * NS + i], a_r = stages[(i + 1) * NS + i + 1], c0 = -a_d;
        for (Py_ssize_t l = 0; l < m; l++) {
            unsigned char pushed = pushed_out(a_d, a_r, d[l], r[l], e[l], lim);
            unsigned char still = (r[l] == 0.0) & (fabs(d[l]) == lim);
            held[c][l] = pushed & still;
            code[l] |= pushed & !still;
            any_held |= held[c][l];
            eff[c * RUN + l] = held[c][l] ? c0 * d[l] : e[l];
        }
    }
    held_map_lanes(phi, gamma, NULL, NULL, 0, blocked, x, xs, drive, ds, eff, held, any_held, out,
                   os, m);
    for (Py_ssize_t l = 0; l < m; l++)
        code[l] = code[l] ? code[l] : 2 * !((fabs(out[l]) <= lim) & (fabs(out[4 * os + l]) <= lim));
}

/* plant.piece_step for one state (no disturbance): a piece of length h (A at its stages
 * `stages`) by its RK4 map (phi, gamma; `maps_blocked`: piece_lanes') unless a flap is on a
 * stop and not still there, or the map's result runs past a stop (`blocked`: the stages'). */
static void map_piece(const double *stages, const double *phi, const double *gamma,
                      int maps_blocked, int blocked, double h, const double *x,
                      const double *drive, double lim, double *out) {
    double x_new[NS];
    unsigned char code;
    piece_lanes(stages, phi, gamma, maps_blocked, x, 1, drive, 1, 1, lim, x_new, 1, &code);
    if (code == 0)
        memcpy(out, x_new, sizeof x_new);
    else if (code == 1) /* held, but not still: integrate it */
        rk4_step(x, drive, stages, h, lim, NULL, out, blocked);
    else
        split_at_stop(x, x_new, drive, stages, 0.0, 1.0, h, lim, 0, NULL, out, blocked);
}

/* map_piece of piece j of table t. */
static void piece_step(const TableObject *t, npy_int64 j, const double *x, const double *drive,
                       double lim, double *out) {
    map_piece(t->a + j * 3 * NN, t->piece_phi + j * NN, t->piece_gamma + j * 2 * NS,
              t->pieces_blocked, t->stages_blocked, t->h[j], x, drive, lim, out);
}

/* ---------------------------------------------------------------------------------------- */
/* One control period (periods.advance)                                                       */

/* periods.StepTable's clearance test, lane by lane: clear[l] = 1 when flap (d[l], r[l]) with
 * drive e[l] cannot reach its stop in the period: its cheap bound (the weights hold a rounding
 * allowance far above 1/c0's rounding), else the servo's substep ends. 1 when the bound
 * clears every lane. */
LANES int flap_clear_lanes(const TableObject *t, const double *restrict d,
                           const double *restrict r, const double *restrict e,
                           Py_ssize_t m, double lim, unsigned char *restrict clear) {
    const double w_y = t->w_y, w_r = t->w_r, w_e = t->w_e, inv_c0 = t->inv_c0;
    const double bound = lim * (1.0 - t->mc0);
    unsigned char all = 1;
    for (Py_ssize_t l = 0; l < m; l++) {
        clear[l] = (fabs(d[l]) < lim) &
                   (w_y * fabs(d[l] - e[l] * inv_c0) + w_r * fabs(r[l]) + w_e * fabs(e[l]) < bound);
        all &= clear[l];
    }
    if (all) return 1;
    double peak[RUN], rate[RUN];
    for (Py_ssize_t l = 0; l < m; l++) peak[l] = rate[l] = 0.0;
    for (Py_ssize_t j = 0; j < t->substeps; j++) {
        const double *s = t->servo + 6 * j;
        for (Py_ssize_t l = 0; l < m; l++) {
            double dd = fabs(s[0] * d[l] + s[1] * r[l] + s[2] * e[l]);
            double rr = fabs(s[3] * d[l] + s[4] * r[l] + s[5] * e[l]);
            peak[l] = dd > peak[l] ? dd : peak[l];
            rate[l] = rr > rate[l] ? rr : rate[l];
        }
    }
    const double margin = t->margin, c0 = t->c0, c1 = t->c1;
    for (Py_ssize_t l = 0; l < m; l++)
        clear[l] |= (fabs(d[l]) < lim) &
                    (peak[l] + margin * (fabs(e[l]) + c1 * rate[l] + c0 * lim) < lim);
    return 0;
}

/* 1 when flap (d, r) sits exactly on its stop at rest, pushed outward by drive e (plant's
 * held-still test). */
static inline int held_still(double c0, double d, double r, double e, double lim) {
    double accel = -c0 * d + e;
    /* np.sign(d), which is copysign(1, d) on the stop (|d| = lim > 0) */
    return (fabs(d) == lim) & (r == 0.0) & (copysign(1.0, d) * accel >= 0.0);
}

/* Period k of a uniform table by its composed map, in lanes 0..m-1 (the layout of map_lanes)
 * whose flaps are each clear of their stops or held still on one (ok[l] = 1; the others'
 * `out` is left undefined): a held flap's drive is replaced by c0 delta and the flap put back
 * on its stop; with a disturbance, its map gw and its values w (held_map_lanes). Unless the
 * table's maps are blocked, one lane only: m = xs = os = 1. */
LANES void period_map_lanes(const TableObject *t, Py_ssize_t k, const double *restrict x,
                            Py_ssize_t xs, const double *restrict drive, Py_ssize_t ds,
                            Py_ssize_t m, double lim, const double *gw, const double *w,
                            Py_ssize_t ws, double *restrict out, Py_ssize_t os,
                            unsigned char *restrict ok) {
    unsigned char clear[2][RUN], held[2][RUN], any_held = 0;
    double eff[2 * RUN];
    int all_clear = 1;
    for (int c = 0; c < 2; c++) {
        const double *d = x + FLAPS[c] * xs, *r = d + xs, *e = drive + c * ds;
        all_clear &= flap_clear_lanes(t, d, r, e, m, lim, clear[c]);
    }
    if (!all_clear) /* a flap clear of its stops is not on one */
        for (int c = 0; c < 2; c++) {
            const double *d = x + FLAPS[c] * xs, *r = d + xs, *e = drive + c * ds, c0 = t->c0;
            for (Py_ssize_t l = 0; l < m; l++) {
                unsigned char h = held_still(c0, d[l], r[l], e[l], lim);
                held[c][l] = h;
                any_held |= h;
                eff[c * RUN + l] = h ? c0 * d[l] : e[l];
            }
        }
    if (any_held)
        for (Py_ssize_t l = 0; l < m; l++)
            ok[l] = (held[0][l] | clear[0][l]) & (held[1][l] | clear[1][l]);
    else
        for (Py_ssize_t l = 0; l < m; l++) ok[l] = clear[0][l] & clear[1][l];
    held_map_lanes(t->phi + k * NN, t->gamma + k * 2 * NS, gw, w, ws, t->blocked, x, xs, drive,
                   ds, eff, held, any_held, out, os, m);
}

/* Period k from x; 0 when done, 1 when the period needs pieces the table does not hold. */
static int advance_one(const TableObject *t, const double *x, const double *drive, Py_ssize_t k,
                       double lim, const double *w, double *out) {
    const double *gw = (w != NULL && t->gamma_w != NULL) ? t->gamma_w + k * 2 * NS : NULL;
    if (t->uniform[k]) {
        unsigned char ok;
        period_map_lanes(t, k, x, 1, drive, 1, 1, lim, gw, w, 1, out, 1, &ok);
        if (ok) return 0;
    }
    if (t->first == NULL) return 1;
    double cur[NS], nxt[NS];
    memcpy(cur, x, sizeof cur);
    for (npy_int64 j = t->first[k]; j < t->first[k + 1]; j++) {
        if (w == NULL)
            piece_step(t, j, cur, drive, lim, nxt);
        else
            rk4_step(cur, drive, t->a + j * 3 * NN, t->h[j], lim, w, nxt, t->stages_blocked);
        memcpy(cur, nxt, sizeof cur);
    }
    memcpy(out, cur, sizeof cur);
    return 0;
}

/* The period index of row r: k_arr[r] when given, else k_all. -1 after raising. */
static Py_ssize_t period_of(const TableObject *t, const npy_int64 *k_arr, Py_ssize_t k_all,
                            Py_ssize_t r) {
    Py_ssize_t k = k_arr != NULL ? (Py_ssize_t)k_arr[r] : k_all;
    if (k < 0 || k >= t->n_periods) {
        PyErr_Format(PyExc_IndexError, "control period %zd outside the table's 0..%zd", k,
                     t->n_periods - 1);
        return -1;
    }
    return k;
}

static PyObject *Table_advance(TableObject *self, PyObject *args, PyObject *kwds) {
    static char *kwlist[] = {"x", "drive", "k", "limit", "disturbance", NULL};
    PyObject *x_o, *d_o, *k_o, *w_o = Py_None;
    double lim;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OOOd|O", kwlist, &x_o, &d_o, &k_o, &lim, &w_o))
        return NULL;
    if (self->arrays == NULL) {
        PyErr_SetString(PyExc_ValueError, "the Table is not initialised");
        return NULL;
    }
    PyArrayObject *x = NULL, *d = NULL, *k = NULL, *w = NULL, *out = NULL, *need = NULL;
    x = (PyArrayObject *)PyArray_FROMANY(x_o, NPY_DOUBLE, 2, 2, NPY_ARRAY_IN_ARRAY);
    if (x == NULL) goto done;
    Py_ssize_t n = PyArray_DIM(x, 0);
    if (PyArray_DIM(x, 1) != NS) {
        PyErr_SetString(PyExc_ValueError, "advance: x must have shape (n, 9)");
        goto done;
    }
    d = (PyArrayObject *)PyArray_FROMANY(d_o, NPY_DOUBLE, 2, 2, NPY_ARRAY_IN_ARRAY);
    if (d == NULL) goto done;
    if (PyArray_DIM(d, 0) != n || PyArray_DIM(d, 1) != 2) {
        PyErr_SetString(PyExc_ValueError, "advance: drive must have shape (n, 2)");
        goto done;
    }
    Py_ssize_t k_all = 0;
    const npy_int64 *k_arr = NULL;
    if (PyLong_Check(k_o) || PyArray_IsScalar(k_o, Integer)) {
        k_all = PyNumber_AsSsize_t(k_o, PyExc_IndexError);
        if (k_all == -1 && PyErr_Occurred()) goto done;
    } else {
        k = (PyArrayObject *)PyArray_FROMANY(k_o, NPY_INT64, 1, 1, NPY_ARRAY_IN_ARRAY);
        if (k == NULL) goto done;
        if (PyArray_DIM(k, 0) != n) {
            PyErr_SetString(PyExc_ValueError, "advance: k must be an int or have shape (n,)");
            goto done;
        }
        k_arr = (const npy_int64 *)PyArray_DATA(k);
    }
    const double *wd = NULL;
    if (w_o != Py_None) {
        if (self->gamma_w == NULL) {
            PyErr_SetString(PyExc_ValueError,
                            "a disturbance needs a step table built with disturbance_inputs");
            goto done;
        }
        w = (PyArrayObject *)PyArray_FROMANY(w_o, NPY_DOUBLE, 2, 2, NPY_ARRAY_IN_ARRAY);
        if (w == NULL) goto done;
        if (PyArray_DIM(w, 0) != n || PyArray_DIM(w, 1) != 2) {
            PyErr_SetString(PyExc_ValueError, "advance: disturbance must have shape (n, 2)");
            goto done;
        }
        wd = (const double *)PyArray_DATA(w);
    }
    npy_intp dims[2] = {n, NS};
    out = (PyArrayObject *)PyArray_SimpleNew(2, dims, NPY_DOUBLE);
    if (out == NULL) goto done;
    const double *xd = (const double *)PyArray_DATA(x), *dd = (const double *)PyArray_DATA(d);
    double *od = (double *)PyArray_DATA(out);
    npy_bool *nd = NULL;
    for (Py_ssize_t r = 0; r < n; r++) {
        Py_ssize_t kr = period_of(self, k_arr, k_all, r);
        if (kr < 0) goto fail;
        int missing = advance_one(self, xd + r * NS, dd + 2 * r, kr, lim,
                                  wd ? wd + 2 * r : NULL, od + r * NS);
        if (missing) {
            if (need == NULL) {
                need = (PyArrayObject *)PyArray_ZEROS(1, dims, NPY_BOOL, 0);
                if (need == NULL) goto fail;
                nd = (npy_bool *)PyArray_DATA(need);
            }
            nd[r] = 1;
            memset(od + r * NS, 0, NS * sizeof(double));
        }
    }
    Py_XDECREF(x);
    Py_XDECREF(d);
    Py_XDECREF(k);
    Py_XDECREF(w);
    PyObject *res = Py_BuildValue("(NO)", out, need ? (PyObject *)need : Py_None);
    Py_XDECREF(need);
    return res;
fail:
    Py_CLEAR(out);
    Py_CLEAR(need);
done:
    Py_XDECREF(x);
    Py_XDECREF(d);
    Py_XDECREF(k);
    Py_XDECREF(w);
    return NULL;
}

/* Table.advance_lead: one period of the continuous lead's augmented state (lead_period). */
static PyObject *Table_advance_lead(TableObject *self, PyObject *args) {
    PyObject *z_o;
    Py_ssize_t k;
    double lim;
    LeadLoop c;
    if (!PyArg_ParseTuple(args, "Ond(dd)(dd)(dd)(dd)", &z_o, &k, &lim, &c.kg[0], &c.kg[1],
                          &c.zp[0], &c.zp[1], &c.pole[0], &c.pole[1], &c.cmd[0], &c.cmd[1]))
        return NULL;
    if (self->arrays == NULL || self->first == NULL) {
        PyErr_SetString(PyExc_ValueError, "advance_lead needs an initialised Table with pieces");
        return NULL;
    }
    if (period_of(self, NULL, k, 0) < 0) return NULL;
    PyArrayObject *z = (PyArrayObject *)PyArray_FROMANY(z_o, NPY_DOUBLE, 1, 1, NPY_ARRAY_IN_ARRAY);
    if (z == NULL) return NULL;
    if (PyArray_DIM(z, 0) != NA) {
        Py_DECREF(z);
        PyErr_SetString(PyExc_ValueError, "advance_lead: z must have shape (11,)");
        return NULL;
    }
    npy_intp dims[1] = {NA};
    PyArrayObject *out = (PyArrayObject *)PyArray_SimpleNew(1, dims, NPY_DOUBLE);
    if (out != NULL) {
        double *od = (double *)PyArray_DATA(out);
        memcpy(od, PyArray_DATA(z), NA * sizeof(double));
        Pieces q;
        pieces_of_table(&q, self, k);
        lead_period(&q, &c, lim, od);
    }
    Py_DECREF(z);
    return (PyObject *)out;
}

static PyMethodDef Table_methods[] = {
    {"advance_lead", (PyCFunction)Table_advance_lead, METH_VARARGS,
     "advance_lead(z, k, limit, kg, zp, pole, cmd)\n--\n\n"
     "Integrate control period ``k`` of the plant with the continuous lead networks from "
     "``z = (x, xi_roll, xi_pitch)`` ``(11,)``: drive ``kg (cmd - angle + zp xi)``, "
     "``xi' = -pole xi + cmd - angle``, each a (roll, pitch) pair held over the period. "
     "Returns the new ``z``."},
    {"advance", (PyCFunction)(void (*)(void))Table_advance, METH_VARARGS | METH_KEYWORDS,
     "advance(x, drive, k, limit, disturbance=None)\n--\n\n"
     "Integrate control period ``k`` (an int, or one per state) from the states ``x`` "
     "``(n, 9)`` with the drives ``(n, 2)`` held: ``(states, need)``, the new states and "
     "``need``, None or a bool ``(n,)`` marking the states whose period needs pieces that the "
     "table does not hold (a table of composed maps only), left zero."},
    {NULL, NULL, 0, NULL}};

static PyTypeObject TableType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "rocket_env._kernel.Table",
    .tp_doc = PyDoc_STR("A StepTable's arrays for the compiled integrator "
                        "(rocket_env.periods.StepTable.kernel builds it)."),
    .tp_basicsize = sizeof(TableObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Table_init,
    .tp_dealloc = (destructor)Table_dealloc,
    .tp_methods = Table_methods,
};

/* ---------------------------------------------------------------------------------------- */
/* Spec: what a step reads, shared by Flight (one env) and Batch (many)                      */

typedef struct {
    PyObject *refs; /* tuple: the table and the arrays below, kept alive */
    TableObject *table;
    PyObject *keys;  /* the 10 info keys (rocket_env.env.INFO_KEYS) */
    PyObject *check; /* rocket_env.env.check_actions: the checks' one definition */
    const double *cmd, *obs_offset, *obs_matrix, *info_table; /* rows: control samples */
    Py_ssize_t rows, n_obs;
    /* the observation matrix's nonzero entries, column by column: column j's are
     * obs_at[obs_first[j]] .. obs_at[obs_first[j + 1] - 1], state index and value */
    int obs_first[65], obs_state[64 * NS];
    double obs_value[64 * NS];
    double lim, flap_drive, max_gain, obs_bound;
    double b0[2], b1[2], a1[2];
    double lead_gain[2], lead_zero[2], lead_pole[2]; /* the continuous lead's networks */
    double scale[2], w_roll, w_pitch, w_effort, w_band, cap, band, int_scale[2];
    double loss[2]; /* the loss-of-control bounds on |command - angle| (deg), roll and pitch */
    int gain_mode, error_integral, terminate_on_loss;
    int lead_continuous; /* gain mode with the lead integrated with the plant (lead_step) */
} Spec;

static void spec_clear(Spec *s) {
    Py_CLEAR(s->refs);
    Py_CLEAR(s->keys);
    Py_CLEAR(s->check);
    s->table = NULL;
}

/* The float64 C-contiguous array `obj` itself (read or written in place, no copy), `ndim`
 * dims, each dims[i] >= 0 checked (-1: any size). */
static double *own_data(PyObject *obj, int ndim, const npy_intp *dims, int writeable,
                        const char *name) {
    if (PyArray_Check(obj)) {
        PyArrayObject *a = (PyArrayObject *)obj;
        int ok = PyArray_TYPE(a) == NPY_DOUBLE && PyArray_NDIM(a) == ndim &&
                 PyArray_IS_C_CONTIGUOUS(a) && PyArray_ISBEHAVED_RO(a) &&
                 (!writeable || PyArray_ISWRITEABLE(a));
        for (int i = 0; ok && i < ndim; i++) ok = dims[i] < 0 || PyArray_DIM(a, i) == dims[i];
        if (ok) return (double *)PyArray_DATA(a);
    }
    PyErr_Format(PyExc_ValueError, "%s must be a%s C-contiguous, aligned, native float64 array "
                 "of %d dimension(s) of the flight's sizes", name, writeable ? " writeable" : "",
                 ndim);
    return NULL;
}

/* ---------------------------------------------------------------------------------------- */
/* Rockets flown once: the flight profile and the periods integrated directly               */

/* A randomized rocket is flown for one episode: tabulating its periods' maps costs several
 * times what integrating each period once does, so its periods are integrated directly,
 * piece by piece by plant.rk4_step's arithmetic (the stop split included), with A evaluated
 * at each piece's stages from the rocket's constants and flight profile. The evaluation is
 * plant.coefficients and plant.system_matrices operation for operation (np.interp's formula
 * for the velocity), so the A here is theirs to the bit (tests/test_kernel.py). The profile
 * is rocket_env.profile's Appendix A integrator, here for every lane at once. */

/* The constants of a lane (rocket_env.profile.lane_constants names them), in this order. */
enum {
    R_HR, R_QR, R_S, R_D, R_GSIN, R_BURN, R_TOTAL, R_FUEL, R_IXX, R_DIXX, R_IYY, R_DIYY,
    R_JR, R_JP, R_CLD, R_CLP, R_CZA, R_CZD, R_CMA, R_CMD, R_CMQ, R_CMAD, R_RAIL, R_C0, R_C1,
    N_CONSTS
};
/* Entries of A that vary with the flight, in a stage's entry order (E_*), as (row, col). */
enum { E_23, E_30, E_33, E_64, E_66, E_67, E_68, E_78, E_84, E_86, E_87, E_88, N_ENTRIES };
static const int ENTRY_AT[N_ENTRIES][2] = {{2, 3}, {3, 0}, {3, 3}, {6, 4}, {6, 6}, {6, 7},
                                           {6, 8}, {7, 8}, {8, 4}, {8, 6}, {8, 7}, {8, 8}};

typedef struct RocketsObject {
    PyObject_HEAD
    PyObject *arrays;          /* consts, vel, slope, n_grid: kept alive, read in place */
    const double *c;           /* (N_CONSTS, n): constant q of lane l at c[q * n + l] */
    /* the profile's velocity and its slopes: sample r of lane l at [r * rs + l * ls], from
     * (N, n) arrays (rs = n, ls = 1) or, lane_major, (n, N) ones (rs = 1, ls = N) */
    const double *vel, *slope;
    Py_ssize_t rs, ls;
    const npy_int64 *n_grid; /* (n,): samples of each lane's profile */
    Py_ssize_t n, rows;
    const npy_int64 *row0; /* or NULL: lane l's row r of vel holds its sample row0[l] + r */
    double period, dt;
    Py_ssize_t substeps;
} RocketsObject;

static void Rockets_dealloc(RocketsObject *self) {
    Py_XDECREF(self->arrays);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int Rockets_init(RocketsObject *self, PyObject *args, PyObject *kwds) {
    if (self->arrays != NULL) {
        PyErr_SetString(PyExc_TypeError, "a Rockets is initialised once");
        return -1;
    }
    static char *kwlist[] = {"consts", "vel", "slope", "n_grid", "period", "substeps", "dt",
                             "lane_major", NULL};
    PyObject *c_o, *v_o, *s_o, *g_o;
    double period, dt;
    Py_ssize_t substeps;
    int lane_major = 0;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OOOOdnd|p", kwlist, &c_o, &v_o, &s_o, &g_o,
                                     &period, &substeps, &dt, &lane_major))
        return -1;
    npy_intp dc[2] = {N_CONSTS, -1};
    self->c = own_data(c_o, 2, dc, 0, "consts");
    if (self->c == NULL) return -1;
    Py_ssize_t n = PyArray_DIM((PyArrayObject *)c_o, 1);
    npy_intp dv[2] = {-1, n}, dl[2] = {n, -1};
    self->vel = own_data(v_o, 2, lane_major ? dl : dv, 0, "vel");
    self->slope = self->vel ? own_data(s_o, 2, lane_major ? dl : dv, 0, "slope") : NULL;
    if (self->slope == NULL) return -1;
    Py_ssize_t rows = PyArray_DIM((PyArrayObject *)v_o, lane_major ? 1 : 0);
    self->rs = lane_major ? 1 : n;
    self->ls = lane_major ? rows : 1;
    PyArrayObject *g = (PyArrayObject *)g_o;
    if (!PyArray_Check(g_o) || PyArray_TYPE(g) != NPY_INT64 || PyArray_NDIM(g) != 1 ||
        PyArray_DIM(g, 0) != n || !PyArray_IS_C_CONTIGUOUS(g) ||
        PyArray_DIM((PyArrayObject *)s_o, lane_major ? 1 : 0) != rows) {
        PyErr_SetString(PyExc_ValueError, "Rockets: n_grid must be int64 (n,), slope as vel");
        return -1;
    }
    if (substeps < 1 || substeps > MAX_SUBSTEPS || !(period > 0.0) || !(dt > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "Rockets: 1 to 1000 substeps, period and dt > 0");
        return -1;
    }
    self->n_grid = (const npy_int64 *)PyArray_DATA(g);
    for (Py_ssize_t l = 0; l < n; l++)
        if (self->n_grid[l] > rows) {
            PyErr_SetString(PyExc_ValueError, "Rockets: n_grid past the profile's rows");
            return -1;
        }
    self->arrays = PyTuple_Pack(4, c_o, v_o, s_o, g_o);
    if (self->arrays == NULL) return -1;
    self->n = n;
    self->rows = rows;
    self->row0 = NULL;
    self->period = period;
    self->substeps = substeps;
    self->dt = dt;
    return 0;
}

/* The index j of np.interp's interval for t on the grid dt * i: dt * j <= t < dt * (j + 1)
 * (binary_search_with_guess, for an increasing grid), -1 below it. */
static inline Py_ssize_t grid_index(double t, double dt) {
    if (!(t >= 0.0)) return -1;
    Py_ssize_t j = (Py_ssize_t)(t / dt);
    while (j > 0 && (double)j * dt > t) j--;
    while ((double)(j + 1) * dt <= t) j++;
    return j;
}

/* The edges of period k of a lane whose rail exit and burnout are `jumps` (periods._layout):
 * the substep grid, with a jump strictly inside the period (1e-9 s) inserted; their count. */
static Py_ssize_t piece_edges(double period, Py_ssize_t substeps, Py_ssize_t k,
                              const double jumps[2], double *edges) {
    for (Py_ssize_t j = 0; j <= substeps; j++)
        edges[j] = (double)k * period + period * (double)j / (double)substeps;
    Py_ssize_t count = substeps + 1;
    double lo = edges[0] + 1e-9, hi = edges[substeps] - 1e-9;
    for (int q = 0; q < 2; q++) {
        double jump = jumps[q];
        if (!(jump > lo && jump < hi)) continue;
        Py_ssize_t at = 0;
        while (at < count && edges[at] < jump) at++;
        if (at < count && edges[at] == jump) continue; /* np.unique */
        memmove(edges + at + 1, edges + at, (count - at) * sizeof(double));
        edges[at] = jump;
        count++;
    }
    return count;
}

/* A's varying entries at time t for lanes 0..m-1 of `r` from lane l0 (their grid interval j,
 * its time tj = dt * j), lane l's entry e at out[e * RUN + l]: plant.coefficients, then
 * plant.system_matrices, the same operations in the same order. */
LANES void stage_lanes(const RocketsObject *r, Py_ssize_t l0, Py_ssize_t m,
                       const double *restrict ts, const Py_ssize_t *restrict js,
                       const double *restrict tjs, double *restrict out) {
    const Py_ssize_t n = r->n, rs = r->rs, ls = r->ls;
    const double *c = r->c + l0;
    const double *v = r->vel + l0 * ls, *sl = r->slope + l0 * ls;
    const npy_int64 *row0 = r->row0 != NULL ? r->row0 + l0 : NULL;
    const npy_int64 *len = r->n_grid + l0;
    double speed[RUN];
    /* np.maximum(np.interp(t, time_s, velocity_fps), 0.0) at lane l's time ts[l], in grid
     * interval js[l]: inside every lane's profile (as a flight's periods are) and at one
     * interval without branches, lane by lane otherwise */
    Py_ssize_t rel = js[0] - (row0 ? row0[0] : 0); /* the lanes' row in vel */
    int inside = 1;
    for (Py_ssize_t l = 0; l < m && inside; l++)
        inside &= (js[l] >= 0) & (js[l] - (row0 ? row0[l] : 0) == rel) & (js[l] < len[l] - 1) &
                  (ts[l] != tjs[l]);
    if (inside) { /* lanes side by side (ls = 1: a gathered run) or a row apart (lane-major) */
        const double *vj = v + rel * rs, *sj = sl + rel * rs;
        for (Py_ssize_t l = 0; l < m; l++) speed[l] = sj[l * ls] * (ts[l] - tjs[l]) + vj[l * ls];
    } else {
        for (Py_ssize_t l = 0; l < m; l++) {
            Py_ssize_t off = row0 ? row0[l] : 0, last = (Py_ssize_t)len[l] - 1 - off;
            double t = ts[l], tj = tjs[l];
            Py_ssize_t j = js[l] - off;
            /* a gathered lane holds the rows its period reads (never past its end) */
            last = last < r->rows - 1 ? last : r->rows - 1;
            if (js[l] < 0)
                speed[l] = v[l * ls];
            else if (j >= last)
                speed[l] = v[last * rs + l * ls];
            else if (tj == t)
                speed[l] = v[j * rs + l * ls];
            else
                speed[l] = sl[j * rs + l * ls] * (t - tj) + v[j * rs + l * ls];
        }
    }
    for (Py_ssize_t l = 0; l < m; l++) {
        double t = ts[l];
        double u = speed[l] > 0.0 ? speed[l] : 0.0;
        double hr = c[R_HR * n + l], qr = c[R_QR * n + l], s = c[R_S * n + l], d = c[R_D * n + l];
        double qsd = hr * u * u * s * d;
        double half_rho_u_s = hr * u * s;
        double quarter = qr * u * s * d * d;
        double frac = t / c[R_BURN * n + l];
        frac = frac < 0.0 ? 0.0 : (frac > 1.0 ? 1.0 : frac);
        double mass = c[R_TOTAL * n + l] - c[R_FUEL * n + l] * frac;
        double ixx = c[R_IXX * n + l] + c[R_DIXX * n + l] * frac;
        double iyy = c[R_IYY * n + l] + c[R_DIYY * n + l] * frac;
        double burning = t < c[R_BURN * n + l] ? 1.0 : 0.0;
        double j_roll = c[R_JR * n + l] * burning, j_pitch = c[R_JP * n + l] * burning;
        double l_delta = qsd * c[R_CLD * n + l] / ixx;
        double l_p = (quarter * c[R_CLP * n + l] - j_roll) / ixx;
        double z_alpha = half_rho_u_s * c[R_CZA * n + l] / mass;
        double z_delta = half_rho_u_s * c[R_CZD * n + l] / mass;
        double g_theta = c[R_GSIN * n + l] / (u > 1.0 ? u : 1.0); /* MIN_AIRSPEED_FPS */
        double m_alpha = qsd * c[R_CMA * n + l] / iyy;
        double m_delta = qsd * c[R_CMD * n + l] / iyy;
        double m_q = (quarter * c[R_CMQ * n + l] - j_pitch) / iyy;
        double m_ad = quarter * c[R_CMAD * n + l] / iyy;
        double f = t >= c[R_RAIL * n + l] ? 1.0 : 0.0;
        out[E_23 * RUN + l] = f;
        out[E_30 * RUN + l] = f * l_delta;
        out[E_33 * RUN + l] = f * l_p;
        out[E_64 * RUN + l] = f * z_delta;
        out[E_66 * RUN + l] = f * z_alpha;
        out[E_67 * RUN + l] = -f * g_theta;
        out[E_68 * RUN + l] = f;
        out[E_78 * RUN + l] = f;
        out[E_84 * RUN + l] = f * (m_delta + m_ad * z_delta);
        out[E_86 * RUN + l] = f * (m_alpha + m_ad * z_alpha);
        out[E_87 * RUN + l] = -f * m_ad * g_theta;
        out[E_88 * RUN + l] = f * (m_q + m_ad);
    }
}

/* A of lane l's stage (entries e at s[e * RUN + l]) as a dense 9 x 9 matrix; `speed` (or
 * NULL: 1, 1) each servo's speed (plant.system_matrices' servo_speed: c0 s^2, c1 s). */
static void stage_matrix(const double *s, Py_ssize_t l, double c0, double c1,
                         const double *speed, double *a) {
    memset(a, 0, NN * sizeof(double));
    for (int c = 0; c < 2; c++) { /* the servo rows: delta'' = e - c1 delta' - c0 delta */
        int i = FLAPS[c];
        double v = speed != NULL ? speed[c] : 1.0;
        a[i * NS + i + 1] = 1.0;
        a[(i + 1) * NS + i] = -c0 * v * v; /* system_matrices' arithmetic: exact for v = 1 */
        a[(i + 1) * NS + i + 1] = -c1 * v;
    }
    for (int e = 0; e < N_ENTRIES; e++) a[ENTRY_AT[e][0] * NS + ENTRY_AT[e][1]] = s[e * RUN + l];
}

/* x' = A x + B e (+ B_w w) of lanes 0..m-1 (plant.derivative; A's nonzero entries only: the
 * servo rows' sv = (A[1, 0], A[1, 1], A[5, 4], A[5, 5]) and the stage's entries s), y at
 * stride ys, drives at ds, the wind w (alpha_w at w[l], delta_b at w[RUN + l]; NULL: none)
 * entering through DCOL's entries, k at stride RUN; a held flap's deflection and rate frozen. */
LANES void derivative_lanes(const double *restrict s, const double *restrict sv,
                            const double *restrict y, Py_ssize_t ys,
                            const double *restrict e, Py_ssize_t ds,
                            const double *restrict w,
                            const double (*restrict held)[RUN], double *restrict k,
                            Py_ssize_t m) {
    for (Py_ssize_t l = 0; l < m; l++) {
        double y0 = y[l], y1 = y[ys + l], y3 = y[3 * ys + l], y4 = y[4 * ys + l];
        double y5 = y[5 * ys + l], y6 = y[6 * ys + l], y7 = y[7 * ys + l], y8 = y[8 * ys + l];
        double k0 = y1, k1 = (sv[0] * y0 + sv[1] * y1) + e[l];
        double k4 = y5, k5 = (sv[2] * y4 + sv[3] * y5) + e[ds + l];
        k[l] = held[0][l] != 0.0 ? 0.0 : k0;
        k[RUN + l] = held[0][l] != 0.0 ? 0.0 : k1;
        k[2 * RUN + l] = s[E_23 * RUN + l] * y3;
        k[3 * RUN + l] = s[E_30 * RUN + l] * y0 + s[E_33 * RUN + l] * y3;
        k[4 * RUN + l] = held[1][l] != 0.0 ? 0.0 : k4;
        k[5 * RUN + l] = held[1][l] != 0.0 ? 0.0 : k5;
        k[6 * RUN + l] = s[E_64 * RUN + l] * y4 + s[E_66 * RUN + l] * y6 +
                         s[E_67 * RUN + l] * y7 + s[E_68 * RUN + l] * y8;
        k[7 * RUN + l] = s[E_78 * RUN + l] * y8;
        k[8 * RUN + l] = s[E_84 * RUN + l] * y4 + s[E_86 * RUN + l] * y6 +
                         s[E_87 * RUN + l] * y7 + s[E_88 * RUN + l] * y8;
    }
    if (w == NULL) return;
    for (Py_ssize_t l = 0; l < m; l++) { /* DCOL: A[6, 6] w0, A[8, 6] w0, A[3, 0] w1 */
        k[6 * RUN + l] += s[E_66 * RUN + l] * w[l];
        k[8 * RUN + l] += s[E_86 * RUN + l] * w[l];
        k[3 * RUN + l] += s[E_30 * RUN + l] * w[RUN + l];
    }
}

/* Period k of lanes 0..m-1 of `r` from lane l0, integrated directly over the pieces between
 * `edges` (count of them; every lane's), x at stride xs, drives at ds, the wind held over the
 * period w (lane l's at w[l] and w[RUN + l]; NULL: none), the servos' `speed` (a slow servo's,
 * plant.system_matrices' servo_speed; NULL: 1, 1), the result at stride RUN in out: each
 * piece by plant.rk4_step's arithmetic, lane by lane (held flaps decided at the piece's start;
 * a lane whose piece runs past a stop split at it, alone). */
LANES void direct_lanes(const RocketsObject *r, Py_ssize_t l0, Py_ssize_t m,
                        const double *edges, Py_ssize_t count, const double *x, Py_ssize_t xs,
                        const double *drive, Py_ssize_t ds, const double *w,
                        const double *speed, double lim, double *restrict out) {
    double st[3][N_ENTRIES * RUN], k1[NS * RUN], k2[NS * RUN], k3[NS * RUN], k4[NS * RUN];
    double y[NS * RUN], held[2][RUN]; /* held: 1 for a flap held on its stop, else 0 */
    const double c0 = r->c[R_C0 * r->n + l0], c1 = r->c[R_C1 * r->n + l0];
    double sv[4]; /* the servo rows of A, as stage_matrix makes them */
    for (int c = 0; c < 2; c++) {
        double v = speed != NULL ? speed[c] : 1.0;
        sv[2 * c] = -c0 * v * v;
        sv[2 * c + 1] = -c1 * v;
    }
    const double eps = 1e-9 * r->period;
    for (int s = 0; s < NS; s++)
        for (Py_ssize_t l = 0; l < m; l++) out[s * RUN + l] = x[s * xs + l];
    double ts[3][RUN], tjs[3][RUN], hs[RUN];
    Py_ssize_t js[3][RUN];
    for (Py_ssize_t p = 0; p + 1 < count; p++) {
        for (Py_ssize_t l = 0; l < m; l++) { /* lane l's piece p: edges[p * RUN + l] on */
            double t0 = edges[p * RUN + l], t1 = edges[(p + 1) * RUN + l];
            hs[l] = t1 - t0;
            ts[0][l] = t0 + eps;
            ts[1][l] = 0.5 * (t0 + t1);
            ts[2][l] = t1 - eps;
        }
        for (int q = 0; q < 3; q++) {
            for (Py_ssize_t l = 0; l < m; l++) {
                js[q][l] = grid_index(ts[q][l], r->dt);
                tjs[q][l] = (double)js[q][l] * r->dt; /* the grid's time there */
            }
            stage_lanes(r, l0, m, ts[q], js[q], tjs[q], st[q]);
        }
        for (int c = 0; c < 2; c++) {
            const double *d = out + FLAPS[c] * RUN, *rt = d + RUN, *e = drive + c * ds;
            for (Py_ssize_t l = 0; l < m; l++)
                held[c][l] = pushed_out(sv[2 * c], sv[2 * c + 1], d[l], rt[l], e[l], lim) ? 1.0 : 0.0;
        }
        double hh[RUN], h6[RUN];
        for (Py_ssize_t l = 0; l < m; l++) hh[l] = 0.5 * hs[l], h6[l] = hs[l] / 6.0;
        derivative_lanes(st[0], sv, out, RUN, drive, ds, w, (const double(*)[RUN])held, k1, m);
        for (Py_ssize_t i = 0; i < NS * RUN; i += RUN)
            for (Py_ssize_t l = 0; l < m; l++) y[i + l] = out[i + l] + hh[l] * k1[i + l];
        derivative_lanes(st[1], sv, y, RUN, drive, ds, w, (const double(*)[RUN])held, k2, m);
        for (Py_ssize_t i = 0; i < NS * RUN; i += RUN)
            for (Py_ssize_t l = 0; l < m; l++) y[i + l] = out[i + l] + hh[l] * k2[i + l];
        derivative_lanes(st[1], sv, y, RUN, drive, ds, w, (const double(*)[RUN])held, k3, m);
        for (Py_ssize_t i = 0; i < NS * RUN; i += RUN)
            for (Py_ssize_t l = 0; l < m; l++) y[i + l] = out[i + l] + hs[l] * k3[i + l];
        derivative_lanes(st[2], sv, y, RUN, drive, ds, w, (const double(*)[RUN])held, k4, m);
        for (Py_ssize_t i = 0; i < NS * RUN; i += RUN)
            for (Py_ssize_t l = 0; l < m; l++)
                y[i + l] = out[i + l] +
                           h6[l] * (k1[i + l] + 2.0 * k2[i + l] + 2.0 * k3[i + l] + k4[i + l]);
        for (Py_ssize_t l = 0; l < m; l++) {
            if ((fabs(y[l]) <= lim) & (fabs(y[4 * RUN + l]) <= lim)) {
                for (int s = 0; s < NS; s++) out[s * RUN + l] = y[s * RUN + l];
                continue;
            }
            double stages[3 * NN], xl[NS], xn[NS], ol[NS], dl[2] = {drive[l], drive[ds + l]};
            double wl[2] = {w != NULL ? w[l] : 0.0, w != NULL ? w[RUN + l] : 0.0};
            for (int q = 0; q < 3; q++) stage_matrix(st[q], l, c0, c1, speed, stages + q * NN);
            for (int s = 0; s < NS; s++) {
                xl[s] = out[s * RUN + l];
                xn[s] = y[s * RUN + l];
            }
            split_at_stop(xl, xn, dl, stages, 0.0, 1.0, hs[l], lim, 0, w != NULL ? wl : NULL, ol,
                          1);
            for (int s = 0; s < NS; s++) out[s * RUN + l] = ol[s];
        }
    }
}

/* Lane l's rail exit and burnout, the jumps its periods are split at. */
static inline void lane_jumps(const RocketsObject *r, Py_ssize_t l, double jumps[2]) {
    jumps[0] = r->c[R_RAIL * r->n + l];
    jumps[1] = r->c[R_BURN * r->n + l];
}

/* Period ks[l] of lane l0 + l, for the m lanes from l0: the lanes whose period holds no jump
 * together (each on its own period's substep grid), the others alone (their own edges); x at
 * stride xs, drives at ds, the wind w at stride RUN (or NULL: none), the servos' speed (or
 * NULL), out at stride RUN. */
VECTOR_CLONES
static void direct_period(const RocketsObject *r, Py_ssize_t l0, Py_ssize_t m,
                          const npy_int64 *ks, const double *x, Py_ssize_t xs,
                          const double *drive, Py_ssize_t ds, const double *w,
                          const double *speed, double lim, double *out) {
    double edges[MAX_PIECE_EDGES], jumps[2], grid[MAX_PIECE_EDGES * RUN];
    const Py_ssize_t plain = r->substeps + 1;
    for (Py_ssize_t i = 0; i < m;) {
        Py_ssize_t j = i;
        for (; j < m; j++) {
            lane_jumps(r, l0 + j, jumps);
            Py_ssize_t count = piece_edges(r->period, r->substeps, ks[j], jumps, edges);
            if (count != plain) break;
            for (Py_ssize_t p = 0; p < plain; p++) grid[p * RUN + j - i] = edges[p];
        }
        if (j > i) /* lanes i..j-1: each on its plain substep grid */
            direct_lanes(r, l0 + i, j - i, grid, plain, x + i, xs, drive + i, ds,
                         w != NULL ? w + i : NULL, speed, lim, out + i);
        if (j < m) { /* lane j alone, split at its jump */
            lane_jumps(r, l0 + j, jumps);
            Py_ssize_t count = piece_edges(r->period, r->substeps, ks[j], jumps, edges);
            for (Py_ssize_t p = 0; p < count; p++) grid[p * RUN] = edges[p];
            direct_lanes(r, l0 + j, 1, grid, count, x + j, xs, drive + j, ds,
                         w != NULL ? w + j : NULL, speed, lim, out + j);
            j++;
        }
        i = j;
    }
}

/* Period k's piece edges of lane l of `r` (periods._layout's): their count, at most
 * MAX_PIECE_EDGES. */
static Py_ssize_t lane_edges(const RocketsObject *r, Py_ssize_t l, Py_ssize_t k, double *edges) {
    double jumps[2];
    lane_jumps(r, l, jumps);
    return piece_edges(r->period, r->substeps, k, jumps, edges);
}

/* The piece from edges t0 to t1 of lane l (periods._layout's, to the bit): A at its start,
 * middle and end (3 x 9 x 9) in a, with the servos' `speed` (stage_matrix); returns its
 * length. */
static double lane_piece(const RocketsObject *r, Py_ssize_t l, double t0, double t1,
                         const double *speed, double *a) {
    double st[N_ENTRIES * RUN];
    const double eps = 1e-9 * r->period;
    const double c0 = r->c[R_C0 * r->n + l], c1 = r->c[R_C1 * r->n + l];
    double ts[3] = {t0 + eps, 0.5 * (t0 + t1), t1 - eps};
    for (int q = 0; q < 3; q++) {
        Py_ssize_t j = grid_index(ts[q], r->dt);
        double tj = (double)j * r->dt;
        stage_lanes(r, l, 1, ts + q, &j, &tj, st);
        stage_matrix(st, 0, c0, c1, speed, a + q * NN);
    }
    return t1 - t0;
}

static void pieces_of_lane(Pieces *q, const RocketsObject *r, Py_ssize_t l, Py_ssize_t k,
                           const double *speed) {
    q->t = NULL, q->r = r, q->l = l, q->k = k, q->speed = speed, q->blocked = 1;
    q->h = q->a = q->phi = q->gamma = NULL;
    q->count = lane_edges(r, l, k, q->edges) - 1;
}

static double piece_at(const Pieces *q, Py_ssize_t j, double *buf, const double **stages) {
    if (q->a != NULL) {
        *stages = q->a + j * 3 * NN;
        return q->h[j];
    }
    if (q->t != NULL) {
        npy_int64 at = q->t->first[q->p] + j;
        *stages = q->t->a + at * 3 * NN;
        return q->t->h[at];
    }
    *stages = buf;
    return lane_piece(q->r, q->l, q->edges[j], q->edges[j + 1], q->speed, buf);
}

/* The piece maps of a piece whose A at its stages is `stages` (periods.step_table's
 * piece_phi and piece_gamma, by periods._block_maps' blocks: roll's states 0-3 driven by
 * e_r, pitch's 4-8 by e_p), the one rk4_map arithmetic. */
static void piece_maps(const double *stages, double h, double *phi, double *gamma) {
    static const int first[2] = {0, 4}, size[2] = {4, 5};
    double z[3 * MAX_AUG * MAX_AUG], map[MAX_AUG * MAX_AUG];
    memset(phi, 0, NN * sizeof(double));
    memset(gamma, 0, 2 * NS * sizeof(double));
    for (int c = 0; c < 2; c++) {
        int f = first[c], m = size[c], M = m + 1;
        memset(z, 0, 3 * M * M * sizeof(double));
        for (int q = 0; q < 3; q++) {
            const double *a = stages + q * NN;
            double *zq = z + q * M * M;
            for (int i = 0; i < m; i++)
                for (int j = 0; j < m; j++) zq[i * M + j] = a[(f + i) * NS + f + j];
            zq[1 * M + m] = 1.0; /* B: the drive enters the servo's rate (row 1 of the block) */
        }
        rk4_map(z, M, h, map);
        for (int i = 0; i < m; i++) {
            for (int j = 0; j < m; j++) phi[(f + i) * NS + f + j] = map[i * M + j];
            gamma[2 * (f + i) + c] = map[i * M + m];
        }
    }
}

/* Piece j of q: its length, A at its stages (*stages) and its RK4 maps (*phi, *gamma): a
 * table's, or made from the lane's rocket (piece_at, piece_maps) in `buf` (room for
 * 4 NN + 2 NS). */
static double piece_with_maps(const Pieces *q, Py_ssize_t j, double *buf, const double **stages,
                              const double **phi, const double **gamma) {
    double h = piece_at(q, j, buf, stages);
    if (q->phi != NULL) {
        *phi = q->phi + j * NN;
        *gamma = q->gamma + j * 2 * NS;
    } else if (q->t != NULL) {
        npy_int64 at = q->t->first[q->p] + j;
        *phi = q->t->piece_phi + at * NN;
        *gamma = q->t->piece_gamma + at * 2 * NS;
    } else {
        double *ph = buf + 3 * NN, *g = ph + NN;
        piece_maps(*stages, h, ph, g);
        *phi = ph, *gamma = g;
    }
    return h;
}

/* A period's pieces q (a table's with blocked maps, or a lane's rocket's), piece by piece in
 * lanes 0..m-1 (x at stride xs, the drives at ds; out at stride RUN, `spare` room for
 * NS * RUN more): each piece by piece_lanes, and a lane's piece that needs rk4_step or the
 * split by map_piece's own way; each piece's maps made once for all the lanes. */
VECTOR_CLONES
static void pieces_lanes(const Pieces *q, const double *x, Py_ssize_t xs, const double *drive,
                         Py_ssize_t ds, Py_ssize_t m, double lim, double *out, double *spare) {
    unsigned char code[RUN];
    double *bufs[2] = {out, spare}, buf[4 * NN + 2 * NS];
    const double *cur = x;
    Py_ssize_t cs = xs;
    int b = 0;
    for (Py_ssize_t j = 0; j < q->count; j++, b ^= 1) {
        const double *stages, *phi, *gamma;
        double h = piece_with_maps(q, j, buf, &stages, &phi, &gamma);
        double *nxt = bufs[b];
        piece_lanes(stages, phi, gamma, 1, cur, cs, drive, ds, m, lim, nxt, RUN, code);
        for (Py_ssize_t l = 0; l < m; l++) {
            if (code[l] == 0) continue;
            double xl[NS], xn[NS], ol[NS], dl[2] = {drive[l], drive[ds + l]};
            for (int s = 0; s < NS; s++) {
                xl[s] = cur[s * cs + l];
                xn[s] = nxt[s * RUN + l];
            }
            if (code[l] == 1) /* held, but not still: integrate it */
                rk4_step(xl, dl, stages, h, lim, NULL, ol, q->blocked);
            else
                split_at_stop(xl, xn, dl, stages, 0.0, 1.0, h, lim, 0, NULL, ol, q->blocked);
            for (int s = 0; s < NS; s++) nxt[s * RUN + l] = ol[s];
        }
        cur = nxt, cs = RUN;
    }
    if (cur != out)
        for (int s = 0; s < NS; s++)
            for (Py_ssize_t l = 0; l < m; l++) out[s * RUN + l] = cur[s * cs + l];
}

/* A period of a lane's pieces q (pieces_of_lane, or kept: batch_pieces) from x, piece by
 * piece as a table of its pieces integrates it (advance_one's pieces: map_piece, or rk4_step
 * with the wind w), its pieces made as step_table makes them (piece_at of the lane,
 * piece_maps): what a period the vector env holds only the composed map of needs. */
static void stack_period(const Pieces *q, const double *x, const double *drive, double lim,
                         const double *w, double *out) {
    double buf[4 * NN + 2 * NS], cur[NS], nxt[NS];
    const double *stages, *phi, *gamma;
    memcpy(cur, x, sizeof cur);
    for (Py_ssize_t j = 0; j < q->count; j++) {
        if (w == NULL) {
            double h = piece_with_maps(q, j, buf, &stages, &phi, &gamma);
            map_piece(stages, phi, gamma, 1, 1, h, cur, drive, lim, nxt);
        } else {
            double h = piece_at(q, j, buf, &stages);
            rk4_step(cur, drive, stages, h, lim, w, nxt, 1);
        }
        memcpy(cur, nxt, sizeof cur);
    }
    memcpy(out, cur, sizeof cur);
}

/* ---------------------------------------------------------------------------------------- */
/* The servo rate limit (Disturbances.servo_rate_limit_dps)                                 */

/* Each servo is integrated exactly over the control period, its deflection stopped at the
 * flap limit and its rate at the rate limit (servo_path); the airframe by the period's RK4
 * pieces, each split again where a servo changes mode (its deflection has a kink there), with
 * the flap deflections at the stages taken from the exact servo solution (rate_limited).
 * tests/rate_limit.py is its oracle, the same arithmetic in plain Python floats. */
enum { SERVO_FREE, SERVO_RATE_HELD, SERVO_STOPPED };
#define EVENT_GRID 64 /* points per control period on which a free servo's events are sought */
#define MAX_SEGMENTS (EVENT_GRID + 1)

typedef struct {
    double t, d, r; /* the segment's start (s, from the period's) and its servo state there */
    int mode;
} Segment;

/* The linear servo d'' = e - c1 d' - c0 d is exactly exp(M tau) of its matrix M about the
 * equilibrium e / c0: f0 I + f1 M, f0 and f1 from the eigenvalues (real, complex or, when
 * they meet, repeated). */
static void servo_coefficients(double c0, double c1, double tau, double *f0, double *f1) {
    double disc = c1 * c1 - 4.0 * c0, root = sqrt(fabs(disc));
    double size = disc < 0.0 ? sqrt(c0) : fabs(0.5 * (-c1 + root)); /* |l1| */
    if (root > 1e-6 * (size > 1.0 ? size : 1.0)) {
        if (disc > 0.0) {
            double l1 = 0.5 * (-c1 + root), l2 = 0.5 * (-c1 - root);
            double e1 = exp(l1 * tau), e2 = exp(l2 * tau);
            *f0 = (l1 * e2 - l2 * e1) / (l1 - l2);
            *f1 = (e1 - e2) / (l1 - l2);
        } else { /* l = sigma +- i omega */
            double sigma = -0.5 * c1, omega = 0.5 * root, es = exp(sigma * tau);
            double sn = sin(omega * tau) / omega;
            *f1 = es * sn;
            *f0 = es * (cos(omega * tau) - sigma * sn);
        }
    } else {
        double lam = -0.5 * c1, el = exp(lam * tau);
        *f1 = tau * el;
        *f0 = el - lam * *f1;
    }
}

/* The free servo from (d0, r0) by the coefficients f0, f1 of exp(M tau) = f0 I + f1 M. */
static inline void servo_from(double d0, double r0, double e, double c0, double c1, double f0,
                              double f1, double *d, double *r) {
    double y0 = d0 - e / c0;
    *d = f0 * y0 + f1 * r0 + e / c0;
    *r = f0 * r0 + f1 * (-c0 * y0 - c1 * r0);
}

/* The free servo a time tau after (d0, r0), exactly. */
static void free_servo(double d0, double r0, double e, double c0, double c1, double tau,
                       double *d, double *r) {
    double f0, f1;
    servo_coefficients(c0, c1, tau, &f0, &f1);
    servo_from(d0, r0, e, c0, c1, f0, f1, d, r);
}

/* The coefficients at the event grid of a whole period (servo_path's first free segment: the
 * grid's points g * duration / 64), kept for the last few servos and periods seen: the same
 * numbers servo_coefficients gives, computed once (the GIL serialises the step). */
typedef struct {
    double c0, c1, duration, f0[EVENT_GRID + 1], f1[EVENT_GRID + 1];
    int valid;
} GridCoefficients;

static const GridCoefficients *grid_coefficients(double c0, double c1, double duration) {
    static GridCoefficients kept[4];
    static int next = 0;
    for (int q = 0; q < 4; q++)
        if (kept[q].valid && kept[q].c0 == c0 && kept[q].c1 == c1 &&
            kept[q].duration == duration)
            return &kept[q];
    GridCoefficients *g = &kept[next];
    next = (next + 1) % 4;
    double step = duration / (double)EVENT_GRID;
    for (int q = 1; q <= EVENT_GRID; q++) {
        double at = q == EVENT_GRID ? duration : (double)q * step;
        servo_coefficients(c0, c1, at, &g->f0[q], &g->f1[q]);
    }
    g->c0 = c0, g->c1 = c1, g->duration = duration, g->valid = 1;
    return g;
}

/* The mode a servo at (d, r) moves on in, and its state snapped onto its limits. */
static int servo_mode(double *d, double *r, double e, double c0, double c1, double limit,
                      double rate) {
    if (fabs(*d) >= limit * (1.0 - 1e-12)) {
        double side = side_of(*d);
        *d = side * limit;
        *r = side * *r > 0.0 ? 0.0 : *r;
        if (*r == 0.0 && side * (e - c0 * *d) >= 0.0) return SERVO_STOPPED;
    }
    if (fabs(*r) >= rate * (1.0 - 1e-12)) {
        double side = side_of(*r);
        *r = side * rate;
        if (side * (e - c1 * *r - c0 * *d) > 0.0) return SERVO_RATE_HELD; /* at 0, it turns */
    }
    return SERVO_FREE;
}

/* How far past its limits a free servo is a time tau after (d, r): the larger excess. */
static double servo_gap(double d, double r, double e, double c0, double c1, double limit,
                        double rate, double tau) {
    double dd, rr;
    free_servo(d, r, e, c0, c1, tau, &dd, &rr);
    double gd = fabs(dd) - limit, gr = fabs(rr) - rate;
    return gd > gr ? gd : gr;
}

/* One servo over `duration` (s) from deflection d (rad) and rate r (rad/s) under the held
 * drive e, its deflection stopped at +-limit and its rate at +-rate: its segments into path
 * (at most MAX_SEGMENTS), their count. A servo whose rate reaches the limit while still
 * accelerating outward keeps that rate (d'' = 0) until its acceleration e - c1 r - c0 d turns
 * inward, at the deflection (e - c1 r) / c0, found in closed form, as is the stop on that
 * ramp. Free segments are the exact solution; their events (the deflection at the stop, the
 * rate at the limit) are sought on a grid of duration / 64 and found by bisection to 1e-14 s,
 * so an excursion that comes and goes within one grid interval (1.6 ms at 0.1 s) is missed. */
static int servo_path(double d, double r, double e, double c0, double c1, double limit,
                      double rate, double duration, Segment *path) {
    r = r < -rate ? -rate : (r > rate ? rate : r);
    int mode = servo_mode(&d, &r, e, c0, c1, limit, rate), count = 1;
    double t = 0.0;
    path[0] = (Segment){t, d, r, mode};
    for (int it = 0; it < EVENT_GRID; it++) {
        double t_next = duration;
        int released = 0;
        if (mode == SERVO_RATE_HELD) {
            double release = ((e - c1 * r) / c0 - d) / r;
            double stop = (copysign(limit, r) - d) / r;
            double first = release < stop ? release : stop;
            double next = t + (first > 0.0 ? first : 0.0);
            t_next = next < duration ? next : duration;
            if (t_next < duration) {
                d = d + r * (t_next - t);
                released = release < stop;
                if (!released) d = copysign(limit, r);
            }
        } else if (mode == SERVO_FREE) {
            double span = duration - t;
            Py_ssize_t n = (Py_ssize_t)ceil(EVENT_GRID * span / duration) + 1;
            n = n > 2 ? n : 2;
            double step = span / (double)(n - 1), lo = 0.0, hi = -1.0;
            const GridCoefficients *kept =
                n == EVENT_GRID + 1 && span == duration ? grid_coefficients(c0, c1, duration) : NULL;
            for (Py_ssize_t g = 1; g < n; g++) {
                double at = g == n - 1 ? span : (double)g * step, gap;
                if (kept != NULL) { /* servo_gap by the kept coefficients */
                    double dd, rr;
                    servo_from(d, r, e, c0, c1, kept->f0[g], kept->f1[g], &dd, &rr);
                    double gd = fabs(dd) - limit, gr = fabs(rr) - rate;
                    gap = gd > gr ? gd : gr;
                } else {
                    gap = servo_gap(d, r, e, c0, c1, limit, rate, at);
                }
                if (gap > 0.0) {
                    lo = (double)(g - 1) * step, hi = at;
                    /* bisected, unless already past a limit at lo (round-off), the point past
                     * it then taken; from the segment's start always: it may start on a limit,
                     * where the gap is rounding noise about zero */
                    if (g == 1 || servo_gap(d, r, e, c0, c1, limit, rate, lo) < 0.0) {
                        for (int b = 0; b < 200 && hi - lo > 1e-14; b++) {
                            double mid = 0.5 * (lo + hi);
                            if (servo_gap(d, r, e, c0, c1, limit, rate, mid) > 0.0)
                                hi = mid;
                            else
                                lo = mid;
                        }
                    } else {
                        hi = lo;
                    }
                    break;
                }
            }
            if (hi >= 0.0) {
                double dd, rr;
                free_servo(d, r, e, c0, c1, hi, &dd, &rr);
                d = dd, r = rr;
                if (fabs(d) - limit >= fabs(r) - rate)
                    d = copysign(limit, d);
                else
                    r = copysign(rate, r);
                t_next = t + hi;
            }
        }
        if (t_next >= duration) return count;
        t = t_next;
        if (released)
            mode = SERVO_FREE;
        else
            mode = servo_mode(&d, &r, e, c0, c1, limit, rate);
        path[count++] = (Segment){t, d, r, mode};
    }
    return count;
}

/* The servo of `path` (count segments) at time t (s, from its start): its deflection and
 * rate. */
static void servo_at(const Segment *path, int count, double t, double e, double c0, double c1,
                     double *d, double *r) {
    int n = 0;
    while (n + 1 < count && path[n + 1].t <= t) n++;
    const Segment *s = path + n;
    double tau = t - s->t;
    if (s->mode == SERVO_FREE) {
        free_servo(s->d, s->r, e, c0, c1, tau, d, r);
    } else { /* a held rate (zero when stopped) */
        *d = s->d + s->r * tau;
        *r = s->r;
    }
}

/* The period of `pieces` from x under drive with each servo's rate limited to +-rate (rad/s),
 * the wind w or NULL: 1 when neither servo meets a limit (the plain period, which the caller
 * takes), else 0 with the state in out. */
static int rate_limited(const Pieces *pieces, const double *x, const double *drive, double lim,
                        double rate, const double *w, double *out) {
    static const int rows[4] = {0, 1, 4, 5}; /* each flap's deflection and rate */
    double buf[3 * NN], edges[MAX_PIECE_EDGES], coef[2][3]; /* e, c0, c1 */
    const double *stages;
    Py_ssize_t count = pieces->count;
    Segment paths[2][MAX_SEGMENTS];
    int n_seg[2];
    edges[0] = 0.0;
    for (Py_ssize_t j = 0; j < count; j++) {
        double h = piece_at(pieces, j, buf, &stages);
        edges[j + 1] = edges[j] + h;
        if (j == 0)
            for (int c = 0; c < 2; c++) {
                int i = FLAPS[c];
                coef[c][0] = drive[c];
                coef[c][1] = -stages[(i + 1) * NS + i];
                coef[c][2] = -stages[(i + 1) * NS + i + 1];
            }
    }
    for (int c = 0; c < 2; c++) {
        int i = FLAPS[c];
        n_seg[c] = servo_path(x[i], x[i + 1], coef[c][0], coef[c][1], coef[c][2], lim, rate,
                              edges[count], paths[c]);
    }
    if (n_seg[0] == 1 && n_seg[1] == 1 && paths[0][0].mode == SERVO_FREE &&
        paths[1][0].mode == SERVO_FREE)
        return 1;
    double events[2 * MAX_SEGMENTS]; /* the segments' starts after the first, sorted, once */
    int n_ev = 0;
    for (int c = 0; c < 2; c++)
        for (int q = 1; q < n_seg[c]; q++) {
            double v = paths[c][q].t;
            int at = 0;
            while (at < n_ev && events[at] < v) at++;
            if (at < n_ev && events[at] == v) continue;
            memmove(events + at + 1, events + at, (n_ev - at) * sizeof(double));
            events[at] = v;
            n_ev++;
        }
    double y[NS], ys[NS], k[4][NS], servo[3][4], mats[3][NN];
    const int held[2] = {0, 0};
    memcpy(y, x, sizeof y);
    for (Py_ssize_t j = 0; j < count; j++) {
        piece_at(pieces, j, buf, &stages);
        double p0 = edges[j], p1 = edges[j + 1];
        double cuts[2 * MAX_SEGMENTS + 2];
        int n_cut = 0;
        cuts[n_cut++] = p0;
        for (int q = 0; q < n_ev; q++)
            if (p0 < events[q] && events[q] < p1) cuts[n_cut++] = events[q];
        cuts[n_cut++] = p1;
        for (int u = 0; u + 1 < n_cut; u++) {
            double u0 = cuts[u], u1 = cuts[u + 1], hh = u1 - u0;
            double times[3] = {u0, 0.5 * (u0 + u1), u1};
            for (int q = 0; q < 3; q++) {
                for (int c = 0; c < 2; c++)
                    servo_at(paths[c], n_seg[c], times[q], coef[c][0], coef[c][1], coef[c][2],
                             &servo[q][2 * c], &servo[q][2 * c + 1]);
                a_at(stages, (times[q] - p0) / (p1 - p0), mats[q], pieces->blocked);
            }
            static const int stage_of[4] = {0, 1, 1, 2};
            static const double frac[4] = {0.0, 0.5, 0.5, 1.0};
            for (int q = 0; q < 4; q++) {
                for (int i = 0; i < NS; i++)
                    ys[i] = q == 0 ? y[i] : y[i] + (frac[q] * hh) * k[q - 1][i];
                for (int v = 0; v < 4; v++) ys[rows[v]] = servo[stage_of[q]][v];
                derivative(ys, drive, mats[stage_of[q]], held, w, k[q], pieces->blocked);
            }
            double h6 = hh / 6.0;
            for (int i = 0; i < NS; i++)
                y[i] = y[i] + h6 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
            for (int v = 0; v < 4; v++) y[rows[v]] = servo[2][v];
        }
    }
    memcpy(out, y, sizeof y);
    return 0;
}

/* Period p of table t from x with the servo rate limit (rate rad/s; the wind w or NULL), by
 * the period's pieces q (the table's, or for a table of composed maps only its lane's:
 * pieces_of_lane, batch_pieces); the plain period when neither servo meets a limit
 * (advance_one, else stack_period). 0, or -1 when q is NULL. */
static int limited_period(const TableObject *t, Py_ssize_t p, const Pieces *q, const double *x,
                          const double *drive, double lim, double rate, const double *w,
                          double *out) {
    if (q == NULL) return -1;
    if (!rate_limited(q, x, drive, lim, rate, w, out)) return 0;
    if (advance_one(t, x, drive, p, lim, w, out)) stack_period(q, x, drive, lim, w, out);
    return 0;
}

/* 0 when period k of lane l lies within the lanes' profiles (their rows), else -1 with
 * IndexError. */
static int lane_period_ok(const RocketsObject *r, Py_ssize_t l, Py_ssize_t k, const char *what) {
    if (r->arrays == NULL || l < 0 || l >= r->n || k < 0 ||
        (double)k * r->period > (double)r->rows * r->dt) {
        PyErr_Format(PyExc_IndexError, "%s: lane or period out of range", what);
        return -1;
    }
    return 0;
}

/* An optional servo speed pair (None: NULL), into speed[2]; -1 with an exception set. */
static int speed_arg(PyObject *o, double speed[2], const double **out) {
    *out = NULL;
    if (o == Py_None) return 0;
    PyObject *t = PySequence_Check(o) ? PySequence_Tuple(o) : NULL;
    int ok = t != NULL && PyArg_ParseTuple(t, "dd", &speed[0], &speed[1]);
    Py_XDECREF(t);
    if (!ok) {
        PyErr_Clear();
        PyErr_SetString(PyExc_TypeError, "speed must be a pair of floats (roll, pitch) or None");
        return -1;
    }
    *out = speed;
    return 0;
}

static PyObject *Rockets_stages(RocketsObject *self, PyObject *args) {
    Py_ssize_t l, k;
    PyObject *speed_o = Py_None;
    if (!PyArg_ParseTuple(args, "nn|O", &l, &k, &speed_o)) return NULL;
    if (lane_period_ok(self, l, k, "stages") < 0) return NULL;
    double speed_d[2], edges[MAX_PIECE_EDGES];
    const double *speed;
    if (speed_arg(speed_o, speed_d, &speed) < 0) return NULL;
    Py_ssize_t count = lane_edges(self, l, k, edges) - 1;
    npy_intp dh[1] = {count}, da[4] = {count, 3, NS, NS};
    PyArrayObject *h = (PyArrayObject *)PyArray_SimpleNew(1, dh, NPY_DOUBLE);
    PyArrayObject *a = h ? (PyArrayObject *)PyArray_SimpleNew(4, da, NPY_DOUBLE) : NULL;
    if (a == NULL) {
        Py_XDECREF(h);
        return NULL;
    }
    double *hd = (double *)PyArray_DATA(h), *ad = (double *)PyArray_DATA(a);
    for (Py_ssize_t p = 0; p < count; p++)
        hd[p] = lane_piece(self, l, edges[p], edges[p + 1], speed, ad + p * 3 * NN);
    return Py_BuildValue("(NN)", h, a);
}

static PyObject *Rockets_pieces_advance(RocketsObject *self, PyObject *args) {
    Py_ssize_t l, k;
    PyObject *x_o, *d_o, *w_o = Py_None, *speed_o = Py_None;
    double lim, speed_d[2];
    const double *speed;
    if (!PyArg_ParseTuple(args, "nnOOd|OO", &l, &k, &x_o, &d_o, &lim, &w_o, &speed_o))
        return NULL;
    if (lane_period_ok(self, l, k, "pieces_advance") < 0) return NULL;
    if (speed_arg(speed_o, speed_d, &speed) < 0) return NULL;
    npy_intp d9[1] = {NS}, d2[1] = {2};
    const double *xd = own_data(x_o, 1, d9, 0, "x");
    const double *dd = xd ? own_data(d_o, 1, d2, 0, "drive") : NULL;
    const double *wd = dd && w_o != Py_None ? own_data(w_o, 1, d2, 0, "disturbance") : NULL;
    if (dd == NULL || (w_o != Py_None && wd == NULL)) return NULL;
    PyArrayObject *out = (PyArrayObject *)PyArray_SimpleNew(1, d9, NPY_DOUBLE);
    if (out == NULL) return NULL;
    Pieces q;
    pieces_of_lane(&q, self, l, k, speed);
    stack_period(&q, xd, dd, lim, wd, (double *)PyArray_DATA(out));
    return (PyObject *)out;
}

static PyObject *Rockets_advance(RocketsObject *self, PyObject *args) {
    Py_ssize_t l0, k;
    PyObject *x_o, *d_o, *w_o = Py_None, *speed_o = Py_None;
    double lim, speed_d[2];
    const double *speed;
    if (!PyArg_ParseTuple(args, "nnOOd|OO", &l0, &k, &x_o, &d_o, &lim, &w_o, &speed_o))
        return NULL;
    if (speed_arg(speed_o, speed_d, &speed) < 0) return NULL;
    PyArrayObject *x = (PyArrayObject *)PyArray_FROMANY(x_o, NPY_DOUBLE, 2, 2, NPY_ARRAY_IN_ARRAY);
    PyArrayObject *d = x ? (PyArrayObject *)PyArray_FROMANY(d_o, NPY_DOUBLE, 2, 2,
                                                            NPY_ARRAY_IN_ARRAY)
                         : NULL;
    PyArrayObject *w = d && w_o != Py_None ? (PyArrayObject *)PyArray_FROMANY(
                                                 w_o, NPY_DOUBLE, 2, 2, NPY_ARRAY_IN_ARRAY)
                                           : NULL;
    PyArrayObject *out = NULL;
    if (d == NULL || (w_o != Py_None && w == NULL)) goto done;
    Py_ssize_t m = PyArray_DIM(x, 1);
    if (PyArray_DIM(x, 0) != NS || PyArray_DIM(d, 0) != 2 || PyArray_DIM(d, 1) != m ||
        (w != NULL && (PyArray_DIM(w, 0) != 2 || PyArray_DIM(w, 1) != m)) || m > RUN ||
        l0 < 0 || l0 + m > self->n || k < 0) {
        PyErr_SetString(PyExc_ValueError, "advance: x (9, m), drive (2, m), disturbance None "
                                          "or (2, m), m <= 128 lanes from lane l0");
        goto done;
    }
    if (m > 0 && lane_period_ok(self, l0, k, "advance") < 0) goto done; /* k past the rows */
    npy_intp dims[2] = {NS, m};
    out = (PyArrayObject *)PyArray_SimpleNew(2, dims, NPY_DOUBLE);
    if (out == NULL) goto done;
    double buf[NS * RUN], wind[2 * RUN];
    npy_int64 ks[RUN];
    for (Py_ssize_t l = 0; l < m; l++) ks[l] = k;
    if (w != NULL)
        for (Py_ssize_t l = 0; l < m; l++) {
            wind[l] = ((const double *)PyArray_DATA(w))[l];
            wind[RUN + l] = ((const double *)PyArray_DATA(w))[m + l];
        }
    direct_period(self, l0, m, ks, PyArray_DATA(x), m, PyArray_DATA(d), m,
                  w != NULL ? wind : NULL, speed, lim, buf);
    for (int s = 0; s < NS; s++)
        memcpy((double *)PyArray_DATA(out) + s * m, buf + s * RUN, m * sizeof(double));
done:
    Py_XDECREF(x);
    Py_XDECREF(d);
    Py_XDECREF(w);
    return (PyObject *)out;
}

static PyMethodDef Rockets_methods[] = {
    {"stages", (PyCFunction)Rockets_stages, METH_VARARGS,
     "stages(lane, k, speed=None, /)\n--\n\nPeriod ``k``'s pieces of lane ``lane``: ``(h, a)``, "
     "their lengths ``(p,)`` and A at their start, middle and end ``(p, 3, 9, 9)`` "
     "(periods._layout's, with the servos' ``speed``)."},
    {"pieces_advance", (PyCFunction)Rockets_pieces_advance, METH_VARARGS,
     "pieces_advance(lane, k, x, drive, limit, disturbance=None, speed=None, /)\n--\n\nPeriod "
     "``k`` of lane ``lane`` from the state ``x`` ``(9,)`` with the drive ``(2,)`` (and the "
     "disturbance ``w`` ``(2,)``) held, piece by piece as a step table of the lane's rocket "
     "integrates it (``tests/python_step.py``: ``table_period``), the servos' ``speed`` a slow "
     "servo's: the "
     "new state ``(9,)``."},
    {"advance", (PyCFunction)Rockets_advance, METH_VARARGS,
     "advance(l0, k, x, drive, limit, disturbance=None, speed=None, /)\n--\n\nPeriod ``k`` of "
     "lanes ``l0`` to ``l0 + m - 1`` from the states ``x`` ``(9, m)`` with the drives ``(2, m)`` "
     "(and the disturbances ``w`` ``(2, m)``) held, integrated directly, the servos' ``speed`` a "
     "slow servo's: the new states ``(9, m)``."},
    {NULL, NULL, 0, NULL}};

static PyTypeObject RocketsType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "rocket_env._kernel.Rockets",
    .tp_doc = PyDoc_STR("Rockets flown directly, one per lane: their constants (N_CONSTS, n) "
                        "and flight profiles (the velocity and its slopes, (N, n)), read in "
                        "place (rocket_env.profile builds them)."),
    .tp_basicsize = sizeof(RocketsObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Rockets_init,
    .tp_dealloc = (destructor)Rockets_dealloc,
    .tp_methods = Rockets_methods,
};

/* rocket_env.profile's Appendix A integrator for G lanes at once: consts (G, 9) rows
 * (thrust, total mass, burnout mass, g, rho / 2, S, CD, rail length, burn steps), returns
 * (n_grid (G,), altitude (N, G), velocity (N, G), apogee (G,), rail_exit (G,)), n_grid -1 for
 * a lane that does not reach apogee within n_max steps. */
VECTOR_CLONES
static int profile_lanes(const double *cs, Py_ssize_t g, double dt, Py_ssize_t n_max,
                         double **alt_p, double **vel_p, Py_ssize_t *cap_p, npy_int64 *n_grid) {
    Py_ssize_t cap = *cap_p;
    double *alt = *alt_p, *vel = *vel_p;
    /* each lane's constants in a row of its own (lanes contiguous: the loop vectorizes) */
    double h[RUN], v[RUN], step[RUN], thrust[RUN], total[RUN], burnout[RUN], grav[RUN];
    double half_rho[RUN], s[RUN], cd[RUN], nbd[RUN], nb1[RUN];
    npy_int64 active[RUN];
    Py_ssize_t live = g, last_burn = 0;
    for (Py_ssize_t l = 0; l < g; l++) {
        const double *c = cs + 9 * l;
        thrust[l] = c[0], total[l] = c[1], burnout[l] = c[2], grav[l] = c[3];
        half_rho[l] = c[4], s[l] = c[5], cd[l] = c[6], nbd[l] = c[8];
        nb1[l] = c[8] - 1.0;
        Py_ssize_t nb = (Py_ssize_t)c[8];
        if (nb > last_burn) last_burn = nb;
        h[l] = v[l] = 0.0;
        alt[l] = alt[g + l] = vel[l] = vel[g + l] = 0.0;
        active[l] = 1;
        n_grid[l] = -1;
        step[l] = nb > 1 ? (c[2] - c[1]) / nb1[l] : 0.0; /* np.linspace's step */
    }
    for (Py_ssize_t i = 1; i < n_max && live > 0; i++) {
        if (i + 2 > cap) {
            Py_ssize_t grown = 2 * cap;
            double *a2 = PyMem_Realloc(alt, grown * g * sizeof(double));
            if (a2 == NULL) return -1;
            *alt_p = alt = a2;
            double *v2 = PyMem_Realloc(vel, grown * g * sizeof(double));
            if (v2 == NULL) return -1;
            *vel_p = vel = v2;
            *cap_p = cap = grown;
        }
        double *alt_i = alt + (i + 1) * g, *vel_i = vel + (i + 1) * g;
        const double id = (double)i, im1 = (double)(i - 1);
        const int burning_any = i <= last_burn;
        for (Py_ssize_t l = 0; l < g; l++) {
            double m = burnout[l], push_thrust = 0.0;
            if (burning_any) { /* linspace(total, burnout, nb)[i - 1], thrust on */
                double y = step[l] == 0.0 ? im1 / nb1[l] * (burnout[l] - total[l]) + total[l]
                                          : im1 * step[l] + total[l];
                int on = id <= nbd[l];
                y = id == nbd[l] && nbd[l] > 1.0 ? burnout[l] : y;
                m = on ? y : burnout[l];
                push_thrust = on ? thrust[l] : 0.0;
            }
            double vv = v[l], gl = grav[l], hr = half_rho[l], sl = s[l], cl = cd[l];
            double push = push_thrust / m;
            double k1v = -gl - hr * vv * vv * sl * cl / m + push;
            double v2 = vv + dt * k1v / 2;
            double k2v = -gl - hr * v2 * v2 * sl * cl / m + push;
            double v3 = vv + dt * k2v / 2;
            double k3v = -gl - hr * v3 * v3 * sl * cl / m + push;
            double v4 = vv + dt * k3v;
            double k4v = -gl - hr * v4 * v4 * sl * cl / m + push;
            double hn = h[l] + dt * (vv + 2 * v2 + 2 * v3 + v4) / 6;
            double vn = vv + dt * (k1v + 2 * k2v + 2 * k3v + k4v) / 6;
            npy_int64 on = active[l];
            h[l] = on ? hn : h[l];
            v[l] = on ? vn : vv;
            alt_i[l] = on ? hn : 0.0;
            vel_i[l] = on ? vn : 0.0;
            npy_int64 ends = on & (vn < 0.0);
            n_grid[l] = ends ? (npy_int64)(i + 2) : n_grid[l];
            active[l] = on & !ends;
        }
        live = 0;
        for (Py_ssize_t l = 0; l < g; l++) live += active[l];
    }
    return 0;
}

static PyObject *kernel_profiles(PyObject *Py_UNUSED(module), PyObject *args) {
    PyObject *c_o;
    double dt;
    Py_ssize_t n_max;
    if (!PyArg_ParseTuple(args, "Odn", &c_o, &dt, &n_max)) return NULL;
    npy_intp dc[2] = {-1, 9};
    const double *cs = own_data(c_o, 2, dc, 0, "consts");
    if (cs == NULL) return NULL;
    Py_ssize_t g = PyArray_DIM((PyArrayObject *)c_o, 0);
    if (g < 1 || g > RUN || n_max < 2) {
        PyErr_SetString(PyExc_ValueError, "profiles: 1 to 128 lanes, n_max >= 2");
        return NULL;
    }
    Py_ssize_t cap = 2048;
    double *alt = PyMem_Malloc(cap * g * sizeof(double));
    double *vel = PyMem_Malloc(cap * g * sizeof(double));
    npy_intp dg[1] = {g};
    PyArrayObject *ng = (PyArrayObject *)PyArray_SimpleNew(1, dg, NPY_INT64);
    PyArrayObject *alt_a = NULL, *vel_a = NULL, *apo = NULL, *rail = NULL;
    if (alt == NULL || vel == NULL || ng == NULL) goto fail;
    npy_int64 *n_grid = (npy_int64 *)PyArray_DATA(ng);
    if (profile_lanes(cs, g, dt, n_max, &alt, &vel, &cap, n_grid) < 0) goto fail;
    Py_ssize_t rows = 2;
    for (Py_ssize_t l = 0; l < g; l++)
        if (n_grid[l] > rows) rows = n_grid[l];
    npy_intp dr[2] = {rows, g};
    alt_a = (PyArrayObject *)PyArray_SimpleNew(2, dr, NPY_DOUBLE);
    vel_a = alt_a ? (PyArrayObject *)PyArray_SimpleNew(2, dr, NPY_DOUBLE) : NULL;
    apo = vel_a ? (PyArrayObject *)PyArray_SimpleNew(1, dg, NPY_DOUBLE) : NULL;
    rail = apo ? (PyArrayObject *)PyArray_SimpleNew(1, dg, NPY_DOUBLE) : NULL;
    if (rail == NULL) goto fail;
    memcpy(PyArray_DATA(alt_a), alt, rows * g * sizeof(double));
    memcpy(PyArray_DATA(vel_a), vel, rows * g * sizeof(double));
    double *ap = (double *)PyArray_DATA(apo), *re = (double *)PyArray_DATA(rail);
    for (Py_ssize_t l = 0; l < g; l++) {
        Py_ssize_t len = n_grid[l];
        ap[l] = re[l] = 0.0;
        if (len < 0) continue;
        /* apogee: time[-2] + dt * v0 / (v0 - v1) */
        double v0 = vel[(len - 2) * g + l], v1 = vel[(len - 1) * g + l];
        ap[l] = dt * (double)(len - 2) + dt * v0 / (v0 - v1);
        /* np.interp(rail, altitude[1:], time[1:]) if rail > 0 else 0 */
        double x = cs[9 * l + 7];
        if (!(x > 0.0)) continue;
        Py_ssize_t lo = 1, hi = len - 1; /* altitude[lo..hi], increasing */
        if (x < alt[lo * g + l]) {
            re[l] = dt * (double)lo;
        } else if (x >= alt[hi * g + l]) {
            re[l] = dt * (double)hi;
        } else {
            while (hi - lo > 1) { /* alt[lo] <= x < alt[hi] */
                Py_ssize_t mid = (lo + hi) / 2;
                if (alt[mid * g + l] <= x)
                    lo = mid;
                else
                    hi = mid;
            }
            double xl = alt[lo * g + l], xh = alt[hi * g + l];
            double tl = dt * (double)lo, th = dt * (double)hi;
            if (xl == x) {
                re[l] = tl;
            } else {
                double slope = (th - tl) / (xh - xl);
                re[l] = slope * (x - xl) + tl;
            }
        }
    }
    PyMem_Free(alt);
    PyMem_Free(vel);
    return Py_BuildValue("(NNNNN)", ng, alt_a, vel_a, apo, rail);
fail:
    PyMem_Free(alt);
    PyMem_Free(vel);
    Py_XDECREF(ng);
    Py_XDECREF(alt_a);
    Py_XDECREF(vel_a);
    Py_XDECREF(apo);
    return NULL;
}

/* Specs by name: a step spec (rocket_env.specs.StepSpec) and a disturbed spec
 * (rocket_env.specs.DisturbedSpec) are dicts of named entries, each key known. */

/* 0 if every key of the dict `spec` is one of `keys` (and `spec` is a dict), else -1 with
 * TypeError naming `what` and the key. */
static int spec_keys(PyObject *spec, const char *what, const char *const *keys) {
    if (!PyDict_Check(spec)) {
        PyErr_Format(PyExc_TypeError, "%s must be a dict", what);
        return -1;
    }
    PyObject *key, *value;
    Py_ssize_t pos = 0;
    while (PyDict_Next(spec, &pos, &key, &value)) {
        int known = 0;
        const char *name = PyUnicode_Check(key) ? PyUnicode_AsUTF8(key) : NULL;
        for (int j = 0; name != NULL && keys[j] != NULL && !known; j++)
            known = strcmp(name, keys[j]) == 0;
        if (!known) {
            PyErr_Format(PyExc_TypeError, "%s: unknown key %R", what, key);
            return -1;
        }
    }
    for (int j = 0; keys[j] != NULL; j++)
        if (PyDict_GetItemString(spec, keys[j]) == NULL) {
            PyErr_Format(PyExc_ValueError, "%s: the spec has no '%s'", what, keys[j]);
            return -1;
        }
    return 0;
}

/* The entry `key` of a spec whose keys spec_keys checked (a borrowed reference). */
static PyObject *spec_item(PyObject *spec, const char *key) {
    return PyDict_GetItemString(spec, key);
}

/* The float entry `key`; 0, or -1 with an exception naming it. */
static int spec_double(PyObject *spec, const char *key, double *out) {
    *out = PyFloat_AsDouble(spec_item(spec, key));
    if (*out == -1.0 && PyErr_Occurred()) {
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "spec: '%s' must be a float", key);
        return -1;
    }
    return 0;
}

/* The entry `key`, a pair of floats (roll, pitch); 0, or -1 with an exception naming it. */
static int spec_pair(PyObject *spec, const char *key, double out[2]) {
    PyObject *v = spec_item(spec, key);
    if (!PyTuple_Check(v) || !PyArg_ParseTuple(v, "dd", &out[0], &out[1])) {
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "spec: '%s' must be a tuple of two floats", key);
        return -1;
    }
    return 0;
}

/* The truth of entry `key`; 0, or -1 with an exception. */
static int spec_flag(PyObject *spec, const char *key, int *out) {
    *out = PyObject_IsTrue(spec_item(spec, key));
    return *out < 0 ? -1 : 0;
}

static const char *const STEP_KEYS[] = {
    "table",          "cmd",          "obs_offset",     "obs_matrix",    "info_table",
    "info_keys",      "check_actions", "flap_limit",    "flap_drive",    "gain_mode",
    "lead_b0",        "lead_b1",      "lead_a1",        "lead_continuous", "lead_gain",
    "lead_zero",      "lead_pole",    "max_gain",       "reward_scale",
    "reward_weights", "reward_error_cap", "settling_band", "integral_scale", "error_integral",
    "obs_bound",      "loss_bounds",  "terminate_on_loss", NULL};

/* Parse a step spec (rocket_env.specs.StepSpec, every key of STEP_KEYS). */
static int spec_parse(Spec *s, PyObject *spec) {
    if (spec_keys(spec, "spec", STEP_KEYS) < 0) return -1;
    PyObject *table = spec_item(spec, "table"), *cmd = spec_item(spec, "cmd");
    PyObject *off = spec_item(spec, "obs_offset"), *mat = spec_item(spec, "obs_matrix");
    PyObject *info = spec_item(spec, "info_table"), *keys = spec_item(spec, "info_keys");
    PyObject *check = spec_item(spec, "check_actions");
    double w[4];
    PyObject *weights = spec_item(spec, "reward_weights");
    if (!PyObject_TypeCheck(table, &TableType)) {
        PyErr_SetString(PyExc_TypeError, "spec: 'table' must be a Table");
        return -1;
    }
    if (!PyTuple_Check(keys)) {
        PyErr_SetString(PyExc_TypeError, "spec: 'info_keys' must be a tuple");
        return -1;
    }
    if (!PyTuple_Check(weights) ||
        !PyArg_ParseTuple(weights, "dddd", &w[0], &w[1], &w[2], &w[3])) {
        PyErr_Clear();
        PyErr_SetString(PyExc_TypeError, "spec: 'reward_weights' must be (roll, pitch, effort, "
                                         "band)");
        return -1;
    }
    if (spec_double(spec, "flap_limit", &s->lim) < 0 ||
        spec_double(spec, "flap_drive", &s->flap_drive) < 0 ||
        spec_flag(spec, "gain_mode", &s->gain_mode) < 0 ||
        spec_pair(spec, "lead_b0", s->b0) < 0 || spec_pair(spec, "lead_b1", s->b1) < 0 ||
        spec_pair(spec, "lead_a1", s->a1) < 0 ||
        spec_flag(spec, "lead_continuous", &s->lead_continuous) < 0 ||
        spec_pair(spec, "lead_gain", s->lead_gain) < 0 ||
        spec_pair(spec, "lead_zero", s->lead_zero) < 0 ||
        spec_pair(spec, "lead_pole", s->lead_pole) < 0 ||
        spec_double(spec, "max_gain", &s->max_gain) < 0 ||
        spec_pair(spec, "reward_scale", s->scale) < 0 ||
        spec_double(spec, "reward_error_cap", &s->cap) < 0 ||
        spec_double(spec, "settling_band", &s->band) < 0 ||
        spec_pair(spec, "integral_scale", s->int_scale) < 0 ||
        spec_flag(spec, "error_integral", &s->error_integral) < 0 ||
        spec_double(spec, "obs_bound", &s->obs_bound) < 0 ||
        spec_pair(spec, "loss_bounds", s->loss) < 0 ||
        spec_flag(spec, "terminate_on_loss", &s->terminate_on_loss) < 0)
        return -1;
    s->w_roll = w[0];
    s->w_pitch = w[1];
    s->w_effort = w[2];
    s->w_band = w[3];
    if (((TableObject *)table)->arrays == NULL) {
        PyErr_SetString(PyExc_ValueError, "spec: the Table is not initialised");
        return -1;
    }
    if (s->lead_continuous && !s->gain_mode) {
        PyErr_SetString(PyExc_ValueError, "spec: a continuous lead needs gain mode");
        return -1;
    }
    if (PyTuple_GET_SIZE(keys) != 10) {
        PyErr_SetString(PyExc_ValueError, "spec: info_keys must hold 10 names");
        return -1;
    }
    npy_intp d2[2] = {-1, 2};
    s->cmd = own_data(cmd, 2, d2, 0, "cmd");
    if (s->cmd == NULL) return -1;
    npy_intp rows = PyArray_DIM((PyArrayObject *)cmd, 0);
    npy_intp doff[2] = {rows, -1}, dinf[2] = {rows, 6};
    s->obs_offset = own_data(off, 2, doff, 0, "obs_offset");
    if (s->obs_offset == NULL) return -1;
    s->n_obs = PyArray_DIM((PyArrayObject *)off, 1);
    npy_intp dm[2] = {NS, s->n_obs};
    s->obs_matrix = own_data(mat, 2, dm, 0, "obs_matrix");
    s->info_table = s->obs_matrix ? own_data(info, 2, dinf, 0, "info_table") : NULL;
    if (s->info_table == NULL) return -1;
    if (s->n_obs > 64) {
        PyErr_SetString(PyExc_ValueError, "spec: at most 64 observations");
        return -1;
    }
    int nz = 0;
    for (Py_ssize_t j = 0; j < s->n_obs; j++) {
        s->obs_first[j] = nz;
        for (int i = 0; i < NS; i++) {
            double m = s->obs_matrix[i * s->n_obs + j];
            if (m != 0.0) {
                s->obs_state[nz] = i;
                s->obs_value[nz++] = m;
            }
        }
    }
    s->obs_first[s->n_obs] = nz;
    s->rows = rows;
    s->refs = PyTuple_Pack(5, table, cmd, off, mat, info);
    if (s->refs == NULL) return -1;
    s->table = (TableObject *)table;
    Py_INCREF(keys);
    s->keys = keys;
    Py_INCREF(check);
    s->check = check;
    return 0;
}

/* ---------------------------------------------------------------------------------------- */
/* The env's arithmetic, lane by lane                                                        */

/* Each function below runs lanes 0..m-1 (envs) at one control sample `row`, lane by lane the
 * same arithmetic: the vector env's lanes, which the compiler steps together where it can,
 * and the single env (one lane) agree to the bit. Lane l's state s is at x[s * xs + l] (the
 * vector env's (9, n) buffer, xs = n; a single state, xs = 1), its actions, lead filter
 * memory and integrals at [2l] and [2l + 1], its drive c at drive[c * ds + l]. */

/* The servo drives from the actions a in [-1, 1]: the flap commands, or the gain loop, which
 * steps the lead filters' memory (tests/python_step.py: gain_drive, tracking_error and
 * rocket_env.lead.LeadFilter). */
LANES void drive_lanes(const Spec *s, const double *restrict x, Py_ssize_t xs,
                       Py_ssize_t m, Py_ssize_t row, const double *restrict a,
                       double *restrict e_prev, double *restrict y_prev,
                       double *restrict drive, Py_ssize_t ds) {
    if (!s->gain_mode) {
        for (Py_ssize_t l = 0; l < m; l++) {
            drive[l] = s->flap_drive * a[2 * l];
            drive[ds + l] = s->flap_drive * a[2 * l + 1];
        }
        return;
    }
    const double *c = s->cmd + 2 * row;
    for (int j = 0; j < 2; j++) {
        const double *angle = x + (j == 0 ? 2 : 7) * xs; /* roll, pitch */
        double b0 = s->b0[j], b1 = s->b1[j], a1 = s->a1[j], cj = c[j];
        for (Py_ssize_t l = 0; l < m; l++) {
            double e = cj - angle[l];
            double y = b0 * e + b1 * e_prev[2 * l + j] - a1 * y_prev[2 * l + j];
            e_prev[2 * l + j] = e;
            y_prev[2 * l + j] = y;
            drive[j * ds + l] = (s->max_gain / 2.0) * (a[2 * l + j] + 1.0) * y;
        }
    }
}

/* The rewards (step_reward) and, from the state xi (at stride xis: the state as measured,
 * which is x itself without sensor errors), the integrals' increments (integral_increment). */
LANES void reward_lanes(const Spec *s, const double *restrict x, Py_ssize_t xs,
                        Py_ssize_t m, Py_ssize_t row, const double *restrict xi, Py_ssize_t xis,
                        double *restrict integral, double *restrict reward) {
    const double c0 = s->cmd[2 * row], c1 = s->cmd[2 * row + 1], lim = s->lim, cap = s->cap;
    const double s0 = s->scale[0], s1 = s->scale[1], band = s->band, w_band = s->w_band;
    const double w_roll = s->w_roll, w_pitch = s->w_pitch, w_effort = s->w_effort;
    const int banded = w_band != 0.0;
    for (Py_ssize_t l = 0; l < m; l++) {
        double er = c0 - x[2 * xs + l], ep = c1 - x[7 * xs + l];
        double rf = x[l] / lim, pf = x[4 * xs + l] / lim;
        double roll_rel = fabs(er) * s0, pitch_rel = fabs(ep) * s1;
        double roll = cap < roll_rel ? cap : roll_rel; /* min(rel, cap) */
        double pitch = cap < pitch_rel ? cap : pitch_rel;
        double effort = 0.5 * (rf * rf + pf * pf);
        double r = -(w_roll * roll + w_pitch * pitch) - w_effort * effort;
        double inside = (roll_rel < band) * 1.0 + (pitch_rel < band) * 1.0;
        reward[l] = banded ? r + w_band * 0.5 * inside : r;
    }
    if (s->error_integral)
        for (Py_ssize_t l = 0; l < m; l++) {
            integral[2 * l] += (c0 - xi[2 * xis + l]) * s->int_scale[0];
            integral[2 * l + 1] += (c1 - xi[7 * xis + l]) * s->int_scale[1];
        }
}

/* float32 clipped to +-bound (NaN stays NaN, as np.minimum/np.maximum leave it). */
static inline float clipped(double v, float bound) {
    float f = (float)v;
    if (f > bound) f = bound;
    if (f < -bound) f = -bound;
    return f;
}

/* The observations (rocket_env.env.observe), lane l's at o[l * width + j]: x @ M + offset
 * (the sums over M's nonzero entries), the integrals, as float32 clipped to +-obs_bound.
 * `acc`: room for m doubles. */
LANES void observation_lanes(const Spec *s, const double *restrict x, Py_ssize_t xs,
                             Py_ssize_t m, Py_ssize_t row, const double *integral,
                             float *restrict o, double *restrict acc) {
    const double *off = s->obs_offset + row * s->n_obs;
    Py_ssize_t width = s->n_obs + (s->error_integral ? 2 : 0);
    float bound = (float)s->obs_bound;
    for (Py_ssize_t j = 0; j < s->n_obs; j++) {
        int first = s->obs_first[j], count = s->obs_first[j + 1] - first;
        double offset = off[j];
        if (count == 0) { /* an offset only */
            float f = clipped(0.0 + offset, bound);
            for (Py_ssize_t l = 0; l < m; l++) o[l * width + j] = f;
        } else if (count == 1) { /* one state's multiple: every column of the env's matrix */
            const double *xj = x + s->obs_state[first] * xs;
            double value = s->obs_value[first];
            for (Py_ssize_t l = 0; l < m; l++)
                o[l * width + j] = clipped(0.0 + xj[l] * value + offset, bound);
        } else {
            for (Py_ssize_t l = 0; l < m; l++) acc[l] = 0.0;
            for (int n = first; n < first + count; n++) {
                const double *xj = x + s->obs_state[n] * xs;
                double value = s->obs_value[n];
                for (Py_ssize_t l = 0; l < m; l++) acc[l] += xj[l] * value;
            }
            for (Py_ssize_t l = 0; l < m; l++) o[l * width + j] = clipped(acc[l] + offset, bound);
        }
    }
    if (s->error_integral)
        for (Py_ssize_t l = 0; l < m; l++)
            for (int c = 0; c < 2; c++)
                o[l * width + s->n_obs + c] = clipped(integral[2 * l + c], bound);
}

/* The info's 10 values (rocket_env.env.step_info, INFO_KEYS order), lane l's value j at
 * cols[j][l]. */
LANES void info_lanes(const Spec *s, const double *restrict x, Py_ssize_t xs,
                      Py_ssize_t m, Py_ssize_t row, double *const *cols) {
    static const int from_table[6] = {0, 1, 2, 3, 6, 7}; /* value j: info_table column */
    static const int from_state[4][2] = {{4, 2}, {5, 7}, {8, 0}, {9, 4}}; /* (j, state), deg */
    const double deg = 180.0 / M_PI;
    const double *r = s->info_table + row * 6;
    for (int c = 0; c < 6; c++) {
        double *restrict col = cols[from_table[c]];
        double v = r[c];
        for (Py_ssize_t l = 0; l < m; l++) col[l] = v;
    }
    for (int c = 0; c < 4; c++) {
        double *restrict col = cols[from_state[c][0]];
        const double *xj = x + from_state[c][1] * xs;
        for (Py_ssize_t l = 0; l < m; l++) col[l] = xj[l] * deg;
    }
}

/* Whether each lane has lost control at control sample `row`: |command - angle| (deg) past
 * its channel's bound (tests/python_step.py: out_of_bounds, on the info's values). */
LANES void lost_lanes(const Spec *s, const double *restrict x, Py_ssize_t xs, Py_ssize_t m,
                      Py_ssize_t row, unsigned char *restrict lost) {
    const double deg = 180.0 / M_PI;
    const double *r = s->info_table + row * 6;
    const double c0 = r[4], c1 = r[5], b0 = s->loss[0], b1 = s->loss[1];
    for (Py_ssize_t l = 0; l < m; l++)
        lost[l] = (fabs(c0 - x[2 * xs + l] * deg) > b0) | (fabs(c1 - x[7 * xs + l] * deg) > b1);
}

static inline double clip_unit(double v) { return v < -1.0 ? -1.0 : (v > 1.0 ? 1.0 : v); }

/* An action beyond +-FAR_ACTION is far outside the box [-1, 1]: in gain mode, the sign of a
 * raw gain K passed for a = K / 10 - 1 (rocket_env.env.gain_to_action); warned of once. The
 * module's FAR_ACTION, which rocket_env.env reads. */
#define FAR_ACTION 1.5
#define RAW_GAIN_WARNING                                                                         \
    "gain-mode action far outside the box [-1, 1]: the env clips it, so K = 10 (a + 1) "        \
    "flies as K = 20. Pass actions, not raw gains: rocket_env.gain_to_action(K) converts."

/* a[r] = the count values of f32 (or, when NULL, f64) clipped to [-1, 1]. Bit 1 of the result
 * is set when all are finite, bit 2 when one lies beyond +-FAR_ACTION. */
VECTOR_CLONES
static int read_unit(const float *f32, const double *f64, Py_ssize_t count, double *restrict a) {
    int finite = 1, far = 0;
    for (Py_ssize_t r = 0; r < count; r++) {
        double v = f32 != NULL ? (double)f32[r] : f64[r];
        finite &= v - v == 0.0; /* NaN and +-inf give NaN */
        far |= fabs(v) > FAR_ACTION;
        a[r] = clip_unit(v);
    }
    return finite | far << 1;
}

/* Actions as doubles clipped to [-1, 1] (rocket_env.env.check_actions checks them): a finite
 * float32 or float64 array of `shape` is read directly; anything else goes through
 * check_actions itself (which raises, naming the problem, or converts). *far is set when an
 * action lies beyond +-FAR_ACTION. 0, or -1 with an exception set. */
static int read_actions(const Spec *s, PyObject *action, Py_ssize_t n, int batch, double *a,
                        int *far) {
    int direct = 0;
    *far = 0;
    if (PyArray_Check(action)) {
        PyArrayObject *arr = (PyArrayObject *)action;
        int type = PyArray_TYPE(arr);
        direct = (type == NPY_FLOAT32 || type == NPY_DOUBLE) && PyArray_ISBEHAVED_RO(arr) &&
                 PyArray_NDIM(arr) == 1 + batch &&
                 PyArray_DIM(arr, 0) == (batch ? n : 2) && (!batch || PyArray_DIM(arr, 1) == 2);
        if (direct && PyArray_IS_C_CONTIGUOUS(arr)) { /* all 2n values in a row */
            Py_ssize_t count = 2 * (batch ? n : 1);
            void *p = PyArray_DATA(arr);
            int f32 = type == NPY_FLOAT32;
            int got = read_unit(f32 ? p : NULL, f32 ? NULL : p, count, a);
            *far = got >> 1;
            if (got & 1) return 0;
            direct = 0;
        }
        if (direct) {
            const char *p = PyArray_BYTES(arr);
            npy_intp s0 = PyArray_STRIDE(arr, 0), s1 = batch ? PyArray_STRIDE(arr, 1) : 0;
            for (Py_ssize_t r = 0; r < (batch ? n : 1) && direct; r++)
                for (int j = 0; j < 2; j++) {
                    const char *q = batch ? p + r * s0 + j * s1 : p + j * s0;
                    double v = type == NPY_FLOAT32 ? (double)*(const float *)q : *(const double *)q;
                    if (!isfinite(v)) {
                        direct = 0;
                        break;
                    }
                    *far |= fabs(v) > FAR_ACTION;
                    a[2 * r + j] = clip_unit(v);
                }
        }
    }
    if (!direct) {
        PyObject *shape = batch ? Py_BuildValue("(ni)", n, 2) : Py_BuildValue("(i)", 2);
        if (shape == NULL) return -1;
        PyObject *checked = PyObject_CallFunctionObjArgs(s->check, action, shape, NULL);
        Py_DECREF(shape);
        if (checked == NULL) return -1;
        PyArrayObject *c = (PyArrayObject *)checked;
        if (!PyArray_Check(checked) || PyArray_TYPE(c) != NPY_DOUBLE ||
            !PyArray_IS_C_CONTIGUOUS(c) || !PyArray_ISBEHAVED_RO(c) ||
            PyArray_SIZE(c) != 2 * (batch ? n : 1)) {
            PyErr_SetString(PyExc_TypeError, "check_actions must return a float64 array of the "
                                             "actions' shape");
            Py_DECREF(checked);
            return -1;
        }
        *far = read_unit(NULL, PyArray_DATA(c), 2 * (batch ? n : 1), a) >> 1; /* finite */
        Py_DECREF(checked);
        return 0;
    }
    return 0;
}

/* ---------------------------------------------------------------------------------------- */
/* Disturbances and a fault (rocket_env.disturbances): what a disturbed flight adds          */

/* A disturbed flight (rocket_env.env's ## Disturbances and faults) steps as the plain one,
 * with: the drive computed from the state as measured (gyro errors, delay); the drives the
 * servos get changed by fin mixing, the deadband and the fault (tests/python_step.py: _actuate);
 * the period integrated with the wind held over it, by the fault's own table from its onset,
 * or with the servo rate limit (limited_period); a stuck flap put
 * back where it stuck; the measurement at the step's end; the observations and the error
 * integrals from the measured state, the reward, info and loss from the true one. One env at
 * a time (its lane functions with one lane), the single env's and the vector env's alike,
 * so that env i of a vector env is the single env to the bit. The per-env arrays are the
 * envs' own (each env draws its turbulence and gyro noise at its reset), read and written in
 * place; rocket_env.env.disturbed_spec fills them by name. */

enum { FAULT_NONE, FAULT_STUCK, FAULT_WEAK, FAULT_SLOW }; /* rocket_env.disturbances.FAULT_KINDS */
static const char *const FAULT_NAMES[] = {"stuck", "weak", "slow", NULL};

typedef struct {
    PyObject *refs;         /* the spec's objects, kept alive; NULL: no disturbance, no fault */
    Py_ssize_t n;           /* envs */
    Py_ssize_t delay;       /* measurement delay (control steps) */
    int fin_mixing, has_deadband;
    double deadband;        /* c0 times the band (rad): a drive moved past it is taken */
    double rate_limit;      /* flap rate limit (rad/s), 0: none */
    int fault, fault_index; /* FAULT_*, its channel (0 roll, 1 pitch) */
    Py_ssize_t fault_step;  /* the control step from which the fault acts */
    double slow_gain;       /* a slow servo's drive scale, factor ** 2 */
    double c0;              /* the servo's stiffness */
    TableObject *fault_table; /* or NULL: the table flown from the fault's onset */
    const double *fixed_wind; /* (wind_rows, 2): the gust and misalignment per period, or NULL */
    Py_ssize_t wind_rows;
    int turbulent, sensors;  /* turbulence on; gyro errors or delay (meas kept) */
    double phi, root;        /* the turbulence's x_{k+1} = phi x_k + root z_{k+1} */
    double bias[2], noise;   /* the gyros' rate biases (rad/s), the noise's deviation */
    double period;           /* the control period (s) */
    const double *normals;   /* (n, 3 rows): each flight's draws, turbulence then gyro noise */
    double *turbulence;      /* (n,): the turbulence at the env's step */
    double *drift;           /* (n, 2): the gyros' summed rate errors less their bias */
    double *meas;            /* (n, rows, 4) measurements, or NULL */
    Py_ssize_t rows;         /* each flight's control samples in normals and meas */
    double *held, *stuck;    /* (n, 2) the deadband's held drives, (n,) a stuck flap's angle */
} Dist;

static void dist_clear(Dist *d) {
    Py_CLEAR(d->refs);
    memset(d, 0, sizeof *d);
}

static const char *const DIST_KEYS[] = {
    "delay_steps", "fin_mixing",  "deadband",         "rate_limit",
    "fault",       "fault_index", "fault_step",       "slow_gain",  "c0",
    "fault_table", "fixed_wind",  "turbulence_model", "gyro",       "period",
    "normals",     "turbulence",  "drift",            "meas",       "held_drive",
    "stuck",       NULL};

/* An optional float64 array of the spec (None: NULL, *ok stays 1). */
static double *dist_array(PyObject *spec, const char *key, int ndim, const npy_intp *dims,
                          int writeable, int *ok) {
    PyObject *v = spec_item(spec, key);
    if (v == Py_None) return NULL;
    double *p = own_data(v, ndim, dims, writeable, key);
    if (p == NULL) *ok = 0;
    return p;
}

/* Parse a disturbed spec (rocket_env.env.disturbed_spec: a dict, every key of DIST_KEYS) for
 * n envs; None: no disturbance and no fault. 0, or -1 with an exception set. */
static int dist_parse(Dist *d, PyObject *spec, Py_ssize_t n) {
    dist_clear(d);
    if (spec == Py_None) return 0;
    if (spec_keys(spec, "disturbed", DIST_KEYS) < 0) return -1;
    PyObject *delay = spec_item(spec, "delay_steps"), *mixing = spec_item(spec, "fin_mixing");
    PyObject *band = spec_item(spec, "deadband"), *rate = spec_item(spec, "rate_limit");
    PyObject *fault = spec_item(spec, "fault");
    PyObject *index = spec_item(spec, "fault_index"), *step = spec_item(spec, "fault_step");
    PyObject *gain = spec_item(spec, "slow_gain"), *c0 = spec_item(spec, "c0");
    PyObject *table = spec_item(spec, "fault_table"), *model = spec_item(spec, "turbulence_model");
    PyObject *gyro = spec_item(spec, "gyro"), *period = spec_item(spec, "period");
    d->turbulent = model != Py_None;
    if (d->turbulent && !PyArg_ParseTuple(model, "dd;turbulence_model: (phi, root)", &d->phi,
                                          &d->root))
        return -1;
    d->sensors = gyro != Py_None;
    if (d->sensors && !PyArg_ParseTuple(gyro, "ddd;gyro: (roll bias, pitch bias, noise)",
                                        &d->bias[0], &d->bias[1], &d->noise))
        return -1;
    d->period = PyFloat_AsDouble(period);
    d->n = n;
    d->delay = PyNumber_AsSsize_t(delay, PyExc_OverflowError);
    d->fault_index = (int)PyLong_AsLong(index);
    d->fault_step = PyNumber_AsSsize_t(step, PyExc_OverflowError);
    d->fin_mixing = PyObject_IsTrue(mixing);
    d->has_deadband = band != Py_None;
    d->deadband = band == Py_None ? 0.0 : PyFloat_AsDouble(band);
    d->rate_limit = PyFloat_AsDouble(rate);
    d->slow_gain = PyFloat_AsDouble(gain);
    d->c0 = PyFloat_AsDouble(c0);
    if (PyErr_Occurred()) return -1;
    if (d->delay < 0 || d->fault_index < 0 || d->fault_index > 1 || d->fault_step < 0 ||
        !(d->rate_limit >= 0.0) || !(d->c0 > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "disturbed: delay_steps, fault_step >= 0, "
                                          "fault_index 0 or 1, rate_limit >= 0, c0 > 0");
        return -1;
    }
    d->fault = FAULT_NONE;
    if (fault != Py_None) {
        const char *kind = PyUnicode_Check(fault) ? PyUnicode_AsUTF8(fault) : NULL;
        for (int j = 0; kind != NULL && FAULT_NAMES[j] != NULL; j++)
            if (strcmp(kind, FAULT_NAMES[j]) == 0) d->fault = j + 1;
        if (d->fault == FAULT_NONE) {
            PyErr_Format(PyExc_ValueError, "disturbed: fault %R is not one of stuck, weak, "
                                           "slow (or None)", fault);
            return -1;
        }
    }
    if (table != Py_None &&
        (!PyObject_TypeCheck(table, &TableType) || ((TableObject *)table)->arrays == NULL)) {
        PyErr_SetString(PyExc_ValueError, "disturbed: fault_table must be a Table, or None");
        return -1;
    }
    int ok = 1;
    npy_intp dw[2] = {-1, 2}, dz[2] = {n, -1}, dh[2] = {n, 2}, ds[1] = {n};
    d->fixed_wind = dist_array(spec, "fixed_wind", 2, dw, 0, &ok);
    d->normals = ok ? dist_array(spec, "normals", 2, dz, 0, &ok) : NULL;
    if (!ok) return -1;
    d->rows = d->normals ? PyArray_DIM((PyArrayObject *)PyDict_GetItemString(spec, "normals"), 1)
                         : 0;
    if (d->rows % 3 != 0) {
        PyErr_SetString(PyExc_ValueError, "disturbed: normals must hold 3 draws a sample");
        return -1;
    }
    d->rows /= 3;
    npy_intp dm[3] = {n, d->rows, 4};
    d->meas = dist_array(spec, "meas", 3, dm, 1, &ok);
    d->turbulence = ok ? dist_array(spec, "turbulence", 1, ds, 1, &ok) : NULL;
    d->drift = ok ? dist_array(spec, "drift", 2, dh, 1, &ok) : NULL;
    d->held = ok ? dist_array(spec, "held_drive", 2, dh, 1, &ok) : NULL;
    d->stuck = ok ? dist_array(spec, "stuck", 1, ds, 1, &ok) : NULL;
    if (!ok) return -1;
    if (d->normals == NULL || d->turbulence == NULL || d->drift == NULL || d->held == NULL ||
        d->stuck == NULL || d->sensors != (d->meas != NULL) ||
        (d->turbulent && d->fixed_wind == NULL) || !(d->period > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "disturbed: normals, turbulence, drift, held_drive and "
                                          "stuck are needed, meas with gyro, fixed_wind with "
                                          "turbulence_model; period > 0");
        return -1;
    }
    d->wind_rows = d->fixed_wind
                       ? PyArray_DIM((PyArrayObject *)PyDict_GetItemString(spec, "fixed_wind"), 0)
                       : 0;
    d->fault_table = table == Py_None ? NULL : (TableObject *)table;
    d->refs = PyDict_Copy(spec); /* keeps every object above alive */
    return d->refs == NULL ? -1 : 0;
}

/* Whether the spec's disturbances fit flights of `rows` control samples flown by `table`
 * (its periods, and the wind's columns where there is wind). 0, or -1 with ValueError. */
static int dist_fits(const Dist *d, const TableObject *table, Py_ssize_t rows) {
    if (d->refs == NULL) return 0;
    const TableObject *f = d->fault_table;
    int ok = d->rows >= rows && (d->fixed_wind == NULL || d->wind_rows >= rows - 1);
    ok &= d->fixed_wind == NULL || (table->gamma_w != NULL && (f == NULL || f->gamma_w != NULL));
    ok &= f == NULL || f->n_periods >= table->n_periods;
    if (!ok) {
        PyErr_SetString(PyExc_ValueError, "disturbed: the wind, gyro and meas arrays must hold "
                                          "the flights' rows, the tables their periods (and "
                                          "with wind, its columns)");
        return -1;
    }
    return 0;
}

/* numpy's clip of one float: np.maximum with lo, then np.minimum with hi (their handling of
 * ties and signed zeros: the first argument when equal). */
static inline double np_clip(double v, double lo, double hi) {
    double t = (v >= lo || isnan(v)) ? v : lo;
    return (t <= hi || isnan(t)) ? t : hi;
}

/* The state env i's flight computer knows at step k (rocket_env.env's _measured_state): the
 * true one (x at stride xs), its angles and rates replaced by those measured `delay` steps
 * before when there are sensor errors; into out (9 contiguous, or at stride os). */
static inline void sensed_state(const Dist *d, Py_ssize_t i, Py_ssize_t k, const double *x,
                                Py_ssize_t xs, double *out, Py_ssize_t os) {
    for (int j = 0; j < NS; j++) out[j * os] = x[j * xs];
    if (d->meas == NULL) return;
    Py_ssize_t at = k - d->delay < 0 ? 0 : k - d->delay;
    const double *m = d->meas + (i * d->rows + at) * 4;
    out[2 * os] = m[0];
    out[7 * os] = m[1];
    out[3 * os] = m[2];
    out[8 * os] = m[3];
}

/* Env i's step from k to k + 1 (time t, the control time of k + 1) for its draws: the
 * turbulence at k + 1, and what its gyros give there (rocket_env.env's _measure), the gyro
 * errors made as FlightDisturbances.gyro_of makes them (each rate's bias plus its noise, each
 * angle's error the bias times t plus the period times the sum of the rate errors less the
 * bias so far, summed in the same order as np.cumsum). x: the state at k + 1, at stride xs. */
static inline void measure(const Dist *d, Py_ssize_t i, Py_ssize_t k, double t, const double *x,
                           Py_ssize_t xs) {
    const double *z = d->normals + i * 3 * d->rows;
    if (d->turbulent) d->turbulence[i] = d->phi * d->turbulence[i] + d->root * z[k + 1];
    if (d->meas == NULL) return;
    const double *noise = z + d->rows;
    double *m = d->meas + (i * d->rows + k + 1) * 4, *drift = d->drift + 2 * i;
    static const int angle_at[2] = {2, 7}, rate_at[2] = {3, 8};
    for (int c = 0; c < 2; c++) {
        double bias = d->bias[c], before = bias + d->noise * noise[2 * k + c];
        drift[c] += before - bias;
        double angle = bias * t + d->period * drift[c];
        double rate = bias + d->noise * noise[2 * (k + 1) + c];
        m[c] = x[angle_at[c] * xs] + angle;
        m[2 + c] = x[rate_at[c] * xs] + rate;
    }
}

/* Whether the fault of d acts at step k (from its onset; never without one). */
static inline int fault_acts(const Dist *d, Py_ssize_t k) {
    return d->fault != FAULT_NONE && k >= d->fault_step;
}

/* tests/python_step.py's _actuate for env i at step k, in place: the drives the servos get (fin
 * mixing, deadband, the fault; drive c at drive[c * ds]); a flap that sticks now (k the
 * onset) has its angle kept and its rate zeroed in x (at stride xs). */
static void actuate(const Dist *d, Py_ssize_t i, Py_ssize_t k, double flap_drive, double *x,
                    Py_ssize_t xs, double *drive_at, Py_ssize_t ds) {
    int active = fault_acts(d, k);
    int stuck = active && d->fault == FAULT_STUCK ? d->fault_index : -1;
    double drive[2] = {drive_at[0], drive_at[ds]};
    if (stuck >= 0) {
        if (k == d->fault_step) { /* frozen: rate zeroed, held by c0 delta */
            int flap = FLAPS[stuck];
            d->stuck[i] = x[flap * xs];
            x[(flap + 1) * xs] = 0.0;
        }
        drive[stuck] = d->c0 * d->stuck[i];
    }
    if (d->fin_mixing) { /* pitch first; a stuck flap's channel holds its share first */
        int first = stuck < 0 ? 1 : stuck;
        double lead = np_clip(drive[first], -flap_drive, flap_drive);
        double room = flap_drive - fabs(lead);
        room = 0.0 > room ? 0.0 : room; /* Python's max(room, 0.0) */
        drive[first] = lead;
        drive[1 - first] = np_clip(drive[1 - first], -room, room);
    }
    if (d->has_deadband)
        for (int j = 0; j < 2; j++) {
            double *held = d->held + 2 * i + j;
            *held = fabs(drive[j] - *held) > d->deadband ? drive[j] : *held;
            drive[j] = *held;
        }
    if (stuck >= 0)
        drive[stuck] = d->c0 * d->stuck[i];
    else if (active && d->fault == FAULT_SLOW)
        drive[d->fault_index] *= d->slow_gain; /* the DC gain kept: e_a scaled as c0 is */
    drive_at[0] = drive[0];
    drive_at[ds] = drive[1];
}

/* The table env i flies at step k: the fault's from its onset, else `table`. */
static inline const TableObject *dist_table(const Dist *d, const TableObject *table,
                                            Py_ssize_t k) {
    return d->fault_table != NULL && k >= d->fault_step ? d->fault_table : table;
}

/* Env i's wind over period k (FlightDisturbances.wind_of: the gust and misalignment, plus the
 * turbulence at k), lane l's at w[c * ws]; 0 without wind. */
static inline int dist_wind(const Dist *d, Py_ssize_t i, Py_ssize_t k, double *w, Py_ssize_t ws) {
    if (d->fixed_wind == NULL) return 0;
    w[0] = d->turbulent ? d->fixed_wind[2 * k] + d->turbulence[i] : d->fixed_wind[2 * k];
    w[ws] = d->fixed_wind[2 * k + 1];
    return 1;
}

/* Env i at step k + 1 after its period: a stuck flap exactly where it stuck (x at stride xs,
 * the period's round-off off). */
static inline void dist_stuck(const Dist *d, Py_ssize_t i, Py_ssize_t k, double *x,
                              Py_ssize_t xs) {
    if (d->fault == FAULT_STUCK && fault_acts(d, k)) {
        int flap = FLAPS[d->fault_index];
        x[flap * xs] = d->stuck[i];
        x[(flap + 1) * xs] = 0.0;
    }
}

/* Period k of lane l of rockets r flown directly (the servos at `speed` or NULL) from x with
 * the drive and the wind w (or NULL) held, under d's servo rate limit: by the lane's pieces
 * (rate_limited) into out, 0; 1 when there is no limit or no servo meets it (the caller
 * integrates the period directly, direct_period). */
static int lane_rate_limited(const Dist *d, const RocketsObject *r, Py_ssize_t l, Py_ssize_t k,
                             const double *speed, const double *x, const double *drive,
                             double lim, const double *w, double *out) {
    if (!(d->rate_limit > 0.0)) return 1;
    Pieces q;
    pieces_of_lane(&q, r, l, k, speed);
    return rate_limited(&q, x, drive, lim, d->rate_limit, w, out);
}

/* Period p of table t (the fault's from its onset: dist_table) from x with the drive and the
 * wind w (or NULL) held, with d's servo rate limit if any (limited_period by the table's
 * pieces), else advance_one: out (9). 0, or nonzero when t lacks the period's pieces. */
static int dist_table_period(const Dist *d, const TableObject *t, Py_ssize_t p, const double *x,
                             const double *drive, double lim, const double *w, double *out) {
    if (!(d->rate_limit > 0.0)) return advance_one(t, x, drive, p, lim, w, out);
    Pieces q;
    if (t->first != NULL) pieces_of_table(&q, t, p);
    return limited_period(t, p, t->first != NULL ? &q : NULL, x, drive, lim, d->rate_limit, w,
                          out) < 0;
}

/* Env i's period from step k (plant period p of `table`, or with `rockets` period k of its
 * one lane integrated directly, the servos at `speed` or NULL: a weak flap's rockets and a
 * slow servo's speeds from the onset, no fault's table, which Flight_init checks; a rate
 * limit by the lane's pieces, rate_limited, the period direct where no servo meets a limit)
 * with the drives from its flight computer (tests/python_step.py: _advance_disturbed): x (9)
 * updated in place. 0, or -1 with an exception set (a table without the period's pieces). */
static int disturbed_advance(const Dist *d, const TableObject *table,
                             const RocketsObject *rockets, const double *speed, Py_ssize_t i,
                             Py_ssize_t k, Py_ssize_t p, double lim, double flap_drive,
                             double *x, double *drive) {
    actuate(d, i, k, flap_drive, x, 1, drive, 1);
    const TableObject *t = dist_table(d, table, k);
    double w[2], out[NS];
    int windy = dist_wind(d, i, k, w, 1);
    int failed = 0;
    if (rockets != NULL) { /* as a vector env's lane flown directly (batch_direct) */
        int plain = lane_rate_limited(d, rockets, 0, k, speed, x, drive, lim,
                                      windy ? w : NULL, out);
        if (plain) {
            double buf[NS * RUN], wl[2 * RUN];
            npy_int64 ks[1] = {k};
            wl[0] = windy ? w[0] : 0.0, wl[RUN] = windy ? w[1] : 0.0;
            direct_period(rockets, 0, 1, ks, x, 1, drive, 1, windy ? wl : NULL, speed, lim,
                          buf);
            for (int j = 0; j < NS; j++) out[j] = buf[j * RUN];
        }
    } else {
        failed = dist_table_period(d, t, p, x, drive, lim, windy ? w : NULL, out);
    }
    if (failed) {
        PyErr_SetString(PyExc_RuntimeError, "disturbed: the table lacks a period's pieces");
        return -1;
    }
    dist_stuck(d, i, k, out, 1);
    memcpy(x, out, sizeof out);
    return 0;
}

/* The disturbed env i's step from step k (row `row` of the spec's rows, plant period p of
 * its table): the drive from the state as measured, the period (disturbed_advance), the
 * measurement at the step's end, the reward from the true state and the integrals from the
 * measured one, and whether control is lost. x (9) at stride xs, updated in place. 0, or -1
 * with an exception set. */
static int disturbed_step(const Spec *s, const Dist *d, const RocketsObject *rockets,
                          const double *speed, Py_ssize_t i, Py_ssize_t k,
                          Py_ssize_t row, Py_ssize_t p, double *x, Py_ssize_t xs,
                          const double *a, double *e_prev, double *y_prev, double *integral,
                          double *reward, unsigned char *lost) {
    double xm[NS], xl[NS], drive[2];
    sensed_state(d, i, k, x, xs, xm, 1);
    drive_lanes(s, xm, 1, 1, row, a, e_prev, y_prev, drive, 1);
    for (int j = 0; j < NS; j++) xl[j] = x[j * xs];
    if (disturbed_advance(d, s->table, rockets, speed, i, k, p, s->lim, s->flap_drive, xl,
                          drive) < 0)
        return -1;
    for (int j = 0; j < NS; j++) x[j * xs] = xl[j];
    measure(d, i, k, s->info_table[(row + 1) * 6], xl, 1);
    sensed_state(d, i, k + 1, xl, 1, xm, 1);
    reward_lanes(s, xl, 1, 1, row + 1, xm, 1, integral, reward);
    lost_lanes(s, xl, 1, 1, row + 1, lost);
    return 0;
}

/* The continuous lead's step of one env at row `row`, its period's pieces q: the gains
 * K = max_gain (a + 1) / 2 from the actions a, the error at the control instant kept in
 * e_prev, then the period of (x, xi) (lead_period), x at stride xs and the lead networks'
 * states xi (the filter memory y_prev) updated in place. */
static void lead_step(const Spec *s, const Pieces *q, Py_ssize_t row, double *x, Py_ssize_t xs,
                      const double *a, double *e_prev, double *xi) {
    LeadLoop c;
    double z[NA];
    for (int i = 0; i < NS; i++) z[i] = x[i * xs];
    const double *cmd = s->cmd + 2 * row;
    for (int j = 0; j < 2; j++) {
        c.kg[j] = (s->max_gain / 2.0) * (a[j] + 1.0) * s->lead_gain[j];
        c.zp[j] = s->lead_zero[j] - s->lead_pole[j];
        c.pole[j] = s->lead_pole[j];
        c.cmd[j] = cmd[j];
        e_prev[j] = cmd[j] - z[ANGLES[j]];
        z[NS + j] = xi[j];
    }
    lead_period(q, &c, s->lim, z);
    for (int i = 0; i < NS; i++) x[i * xs] = z[i];
    for (int j = 0; j < 2; j++) xi[j] = z[NS + j];
}

/* ---------------------------------------------------------------------------------------- */
/* Flight: the single env's step                                                           */

typedef struct {
    PyObject_HEAD
    Spec spec;
    PyObject *arrays; /* the env's own buffers below, kept alive */
    double *x, *e_prev, *y_prev, *integral, *states;
    Py_ssize_t k, n_steps;
    int warned; /* of a gain-mode action far outside the box */
    Py_ssize_t lost; /* the first step at which control was lost, -1 while it is not */
    RocketsObject *rockets; /* or NULL: the spec's table */
    Dist dist;              /* its disturbances and fault (dist.refs NULL: none) */
    /* a rocket flown directly: a weak flap's rocket from the fault's onset (or NULL), a slow
     * servo's speeds (fault_speed NULL: none) */
    RocketsObject *fault_rockets;
    double fault_speed_d[2];
    const double *fault_speed;
} FlightObject;

static void Flight_dealloc(FlightObject *self) {
    spec_clear(&self->spec);
    dist_clear(&self->dist);
    Py_XDECREF(self->arrays);
    Py_XDECREF(self->rockets);
    Py_XDECREF(self->fault_rockets);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* Whether a Rockets flown directly, `rockets` (or None), fits the fault of `d`: a weak flap
 * needs the faulted rocket's lanes (fault_rockets, as many lanes), a slow servo its speeds.
 * 0, or -1 with ValueError naming `who`. */
static int direct_fault_fits(const Dist *d, PyObject *rockets, PyObject *fault_rockets,
                             const double *speed, const char *who) {
    if (rockets == Py_None) {
        if (fault_rockets != Py_None) {
            PyErr_Format(PyExc_ValueError, "%s: fault_rockets go with rockets", who);
            return -1;
        }
        return 0;
    }
    int weak = d->refs != NULL && d->fault == FAULT_WEAK;
    int slow = d->refs != NULL && d->fault == FAULT_SLOW;
    if (weak != (fault_rockets != Py_None) || slow != (speed != NULL) ||
        (fault_rockets != Py_None &&
         (!PyObject_TypeCheck(fault_rockets, &RocketsType) ||
          ((RocketsObject *)fault_rockets)->arrays == NULL ||
          ((RocketsObject *)fault_rockets)->n != ((RocketsObject *)rockets)->n))) {
        PyErr_Format(PyExc_ValueError, "%s: rockets flown directly take a weak flap's "
                     "fault_rockets (as many lanes) and a slow servo's fault_speed, nothing "
                     "else", who);
        return -1;
    }
    return 0;
}

static int Flight_init(FlightObject *self, PyObject *args, PyObject *kwds) {
    if (self->arrays != NULL) {
        PyErr_SetString(PyExc_TypeError, "a Flight is initialised once");
        return -1;
    }
    static char *kwlist[] = {"spec",      "x",        "e_prev",        "y_prev",
                             "integral",  "states",   "rockets",       "disturbed",
                             "fault_rockets", "fault_speed", NULL};
    PyObject *spec, *x, *ep, *yp, *integ, *states, *rockets = Py_None, *disturbed = Py_None;
    PyObject *fault_rockets = Py_None, *fault_speed = Py_None;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OOOOOO|OOOO", kwlist, &spec, &x, &ep, &yp,
                                     &integ, &states, &rockets, &disturbed, &fault_rockets,
                                     &fault_speed))
        return -1;
    const double *speed = NULL;
    if (speed_arg(fault_speed, self->fault_speed_d, &speed) < 0) return -1;
    if (rockets != Py_None &&
        (!PyObject_TypeCheck(rockets, &RocketsType) ||
         ((RocketsObject *)rockets)->arrays == NULL || ((RocketsObject *)rockets)->n != 1)) {
        PyErr_SetString(PyExc_ValueError, "Flight: rockets must be an initialised Rockets of "
                                          "one lane, or None");
        return -1;
    }
    spec_clear(&self->spec);
    if (spec_parse(&self->spec, spec) < 0) return -1;
    Py_ssize_t rows = self->spec.rows;
    npy_intp d9[1] = {NS}, d2[1] = {2}, dst[2] = {rows, NS};
    self->x = own_data(x, 1, d9, 1, "x");
    self->e_prev = self->x ? own_data(ep, 1, d2, 1, "e_prev") : NULL;
    self->y_prev = self->e_prev ? own_data(yp, 1, d2, 1, "y_prev") : NULL;
    self->integral = self->y_prev ? own_data(integ, 1, d2, 1, "integral") : NULL;
    self->states = self->integral ? own_data(states, 2, dst, 1, "states") : NULL;
    if (self->states == NULL) return -1;
    if (rows < 2 || (rockets == Py_None && (rows - 1 > self->spec.table->n_periods ||
                                             self->spec.table->first == NULL))) {
        PyErr_SetString(PyExc_ValueError,
                        "Flight: the table must hold the flight's periods and their pieces");
        return -1;
    }
    if (dist_parse(&self->dist, disturbed, 1) < 0 ||
        dist_fits(&self->dist, self->spec.table, rows) < 0)
        return -1;
    if (self->spec.lead_continuous && (self->dist.refs != NULL || rockets != Py_None ||
                                       self->spec.table->first == NULL)) {
        PyErr_SetString(PyExc_ValueError, "Flight: a continuous lead flies undisturbed flights "
                                          "by their table, with its pieces");
        return -1;
    }
    if (self->dist.refs != NULL &&
        ((rockets != Py_None && self->dist.fault_table != NULL) ||
         (self->dist.fault_table != NULL && self->dist.fault_table->first == NULL))) {
        PyErr_SetString(PyExc_ValueError, "Flight: a fault's table (with its pieces) goes with "
                                          "a flight flown by its table");
        return -1;
    }
    if (direct_fault_fits(&self->dist, rockets, fault_rockets, speed, "Flight") < 0) return -1;
    PyObject *keep = PyTuple_Pack(5, x, ep, yp, integ, states);
    if (keep == NULL) return -1;
    Py_XSETREF(self->arrays, keep);
    RocketsObject *r = rockets == Py_None ? NULL : (RocketsObject *)rockets;
    Py_XINCREF(r);
    Py_XSETREF(self->rockets, r);
    RocketsObject *f = fault_rockets == Py_None ? NULL : (RocketsObject *)fault_rockets;
    Py_XINCREF(f);
    Py_XSETREF(self->fault_rockets, f);
    self->fault_speed = speed != NULL ? self->fault_speed_d : NULL;
    self->n_steps = rows - 1;
    self->k = 0;
    self->lost = -1;
    return 0;
}

static PyObject *Flight_step(FlightObject *self, PyObject *action) {
    const Spec *s = &self->spec;
    if (self->arrays == NULL) {
        PyErr_SetString(PyExc_ValueError, "the Flight is not initialised");
        return NULL;
    }
    if (self->k >= self->n_steps || (s->terminate_on_loss && self->lost >= 0)) {
        PyErr_SetString(PyExc_RuntimeError, "step() called with no episode running (before "
                                            "reset() or after the episode ended); call reset()");
        return NULL;
    }
    double a[2], drive[2], out[NS];
    int far;
    if (read_actions(s, action, 1, 0, a, &far) < 0) return NULL;
    if (far && s->gain_mode && !self->warned) {
        self->warned = 1;
        if (PyErr_WarnEx(PyExc_UserWarning, RAW_GAIN_WARNING, 1) < 0) return NULL;
    }
    Py_ssize_t k = self->k;
    double *x = self->x, reward, acc[1], xm[NS];
    unsigned char lost;
    if (self->dist.refs != NULL) { /* disturbed: the same as a vector env's env */
        const Dist *d = &self->dist;
        int faulted = fault_acts(d, k); /* a direct rocket's: its faulted rocket, or speeds */
        const RocketsObject *r = faulted && self->fault_rockets ? self->fault_rockets
                                                                : self->rockets;
        if (disturbed_step(s, d, r, faulted ? self->fault_speed : NULL, 0, k, k, k, x, 1, a,
                           self->e_prev, self->y_prev, self->integral, &reward, &lost) < 0)
            return NULL;
        self->k = k = k + 1;
        memcpy(self->states + k * NS, x, NS * sizeof(double));
    } else {
        if (s->lead_continuous) { /* the lead integrated with the plant */
            Pieces q;
            pieces_of_table(&q, s->table, k);
            lead_step(s, &q, k, x, 1, a, self->e_prev, self->y_prev);
        } else {
            drive_lanes(s, x, 1, 1, k, a, self->e_prev, self->y_prev, drive, 1);
        }
        if (s->lead_continuous) {
            memcpy(out, x, sizeof out);
        } else if (self->rockets != NULL) { /* integrated directly, as a vector env's lane */
            double buf[NS * RUN];
            npy_int64 ks[1] = {k};
            direct_period(self->rockets, 0, 1, ks, x, 1, drive, 1, NULL, NULL, s->lim, buf);
            for (int j = 0; j < NS; j++) out[j] = buf[j * RUN];
        } else {
            advance_one(s->table, x, drive, k, s->lim, NULL, out); /* it holds the pieces */
        }
        memcpy(x, out, sizeof out);
        self->k = k = k + 1;
        memcpy(self->states + k * NS, x, sizeof out);
        reward_lanes(s, x, 1, 1, k, x, 1, self->integral, &reward);
        lost_lanes(s, x, 1, 1, k, &lost);
    }
    if (lost && self->lost < 0) self->lost = k;
    int terminated = k >= self->n_steps || (lost && s->terminate_on_loss);
    npy_intp n = s->n_obs + (s->error_integral ? 2 : 0);
    PyArrayObject *obs = (PyArrayObject *)PyArray_SimpleNew(1, &n, NPY_FLOAT32);
    PyObject *info = obs ? PyDict_New() : NULL;
    if (info == NULL) {
        Py_XDECREF(obs);
        return NULL;
    }
    sensed_state(&self->dist, 0, k, x, 1, xm, 1); /* x itself without sensor errors */
    observation_lanes(s, xm, 1, 1, k, self->integral, (float *)PyArray_DATA(obs), acc);
    double v[10], *cols[10];
    for (int i = 0; i < 10; i++) cols[i] = v + i;
    info_lanes(s, x, 1, 1, k, cols);
    for (int i = 0; i < 10; i++) {
        PyObject *f = PyFloat_FromDouble(v[i]);
        if (f == NULL || PyDict_SetItem(info, PyTuple_GET_ITEM(s->keys, i), f) < 0) {
            Py_XDECREF(f);
            Py_DECREF(obs);
            Py_DECREF(info);
            return NULL;
        }
        Py_DECREF(f);
    }
    return Py_BuildValue("(NdOON)", obs, reward, terminated ? Py_True : Py_False, Py_False,
                         info);
}

static PyObject *Flight_get_k(FlightObject *self, void *closure) {
    return PyLong_FromSsize_t(self->k);
}

static int Flight_set_k(FlightObject *self, PyObject *value, void *closure) {
    if (value == NULL) {
        PyErr_SetString(PyExc_AttributeError, "k cannot be deleted");
        return -1;
    }
    Py_ssize_t k = PyNumber_AsSsize_t(value, PyExc_OverflowError);
    if (k == -1 && PyErr_Occurred()) return -1;
    if (k < 0 || k > self->n_steps) {
        PyErr_Format(PyExc_ValueError, "k=%zd outside 0..%zd", k, self->n_steps);
        return -1;
    }
    self->k = k;
    return 0;
}

static PyObject *Flight_get_lost(FlightObject *self, void *closure) {
    return PyLong_FromSsize_t(self->lost);
}

static int Flight_set_lost(FlightObject *self, PyObject *value, void *closure) {
    if (value == NULL) {
        PyErr_SetString(PyExc_AttributeError, "lost cannot be deleted");
        return -1;
    }
    Py_ssize_t lost = PyNumber_AsSsize_t(value, PyExc_OverflowError);
    if (lost == -1 && PyErr_Occurred()) return -1;
    if (lost < -1 || lost > self->n_steps) {
        PyErr_Format(PyExc_ValueError, "lost=%zd outside -1..%zd", lost, self->n_steps);
        return -1;
    }
    self->lost = lost;
    return 0;
}

static PyGetSetDef Flight_getset[] = {
    {"k", (getter)Flight_get_k, (setter)Flight_set_k, "the control step reached", NULL},
    {"lost", (getter)Flight_get_lost, (setter)Flight_set_lost,
     "the first step at which control was lost, -1 while it is not", NULL},
    {NULL, NULL, NULL, NULL, NULL}};

static PyMethodDef Flight_methods[] = {
    {"step", (PyCFunction)Flight_step, METH_O,
     "step(action)\n--\n\nThe env's step for the nominal flight: "
     "(observation, reward, terminated, False, info)."},
    {NULL, NULL, 0, NULL}};

static PyTypeObject FlightType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "rocket_env._kernel.Flight",
    .tp_doc = PyDoc_STR("One flight's state and step for the nominal single env "
                        "(rocket_env.env.RocketAttitudeEnv builds it)."),
    .tp_basicsize = sizeof(FlightObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Flight_init,
    .tp_dealloc = (destructor)Flight_dealloc,
    .tp_methods = Flight_methods,
    .tp_getset = Flight_getset,
};

/* ---------------------------------------------------------------------------------------- */
/* Batch: the vector env's step                                                             */

/* Pieces made from a rocket, kept per plant period p of a table (block[p]: the slot, step and
 * count they were made for, then h, A at the stages, phi and gamma of each piece; NULL until
 * made). */
typedef struct {
    double **block;
    Py_ssize_t n;
} PieceCache;
#define KEPT_HEADER 3 /* a block's slot, step and count */

/* The vector env's budget for the pieces a batch keeps (beyond it they are made each time). */
#define KEPT_PIECES_BYTES ((size_t)256 << 20)

static void cache_clear(PieceCache *c) {
    for (Py_ssize_t p = 0; c->block != NULL && p < c->n; p++) PyMem_Free(c->block[p]);
    PyMem_Free(c->block);
    c->block = NULL, c->n = 0;
}

typedef struct {
    PyObject_HEAD
    Spec spec;
    PyObject *arrays;
    /* env i's rocket in lane i, for a period the table holds only the composed map of
     * (stack_period), or NULL; the fault's rockets and servo speed (fault_speed NULL: the
     * nominal servos) for a period of the fault's table */
    RocketsObject *slots, *fault_slots;
    double fault_speed_d[2];
    const double *fault_speed;
    double *x, *e_prev, *y_prev, *integral;
    npy_int64 *k, *steps; /* each env's control step, and steps since its reset */
    npy_int64 *lost;      /* per env: the first step it lost control at, -1 (NULL: not kept) */
    const npy_int64 *rows, *periods; /* per env: first row of its tables, first plant period */
    const npy_int64 *n_steps;        /* per env: its flight's steps (NULL: the spec's) */
    const npy_int64 *slot; /* per env: its lane of slots and fault_slots (NULL: lane i) */
    /* with keep_pieces > 0: the pieces made from the slots' rockets, kept per plant period of
     * the spec's table (kept[0]) and of the fault's (kept[1]), kept_bytes of them in all, at
     * most keep_pieces */
    Py_ssize_t keep_pieces;
    size_t kept_bytes;
    PieceCache kept[2];
    Py_ssize_t n, max_steps;         /* max_steps < 0: no truncation */
    int warned;                      /* of a gain-mode action far outside the box */
    RocketsObject *rockets; /* or NULL; env i is its lane i when direct[i], else the table's */
    const npy_bool *direct;
    /* with rockets: a weak flap's rockets, lane i env i's faulted one (or NULL); a slow
     * servo's speeds are fault_speed's */
    RocketsObject *fault_rockets;
    Dist dist; /* the envs' disturbances and fault (dist.refs NULL: none) */
} BatchObject;

static void Batch_dealloc(BatchObject *self) {
    cache_clear(&self->kept[0]);
    cache_clear(&self->kept[1]);
    spec_clear(&self->spec);
    dist_clear(&self->dist);
    Py_XDECREF(self->arrays);
    Py_XDECREF(self->slots);
    Py_XDECREF(self->fault_slots);
    Py_XDECREF(self->rockets);
    Py_XDECREF(self->fault_rockets);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int Batch_init(BatchObject *self, PyObject *args, PyObject *kwds) {
    if (self->arrays != NULL) {
        PyErr_SetString(PyExc_TypeError, "a Batch is initialised once");
        return -1;
    }
    static char *kwlist[] = {"spec",     "x",        "k",         "steps", "e_prev",
                             "y_prev",   "integral", "max_steps", "rows",  "periods",
                             "n_steps",  "slots",    "lost",      "rockets", "direct",
                             "disturbed", "fault_slots", "fault_speed", "slot", "keep_pieces",
                             "fault_rockets", NULL};
    PyObject *spec, *x, *k, *steps, *ep, *yp, *integ, *rows = Py_None, *periods = Py_None,
                                                       *n_steps = Py_None, *slots = Py_None,
                                                       *lost = Py_None, *rockets = Py_None,
                                                       *direct = Py_None, *disturbed = Py_None,
                                                       *fault_slots = Py_None,
                                                       *fault_speed = Py_None,
                                                       *slot = Py_None,
                                                       *fault_rockets = Py_None;
    Py_ssize_t max_steps;
    Py_ssize_t keep_pieces = 0;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OOOOOOOn|OOOOOOOOOOOnO", kwlist,
                                     &spec, &x, &k, &steps, &ep, &yp, &integ, &max_steps, &rows,
                                     &periods, &n_steps, &slots, &lost, &rockets, &direct,
                                     &disturbed, &fault_slots, &fault_speed, &slot, &keep_pieces,
                                     &fault_rockets))
        return -1;
    spec_clear(&self->spec);
    if (spec_parse(&self->spec, spec) < 0) return -1;
    npy_intp d9[2] = {NS, -1}; /* state-major: state s of env i at x[s, i] */
    self->x = own_data(x, 2, d9, 1, "x");
    if (self->x == NULL) return -1;
    Py_ssize_t n = PyArray_DIM((PyArrayObject *)x, 1);
    npy_intp d2[2] = {n, 2};
    self->e_prev = own_data(ep, 2, d2, 1, "e_prev");
    self->y_prev = self->e_prev ? own_data(yp, 2, d2, 1, "y_prev") : NULL;
    self->integral = self->y_prev ? own_data(integ, 2, d2, 1, "integral") : NULL;
    if (self->integral == NULL) return -1;
    PyObject *ints[7] = {k, steps, rows, periods, n_steps, lost, slot};
    const char *names[7] = {"k", "steps", "rows", "periods", "n_steps", "lost", "slot"};
    npy_int64 *data[7] = {NULL, NULL, NULL, NULL, NULL, NULL, NULL};
    for (int i = 0; i < 7; i++) {
        if (ints[i] == Py_None && i > 1) continue;
        PyArrayObject *a = (PyArrayObject *)ints[i];
        if (!PyArray_Check(ints[i]) || PyArray_TYPE(a) != NPY_INT64 || PyArray_NDIM(a) != 1 ||
            PyArray_DIM(a, 0) != n || !PyArray_IS_C_CONTIGUOUS(a) || !PyArray_ISWRITEABLE(a)) {
            PyErr_Format(PyExc_ValueError, "%s must be a writeable int64 array of shape (n,)",
                         names[i]);
            return -1;
        }
        data[i] = (npy_int64 *)PyArray_DATA(a);
    }
    /* env i's lane of slots (and fault_slots): slot[i], or i */
    Py_ssize_t n_slots = n; /* the slots: 0..max(slot) */
    if (data[6] != NULL) {
        if (data[2] == NULL || data[3] == NULL) {
            PyErr_SetString(PyExc_ValueError, "slot needs rows and periods");
            return -1;
        }
        n_slots = 0;
        for (Py_ssize_t i = 0; i < n; i++) {
            if (data[6][i] < 0 || data[6][i] >= n) { /* envs share slots: at most n of them */
                PyErr_Format(PyExc_ValueError, "slot[%zd] = %lld is not in 0..%zd", i,
                             (long long)data[6][i], n - 1);
                return -1;
            }
            n_slots = data[6][i] >= n_slots ? (Py_ssize_t)data[6][i] + 1 : n_slots;
        }
    }
    PyObject *lanes_of[2] = {slots, fault_slots};
    for (int q = 0; q < 2; q++)
        if (lanes_of[q] != Py_None &&
            (!PyObject_TypeCheck(lanes_of[q], &RocketsType) ||
             ((RocketsObject *)lanes_of[q])->arrays == NULL ||
             ((RocketsObject *)lanes_of[q])->n != n_slots)) {
            PyErr_Format(PyExc_ValueError, "%s must be a Rockets of %zd lanes (a lane per %s) "
                         "or None", q ? "fault_slots" : "slots", n_slots,
                         data[6] != NULL ? "slot" : "env");
            return -1;
        }
    const double *speed = NULL;
    if (speed_arg(fault_speed, self->fault_speed_d, &speed) < 0) return -1;
    const npy_bool *direct_d = NULL;
    if (rockets != Py_None) {
        PyArrayObject *dm = (PyArrayObject *)direct;
        if (!PyObject_TypeCheck(rockets, &RocketsType) ||
            ((RocketsObject *)rockets)->arrays == NULL || ((RocketsObject *)rockets)->n != n ||
            !PyArray_Check(direct) || PyArray_TYPE(dm) != NPY_BOOL || PyArray_NDIM(dm) != 1 ||
            PyArray_DIM(dm, 0) != n || !PyArray_IS_C_CONTIGUOUS(dm) || data[2] == NULL ||
            data[4] == NULL) {
            PyErr_SetString(PyExc_ValueError, "rockets must be a Rockets of n lanes, with direct "
                                              "a bool array (n,), rows and n_steps");
            return -1;
        }
        direct_d = (const npy_bool *)PyArray_DATA(dm);
    }
    /* each env's rows: the spec's, or (with rows) its slot's share of them */
    Py_ssize_t width = data[2] != NULL ? self->spec.rows / n_slots : self->spec.rows;
    if (dist_parse(&self->dist, disturbed, n) < 0 ||
        dist_fits(&self->dist, self->spec.table, width) < 0)
        return -1;
    if (self->spec.lead_continuous &&
        (self->dist.refs != NULL || rockets != Py_None ||
         (self->spec.table->first == NULL && slots == Py_None))) {
        PyErr_SetString(PyExc_ValueError, "Batch: a continuous lead flies undisturbed flights "
                                          "by the spec's table, with its pieces or its envs' "
                                          "rockets (slots)");
        return -1;
    }
    if (self->dist.refs != NULL && self->dist.fault_table != NULL &&
        self->dist.fault_table->first == NULL && (fault_slots == Py_None || rockets != Py_None)) {
        PyErr_SetString(PyExc_ValueError, "Batch: a fault's table without its pieces only with "
                                          "its rockets (fault_slots)");
        return -1;
    }
    if (direct_fault_fits(&self->dist, rockets, fault_rockets, rockets != Py_None ? speed : NULL,
                          "Batch") < 0)
        return -1;
    PyObject *keep = PyTuple_Pack(12, x, k, steps, ep, yp, integ, rows, periods, n_steps, lost,
                                   direct, slot);
    if (keep == NULL) return -1;
    RocketsObject *r = rockets == Py_None ? NULL : (RocketsObject *)rockets;
    Py_XINCREF(r);
    Py_XSETREF(self->rockets, r);
    RocketsObject *fr = fault_rockets == Py_None ? NULL : (RocketsObject *)fault_rockets;
    Py_XINCREF(fr);
    Py_XSETREF(self->fault_rockets, fr);
    self->direct = direct_d;
    Py_XSETREF(self->arrays, keep);
    RocketsObject *own[2] = {NULL, NULL};
    for (int q = 0; q < 2; q++) {
        own[q] = lanes_of[q] == Py_None ? NULL : (RocketsObject *)lanes_of[q];
        Py_XINCREF(own[q]);
    }
    Py_XSETREF(self->slots, own[0]);
    Py_XSETREF(self->fault_slots, own[1]);
    self->fault_speed = speed != NULL ? self->fault_speed_d : NULL;
    self->k = data[0];
    self->steps = data[1];
    self->rows = data[2];
    self->periods = data[3];
    self->n_steps = data[4];
    self->lost = data[5];
    self->slot = data[6];
    if (keep_pieces < 0) {
        PyErr_SetString(PyExc_ValueError, "keep_pieces (bytes) must be >= 0");
        return -1;
    }
    self->keep_pieces = keep_pieces;
    self->kept_bytes = 0;
    const TableObject *tables[2] = {self->spec.table, self->dist.fault_table};
    for (int q = 0; q < 2; q++) {
        cache_clear(&self->kept[q]);
        if (!keep_pieces || tables[q] == NULL || tables[q]->first != NULL) continue;
        self->kept[q].block = PyMem_Calloc(tables[q]->n_periods, sizeof(double *));
        if (self->kept[q].block == NULL) {
            PyErr_NoMemory();
            return -1;
        }
        self->kept[q].n = tables[q]->n_periods;
    }
    self->max_steps = max_steps;
    self->n = n;
    return 0;
}

/* Row of env i at its step (its control sample in the spec's tables), and plant period. */
static inline Py_ssize_t batch_row(const BatchObject *b, Py_ssize_t i) {
    return (b->rows ? b->rows[i] : 0) + b->k[i];
}

static inline Py_ssize_t batch_period(const BatchObject *b, Py_ssize_t i) {
    return (b->periods ? b->periods[i] : 0) + b->k[i];
}

/* Env i's lane of the slots' rockets. */
static inline Py_ssize_t batch_slot(const BatchObject *b, Py_ssize_t i) {
    return b->slot ? (Py_ssize_t)b->slot[i] : i;
}

/* The length of the run from env i: the envs after it at its row (and, with `period`, its
 * plant period, all live). */
static Py_ssize_t run_length(const BatchObject *b, Py_ssize_t i, const npy_bool *live,
                             int period) {
    Py_ssize_t end = b->n - i < RUN ? b->n : i + RUN, j = i + 1;
    const npy_int64 *k = b->k;
    if (b->rows == NULL && (b->periods == NULL || !period)) { /* the row (and period): k */
        if (period && live != NULL)
            while (j < end && k[j] == k[i] && live[j]) j++;
        else
            while (j < end && k[j] == k[i]) j++;
        return j - i;
    }
    Py_ssize_t row = batch_row(b, i), p = batch_period(b, i), slot = batch_slot(b, i);
    while (j < end && batch_row(b, j) == row &&
           (!period || ((live == NULL || live[j]) && batch_period(b, j) == p &&
                        batch_slot(b, j) == slot)))
        j++;
    return j - i;
}


/* The observations (n, obs) and the info's 10 columns at every env's step; NULL on error. */
VECTOR_CLONES
static PyObject *batch_observe(BatchObject *self, PyArrayObject **obs_out) {
    const Spec *s = &self->spec;
    Py_ssize_t n = self->n;
    npy_intp od[2] = {n, s->n_obs + (s->error_integral ? 2 : 0)}, vd[1] = {n};
    PyArrayObject *obs = (PyArrayObject *)PyArray_SimpleNew(2, od, NPY_FLOAT32);
    PyObject *values = obs ? PyTuple_New(10) : NULL;
    if (values == NULL) goto fail;
    double *cols[10], acc[RUN];
    for (int j = 0; j < 10; j++) {
        PyObject *col = PyArray_SimpleNew(1, vd, NPY_DOUBLE);
        if (col == NULL) goto fail;
        PyTuple_SET_ITEM(values, j, col);
        cols[j] = (double *)PyArray_DATA((PyArrayObject *)col);
    }
    float *o = (float *)PyArray_DATA(obs);
    for (Py_ssize_t i = 0; i < n;) {
        Py_ssize_t row = batch_row(self, i), m = run_length(self, i, NULL, 0);
        if (row < 0 || row >= s->rows) {
            PyErr_Format(PyExc_IndexError, "env %zd is past its flight's tables", i);
            goto fail;
        }
        const double *x = self->x + i;
        double *at[10];
        for (int j = 0; j < 10; j++) at[j] = cols[j] + i;
        if (self->dist.meas != NULL) { /* the observations see the states as measured */
            double xm[NS * RUN];
            for (Py_ssize_t l = 0; l < m; l++)
                sensed_state(&self->dist, i + l, self->k[i + l], x + l, n, xm + l, RUN);
            observation_lanes(s, xm, RUN, m, row, self->integral + 2 * i, o + i * od[1], acc);
        } else {
            observation_lanes(s, x, n, m, row, self->integral + 2 * i, o + i * od[1], acc);
        }
        info_lanes(s, x, n, m, row, at);
        i += m;
    }
    *obs_out = obs;
    return values;
fail:
    Py_XDECREF(obs);
    Py_XDECREF(values);
    return NULL;
}

/* The pieces of plant period p of the spec's table (faulted 0) or the fault's (1), step k of
 * slot `slot` of rockets r with the servos' `speed`: made from the rocket (pieces_of_lane)
 * and, with keep_pieces, kept for the next time (up to keep_pieces bytes for the batch), each
 * piece's A at its stages and its maps made once (lane_piece, piece_maps: the same bits). A
 * kept block is used only for the slot, step and count it was made for. */
static void batch_pieces(BatchObject *b, int faulted, const RocketsObject *r, Py_ssize_t slot,
                         Py_ssize_t k, Py_ssize_t p, const double *speed, Pieces *q) {
    pieces_of_lane(q, r, slot, k, speed);
    PieceCache *c = &b->kept[faulted];
    if (c->block == NULL || p < 0 || p >= c->n) return;
    Py_ssize_t count = q->count;
    double *block = c->block[p];
    if (block == NULL) {
        size_t bytes = (KEPT_HEADER + (size_t)count * (1 + 4 * NN + 2 * NS)) * sizeof(double);
        if (b->kept_bytes + bytes > (size_t)b->keep_pieces ||
            (block = PyMem_Malloc(bytes)) == NULL)
            return; /* made each time */
        block[0] = (double)slot, block[1] = (double)k, block[2] = (double)count;
        double *h = block + KEPT_HEADER, *a = h + count, *phi = a + count * 3 * NN;
        double *g = phi + count * NN;
        for (Py_ssize_t j = 0; j < count; j++) {
            h[j] = lane_piece(r, slot, q->edges[j], q->edges[j + 1], speed, a + j * 3 * NN);
            piece_maps(a + j * 3 * NN, h[j], phi + j * NN, g + j * 2 * NS);
        }
        c->block[p] = block;
        b->kept_bytes += bytes;
    } else if (block[0] != (double)slot || block[1] != (double)k || block[2] != (double)count) {
        return; /* made for another: made again (the vector env's periods never share) */
    }
    q->h = block + KEPT_HEADER;
    q->a = q->h + count;
    q->phi = q->a + count * 3 * NN;
    q->gamma = q->phi + count * NN;
}

/* The pieces of a run's period (its envs at plant period `period` of table t, step k0, all
 * in the slot of env i): the table's, or made from the slot's rocket (batch_pieces), made at
 * the first call (*made); NULL when t holds none and there are no rockets. */
static const Pieces *run_pieces(BatchObject *b, const TableObject *t, Py_ssize_t i,
                                Py_ssize_t k0, Py_ssize_t period, Pieces *q, int *made) {
    const int faulted = t != b->spec.table;
    const RocketsObject *own = faulted ? b->fault_slots : b->slots;
    if (t->first == NULL && own == NULL) return NULL;
    if (!*made) {
        if (t->first != NULL)
            pieces_of_table(q, t, period);
        else
            batch_pieces(b, faulted, own, batch_slot(b, i), k0, period,
                         faulted ? b->fault_speed : NULL, q);
        *made = 1;
    }
    return q;
}

/* One control period of the run of m envs from env i (at one row and plant period, all
 * live), advance_one's paths lane by lane: their drives; where the table's period is one map,
 * that map for the lanes whose flaps are clear or held still (period_map_lanes), the other
 * lanes gathered and integrated piece by piece (pieces_lanes); a period of pieces, piece by
 * piece in every lane. A lane the table cannot step (a table of maps only, or maps that
 * couple roll and pitch) goes on its own through advance_one, or stack_period by its
 * rocket. Then the rewards and the ends. Disturbed envs (disturbed_step's parts, lane by lane): the
 * drives from the states as measured, actuated; the fault's table from its onset; the
 * lanes' wind in the composed map, a lane that needs pieces with the wind on its own
 * (advance_one); with a rate limit, every lane on its own (limited_period); then a stuck flap
 * put back, the measurements, and the integrals from the measured states. 0, or -1 with an
 * exception set (a period no table or rocket holds the pieces of). */
VECTOR_CLONES
static int batch_run(BatchObject *self, Py_ssize_t i, Py_ssize_t m, const double *a,
                     double *rw, npy_bool *te, npy_bool *tr) {
    if (m < 1 || m > RUN) { /* run_length's runs (and the lane buffers' room) */
        PyErr_SetString(PyExc_SystemError, "Batch: a run of 1 to RUN envs");
        return -1;
    }
    const Spec *s = &self->spec;
    const Dist *dist = &self->dist;
    const int disturbed = dist->refs != NULL;
    const TableObject *t = s->table;
    Py_ssize_t n = self->n, row = batch_row(self, i), period = batch_period(self, i);
    Py_ssize_t k0 = self->k[i]; /* every lane's step (the run's row) */
    double *x = self->x + i, lim = s->lim;
    double drive[2 * RUN], out[NS * RUN], other[NS * RUN], xm[NS * RUN], w[2 * RUN];
    const double *gw = NULL;
    unsigned char done[RUN]; /* lanes whose period is in `out` */
    Pieces pieces_made; /* the run's pieces, made when a lane needs them (run_pieces) */
    int made = 0;
    if (s->lead_continuous) { /* lane by lane, the lead integrated with the plant */
        /* the table's pieces, or the envs' rocket's (Batch_init: one or the other) */
        const Pieces *q = run_pieces(self, t, i, k0, period, &pieces_made, &made);
        for (Py_ssize_t l = 0; l < m; l++)
            lead_step(s, q, row, x + l, n, a + 2 * l, self->e_prev + 2 * (i + l),
                      self->y_prev + 2 * (i + l));
        for (Py_ssize_t l = 0; l < m; l++)
            for (int j = 0; j < NS; j++) out[j * RUN + l] = x[j * n + l];
        for (Py_ssize_t l = 0; l < m; l++) done[l] = 1;
    } else if (disturbed) {
        for (Py_ssize_t l = 0; l < m; l++) sensed_state(dist, i + l, k0, x + l, n, xm + l, RUN);
        drive_lanes(s, xm, RUN, m, row, a, self->e_prev + 2 * i, self->y_prev + 2 * i, drive,
                    RUN);
        for (Py_ssize_t l = 0; l < m; l++)
            actuate(dist, i + l, k0, s->flap_drive, x + l, n, drive + l, RUN);
        t = dist_table(dist, t, k0);
        for (Py_ssize_t l = 0; l < m; l++)
            if (dist_wind(dist, i + l, k0, w + l, RUN)) gw = t->gamma_w + period * 2 * NS;
    } else {
        drive_lanes(s, x, n, m, row, a, self->e_prev + 2 * i, self->y_prev + 2 * i, drive, RUN);
    }
    /* lanes piece by piece together, without wind: by the table's pieces (blocked maps), or
     * those of the envs' rocket (one slot: the run's envs are at one plant period) */
    const RocketsObject *own = t != s->table ? self->fault_slots : self->slots;
    int pieces = gw == NULL && ((t->first != NULL && t->pieces_blocked) ||
                                (t->first == NULL && own != NULL));
    if (s->lead_continuous) {
        /* done above */
    } else if (disturbed && dist->rate_limit > 0.0) {
        memset(done, 0, m);
    } else if (t->uniform[period] && t->blocked) {
        period_map_lanes(t, period, x, n, drive, RUN, m, lim, gw, w, RUN, out, RUN, done);
        Py_ssize_t idx[RUN], nq = 0; /* the other lanes, piece by piece */
        for (Py_ssize_t l = 0; l < m && pieces; l++)
            if (!done[l]) idx[nq++] = l;
        if (nq > 0) {
            double xq[NS * RUN], dq[2 * RUN], oq[NS * RUN];
            for (Py_ssize_t p = 0; p < nq; p++) {
                for (int j = 0; j < NS; j++) xq[j * RUN + p] = x[j * n + idx[p]];
                dq[p] = drive[idx[p]];
                dq[RUN + p] = drive[RUN + idx[p]];
            }
            pieces_lanes(run_pieces(self, t, i, k0, period, &pieces_made, &made), xq, RUN, dq,
                         RUN, nq, lim, oq, other);
            for (Py_ssize_t p = 0; p < nq; p++) {
                for (int j = 0; j < NS; j++) out[j * RUN + idx[p]] = oq[j * RUN + p];
                done[idx[p]] = 1;
            }
        }
    } else if (!t->uniform[period] && pieces) {
        pieces_lanes(run_pieces(self, t, i, k0, period, &pieces_made, &made), x, n, drive, RUN,
                     m, lim, out, other);
        memset(done, 1, m);
    } else {
        memset(done, 0, m);
    }
    for (Py_ssize_t l = 0; l < m; l++) { /* the rest on their own */
        if (done[l]) continue;
        double xl[NS], dl[2] = {drive[l], drive[RUN + l]}, ol[NS];
        double wl[2] = {w[l], w[RUN + l]}, *wp = gw != NULL ? wl : NULL;
        for (int j = 0; j < NS; j++) xl[j] = x[j * n + l];
        const Pieces *q = NULL; /* the period's pieces, the table's or the envs' rocket's */
        if (disturbed && dist->rate_limit > 0.0) {
            q = run_pieces(self, t, i, k0, period, &pieces_made, &made);
            if (limited_period(t, period, q, xl, dl, lim, dist->rate_limit, wp, ol) < 0) {
                PyErr_SetString(PyExc_RuntimeError, "Batch: a period needs pieces; no rockets");
                return -1;
            }
        } else if (advance_one(t, xl, dl, period, lim, wp, ol)) {
            q = run_pieces(self, t, i, k0, period, &pieces_made, &made);
            if (q == NULL) {
                PyErr_SetString(PyExc_RuntimeError, "Batch: a period needs pieces; no rockets");
                return -1;
            }
            stack_period(q, xl, dl, lim, wp, ol);
        }
        for (int j = 0; j < NS; j++) out[j * RUN + l] = ol[j];
    }
    if (disturbed)
        for (Py_ssize_t l = 0; l < m; l++) dist_stuck(dist, i + l, k0, out + l, RUN);
    for (int j = 0; j < NS; j++) memcpy(x + j * n, out + j * RUN, m * sizeof(double));
    if (disturbed) { /* the step's measurements, and the integrals of the measured errors */
        double t_next = s->info_table[(row + 1) * 6];
        for (Py_ssize_t l = 0; l < m; l++) {
            measure(dist, i + l, k0, t_next, x + l, n);
            sensed_state(dist, i + l, k0 + 1, x + l, n, xm + l, RUN);
        }
        reward_lanes(s, x, n, m, row + 1, xm, RUN, self->integral + 2 * i, rw);
    } else {
        reward_lanes(s, x, n, m, row + 1, x, n, self->integral + 2 * i, rw);
    }
    unsigned char lost[RUN];
    lost_lanes(s, x, n, m, row + 1, lost);
    npy_int64 *restrict k = self->k + i, *restrict steps = self->steps + i;
    npy_int64 *restrict first = self->lost ? self->lost + i : NULL;
    const npy_int64 *last = self->n_steps ? self->n_steps + i : NULL, end = s->rows - 1;
    const npy_int64 max_steps = self->max_steps;
    const int stop = s->terminate_on_loss;
    for (Py_ssize_t l = 0; l < m; l++) {
        k[l] += 1;
        steps[l] += 1;
        if (first && lost[l] && first[l] < 0) first[l] = k[l];
        te[l] = k[l] >= (last ? last[l] : end) || (stop && lost[l]);
        tr[l] = max_steps >= 0 && steps[l] >= max_steps;
    }
    return 0;
}

/* The lanes `lanes` (m of them, lane j at period ks[j]) of `r` gathered into `g`, lane j of
 * g being lane lanes[j] of r: their constants, and the profile rows each one's period reads
 * (its grid intervals, one more each side: `span` rows from row0[j]) into `buf` (room for
 * (N_CONSTS + 2 * span) * m). */
static void gather_lanes(const RocketsObject *r, const Py_ssize_t *lanes, Py_ssize_t m,
                         const npy_int64 *ks, Py_ssize_t span, double *buf, npy_int64 *n_grid,
                         npy_int64 *row0, RocketsObject *g) {
    double *c = buf, *vel = c + N_CONSTS * m, *slope = vel + span * m;
    for (int q = 0; q < N_CONSTS; q++)
        for (Py_ssize_t j = 0; j < m; j++) c[q * m + j] = r->c[q * r->n + lanes[j]];
    for (Py_ssize_t j = 0; j < m; j++) {
        Py_ssize_t lo = grid_index((double)ks[j] * r->period, r->dt) - 1;
        lo = lo < 0 ? 0 : lo;
        Py_ssize_t hi = lo + span < r->rows ? lo + span : r->rows;
        for (Py_ssize_t row = lo; row < hi; row++) {
            vel[(row - lo) * m + j] = r->vel[row * r->rs + lanes[j] * r->ls];
            slope[(row - lo) * m + j] = r->slope[row * r->rs + lanes[j] * r->ls];
        }
        for (Py_ssize_t row = hi; row < lo + span; row++)
            vel[(row - lo) * m + j] = slope[(row - lo) * m + j] = 0.0;
        n_grid[j] = r->n_grid[lanes[j]];
        row0[j] = lo;
    }
    *g = *r;
    g->arrays = NULL;
    g->c = c, g->vel = vel, g->slope = slope, g->n_grid = n_grid, g->row0 = row0;
    g->n = m, g->rows = span, g->rs = m, g->ls = 1;
}

/* One control period of every live env of a batch with rockets flown directly: the envs
 * whose rockets are flown directly (direct[i]) in runs of RUN in the order of their steps,
 * gathered (gather_lanes), their periods by direct_period (each lane what it is alone); the
 * others, env by env, by the table. The drives, rewards and ends env by env (each env has its
 * own rows). Disturbed envs as disturbed_step flies them: the drives from the states as
 * measured, actuated, the wind held over the period, a weak flap's rockets (fault_rockets)
 * or a slow servo's speeds (fault_speed) from the onset (a run split there; the envs by the
 * table by the fault's table), a servo rate limit lane by lane by the lane's pieces (the
 * lanes past no limit directly, together), then a stuck flap put
 * back, the measurements and the integrals from the measured states. 0, or -1 with an
 * exception set (MemoryError, or a table that lacks a period's pieces). */
VECTOR_CLONES
static int batch_direct(BatchObject *self, const double *a, const npy_bool *live, double *rw,
                        npy_bool *te, npy_bool *tr) {
    const Spec *s = &self->spec;
    const TableObject *t = s->table;
    const RocketsObject *r = self->rockets;
    const Dist *dist = &self->dist;
    const int disturbed = dist->refs != NULL;
    int windy = 0;
    Py_ssize_t n = self->n, kmax = 0, count = 0;
    double lim = s->lim;
    npy_int64 *k = self->k, *steps = self->steps;
    const npy_int64 max_steps = self->max_steps;
    for (Py_ssize_t i = 0; i < n; i++)
        if ((live == NULL || live[i]) && self->direct[i] && k[i] > kmax) kmax = k[i];
    /* the rows a period's stages read: its grid intervals and one more each side */
    Py_ssize_t span = (Py_ssize_t)(r->period / r->dt) + 4;
    Py_ssize_t *order = PyMem_Malloc((n + kmax + 2) * sizeof(Py_ssize_t));
    double *drive = PyMem_Malloc(4 * n * sizeof(double)), *wind = drive + 2 * n;
    double *buf = PyMem_Malloc((N_CONSTS + 2 * span) * RUN * sizeof(double));
    if (order == NULL || drive == NULL || buf == NULL) {
        PyMem_Free(order);
        PyMem_Free(drive);
        PyMem_Free(buf);
        PyErr_NoMemory();
        return -1;
    }
    Py_ssize_t *first = order + n; /* counting sort of the direct envs by step */
    memset(first, 0, (kmax + 2) * sizeof(Py_ssize_t));
    for (Py_ssize_t i = 0; i < n; i++) {
        if (live != NULL && !live[i]) continue;
        double xm[NS];
        if (disturbed) sensed_state(dist, i, k[i], self->x + i, n, xm, 1);
        drive_lanes(s, disturbed ? xm : self->x + i, disturbed ? 1 : n, 1, batch_row(self, i),
                    a + 2 * i, self->e_prev + 2 * i, self->y_prev + 2 * i, drive + i, n);
        if (disturbed) {
            actuate(dist, i, k[i], s->flap_drive, self->x + i, n, drive + i, n);
            windy |= dist_wind(dist, i, k[i], wind + i, n);
        }
        if (self->direct[i]) first[k[i] + 1]++, count++;
    }
    for (Py_ssize_t q = 0; q <= kmax; q++) first[q + 1] += first[q];
    for (Py_ssize_t i = 0; i < n; i++)
        if ((live == NULL || live[i]) && self->direct[i]) order[first[k[i]]++] = i;
    double xg[NS * RUN], dg[2 * RUN], wg[2 * RUN], out[NS * RUN];
    npy_int64 n_grid[RUN], row0[RUN], ks[RUN];
    RocketsObject g;
    for (Py_ssize_t p = 0; p < count;) { /* up to RUN envs, in the order of their steps */
        Py_ssize_t m = count - p < RUN ? count - p : RUN;
        const Py_ssize_t *lanes = order + p;
        /* from its onset a fault's rockets (a weak flap's) or servo speeds (a slow servo's) */
        int faulted = fault_acts(dist, k[lanes[0]]);
        for (Py_ssize_t j = 1; j < m; j++) /* the run ends where the fault's onset divides it */
            if (fault_acts(dist, k[lanes[j]]) != faulted) {
                m = j;
                break;
            }
        const RocketsObject *src = faulted && self->fault_rockets ? self->fault_rockets : r;
        for (Py_ssize_t j = 0; j < m; j++) {
            for (int q = 0; q < NS; q++) xg[q * RUN + j] = self->x[q * n + lanes[j]];
            dg[j] = drive[lanes[j]];
            dg[RUN + j] = drive[n + lanes[j]];
            wg[j] = windy ? wind[lanes[j]] : 0.0;
            wg[RUN + j] = windy ? wind[n + lanes[j]] : 0.0;
            ks[j] = k[lanes[j]];
        }
        gather_lanes(src, lanes, m, ks, span, buf, n_grid, row0, &g);
        const double *speed = faulted ? self->fault_speed : NULL;
        unsigned char limited[RUN]; /* a lane whose servo met the rate limit, in lim_out */
        double lim_out[NS * RUN];
        int any_plain = !disturbed || dist->rate_limit <= 0.0;
        for (Py_ssize_t j = 0; j < m; j++) limited[j] = 0;
        for (Py_ssize_t j = 0; j < m && !any_plain; j++) { /* as disturbed_advance, lane by lane */
            double xl[NS], dl[2] = {dg[j], dg[RUN + j]}, wl[2] = {wg[j], wg[RUN + j]}, ol[NS];
            for (int s = 0; s < NS; s++) xl[s] = xg[s * RUN + j];
            limited[j] = !lane_rate_limited(dist, &g, j, ks[j], speed, xl, dl, lim,
                                            windy ? wl : NULL, ol);
            for (int s = 0; s < NS && limited[j]; s++) lim_out[s * RUN + j] = ol[s];
        }
        for (Py_ssize_t j = 0; j < m && !any_plain; j++) any_plain = !limited[j];
        if (any_plain) /* the lanes past no limit, directly (each lane what it is alone) */
            direct_period(&g, 0, m, ks, xg, RUN, dg, RUN, windy ? wg : NULL, speed, lim, out);
        for (Py_ssize_t j = 0; j < m; j++)
            for (int q = 0; q < NS; q++)
                self->x[q * n + lanes[j]] = limited[j] ? lim_out[q * RUN + j] : out[q * RUN + j];
        p += m;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        if ((live != NULL && !live[i])) continue;
        if (!self->direct[i]) { /* by the table, which holds the pieces */
            double xl[NS], dl[2] = {drive[i], drive[n + i]}, ol[NS];
            double wl[2] = {windy ? wind[i] : 0.0, windy ? wind[n + i] : 0.0};
            for (int j = 0; j < NS; j++) xl[j] = self->x[j * n + i];
            Py_ssize_t pi = batch_period(self, i);
            if (disturbed ? dist_table_period(dist, dist_table(dist, t, k[i]), pi, xl, dl, lim,
                                              windy ? wl : NULL, ol)
                          : advance_one(t, xl, dl, pi, lim, NULL, ol)) {
                PyMem_Free(order);
                PyMem_Free(drive);
                PyMem_Free(buf);
                PyErr_SetString(PyExc_RuntimeError, "Batch: a period needs pieces the table "
                                                    "lacks");
                return -1;
            }
            for (int j = 0; j < NS; j++) self->x[j * n + i] = ol[j];
        }
        Py_ssize_t row = batch_row(self, i);
        double xm[NS];
        if (disturbed) { /* the step's measurement, and the integrals of the measured errors */
            dist_stuck(dist, i, k[i], self->x + i, n);
            measure(dist, i, k[i], s->info_table[(row + 1) * 6], self->x + i, n);
            sensed_state(dist, i, k[i] + 1, self->x + i, n, xm, 1);
        }
        reward_lanes(s, self->x + i, n, 1, row + 1, disturbed ? xm : self->x + i,
                     disturbed ? 1 : n, self->integral + 2 * i, rw + i);
        unsigned char lost;
        lost_lanes(s, self->x + i, n, 1, row + 1, &lost);
        k[i] += 1;
        steps[i] += 1;
        if (self->lost != NULL && lost && self->lost[i] < 0) self->lost[i] = k[i];
        te[i] = k[i] >= self->n_steps[i] || (s->terminate_on_loss && lost);
        tr[i] = max_steps >= 0 && steps[i] >= max_steps;
    }
    PyMem_Free(order);
    PyMem_Free(drive);
    PyMem_Free(buf);
    return 0;
}

/* Copy the envs' buffers (states, lead filter memory, integrals, steps, lost steps, and the
 * disturbances' turbulence, gyro drift, deadband and stuck flap) into
 * `saved`, or with `restore` back from it. */
static void batch_buffers(BatchObject *b, char *saved, int restore) {
    Py_ssize_t n = b->n;
    const Dist *d = &b->dist; /* its per-env state (a step rewrites the measurements it reads) */
    void *buffers[11] = {b->x,     b->e_prev,     b->y_prev,   b->integral, b->k,   b->steps,
                         b->lost,  d->turbulence, d->drift,    d->held,     d->stuck};
    size_t sizes[11] = {NS * sizeof(double), 2 * sizeof(double), 2 * sizeof(double),
                        2 * sizeof(double),  sizeof(npy_int64),  sizeof(npy_int64),
                        sizeof(npy_int64),   sizeof(double),     2 * sizeof(double),
                        2 * sizeof(double),  sizeof(double)};
    for (int j = 0; j < 11; j++) {
        if (buffers[j] == NULL) continue; /* lost, or no disturbances: not kept */
        size_t bytes = n * sizes[j];
        if (restore)
            memcpy(buffers[j], saved, bytes);
        else
            memcpy(saved, buffers[j], bytes);
        saved += bytes;
    }
}

static PyObject *Batch_step(BatchObject *self, PyObject *args) {
    PyObject *actions, *live_o = Py_None;
    if (!PyArg_ParseTuple(args, "O|O", &actions, &live_o)) return NULL;
    if (self->arrays == NULL) {
        PyErr_SetString(PyExc_ValueError, "the Batch is not initialised");
        return NULL;
    }
    const Spec *s = &self->spec;
    Py_ssize_t n = self->n;
    const npy_bool *live = NULL;
    if (live_o != Py_None) {
        PyArrayObject *l = (PyArrayObject *)live_o;
        if (!PyArray_Check(live_o) || PyArray_TYPE(l) != NPY_BOOL || PyArray_NDIM(l) != 1 ||
            PyArray_DIM(l, 0) != n || !PyArray_IS_C_CONTIGUOUS(l)) {
            PyErr_SetString(PyExc_ValueError, "live must be a bool array of shape (n,)");
            return NULL;
        }
        live = (const npy_bool *)PyArray_DATA(l);
    }
    /* Every index checked before anything moves. The loop below is the check and names a bad
     * env; for the nominal flights (k alone gives row and period) one sweep over k first
     * proves them all in range, which skips it. */
    int checked = 0;
    if (self->rows == NULL && self->periods == NULL && self->n_steps == NULL) {
        npy_int64 bad = 0, end = s->rows - 2, top = s->table->n_periods - 1;
        if (top < end) end = top;
        for (Py_ssize_t i = 0; i < n; i++)
            bad |= (live == NULL || live[i]) & ((self->k[i] < 0) | (self->k[i] > end));
        checked = !bad;
    }
    for (Py_ssize_t i = 0; i < n && !checked; i++) {
        if (live != NULL && !live[i]) continue;
        Py_ssize_t row = batch_row(self, i), k = self->k[i], period = batch_period(self, i);
        Py_ssize_t last = self->n_steps ? self->n_steps[i] : s->rows - 1;
        int direct = self->direct != NULL && self->direct[i]; /* its rocket's own steps */
        if (k < 0 || row < 0 || row + 1 >= s->rows || k >= last ||
            (!direct && (period < 0 || period >= s->table->n_periods))) {
            PyErr_Format(PyExc_IndexError, "env %zd at step %zd is past its flight's tables", i, k);
            return NULL;
        }
    }
    /* A step may fail part-way (a period needs pieces no table or rocket holds): the envs'
     * buffers are then put back as they were, so a failed step changes nothing. */
    char *backup = NULL;
    double *a = PyMem_Malloc(2 * n * sizeof(double));
    if (a == NULL) return PyErr_NoMemory();
    /* a period may need its pieces */
    if (s->table->first == NULL) {
        backup = PyMem_Malloc(n * ((NS + 12) * sizeof(double) + 3 * sizeof(npy_int64)));
        if (backup == NULL) {
            PyMem_Free(a);
            return PyErr_NoMemory();
        }
        batch_buffers(self, backup, 0);
    }
    npy_intp dims[1] = {n};
    PyArrayObject *reward = NULL, *term = NULL, *trunc = NULL, *obs = NULL;
    PyObject *values = NULL;
    int far;
    if (read_actions(s, actions, n, 1, a, &far) < 0) goto fail;
    if (far && s->gain_mode && !self->warned) {
        self->warned = 1;
        if (PyErr_WarnEx(PyExc_UserWarning, RAW_GAIN_WARNING, 1) < 0) goto fail;
    }
    reward = (PyArrayObject *)PyArray_ZEROS(1, dims, NPY_DOUBLE, 0);
    term = reward ? (PyArrayObject *)PyArray_ZEROS(1, dims, NPY_BOOL, 0) : NULL;
    trunc = term ? (PyArrayObject *)PyArray_ZEROS(1, dims, NPY_BOOL, 0) : NULL;
    if (trunc == NULL) goto fail;
    double *rw = (double *)PyArray_DATA(reward);
    npy_bool *te = (npy_bool *)PyArray_DATA(term), *tr = (npy_bool *)PyArray_DATA(trunc);
    Py_ssize_t ended = 0;
    if (self->rockets != NULL) {
        if (batch_direct(self, a, live, rw, te, tr) < 0) goto fail;
        for (Py_ssize_t l = 0; l < n; l++) ended += te[l] | tr[l];
    }
    for (Py_ssize_t i = 0; i < n && self->rockets == NULL;) {
        if (live != NULL && !live[i]) {
            i++;
            continue;
        }
        Py_ssize_t m = run_length(self, i, live, 1);
        if (batch_run(self, i, m, a + 2 * i, rw + i, te + i, tr + i) < 0) goto fail;
        for (Py_ssize_t l = i; l < i + m; l++) ended += te[l] | tr[l];
        i += m;
    }
    values = batch_observe(self, &obs);
    if (values == NULL) goto fail;
    PyMem_Free(a);
    PyMem_Free(backup);
    return Py_BuildValue("(NNNNNn)", obs, reward, term, trunc, values, ended);
fail:
    if (backup != NULL) {
        batch_buffers(self, backup, 1);
        PyMem_Free(backup);
    }
    PyMem_Free(a);
    Py_XDECREF(reward);
    Py_XDECREF(term);
    Py_XDECREF(trunc);
    return NULL;
}

static PyObject *Batch_observe(BatchObject *self, PyObject *Py_UNUSED(ignored)) {
    if (self->arrays == NULL) {
        PyErr_SetString(PyExc_ValueError, "the Batch is not initialised");
        return NULL;
    }
    PyArrayObject *obs = NULL;
    PyObject *values = batch_observe(self, &obs);
    if (values == NULL) return NULL;
    return Py_BuildValue("(NN)", obs, values);
}

static PyMethodDef Batch_methods[] = {
    {"step", (PyCFunction)Batch_step, METH_VARARGS,
     "step(actions, live=None)\n--\n\nOne control period of every env (of the ``live`` ones "
     "only, a bool mask), then every env's observation and info: ``(obs, reward, terminated, "
     "truncated, values, ended)``, ``ended`` the number of envs terminated or truncated; "
     "reward and ends are zero and False for the others."},
    {"observe", (PyCFunction)Batch_observe, METH_NOARGS,
     "observe()\n--\n\nThe observations ``(n, obs)`` float32 and the info's 10 values, one "
     "``(n,)`` array each, at every env's step."},
    {NULL, NULL, 0, NULL}};

static PyTypeObject BatchType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "rocket_env._kernel.Batch",
    .tp_doc = PyDoc_STR("The vector env's flights and step (rocket_env.vector builds it): "
                        "Batch(spec, x, k, steps, e_prev, y_prev, integral, max_steps, rows=None, "
                        "periods=None, n_steps=None, pieces=None), x state-major (9, n)."),
    .tp_basicsize = sizeof(BatchObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Batch_init,
    .tp_dealloc = (destructor)Batch_dealloc,
    .tp_methods = Batch_methods,
};

static PyMethodDef kernel_functions[] = {
    {"rk4_maps", (PyCFunction)kernel_rk4_maps, METH_VARARGS,
     "rk4_maps(z, h)\n--\n\nThe RK4 step of ``z' = Z z`` of each piece as a matrix: ``z`` "
     "``(n, 3, M, M)`` its Z at the start, middle and end, ``h`` ``(n,)`` the lengths; "
     "returns ``(n, M, M)`` (periods._rk4_maps)."},
    {"profiles", (PyCFunction)kernel_profiles, METH_VARARGS,
     "profiles(consts, dt, n_max)\n--\n\nAppendix A's flight profile of up to 128 rockets at "
     "once (rocket_env.profile.FlightProfile.from_params, rocket_env.profile.profile_lanes): "
     "``(n_grid, altitude, velocity, apogee, rail_exit)``."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef kernel_module = {
    PyModuleDef_HEAD_INIT, "_kernel",
    "The compiled integrator of the plant's control periods and the nominal env's step.", -1,
    kernel_functions};

/* A tuple of the names of a NULL-terminated key list (a new reference, or NULL). */
static PyObject *key_tuple(const char *const *keys) {
    Py_ssize_t n = 0;
    while (keys[n] != NULL) n++;
    PyObject *t = PyTuple_New(n);
    for (Py_ssize_t j = 0; t != NULL && j < n; j++) {
        PyObject *name = PyUnicode_FromString(keys[j]);
        if (name == NULL) {
            Py_CLEAR(t);
            break;
        }
        PyTuple_SET_ITEM(t, j, name);
    }
    return t;
}

PyMODINIT_FUNC PyInit__kernel(void) {
    import_array();
    if (PyType_Ready(&TableType) < 0 || PyType_Ready(&FlightType) < 0 ||
        PyType_Ready(&BatchType) < 0 || PyType_Ready(&RocketsType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&kernel_module);
    if (m == NULL) return NULL;
    Py_INCREF(&TableType);
    if (PyModule_AddObject(m, "Table", (PyObject *)&TableType) < 0) {
        Py_DECREF(&TableType);
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&FlightType);
    if (PyModule_AddObject(m, "Flight", (PyObject *)&FlightType) < 0) {
        Py_DECREF(&FlightType);
        Py_DECREF(m);
        return NULL;
    }
    PyObject *kinds = Py_BuildValue("(sss)", FAULT_NAMES[0], FAULT_NAMES[1], FAULT_NAMES[2]);
    if (PyModule_AddObject(m, "FAULT_KINDS", kinds) < 0) {
        Py_XDECREF(kinds);
        Py_DECREF(m);
        return NULL;
    }
    if (PyModule_AddObject(m, "FAR_ACTION", PyFloat_FromDouble(FAR_ACTION)) < 0 ||
        PyModule_AddStringConstant(m, "RAW_GAIN_WARNING", RAW_GAIN_WARNING) < 0 ||
        PyModule_AddIntConstant(m, "MAX_SUBSTEPS", MAX_SUBSTEPS) < 0 ||
        PyModule_AddIntConstant(m, "N_CONSTS", N_CONSTS) < 0 ||
        PyModule_AddIntConstant(m, "KEPT_PIECES_BYTES", (long)KEPT_PIECES_BYTES) < 0 ||
        PyModule_AddObject(m, "STOP_MARGIN_FACTOR", PyFloat_FromDouble(STOP_MARGIN_FACTOR)) < 0 ||
        PyModule_AddObject(m, "STEP_KEYS", key_tuple(STEP_KEYS)) < 0 ||
        PyModule_AddObject(m, "DIST_KEYS", key_tuple(DIST_KEYS)) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&BatchType);
    if (PyModule_AddObject(m, "Batch", (PyObject *)&BatchType) < 0) {
        Py_DECREF(&BatchType);
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&RocketsType);
    if (PyModule_AddObject(m, "Rockets", (PyObject *)&RocketsType) < 0) {
        Py_DECREF(&RocketsType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
