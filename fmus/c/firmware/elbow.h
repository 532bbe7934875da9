/* The elbow assist exoskeleton's controller (seed 002), per tick. */
#ifndef FW_ELBOW_H
#define FW_ELBOW_H

#include "deadbeat.h"

typedef struct {
    double static_moment;    /* N·m: (M L + m_f l_f) g, the static torque at θ = 0 */
    double torque_per_volt;  /* N·m/V at the joint, at stall: n K_t / R_a */
    double emf_per_rate;     /* V per joint rad/s: K_e n */
    double motor_per_joint;  /* motor speed per joint speed: the gear ratio N2/N1 */
    double wall_stiffness, wall_damping;  /* N·m/rad, N·m·s/rad past the range */
    double hold_stiffness, hold_damping;  /* N·m/rad, N·m·s/rad of the position loop */
    int deadbeat;            /* ASSIST by 0: the gravity model's share, 1: the paper's regulator */
    FwDeadbeat regulator;    /* its design, for the control period it was designed at */
} FwControllerParameters;

typedef struct {
    double observer[3]; /* the dead-beat regulator's x̂(k|k−1); the other laws have no memory */
} FwControllerState;

#endif
