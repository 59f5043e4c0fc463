/* A part of rocket_env/_kernel.c, which includes its parts in order into one translation
 * unit: not compiled alone. */

/* ---------------------------------------------------------------------------------------- */
/* The continuous lead network (rocket_env.lead, lead_realization="continuous")             */

/* The lead networks integrated with the plant: the state z = (x, xi_r, xi_p), each network
 * gain (s + zero)/(s + pole) = gain (1 + (zero - pole)/(s + pole)) with state
 * xi' = -pole xi + e, e = cmd - angle, and the drive e_a = K gain (e + (zero - pole) xi),
 * K and cmd held over the period. Within a period the drive follows the state, so a period
 * is integrated piece by piece (the table's pieces, A at their stages) by RK4 of the
 * augmented system, the flap stop as rk4_step does it: a flap on its stop and pushed
 * outward (by the drive at the piece's start) is held there, until the push turns inward
 * (lead_interval splits the piece there), and a piece in which a flap runs past its stop is
 * split where it meets it. */

typedef struct {
    double kg[2];  /* K gain */
    double zp[2];  /* zero - pole */
    double pole[2];
    double cmd[2];
} LeadLoop;

static const int ANGLES[2] = {2, 7}; /* roll, pitch */

static inline void lead_drive(const LeadLoop *c, const double *z, double *drive) {
    for (int j = 0; j < 2; j++)
        drive[j] = c->kg[j] * ((c->cmd[j] - z[ANGLES[j]]) + c->zp[j] * z[NS + j]);
}

static void lead_derivative(const double *z, const LeadLoop *c, const double *a,
                            const int *held, double *k, int blocked) {
    double drive[2];
    lead_drive(c, z, drive);
    derivative(z, drive, a, held, NULL, k, blocked);
    for (int j = 0; j < 2; j++) k[NS + j] = -c->pole[j] * z[NS + j] + (c->cmd[j] - z[ANGLES[j]]);
}

/* The push of held flap j at state z (A `a`): its acceleration outward, side (a_d d + a_r r
 * + e_a), the drive the lead's at z. */
static inline double lead_push(const double *z, const LeadLoop *c, const double *a, int j) {
    double drive[2];
    int i = FLAPS[j];
    lead_drive(c, z, drive);
    return side_of(z[i]) * (a[(i + 1) * NS + i] * z[i] + a[(i + 1) * NS + i + 1] * z[i + 1] +
                            drive[j]);
}

/* rk4 of the augmented system: A at start a0, middle ah, end a1, the flaps `held` on their
 * stops for the step. */
static void lead_rk4(const double *z, const LeadLoop *c, const double *a0, const double *ah,
                     const double *a1, double h, const int *held, double *out, int blocked) {
    double k1[NA], k2[NA], k3[NA], k4[NA], y[NA];
    double hh = 0.5 * h;
    lead_derivative(z, c, a0, held, k1, blocked);
    for (int i = 0; i < NA; i++) y[i] = z[i] + hh * k1[i];
    lead_derivative(y, c, ah, held, k2, blocked);
    for (int i = 0; i < NA; i++) y[i] = z[i] + hh * k2[i];
    lead_derivative(y, c, ah, held, k3, blocked);
    for (int i = 0; i < NA; i++) y[i] = z[i] + h * k3[i];
    lead_derivative(y, c, a1, held, k4, blocked);
    double h6 = h / 6.0;
    for (int i = 0; i < NA; i++) out[i] = z[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}

/* Fractions [t0, t1] of a piece of length h (A at its stages) by one RK4 step, A at the
 * interval's start, middle and end. A flap on its stop and pushed outward at the start
 * (held_at_stop, by the lead's drive there) is held; as the drive follows the state, the
 * push may turn inward within the interval: then the interval is split where it does (the
 * push interpolated linearly between the ends), held up to there and the flap free after. */
static void lead_interval(const double *z, const LeadLoop *c, const double *stages, double t0,
                          double t1, double h, double lim, double *out, int blocked) {
    double ma[NN], mb[NN], mc[NN], drive[2];
    int held[2];
    a_at(stages, t0, ma, blocked);
    a_at(stages, 0.5 * (t0 + t1), mb, blocked);
    a_at(stages, t1, mc, blocked);
    lead_drive(c, z, drive);
    held_at_stop(z, drive, ma, lim, held);
    lead_rk4(z, c, ma, mb, mc, (t1 - t0) * h, held, out, blocked);
    if (!(held[0] | held[1])) return;
    double tau = 1.0;
    int released[2] = {0, 0};
    for (int j = 0; j < 2; j++) {
        if (!held[j]) continue;
        double p0 = lead_push(z, c, ma, j), p1 = lead_push(out, c, mc, j);
        if (p1 < 0.0) {
            double r = p0 / (p0 - p1);
            if (r < tau) tau = r;
            released[j] = 1;
        }
    }
    if (!(released[0] | released[1])) return;
    double t_rel = t0 + tau * (t1 - t0), z_rel[NA];
    a_at(stages, 0.5 * (t0 + t_rel), mb, blocked);
    a_at(stages, t_rel, mc, blocked);
    lead_rk4(z, c, ma, mb, mc, (t_rel - t0) * h, held, z_rel, blocked);
    a_at(stages, t_rel, ma, blocked);
    a_at(stages, 0.5 * (t_rel + t1), mb, blocked);
    a_at(stages, t1, mc, blocked);
    lead_drive(c, z_rel, drive);
    held_at_stop(z_rel, drive, ma, lim, held);
    for (int j = 0; j < 2; j++)
        if (released[j]) held[j] = 0;
    lead_rk4(z_rel, c, ma, mb, mc, (t1 - t_rel) * h, held, out, blocked);
}

/* PlantPiece's counterpart for the continuous lead's augmented state. */
typedef struct {
    const LeadLoop *c;
    const double *stages;
    double h, lim;
    int blocked;
} LeadPiece;

/* The augmented state's sub-interval (lead_interval). */
static void lead_piece_interval(const double *z, const void *ctx, double t0, double t1,
                                double *out) {
    const LeadPiece *p = ctx;
    lead_interval(z, p->c, p->stages, t0, t1, p->h, p->lim, out, p->blocked);
}

/* split_at_stop of the augmented system (split_loop, from depth 0), each sub-interval by
 * lead_interval */
static void lead_split_at_stop(const double *z0, const double *z1, const LeadLoop *c,
                               const double *stages, double t0, double t1, double h, double lim,
                               double *out, int blocked) {
    const LeadPiece piece = {c, stages, h, lim, blocked};
    split_loop(z0, z1, NA, lead_piece_interval, &piece, t0, t1, h, lim, 0, out);
}

/* The period of `q`'s pieces (a table's, or a lane's rocket's) from the augmented state z,
 * in place. */
static void lead_period(const Pieces *q, const LeadLoop *c, double lim, double *z) {
    double nz[NA], buf[3 * NN];
    const double *stages;
    for (Py_ssize_t j = 0; j < q->count; j++) {
        double h = piece_at(q, j, buf, &stages);
        lead_interval(z, c, stages, 0.0, 1.0, h, lim, nz, q->blocked);
        if (flaps_inside(nz, lim))
            memcpy(z, nz, sizeof nz);
        else
            lead_split_at_stop(z, nz, c, stages, 0.0, 1.0, h, lim, z, q->blocked);
    }
}

/* The blocked composed map of lanes 0..m-1: out = phi x + gamma e, only the roll and pitch
 * blocks' entries, the others being zero (the same sums without their zero terms). Lane l's
 * state s is at x[s * xs + l], its drive c at e[c * es + l], its result at out[s * os + l]. */
LANES void map_lanes(const double *phi, const double *gamma, const double *restrict x,
                     Py_ssize_t xs, const double *restrict e, Py_ssize_t es,
                     double *restrict out, Py_ssize_t os, Py_ssize_t m) {
    for (int i = 0; i < 4; i++) { /* roll: states 0..3, drive 0 */
        const double *row = phi + i * NS;
        double g = gamma[2 * i];
        for (Py_ssize_t l = 0; l < m; l++) {
            double s = 0.0;
            for (int j = 0; j < 4; j++) s += row[j] * x[j * xs + l];
            out[i * os + l] = s + g * e[l];
        }
    }
    for (int i = 4; i < NS; i++) { /* pitch: states 4..8, drive 1 */
        const double *row = phi + i * NS;
        double g = gamma[2 * i + 1];
        for (Py_ssize_t l = 0; l < m; l++) {
            double s = 0.0;
            for (int j = 4; j < NS; j++) s += row[j] * x[j * xs + l];
            out[i * os + l] = s + g * e[es + l];
        }
    }
}

/* phi x + gamma e (+ gamma_w w) of one state; `blocked`: the maps do not couple roll and
 * pitch (map_lanes, then the disturbance's terms, the sums' last). */
static inline void apply_map(const double *phi, const double *gamma, const double *gw,
                             const double *x, const double *e, const double *w, double *out,
                             int blocked) {
    if (blocked) {
        map_lanes(phi, gamma, x, 1, e, 1, out, 1, 1);
        if (gw != NULL)
            for (int i = 0; i < NS; i++) {
                int c = i < 4 ? 0 : 1;
                out[i] += gw[2 * i + 1 - c] * w[1 - c];
            }
        return;
    }
    for (int i = 0; i < NS; i++) {
        const double *row = phi + i * NS;
        double s = 0.0;
        for (int j = 0; j < NS; j++) s += row[j] * x[j];
        s += gamma[2 * i] * e[0] + gamma[2 * i + 1] * e[1];
        if (gw != NULL) s += gw[2 * i] * w[0] + gw[2 * i + 1] * w[1];
        out[i] = s;
    }
}

/* The map (phi, gamma; + gamma_w w, lane l's disturbance j at w[j * ws + l]) of lanes
 * 0..m-1 (the layout of map_lanes), with a held flap's drive taken from eff (c0 delta; lane
 * l's at eff[c * RUN + l]) and the flap put back on its stop at rest. Unless the maps are
 * blocked, one lane only: m = xs = os = 1. */
LANES void held_map_lanes(const double *phi, const double *gamma, const double *gw,
                          const double *w, Py_ssize_t ws, int blocked,
                          const double *restrict x, Py_ssize_t xs, const double *drive,
                          Py_ssize_t ds, const double *eff, unsigned char (*held)[RUN],
                          int any_held, double *restrict out, Py_ssize_t os, Py_ssize_t m) {
    const double *e = any_held ? eff : drive;
    Py_ssize_t es = any_held ? RUN : ds;
    if (!blocked) {
        double e1[2] = {e[0], e[es]}, w1[2] = {0.0, 0.0};
        if (gw != NULL) w1[0] = w[0], w1[1] = w[ws];
        apply_map(phi, gamma, gw, x, e1, gw != NULL ? w1 : NULL, out, blocked);
    } else {
        map_lanes(phi, gamma, x, xs, e, es, out, os, m);
        if (gw != NULL) /* apply_map's blocked sums: the disturbance's term last */
            for (int i = 0; i < NS; i++) {
                int c = i < 4 ? 0 : 1;
                double g = gw[2 * i + 1 - c];
                const double *wc = w + (1 - c) * ws;
                for (Py_ssize_t l = 0; l < m; l++) out[i * os + l] += g * wc[l];
            }
    }
    if (!any_held) return;
    for (int c = 0; c < 2; c++) {
        const double *d = x + FLAPS[c] * xs;
        double *od = out + FLAPS[c] * os, *orate = od + os;
        for (Py_ssize_t l = 0; l < m; l++) {
            od[l] = held[c][l] ? d[l] : od[l];
            orate[l] = held[c][l] ? 0.0 : orate[l];
        }
    }
}

/* plant.piece_step's first path, lane by lane (the layout of map_lanes): the piece's RK4 map
 * (phi, gamma; `stages` its A at start, middle and end), a flap held still on its stop by its
 * drive replaced with c0 delta and put back there. code[l] = 0 when that is lane l's piece,
 * in `out`; 1 when a flap is on its stop, pushed outward but not still (rk4_step integrates
 * the piece); 2 when the map runs past a stop (split_at_stop splits it at the crossing).
 * Unless the maps are blocked, one lane only: m = xs = os = 1. */
LANES void piece_lanes(const double *stages, const double *phi, const double *gamma,
                       int blocked, const double *restrict x, Py_ssize_t xs,
                       const double *restrict drive, Py_ssize_t ds, Py_ssize_t m,
                       double lim, double *restrict out, Py_ssize_t os,
                       unsigned char *restrict code) {
    unsigned char held[2][RUN], any_held = 0;
    double eff[2 * RUN];
    for (Py_ssize_t l = 0; l < m; l++) code[l] = 0;
    for (int c = 0; c < 2; c++) {
        int i = FLAPS[c];
        const double *d = x + i * xs, *r = d + xs, *e = drive + c * ds;
        double a_d = stages[(i + 1) * NS + i], a_r = stages[(i + 1) * NS + i + 1], c0 = -a_d;
        for (Py_ssize_t l = 0; l < m; l++) {
            unsigned char pushed = pushed_out(a_d, a_r, d[l], r[l], e[l], lim);
            unsigned char still = (r[l] == 0.0) & (fabs(d[l]) == lim);
            held[c][l] = pushed & still;
            code[l] |= pushed & !still;
            any_held |= held[c][l];
            eff[c * RUN + l] = held[c][l] ? c0 * d[l] : e[l];
        }
    }
    held_map_lanes(phi, gamma, NULL, NULL, 0, blocked, x, xs, drive, ds, eff, held, any_held, out,
                   os, m);
    for (Py_ssize_t l = 0; l < m; l++)
        code[l] = code[l] ? code[l] : 2 * !((fabs(out[l]) <= lim) & (fabs(out[4 * os + l]) <= lim));
}

/* plant.piece_step for one state (no disturbance): a piece of length h (A at its stages
 * `stages`) by its RK4 map (phi, gamma; `maps_blocked`: piece_lanes') unless a flap is on a
 * stop and not still there, or the map's result runs past a stop (`blocked`: the stages'). */
static void map_piece(const double *stages, const double *phi, const double *gamma,
                      int maps_blocked, int blocked, double h, const double *x,
                      const double *drive, double lim, double *out) {
    double x_new[NS];
    unsigned char code;
    piece_lanes(stages, phi, gamma, maps_blocked, x, 1, drive, 1, 1, lim, x_new, 1, &code);
    if (code == 0)
        memcpy(out, x_new, sizeof x_new);
    else if (code == 1) /* held, but not still: integrate it */
        rk4_step(x, drive, stages, h, lim, NULL, out, blocked);
    else
        split_at_stop(x, x_new, drive, stages, 0.0, 1.0, h, lim, 0, NULL, out, blocked);
}

/* map_piece of piece j of table t. */
static void piece_step(const TableObject *t, npy_int64 j, const double *x, const double *drive,
                       double lim, double *out) {
    map_piece(t->a + j * 3 * NN, t->piece_phi + j * NN, t->piece_gamma + j * 2 * NS,
              t->pieces_blocked, t->stages_blocked, t->h[j], x, drive, lim, out);
}
