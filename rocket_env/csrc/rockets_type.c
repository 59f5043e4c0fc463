/* A part of rocket_env/_kernel.c, which includes its parts in order into one translation
 * unit: not compiled alone. */

/* ---------------------------------------------------------------------------------------- */
/* Rockets: the Python type (stages, pieces_advance, advance)                               */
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
