/* The simulated wearer's law (firmware/wearer.c) replayed open loop on a
 * recorded session, for identification: given what the wearer sensed and was
 * asked to do each tick, the torque they would have put, for one candidate
 * parameter set.  The same C as the virtual devices' wearer, so a fit is of
 * the model that generates simulated sessions, not of a restatement of it.
 *
 * Parameters come as one flat array (the layout of WR_* below, mirrored in
 * sessions/identification/wearer_fit.py) so that the caller needs no copy of
 * FwWearerParameters' memory layout. */
#include <stdlib.h>
#include <string.h>

#include "../firmware/wearer.h"

/* per-joint blocks, each n_joints long, in this order */
enum { WR_KP, WR_KD, WR_KI, WR_CAP_POS, WR_CAP_NEG, WR_STIFFNESS, WR_NEUTRAL, WR_DAMPING,
       WR_STRETCH_SIGN, WR_CATCH, WR_THRESHOLD, WR_REFLEX_GAIN, WR_PER_JOINT };
/* then these scalars */
enum { WR_DELAY_S, WR_REFLEX_DELAY_S, WR_INTRINSIC, WR_FATIGUE, WR_VMAX, WR_HILL, WR_DT,
       WR_SCALARS };

int wearer_replay_layout(int *per_joint, int *scalars) {
    *per_joint = WR_PER_JOINT;
    *scalars = WR_SCALARS;
    return FW_MAX_JOINTS;
}

/* Rows are ticks, `n` joints a row.  `relaxed[t]`: the wearer was told to
 * relax at tick t; `repetitions[t]`: repetitions done (their fatigue).
 * Returns NULL, or what is wrong with the parameters. */
const char *wearer_replay(const double *flat, int n, long ticks, const double *angle,
                          const double *velocity, const double *target,
                          const double *target_velocity, const double *static_torque,
                          const double *push, const double *repetitions, const int *relaxed,
                          double *out) {
    if (n < 1 || n > FW_MAX_JOINTS) return "wearer replay: 1 to 3 joints";
    FwWearerParameters p;
    memset(&p, 0, sizeof p);
    const double *s = flat + WR_PER_JOINT * n;
    double dt = s[WR_DT];
    for (int j = 0; j < n; j++) {
        p.kp[j] = flat[WR_KP * n + j];
        p.kd[j] = flat[WR_KD * n + j];
        p.ki[j] = flat[WR_KI * n + j];
        p.capacity_positive[j] = flat[WR_CAP_POS * n + j];
        p.capacity_negative[j] = flat[WR_CAP_NEG * n + j];
        p.passive_stiffness[j] = flat[WR_STIFFNESS * n + j];
        p.passive_neutral[j] = flat[WR_NEUTRAL * n + j];
        p.passive_damping[j] = flat[WR_DAMPING * n + j];
        p.stretch_sign[j] = flat[WR_STRETCH_SIGN * n + j];
        p.reflex_catch_angle[j] = flat[WR_CATCH * n + j];
        p.reflex_threshold_velocity[j] = flat[WR_THRESHOLD * n + j];
        p.reflex_gain[j] = flat[WR_REFLEX_GAIN * n + j];
        /* no end-range rise: ordinary sessions stay inside the passive range */
        p.end_range_low[j] = -1e3;
        p.end_range_high[j] = 1e3;
    }
    p.end_range_width = 1.0;
    p.delay_ticks = (int)(s[WR_DELAY_S] / dt + 0.5);
    p.reflex_delay_ticks = (int)(s[WR_REFLEX_DELAY_S] / dt + 0.5);
    p.intrinsic_share = s[WR_INTRINSIC];
    p.fatigue_per_repetition = s[WR_FATIGUE];
    p.max_shortening_velocity = s[WR_VMAX];
    p.hill_curvature = s[WR_HILL];
    p.noise_torque = 0.0; /* the mean torque: the motor noise is the fit's residual */
    p.noise_time_constant = 1.0;
    p.dt = dt;
    FwWearer *w = malloc(sizeof *w); /* large (its delay ring) for the stack */
    if (!w) return "wearer replay: out of memory";
    const char *problem = fw_wearer_init(w, n, &p, 0);
    for (long t = 0; !problem && t < ticks; t++) {
        long at = t * n;
        w->repetitions_done = repetitions[t];
        fw_wearer_relax(w, relaxed[t]);
        fw_wearer_torque(w, angle + at, velocity + at, target + at, target_velocity + at,
                         static_torque + at, push + at, out + at);
    }
    free(w);
    return problem;
}
