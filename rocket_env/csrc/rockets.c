/* A part of rocket_env/_kernel.c, which includes its parts in order into one translation
 * unit: not compiled alone. */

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
    for (Py_ssize_t l = 0; l < m; l++) /* all lanes, without an early exit: vectorised */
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

/* 1 when the plant's pattern (PLANT_COLS, which matvec and a_at rely on for the pieces made
 * here) is exactly stage_matrix's nonzero entries: checked when the module loads. */
static int plant_pattern_is_stage_matrix(void) {
    double s[N_ENTRIES * RUN], a[NN];
    for (int e = 0; e < N_ENTRIES; e++) s[e * RUN] = 1.0;
    stage_matrix(s, 0, 1.0, 1.0, NULL, a);
    if (!within_plant(a, 1)) return 0;
    for (int i = 0; i < NS; i++)
        for (int c = 0; c < PLANT_COUNT[i]; c++)
            if (a[i * NS + PLANT_COLS[i][c]] == 0.0) return 0;
    return 1;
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
                        const double *edges, Py_ssize_t es, Py_ssize_t count,
                        const double *x, Py_ssize_t xs,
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
        for (Py_ssize_t l = 0; l < m; l++) { /* lane l's piece p: edges[p * es + l] on */
            double t0 = edges[p * es + l], t1 = edges[(p + 1) * es + l];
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
                          PLANT); /* stage_matrix's pattern */
            for (int s = 0; s < NS; s++) out[s * RUN + l] = ol[s];
        }
    }
}

/* Lane l's rail exit and burnout, the jumps its periods are split at. */
static inline void lane_jumps(const RocketsObject *r, Py_ssize_t l, double jumps[2]) {
    jumps[0] = r->c[R_RAIL * r->n + l];
    jumps[1] = r->c[R_BURN * r->n + l];
}

/* Period k's piece edges of lane l of `r` (periods._layout's): their count, at most
 * MAX_PIECE_EDGES. */
static Py_ssize_t lane_edges(const RocketsObject *r, Py_ssize_t l, Py_ssize_t k, double *edges) {
    double jumps[2];
    lane_jumps(r, l, jumps);
    return piece_edges(r->period, r->substeps, k, jumps, edges);
}

/* Period k of lane l of `r` alone, on its own edges (stride 1, a jump inside included), with
 * the lane count 1 known to the compiler; as direct_lanes otherwise. */
LANES void direct_alone(const RocketsObject *r, Py_ssize_t l, npy_int64 k, const double *x,
                        Py_ssize_t xs, const double *drive, Py_ssize_t ds, const double *w,
                        const double *speed, double lim, double *out) {
    double edges[MAX_PIECE_EDGES];
    Py_ssize_t count = lane_edges(r, l, k, edges);
    direct_lanes(r, l, 1, edges, 1, count, x, xs, drive, ds, w, speed, lim, out);
}

/* Period ks[l] of lane l0 + l, for the m lanes from l0: the lanes whose period holds no jump
 * together (each on its own period's substep grid), the others alone (their own edges); x at
 * stride xs, drives at ds, the wind w at stride RUN (or NULL: none), the servos' speed (or
 * NULL), out at stride RUN. The lanes' grids (substeps + 1 edges a lane) are kept on the
 * stack up to 15 substeps and on the heap beyond (without the memory, lane by lane: the same
 * numbers), so that the stack holds no grid of the largest substeps' size. */
VECTOR_CLONES
static void direct_period(const RocketsObject *r, Py_ssize_t l0, Py_ssize_t m,
                          const npy_int64 *ks, const double *x, Py_ssize_t xs,
                          const double *drive, Py_ssize_t ds, const double *w,
                          const double *speed, double lim, double *out) {
    double edges[MAX_PIECE_EDGES], small[16 * RUN];
    const Py_ssize_t plain = r->substeps + 1;
    double *grid = m > 1 && plain > 16 ? PyMem_RawMalloc(plain * RUN * sizeof(double)) : small;
    if (m == 1 || grid == NULL) { /* one lane (the single env's), or each alone */
        for (Py_ssize_t j = 0; j < m; j++)
            direct_alone(r, l0 + j, ks[j], x + j, xs, drive + j, ds, w != NULL ? w + j : NULL,
                         speed, lim, out + j);
        return;
    }
    for (Py_ssize_t i = 0; i < m;) {
        Py_ssize_t j = i;
        for (; j < m; j++) {
            if (lane_edges(r, l0 + j, ks[j], edges) != plain) break;
            for (Py_ssize_t p = 0; p < plain; p++) grid[p * RUN + j - i] = edges[p];
        }
        if (j > i) /* lanes i..j-1: each on its plain substep grid */
            direct_lanes(r, l0 + i, j - i, grid, RUN, plain, x + i, xs, drive + i, ds,
                         w != NULL ? w + i : NULL, speed, lim, out + i);
        if (j < m) { /* lane j alone, split at its jump */
            direct_alone(r, l0 + j, ks[j], x + j, xs, drive + j, ds, w != NULL ? w + j : NULL,
                         speed, lim, out + j);
            j++;
        }
        i = j;
    }
    if (grid != small) PyMem_RawFree(grid);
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
    q->t = NULL, q->r = r, q->l = l, q->k = k, q->speed = speed;
    q->blocked = PLANT; /* stage_matrix's pattern */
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
            rk4_step(cur, drive, stages, h, lim, w, nxt, q->blocked);
        }
        memcpy(cur, nxt, sizeof cur);
    }
    memcpy(out, cur, sizeof cur);
}
