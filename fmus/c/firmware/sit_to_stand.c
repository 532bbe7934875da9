/* The sit-to-stand exoskeleton as firmware (seed 001).  The device tracks the
 * protocol's Bézier setpoints (position, rate and acceleration feedforward)
 * with the thesis' GPI controller (eq. 6.8–6.18) or its PID tracking (eq. 6.7;
 * with a step setpoint and k_i = 0 it is the annexed paper's PD regulation),
 * turned into torques by J_e and scaled by the assist level; POSITION tracks
 * at full strength; TORQUE is the k_g share of G(q) plus the loads.  J_e is
 * either each joint's own inertia (the joints controlled independently, the
 * coupling treated as a disturbance: the thesis' design) or M(q), the
 * document's comparison.  Holding is the regulation PD plus G(q).
 * Conditional integration stops the error integrals while the torque is
 * saturated and the error pushes it further out. */
#include "device.h"

enum { M_INT = FW_GPI_INTEGRATORS };

static void gravity(const FwControllerParameters *p, const double q[], double g[]) {
    double zero[3] = {0.0, 0.0, 0.0}, mass[9];
    chain_dynamics(&p->body, q, zero, mass, g);
}

static double saturate(double x, double limit) {
    return x > limit ? limit : (x < -limit ? -limit : x);
}

/* May the error integrals grow?  Not when the unsaturated output is beyond
 * the limit and the error drives it further (the integrals enter with −k_i). */
static int integration_allowed(double unsaturated, double limit, double error) {
    return !((unsaturated > limit && error < 0.0) || (unsaturated < -limit && error > 0.0));
}

static double gpi_law(const double k[], double error, double velocity_error,
                      const double chain[], double feedforward) {
    double integrals = 0.0;
    for (int j = 0; j < M_INT; j++) integrals += k[M_INT - 1 - j] * chain[j];
    return feedforward - k[M_INT + 1] * velocity_error - k[M_INT] * error - integrals;
}

/* J_e, the inertia a law's accelerations are turned into torques by: each joint's
 * own (the coupling left to the feedback as a disturbance, as the thesis designs
 * them) or the chain's M(q) at the measured posture (inertia-decoupled: q̈ = u + P
 * holds per joint, so the sampled loop keeps its nominal input gain of 1). */
typedef struct {
    int coupled;
    const double *diagonal;
    double mass[9];
} Inertia;

static Inertia inertia_at(const FwControllerParameters *p, int coupled, const double *diagonal,
                          const double q[]) {
    Inertia J = {coupled, diagonal, {0}};
    if (coupled) {
        double zero[3] = {0.0, 0.0, 0.0}, bias[3];
        chain_dynamics(&p->body, q, zero, J.mass, bias);
    }
    return J;
}

static void torques(const Inertia *J, const double u[], double tau[]) {
    for (int i = 0; i < 3; i++) {
        if (!J->coupled) {
            tau[i] = J->diagonal[i] * u[i];
            continue;
        }
        tau[i] = 0.0;
        for (int k = 0; k < 3; k++) tau[i] += J->mass[3 * i + k] * u[k];
    }
}

/* the accelerations the (saturated) torques give on the same model */
static void accelerations(const Inertia *J, const double tau[], double u[]) {
    if (J->coupled) {
        chain_solve(3, J->mass, tau, u);
        return;
    }
    for (int i = 0; i < 3; i++) u[i] = tau[i] / J->diagonal[i];
}

static void gpi(const FwControllerParameters *p, FwControllerState *s, const FwMeasured *m,
                const FwControlInput *c, const Inertia *J, double tau[]) {
    /* dt^k once per tick, not per term: the same pow() values, a tenth of the calls */
    double dt = c->dt, w[M_INT + 1];
    for (int j = 0; j <= M_INT; j++) w[j] = pow(dt, j);
    double e[3], velocity_error[3], candidate[3][M_INT], u[3], t[3];
    for (int i = 0; i < 3; i++) {
        e[i] = m->angle[i] - c->target[i];
        velocity_error[i] = s->u_integral[i] - c->target_velocity[i];
        /* each integrator gains dt times the updated one before it */
        for (int col = 0; col < M_INT; col++) {
            double sum = 0.0;
            for (int r = 0; r <= col; r++) sum += s->chain[i][r] * w[col - r];
            candidate[i][col] = sum + e[i] * w[col + 1];
        }
        u[i] = gpi_law(p->gpi_k[i], e[i], velocity_error[i], candidate[i],
                       c->target_acceleration[i]);
    }
    torques(J, u, t);
    for (int i = 0; i < 3; i++)
        if (integration_allowed(t[i], p->limit[i], e[i]))
            for (int col = 0; col < M_INT; col++) s->chain[i][col] = candidate[i][col];
    for (int i = 0; i < 3; i++)
        u[i] = gpi_law(p->gpi_k[i], e[i], velocity_error[i], s->chain[i],
                       c->target_acceleration[i]);
    torques(J, u, t);
    for (int i = 0; i < 3; i++) tau[i] = saturate(t[i], p->limit[i]);
    /* the velocity is reconstructed from what the joints were given, not asked for */
    accelerations(J, tau, u);
    for (int i = 0; i < 3; i++) s->u_integral[i] += u[i] * dt;
}

static void pid(const double kp[], const double ki[], const double kd[], const Inertia *J,
                const double limit[], double integral[], const double q[], const double qd[],
                const double target[], const double rate[], const double accel[], double dt,
                double tau[]) {
    double e[3], e_dot[3], candidate[3], u[3], t[3];
    for (int i = 0; i < 3; i++) {
        e[i] = q[i] - target[i];
        e_dot[i] = qd[i] - rate[i];
        candidate[i] = integral[i] + e[i] * dt;
        u[i] = accel[i] - kd[i] * e_dot[i] - kp[i] * e[i] - ki[i] * candidate[i];
    }
    torques(J, u, t);
    for (int i = 0; i < 3; i++)
        if (integration_allowed(t[i], limit[i], e[i])) integral[i] = candidate[i];
    for (int i = 0; i < 3; i++)
        u[i] = accel[i] - kd[i] * e_dot[i] - kp[i] * e[i] - ki[i] * integral[i];
    torques(J, u, t);
    for (int i = 0; i < 3; i++) tau[i] = saturate(t[i], limit[i]);
}

static const double UNIT_INERTIA[3] = {1.0, 1.0, 1.0};
static const double ZERO[3] = {0.0, 0.0, 0.0};

void fw_control(const FwControllerParameters *p, FwControllerState *s, const FwMeasured *m,
                const FwControlInput *c, double command[]) {
    if (c->mode == FW_TORQUE) {
        double g[3];
        gravity(p, m->angle, g);
        for (int i = 0; i < 3; i++) command[i] = c->assist_gain[i] * g[i] + c->load_torque[i];
        return;
    }
    double tau[3];
    if (p->tracking == 1) {
        Inertia J = inertia_at(p, p->coupled, p->pid_inertia, m->angle);
        pid(p->pid_kp, p->pid_ki, p->pid_kd, &J, p->limit, s->pid_integral, m->angle,
            m->velocity, c->target, c->target_velocity, c->target_acceleration, c->dt, tau);
    } else {
        Inertia J = inertia_at(p, p->coupled, p->inertia, m->angle);
        gpi(p, s, m, c, &J, tau);
    }
    for (int i = 0; i < 3; i++)
        command[i] = c->mode == FW_POSITION ? tau[i] : c->assist_gain[i] * tau[i];
}

void fw_hold(const FwControllerParameters *p, FwControllerState *s, const FwMeasured *m,
             const double hold_angle[], double dt, double command[]) {
    double brake[3], g[3];
    Inertia unit = {0, UNIT_INERTIA, {0}};
    pid(p->hold_kp, p->hold_ki, p->hold_kd, &unit, p->limit, s->hold_integral, m->angle,
        m->velocity, hold_angle, ZERO, ZERO, dt, brake);
    gravity(p, m->angle, g);
    for (int i = 0; i < 3; i++) command[i] = brake[i] + g[i];
}

void fw_static_torque(const FwControllerParameters *p, const double angle[], double out[]) {
    gravity(p, angle, out);
}

void fw_controller_reset(FwControllerState *s) {
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < M_INT; j++) s->chain[i][j] = 0.0;
        s->u_integral[i] = s->pid_integral[i] = s->hold_integral[i] = 0.0;
    }
}
