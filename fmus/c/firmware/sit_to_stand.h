/* The sit-to-stand exoskeleton's controller (seed 001), per tick. */
#ifndef FW_SIT_TO_STAND_H
#define FW_SIT_TO_STAND_H

#include "../planar_chain.h"

#define FW_GPI_INTEGRATORS 4 /* m of the thesis' GPI: (s² + 2ζω s + ω²)³ has 6 poles */

typedef struct {
    PlanarChain body;                      /* shank, thigh, HAT: their gravity torques */
    int tracking;                          /* 0 GPI, 1 PID */
    int coupled;                           /* J_e: 0 `inertia` per joint, 1 M(q) (see .c) */
    double gpi_k[3][FW_GPI_INTEGRATORS + 2]; /* k_0 … k_{m+1} per joint (eq. 6.12) */
    double pid_kp[3], pid_ki[3], pid_kd[3];  /* the PID tracking gains, 1/s², 1/s³, 1/s */
    double pid_inertia[3];                 /* the PID's J_e per joint (1: gains in N·m/rad) */
    double hold_kp[3], hold_ki[3], hold_kd[3]; /* the regulation PD used to hold */
    double inertia[3];                     /* J_e: each joint's inertia, seated (kg·m²) */
    double limit[3];                       /* N·m, both sides of a joint */
} FwControllerParameters;

typedef struct {
    double chain[3][FW_GPI_INTEGRATORS];   /* ∫e, ∬e, … per joint */
    double u_integral[3];                  /* ∫u: the GPI's velocity reconstruction */
    double pid_integral[3], hold_integral[3];
} FwControllerState;

#endif
