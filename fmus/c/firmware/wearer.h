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
 * What strength, range and spasticity tests measure is added on top of
 * the voluntary torque, unlimited by strength and unfatigued (tissue and
 * reflex are not willed):
 *   - the maximal voluntary torque differs by direction (capacity_positive
 *     in the joint's + direction, capacity_negative in its −), and falls with
 *     the speed of shortening by Hill's hyperbola (1 − v/v_max) / (1 + v /
 *     (k v_max)) when max_shortening_velocity is set (eccentric: unchanged);
 *   - passive tissue: elastic about a neutral angle, viscous, and an
 *     exponential rise towards each end of the passive range, which is
 *     end_range_torque at end_range_low/high and grows e-fold every
 *     end_range_width;
 *   - a spastic stretch reflex: when the muscle stretched by motion in
 *     stretch_sign's direction is stretched faster than the threshold
 *     velocity past the catch angle (as sensed one reflex delay ago), it
 *     resists with reflex_gain · (stretch speed − threshold) — the catch
 *     of the Tardieu scale, absent in slow stretches.
 * A relaxed wearer (fw_wearer_relax) puts no voluntary torque: only the
 * tissue, the reflex and the motor noise remain (a passive test).  A wearer
 * asked for a maximal effort (fw_wearer_maximal) reads each joint's push as
 * a share s in [-1, 1] of their maximal voluntary torque in that joint's
 * + or − direction: their voluntary torque goes from what they do to follow
 * the cue (s = 0) to that maximum (|s| = 1), (1 − |s|) follow + |s| max, so
 * a strength test reaches the maximum whatever the device carries; fatigue
 * and the speed of shortening still bound it.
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
    double capacity_positive[FW_MAX_JOINTS]; /* N·m at full strength, in the + direction */
    double capacity_negative[FW_MAX_JOINTS]; /* N·m at full strength, in the − direction */
    double max_shortening_velocity;          /* rad/s, Hill's v_max; 0: no force–velocity */
    double hill_curvature;                   /* Hill's k = a / F_max */
    /* passive tissue */
    double passive_stiffness[FW_MAX_JOINTS]; /* N·m/rad about passive_neutral */
    double passive_neutral[FW_MAX_JOINTS];   /* rad */
    double passive_damping[FW_MAX_JOINTS];   /* N·m·s/rad */
    double end_range_low[FW_MAX_JOINTS], end_range_high[FW_MAX_JOINTS]; /* rad */
    double end_range_torque[FW_MAX_JOINTS];  /* N·m at either end of the passive range */
    double end_range_width;                  /* rad per e-fold rise */
    /* spastic stretch reflex */
    double stretch_sign[FW_MAX_JOINTS];      /* +1, −1: motion that stretches; 0: none */
    double reflex_catch_angle[FW_MAX_JOINTS];         /* rad */
    double reflex_threshold_velocity[FW_MAX_JOINTS];  /* rad/s of stretch */
    double reflex_gain[FW_MAX_JOINTS];                /* N·m·s/rad above the threshold */
    int reflex_delay_ticks;                  /* sensing to reflex torque */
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
    int relaxed;                     /* 1: no voluntary torque (a passive test) */
    int maximal;                     /* 1: push is a share of the maximal voluntary torque */
    FwRng rng;
} FwWearer;

/* Returns NULL, or what is wrong with the parameters. */
const char *fw_wearer_init(FwWearer *w, int n, const FwWearerParameters *p, unsigned long long seed);
double fw_wearer_fatigue(const FwWearer *w);
/* 1: the wearer relaxes from this tick on (their learnt share is forgotten);
 * 0: they take part again. */
void fw_wearer_relax(FwWearer *w, int relaxed);
/* 1: `push` is the share of their maximal voluntary torque the wearer gives
 * from this tick on; 0: they follow the cue and push with `push` N·m. */
void fw_wearer_maximal(FwWearer *w, int maximal);
/* The wearer's joint torques (N·m) for this tick. */
void fw_wearer_torque(FwWearer *w, const double angle[], const double velocity[],
                      const double target[], const double target_velocity[],
                      const double static_torque[], const double push[], double out[]);

#endif
