/* KneeAnkleSEA: the 2-DOF leg of seed 000 (shank, thigh, load at the hip) as
 * a full rigid-body model, driven by two series elastic actuators.
 *
 * States: ankle angle q1 = θ1, knee flexion q2 = π − θ1 − θ2, their rates,
 * and each SEA's motor-side slider position and speed.  A SEA is a slider
 * of mass m_m pushed by the (saturated) motor force f_m against viscous
 * friction b_m and a spring k_s whose other end moves with the joint through
 * the lever r:  m_m x_m'' = f_m − b_m x_m' − f_a,  f_a = k_s (x_m − r s),
 * with s the joint's motion in the actuator's sense (ankle q1, knee
 * extension −q2).  With sea_quasi_steady = 1 the fast mode is replaced by
 * its quasi-steady root f_a = f_m m_l / (m_l + m_m) (eq. 30). */
#include "fmi_glue.h"
#include "planar_chain.h"

enum { Q1, Q2, QD1, QD2, XM1, XM2, VM1, VM2 };

/* The leg's rigid-body model; its virtual device's firmware compensates its gravity. */
PlanarChain knee_ankle_leg(const ModelData *m);

/* inline where the plant evaluates it, several times per tick; exported for the
 * firmware's gravity model */
static inline PlanarChain leg_chain(const ModelData *m) {
    PlanarChain c = {
        .n_links = 2,
        .length = {V(shank_length), V(thigh_length)},
        .sign = {1.0, 1.0},
        .n_bodies = 3,
        .body = {{0, V(shank_com), V(shank_mass), V(shank_inertia)},
                 {1, V(thigh_com), V(thigh_mass), V(thigh_inertia)},
                 {1, V(thigh_length), V(load_mass), 0.0}},
        .gravity = V(gravity),
    };
    return c;
}

PlanarChain knee_ankle_leg(const ModelData *m) { return leg_chain(m); }

static int quasi_steady(const ModelData *m) { return V(sea_quasi_steady) > 0.5; }

static double ankle_motor(const ModelData *m) {
    return clamp(V(ankle_motor_force), -V(ankle_force_limit), V(ankle_force_limit));
}

static double knee_motor(const ModelData *m) {
    return clamp(V(knee_motor_force), -V(knee_force_limit), V(knee_force_limit));
}

/* Spring forces f_a1, f_a2 on the leg. */
static void actuator_forces(const ModelData *m, const double *x, double *fa) {
    if (quasi_steady(m)) {
        fa[0] = ankle_motor(m) * V(ankle_load_mass) / (V(ankle_load_mass) + V(ankle_motor_mass));
        fa[1] = knee_motor(m) * V(knee_load_mass) / (V(knee_load_mass) + V(knee_motor_mass));
    } else {
        fa[0] = V(ankle_spring_stiffness) * (x[XM1] - V(ankle_lever) * x[Q1]);
        fa[1] = V(knee_spring_stiffness) * (x[XM2] + V(knee_lever) * x[Q2]);
    }
}

/* Generalized joint forces: actuators, the patient and passive damping. */
static void joint_torques(const ModelData *m, const double *x, const double *fa, double *tau) {
    double slip = V(brake_slip_velocity);
    tau[0] = V(ankle_lever) * fa[0] + V(human_ankle_torque) - V(joint_damping) * x[QD1] +
             brake_torque(V(brake), V(ankle_brake_torque), slip, x[QD1]);
    tau[1] = -(V(knee_lever) * fa[1] + V(human_knee_torque)) - V(joint_damping) * x[QD2] +
             brake_torque(V(brake), V(knee_brake_torque), slip, x[QD2]);
}

const char *model_initialize(ModelData *m) {
    if (V(ankle_min) >= V(ankle_max)) return "ankle_min must be below ankle_max";
    if (V(knee_flexion_min) >= V(knee_flexion_max))
        return "knee_flexion_min must be below knee_flexion_max";
    double *x = m->x;
    x[Q1] = V(ankle_angle_start);
    x[Q2] = M_PI - V(ankle_angle_start) - V(knee_angle_start);
    x[QD1] = V(ankle_velocity_start);
    x[QD2] = -V(ankle_velocity_start) - V(knee_velocity_start);
    /* springs start relaxed */
    x[XM1] = V(ankle_lever) * x[Q1];
    x[XM2] = -V(knee_lever) * x[Q2];
    x[VM1] = V(ankle_lever) * x[QD1];
    x[VM2] = -V(knee_lever) * x[QD2];
    return NULL;
}

void model_derivatives(const ModelData *m, const double *x, double *dx) {
    PlanarChain c = leg_chain(m);
    double fa[2], tau[2], qdd[2];
    actuator_forces(m, x, fa);
    joint_torques(m, x, fa, tau);
    chain_accelerations(&c, &x[Q1], &x[QD1], tau, qdd);
    dx[Q1] = x[QD1];
    dx[Q2] = x[QD2];
    dx[QD1] = qdd[0];
    dx[QD2] = qdd[1];
    if (quasi_steady(m)) {
        /* sliders follow the joints; their deflection is reported from f_a */
        dx[XM1] = V(ankle_lever) * x[QD1];
        dx[XM2] = -V(knee_lever) * x[QD2];
        dx[VM1] = V(ankle_lever) * qdd[0];
        dx[VM2] = -V(knee_lever) * qdd[1];
    } else {
        dx[XM1] = x[VM1];
        dx[XM2] = x[VM2];
        dx[VM1] = (ankle_motor(m) - V(ankle_motor_damping) * x[VM1] - fa[0]) / V(ankle_motor_mass);
        dx[VM2] = (knee_motor(m) - V(knee_motor_damping) * x[VM2] - fa[1]) / V(knee_motor_mass);
    }
}

void model_events(ModelData *m) {
    PlanarChain c = leg_chain(m);
    chain_joint_stop(&c, &m->x[Q1], &m->x[QD1], 0, V(ankle_min), V(ankle_max));
    chain_joint_stop(&c, &m->x[Q1], &m->x[QD1], 1, V(knee_flexion_min), V(knee_flexion_max));
}

void model_outputs(ModelData *m) {
    const double *x = m->x;
    PlanarChain c = leg_chain(m);
    double fa[2], tau[2], qdd[2] = {0.0, 0.0}, hx, hy; /* qdd: the solve fills it */
    actuator_forces(m, x, fa);
    V(ankle_angle) = x[Q1];
    V(knee_flexion) = x[Q2];
    V(knee_angle) = M_PI - x[Q1] - x[Q2];
    V(ankle_velocity) = x[QD1];
    V(knee_velocity) = -x[QD1] - x[QD2];
    V(ankle_motor_force_applied) = ankle_motor(m);
    V(knee_motor_force_applied) = knee_motor(m);
    V(ankle_actuator_force) = fa[0];
    V(knee_actuator_force) = fa[1];
    V(ankle_spring_deflection) = fa[0] / V(ankle_spring_stiffness);
    V(knee_spring_deflection) = fa[1] / V(knee_spring_stiffness);
    V(ankle_device_torque) = V(ankle_lever) * fa[0];
    V(knee_device_torque) = V(knee_lever) * fa[1];
    if (m->sensing) return; /* the firmware's sensors are all above */
    joint_torques(m, x, fa, tau);
    chain_accelerations(&c, &x[Q1], &x[QD1], tau, qdd);
    V(ankle_acceleration) = qdd[0];
    V(knee_flexion_acceleration) = qdd[1];
    chain_joint_position(&c, &x[Q1], 2, &hx, &hy);
    V(hip_x) = hx;
    V(hip_y) = hy;
    double energy = chain_energy(&c, &x[Q1], &x[QD1]);
    if (!quasi_steady(m)) {
        energy += 0.5 * V(ankle_motor_mass) * x[VM1] * x[VM1] +
                  0.5 * V(knee_motor_mass) * x[VM2] * x[VM2] +
                  0.5 * fa[0] * fa[0] / V(ankle_spring_stiffness) +
                  0.5 * fa[1] * fa[1] / V(knee_spring_stiffness);
    }
    V(energy) = energy;
}

int model_stiff(const ModelData *m) { return V(brake) > 0.0; }
