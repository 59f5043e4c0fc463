/* A part of rocket_env/_kernel.c, which includes its parts in order into one translation
 * unit: not compiled alone. */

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
