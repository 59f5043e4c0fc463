/* A part of rocket_env/_kernel.c, which includes its parts in order into one translation
 * unit: not compiled alone. */

/* ---------------------------------------------------------------------------------------- */
/* Flight profiles of many rockets at once (rocket_env.profile.profile_lanes)               */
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

/* np.interp(t, dt * arange(len), y[0:len, l]) for lane l of y (N, g), dt > 0 finite: its
 * formula (numpy's arr_interp: one sample's value for any t, NaN for a NaN t, the ends held
 * outside the grid, the value at a sample, else slope * (t - x_j) + y_j and from the other
 * end if that is NaN). */
static inline double grid_interp(const double *y, Py_ssize_t g, Py_ssize_t l, Py_ssize_t len,
                                 double dt, double t) {
    if (len == 1) return y[l];
    if (t != t) return t;
    if (!(t >= 0.0)) return y[l];
    if (t >= dt * (double)(len - 1)) return y[(len - 1) * g + l]; /* on or past the last */
    Py_ssize_t j = grid_index(t, dt);
    double xj = dt * (double)j, xk = dt * (double)(j + 1);
    double yj = y[j * g + l], yk = y[(j + 1) * g + l];
    if (xj == t) return yj;
    double slope = (yk - yj) / (xk - xj);
    double r = slope * (t - xj) + yj;
    if (r != r) {
        r = slope * (t - xk) + yk;
        if (r != r && yj == yk) r = yj;
    }
    return r;
}

/* rocket_env.flights.flight_rows of g flights: each lane's altitude and velocity (>= 0) at
 * the control times, then its observation offsets and info rows, as the tests' numpy
 * version computes them (tests/python_step.py). */
static PyObject *kernel_flight_rows(PyObject *Py_UNUSED(module), PyObject *args) {
    PyObject *t_o, *c_o, *a_o, *v_o, *n_o, *r_o;
    double dt, s_roll, s_pitch, s_time, s_qbar;
    if (!PyArg_ParseTuple(args, "OOOOOd(dddd)O", &t_o, &c_o, &a_o, &v_o, &n_o, &dt, &s_roll,
                          &s_pitch, &s_time, &s_qbar, &r_o))
        return NULL;
    if (!(dt > 0.0 && dt < INFINITY)) {
        PyErr_Format(PyExc_ValueError, "flight_rows: dt must be positive and finite, got %R",
                     PyTuple_GET_ITEM(args, 5));
        return NULL;
    }
    npy_intp d1[1] = {-1};
    const double *tc = own_data(t_o, 1, d1, 0, "t_ctrl");
    if (tc == NULL) return NULL;
    Py_ssize_t n1 = PyArray_DIM((PyArrayObject *)t_o, 0);
    npy_intp dc[2] = {n1, 2}, dp[2] = {-1, -1};
    const double *cmd = own_data(c_o, 2, dc, 0, "cmd");
    const double *alt = cmd ? own_data(a_o, 2, dp, 0, "altitude") : NULL;
    if (alt == NULL) return NULL;
    PyArrayObject *aa = (PyArrayObject *)a_o;
    Py_ssize_t rows = PyArray_DIM(aa, 0), g = PyArray_DIM(aa, 1);
    npy_intp dv[2] = {rows, g}, dg[1] = {g};
    const double *vel = own_data(v_o, 2, dv, 0, "velocity");
    const double *rho = vel ? own_data(r_o, 1, dg, 0, "rho") : NULL;
    if (rho == NULL) return NULL;
    PyArrayObject *na = (PyArrayObject *)n_o;
    if (!PyArray_Check(n_o) || PyArray_TYPE(na) != NPY_INT64 || PyArray_NDIM(na) != 1 ||
        PyArray_DIM(na, 0) != g || !PyArray_IS_C_CONTIGUOUS(na) || !PyArray_ISALIGNED(na)) {
        PyErr_SetString(PyExc_ValueError, "n_grid must be a C-contiguous int64 array (lanes,)");
        return NULL;
    }
    const npy_int64 *len = (const npy_int64 *)PyArray_DATA(na);
    for (Py_ssize_t l = 0; l < g; l++)
        if (len[l] < 1 || len[l] > rows) {
            PyErr_SetString(PyExc_ValueError, "flight_rows: n_grid outside the profiles' rows");
            return NULL;
        }
    npy_intp doff[3] = {g, n1, 10}, dinf[3] = {g, n1, 6};
    PyArrayObject *off = (PyArrayObject *)PyArray_ZEROS(3, doff, NPY_DOUBLE, 0);
    PyArrayObject *inf = off ? (PyArrayObject *)PyArray_SimpleNew(3, dinf, NPY_DOUBLE) : NULL;
    if (inf == NULL) {
        Py_XDECREF(off);
        return NULL;
    }
    double *o = (double *)PyArray_DATA(off), *f = (double *)PyArray_DATA(inf);
    const double deg = 180.0 / M_PI;
    for (Py_ssize_t l = 0; l < g; l++) {
        for (Py_ssize_t k = 0; k < n1; k++, o += 10, f += 6) {
            double t = tc[k];
            double a = grid_interp(alt, g, l, (Py_ssize_t)len[l], dt, t);
            double u = grid_interp(vel, g, l, (Py_ssize_t)len[l], dt, t);
            u = u > 0.0 || u != u ? u : 0.0; /* np.maximum(u, 0.0) */
            double qbar = 0.5 * rho[l] * u * u;
            double roll = cmd[2 * k], pitch = cmd[2 * k + 1];
            o[0] = o[6] = roll / s_roll;
            o[1] = o[7] = pitch / s_pitch;
            o[8] = t / s_time;
            o[9] = qbar / s_qbar;
            f[0] = t, f[1] = a, f[2] = u, f[3] = qbar;
            f[4] = roll * deg, f[5] = pitch * deg;
        }
    }
    return Py_BuildValue("(NN)", off, inf);
}

/* rocket_env.flights.interp_slopes on the grid dt * i: np.interp's slope of each interval of
 * each lane of values (N, g), (v[i + 1] - v[i]) / (dt * (i + 1) - dt * i), 0 on the last row. */
static PyObject *kernel_interp_slopes(PyObject *Py_UNUSED(module), PyObject *args) {
    PyObject *v_o;
    double dt;
    if (!PyArg_ParseTuple(args, "Od", &v_o, &dt)) return NULL;
    if (!(dt > 0.0 && dt < INFINITY)) {
        PyErr_Format(PyExc_ValueError, "interp_slopes: dt must be positive and finite, got %R",
                     PyTuple_GET_ITEM(args, 1));
        return NULL;
    }
    npy_intp dv[2] = {-1, -1};
    const double *v = own_data(v_o, 2, dv, 0, "values");
    if (v == NULL) return NULL;
    PyArrayObject *va = (PyArrayObject *)v_o;
    Py_ssize_t rows = PyArray_DIM(va, 0), g = PyArray_DIM(va, 1);
    npy_intp ds[2] = {rows, g};
    PyArrayObject *out = (PyArrayObject *)PyArray_SimpleNew(2, ds, NPY_DOUBLE);
    if (out == NULL) return NULL;
    double *s = (double *)PyArray_DATA(out);
    for (Py_ssize_t i = 0; i + 1 < rows; i++) {
        double step = dt * (double)(i + 1) - dt * (double)i;
        for (Py_ssize_t l = 0; l < g; l++)
            s[i * g + l] = (v[(i + 1) * g + l] - v[i * g + l]) / step;
    }
    for (Py_ssize_t l = 0; rows > 0 && l < g; l++) s[(rows - 1) * g + l] = 0.0;
    return (PyObject *)out;
}
