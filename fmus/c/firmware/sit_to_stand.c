/* The sit-to-stand exoskeleton as firmware (seed 001).  The device tracks the
 * protocol's Bézier setpoints (position, rate and acceleration feedforward)
 * with the thesis' GPI controller (eq. 6.8–6.18) or its PID tracking (eq. 6.7;
 * with a step setpoint and k_i = 0 it is the annexed paper's PD regulation),
 * turned into torques by J_e and scaled by the assist level; POSITION tracks
 * at full strength; TORQUE is the k_g share of G(q) plus the loads.  J_e is
 * either each joint's own inertia (the joints controlled independently, the
 * coupling treated as a disturbance: the thesis' design) or M(q), the device's
 * default (fmus/sit_to_stand.py says why).  Holding is the regulation PD plus
 * G(q).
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

/* Torques within the limits for the accelerations u.  Each joint's J_e·u is cut at its
 * limit; with M(q) the others' torques also carry a cut joint's share of the coupling,
 * M_ji u_i, for an acceleration it will not have.  Left in, that share drove the chain
 * for it: with a patient too weak to help, the ankle at its cap while tilting the seated
 * body, the knee's share extended it, lifted the body off the seat and tipped it back
 * past the ankle's 4 rad/s cap.  So the joint furthest over its limit is cut first, its
 * acceleration scaled by the share of its torque it gets (continuous at the limit), the
 * others' torques recomputed, and so on while one is over. */
static void feasible_torques(const Inertia *J, const double u[], const double limit[],
                             double tau[]) {
    torques(J, u, tau);
    int cut[3] = {0, 0, 0};
    double held[3] = {0.0, 0.0, 0.0}, a[3] = {u[0], u[1], u[2]};
    for (int pass = 0; J->coupled && pass < 3; pass++) {
        int worst = -1;
        double over = 1.0;
        for (int i = 0; i < 3; i++)
            if (!cut[i] && fabs(tau[i]) > over * limit[i]) {
                worst = i;
                over = fabs(tau[i]) / limit[i];
            }
        if (worst < 0) break;
        cut[worst] = 1;
        held[worst] = saturate(tau[worst], limit[worst]);
        a[worst] /= over;
        torques(J, a, tau);
        for (int i = 0; i < 3; i++)
            if (cut[i]) tau[i] = held[i];
    }
    for (int i = 0; i < 3; i++) tau[i] = saturate(tau[i], limit[i]);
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
    feasible_torques(J, u, p->limit, tau);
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
    feasible_torques(J, u, limit, tau);
}

static const double UNIT_INERTIA[3] = {1.0, 1.0, 1.0};
static const double ZERO[3] = {0.0, 0.0, 0.0};

/* The reference between setpoints carried on with its acceleration feedforward:
 * q_d + q̇_d·τ + ½q̈_d·τ² and q̇_d + q̈_d·τ on the device's linear extrapolation.
 * That alone holds q̇_d while it feeds q̈_d forward, asking the law to accelerate
 * and to keep its speed at once; at ~100 Hz setpoints the mismatch came back as a
 * torque kick every 10 ms (up to 115 N·m in one tick seated, measured). */
static void reference(const FwControlInput *c, double target[], double rate[]) {
    double tau = c->ahead;
    for (int i = 0; i < 3; i++) {
        target[i] = c->target[i] + 0.5 * c->target_acceleration[i] * tau * tau;
        rate[i] = c->target_velocity[i] + c->target_acceleration[i] * tau;
    }
}

void fw_control(const FwControllerParameters *p, FwControllerState *s, const FwMeasured *m,
                const FwControlInput *c, double command[]) {
    if (c->mode == FW_TORQUE) {
        double g[3];
        gravity(p, m->angle, g);
        for (int i = 0; i < 3; i++) command[i] = c->assist_gain[i] * g[i] + c->load_torque[i];
        return;
    }
    double tau[3], target[3], rate[3];
    reference(c, target, rate);
    FwControlInput in = *c;
    in.target = target;
    in.target_velocity = rate;
    Inertia J = inertia_at(p, p->coupled, p->tracking == 1 ? p->pid_inertia : p->inertia,
                           m->angle);
    if (p->tracking == 1)
        pid(p->pid_kp, p->pid_ki, p->pid_kd, &J, p->limit, s->pid_integral, m->angle,
            m->velocity, target, rate, c->target_acceleration, c->dt, tau);
    else
        gpi(p, s, m, &in, &J, tau);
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
