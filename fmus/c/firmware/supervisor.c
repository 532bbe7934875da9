#include "supervisor.h"

#include <math.h>

void fw_supervisor_init(FwSupervisor *s, int n, const double mechanical[][2],
                        const double cap[], const double speed_cap[], double margin,
                        double watchdog) {
    s->n = n;
    for (int j = 0; j < n; j++) {
        s->mechanical[j][0] = s->rom[j][0] = mechanical[j][0];
        s->mechanical[j][1] = s->rom[j][1] = mechanical[j][1];
        s->cap[j] = cap[j];
        s->speed_cap[j] = speed_cap[j];
    }
    s->margin = margin;
    s->watchdog = watchdog;
    s->silent_for = 0.0;
    s->flags = 0;
    s->estop = 0;
    s->fault = FW_EVENT_NONE;
    s->fault_joint = -1;
    s->fault_value = 0.0;
}

int fw_range_request(const FwSupervisor *s, int j, double low, double high, double out[2]) {
    out[0] = s->rom[j][0];
    out[1] = s->rom[j][1];
    if (!(isfinite(low) && isfinite(high)) || low >= high) return -1;
    double lo = low > s->mechanical[j][0] ? low : s->mechanical[j][0];
    double hi = high < s->mechanical[j][1] ? high : s->mechanical[j][1];
    if (lo >= hi) return -1;
    out[0] = lo;
    out[1] = hi;
    return (lo != low || hi != high) ? 1 : 0;
}

int fw_set_range(FwSupervisor *s, int j, double low, double high) {
    double r[2];
    int status = fw_range_request(s, j, low, high, r);
    s->rom[j][0] = r[0];
    s->rom[j][1] = r[1];
    return status;
}

int fw_holding(const FwSupervisor *s) {
    return s->estop || s->fault != FW_EVENT_NONE || (s->flags & FW_WATCHDOG);
}

void fw_heard_from_session(FwSupervisor *s) { s->silent_for = 0.0; }

unsigned fw_clamp_setpoint(FwSupervisor *s, double x[]) {
    unsigned mask = 0;
    for (int j = 0; j < s->n; j++) {
        if (x[j] < s->rom[j][0]) {
            x[j] = s->rom[j][0];
            mask |= 1u << j;
        } else if (x[j] > s->rom[j][1]) {
            x[j] = s->rom[j][1];
            mask |= 1u << j;
        }
    }
    if (mask) s->flags |= FW_ROM_LIMIT;
    return mask;
}

void fw_cap_command(FwSupervisor *s, double command[]) {
    for (int j = 0; j < s->n; j++) {
        double cap = s->cap[j];
        if (command[j] > cap || command[j] < -cap) {
            command[j] = command[j] > cap ? cap : -cap;
            s->flags |= FW_TORQUE_CAP;
        }
    }
}

static int latch(FwSupervisor *s, FwEventCode code, int joint, double value, FwEvent *e) {
    if (s->fault != FW_EVENT_NONE) return 0;
    s->fault = code;
    s->fault_joint = joint;
    s->fault_value = value;
    s->flags |= FW_FAULT;
    e->code = code;
    e->joint = joint;
    e->value = value;
    return 1;
}

int fw_check(FwSupervisor *s, const double angle[], const double velocity[], double dt,
             FwEvent events[]) {
    int n_events = 0;
    s->flags &= FW_LATCHED;
    s->silent_for += dt;
    int watchdog = s->silent_for > s->watchdog;
    int finite = 1;
    for (int j = 0; j < s->n; j++) finite = finite && isfinite(angle[j]) && isfinite(velocity[j]);
    if (!finite) {
        s->flags |= FW_SENSOR_FAULT;
        return latch(s, FW_EVENT_SENSOR_FAULT, -1, 0.0, &events[0]);
    }
    if (watchdog && !(s->flags & FW_WATCHDOG)) {
        s->flags |= FW_WATCHDOG;
        events[n_events++] = (FwEvent){FW_EVENT_WATCHDOG, -1, s->watchdog};
    } else if (!watchdog && (s->flags & FW_WATCHDOG)) {
        s->flags &= ~(unsigned)FW_WATCHDOG;
        events[n_events++] = (FwEvent){FW_EVENT_WATCHDOG_CLEARED, -1, 0.0};
    }
    for (int j = 0; j < s->n && s->fault == FW_EVENT_NONE; j++) {
        if (angle[j] < s->rom[j][0] - s->margin || angle[j] > s->rom[j][1] + s->margin)
            n_events += latch(s, FW_EVENT_OUT_OF_RANGE, j, angle[j], &events[n_events]);
    }
    for (int j = 0; j < s->n && s->fault == FW_EVENT_NONE; j++) {
        if (fabs(velocity[j]) > s->speed_cap[j]) {
            s->flags |= FW_OVER_VELOCITY;
            n_events += latch(s, FW_EVENT_OVER_VELOCITY, j, fabs(velocity[j]),
                              &events[n_events]);
        }
    }
    return n_events;
}

int fw_emergency_stop(FwSupervisor *s) {
    if (s->estop) return 0;
    s->estop = 1;
    s->flags |= FW_ESTOP;
    return 1;
}

int fw_clear(FwSupervisor *s) {
    if (!s->estop && s->fault == FW_EVENT_NONE) return 0;
    s->estop = 0;
    s->fault = FW_EVENT_NONE;
    s->fault_joint = -1;
    s->fault_value = 0.0;
    s->flags &= ~(unsigned)(FW_ESTOP | FW_FAULT | FW_OVER_VELOCITY | FW_SENSOR_FAULT);
    return 1;
}
