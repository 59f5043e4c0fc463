/* A part of rocket_env/_kernel.c, which includes its parts in order into one translation
 * unit: not compiled alone. */

/* ---------------------------------------------------------------------------------------- */
/* Batch: the vector env's step                                                             */

/* Pieces made from a rocket, kept per plant period p of a table (block[p]: the slot, step and
 * count they were made for, then h, A at the stages, phi and gamma of each piece; NULL until
 * made). */
typedef struct {
    double **block;
    Py_ssize_t n;
} PieceCache;
#define KEPT_HEADER 3 /* a block's slot, step and count */

/* The vector env's budget for the pieces a batch keeps (beyond it they are made each time). */
#define KEPT_PIECES_BYTES ((size_t)256 << 20)

static void cache_clear(PieceCache *c) {
    for (Py_ssize_t p = 0; c->block != NULL && p < c->n; p++) PyMem_Free(c->block[p]);
    PyMem_Free(c->block);
    c->block = NULL, c->n = 0;
}

typedef struct {
    PyObject_HEAD
    Spec spec;
    PyObject *arrays;
    /* env i's rocket in lane i, for a period the table holds only the composed map of
     * (stack_period), or NULL; the fault's rockets and servo speed (fault_speed NULL: the
     * nominal servos) for a period of the fault's table */
    RocketsObject *slots, *fault_slots;
    double fault_speed_d[2];
    const double *fault_speed;
    double *x, *e_prev, *y_prev, *integral;
    npy_int64 *k, *steps; /* each env's control step, and steps since its reset */
    npy_int64 *lost;      /* per env: the first step it lost control at, -1 (NULL: not kept) */
    const npy_int64 *rows, *periods; /* per env: first row of its tables, first plant period */
    const npy_int64 *n_steps;        /* per env: its flight's steps (NULL: the spec's) */
    const npy_int64 *slot; /* per env: its lane of slots and fault_slots (NULL: lane i) */
    /* with keep_pieces > 0: the pieces made from the slots' rockets, kept per plant period of
     * the spec's table (kept[0]) and of the fault's (kept[1]), kept_bytes of them in all, at
     * most keep_pieces */
    Py_ssize_t keep_pieces;
    size_t kept_bytes;
    PieceCache kept[2];
    Py_ssize_t n, max_steps;         /* max_steps < 0: no truncation */
    int warned;                      /* of a gain-mode action far outside the box */
    RocketsObject *rockets; /* or NULL; env i is its lane i when direct[i], else the table's */
    const npy_bool *direct;
    /* with rockets: a weak flap's rockets, lane i env i's faulted one (or NULL); a slow
     * servo's speeds are fault_speed's */
    RocketsObject *fault_rockets;
    Dist dist; /* the envs' disturbances and fault (dist.refs NULL: none) */
} BatchObject;

static void Batch_dealloc(BatchObject *self) {
    cache_clear(&self->kept[0]);
    cache_clear(&self->kept[1]);
    spec_clear(&self->spec);
    dist_clear(&self->dist);
    Py_XDECREF(self->arrays);
    Py_XDECREF(self->slots);
    Py_XDECREF(self->fault_slots);
    Py_XDECREF(self->rockets);
    Py_XDECREF(self->fault_rockets);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int Batch_init(BatchObject *self, PyObject *args, PyObject *kwds) {
    if (self->arrays != NULL) {
        PyErr_SetString(PyExc_TypeError, "a Batch is initialised once");
        return -1;
    }
    static char *kwlist[] = {"spec",     "x",        "k",         "steps", "e_prev",
                             "y_prev",   "integral", "max_steps", "rows",  "periods",
                             "n_steps",  "slots",    "lost",      "rockets", "direct",
                             "disturbed", "fault_slots", "fault_speed", "slot", "keep_pieces",
                             "fault_rockets", NULL};
    PyObject *spec, *x, *k, *steps, *ep, *yp, *integ, *rows = Py_None, *periods = Py_None,
                                                       *n_steps = Py_None, *slots = Py_None,
                                                       *lost = Py_None, *rockets = Py_None,
                                                       *direct = Py_None, *disturbed = Py_None,
                                                       *fault_slots = Py_None,
                                                       *fault_speed = Py_None,
                                                       *slot = Py_None,
                                                       *fault_rockets = Py_None;
    Py_ssize_t max_steps;
    Py_ssize_t keep_pieces = 0;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OOOOOOOn|OOOOOOOOOOOnO", kwlist,
                                     &spec, &x, &k, &steps, &ep, &yp, &integ, &max_steps, &rows,
                                     &periods, &n_steps, &slots, &lost, &rockets, &direct,
                                     &disturbed, &fault_slots, &fault_speed, &slot, &keep_pieces,
                                     &fault_rockets))
        return -1;
    spec_clear(&self->spec);
    if (spec_parse(&self->spec, spec) < 0) return -1;
    npy_intp d9[2] = {NS, -1}; /* state-major: state s of env i at x[s, i] */
    self->x = own_data(x, 2, d9, 1, "x");
    if (self->x == NULL) return -1;
    Py_ssize_t n = PyArray_DIM((PyArrayObject *)x, 1);
    npy_intp d2[2] = {n, 2};
    self->e_prev = own_data(ep, 2, d2, 1, "e_prev");
    self->y_prev = self->e_prev ? own_data(yp, 2, d2, 1, "y_prev") : NULL;
    self->integral = self->y_prev ? own_data(integ, 2, d2, 1, "integral") : NULL;
    if (self->integral == NULL) return -1;
    PyObject *ints[7] = {k, steps, rows, periods, n_steps, lost, slot};
    const char *names[7] = {"k", "steps", "rows", "periods", "n_steps", "lost", "slot"};
    npy_int64 *data[7] = {NULL, NULL, NULL, NULL, NULL, NULL, NULL};
    for (int i = 0; i < 7; i++) {
        if (ints[i] == Py_None && i > 1) continue;
        PyArrayObject *a = (PyArrayObject *)ints[i];
        if (!PyArray_Check(ints[i]) || PyArray_TYPE(a) != NPY_INT64 || PyArray_NDIM(a) != 1 ||
            PyArray_DIM(a, 0) != n || !PyArray_IS_C_CONTIGUOUS(a) || !PyArray_ISWRITEABLE(a)) {
            PyErr_Format(PyExc_ValueError, "%s must be a writeable int64 array of shape (n,)",
                         names[i]);
            return -1;
        }
        data[i] = (npy_int64 *)PyArray_DATA(a);
    }
    /* env i's lane of slots (and fault_slots): slot[i], or i */
    Py_ssize_t n_slots = n; /* the slots: 0..max(slot) */
    if (data[6] != NULL) {
        if (data[2] == NULL || data[3] == NULL) {
            PyErr_SetString(PyExc_ValueError, "slot needs rows and periods");
            return -1;
        }
        n_slots = 0;
        for (Py_ssize_t i = 0; i < n; i++) {
            if (data[6][i] < 0 || data[6][i] >= n) { /* envs share slots: at most n of them */
                PyErr_Format(PyExc_ValueError, "slot[%zd] = %lld is not in 0..%zd", i,
                             (long long)data[6][i], n - 1);
                return -1;
            }
            n_slots = data[6][i] >= n_slots ? (Py_ssize_t)data[6][i] + 1 : n_slots;
        }
    }
    PyObject *lanes_of[2] = {slots, fault_slots};
    for (int q = 0; q < 2; q++)
        if (lanes_of[q] != Py_None &&
            (!PyObject_TypeCheck(lanes_of[q], &RocketsType) ||
             ((RocketsObject *)lanes_of[q])->arrays == NULL ||
             ((RocketsObject *)lanes_of[q])->n != n_slots)) {
            PyErr_Format(PyExc_ValueError, "%s must be a Rockets of %zd lanes (a lane per %s) "
                         "or None", q ? "fault_slots" : "slots", n_slots,
                         data[6] != NULL ? "slot" : "env");
            return -1;
        }
    const double *speed = NULL;
    if (speed_arg(fault_speed, self->fault_speed_d, &speed) < 0) return -1;
    const npy_bool *direct_d = NULL;
    if (rockets != Py_None) {
        PyArrayObject *dm = (PyArrayObject *)direct;
        if (!PyObject_TypeCheck(rockets, &RocketsType) ||
            ((RocketsObject *)rockets)->arrays == NULL || ((RocketsObject *)rockets)->n != n ||
            !PyArray_Check(direct) || PyArray_TYPE(dm) != NPY_BOOL || PyArray_NDIM(dm) != 1 ||
            PyArray_DIM(dm, 0) != n || !PyArray_IS_C_CONTIGUOUS(dm) || data[2] == NULL ||
            data[4] == NULL) {
            PyErr_SetString(PyExc_ValueError, "rockets must be a Rockets of n lanes, with direct "
                                              "a bool array (n,), rows and n_steps");
            return -1;
        }
        direct_d = (const npy_bool *)PyArray_DATA(dm);
    }
    /* each env's rows: the spec's, or (with rows) its slot's share of them */
    Py_ssize_t width = data[2] != NULL ? self->spec.rows / n_slots : self->spec.rows;
    if (dist_parse(&self->dist, disturbed, n) < 0 ||
        dist_fits(&self->dist, self->spec.table, width) < 0)
        return -1;
    if (self->spec.lead_continuous &&
        (self->dist.refs != NULL || rockets != Py_None ||
         (self->spec.table->first == NULL && slots == Py_None))) {
        PyErr_SetString(PyExc_ValueError, "Batch: a continuous lead flies undisturbed flights "
                                          "by the spec's table, with its pieces or its envs' "
                                          "rockets (slots)");
        return -1;
    }
    if (self->dist.refs != NULL && self->dist.fault_table != NULL &&
        self->dist.fault_table->first == NULL && (fault_slots == Py_None || rockets != Py_None)) {
        PyErr_SetString(PyExc_ValueError, "Batch: a fault's table without its pieces only with "
                                          "its rockets (fault_slots)");
        return -1;
    }
    if (direct_fault_fits(&self->dist, rockets, fault_rockets, rockets != Py_None ? speed : NULL,
                          "Batch") < 0)
        return -1;
    PyObject *keep = PyTuple_Pack(12, x, k, steps, ep, yp, integ, rows, periods, n_steps, lost,
                                   direct, slot);
    if (keep == NULL) return -1;
    RocketsObject *r = rockets == Py_None ? NULL : (RocketsObject *)rockets;
    Py_XINCREF(r);
    Py_XSETREF(self->rockets, r);
    RocketsObject *fr = fault_rockets == Py_None ? NULL : (RocketsObject *)fault_rockets;
    Py_XINCREF(fr);
    Py_XSETREF(self->fault_rockets, fr);
    self->direct = direct_d;
    Py_XSETREF(self->arrays, keep);
    RocketsObject *own[2] = {NULL, NULL};
    for (int q = 0; q < 2; q++) {
        own[q] = lanes_of[q] == Py_None ? NULL : (RocketsObject *)lanes_of[q];
        Py_XINCREF(own[q]);
    }
    Py_XSETREF(self->slots, own[0]);
    Py_XSETREF(self->fault_slots, own[1]);
    self->fault_speed = speed != NULL ? self->fault_speed_d : NULL;
    self->k = data[0];
    self->steps = data[1];
    self->rows = data[2];
    self->periods = data[3];
    self->n_steps = data[4];
    self->lost = data[5];
    self->slot = data[6];
    if (keep_pieces < 0) {
        PyErr_SetString(PyExc_ValueError, "keep_pieces (bytes) must be >= 0");
        return -1;
    }
    self->keep_pieces = keep_pieces;
    self->kept_bytes = 0;
    const TableObject *tables[2] = {self->spec.table, self->dist.fault_table};
    for (int q = 0; q < 2; q++) {
        cache_clear(&self->kept[q]);
        if (!keep_pieces || tables[q] == NULL || tables[q]->first != NULL) continue;
        self->kept[q].block = PyMem_Calloc(tables[q]->n_periods, sizeof(double *));
        if (self->kept[q].block == NULL) {
            PyErr_NoMemory();
            return -1;
        }
        self->kept[q].n = tables[q]->n_periods;
    }
    self->max_steps = max_steps;
    self->n = n;
    return 0;
}

/* Row of env i at its step (its control sample in the spec's tables), and plant period. */
static inline Py_ssize_t batch_row(const BatchObject *b, Py_ssize_t i) {
    return (b->rows ? b->rows[i] : 0) + b->k[i];
}

static inline Py_ssize_t batch_period(const BatchObject *b, Py_ssize_t i) {
    return (b->periods ? b->periods[i] : 0) + b->k[i];
}

/* Env i's lane of the slots' rockets. */
static inline Py_ssize_t batch_slot(const BatchObject *b, Py_ssize_t i) {
    return b->slot ? (Py_ssize_t)b->slot[i] : i;
}

/* The length of the run from env i: the envs after it at its row (and, with `period`, its
 * plant period, all live). */
static Py_ssize_t run_length(const BatchObject *b, Py_ssize_t i, const npy_bool *live,
                             int period) {
    Py_ssize_t end = b->n - i < RUN ? b->n : i + RUN, j = i + 1;
    const npy_int64 *k = b->k;
    if (b->rows == NULL && (b->periods == NULL || !period)) { /* the row (and period): k */
        if (period && live != NULL)
            while (j < end && k[j] == k[i] && live[j]) j++;
        else
            while (j < end && k[j] == k[i]) j++;
        return j - i;
    }
    Py_ssize_t row = batch_row(b, i), p = batch_period(b, i), slot = batch_slot(b, i);
    while (j < end && batch_row(b, j) == row &&
           (!period || ((live == NULL || live[j]) && batch_period(b, j) == p &&
                        batch_slot(b, j) == slot)))
        j++;
    return j - i;
}


/* The observations of the run of m envs from env i at `row` into o, their info columns at. */
LANES void observe_run(BatchObject *self, Py_ssize_t i, Py_ssize_t m, Py_ssize_t row,
                       float *o, double **at) {
    const Spec *s = &self->spec;
    const Py_ssize_t n = self->n;
    const double *x = self->x + i;
    double acc[RUN];
    if (self->dist.meas != NULL) { /* the observations see the states as measured */
        double xm[NS * RUN];
        for (Py_ssize_t l = 0; l < m; l++)
            sensed_state(&self->dist, i + l, self->k[i + l], x + l, n, xm + l, RUN);
        observation_lanes(s, xm, RUN, m, row, self->integral + 2 * i, o, acc);
    } else {
        observation_lanes(s, x, n, m, row, self->integral + 2 * i, o, acc);
    }
    info_lanes(s, x, n, m, row, at);
}

/* The observations (n, obs) and the info's 10 columns at every env's step; NULL on error. */
VECTOR_CLONES
static PyObject *batch_observe(BatchObject *self, PyArrayObject **obs_out) {
    const Spec *s = &self->spec;
    Py_ssize_t n = self->n;
    npy_intp od[2] = {n, s->n_obs + (s->error_integral ? 2 : 0)}, vd[1] = {n};
    PyArrayObject *obs = (PyArrayObject *)PyArray_SimpleNew(2, od, NPY_FLOAT32);
    PyObject *values = obs ? PyTuple_New(10) : NULL;
    if (values == NULL) goto fail;
    double *cols[10];
    for (int j = 0; j < 10; j++) {
        PyObject *col = PyArray_SimpleNew(1, vd, NPY_DOUBLE);
        if (col == NULL) goto fail;
        PyTuple_SET_ITEM(values, j, col);
        cols[j] = (double *)PyArray_DATA((PyArrayObject *)col);
    }
    float *o = (float *)PyArray_DATA(obs);
    for (Py_ssize_t i = 0; i < n;) {
        Py_ssize_t row = batch_row(self, i), m = run_length(self, i, NULL, 0);
        if (row < 0 || row >= s->rows) {
            PyErr_Format(PyExc_IndexError, "env %zd is past its flight's tables", i);
            goto fail;
        }
        double *at[10];
        for (int j = 0; j < 10; j++) at[j] = cols[j] + i;
        if (m == 1) /* each env of a batch of different rockets alone: one lane, known */
            observe_run(self, i, 1, row, o + i * od[1], at);
        else
            observe_run(self, i, m, row, o + i * od[1], at);
        i += m;
    }
    *obs_out = obs;
    return values;
fail:
    Py_XDECREF(obs);
    Py_XDECREF(values);
    return NULL;
}

/* The pieces of plant period p of the spec's table (faulted 0) or the fault's (1), step k of
 * slot `slot` of rockets r with the servos' `speed`: made from the rocket (pieces_of_lane)
 * and, with keep_pieces, kept for the next time (up to keep_pieces bytes for the batch), each
 * piece's A at its stages and its maps made once (lane_piece, piece_maps: the same bits). A
 * kept block is used only for the slot, step and count it was made for. */
static void batch_pieces(BatchObject *b, int faulted, const RocketsObject *r, Py_ssize_t slot,
                         Py_ssize_t k, Py_ssize_t p, const double *speed, Pieces *q) {
    pieces_of_lane(q, r, slot, k, speed);
    PieceCache *c = &b->kept[faulted];
    if (c->block == NULL || p < 0 || p >= c->n) return;
    Py_ssize_t count = q->count;
    double *block = c->block[p];
    if (block == NULL) {
        size_t bytes = (KEPT_HEADER + (size_t)count * (1 + 4 * NN + 2 * NS)) * sizeof(double);
        if (b->kept_bytes + bytes > (size_t)b->keep_pieces ||
            (block = PyMem_Malloc(bytes)) == NULL)
            return; /* made each time */
        block[0] = (double)slot, block[1] = (double)k, block[2] = (double)count;
        double *h = block + KEPT_HEADER, *a = h + count, *phi = a + count * 3 * NN;
        double *g = phi + count * NN;
        for (Py_ssize_t j = 0; j < count; j++) {
            h[j] = lane_piece(r, slot, q->edges[j], q->edges[j + 1], speed, a + j * 3 * NN);
            piece_maps(a + j * 3 * NN, h[j], phi + j * NN, g + j * 2 * NS);
        }
        c->block[p] = block;
        b->kept_bytes += bytes;
    } else if (block[0] != (double)slot || block[1] != (double)k || block[2] != (double)count) {
        return; /* made for another: made again (the vector env's periods never share) */
    }
    q->h = block + KEPT_HEADER;
    q->a = q->h + count;
    q->phi = q->a + count * 3 * NN;
    q->gamma = q->phi + count * NN;
}

/* The pieces of a run's period (its envs at plant period `period` of table t, step k0, all
 * in the slot of env i): the table's, or made from the slot's rocket (batch_pieces), made at
 * the first call (*made); NULL when t holds none and there are no rockets. */
static const Pieces *run_pieces(BatchObject *b, const TableObject *t, Py_ssize_t i,
                                Py_ssize_t k0, Py_ssize_t period, Pieces *q, int *made) {
    const int faulted = t != b->spec.table;
    const RocketsObject *own = faulted ? b->fault_slots : b->slots;
    if (t->first == NULL && own == NULL) return NULL;
    if (!*made) {
        if (t->first != NULL)
            pieces_of_table(q, t, period);
        else
            batch_pieces(b, faulted, own, batch_slot(b, i), k0, period,
                         faulted ? b->fault_speed : NULL, q);
        *made = 1;
    }
    return q;
}

/* One control period of the run of m envs from env i (at one row and plant period, all
 * live), advance_one's paths lane by lane: their drives; where the table's period is one map,
 * that map for the lanes whose flaps are clear or held still (period_map_lanes), the other
 * lanes gathered and integrated piece by piece (pieces_lanes); a period of pieces, piece by
 * piece in every lane. A lane the table cannot step (a table of maps only, or maps that
 * couple roll and pitch) goes on its own through advance_one, or stack_period by its
 * rocket. Then the rewards and the ends. Disturbed envs (disturbed_step's parts, lane by lane): the
 * drives from the states as measured, actuated; the fault's table from its onset; the
 * lanes' wind in the composed map, a lane that needs pieces with the wind on its own
 * (advance_one); with a rate limit, every lane on its own (limited_period); then a stuck flap
 * put back, the measurements, and the integrals from the measured states. 0, or -1 with an
 * exception set (a period no table or rocket holds the pieces of). */
LANES int batch_run_lanes(BatchObject *self, Py_ssize_t i, Py_ssize_t m, const double *a,
                          double *rw, npy_bool *te, npy_bool *tr) {
    const Spec *s = &self->spec;
    const Dist *dist = &self->dist;
    const int disturbed = dist->refs != NULL;
    const TableObject *t = s->table;
    Py_ssize_t n = self->n, row = batch_row(self, i), period = batch_period(self, i);
    Py_ssize_t k0 = self->k[i]; /* every lane's step (the run's row) */
    double *x = self->x + i, lim = s->lim;
    double drive[2 * RUN], out[NS * RUN], other[NS * RUN], xm[NS * RUN], w[2 * RUN];
    const double *gw = NULL;
    unsigned char done[RUN]; /* lanes whose period is in `out` */
    Pieces pieces_made; /* the run's pieces, made when a lane needs them (run_pieces) */
    int made = 0;
    if (s->lead_continuous) { /* lane by lane, the lead integrated with the plant */
        /* the table's pieces, or the envs' rocket's (Batch_init: one or the other) */
        const Pieces *q = run_pieces(self, t, i, k0, period, &pieces_made, &made);
        for (Py_ssize_t l = 0; l < m; l++)
            lead_step(s, q, row, x + l, n, a + 2 * l, self->e_prev + 2 * (i + l),
                      self->y_prev + 2 * (i + l));
        for (Py_ssize_t l = 0; l < m; l++)
            for (int j = 0; j < NS; j++) out[j * RUN + l] = x[j * n + l];
        for (Py_ssize_t l = 0; l < m; l++) done[l] = 1;
    } else if (disturbed) {
        for (Py_ssize_t l = 0; l < m; l++) sensed_state(dist, i + l, k0, x + l, n, xm + l, RUN);
        drive_lanes(s, xm, RUN, m, row, a, self->e_prev + 2 * i, self->y_prev + 2 * i, drive,
                    RUN);
        actuate_lanes(dist, i, m, k0, s->flap_drive, x, n, drive, RUN);
        t = dist_table(dist, t, k0);
        for (Py_ssize_t l = 0; l < m; l++)
            if (dist_wind(dist, i + l, k0, w + l, RUN)) gw = t->gamma_w + period * 2 * NS;
    } else {
        drive_lanes(s, x, n, m, row, a, self->e_prev + 2 * i, self->y_prev + 2 * i, drive, RUN);
    }
    /* lanes piece by piece together, without wind: by the table's pieces (blocked maps), or
     * those of the envs' rocket (one slot: the run's envs are at one plant period) */
    const RocketsObject *own = t != s->table ? self->fault_slots : self->slots;
    int pieces = gw == NULL && ((t->first != NULL && t->pieces_blocked) ||
                                (t->first == NULL && own != NULL));
    if (s->lead_continuous) {
        /* done above */
    } else if (disturbed && dist->rate_limit > 0.0) {
        memset(done, 0, m);
    } else if (t->uniform[period] && t->blocked) {
        period_map_lanes(t, period, x, n, drive, RUN, m, lim, gw, w, RUN, out, RUN, done);
        Py_ssize_t idx[RUN], nq = 0; /* the other lanes, piece by piece */
        for (Py_ssize_t l = 0; l < m && pieces; l++)
            if (!done[l]) idx[nq++] = l;
        if (nq > 0) {
            double xq[NS * RUN], dq[2 * RUN], oq[NS * RUN];
            for (Py_ssize_t p = 0; p < nq; p++) {
                for (int j = 0; j < NS; j++) xq[j * RUN + p] = x[j * n + idx[p]];
                dq[p] = drive[idx[p]];
                dq[RUN + p] = drive[RUN + idx[p]];
            }
            pieces_lanes(run_pieces(self, t, i, k0, period, &pieces_made, &made), xq, RUN, dq,
                         RUN, nq, lim, oq, other);
            for (Py_ssize_t p = 0; p < nq; p++) {
                for (int j = 0; j < NS; j++) out[j * RUN + idx[p]] = oq[j * RUN + p];
                done[idx[p]] = 1;
            }
        }
    } else if (!t->uniform[period] && pieces) {
        pieces_lanes(run_pieces(self, t, i, k0, period, &pieces_made, &made), x, n, drive, RUN,
                     m, lim, out, other);
        memset(done, 1, m);
    } else {
        memset(done, 0, m);
    }
    for (Py_ssize_t l = 0; l < m; l++) { /* the rest on their own */
        if (done[l]) continue;
        double xl[NS], dl[2] = {drive[l], drive[RUN + l]}, ol[NS];
        double wl[2] = {w[l], w[RUN + l]}, *wp = gw != NULL ? wl : NULL;
        for (int j = 0; j < NS; j++) xl[j] = x[j * n + l];
        const Pieces *q = NULL; /* the period's pieces, the table's or the envs' rocket's */
        if (disturbed && dist->rate_limit > 0.0) {
            q = run_pieces(self, t, i, k0, period, &pieces_made, &made);
            if (limited_period(t, period, q, xl, dl, lim, dist->rate_limit, wp, ol) < 0) {
                PyErr_SetString(PyExc_RuntimeError, "Batch: a period needs pieces; no rockets");
                return -1;
            }
        } else if (advance_one(t, xl, dl, period, lim, wp, ol)) {
            q = run_pieces(self, t, i, k0, period, &pieces_made, &made);
            if (q == NULL) {
                PyErr_SetString(PyExc_RuntimeError, "Batch: a period needs pieces; no rockets");
                return -1;
            }
            stack_period(q, xl, dl, lim, wp, ol);
        }
        for (int j = 0; j < NS; j++) out[j * RUN + l] = ol[j];
    }
    if (disturbed)
        for (Py_ssize_t l = 0; l < m; l++) dist_stuck(dist, i + l, k0, out + l, RUN);
    for (int j = 0; j < NS; j++) memcpy(x + j * n, out + j * RUN, m * sizeof(double));
    if (disturbed) { /* the step's measurements, and the integrals of the measured errors */
        double t_next = s->info_table[(row + 1) * 6];
        for (Py_ssize_t l = 0; l < m; l++) {
            measure(dist, i + l, k0, t_next, x + l, n);
            sensed_state(dist, i + l, k0 + 1, x + l, n, xm + l, RUN);
        }
        reward_lanes(s, x, n, m, row + 1, xm, RUN, self->integral + 2 * i, rw);
    } else {
        reward_lanes(s, x, n, m, row + 1, x, n, self->integral + 2 * i, rw);
    }
    unsigned char lost[RUN];
    lost_lanes(s, x, n, m, row + 1, lost);
    npy_int64 *restrict k = self->k + i, *restrict steps = self->steps + i;
    npy_int64 *restrict first = self->lost ? self->lost + i : NULL;
    const npy_int64 *last = self->n_steps ? self->n_steps + i : NULL, end = s->rows - 1;
    const npy_int64 max_steps = self->max_steps;
    const int stop = s->terminate_on_loss;
    for (Py_ssize_t l = 0; l < m; l++) {
        k[l] += 1;
        steps[l] += 1;
        if (first && lost[l] && first[l] < 0) first[l] = k[l];
        te[l] = k[l] >= (last ? last[l] : end) || (stop && lost[l]);
        tr[l] = max_steps >= 0 && steps[l] >= max_steps;
    }
    return 0;
}

/* batch_run_lanes of the run of m envs from env i; a run of one env (each env of a batch
 * of different rockets steps alone) with the lane loops' length known, the same operations. */
VECTOR_CLONES
static int batch_run(BatchObject *self, Py_ssize_t i, Py_ssize_t m, const double *a,
                     double *rw, npy_bool *te, npy_bool *tr) {
    if (m < 1 || m > RUN) { /* run_length's runs (and the lane buffers' room) */
        PyErr_SetString(PyExc_SystemError, "Batch: a run of 1 to RUN envs");
        return -1;
    }
    if (m == 1) return batch_run_lanes(self, i, 1, a, rw, te, tr);
    return batch_run_lanes(self, i, m, a, rw, te, tr);
}

/* The lanes `lanes` (m of them, lane j at period ks[j]) of `r` gathered into `g`, lane j of
 * g being lane lanes[j] of r: their constants, and the profile rows each one's period reads
 * (its grid intervals, one more each side: `span` rows from row0[j]) into `buf` (room for
 * (N_CONSTS + 2 * span) * m). */
static void gather_lanes(const RocketsObject *r, const Py_ssize_t *lanes, Py_ssize_t m,
                         const npy_int64 *ks, Py_ssize_t span, double *buf, npy_int64 *n_grid,
                         npy_int64 *row0, RocketsObject *g) {
    double *c = buf, *vel = c + N_CONSTS * m, *slope = vel + span * m;
    for (int q = 0; q < N_CONSTS; q++)
        for (Py_ssize_t j = 0; j < m; j++) c[q * m + j] = r->c[q * r->n + lanes[j]];
    for (Py_ssize_t j = 0; j < m; j++) {
        Py_ssize_t lo = grid_index((double)ks[j] * r->period, r->dt) - 1;
        lo = lo < 0 ? 0 : lo;
        Py_ssize_t hi = lo + span < r->rows ? lo + span : r->rows;
        for (Py_ssize_t row = lo; row < hi; row++) {
            vel[(row - lo) * m + j] = r->vel[row * r->rs + lanes[j] * r->ls];
            slope[(row - lo) * m + j] = r->slope[row * r->rs + lanes[j] * r->ls];
        }
        for (Py_ssize_t row = hi; row < lo + span; row++)
            vel[(row - lo) * m + j] = slope[(row - lo) * m + j] = 0.0;
        n_grid[j] = r->n_grid[lanes[j]];
        row0[j] = lo;
    }
    *g = *r;
    g->arrays = NULL;
    g->c = c, g->vel = vel, g->slope = slope, g->n_grid = n_grid, g->row0 = row0;
    g->n = m, g->rows = span, g->rs = m, g->ls = 1;
}

/* One control period of every live env of a batch with rockets flown directly: the envs
 * whose rockets are flown directly (direct[i]) in runs of RUN in the order of their steps,
 * gathered (gather_lanes), their periods by direct_period (each lane what it is alone); the
 * others, env by env, by the table. The drives, rewards and ends env by env (each env has its
 * own rows). Disturbed envs as disturbed_step flies them: the drives from the states as
 * measured, actuated, the wind held over the period, a weak flap's rockets (fault_rockets)
 * or a slow servo's speeds (fault_speed) from the onset (a run split there; the envs by the
 * table by the fault's table), a servo rate limit lane by lane by the lane's pieces (the
 * lanes past no limit directly, together), then a stuck flap put
 * back, the measurements and the integrals from the measured states. 0, or -1 with an
 * exception set (MemoryError, or a table that lacks a period's pieces). */
VECTOR_CLONES
static int batch_direct(BatchObject *self, const double *a, const npy_bool *live, double *rw,
                        npy_bool *te, npy_bool *tr) {
    const Spec *s = &self->spec;
    const TableObject *t = s->table;
    const RocketsObject *r = self->rockets;
    const Dist *dist = &self->dist;
    const int disturbed = dist->refs != NULL;
    int windy = 0;
    Py_ssize_t n = self->n, kmax = 0, count = 0;
    double lim = s->lim;
    npy_int64 *k = self->k, *steps = self->steps;
    const npy_int64 max_steps = self->max_steps;
    for (Py_ssize_t i = 0; i < n; i++)
        if ((live == NULL || live[i]) && self->direct[i] && k[i] > kmax) kmax = k[i];
    /* the rows a period's stages read: its grid intervals and one more each side */
    Py_ssize_t span = (Py_ssize_t)(r->period / r->dt) + 4;
    Py_ssize_t *order = PyMem_Malloc((n + kmax + 2) * sizeof(Py_ssize_t));
    double *drive = PyMem_Malloc(4 * n * sizeof(double)), *wind = drive + 2 * n;
    double *buf = PyMem_Malloc((N_CONSTS + 2 * span) * RUN * sizeof(double));
    if (order == NULL || drive == NULL || buf == NULL) {
        PyMem_Free(order);
        PyMem_Free(drive);
        PyMem_Free(buf);
        PyErr_NoMemory();
        return -1;
    }
    Py_ssize_t *first = order + n; /* counting sort of the direct envs by step */
    memset(first, 0, (kmax + 2) * sizeof(Py_ssize_t));
    for (Py_ssize_t i = 0; i < n; i++) {
        if (live != NULL && !live[i]) continue;
        double xm[NS];
        if (disturbed) sensed_state(dist, i, k[i], self->x + i, n, xm, 1);
        drive_lanes(s, disturbed ? xm : self->x + i, disturbed ? 1 : n, 1, batch_row(self, i),
                    a + 2 * i, self->e_prev + 2 * i, self->y_prev + 2 * i, drive + i, n);
        if (disturbed) {
            actuate_lanes(dist, i, 1, k[i], s->flap_drive, self->x + i, n, drive + i, n);
            windy |= dist_wind(dist, i, k[i], wind + i, n);
        }
        if (self->direct[i]) first[k[i] + 1]++, count++;
    }
    for (Py_ssize_t q = 0; q <= kmax; q++) first[q + 1] += first[q];
    for (Py_ssize_t i = 0; i < n; i++)
        if ((live == NULL || live[i]) && self->direct[i]) order[first[k[i]]++] = i;
    double xg[NS * RUN], dg[2 * RUN], wg[2 * RUN], out[NS * RUN];
    npy_int64 n_grid[RUN], row0[RUN], ks[RUN];
    RocketsObject g;
    for (Py_ssize_t p = 0; p < count;) { /* up to RUN envs, in the order of their steps */
        Py_ssize_t m = count - p < RUN ? count - p : RUN;
        const Py_ssize_t *lanes = order + p;
        /* from its onset a fault's rockets (a weak flap's) or servo speeds (a slow servo's) */
        int faulted = fault_acts(dist, k[lanes[0]]);
        for (Py_ssize_t j = 1; j < m; j++) /* the run ends where the fault's onset divides it */
            if (fault_acts(dist, k[lanes[j]]) != faulted) {
                m = j;
                break;
            }
        const RocketsObject *src = faulted && self->fault_rockets ? self->fault_rockets : r;
        for (Py_ssize_t j = 0; j < m; j++) {
            for (int q = 0; q < NS; q++) xg[q * RUN + j] = self->x[q * n + lanes[j]];
            dg[j] = drive[lanes[j]];
            dg[RUN + j] = drive[n + lanes[j]];
            wg[j] = windy ? wind[lanes[j]] : 0.0;
            wg[RUN + j] = windy ? wind[n + lanes[j]] : 0.0;
            ks[j] = k[lanes[j]];
        }
        gather_lanes(src, lanes, m, ks, span, buf, n_grid, row0, &g);
        const double *speed = faulted ? self->fault_speed : NULL;
        unsigned char limited[RUN]; /* a lane whose servo met the rate limit, in lim_out */
        double lim_out[NS * RUN];
        int any_plain = !disturbed || dist->rate_limit <= 0.0;
        for (Py_ssize_t j = 0; j < m; j++) limited[j] = 0;
        for (Py_ssize_t j = 0; j < m && !any_plain; j++) { /* as disturbed_advance, lane by lane */
            double xl[NS], dl[2] = {dg[j], dg[RUN + j]}, wl[2] = {wg[j], wg[RUN + j]}, ol[NS];
            for (int s = 0; s < NS; s++) xl[s] = xg[s * RUN + j];
            limited[j] = !lane_rate_limited(dist, &g, j, ks[j], speed, xl, dl, lim,
                                            windy ? wl : NULL, ol);
            for (int s = 0; s < NS && limited[j]; s++) lim_out[s * RUN + j] = ol[s];
        }
        for (Py_ssize_t j = 0; j < m && !any_plain; j++) any_plain = !limited[j];
        if (any_plain) /* the lanes past no limit, directly (each lane what it is alone) */
            direct_period(&g, 0, m, ks, xg, RUN, dg, RUN, windy ? wg : NULL, speed, lim, out);
        for (Py_ssize_t j = 0; j < m; j++)
            for (int q = 0; q < NS; q++)
                self->x[q * n + lanes[j]] = limited[j] ? lim_out[q * RUN + j] : out[q * RUN + j];
        p += m;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        if ((live != NULL && !live[i])) continue;
        if (!self->direct[i]) { /* by the table, which holds the pieces */
            double xl[NS], dl[2] = {drive[i], drive[n + i]}, ol[NS];
            double wl[2] = {windy ? wind[i] : 0.0, windy ? wind[n + i] : 0.0};
            for (int j = 0; j < NS; j++) xl[j] = self->x[j * n + i];
            Py_ssize_t pi = batch_period(self, i);
            if (disturbed ? dist_table_period(dist, dist_table(dist, t, k[i]), pi, xl, dl, lim,
                                              windy ? wl : NULL, ol)
                          : advance_one(t, xl, dl, pi, lim, NULL, ol)) {
                PyMem_Free(order);
                PyMem_Free(drive);
                PyMem_Free(buf);
                PyErr_SetString(PyExc_RuntimeError, "Batch: a period needs pieces the table "
                                                    "lacks");
                return -1;
            }
            for (int j = 0; j < NS; j++) self->x[j * n + i] = ol[j];
        }
        Py_ssize_t row = batch_row(self, i);
        double xm[NS];
        if (disturbed) { /* the step's measurement, and the integrals of the measured errors */
            dist_stuck(dist, i, k[i], self->x + i, n);
            measure(dist, i, k[i], s->info_table[(row + 1) * 6], self->x + i, n);
            sensed_state(dist, i, k[i] + 1, self->x + i, n, xm, 1);
        }
        reward_lanes(s, self->x + i, n, 1, row + 1, disturbed ? xm : self->x + i,
                     disturbed ? 1 : n, self->integral + 2 * i, rw + i);
        unsigned char lost;
        lost_lanes(s, self->x + i, n, 1, row + 1, &lost);
        k[i] += 1;
        steps[i] += 1;
        if (self->lost != NULL && lost && self->lost[i] < 0) self->lost[i] = k[i];
        te[i] = k[i] >= self->n_steps[i] || (s->terminate_on_loss && lost);
        tr[i] = max_steps >= 0 && steps[i] >= max_steps;
    }
    PyMem_Free(order);
    PyMem_Free(drive);
    PyMem_Free(buf);
    return 0;
}

/* Copy the envs' buffers (states, lead filter memory, integrals, steps, lost steps, and the
 * disturbances' turbulence, gyro drift, deadband and stuck flap) into
 * `saved`, or with `restore` back from it. */
static void batch_buffers(BatchObject *b, char *saved, int restore) {
    Py_ssize_t n = b->n;
    const Dist *d = &b->dist; /* its per-env state (a step rewrites the measurements it reads) */
    void *buffers[11] = {b->x,     b->e_prev,     b->y_prev,   b->integral, b->k,   b->steps,
                         b->lost,  d->turbulence, d->drift,    d->held,     d->stuck};
    size_t sizes[11] = {NS * sizeof(double), 2 * sizeof(double), 2 * sizeof(double),
                        2 * sizeof(double),  sizeof(npy_int64),  sizeof(npy_int64),
                        sizeof(npy_int64),   sizeof(double),     2 * sizeof(double),
                        2 * sizeof(double),  sizeof(double)};
    for (int j = 0; j < 11; j++) {
        if (buffers[j] == NULL) continue; /* lost, or no disturbances: not kept */
        size_t bytes = n * sizes[j];
        if (restore)
            memcpy(buffers[j], saved, bytes);
        else
            memcpy(saved, buffers[j], bytes);
        saved += bytes;
    }
}

static PyObject *Batch_step(BatchObject *self, PyObject *args) {
    PyObject *actions, *live_o = Py_None;
    if (!PyArg_ParseTuple(args, "O|O", &actions, &live_o)) return NULL;
    if (self->arrays == NULL) {
        PyErr_SetString(PyExc_ValueError, "the Batch is not initialised");
        return NULL;
    }
    const Spec *s = &self->spec;
    Py_ssize_t n = self->n;
    const npy_bool *live = NULL;
    if (live_o != Py_None) {
        PyArrayObject *l = (PyArrayObject *)live_o;
        if (!PyArray_Check(live_o) || PyArray_TYPE(l) != NPY_BOOL || PyArray_NDIM(l) != 1 ||
            PyArray_DIM(l, 0) != n || !PyArray_IS_C_CONTIGUOUS(l)) {
            PyErr_SetString(PyExc_ValueError, "live must be a bool array of shape (n,)");
            return NULL;
        }
        live = (const npy_bool *)PyArray_DATA(l);
    }
    /* Every index checked before anything moves. The loop below is the check and names a bad
     * env; for the nominal flights (k alone gives row and period) one sweep over k first
     * proves them all in range, which skips it. */
    int checked = 0;
    if (self->rows == NULL && self->periods == NULL && self->n_steps == NULL) {
        npy_int64 bad = 0, end = s->rows - 2, top = s->table->n_periods - 1;
        if (top < end) end = top;
        for (Py_ssize_t i = 0; i < n; i++)
            bad |= (live == NULL || live[i]) & ((self->k[i] < 0) | (self->k[i] > end));
        checked = !bad;
    }
    for (Py_ssize_t i = 0; i < n && !checked; i++) {
        if (live != NULL && !live[i]) continue;
        Py_ssize_t row = batch_row(self, i), k = self->k[i], period = batch_period(self, i);
        Py_ssize_t last = self->n_steps ? self->n_steps[i] : s->rows - 1;
        int direct = self->direct != NULL && self->direct[i]; /* its rocket's own steps */
        if (k < 0 || row < 0 || row + 1 >= s->rows || k >= last ||
            (!direct && (period < 0 || period >= s->table->n_periods))) {
            PyErr_Format(PyExc_IndexError, "env %zd at step %zd is past its flight's tables", i, k);
            return NULL;
        }
    }
    /* A step may fail part-way (a period needs pieces no table or rocket holds): the envs'
     * buffers are then put back as they were, so a failed step changes nothing. */
    char *backup = NULL;
    double *a = PyMem_Malloc(2 * n * sizeof(double));
    if (a == NULL) return PyErr_NoMemory();
    /* a period may need its pieces */
    if (s->table->first == NULL) {
        backup = PyMem_Malloc(n * ((NS + 12) * sizeof(double) + 3 * sizeof(npy_int64)));
        if (backup == NULL) {
            PyMem_Free(a);
            return PyErr_NoMemory();
        }
        batch_buffers(self, backup, 0);
    }
    npy_intp dims[1] = {n};
    PyArrayObject *reward = NULL, *term = NULL, *trunc = NULL, *obs = NULL;
    PyObject *values = NULL;
    int far;
    if (read_actions(s, actions, n, 1, a, &far) < 0) goto fail;
    if (far && s->gain_mode && !self->warned) {
        self->warned = 1;
        if (PyErr_WarnEx(PyExc_UserWarning, RAW_GAIN_WARNING, 1) < 0) goto fail;
    }
    reward = (PyArrayObject *)PyArray_ZEROS(1, dims, NPY_DOUBLE, 0);
    term = reward ? (PyArrayObject *)PyArray_ZEROS(1, dims, NPY_BOOL, 0) : NULL;
    trunc = term ? (PyArrayObject *)PyArray_ZEROS(1, dims, NPY_BOOL, 0) : NULL;
    if (trunc == NULL) goto fail;
    double *rw = (double *)PyArray_DATA(reward);
    npy_bool *te = (npy_bool *)PyArray_DATA(term), *tr = (npy_bool *)PyArray_DATA(trunc);
    Py_ssize_t ended = 0;
    if (self->rockets != NULL) {
        if (batch_direct(self, a, live, rw, te, tr) < 0) goto fail;
        for (Py_ssize_t l = 0; l < n; l++) ended += te[l] | tr[l];
    }
    for (Py_ssize_t i = 0; i < n && self->rockets == NULL;) {
        if (live != NULL && !live[i]) {
            i++;
            continue;
        }
        Py_ssize_t m = run_length(self, i, live, 1);
        if (batch_run(self, i, m, a + 2 * i, rw + i, te + i, tr + i) < 0) goto fail;
        for (Py_ssize_t l = i; l < i + m; l++) ended += te[l] | tr[l];
        i += m;
    }
    values = batch_observe(self, &obs);
    if (values == NULL) goto fail;
    PyMem_Free(a);
    PyMem_Free(backup);
    return Py_BuildValue("(NNNNNn)", obs, reward, term, trunc, values, ended);
fail:
    if (backup != NULL) {
        batch_buffers(self, backup, 1);
        PyMem_Free(backup);
    }
    PyMem_Free(a);
    Py_XDECREF(reward);
    Py_XDECREF(term);
    Py_XDECREF(trunc);
    return NULL;
}

static PyObject *Batch_observe(BatchObject *self, PyObject *Py_UNUSED(ignored)) {
    if (self->arrays == NULL) {
        PyErr_SetString(PyExc_ValueError, "the Batch is not initialised");
        return NULL;
    }
    PyArrayObject *obs = NULL;
    PyObject *values = batch_observe(self, &obs);
    if (values == NULL) return NULL;
    return Py_BuildValue("(NN)", obs, values);
}

static PyMethodDef Batch_methods[] = {
    {"step", (PyCFunction)Batch_step, METH_VARARGS,
     "step(actions, live=None)\n--\n\nOne control period of every env (of the ``live`` ones "
     "only, a bool mask), then every env's observation and info: ``(obs, reward, terminated, "
     "truncated, values, ended)``, ``ended`` the number of envs terminated or truncated; "
     "reward and ends are zero and False for the others."},
    {"observe", (PyCFunction)Batch_observe, METH_NOARGS,
     "observe()\n--\n\nThe observations ``(n, obs)`` float32 and the info's 10 values, one "
     "``(n,)`` array each, at every env's step."},
    {NULL, NULL, 0, NULL}};

static PyTypeObject BatchType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "rocket_env._kernel.Batch",
    .tp_doc = PyDoc_STR("The vector env's flights and step (rocket_env.vector builds it): "
                        "Batch(spec, x, k, steps, e_prev, y_prev, integral, max_steps, rows=None, "
                        "periods=None, n_steps=None, pieces=None), x state-major (9, n)."),
    .tp_basicsize = sizeof(BatchObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Batch_init,
    .tp_dealloc = (destructor)Batch_dealloc,
    .tp_methods = Batch_methods,
};
