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

void fw_wearer_torque(FwWearer *w, const double angle[], const double velocity[],
                      const double target[], const double target_velocity[],
                      const double static_torque[], const double push[], double out[]) {
    const FwWearerParameters *p = &w->p;
    int len = p->delay_ticks + 1;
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
    for (int j = 0; j < w->n; j++) {
        const double *seen = w->ring[w->pos][j];
        w->noise[j] = w->decay * w->noise[j] + w->kick * fw_rng_normal(&w->rng);
        double error = target[j] - seen[0];
        double raw = seen[2] + now * p->kp[j] * (target[j] - angle[j]) +
                     now * p->kd[j] * (target_velocity[j] - velocity[j]) +
                     late * p->kp[j] * error + late * p->kd[j] * (target_velocity[j] - seen[1]) +
                     p->ki[j] * w->integral[j] + push[j];
        double limit = p->capacity[j] * fatigue;
        double saturated = raw < -limit ? -limit : (raw > limit ? limit : raw);
        if (saturated == raw || (error > 0) != (raw > 0)) w->integral[j] += error * p->dt;
        out[j] = saturated + w->noise[j];
    }
}
