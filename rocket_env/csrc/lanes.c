/* A part of rocket_env/_kernel.c, which includes its parts in order into one translation
 * unit: not compiled alone. */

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
