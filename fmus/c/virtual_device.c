/* The virtual-device half of the FMI glue: one device's plant (model.c),
 * its firmware (firmware/) and the simulated wearer in one co-simulation
 * FMU, the way virtual ECUs are shipped.  One fmi3DoStep advances one batch
 * of FW_BATCH control ticks (or fewer); the protocol's commands are inputs
 * (levels, and counters that say "this command again"), the batch's samples
 * are the array output `samples`, in the layout of the protocol's state
 * batch.  The plant-specific binding (its sensors and actuators) is the
 * device's device_io.c. */
#include <math.h>
#include <string.h>

#include "fmi_glue.h"

/* Provided by the device's device_io.c. */
int device_joints(void);
int device_sensors(void);
const char *device_configure(ModelData *m, FwControllerParameters *p, double mechanical[][2],
                             double cap[]);
void device_capacity(const ModelData *m, double capacity[]);
void device_sense(ModelData *m, FwMeasured *out);
void device_actuate(ModelData *m, const FwActuation *a);
void device_report(ModelData *m); /* the controller's own outputs, if it has any */

static unsigned long ticks_internal(const ModelData *m) {
    double ratio = V(control_period) / INTERNAL_STEP(m);
    unsigned long n = (unsigned long)(ratio + 0.5);
    return n ? n : 1;
}

const char *device_initialize(ModelData *m) {
    int n = device_joints();
    FwControllerParameters controller;
    double mechanical[FW_MAX_JOINTS][2], cap[FW_MAX_JOINTS];
    const char *problem = device_configure(m, &controller, mechanical, cap);
    if (problem) return problem;
    double dt = V(control_period);
    double delay = V(wearer_reaction_delay) / dt;
    FwWearerParameters wearer = {
        .intrinsic_share = V(wearer_intrinsic_share),
        .fatigue_per_repetition = V(wearer_fatigue_per_repetition),
        .noise_torque = V(wearer_noise_torque),
        .noise_time_constant = V(wearer_noise_time_constant),
        .delay_ticks = (int)(delay + 0.5),
        .dt = dt,
        .end_range_width = V(wearer_end_range_width),
        .max_shortening_velocity = V(wearer_max_shortening_velocity),
        .hill_curvature = V(wearer_hill_curvature),
        .reflex_delay_ticks = (int)(V(wearer_reflex_delay) / dt + 0.5),
    };
    for (int j = 0; j < n; j++) {
        wearer.kp[j] = A(wearer_kp)[j];
        wearer.kd[j] = A(wearer_kd)[j];
        wearer.ki[j] = A(wearer_ki)[j];
        wearer.capacity_positive[j] = A(wearer_capacity_positive)[j];
        wearer.capacity_negative[j] = A(wearer_capacity_negative)[j];
        wearer.passive_stiffness[j] = A(wearer_passive_stiffness)[j];
        wearer.passive_neutral[j] = A(wearer_passive_neutral)[j];
        wearer.passive_damping[j] = A(wearer_passive_damping)[j];
        wearer.end_range_low[j] = A(wearer_end_range_low)[j];
        wearer.end_range_high[j] = A(wearer_end_range_high)[j];
        wearer.end_range_torque[j] = A(wearer_end_range_torque)[j];
        wearer.stretch_sign[j] = A(wearer_stretch_sign)[j];
        wearer.reflex_catch_angle[j] = A(wearer_reflex_catch_angle)[j];
        wearer.reflex_threshold_velocity[j] = A(wearer_reflex_threshold_velocity)[j];
        wearer.reflex_gain[j] = A(wearer_reflex_gain)[j];
    }
    problem = fw_device_init(&m->fw, n, device_sensors(), dt, &controller,
                             (const double(*)[2])mechanical, cap, A(speed_cap),
                             V(safety_margin), V(watchdog_timeout), &wearer,
                             (unsigned long long)V(wearer_seed));
    if (problem) return problem;
    for (int j = 0; j < n; j++) {
        A(mechanical_range)[2 * j] = mechanical[j][0];
        A(mechanical_range)[2 * j + 1] = mechanical[j][1];
        A(command_cap)[j] = cap[j];
    }
    device_capacity(m, A(torque_capacity));
    memcpy(m->fw.torque_capacity, A(torque_capacity), (size_t)n * sizeof(double));
    device_sense(m, &m->fw.measured);
    /* the reference starts where the joints are */
    memcpy(m->fw.target, m->fw.measured.angle, sizeof m->fw.target);
    return NULL;
}

const char *device_begin_step(ModelData *m, double step, unsigned long *ticks,
                              unsigned long *segments, double *h) {
    double dt = V(control_period);
    double periods = step / dt;
    unsigned long k = (unsigned long)(periods + 0.5);
    if (k < 1 || k > FW_BATCH || fabs(periods - (double)k) > 1e-6)
        return "a virtual device steps 1 to 10 whole control periods at a time";
    *ticks = k;
    *segments = ticks_internal(m);
    *h = dt / (double)*segments;
    fw_begin_batch(&m->fw);
    return NULL;
}

static void read_commands(const ModelData *m, int n, FwCommands *c) {
    size_t bytes = (size_t)n * sizeof(double);
    memcpy(c->setpoint, A(setpoint), bytes);
    memcpy(c->setpoint_velocity, A(setpoint_velocity), bytes);
    memcpy(c->load_torque, A(load_torque), bytes);
    memcpy(c->assist_gain, A(assist_gain), bytes);
    memcpy(c->range_low, A(range_low), bytes);
    memcpy(c->range_high, A(range_high), bytes);
    memcpy(c->cue_target, A(cue_target), bytes);
    memcpy(c->cue_velocity, A(cue_velocity), bytes);
    memcpy(c->cue_push, A(cue_push), bytes);
    c->setpoint_count = V(setpoint_count);
    c->setpoint_stamp = V(setpoint_stamp);
    c->mode = V(mode);
    c->range_count = V(range_count);
    c->run_command = V(run_command);
    c->run_count = V(run_count);
    c->estop = V(estop);
    c->clear_count = V(clear_count);
    c->heard_count = V(heard_count);
    c->cue_active = V(cue_active);
    c->repetitions_done = V(repetitions_done);
}

void device_begin_tick(ModelData *m) {
    FwCommands c;
    read_commands(m, m->fw.n_joints, &c);
    fw_begin_tick(&m->fw, &c, &m->fw.measured);
    device_actuate(m, &m->fw.act);
}

void device_end_tick(ModelData *m) {
    device_sense(m, &m->fw.measured);
    fw_end_tick(&m->fw, &m->fw.measured);
}

/* The batch as a session records it (sessions/simulated/virtual.py's
 * telemetry_channels): each sample without its seq, then each joint's effort
 * share |tau_h| / (|tau_h| + |tau_d|), 0 when both are 0 (|tau_h| / inf), NaN
 * with a NaN human torque; so the host reads a batch's rows with one call and
 * no arithmetic. */
static void telemetry_rows(ModelData *m) {
    const FwDevice *d = &m->fw;
    int n = d->n_joints, width = fw_sample_width(d), row = width - 1 + n;
    double *out = A(telemetry);
    for (int i = 0; i < d->n_samples; i++, out += row) {
        const double *s = d->samples[i];
        memcpy(out, s + 1, (size_t)(width - 1) * sizeof(double));
        for (int j = 0; j < n; j++) {
            double human = fabs(s[4 + 6 * j + 4]);
            double total = human + fabs(s[4 + 6 * j + 3]);
            out[width - 1 + j] = human / (total > 0 ? total : INFINITY);
        }
    }
}

/* What the firmware would say of the requests now in the inputs: all that an
 * input changes between steps. */
void device_request_outputs(ModelData *m) {
    const FwDevice *d = &m->fw;
    int joint;
    A(setpoint_request)[0] =
        fw_setpoint_request(d, A(setpoint_velocity), V(setpoint_stamp), &joint);
    A(setpoint_request)[1] = joint;
    A(mode_request)[0] = fw_motion_request(d, NULL, A(load_torque), &joint);
    A(mode_request)[1] = joint;
    A(cue_request)[0] = fw_motion_request(d, A(cue_velocity), NULL, &joint);
    A(cue_request)[1] = joint;
    for (int j = 0; j < d->n_joints; j++) {
        double r[2];
        A(range_request_status)[j] =
            fw_range_request(&d->sup, j, A(range_low)[j], A(range_high)[j], r);
        A(range_requested)[2 * j] = r[0];
        A(range_requested)[2 * j + 1] = r[1];
    }
}

void device_outputs(ModelData *m) {
    const FwDevice *d = &m->fw;
    int n = d->n_joints, width = fw_sample_width(d);
    double *samples = A(samples);
    for (int i = 0; i < d->n_samples; i++)
        memcpy(samples + (size_t)i * width, d->samples[i], (size_t)width * sizeof(double));
    V(sample_count) = d->n_samples;
    telemetry_rows(m);
    memcpy(A(events), d->events, sizeof d->events);
    V(event_count) = d->n_events;
    V(events_lost) = d->events_lost;
    V(holding) = fw_holding(&d->sup);
    V(estop_latched) = d->sup.estop;
    V(fault_code) = d->sup.fault;
    V(fault_joint) = d->sup.fault_joint;
    V(fault_value) = d->sup.fault_value;
    V(ticks) = (double)d->tick;
    for (int j = 0; j < n; j++) {
        A(range_of_motion)[2 * j] = d->sup.rom[j][0];
        A(range_of_motion)[2 * j + 1] = d->sup.rom[j][1];
    }
    device_request_outputs(m);
    device_report(m);
}
