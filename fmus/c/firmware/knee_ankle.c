/* The knee–ankle SEA exoskeleton as firmware (seed 000).  Joint angles are the
 * paper's absolute θ1 (shank) and θ2 (thigh); the commands are the SEA motor
 * forces (N).  PD with gravity compensation split by the assist gain
 * (eq. 36, 39, 42–47):
 *   τ_i = kp_i (θ_di − θ_i) − kd_i θ̇_i + k_gi g_i(θ),
 * delivered through each SEA's quasi-steady ratio, f_mi = ratio_i τ_i / r_i.
 * At rest the motors hold k_g g(θ_d) and the wearer the rest.  POSITION and
 * holding use full gravity compensation; TORQUE is the k_g share plus the load,
 * with no position loop.  g(θ) is the leg's rigid-body gravity (ankle torque,
 * knee extension torque). */
#include "device.h"

#ifndef M_PI /* not C99's: math.h has it only as an extension */
#define M_PI 3.14159265358979323846
#endif

/* g(θ): static ankle torque and knee-extension torque (N·m). */
static void gravity(const FwControllerParameters *p, const double theta[], double g[]) {
    double q[2] = {theta[0], M_PI - theta[0] - theta[1]}; /* ankle, knee flexion */
    double zero[2] = {0.0, 0.0}, mass[4], bias[2];
    chain_dynamics(&p->leg, q, zero, mass, bias);
    g[0] = bias[0];
    g[1] = -bias[1]; /* flexion coordinate → extension torque */
}

static void forces(const FwControllerParameters *p, const double torque[], double command[]) {
    for (int j = 0; j < 2; j++) command[j] = p->ratio[j] * torque[j] / p->lever[j];
}

static void pd(const FwControllerParameters *p, const FwMeasured *m, const double target[],
               const double share[], double command[]) {
    double g[2], torque[2];
    gravity(p, m->angle, g);
    for (int j = 0; j < 2; j++)
        torque[j] = p->kp[j] * (target[j] - m->angle[j]) - p->kd[j] * m->velocity[j] +
                    share[j] * g[j];
    forces(p, torque, command);
}

static const double FULL[2] = {1.0, 1.0};

void fw_control(const FwControllerParameters *p, FwControllerState *s, const FwMeasured *m,
                const FwControlInput *c, double command[]) {
    (void)s;
    if (c->mode == FW_POSITION) {
        pd(p, m, c->target, FULL, command);
    } else if (c->mode == FW_TORQUE) {
        double g[2], torque[2];
        gravity(p, m->angle, g);
        for (int j = 0; j < 2; j++) torque[j] = c->assist_gain[j] * g[j] + c->load_torque[j];
        forces(p, torque, command);
    } else {
        pd(p, m, c->target, c->assist_gain, command);
    }
}

void fw_hold(const FwControllerParameters *p, FwControllerState *s, const FwMeasured *m,
             const double hold_angle[], double dt, double command[]) {
    (void)s, (void)dt;
    pd(p, m, hold_angle, FULL, command);
}

void fw_static_torque(const FwControllerParameters *p, const double angle[], double out[]) {
    gravity(p, angle, out);
}

void fw_controller_reset(FwControllerState *s) { s->unused = 0; }
