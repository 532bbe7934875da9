/* The elbow assist exoskeleton as firmware (seed 002).
 *
 * ASSIST: the patient moves the forearm; the device adds the assist share
 * k_g of the static torque M L g cos θ, turned into armature voltage with the
 * motor's torque per volt, plus the back-EMF of the present speed so that the
 * motor does not brake the patient's motion.  Near the therapist's range
 * limits a stiff virtual wall pushes back.  TORQUE adds the load torque to the
 * share.  POSITION and holding are a position loop with full gravity
 * compensation.
 *
 * The paper's dead-beat regulator (deadbeat.c) regulates the accelerating
 * torque with an observer that estimates the gravity voltage as an input
 * disturbance from the measured motor speed, and cancels the k_g share of
 * it.  It cannot tell the patient's torque from gravity, so inside a session
 * the gravity share comes from the model; the regulator is the ASSIST law
 * only when `deadbeat` is set (the paper's reproductions), at the control
 * period its design is for (one tick per sample, the voltage held between). */
#include <math.h>

#include "device.h"

static double gravity_torque(const FwControllerParameters *p, double angle) {
    return p->static_moment * cos(angle);
}

static double volts(const FwControllerParameters *p, double torque, double velocity) {
    return torque / p->torque_per_volt + p->emf_per_rate * velocity;
}

static double position_loop(const FwControllerParameters *p, double theta, double omega,
                            double target, double rate) {
    double torque = p->hold_stiffness * (target - theta) + p->hold_damping * (rate - omega) +
                    gravity_torque(p, theta);
    return volts(p, torque, omega);
}

void fw_control(const FwControllerParameters *p, FwControllerState *s, const FwMeasured *m,
                const FwControlInput *c, double command[]) {
    double theta = m->angle[0], omega = m->velocity[0];
    if (c->mode == FW_ASSIST && p->deadbeat) {
        command[0] = fw_deadbeat_step(&p->regulator, s->observer, c->assist_gain[0],
                                      p->motor_per_joint * omega, 0.0);
        return;
    }
    if (c->mode == FW_POSITION) {
        command[0] = position_loop(p, theta, omega, c->target[0], c->target_velocity[0]);
        return;
    }
    double torque = c->assist_gain[0] * gravity_torque(p, theta);
    if (c->mode == FW_TORQUE) torque += c->load_torque[0];
    double lo = c->range[0][0], hi = c->range[0][1];
    if (theta > hi)
        torque -= p->wall_stiffness * (theta - hi) + p->wall_damping * (omega > 0.0 ? omega : 0.0);
    else if (theta < lo)
        torque += p->wall_stiffness * (lo - theta) - p->wall_damping * (omega < 0.0 ? omega : 0.0);
    command[0] = volts(p, torque, omega);
}

void fw_hold(const FwControllerParameters *p, FwControllerState *s, const FwMeasured *m,
             const double hold_angle[], double dt, double command[]) {
    (void)s, (void)dt;
    command[0] = position_loop(p, m->angle[0], m->velocity[0], hold_angle[0], 0.0);
}

void fw_static_torque(const FwControllerParameters *p, const double angle[], double out[]) {
    out[0] = gravity_torque(p, angle[0]);
}

void fw_controller_reset(FwControllerState *s) {
    for (int i = 0; i < 3; i++) s->observer[i] = 0.0;
}
