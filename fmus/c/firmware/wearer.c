#include "wearer.h"

#include <math.h>
#include <string.h>

const char *fw_wearer_init(FwWearer *w, int n, const FwWearerParameters *p,
                           unsigned long long seed) {
    if (n < 1 || n > FW_MAX_JOINTS) return "wearer: 1 to 3 joints";
    if (p->delay_ticks < 0 || p->delay_ticks > FW_MAX_DELAY_TICKS)
        return "wearer: the reaction delay must be 0 to 1000 control periods";
    if (!(p->noise_time_constant > 0) || !(p->dt > 0))
        return "wearer: noise time constant and control period must be positive";
    if (p->reflex_delay_ticks < 0 || p->reflex_delay_ticks > FW_MAX_DELAY_TICKS)
        return "wearer: the reflex delay must be 0 to 1000 control periods";
    if (!(p->end_range_width > 0)) return "wearer: the end-range width must be positive";
    if (!(p->max_shortening_velocity >= 0) || !(p->hill_curvature > 0))
        return "wearer: v_max must be >= 0 and Hill's curvature positive";
    for (int j = 0; j < n; j++) {
        if (p->stretch_sign[j] != 0.0 && p->stretch_sign[j] != 1.0 && p->stretch_sign[j] != -1.0)
            return "wearer: the stretch sign must be -1, 0 or 1";
        if (!(p->end_range_low[j] < p->end_range_high[j]))
            return "wearer: the passive range's low end must be below its high end";
    }
    memset(w, 0, sizeof *w);
    w->p = *p;
    w->n = n;
    w->decay = exp(-p->dt / p->noise_time_constant);
    w->kick = p->noise_torque * sqrt(1.0 - w->decay * w->decay);
    fw_rng_seed(&w->rng, seed);
    return NULL;
}

double fw_wearer_fatigue(const FwWearer *w) {
    double left = 1.0 - w->p.fatigue_per_repetition * w->repetitions_done;
    return left > 0.0 ? left : 0.0;
}

void fw_wearer_relax(FwWearer *w, int relaxed) {
    if (relaxed && !w->relaxed)
        for (int j = 0; j < w->n; j++) w->integral[j] = 0.0;
    w->relaxed = relaxed;
}

void fw_wearer_maximal(FwWearer *w, int maximal) { w->maximal = maximal; }

/* Share of the maximal torque left at `speed` (rad/s) in the torque's own
 * direction: Hill's hyperbola while shortening, all of it while lengthening
 * or without a v_max. */
static double force_velocity(const FwWearerParameters *p, double speed) {
    double vmax = p->max_shortening_velocity;
    if (!(vmax > 0) || speed <= 0) return 1.0;
    if (speed >= vmax) return 0.0;
    return (1.0 - speed / vmax) / (1.0 + speed / (p->hill_curvature * vmax));
}

/* e^x, its argument capped: far past a stop the tissue's torque stays finite */
static double rise(double x) { return exp(x < 30.0 ? x : 30.0); }

/* Tissue and reflex torque of joint j (N·m): `angle`, `velocity` now, the
 * reflex on `sensed` (angle, velocity one reflex delay ago). */
static double involuntary(const FwWearerParameters *p, int j, double angle, double velocity,
                          const double *sensed) {
    double w = p->end_range_width;
    double tau = -p->passive_stiffness[j] * (angle - p->passive_neutral[j]) -
                 p->passive_damping[j] * velocity -
                 p->end_range_torque[j] * (rise((angle - p->end_range_high[j]) / w) -
                                           rise((p->end_range_low[j] - angle) / w));
    double sign = p->stretch_sign[j];
    double stretch_speed = sign * sensed[1];
    if (sign != 0.0 && stretch_speed > p->reflex_threshold_velocity[j] &&
        sign * (sensed[0] - p->reflex_catch_angle[j]) >= 0.0)
        tau -= sign * p->reflex_gain[j] * (stretch_speed - p->reflex_threshold_velocity[j]);
    return tau;
}

void fw_wearer_torque(FwWearer *w, const double angle[], const double velocity[],
                      const double target[], const double target_velocity[],
                      const double static_torque[], const double push[], double out[]) {
    const FwWearerParameters *p = &w->p;
    /* the ring holds the longer of the two delays */
    int len = (p->delay_ticks > p->reflex_delay_ticks ? p->delay_ticks : p->reflex_delay_ticks) + 1;
    if (!w->filled) { /* before the first delay has passed, the past is now */
        for (int k = 0; k < len; k++)
            for (int j = 0; j < w->n; j++) {
                w->ring[k][j][0] = angle[j];
                w->ring[k][j][1] = velocity[j];
                w->ring[k][j][2] = static_torque[j];
            }
        w->filled = 1;
    }
    for (int j = 0; j < w->n; j++) {
        w->ring[w->pos][j][0] = angle[j];
        w->ring[w->pos][j][1] = velocity[j];
        w->ring[w->pos][j][2] = static_torque[j];
    }
    w->pos = (w->pos + 1) % len;
    double fatigue = fw_wearer_fatigue(w);
    double now = p->intrinsic_share, late = 1.0 - p->intrinsic_share;
    int seen_at = ((w->pos - 1 - p->delay_ticks) % len + len) % len;
    int reflex_at = ((w->pos - 1 - p->reflex_delay_ticks) % len + len) % len;
    for (int j = 0; j < w->n; j++) {
        const double *seen = w->ring[seen_at][j];
        w->noise[j] = w->decay * w->noise[j] + w->kick * fw_rng_normal(&w->rng);
        double passive = involuntary(p, j, angle[j], velocity[j], w->ring[reflex_at][j]);
        if (w->relaxed) {
            out[j] = passive + w->noise[j];
            continue;
        }
        double error = target[j] - seen[0];
        double raw = seen[2] + now * p->kp[j] * (target[j] - angle[j]) +
                     now * p->kd[j] * (target_velocity[j] - velocity[j]) +
                     late * p->kp[j] * error + late * p->kd[j] * (target_velocity[j] - seen[1]) +
                     p->ki[j] * w->integral[j];
        if (w->maximal) {
            /* from what they do to follow (holding their limb's weight, say) to their
             * maximum in the asked direction: at a share of ±1 all of it */
            double share = push[j] > 1.0 ? 1.0 : (push[j] < -1.0 ? -1.0 : push[j]);
            double maximum = share > 0 ? p->capacity_positive[j] : -p->capacity_negative[j];
            raw = (1.0 - fabs(share)) * raw + fabs(share) * maximum;
        } else {
            raw += push[j];
        }
        double high = p->capacity_positive[j] * fatigue * force_velocity(p, velocity[j]);
        double low = -p->capacity_negative[j] * fatigue * force_velocity(p, -velocity[j]);
        double saturated = raw < low ? low : (raw > high ? high : raw);
        if (saturated == raw || (error > 0) != (raw > 0)) w->integral[j] += error * p->dt;
        out[j] = saturated + passive + w->noise[j];
    }
}
