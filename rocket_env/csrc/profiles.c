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
