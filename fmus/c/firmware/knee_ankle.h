/* The knee–ankle SEA exoskeleton's controller (seed 000), per tick. */
#ifndef FW_KNEE_ANKLE_H
#define FW_KNEE_ANKLE_H

#include "../planar_chain.h"

typedef struct {
    PlanarChain leg;      /* the leg's rigid-body model: its gravity torques */
    double kp[2], kd[2];  /* N·m/rad, N·m·s/rad (the paper: 502, 495; 41, 38) */
    double lever[2];      /* m: l5 at the ankle, l2/2 at the knee */
    double ratio[2];      /* (m_m + m_l) / m_l of each SEA (eq. 30) */
} FwControllerParameters;

typedef struct {
    int unused; /* PD and gravity compensation have no memory */
} FwControllerState;

#endif
