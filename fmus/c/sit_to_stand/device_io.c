/* The sit-to-stand plant's binding to its firmware: what the firmware senses
 * (ankle, knee and hip angles, rates and the torque both sides' actuators put
 * on each joint; the seat's reaction, whether seated, and the centre of mass
 * as extra channels) and what it drives (each joint's two actuators, half the
 * command each; the simulated wearer's torques and the brakes). */
#include "fmi_glue.h"

PlanarChain sit_to_stand_body(const ModelData *m);

int device_joints(void) { return 3; }
int device_sensors(void) { return 4; }

const char *device_configure(ModelData *m, FwControllerParameters *p, double mechanical[][2],
                             double cap[]) {
    p->body = sit_to_stand_body(m);
    p->tracking = V(tracking) > 0.5;
    p->coupled = V(inertia_coupling) > 0.5;
    for (int j = 0; j < 3; j++) {
        for (int k = 0; k < FW_GPI_INTEGRATORS + 2; k++)
            p->gpi_k[j][k] = A(gpi_gains)[j * (FW_GPI_INTEGRATORS + 2) + k];
        p->pid_kp[j] = A(pid_kp)[j];
        p->pid_ki[j] = A(pid_ki)[j];
        p->pid_kd[j] = A(pid_kd)[j];
        p->hold_kp[j] = A(hold_kp)[j];
        p->hold_ki[j] = A(hold_ki)[j];
        p->hold_kd[j] = A(hold_kd)[j];
        p->inertia[j] = A(effective_inertia)[j];
        p->pid_inertia[j] = A(pid_inertia)[j];
    }
    if (!(p->inertia[0] > 0 && p->inertia[1] > 0 && p->inertia[2] > 0))
        return "effective_inertia must be positive";
    if (!(p->pid_inertia[0] > 0 && p->pid_inertia[1] > 0 && p->pid_inertia[2] > 0))
        return "pid_inertia must be positive";
    double per_side[3] = {V(ankle_torque_limit), V(knee_torque_limit), V(hip_torque_limit)};
    mechanical[0][0] = V(ankle_min);
    mechanical[0][1] = V(ankle_max);
    mechanical[1][0] = V(knee_min);
    mechanical[1][1] = V(knee_max);
    mechanical[2][0] = V(hip_min);
    mechanical[2][1] = V(hip_max);
    for (int j = 0; j < 3; j++) cap[j] = p->limit[j] = 2.0 * per_side[j];
    return NULL;
}

void device_capacity(const ModelData *m, double capacity[]) {
    capacity[0] = 2.0 * V(ankle_torque_limit);
    capacity[1] = 2.0 * V(knee_torque_limit);
    capacity[2] = 2.0 * V(hip_torque_limit);
}

void device_sense(ModelData *m, FwMeasured *out) {
    m->sensing = 1;
    model_outputs(m);
    m->sensing = 0;
    out->angle[0] = V(ankle_angle);
    out->angle[1] = V(knee_angle);
    out->angle[2] = V(hip_angle);
    out->velocity[0] = V(ankle_velocity);
    out->velocity[1] = V(knee_velocity);
    out->velocity[2] = V(hip_velocity);
    out->device_torque[0] = V(ankle_device_torque);
    out->device_torque[1] = V(knee_device_torque);
    out->device_torque[2] = V(hip_device_torque);
    out->sensors[0] = V(seat_reaction);
    out->sensors[1] = V(seated);
    out->sensors[2] = V(com_x);
    out->sensors[3] = V(com_y);
}

void device_actuate(ModelData *m, const FwActuation *a) {
    /* each joint's two actuators (left, right) share its command */
    V(ankle_torque_left) = V(ankle_torque_right) = a->command[0] / 2;
    V(knee_torque_left) = V(knee_torque_right) = a->command[1] / 2;
    V(hip_torque_left) = V(hip_torque_right) = a->command[2] / 2;
    V(human_ankle_torque) = a->human_torque[0];
    V(human_knee_torque) = a->human_torque[1];
    V(human_hip_torque) = a->human_torque[2];
    V(brake) = a->brake;
}

void device_report(ModelData *m) { (void)m; }
