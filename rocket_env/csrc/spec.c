/* A part of rocket_env/_kernel.c, which includes its parts in order into one translation
 * unit: not compiled alone. */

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
