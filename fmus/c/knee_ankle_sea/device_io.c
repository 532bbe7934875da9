/* The knee–ankle plant's binding to its firmware: what the firmware senses
 * (the paper's θ1, θ2, their rates, the torque each SEA delivers; the spring
 * deflections and actuator forces as extra channels) and what it drives (the
 * SEA motor forces, and the simulated wearer's torques and the brakes). */
#include "fmi_glue.h"

PlanarChain knee_ankle_leg(const ModelData *m);

int device_joints(void) { return 2; }
int device_sensors(void) { return 4; }

const char *device_configure(ModelData *m, FwControllerParameters *p, double mechanical[][2],
                             double cap[]) {
    p->leg = knee_ankle_leg(m);
    for (int j = 0; j < 2; j++) {
        p->kp[j] = A(kp)[j];
        p->kd[j] = A(kd)[j];
    }
    p->lever[0] = V(ankle_lever);
    p->lever[1] = V(knee_lever);
    p->ratio[0] = (V(ankle_motor_mass) + V(ankle_load_mass)) / V(ankle_load_mass);
    p->ratio[1] = (V(knee_motor_mass) + V(knee_load_mass)) / V(knee_load_mass);
    mechanical[0][0] = V(ankle_min);
    mechanical[0][1] = V(ankle_max);
    mechanical[1][0] = A(knee_angle_range)[0];
    mechanical[1][1] = A(knee_angle_range)[1];
    cap[0] = V(ankle_force_limit);
    cap[1] = V(knee_force_limit);
    return NULL;
}

void device_capacity(const ModelData *m, double capacity[]) {
    capacity[0] = V(ankle_force_limit) * V(ankle_lever);
    capacity[1] = V(knee_force_limit) * V(knee_lever);
}

void device_sense(ModelData *m, FwMeasured *out) {
    m->sensing = 1;
    model_outputs(m);
    m->sensing = 0;
    out->angle[0] = V(ankle_angle);
    out->angle[1] = V(knee_angle);
    out->velocity[0] = V(ankle_velocity);
    out->velocity[1] = V(knee_velocity);
    out->device_torque[0] = V(ankle_device_torque);
    out->device_torque[1] = V(knee_device_torque);
    out->sensors[0] = V(ankle_spring_deflection);
    out->sensors[1] = V(knee_spring_deflection);
    out->sensors[2] = V(ankle_actuator_force);
    out->sensors[3] = V(knee_actuator_force);
}

void device_actuate(ModelData *m, const FwActuation *a) {
    V(ankle_motor_force) = a->command[0];
    V(knee_motor_force) = a->command[1];
    V(human_ankle_torque) = a->human_torque[0];
    V(human_knee_torque) = a->human_torque[1];
    V(brake) = a->brake;
}

void device_report(ModelData *m) { (void)m; }
