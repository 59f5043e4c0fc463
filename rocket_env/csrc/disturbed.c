/* A part of rocket_env/_kernel.c, which includes its parts in order into one translation
 * unit: not compiled alone. */

/* ---------------------------------------------------------------------------------------- */
/* Disturbances and a fault (rocket_env.disturbances): what a disturbed flight adds          */

/* A disturbed flight (rocket_env.env's ## Disturbances and faults) steps as the plain one,
 * with: the drive computed from the state as measured (gyro errors, delay); the drives the
 * servos get changed by fin mixing, the deadband and the fault (tests/python_step.py: _actuate);
 * the period integrated with the wind held over it, by the fault's own table from its onset,
 * or with the servo rate limit (limited_period); a stuck flap put
 * back where it stuck; the measurement at the step's end; the observations and the error
 * integrals from the measured state, the reward, info and loss from the true one. One env at
 * a time (its lane functions with one lane), the single env's and the vector env's alike,
 * so that env i of a vector env is the single env to the bit. The per-env arrays are the
 * envs' own (each env draws its turbulence and gyro noise at its reset), read and written in
 * place; rocket_env.env.disturbed_spec fills them by name. */

enum { FAULT_NONE, FAULT_STUCK, FAULT_WEAK, FAULT_SLOW }; /* rocket_env.disturbances.FAULT_KINDS */
static const char *const FAULT_NAMES[] = {"stuck", "weak", "slow", NULL};

typedef struct {
    PyObject *refs;         /* the spec's objects, kept alive; NULL: no disturbance, no fault */
    Py_ssize_t n;           /* envs */
    Py_ssize_t delay;       /* measurement delay (control steps) */
    int fin_mixing, has_deadband;
    double deadband;        /* c0 times the band (rad): a drive moved past it is taken */
    double rate_limit;      /* flap rate limit (rad/s), 0: none */
    int fault, fault_index; /* FAULT_*, its channel (0 roll, 1 pitch) */
    Py_ssize_t fault_step;  /* the control step from which the fault acts */
    double slow_gain;       /* a slow servo's drive scale, factor ** 2 */
    double c0;              /* the servo's stiffness */
    TableObject *fault_table; /* or NULL: the table flown from the fault's onset */
    const double *fixed_wind; /* (wind_rows, 2): the gust and misalignment per period, or NULL */
    Py_ssize_t wind_rows;
    int turbulent, sensors;  /* turbulence on; gyro errors or delay (meas kept) */
    double phi, root;        /* the turbulence's x_{k+1} = phi x_k + root z_{k+1} */
    double bias[2], noise;   /* the gyros' rate biases (rad/s), the noise's deviation */
    double period;           /* the control period (s) */
    const double *normals;   /* (n, 3 rows): each flight's draws, turbulence then gyro noise */
    double *turbulence;      /* (n,): the turbulence at the env's step */
    double *drift;           /* (n, 2): the gyros' summed rate errors less their bias */
    double *meas;            /* (n, rows, 4) measurements, or NULL */
    Py_ssize_t rows;         /* each flight's control samples in normals and meas */
    double *held, *stuck;    /* (n, 2) the deadband's held drives, (n,) a stuck flap's angle */
} Dist;

static void dist_clear(Dist *d) {
    Py_CLEAR(d->refs);
    memset(d, 0, sizeof *d);
}

static const char *const DIST_KEYS[] = {
    "delay_steps", "fin_mixing",  "deadband",         "rate_limit",
    "fault",       "fault_index", "fault_step",       "slow_gain",  "c0",
    "fault_table", "fixed_wind",  "turbulence_model", "gyro",       "period",
    "normals",     "turbulence",  "drift",            "meas",       "held_drive",
    "stuck",       NULL};

/* An optional float64 array of the spec (None: NULL, *ok stays 1). */
static double *dist_array(PyObject *spec, const char *key, int ndim, const npy_intp *dims,
                          int writeable, int *ok) {
    PyObject *v = spec_item(spec, key);
    if (v == Py_None) return NULL;
    double *p = own_data(v, ndim, dims, writeable, key);
    if (p == NULL) *ok = 0;
    return p;
}

/* Parse a disturbed spec (rocket_env.env.disturbed_spec: a dict, every key of DIST_KEYS) for
 * n envs; None: no disturbance and no fault. 0, or -1 with an exception set. */
static int dist_parse(Dist *d, PyObject *spec, Py_ssize_t n) {
    dist_clear(d);
    if (spec == Py_None) return 0;
    if (spec_keys(spec, "disturbed", DIST_KEYS) < 0) return -1;
    PyObject *delay = spec_item(spec, "delay_steps"), *mixing = spec_item(spec, "fin_mixing");
    PyObject *band = spec_item(spec, "deadband"), *rate = spec_item(spec, "rate_limit");
    PyObject *fault = spec_item(spec, "fault");
    PyObject *index = spec_item(spec, "fault_index"), *step = spec_item(spec, "fault_step");
    PyObject *gain = spec_item(spec, "slow_gain"), *c0 = spec_item(spec, "c0");
    PyObject *table = spec_item(spec, "fault_table"), *model = spec_item(spec, "turbulence_model");
    PyObject *gyro = spec_item(spec, "gyro"), *period = spec_item(spec, "period");
    d->turbulent = model != Py_None;
    if (d->turbulent && !PyArg_ParseTuple(model, "dd;turbulence_model: (phi, root)", &d->phi,
                                          &d->root))
        return -1;
    d->sensors = gyro != Py_None;
    if (d->sensors && !PyArg_ParseTuple(gyro, "ddd;gyro: (roll bias, pitch bias, noise)",
                                        &d->bias[0], &d->bias[1], &d->noise))
        return -1;
    d->period = PyFloat_AsDouble(period);
    d->n = n;
    d->delay = PyNumber_AsSsize_t(delay, PyExc_OverflowError);
    d->fault_index = (int)PyLong_AsLong(index);
    d->fault_step = PyNumber_AsSsize_t(step, PyExc_OverflowError);
    d->fin_mixing = PyObject_IsTrue(mixing);
    d->has_deadband = band != Py_None;
    d->deadband = band == Py_None ? 0.0 : PyFloat_AsDouble(band);
    d->rate_limit = PyFloat_AsDouble(rate);
    d->slow_gain = PyFloat_AsDouble(gain);
    d->c0 = PyFloat_AsDouble(c0);
    if (PyErr_Occurred()) return -1;
    if (d->delay < 0 || d->fault_index < 0 || d->fault_index > 1 || d->fault_step < 0 ||
        !(d->rate_limit >= 0.0) || !(d->c0 > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "disturbed: delay_steps, fault_step >= 0, "
                                          "fault_index 0 or 1, rate_limit >= 0, c0 > 0");
        return -1;
    }
    d->fault = FAULT_NONE;
    if (fault != Py_None) {
        const char *kind = PyUnicode_Check(fault) ? PyUnicode_AsUTF8(fault) : NULL;
        for (int j = 0; kind != NULL && FAULT_NAMES[j] != NULL; j++)
            if (strcmp(kind, FAULT_NAMES[j]) == 0) d->fault = j + 1;
        if (d->fault == FAULT_NONE) {
            PyErr_Format(PyExc_ValueError, "disturbed: fault %R is not one of stuck, weak, "
                                           "slow (or None)", fault);
            return -1;
        }
    }
    if (table != Py_None &&
        (!PyObject_TypeCheck(table, &TableType) || ((TableObject *)table)->arrays == NULL)) {
        PyErr_SetString(PyExc_ValueError, "disturbed: fault_table must be a Table, or None");
        return -1;
    }
    int ok = 1;
    npy_intp dw[2] = {-1, 2}, dz[2] = {n, -1}, dh[2] = {n, 2}, ds[1] = {n};
    d->fixed_wind = dist_array(spec, "fixed_wind", 2, dw, 0, &ok);
    d->normals = ok ? dist_array(spec, "normals", 2, dz, 0, &ok) : NULL;
    if (!ok) return -1;
    d->rows = d->normals ? PyArray_DIM((PyArrayObject *)PyDict_GetItemString(spec, "normals"), 1)
                         : 0;
    if (d->rows % 3 != 0) {
        PyErr_SetString(PyExc_ValueError, "disturbed: normals must hold 3 draws a sample");
        return -1;
    }
    d->rows /= 3;
    npy_intp dm[3] = {n, d->rows, 4};
    d->meas = dist_array(spec, "meas", 3, dm, 1, &ok);
    d->turbulence = ok ? dist_array(spec, "turbulence", 1, ds, 1, &ok) : NULL;
    d->drift = ok ? dist_array(spec, "drift", 2, dh, 1, &ok) : NULL;
    d->held = ok ? dist_array(spec, "held_drive", 2, dh, 1, &ok) : NULL;
    d->stuck = ok ? dist_array(spec, "stuck", 1, ds, 1, &ok) : NULL;
    if (!ok) return -1;
    if (d->normals == NULL || d->turbulence == NULL || d->drift == NULL || d->held == NULL ||
        d->stuck == NULL || d->sensors != (d->meas != NULL) ||
        (d->turbulent && d->fixed_wind == NULL) || !(d->period > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "disturbed: normals, turbulence, drift, held_drive and "
                                          "stuck are needed, meas with gyro, fixed_wind with "
                                          "turbulence_model; period > 0");
        return -1;
    }
    d->wind_rows = d->fixed_wind
                       ? PyArray_DIM((PyArrayObject *)PyDict_GetItemString(spec, "fixed_wind"), 0)
                       : 0;
    d->fault_table = table == Py_None ? NULL : (TableObject *)table;
    d->refs = PyDict_Copy(spec); /* keeps every object above alive */
    return d->refs == NULL ? -1 : 0;
}

/* Whether the spec's disturbances fit flights of `rows` control samples flown by `table`
 * (its periods, and the wind's columns where there is wind). 0, or -1 with ValueError. */
static int dist_fits(const Dist *d, const TableObject *table, Py_ssize_t rows) {
    if (d->refs == NULL) return 0;
    const TableObject *f = d->fault_table;
    int ok = d->rows >= rows && (d->fixed_wind == NULL || d->wind_rows >= rows - 1);
    ok &= d->fixed_wind == NULL || (table->gamma_w != NULL && (f == NULL || f->gamma_w != NULL));
    ok &= f == NULL || f->n_periods >= table->n_periods;
    if (!ok) {
        PyErr_SetString(PyExc_ValueError, "disturbed: the wind, gyro and meas arrays must hold "
                                          "the flights' rows, the tables their periods (and "
                                          "with wind, its columns)");
        return -1;
    }
    return 0;
}

/* numpy's clip of one float: np.maximum with lo, then np.minimum with hi (their handling of
 * ties and signed zeros: the first argument when equal). */
static inline double np_clip(double v, double lo, double hi) {
    double t = (v >= lo || isnan(v)) ? v : lo;
    return (t <= hi || isnan(t)) ? t : hi;
}

/* The state env i's flight computer knows at step k (rocket_env.env's _measured_state): the
 * true one (x at stride xs), its angles and rates replaced by those measured `delay` steps
 * before when there are sensor errors; into out (9 contiguous, or at stride os). */
static inline void sensed_state(const Dist *d, Py_ssize_t i, Py_ssize_t k, const double *x,
                                Py_ssize_t xs, double *out, Py_ssize_t os) {
    for (int j = 0; j < NS; j++) out[j * os] = x[j * xs];
    if (d->meas == NULL) return;
    Py_ssize_t at = k - d->delay < 0 ? 0 : k - d->delay;
    const double *m = d->meas + (i * d->rows + at) * 4;
    out[2 * os] = m[0];
    out[7 * os] = m[1];
    out[3 * os] = m[2];
    out[8 * os] = m[3];
}

/* Env i's step from k to k + 1 (time t, the control time of k + 1) for its draws: the
 * turbulence at k + 1, and what its gyros give there (rocket_env.env's _measure), the gyro
 * errors made as FlightDisturbances.gyro_of makes them (each rate's bias plus its noise, each
 * angle's error the bias times t plus the period times the sum of the rate errors less the
 * bias so far, summed in the same order as np.cumsum). x: the state at k + 1, at stride xs. */
static inline void measure(const Dist *d, Py_ssize_t i, Py_ssize_t k, double t, const double *x,
                           Py_ssize_t xs) {
    const double *z = d->normals + i * 3 * d->rows;
    if (d->turbulent) d->turbulence[i] = d->phi * d->turbulence[i] + d->root * z[k + 1];
    if (d->meas == NULL) return;
    const double *noise = z + d->rows;
    double *m = d->meas + (i * d->rows + k + 1) * 4, *drift = d->drift + 2 * i;
    static const int angle_at[2] = {2, 7}, rate_at[2] = {3, 8};
    for (int c = 0; c < 2; c++) {
        double bias = d->bias[c], before = bias + d->noise * noise[2 * k + c];
        drift[c] += before - bias;
        double angle = bias * t + d->period * drift[c];
        double rate = bias + d->noise * noise[2 * (k + 1) + c];
        m[c] = x[angle_at[c] * xs] + angle;
        m[2 + c] = x[rate_at[c] * xs] + rate;
    }
}

/* Whether the fault of d acts at step k (from its onset; never without one). */
static inline int fault_acts(const Dist *d, Py_ssize_t k) {
    return d->fault != FAULT_NONE && k >= d->fault_step;
}

/* tests/python_step.py's _actuate for envs i..i+m-1 at step k (lanes of one step: the same
 * branches), in place: the drives the servos get (fin mixing, deadband, the fault; lane l's
 * drive c at drive[c * ds + l]); a flap that sticks now (k the onset) has its angle kept and
 * its rate zeroed in x (lane l's state j at x[j * xs + l]). Lane by lane, without branches. */
LANES void actuate_lanes(const Dist *d, Py_ssize_t i, Py_ssize_t m, Py_ssize_t k,
                         double flap_drive, double *x, Py_ssize_t xs, double *drive,
                         Py_ssize_t ds) {
    int active = fault_acts(d, k);
    int stuck = active && d->fault == FAULT_STUCK ? d->fault_index : -1;
    double *const ch[2] = {drive, drive + ds}; /* each channel's lanes */
    const double *angle = d->stuck + i;
    if (stuck >= 0) {
        int flap = FLAPS[stuck];
        if (k == d->fault_step) /* frozen: rate zeroed, held by c0 delta */
            for (Py_ssize_t l = 0; l < m; l++) {
                d->stuck[i + l] = x[flap * xs + l];
                x[(flap + 1) * xs + l] = 0.0;
            }
        for (Py_ssize_t l = 0; l < m; l++) ch[stuck][l] = d->c0 * angle[l];
    }
    if (d->fin_mixing) { /* pitch first; a stuck flap's channel holds its share first */
        int first = stuck < 0 ? 1 : stuck;
        double *lead_ch = ch[first], *rest = ch[1 - first];
        for (Py_ssize_t l = 0; l < m; l++) {
            double lead = np_clip(lead_ch[l], -flap_drive, flap_drive);
            double room = flap_drive - fabs(lead);
            room = 0.0 > room ? 0.0 : room; /* Python's max(room, 0.0) */
            lead_ch[l] = lead;
            rest[l] = np_clip(rest[l], -room, room);
        }
    }
    if (d->has_deadband)
        for (int j = 0; j < 2; j++)
            for (Py_ssize_t l = 0; l < m; l++) {
                double *held = d->held + 2 * (i + l) + j, e = ch[j][l];
                *held = fabs(e - *held) > d->deadband ? e : *held;
                ch[j][l] = *held;
            }
    if (stuck >= 0)
        for (Py_ssize_t l = 0; l < m; l++) ch[stuck][l] = d->c0 * angle[l];
    else if (active && d->fault == FAULT_SLOW)
        for (Py_ssize_t l = 0; l < m; l++)
            ch[d->fault_index][l] *= d->slow_gain; /* the DC gain kept: e_a scaled as c0 is */
}

/* The table env i flies at step k: the fault's from its onset, else `table`. */
static inline const TableObject *dist_table(const Dist *d, const TableObject *table,
                                            Py_ssize_t k) {
    return d->fault_table != NULL && k >= d->fault_step ? d->fault_table : table;
}

/* Env i's wind over period k (FlightDisturbances.wind_of: the gust and misalignment, plus the
 * turbulence at k), lane l's at w[c * ws]; 0 without wind. */
static inline int dist_wind(const Dist *d, Py_ssize_t i, Py_ssize_t k, double *w, Py_ssize_t ws) {
    if (d->fixed_wind == NULL) return 0;
    w[0] = d->turbulent ? d->fixed_wind[2 * k] + d->turbulence[i] : d->fixed_wind[2 * k];
    w[ws] = d->fixed_wind[2 * k + 1];
    return 1;
}

/* Env i at step k + 1 after its period: a stuck flap exactly where it stuck (x at stride xs,
 * the period's round-off off). */
static inline void dist_stuck(const Dist *d, Py_ssize_t i, Py_ssize_t k, double *x,
                              Py_ssize_t xs) {
    if (d->fault == FAULT_STUCK && fault_acts(d, k)) {
        int flap = FLAPS[d->fault_index];
        x[flap * xs] = d->stuck[i];
        x[(flap + 1) * xs] = 0.0;
    }
}

/* Period k of lane l of rockets r flown directly (the servos at `speed` or NULL) from x with
 * the drive and the wind w (or NULL) held, under d's servo rate limit: by the lane's pieces
 * (rate_limited) into out, 0; 1 when there is no limit or no servo meets it (the caller
 * integrates the period directly, direct_period). */
static int lane_rate_limited(const Dist *d, const RocketsObject *r, Py_ssize_t l, Py_ssize_t k,
                             const double *speed, const double *x, const double *drive,
                             double lim, const double *w, double *out) {
    if (!(d->rate_limit > 0.0)) return 1;
    Pieces q;
    pieces_of_lane(&q, r, l, k, speed);
    return rate_limited(&q, x, drive, lim, d->rate_limit, w, out);
}

/* Period p of table t (the fault's from its onset: dist_table) from x with the drive and the
 * wind w (or NULL) held, with d's servo rate limit if any (limited_period by the table's
 * pieces), else advance_one: out (9). 0, or nonzero when t lacks the period's pieces. */
static int dist_table_period(const Dist *d, const TableObject *t, Py_ssize_t p, const double *x,
                             const double *drive, double lim, const double *w, double *out) {
    if (!(d->rate_limit > 0.0)) return advance_one(t, x, drive, p, lim, w, out);
    Pieces q;
    if (t->first != NULL) pieces_of_table(&q, t, p);
    return limited_period(t, p, t->first != NULL ? &q : NULL, x, drive, lim, d->rate_limit, w,
                          out) < 0;
}

/* Env i's period from step k (plant period p of `table`, or with `rockets` period k of its
 * one lane integrated directly, the servos at `speed` or NULL: a weak flap's rockets and a
 * slow servo's speeds from the onset, no fault's table, which Flight_init checks; a rate
 * limit by the lane's pieces, rate_limited, the period direct where no servo meets a limit)
 * with the drives from its flight computer (tests/python_step.py: _advance_disturbed): x (9)
 * updated in place. 0, or -1 with an exception set (a table without the period's pieces). */
static int disturbed_advance(const Dist *d, const TableObject *table,
                             const RocketsObject *rockets, const double *speed, Py_ssize_t i,
                             Py_ssize_t k, Py_ssize_t p, double lim, double flap_drive,
                             double *x, double *drive) {
    actuate_lanes(d, i, 1, k, flap_drive, x, 1, drive, 1);
    const TableObject *t = dist_table(d, table, k);
    double w[2], out[NS];
    int windy = dist_wind(d, i, k, w, 1);
    int failed = 0;
    if (rockets != NULL) { /* as a vector env's lane flown directly (batch_direct) */
        int plain = lane_rate_limited(d, rockets, 0, k, speed, x, drive, lim,
                                      windy ? w : NULL, out);
        if (plain) {
            double buf[NS * RUN], wl[2 * RUN];
            npy_int64 ks[1] = {k};
            wl[0] = windy ? w[0] : 0.0, wl[RUN] = windy ? w[1] : 0.0;
            direct_period(rockets, 0, 1, ks, x, 1, drive, 1, windy ? wl : NULL, speed, lim,
                          buf);
            for (int j = 0; j < NS; j++) out[j] = buf[j * RUN];
        }
    } else {
        failed = dist_table_period(d, t, p, x, drive, lim, windy ? w : NULL, out);
    }
    if (failed) {
        PyErr_SetString(PyExc_RuntimeError, "disturbed: the table lacks a period's pieces");
        return -1;
    }
    dist_stuck(d, i, k, out, 1);
    memcpy(x, out, sizeof out);
    return 0;
}

/* The disturbed env i's step from step k (row `row` of the spec's rows, plant period p of
 * its table): the drive from the state as measured, the period (disturbed_advance), the
 * measurement at the step's end, the reward from the true state and the integrals from the
 * measured one, and whether control is lost. x (9) at stride xs, updated in place. 0, or -1
 * with an exception set. */
static int disturbed_step(const Spec *s, const Dist *d, const RocketsObject *rockets,
                          const double *speed, Py_ssize_t i, Py_ssize_t k,
                          Py_ssize_t row, Py_ssize_t p, double *x, Py_ssize_t xs,
                          const double *a, double *e_prev, double *y_prev, double *integral,
                          double *reward, unsigned char *lost) {
    double xm[NS], xl[NS], drive[2];
    sensed_state(d, i, k, x, xs, xm, 1);
    drive_lanes(s, xm, 1, 1, row, a, e_prev, y_prev, drive, 1);
    for (int j = 0; j < NS; j++) xl[j] = x[j * xs];
    if (disturbed_advance(d, s->table, rockets, speed, i, k, p, s->lim, s->flap_drive, xl,
                          drive) < 0)
        return -1;
    for (int j = 0; j < NS; j++) x[j * xs] = xl[j];
    measure(d, i, k, s->info_table[(row + 1) * 6], xl, 1);
    sensed_state(d, i, k + 1, xl, 1, xm, 1);
    reward_lanes(s, xl, 1, 1, row + 1, xm, 1, integral, reward);
    lost_lanes(s, xl, 1, 1, row + 1, lost);
    return 0;
}

/* The continuous lead's step of one env at row `row`, its period's pieces q: the gains
 * K = max_gain (a + 1) / 2 from the actions a, the error at the control instant kept in
 * e_prev, then the period of (x, xi) (lead_period), x at stride xs and the lead networks'
 * states xi (the filter memory y_prev) updated in place. */
static void lead_step(const Spec *s, const Pieces *q, Py_ssize_t row, double *x, Py_ssize_t xs,
                      const double *a, double *e_prev, double *xi) {
    LeadLoop c;
    double z[NA];
    for (int i = 0; i < NS; i++) z[i] = x[i * xs];
    const double *cmd = s->cmd + 2 * row;
    for (int j = 0; j < 2; j++) {
        c.kg[j] = (s->max_gain / 2.0) * (a[j] + 1.0) * s->lead_gain[j];
        c.zp[j] = s->lead_zero[j] - s->lead_pole[j];
        c.pole[j] = s->lead_pole[j];
        c.cmd[j] = cmd[j];
        e_prev[j] = cmd[j] - z[ANGLES[j]];
        z[NS + j] = xi[j];
    }
    lead_period(q, &c, s->lim, z);
    for (int i = 0; i < NS; i++) x[i * xs] = z[i];
    for (int j = 0; j < 2; j++) xi[j] = z[NS + j];
}
