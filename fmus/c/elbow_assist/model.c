/* ElbowAssist: the elbow exoskeleton of seed 002.  An armature-controlled DC
 * motor (inductance neglected, as in the paper's first-order speed model)
 * drives the forearm through a gear of ratio n = N2/N1; the load is a point
 * mass M at L plus, for a patient, the forearm and hand.  At the joint:
 *   (J_r n^2 + J) θ'' = n K_t i − n^2 b θ' − τ_g(θ) + τ_h,
 *   i = (V − K_e n θ') / R_a,  τ_g = (M L + m_f l_f) g cos θ,
 * with V saturated at ±voltage_limit and plastic stops at the joint limits. */
#include "fmi_glue.h"

enum { THETA, OMEGA };

static double load_inertia(const ModelData *m) {
    return V(load_mass) * V(bar_length) * V(bar_length) + V(forearm_inertia) +
           V(forearm_mass) * V(forearm_com) * V(forearm_com);
}

static double total_inertia(const ModelData *m) {
    return V(rotor_inertia) * V(gear_ratio) * V(gear_ratio) + load_inertia(m);
}

static double static_moment(const ModelData *m) {
    return (V(load_mass) * V(bar_length) + V(forearm_mass) * V(forearm_com)) * V(gravity);
}

static double voltage(const ModelData *m) {
    return clamp(V(armature_voltage), -V(voltage_limit), V(voltage_limit));
}

static double current(const ModelData *m, const double *x) {
    return (voltage(m) - V(back_emf_constant) * V(gear_ratio) * x[OMEGA]) /
           V(armature_resistance);
}

static double acceleration(const ModelData *m, const double *x) {
    double n = V(gear_ratio);
    double motor = n * V(torque_constant) * current(m, x) - n * n * V(motor_friction) * x[OMEGA];
    double brake = brake_torque(V(brake), V(brake_holding_torque), V(brake_slip_velocity),
                                x[OMEGA]);
    return (motor - static_moment(m) * cos(x[THETA]) + V(human_torque) + brake) /
           total_inertia(m);
}

const char *model_initialize(ModelData *m) {
    if (V(angle_min) >= V(angle_max)) return "angle_min must be below angle_max";
    m->x[THETA] = V(angle_start);
    m->x[OMEGA] = V(velocity_start);
    return NULL;
}

void model_derivatives(const ModelData *m, const double *x, double *dx) {
    dx[THETA] = x[OMEGA];
    dx[OMEGA] = acceleration(m, x);
}

void model_events(ModelData *m) {
    double *x = m->x;
    if (x[THETA] < V(angle_min)) {
        x[THETA] = V(angle_min);
        if (x[OMEGA] < 0.0) x[OMEGA] = 0.0;
    } else if (x[THETA] > V(angle_max)) {
        x[THETA] = V(angle_max);
        if (x[OMEGA] > 0.0) x[OMEGA] = 0.0;
    }
}

void model_outputs(ModelData *m) {
    const double *x = m->x;
    double accel = acceleration(m, x);
    double i = current(m, x);
    double static_torque = static_moment(m) * cos(x[THETA]);
    V(elbow_angle) = x[THETA];
    V(elbow_velocity) = x[OMEGA];
    V(elbow_acceleration) = accel;
    V(motor_speed) = V(gear_ratio) * x[OMEGA];
    V(applied_voltage) = voltage(m);
    V(armature_current) = i;
    V(motor_torque) = V(gear_ratio) * V(torque_constant) * i;
    V(gravity_torque) = static_torque;
    V(joint_torque) = load_inertia(m) * accel + static_torque;
    V(energy) = 0.5 * total_inertia(m) * x[OMEGA] * x[OMEGA] + static_moment(m) * sin(x[THETA]);
}

int model_stiff(const ModelData *m) { return V(brake) > 0.0; }
