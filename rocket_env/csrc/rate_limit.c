/* A part of rocket_env/_kernel.c, which includes its parts in order into one translation
 * unit: not compiled alone. */

/* ---------------------------------------------------------------------------------------- */
/* The servo rate limit (Disturbances.servo_rate_limit_dps)                                 */

/* Each servo is integrated exactly over the control period, its deflection stopped at the
 * flap limit and its rate at the rate limit (servo_path); the airframe by the period's RK4
 * pieces, each split again where a servo changes mode (its deflection has a kink there), with
 * the flap deflections at the stages taken from the exact servo solution (rate_limited).
 * tests/rate_limit.py is its oracle, the same arithmetic in plain Python floats. */
enum { SERVO_FREE, SERVO_RATE_HELD, SERVO_STOPPED };
#define EVENT_GRID 64 /* points per control period on which a free servo's events are sought */
#define MAX_SEGMENTS (EVENT_GRID + 1)

typedef struct {
    double t, d, r; /* the segment's start (s, from the period's) and its servo state there */
    int mode;
} Segment;

/* The linear servo d'' = e - c1 d' - c0 d is exactly exp(M tau) of its matrix M about the
 * equilibrium e / c0: f0 I + f1 M, f0 and f1 from the eigenvalues (real, complex or, when
 * they meet, repeated). */
static void servo_coefficients(double c0, double c1, double tau, double *f0, double *f1) {
    double disc = c1 * c1 - 4.0 * c0, root = sqrt(fabs(disc));
    double size = disc < 0.0 ? sqrt(c0) : fabs(0.5 * (-c1 + root)); /* |l1| */
    if (root > 1e-6 * (size > 1.0 ? size : 1.0)) {
        if (disc > 0.0) {
            double l1 = 0.5 * (-c1 + root), l2 = 0.5 * (-c1 - root);
            double e1 = exp(l1 * tau), e2 = exp(l2 * tau);
            *f0 = (l1 * e2 - l2 * e1) / (l1 - l2);
            *f1 = (e1 - e2) / (l1 - l2);
        } else { /* l = sigma +- i omega */
            double sigma = -0.5 * c1, omega = 0.5 * root, es = exp(sigma * tau);
            double sn = sin(omega * tau) / omega;
            *f1 = es * sn;
            *f0 = es * (cos(omega * tau) - sigma * sn);
        }
    } else {
        double lam = -0.5 * c1, el = exp(lam * tau);
        *f1 = tau * el;
        *f0 = el - lam * *f1;
    }
}

/* The free servo from (d0, r0) by the coefficients f0, f1 of exp(M tau) = f0 I + f1 M. */
static inline void servo_from(double d0, double r0, double e, double c0, double c1, double f0,
                              double f1, double *d, double *r) {
    double y0 = d0 - e / c0;
    *d = f0 * y0 + f1 * r0 + e / c0;
    *r = f0 * r0 + f1 * (-c0 * y0 - c1 * r0);
}

/* The free servo a time tau after (d0, r0), exactly. */
static void free_servo(double d0, double r0, double e, double c0, double c1, double tau,
                       double *d, double *r) {
    double f0, f1;
    servo_coefficients(c0, c1, tau, &f0, &f1);
    servo_from(d0, r0, e, c0, c1, f0, f1, d, r);
}

/* The coefficients at the event grid of a whole period (servo_path's first free segment: the
 * grid's points g * duration / 64), kept for the last few servos and periods seen: the same
 * numbers servo_coefficients gives, computed once (the GIL serialises the step). */
typedef struct {
    double c0, c1, duration, f0[EVENT_GRID + 1], f1[EVENT_GRID + 1];
    int valid;
} GridCoefficients;

static const GridCoefficients *grid_coefficients(double c0, double c1, double duration) {
    static GridCoefficients kept[4];
    static int next = 0;
    for (int q = 0; q < 4; q++)
        if (kept[q].valid && kept[q].c0 == c0 && kept[q].c1 == c1 &&
            kept[q].duration == duration)
            return &kept[q];
    GridCoefficients *g = &kept[next];
    next = (next + 1) % 4;
    double step = duration / (double)EVENT_GRID;
    for (int q = 1; q <= EVENT_GRID; q++) {
        double at = q == EVENT_GRID ? duration : (double)q * step;
        servo_coefficients(c0, c1, at, &g->f0[q], &g->f1[q]);
    }
    g->c0 = c0, g->c1 = c1, g->duration = duration, g->valid = 1;
    return g;
}

/* The mode a servo at (d, r) moves on in, and its state snapped onto its limits. */
static int servo_mode(double *d, double *r, double e, double c0, double c1, double limit,
                      double rate) {
    if (fabs(*d) >= limit * (1.0 - 1e-12)) {
        double side = side_of(*d);
        *d = side * limit;
        *r = side * *r > 0.0 ? 0.0 : *r;
        if (*r == 0.0 && side * (e - c0 * *d) >= 0.0) return SERVO_STOPPED;
    }
    if (fabs(*r) >= rate * (1.0 - 1e-12)) {
        double side = side_of(*r);
        *r = side * rate;
        if (side * (e - c1 * *r - c0 * *d) > 0.0) return SERVO_RATE_HELD; /* at 0, it turns */
    }
    return SERVO_FREE;
}

/* How far past its limits a free servo is a time tau after (d, r): the larger excess. */
static double servo_gap(double d, double r, double e, double c0, double c1, double limit,
                        double rate, double tau) {
    double dd, rr;
    free_servo(d, r, e, c0, c1, tau, &dd, &rr);
    double gd = fabs(dd) - limit, gr = fabs(rr) - rate;
    return gd > gr ? gd : gr;
}

/* One servo over `duration` (s) from deflection d (rad) and rate r (rad/s) under the held
 * drive e, its deflection stopped at +-limit and its rate at +-rate: its segments into path
 * (at most MAX_SEGMENTS), their count. A servo whose rate reaches the limit while still
 * accelerating outward keeps that rate (d'' = 0) until its acceleration e - c1 r - c0 d turns
 * inward, at the deflection (e - c1 r) / c0, found in closed form, as is the stop on that
 * ramp. Free segments are the exact solution; their events (the deflection at the stop, the
 * rate at the limit) are sought on a grid of duration / 64 and found by bisection to 1e-14 s,
 * so an excursion that comes and goes within one grid interval (1.6 ms at 0.1 s) is missed. */
static int servo_path(double d, double r, double e, double c0, double c1, double limit,
                      double rate, double duration, Segment *path) {
    r = r < -rate ? -rate : (r > rate ? rate : r);
    int mode = servo_mode(&d, &r, e, c0, c1, limit, rate), count = 1;
    double t = 0.0;
    path[0] = (Segment){t, d, r, mode};
    for (int it = 0; it < EVENT_GRID; it++) {
        double t_next = duration;
        int released = 0;
        if (mode == SERVO_RATE_HELD) {
            double release = ((e - c1 * r) / c0 - d) / r;
            double stop = (copysign(limit, r) - d) / r;
            double first = release < stop ? release : stop;
            double next = t + (first > 0.0 ? first : 0.0);
            t_next = next < duration ? next : duration;
            if (t_next < duration) {
                d = d + r * (t_next - t);
                released = release < stop;
                if (!released) d = copysign(limit, r);
            }
        } else if (mode == SERVO_FREE) {
            double span = duration - t;
            Py_ssize_t n = (Py_ssize_t)ceil(EVENT_GRID * span / duration) + 1;
            n = n > 2 ? n : 2;
            double step = span / (double)(n - 1), lo = 0.0, hi = -1.0;
            const GridCoefficients *kept =
                n == EVENT_GRID + 1 && span == duration ? grid_coefficients(c0, c1, duration) : NULL;
            for (Py_ssize_t g = 1; g < n; g++) {
                double at = g == n - 1 ? span : (double)g * step, gap;
                if (kept != NULL) { /* servo_gap by the kept coefficients */
                    double dd, rr;
                    servo_from(d, r, e, c0, c1, kept->f0[g], kept->f1[g], &dd, &rr);
                    double gd = fabs(dd) - limit, gr = fabs(rr) - rate;
                    gap = gd > gr ? gd : gr;
                } else {
                    gap = servo_gap(d, r, e, c0, c1, limit, rate, at);
                }
                if (gap > 0.0) {
                    lo = (double)(g - 1) * step, hi = at;
                    /* bisected, unless already past a limit at lo (round-off), the point past
                     * it then taken; from the segment's start always: it may start on a limit,
                     * where the gap is rounding noise about zero */
                    if (g == 1 || servo_gap(d, r, e, c0, c1, limit, rate, lo) < 0.0) {
                        for (int b = 0; b < 200 && hi - lo > 1e-14; b++) {
                            double mid = 0.5 * (lo + hi);
                            if (servo_gap(d, r, e, c0, c1, limit, rate, mid) > 0.0)
                                hi = mid;
                            else
                                lo = mid;
                        }
                    } else {
                        hi = lo;
                    }
                    break;
                }
            }
            if (hi >= 0.0) {
                double dd, rr;
                free_servo(d, r, e, c0, c1, hi, &dd, &rr);
                d = dd, r = rr;
                if (fabs(d) - limit >= fabs(r) - rate)
                    d = copysign(limit, d);
                else
                    r = copysign(rate, r);
                t_next = t + hi;
            }
        }
        if (t_next >= duration) return count;
        t = t_next;
        if (released)
            mode = SERVO_FREE;
        else
            mode = servo_mode(&d, &r, e, c0, c1, limit, rate);
        path[count++] = (Segment){t, d, r, mode};
    }
    return count;
}

/* The servo of `path` (count segments) at time t (s, from its start): its deflection and
 * rate. */
static void servo_at(const Segment *path, int count, double t, double e, double c0, double c1,
                     double *d, double *r) {
    int n = 0;
    while (n + 1 < count && path[n + 1].t <= t) n++;
    const Segment *s = path + n;
    double tau = t - s->t;
    if (s->mode == SERVO_FREE) {
        free_servo(s->d, s->r, e, c0, c1, tau, d, r);
    } else { /* a held rate (zero when stopped) */
        *d = s->d + s->r * tau;
        *r = s->r;
    }
}

/* The period of `pieces` from x under drive with each servo's rate limited to +-rate (rad/s),
 * the wind w or NULL: 1 when neither servo meets a limit (the plain period, which the caller
 * takes), else 0 with the state in out. */
static int rate_limited(const Pieces *pieces, const double *x, const double *drive, double lim,
                        double rate, const double *w, double *out) {
    static const int rows[4] = {0, 1, 4, 5}; /* each flap's deflection and rate */
    double buf[3 * NN], edges[MAX_PIECE_EDGES], coef[2][3]; /* e, c0, c1 */
    const double *stages;
    Py_ssize_t count = pieces->count;
    Segment paths[2][MAX_SEGMENTS];
    int n_seg[2];
    edges[0] = 0.0;
    for (Py_ssize_t j = 0; j < count; j++) {
        double h = piece_at(pieces, j, buf, &stages);
        edges[j + 1] = edges[j] + h;
        if (j == 0)
            for (int c = 0; c < 2; c++) {
                int i = FLAPS[c];
                coef[c][0] = drive[c];
                coef[c][1] = -stages[(i + 1) * NS + i];
                coef[c][2] = -stages[(i + 1) * NS + i + 1];
            }
    }
    for (int c = 0; c < 2; c++) {
        int i = FLAPS[c];
        n_seg[c] = servo_path(x[i], x[i + 1], coef[c][0], coef[c][1], coef[c][2], lim, rate,
                              edges[count], paths[c]);
    }
    if (n_seg[0] == 1 && n_seg[1] == 1 && paths[0][0].mode == SERVO_FREE &&
        paths[1][0].mode == SERVO_FREE)
        return 1;
    double events[2 * MAX_SEGMENTS]; /* the segments' starts after the first, sorted, once */
    int n_ev = 0;
    for (int c = 0; c < 2; c++)
        for (int q = 1; q < n_seg[c]; q++) {
            double v = paths[c][q].t;
            int at = 0;
            while (at < n_ev && events[at] < v) at++;
            if (at < n_ev && events[at] == v) continue;
            memmove(events + at + 1, events + at, (n_ev - at) * sizeof(double));
            events[at] = v;
            n_ev++;
        }
    double y[NS], ys[NS], k[4][NS], servo[3][4], mats[3][NN];
    const int held[2] = {0, 0};
    memcpy(y, x, sizeof y);
    for (Py_ssize_t j = 0; j < count; j++) {
        piece_at(pieces, j, buf, &stages);
        double p0 = edges[j], p1 = edges[j + 1];
        double cuts[2 * MAX_SEGMENTS + 2];
        int n_cut = 0;
        cuts[n_cut++] = p0;
        for (int q = 0; q < n_ev; q++)
            if (p0 < events[q] && events[q] < p1) cuts[n_cut++] = events[q];
        cuts[n_cut++] = p1;
        for (int u = 0; u + 1 < n_cut; u++) {
            double u0 = cuts[u], u1 = cuts[u + 1], hh = u1 - u0;
            double times[3] = {u0, 0.5 * (u0 + u1), u1};
            for (int q = 0; q < 3; q++) {
                for (int c = 0; c < 2; c++)
                    servo_at(paths[c], n_seg[c], times[q], coef[c][0], coef[c][1], coef[c][2],
                             &servo[q][2 * c], &servo[q][2 * c + 1]);
                a_at(stages, (times[q] - p0) / (p1 - p0), mats[q], pieces->blocked);
            }
            static const int stage_of[4] = {0, 1, 1, 2};
            static const double frac[4] = {0.0, 0.5, 0.5, 1.0};
            for (int q = 0; q < 4; q++) {
                for (int i = 0; i < NS; i++)
                    ys[i] = q == 0 ? y[i] : y[i] + (frac[q] * hh) * k[q - 1][i];
                for (int v = 0; v < 4; v++) ys[rows[v]] = servo[stage_of[q]][v];
                derivative(ys, drive, mats[stage_of[q]], held, w, k[q], pieces->blocked);
            }
            double h6 = hh / 6.0;
            for (int i = 0; i < NS; i++)
                y[i] = y[i] + h6 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
            for (int v = 0; v < 4; v++) y[rows[v]] = servo[2][v];
        }
    }
    memcpy(out, y, sizeof y);
    return 0;
}

/* Period p of table t from x with the servo rate limit (rate rad/s; the wind w or NULL), by
 * the period's pieces q (the table's, or for a table of composed maps only its lane's:
 * pieces_of_lane, batch_pieces); the plain period when neither servo meets a limit
 * (advance_one, else stack_period). 0, or -1 when q is NULL. */
static int limited_period(const TableObject *t, Py_ssize_t p, const Pieces *q, const double *x,
                          const double *drive, double lim, double rate, const double *w,
                          double *out) {
    if (q == NULL) return -1;
    if (!rate_limited(q, x, drive, lim, rate, w, out)) return 0;
    if (advance_one(t, x, drive, p, lim, w, out)) stack_period(q, x, drive, lim, w, out);
    return 0;
}
