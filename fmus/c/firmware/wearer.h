/* The simulated wearer: the human half of a simulated session, one control
 * tick at a time.  The person tries to follow the exercise's target with
 * their own muscles: an internal model of their limb's weight (the static
 * torque at the posture they sensed) plus a neuromuscular PID on the
 * target.  60 % of the stiffness and damping act at once (intrinsic
 * visco-elasticity), the rest and the integral act on what they sensed one
 * reaction delay ago; the torque is limited by their strength (less on the
 * affected side, less with every repetition: fatigue), with conditional
 * integration (no wind-up at the limit), and low-pass (Ornstein–Uhlenbeck)
 * motor noise from the seeded generator of rng.h is added.  The integral is
 * how a person learns the share of the load the device carries: at rest it
 * settles the wearer's torque at (1 − k_g) g(θ) (seed 000 eq. 23–24).
 *
 * The gains and strengths come from the design side (Python:
 * sessions/simulated_patient.py); this file is only the per-tick law. */
#ifndef FW_WEARER_H
#define FW_WEARER_H

#include "rng.h"
#include "supervisor.h"

#define FW_MAX_DELAY_TICKS 1000 /* 1 s of reaction delay at 1 kHz */

typedef struct {
    double kp[FW_MAX_JOINTS], kd[FW_MAX_JOINTS], ki[FW_MAX_JOINTS]; /* N·m/rad, N·m·s/rad, N·m/(rad·s) */
    double capacity[FW_MAX_JOINTS];  /* N·m at full strength */
    double intrinsic_share;          /* of kp and kd acting without delay */
    double fatigue_per_repetition;   /* fraction of strength per repetition */
    double noise_torque;             /* N·m, standard deviation */
    double noise_time_constant;      /* s */
    int delay_ticks;
    double dt;                       /* s */
} FwWearerParameters;

typedef struct {
    FwWearerParameters p;
    double decay, kick;              /* of the noise, per tick */
    /* what the wearer sensed, one reaction delay back: angle, velocity, static torque */
    double ring[FW_MAX_DELAY_TICKS + 1][FW_MAX_JOINTS][3];
    int pos;
    int filled;
    int n;
    double integral[FW_MAX_JOINTS];
    double noise[FW_MAX_JOINTS];
    double repetitions_done;
    FwRng rng;
} FwWearer;

/* Returns NULL, or what is wrong with the parameters. */
const char *fw_wearer_init(FwWearer *w, int n, const FwWearerParameters *p, unsigned long long seed);
double fw_wearer_fatigue(const FwWearer *w);
/* The wearer's joint torques (N·m) for this tick. */
void fw_wearer_torque(FwWearer *w, const double angle[], const double velocity[],
                      const double target[], const double target_velocity[],
                      const double static_torque[], const double push[], double out[]);

#endif
