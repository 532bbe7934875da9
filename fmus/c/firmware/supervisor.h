/* The safety supervisor, as a device's firmware runs it every control tick.
 * It mirrors the rules of docs/device-protocol.md §4.3 and of
 * sessions/safety.py's documentation:
 * - the therapist's range of motion is clamped into the mechanical range,
 *   and every setpoint into the therapist's range (ROM_LIMIT);
 * - a measured angle beyond the range by more than `margin` latches a safe
 *   stop (FAULT), so does a joint faster than its speed cap (OVER_VELOCITY)
 *   or a measurement that is not a finite number (SENSOR_FAULT);
 * - every motor command is capped (TORQUE_CAP);
 * - an emergency stop latches (ESTOP) until it is cleared;
 * - no word from the session for `watchdog` seconds holds the joints
 *   (WATCHDOG) until the session is heard again.
 * Holding means the brakes are on and the controller holds the angle where
 * the hold began.  Fixed-size state, no allocation. */
#ifndef FW_SUPERVISOR_H
#define FW_SUPERVISOR_H

#define FW_MAX_JOINTS 3

enum {
    FW_ESTOP = 1u << 0,
    FW_ROM_LIMIT = 1u << 1,
    FW_TORQUE_CAP = 1u << 2,
    FW_WATCHDOG = 1u << 3,
    FW_FAULT = 1u << 4,
    FW_SENSOR_FAULT = 1u << 5,
    FW_OVER_VELOCITY = 1u << 6,
};
#define FW_LATCHED (FW_ESTOP | FW_FAULT | FW_WATCHDOG)

/* What happened at a tick, for the device's event log. */
typedef enum {
    FW_EVENT_NONE = 0,
    FW_EVENT_WATCHDOG = 1,          /* hold: the session went silent */
    FW_EVENT_WATCHDOG_CLEARED = 2,  /* the session is back */
    FW_EVENT_OUT_OF_RANGE = 3,      /* safe stop: joint beyond range + margin */
    FW_EVENT_OVER_VELOCITY = 4,     /* safe stop: joint faster than its cap */
    FW_EVENT_SENSOR_FAULT = 5,      /* safe stop: a measurement is not finite */
} FwEventCode;

typedef struct {
    int n;                          /* joints */
    double mechanical[FW_MAX_JOINTS][2];
    double rom[FW_MAX_JOINTS][2];   /* the therapist's range in force, rad */
    double cap[FW_MAX_JOINTS];      /* motor command cap, in the command's unit */
    double speed_cap[FW_MAX_JOINTS];/* rad/s */
    double margin;                  /* rad past the range before a safe stop */
    double watchdog;                /* s of silence before holding */
    double silent_for;              /* s since the session was last heard */
    unsigned flags;
    int estop;
    FwEventCode fault;              /* the latched safe stop's cause, NONE if none */
    int fault_joint;
    double fault_value;             /* the angle (rad) or speed (rad/s) that broke the rule */
} FwSupervisor;

typedef struct {
    FwEventCode code;
    int joint;     /* -1 for the whole device */
    double value;  /* angle rad, speed rad/s, or 0 */
} FwEvent;

void fw_supervisor_init(FwSupervisor *s, int n, const double mechanical[][2],
                        const double cap[], const double speed_cap[], double margin,
                        double watchdog);
/* The range a request [low, high] for joint j would give: 1 if it was clamped
 * into the mechanical range, 0 if taken as asked, -1 if refused (not finite,
 * low >= high, or nothing of it inside the mechanical range). */
int fw_range_request(const FwSupervisor *s, int j, double low, double high, double out[2]);
int fw_set_range(FwSupervisor *s, int j, double low, double high);
int fw_holding(const FwSupervisor *s);
void fw_heard_from_session(FwSupervisor *s);
/* Clamp x[j] into the range; returns a bit mask of the joints clamped. */
unsigned fw_clamp_setpoint(FwSupervisor *s, double x[]);
void fw_cap_command(FwSupervisor *s, double command[]);
/* Inspect the measured state at the start of a tick; writes at most
 * FW_MAX_JOINTS + 1 events and returns how many. */
int fw_check(FwSupervisor *s, const double angle[], const double velocity[], double dt,
             FwEvent events[]);
/* Returns 1 if it latched now (0 if already latched). */
int fw_emergency_stop(FwSupervisor *s);
/* Clears the e-stop and any latched fault; returns 1 if anything was cleared. */
int fw_clear(FwSupervisor *s);

#endif
