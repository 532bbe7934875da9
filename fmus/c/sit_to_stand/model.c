/* SitToStand: the 3-link sagittal chain of seed 001 (shank, thigh,
 * head-arms-trunk) anchored at the ankle, both legs lumped, with a compliant
 * one-sided seat under the hip and, optionally, backlash in the six actuator
 * couplings (ankle, knee, hip; left and right).
 *
 * Joint coordinates: q1 shank angle from the ground, q2 knee flexion, q3 hip
 * flexion (clockwise, hence sign -1 in the chain).  Actuator commands are
 * saturated at the per-actuator torque limits.  With backlash = 0 a motor
 * is rigidly coupled and its torque reaches the joint directly (its states
 * just follow the joint); with backlash > 0 the motor is an inertia that
 * drives the joint through a dead band followed by a stiff, damped coupling. */
#include "fmi_glue.h"
#include "planar_chain.h"

#define NJ 3
#define NS 2
#define MOTOR_ANGLE(j, s) (2 * NJ + (j) * NS + (s))
#define MOTOR_SPEED(j, s) (2 * NJ + NJ * NS + (j) * NS + (s))

/* The body's rigid-body model; its virtual device's firmware compensates its gravity. */
PlanarChain sit_to_stand_body(const ModelData *m);

/* inline where the plant evaluates it, several times per tick; exported for the
 * firmware's gravity model */
static inline PlanarChain body_chain(const ModelData *m) {
    PlanarChain c = {
        .n_links = 3,
        .length = {V(shank_length), V(thigh_length), V(hat_length)},
        .sign = {1.0, 1.0, -1.0},
        .n_bodies = 3,
        .body = {{0, V(shank_com), V(shank_mass), V(shank_inertia)},
                 {1, V(thigh_com), V(thigh_mass), V(thigh_inertia)},
                 {2, V(hat_com), V(hat_mass), V(hat_inertia)}},
        .gravity = V(gravity),
    };
    return c;
}

PlanarChain sit_to_stand_body(const ModelData *m) { return body_chain(m); }

/* Saturated motor torque of joint j, side s. */
static double motor_torque(const ModelData *m, int j, int s) {
    static const int command[NJ][NS] = {{AT_ankle_torque_left, AT_ankle_torque_right},
                                        {AT_knee_torque_left, AT_knee_torque_right},
                                        {AT_hip_torque_left, AT_hip_torque_right}};
    const double limit[NJ] = {V(ankle_torque_limit), V(knee_torque_limit), V(hip_torque_limit)};
    return clamp(m->v[command[j][s]], -limit[j], limit[j]);
}

static int has_backlash(const ModelData *m) { return V(backlash) > 0.0; }

/* Torque the coupling of (j, s) passes to the joint. */
static double coupling_torque(const ModelData *m, const double *x, int j, int s) {
    if (!has_backlash(m)) return motor_torque(m, j, s);
    double half = 0.5 * V(backlash);
    double slip = x[MOTOR_ANGLE(j, s)] - x[j];
    double engaged;
    if (slip > half) engaged = slip - half;
    else if (slip < -half) engaged = slip + half;
    else return 0.0;
    double t = V(coupling_stiffness) * engaged +
               V(coupling_damping) * (x[MOTOR_SPEED(j, s)] - x[NJ + j]);
    /* a dead band can push but never pull the link back */
    return (t * engaged > 0.0) ? t : 0.0;
}

typedef struct {
    double normal, friction;
} SeatForce;

static SeatForce seat_force(const ModelData *m, const PlanarChain *c, const double *x) {
    SeatForce f = {0.0, 0.0};
    if (V(chair_height) <= 0.0) return f;
    double hx, hy, vx, vy;
    chain_joint_position(c, x, 2, &hx, &hy);
    double depth = V(chair_height) - (V(ankle_height) + hy - V(seat_contact_offset));
    if (depth <= 0.0) return f;
    chain_joint_velocity(c, x, &x[NJ], 2, &vx, &vy);
    /* Hunt-Crossley: damping grows with depth, so the force starts at zero */
    f.normal = V(seat_stiffness) * depth * (1.0 - V(seat_damping) * vy);
    if (f.normal < 0.0) f.normal = 0.0;
    f.friction = -V(seat_friction_coefficient) * f.normal * tanh(vx / V(seat_slip_velocity));
    return f;
}

static void joint_torques(const ModelData *m, const PlanarChain *c, const double *x, double *tau) {
    const double human[NJ] = {V(human_ankle_torque), V(human_knee_torque), V(human_hip_torque)};
    const double holding[NJ] = {V(ankle_brake_torque), V(knee_brake_torque), V(hip_brake_torque)};
    double seat[NJ];
    SeatForce f = seat_force(m, c, x);
    chain_point_force(c, x, 2, f.friction, f.normal, seat);
    for (int j = 0; j < NJ; j++) {
        tau[j] = human[j] + seat[j] - V(joint_damping) * x[NJ + j] +
                 brake_torque(V(brake), holding[j], V(brake_slip_velocity), x[NJ + j]);
        for (int s = 0; s < NS; s++) tau[j] += coupling_torque(m, x, j, s);
    }
}

static void follow_joints(ModelData *m) {
    for (int j = 0; j < NJ; j++)
        for (int s = 0; s < NS; s++) {
            m->x[MOTOR_ANGLE(j, s)] = m->x[j];
            m->x[MOTOR_SPEED(j, s)] = m->x[NJ + j];
        }
}

const char *model_initialize(ModelData *m) {
    if (V(ankle_min) >= V(ankle_max)) return "ankle_min must be below ankle_max";
    if (V(knee_min) >= V(knee_max)) return "knee_min must be below knee_max";
    if (V(hip_min) >= V(hip_max)) return "hip_min must be below hip_max";
    m->x[0] = V(ankle_angle_start);
    m->x[1] = V(knee_angle_start);
    m->x[2] = V(hip_angle_start);
    m->x[3] = V(ankle_velocity_start);
    m->x[4] = V(knee_velocity_start);
    m->x[5] = V(hip_velocity_start);
    follow_joints(m);
    return NULL;
}

void model_derivatives(const ModelData *m, const double *x, double *dx) {
    PlanarChain c = body_chain(m);
    double tau[NJ], qdd[NJ];
    joint_torques(m, &c, x, tau);
    chain_accelerations(&c, x, &x[NJ], tau, qdd);
    for (int j = 0; j < NJ; j++) {
        dx[j] = x[NJ + j];
        dx[NJ + j] = qdd[j];
        for (int s = 0; s < NS; s++) {
            dx[MOTOR_ANGLE(j, s)] = x[MOTOR_SPEED(j, s)];
            dx[MOTOR_SPEED(j, s)] =
                has_backlash(m)
                    ? (motor_torque(m, j, s) - coupling_torque(m, x, j, s)) / V(motor_inertia)
                    : qdd[j];
        }
    }
}

void model_events(ModelData *m) {
    PlanarChain c = body_chain(m);
    chain_joint_stop(&c, m->x, &m->x[NJ], 0, V(ankle_min), V(ankle_max));
    chain_joint_stop(&c, m->x, &m->x[NJ], 1, V(knee_min), V(knee_max));
    chain_joint_stop(&c, m->x, &m->x[NJ], 2, V(hip_min), V(hip_max));
    if (!has_backlash(m)) follow_joints(m);
}

void model_outputs(ModelData *m) {
    const double *x = m->x;
    PlanarChain c = body_chain(m);
    double tau[NJ], qdd[NJ], px, py;
    static const int angle[NJ] = {AT_ankle_angle, AT_knee_angle, AT_hip_angle};
    static const int speed[NJ] = {AT_ankle_velocity, AT_knee_velocity, AT_hip_velocity};
    static const int accel[NJ] = {AT_ankle_acceleration, AT_knee_acceleration,
                                  AT_hip_acceleration};
    static const int device[NJ] = {AT_ankle_device_torque, AT_knee_device_torque,
                                   AT_hip_device_torque};
    static const int applied[NJ][NS] = {
        {AT_ankle_torque_applied_left, AT_ankle_torque_applied_right},
        {AT_knee_torque_applied_left, AT_knee_torque_applied_right},
        {AT_hip_torque_applied_left, AT_hip_torque_applied_right}};
    double energy = 0.0;
    if (!m->sensing) { /* no sensor of the firmware reads the accelerations or energy */
        joint_torques(m, &c, x, tau);
        chain_accelerations(&c, x, &x[NJ], tau, qdd);
        energy = chain_energy(&c, x, &x[NJ]);
    }
    for (int j = 0; j < NJ; j++) {
        m->v[angle[j]] = x[j];
        m->v[speed[j]] = x[NJ + j];
        if (!m->sensing) m->v[accel[j]] = qdd[j];
        double sum = 0.0;
        for (int s = 0; s < NS; s++) {
            sum += coupling_torque(m, x, j, s);
            m->v[applied[j][s]] = motor_torque(m, j, s);
            if (has_backlash(m)) {
                double w = x[MOTOR_SPEED(j, s)];
                double slip = fabs(x[MOTOR_ANGLE(j, s)] - x[j]) - 0.5 * V(backlash);
                energy += 0.5 * V(motor_inertia) * w * w;
                if (slip > 0.0) energy += 0.5 * V(coupling_stiffness) * slip * slip;
            }
        }
        m->v[device[j]] = sum;
    }
    SeatForce f = seat_force(m, &c, x);
    V(seat_reaction) = f.normal;
    V(seat_friction) = f.friction;
    V(seated) = f.normal > 0.0 ? 1.0 : 0.0;
    chain_center_of_mass(&c, x, &px, &py);
    V(com_x) = px;
    V(com_y) = py;
    if (m->sensing) return;
    chain_joint_position(&c, x, 2, &px, &py);
    V(hip_x) = px;
    V(hip_y) = py;
    V(energy) = energy;
}

int model_stiff(const ModelData *m) { return V(brake) > 0.0; }
