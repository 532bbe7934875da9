/* The elbow plant's binding to its firmware: what the firmware senses
 * (angle, speed, motor torque; armature current, motor speed and applied
 * voltage as extra channels) and what it drives (armature voltage, and the
 * simulated wearer's torque and the brake, which act on the same joint); the
 * dead-beat regulator's design comes in and its observer's estimate goes out. */
#include "fmi_glue.h"

int device_joints(void) { return 1; }
int device_sensors(void) { return 3; }

const char *device_configure(ModelData *m, FwControllerParameters *p, double mechanical[][2],
                             double cap[]) {
    double n = V(gear_ratio);
    p->static_moment =
        (V(load_mass) * V(bar_length) + V(forearm_mass) * V(forearm_com)) * V(gravity);
    p->torque_per_volt = n * V(torque_constant) / V(armature_resistance);
    p->emf_per_rate = V(back_emf_constant) * n;
    p->wall_stiffness = V(wall_stiffness);
    p->wall_damping = V(wall_damping);
    p->hold_stiffness = V(hold_stiffness);
    p->hold_damping = V(hold_damping);
    p->motor_per_joint = n;
    p->deadbeat = V(deadbeat) > 0.5;
    FwDeadbeat *r = &p->regulator;
    r->n = (int)V(deadbeat_order);
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) r->phi[i][j] = A(deadbeat_phi)[3 * i + j];
        r->gamma[i] = A(deadbeat_gamma)[i];
        r->c[i] = A(deadbeat_c)[i];
        r->k[i] = A(deadbeat_k)[i];
    }
    r->l[0] = A(deadbeat_l)[0];
    r->l[1] = A(deadbeat_l)[1];
    r->limit = V(voltage_limit);
    if (p->deadbeat && r->n != 2 && r->n != 3) return "deadbeat_order must be 2 or 3";
    /* the gains are dead-beat only at the period they were designed for */
    if (p->deadbeat && fabs(V(control_period) - V(deadbeat_sample_time)) > 1e-12)
        return "the dead-beat regulator runs at its design's sample time: set control_period "
               "to deadbeat_sample_time";
    mechanical[0][0] = V(angle_min);
    mechanical[0][1] = V(angle_max);
    cap[0] = V(voltage_limit);
    return NULL;
}

void device_capacity(const ModelData *m, double capacity[]) {
    capacity[0] = V(voltage_limit) * V(gear_ratio) * V(torque_constant) / V(armature_resistance);
}

void device_sense(ModelData *m, FwMeasured *out) {
    model_outputs(m);
    out->angle[0] = V(elbow_angle);
    out->velocity[0] = V(elbow_velocity);
    out->device_torque[0] = V(motor_torque);
    out->sensors[0] = V(armature_current);
    out->sensors[1] = V(motor_speed);
    out->sensors[2] = V(applied_voltage);
}

void device_actuate(ModelData *m, const FwActuation *a) {
    V(armature_voltage) = a->command[0];
    V(human_torque) = a->human_torque[0];
    V(brake) = a->brake;
}

void device_report(ModelData *m) {
    for (int i = 0; i < 3; i++) A(deadbeat_estimate)[i] = m->fw.state.observer[i];
}
