/* A part of rocket_env/_kernel.c, which includes its parts in order into one translation
 * unit: not compiled alone. */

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
