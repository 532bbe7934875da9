#include "device.h"

#include <math.h>
#include <string.h>

enum { SEEN_SETPOINT, SEEN_RANGE, SEEN_RUN, SEEN_CLEAR, SEEN_HEARD };

const char *fw_device_init(FwDevice *d, int n_joints, int n_sensors, double dt,
                           const FwControllerParameters *controller, const double mechanical[][2],
                           const double cap[], const double speed_cap[], double margin,
                           double watchdog, const FwWearerParameters *wearer,
                           unsigned long long seed) {
    if (n_joints < 1 || n_joints > FW_MAX_JOINTS) return "firmware: 1 to 3 joints";
    if (n_sensors < 0 || n_sensors > FW_MAX_SENSORS) return "firmware: at most 8 sensors";
    if (!(dt > 0)) return "firmware: the control period must be positive";
    memset(d, 0, sizeof *d);
    d->n_joints = n_joints;
    d->n_sensors = n_sensors;
    d->dt = dt;
    d->controller = *controller;
    fw_controller_reset(&d->state);
    fw_supervisor_init(&d->sup, n_joints, mechanical, cap, speed_cap, margin, watchdog);
    d->has_wearer = wearer != NULL;
    if (wearer) {
        const char *problem = fw_wearer_init(&d->wearer, n_joints, wearer, seed);
        if (problem) return problem;
    }
    d->run_state = FW_IDLE;
    d->mode = FW_ASSIST;
    d->setpoint_seq = 1; /* the reference at boot (the joints' angles) holds from sample 1 */
    return NULL;
}

int fw_sample_width(const FwDevice *d) { return 4 + 6 * d->n_joints + d->n_sensors; }

FwRequest fw_motion_request(const FwDevice *d, const double velocity[], const double torque[],
                            int *joint) {
    *joint = -1;
    if (d->sup.fault != FW_EVENT_NONE) return FW_REQUEST_FAULT;
    for (int j = 0; j < d->n_joints; j++) {
        *joint = j;
        /* written so that a NaN is refused too */
        if (velocity && !(fabs(velocity[j]) <= d->sup.speed_cap[j])) return FW_REQUEST_TOO_FAST;
        if (torque && !(fabs(torque[j]) <= d->torque_capacity[j])) return FW_REQUEST_TOO_STRONG;
    }
    *joint = -1;
    return FW_REQUEST_OK;
}

FwRequest fw_setpoint_request(const FwDevice *d, const double velocity[], double stamp,
                              int *joint) {
    FwRequest motion = fw_motion_request(d, velocity, NULL, joint);
    if (motion != FW_REQUEST_OK || stamp == FW_UNSTAMPED) return motion;
    double next = (double)(d->tick + 1); /* the seq of the sample this tick makes */
    /* written so that a NaN is refused too */
    if (!(stamp <= next)) return FW_REQUEST_STAMP_AHEAD;
    if ((next - stamp) * d->dt > d->sup.watchdog) return FW_REQUEST_STAMP_STALE;
    if (stamp < (double)d->setpoint_seq) return FW_REQUEST_STAMP_BEHIND;
    return FW_REQUEST_OK;
}

void fw_begin_batch(FwDevice *d) {
    d->n_samples = 0;
    d->n_events = 0;
    d->events_lost = 0;
}

static void log_event(FwDevice *d, const FwEvent *e) {
    if (d->n_events == FW_MAX_EVENTS) {
        d->events_lost++;
        return;
    }
    double *row = d->events[d->n_events++];
    row[0] = (double)d->tick;
    row[1] = (double)e->code;
    row[2] = (double)e->joint;
    row[3] = e->value;
}

static int changed(FwDevice *d, int which, double counter) {
    if (counter == d->seen[which]) return 0;
    d->seen[which] = counter;
    return 1;
}

/* Any command is the session speaking (docs/device-protocol.md §5.3), whether or not
 * its host also counted it as heard: a START after a silence ends the watchdog hold
 * at this tick's check, before the run command is applied, so it is not ignored for
 * the silence it ends. */
static int session_spoke(const FwDevice *d, const FwCommands *c) {
    return c->heard_count != d->seen[SEEN_HEARD] || c->setpoint_count != d->seen[SEEN_SETPOINT] ||
           c->range_count != d->seen[SEEN_RANGE] || c->run_count != d->seen[SEEN_RUN] ||
           c->clear_count != d->seen[SEEN_CLEAR];
}

static void apply_commands(FwDevice *d, const FwCommands *c) {
    int n = d->n_joints;
    if (session_spoke(d, c)) fw_heard_from_session(&d->sup);
    d->seen[SEEN_HEARD] = c->heard_count;
    if (c->estop >= 0.5) fw_emergency_stop(&d->sup);
    if (changed(d, SEEN_CLEAR, c->clear_count) && c->estop < 0.5) fw_clear(&d->sup);
    if (changed(d, SEEN_RANGE, c->range_count))
        for (int j = 0; j < n; j++) fw_set_range(&d->sup, j, c->range_low[j], c->range_high[j]);
    int joint;
    if (fw_motion_request(d, NULL, c->load_torque, &joint) == FW_REQUEST_OK) {
        d->mode = (FwMode)(int)c->mode;
        for (int j = 0; j < n; j++) d->load_torque[j] = c->load_torque[j];
    }
    for (int j = 0; j < n; j++) d->assist_gain[j] = c->assist_gain[j];
    if (changed(d, SEEN_SETPOINT, c->setpoint_count) &&
        fw_setpoint_request(d, c->setpoint_velocity, c->setpoint_stamp, &joint) ==
            FW_REQUEST_OK) {
        /* on time, a stamp is this tick's sample: the same arithmetic as no stamp */
        unsigned long long from = c->setpoint_stamp == FW_UNSTAMPED
                                      ? d->tick + 1
                                      : (unsigned long long)c->setpoint_stamp;
        double elapsed = (double)(from - d->setpoint_seq) * d->dt;
        for (int j = 0; j < n; j++) {
            d->target_acceleration[j] =
                elapsed > 0 ? (c->setpoint_velocity[j] - d->target_velocity[j]) / elapsed : 0.0;
            d->target[j] = c->setpoint[j];
            d->target_velocity[j] = c->setpoint_velocity[j];
        }
        d->setpoint_seq = from;
    }
    if (d->has_wearer) {
        d->wearer.repetitions_done = c->repetitions_done;
        /* 2: relaxed, 3: a maximal effort (fmus/virtual_device.py) */
        fw_wearer_relax(&d->wearer, c->cue_active >= 1.5 && c->cue_active < 2.5);
        fw_wearer_maximal(&d->wearer, c->cue_active >= 2.5);
    }
}

/* After the checks: a START that comes with the session's word ends a watchdog
 * hold first (it is the session speaking), and is refused only for an e-stop or
 * a fault. */
static void apply_run_command(FwDevice *d, const FwCommands *c) {
    if (!changed(d, SEEN_RUN, c->run_count)) return;
    FwRunState wanted = (FwRunState)(int)c->run_command;
    if (wanted != FW_RUNNING) {
        d->run_state = wanted;
    } else if (!fw_holding(&d->sup)) {
        if (d->run_state != FW_RUNNING) fw_controller_reset(&d->state);
        d->run_state = FW_RUNNING;
    }
}

void fw_begin_tick(FwDevice *d, const FwCommands *c, const FwMeasured *m) {
    int n = d->n_joints;
    apply_commands(d, c);
    FwEvent events[FW_MAX_JOINTS + 1];
    int n_events = fw_check(&d->sup, m->angle, m->velocity, d->dt, events);
    for (int i = 0; i < n_events; i++) log_event(d, &events[i]);
    apply_run_command(d, c);

    double cue[FW_MAX_JOINTS], cue_rate[FW_MAX_JOINTS], push[FW_MAX_JOINTS] = {0};
    double *command = d->act.command;
    /* Not running, or stopped for safety: hold the joints with the brakes as
     * well as the controller; the brakes are what stop a moving limb within a
     * fraction of a second, which the actuators cannot. */
    int brake = fw_holding(&d->sup) || d->run_state != FW_RUNNING;
    if (brake) {
        if (!d->holding_angle_valid) {
            memcpy(d->hold_angle, m->angle, sizeof d->hold_angle);
            d->holding_angle_valid = 1;
        }
        memcpy(d->setpoint, d->hold_angle, sizeof d->setpoint);
        fw_hold(&d->controller, &d->state, m, d->hold_angle, d->dt, command);
        /* the wearer is told to stop too, and does so after their reaction delay */
        for (int j = 0; j < n; j++) {
            cue[j] = d->hold_angle[j];
            cue_rate[j] = 0.0;
        }
    } else {
        d->holding_angle_valid = 0;
        double ahead = (double)(d->tick + 1 - d->setpoint_seq) * d->dt;
        double rate[FW_MAX_JOINTS], accel[FW_MAX_JOINTS];
        for (int j = 0; j < n; j++) {
            d->setpoint[j] = d->target[j] + d->target_velocity[j] * ahead;
            rate[j] = d->target_velocity[j];
            accel[j] = d->target_acceleration[j];
        }
        unsigned clamped = fw_clamp_setpoint(&d->sup, d->setpoint);
        for (int j = 0; j < n; j++)
            if (clamped & (1u << j)) rate[j] = accel[j] = 0.0; /* no motion through the limit */
        FwControlInput in = {d->mode, d->setpoint, rate, accel, d->assist_gain, d->load_torque,
                             d->sup.rom, d->dt, ahead};
        fw_control(&d->controller, &d->state, m, &in, command);
        for (int j = 0; j < n; j++) {
            cue[j] = d->setpoint[j];
            cue_rate[j] = rate[j];
        }
        if (c->cue_active >= 0.5) {
            for (int j = 0; j < n; j++) {
                cue[j] = c->cue_target[j];
                cue_rate[j] = c->cue_velocity[j];
                push[j] = c->cue_push[j];
            }
            unsigned cue_clamped = fw_clamp_setpoint(&d->sup, cue);
            for (int j = 0; j < n; j++)
                if (cue_clamped & (1u << j)) cue_rate[j] = 0.0;
        }
    }
    fw_cap_command(&d->sup, command);
    if (d->has_wearer) {
        double static_torque[FW_MAX_JOINTS];
        fw_static_torque(&d->controller, m->angle, static_torque);
        fw_wearer_torque(&d->wearer, m->angle, m->velocity, cue, cue_rate, static_torque, push,
                         d->act.human_torque);
    }
    d->act.brake = brake ? 1.0 : 0.0;
}

void fw_end_tick(FwDevice *d, const FwMeasured *m) {
    d->tick++;
    if (d->n_samples == FW_BATCH) return; /* the host did not collect the batch */
    double *s = d->samples[d->n_samples++];
    s[0] = (double)d->tick;
    s[1] = (double)d->tick * d->dt;
    s[2] = (double)d->sup.flags;
    s[3] = (double)d->run_state;
    double *joint = s + 4;
    for (int j = 0; j < d->n_joints; j++, joint += 6) {
        joint[0] = m->angle[j];
        joint[1] = m->velocity[j];
        joint[2] = d->setpoint[j];
        joint[3] = m->device_torque[j];
        joint[4] = d->act.human_torque[j];
        joint[5] = d->act.command[j];
    }
    for (int i = 0; i < d->n_sensors; i++) joint[i] = m->sensors[i];
}
