/* Lagrangian dynamics of a planar serial chain anchored at the origin,
 * shared by the leg models (knee-ankle and sit-to-stand).
 *
 * Link k has absolute angle phi_k (from the +x axis, counter-clockwise,
 * gravity along -y).  Joint coordinates q relate by phi = S q with
 * S[i][k] = sign[k] for k <= i, so a joint can be defined positive in either
 * sense (the sit-to-stand hip flexes clockwise).  Mass sits in "bodies":
 * a point mass with an inertia about it, on link `link` at distance `along`
 * from that link's proximal joint.
 *
 * In absolute angles the Lagrangian gives, with A[j][k] = sum over bodies of
 * m a_j a_k (plus each body's inertia on its link's diagonal) and a_j the
 * lever of link j to the body:
 *   sum_k A[j][k] (cos(phi_j - phi_k) phi_k'' + sin(phi_j - phi_k) phi_k'^2)
 *     + g sum_b m_b a_j cos(phi_j) = Q_j
 * and in joint coordinates M = S^T M_phi S, bias = S^T bias_phi. */
#ifndef PLANAR_CHAIN_H
#define PLANAR_CHAIN_H

#include <math.h>

#define CHAIN_MAX_LINKS 3
#define CHAIN_MAX_BODIES 4

typedef struct {
    int link;      /* which link carries it */
    double along;  /* m, from the link's proximal joint */
    double mass;   /* kg */
    double inertia; /* kg m^2 about the body's own centre */
} ChainBody;

typedef struct {
    int n_links;
    double length[CHAIN_MAX_LINKS]; /* m, joint to joint */
    double sign[CHAIN_MAX_LINKS];   /* +1 or -1: sense of each joint coordinate */
    int n_bodies;
    ChainBody body[CHAIN_MAX_BODIES];
    double gravity; /* m/s^2, along -y */
} PlanarChain;

static inline void chain_absolute(const PlanarChain *c, const double *q, double *phi) {
    double acc = 0.0;
    for (int k = 0; k < c->n_links; k++) {
        acc += c->sign[k] * q[k];
        phi[k] = acc;
    }
}

/* Lever of link j to body b: the distance whose rotation moves the body. */
static inline double chain_lever(const PlanarChain *c, const ChainBody *b, int j) {
    if (j < b->link) return c->length[j];
    if (j == b->link) return b->along;
    return 0.0;
}

/* M (n x n, row-major) and bias = C(q, qd) qd + G(q), in joint coordinates. */
static inline void chain_dynamics(const PlanarChain *c, const double *q, const double *qd,
                                  double *M, double *bias) {
    const int n = c->n_links;
    double phi[CHAIN_MAX_LINKS], phid[CHAIN_MAX_LINKS];
    double A[CHAIN_MAX_LINKS][CHAIN_MAX_LINKS] = {{0}};
    double Mphi[CHAIN_MAX_LINKS][CHAIN_MAX_LINKS];
    double bphi[CHAIN_MAX_LINKS] = {0};
    /* The trigonometry once per angle and per pair of links (cos is even and sin odd,
     * and phi_j - phi_j = 0 exactly): the same values as calling it in each term, at a
     * third of the calls, which dominated the plants' derivatives. */
    double cos_phi[CHAIN_MAX_LINKS], cos_d[CHAIN_MAX_LINKS][CHAIN_MAX_LINKS];
    double sin_d[CHAIN_MAX_LINKS][CHAIN_MAX_LINKS];
    chain_absolute(c, q, phi);
    chain_absolute(c, qd, phid);
    for (int j = 0; j < n; j++) {
        cos_phi[j] = cos(phi[j]);
        cos_d[j][j] = 1.0;
        sin_d[j][j] = 0.0;
        for (int k = j + 1; k < n; k++) {
            double d = phi[j] - phi[k];
            cos_d[j][k] = cos_d[k][j] = cos(d);
            sin_d[j][k] = sin(d);
            sin_d[k][j] = -sin_d[j][k];
        }
    }
    for (int b = 0; b < c->n_bodies; b++) {
        const ChainBody *body = &c->body[b];
        for (int j = 0; j < n; j++) {
            double aj = chain_lever(c, body, j);
            bphi[j] += c->gravity * body->mass * aj * cos_phi[j];
            for (int k = 0; k < n; k++) A[j][k] += body->mass * aj * chain_lever(c, body, k);
        }
        A[body->link][body->link] += body->inertia;
    }
    for (int j = 0; j < n; j++) {
        for (int k = 0; k < n; k++) {
            Mphi[j][k] = A[j][k] * cos_d[j][k];
            bphi[j] += A[j][k] * sin_d[j][k] * phid[k] * phid[k];
        }
    }
    /* S^T X S with S lower-triangular of signs: (S^T X S)[i][l] =
     * sign_i sign_l sum_{j>=i, k>=l} X[j][k]. */
    for (int i = 0; i < n; i++) {
        double bi = 0.0;
        for (int j = i; j < n; j++) bi += bphi[j];
        bias[i] = c->sign[i] * bi;
        for (int l = 0; l < n; l++) {
            double s = 0.0;
            for (int j = i; j < n; j++)
                for (int k = l; k < n; k++) s += Mphi[j][k];
            M[i * n + l] = c->sign[i] * c->sign[l] * s;
        }
    }
}

/* Solve M y = r for symmetric positive definite M (Cholesky, n <= 3). */
static inline void chain_solve(int n, const double *M, const double *r, double *y) {
    double L[CHAIN_MAX_LINKS][CHAIN_MAX_LINKS] = {{0}};
    double z[CHAIN_MAX_LINKS];
    for (int i = 0; i < n; i++) {
        for (int j = 0; j <= i; j++) {
            double s = M[i * n + j];
            for (int k = 0; k < j; k++) s -= L[i][k] * L[j][k];
            L[i][j] = (i == j) ? sqrt(s) : s / L[j][j];
        }
    }
    for (int i = 0; i < n; i++) {
        double s = r[i];
        for (int k = 0; k < i; k++) s -= L[i][k] * z[k];
        z[i] = s / L[i][i];
    }
    for (int i = n - 1; i >= 0; i--) {
        double s = z[i];
        for (int k = i + 1; k < n; k++) s -= L[k][i] * y[k];
        y[i] = s / L[i][i];
    }
}

/* qdd = M^-1 (tau - bias): the forward dynamics the plant integrates. */
static inline void chain_accelerations(const PlanarChain *c, const double *q, const double *qd,
                                       const double *tau, double *qdd) {
    double M[CHAIN_MAX_LINKS * CHAIN_MAX_LINKS], bias[CHAIN_MAX_LINKS], r[CHAIN_MAX_LINKS];
    chain_dynamics(c, q, qd, M, bias);
    for (int i = 0; i < c->n_links; i++) r[i] = tau[i] - bias[i];
    chain_solve(c->n_links, M, r, qdd);
}

/* Position (x, y) of the proximal joint of link `link` (link = n_links gives
 * the chain's far end). */
static inline void chain_joint_position(const PlanarChain *c, const double *q, int link,
                                        double *x, double *y) {
    double phi[CHAIN_MAX_LINKS];
    chain_absolute(c, q, phi);
    *x = 0.0;
    *y = 0.0;
    for (int j = 0; j < link; j++) {
        *x += c->length[j] * cos(phi[j]);
        *y += c->length[j] * sin(phi[j]);
    }
}

/* Generalized force of a force (fx, fy) applied at the proximal joint of
 * link `link` (or at the far end when link == n_links). */
static inline void chain_point_force(const PlanarChain *c, const double *q, int link, double fx,
                                     double fy, double *generalized) {
    double phi[CHAIN_MAX_LINKS], qphi[CHAIN_MAX_LINKS] = {0};
    chain_absolute(c, q, phi);
    for (int j = 0; j < link && j < c->n_links; j++)
        qphi[j] = c->length[j] * (-sin(phi[j]) * fx + cos(phi[j]) * fy);
    for (int i = 0; i < c->n_links; i++) {
        double s = 0.0;
        for (int j = i; j < c->n_links; j++) s += qphi[j];
        generalized[i] = c->sign[i] * s;
    }
}

/* Velocity of the proximal joint of link `link`. */
static inline void chain_joint_velocity(const PlanarChain *c, const double *q, const double *qd,
                                        int link, double *vx, double *vy) {
    double phi[CHAIN_MAX_LINKS], phid[CHAIN_MAX_LINKS];
    chain_absolute(c, q, phi);
    chain_absolute(c, qd, phid);
    *vx = 0.0;
    *vy = 0.0;
    for (int j = 0; j < link; j++) {
        *vx -= c->length[j] * sin(phi[j]) * phid[j];
        *vy += c->length[j] * cos(phi[j]) * phid[j];
    }
}

/* Centre of mass (x, y) of all bodies. */
static inline void chain_center_of_mass(const PlanarChain *c, const double *q, double *x,
                                        double *y) {
    double phi[CHAIN_MAX_LINKS], mass = 0.0, sx = 0.0, sy = 0.0;
    chain_absolute(c, q, phi);
    for (int b = 0; b < c->n_bodies; b++) {
        const ChainBody *body = &c->body[b];
        double px = 0.0, py = 0.0;
        for (int j = 0; j <= body->link; j++) {
            double a = chain_lever(c, body, j);
            px += a * cos(phi[j]);
            py += a * sin(phi[j]);
        }
        mass += body->mass;
        sx += body->mass * px;
        sy += body->mass * py;
    }
    *x = mass > 0 ? sx / mass : 0.0;
    *y = mass > 0 ? sy / mass : 0.0;
}

/* Kinetic plus potential energy (J), potential zero at the anchor's height. */
static inline double chain_energy(const PlanarChain *c, const double *q, const double *qd) {
    double M[CHAIN_MAX_LINKS * CHAIN_MAX_LINKS], bias[CHAIN_MAX_LINKS];
    double kinetic = 0.0, mass = 0.0, x, y;
    const int n = c->n_links;
    chain_dynamics(c, q, qd, M, bias);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) kinetic += 0.5 * qd[i] * M[i * n + j] * qd[j];
    for (int b = 0; b < c->n_bodies; b++) mass += c->body[b].mass;
    chain_center_of_mass(c, q, &x, &y);
    return kinetic + mass * c->gravity * y;
}

/* A plastic joint stop: if joint i is past [lo, hi] and still moving
 * outwards, put it on the limit and apply the impulse along M^-1 e_i that
 * brings its velocity to zero, so the other joints react as the rigid chain
 * would (momentum-consistent, not a plain velocity reset). Returns 1 if it
 * acted. */
static inline int chain_joint_stop(const PlanarChain *c, double *q, double *qd, int i, double lo,
                                   double hi) {
    const int n = c->n_links;
    double bound;
    if (q[i] < lo && qd[i] <= 0.0) bound = lo;
    else if (q[i] > hi && qd[i] >= 0.0) bound = hi;
    else if (q[i] < lo || q[i] > hi) {
        /* moving back inside: just hold the position on the limit */
        q[i] = q[i] < lo ? lo : hi;
        return 1;
    } else return 0;
    double M[CHAIN_MAX_LINKS * CHAIN_MAX_LINKS], bias[CHAIN_MAX_LINKS];
    double e[CHAIN_MAX_LINKS] = {0}, y[CHAIN_MAX_LINKS];
    chain_dynamics(c, q, qd, M, bias);
    e[i] = 1.0;
    chain_solve(n, M, e, y);
    double impulse = -qd[i] / y[i];
    for (int k = 0; k < n; k++) qd[k] += impulse * y[k];
    q[i] = bound;
    return 1;
}

#endif
