/* A part of rocket_env/_kernel.c, which includes its parts in order into one translation
 * unit: not compiled alone. */

/* ---------------------------------------------------------------------------------------- */
/* Specs by name (rocket_env.specs): parsing                                                */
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
