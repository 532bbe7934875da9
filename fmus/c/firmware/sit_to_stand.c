/* The sit-to-stand exoskeleton as firmware (seed 001).  The device tracks the
 * protocol's Bézier setpoints (position, rate and acceleration feedforward)
 * with the thesis' GPI controller (eq. 6.8–6.18) or its PID tracking, turned
 * into torques by J_e (each joint's own inertia at the seated posture: the
 * joints are controlled independently, the coupling treated as a disturbance)
 * and scaled by the assist level; POSITION tracks at full strength; TORQUE is
 * the k_g share of G(q) plus the loads.  Holding is the regulation PD plus
 * G(q).  Conditional integration stops the error integrals while the torque
 * is saturated and the error pushes it further out. */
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

static void gpi(const FwControllerParameters *p, FwControllerState *s, const FwMeasured *m,
                const FwControlInput *c, double tau[]) {
    double dt = c->dt, w[M_INT];
    for (int j = 0; j < M_INT; j++) w[j] = pow(dt, j + 1);
    for (int i = 0; i < 3; i++) {
        double e = m->angle[i] - c->target[i];
        double velocity_error = s->u_integral[i] - c->target_velocity[i];
        double ff = c->target_acceleration[i];
        /* each integrator gains dt times the updated one before it */
        double candidate[M_INT];
        for (int col = 0; col < M_INT; col++) {
            double sum = 0.0;
            for (int r = 0; r <= col; r++) sum += s->chain[i][r] * pow(dt, col - r);
            candidate[col] = sum + e * w[col];
        }
        double u_try = gpi_law(p->gpi_k[i], e, velocity_error, candidate, ff);
        if (integration_allowed(p->inertia[i] * u_try, p->limit[i], e))
            for (int col = 0; col < M_INT; col++) s->chain[i][col] = candidate[col];
        double u = gpi_law(p->gpi_k[i], e, velocity_error, s->chain[i], ff);
        tau[i] = saturate(p->inertia[i] * u, p->limit[i]);
        s->u_integral[i] += tau[i] / p->inertia[i] * dt;
    }
}

static void pid(const double kp[], const double ki[], const double kd[], const double inertia[],
                const double limit[], double integral[], const double q[], const double qd[],
                const double target[], const double rate[], const double accel[], double dt,
                double tau[]) {
    for (int i = 0; i < 3; i++) {
        double e = q[i] - target[i], e_dot = qd[i] - rate[i];
        double candidate = integral[i] + e * dt;
        double tried = inertia[i] * (accel[i] - kd[i] * e_dot - kp[i] * e - ki[i] * candidate);
        if (integration_allowed(tried, limit[i], e)) integral[i] = candidate;
        double t = inertia[i] * (accel[i] - kd[i] * e_dot - kp[i] * e - ki[i] * integral[i]);
        tau[i] = saturate(t, limit[i]);
    }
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
    if (p->tracking == 1)
        pid(p->pid_kp, p->pid_ki, p->pid_kd, UNIT_INERTIA, p->limit, s->pid_integral, m->angle,
            m->velocity, c->target, c->target_velocity, c->target_acceleration, c->dt, tau);
    else
        gpi(p, s, m, c, tau);
    for (int i = 0; i < 3; i++)
        command[i] = c->mode == FW_POSITION ? tau[i] : c->assist_gain[i] * tau[i];
}

void fw_hold(const FwControllerParameters *p, FwControllerState *s, const FwMeasured *m,
             const double hold_angle[], double dt, double command[]) {
    double brake[3], g[3];
    pid(p->hold_kp, p->hold_ki, p->hold_kd, UNIT_INERTIA, p->limit, s->hold_integral, m->angle,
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
