/* The elbow assist exoskeleton's controller (seed 002), per tick. */
#ifndef FW_ELBOW_H
#define FW_ELBOW_H

typedef struct {
    double static_moment;    /* N·m: (M L + m_f l_f) g, the static torque at θ = 0 */
    double torque_per_volt;  /* N·m/V at the joint, at stall: n K_t / R_a */
    double emf_per_rate;     /* V per joint rad/s: K_e n */
    double wall_stiffness, wall_damping;  /* N·m/rad, N·m·s/rad past the range */
    double hold_stiffness, hold_damping;  /* N·m/rad, N·m·s/rad of the position loop */
} FwControllerParameters;

typedef struct {
    int unused; /* the elbow's laws have no memory */
} FwControllerState;

#endif
