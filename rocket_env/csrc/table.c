/* A part of rocket_env/_kernel.c, which includes its parts in order into one translation
 * unit: not compiled alone. */

/* ---------------------------------------------------------------------------------------- */
/* Table                                                                                    */

/* How much of a piece's A is zero, the `blocked` argument of matvec, a_at and those that
 * call them: nothing known (DENSE), the entries outside the roll and pitch blocks (BLOCKED),
 * or every entry outside the plant's own pattern (PLANT: the servos' rows and the entries
 * the flight varies, as plant.system_matrices makes them without couplings). */
enum { DENSE = 0, BLOCKED = 1, PLANT = 2 };

/* The plant's pattern: row i's nonzero columns PLANT_COLS[i][0 .. PLANT_COUNT[i] - 1]. */
static const int PLANT_COUNT[NS] = {1, 2, 1, 2, 1, 2, 4, 1, 4};
static const int PLANT_COLS[NS][4] = {{1}, {0, 1}, {3}, {0, 3}, {5},
                                      {4, 5}, {4, 6, 7, 8}, {8}, {4, 6, 7, 8}};

/* 1 when each of the `count` matrices of `m` (9 x 9 each) is zero outside the plant's
 * pattern. */
static int within_plant(const double *m, Py_ssize_t count) {
    for (Py_ssize_t n = 0; n < count; n++)
        for (int i = 0; i < NS; i++)
            for (int j = 0, c = 0; j < NS; j++) {
                if (c < PLANT_COUNT[i] && PLANT_COLS[i][c] == j) {
                    c++;
                    continue;
                }
                if (m[n * NN + i * NS + j] != 0.0) return 0;
            }
    return 1;
}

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
    int stages_blocked;          /* nor the pieces' A: DENSE, BLOCKED or PLANT (matvec) */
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
        self->first == NULL || !within_blocks(self->a, NULL, 3 * self->n_pieces, 0)
            ? DENSE
            : (within_plant(self->a, 3 * self->n_pieces) ? PLANT : BLOCKED);
    PyObject *keep = PyTuple_New(n);
    if (keep == NULL) goto fail;
    for (int i = 0; i < n; i++) PyTuple_SET_ITEM(keep, i, (PyObject *)arr[i]);
    Py_XSETREF(self->arrays, keep);
    return 0;
fail:
    for (int i = 0; i < n; i++) Py_XDECREF(arr[i]);
    return -1;
}
