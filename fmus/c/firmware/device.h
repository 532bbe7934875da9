/* A device's firmware: one call of fw_begin_tick / fw_end_tick per control
 * period, fixed-size state, no allocation, double precision.
 *
 * Per tick:  measured state → supervisor checks → controller (or hold, brakes
 * on) → command caps → [the simulated wearer's torque] → actuators …
 * plant moves one period … → measured state → one sample.
 *
 * Commands from the session arrive as levels and counters in FwCommands
 * (a counter that changed means "this command again"), read at the top of
 * every tick, so a command takes effect at the first tick after it arrived
 * and an emergency stop within one control period.  Setpoints come at the
 * protocol's rate (~100 Hz) as angle and velocity, stamped with the
 * sample they are valid for (docs/device-protocol.md §5.1); between them the
 * firmware extrapolates linearly from that stamp, not from when the setpoint
 * arrived (a late server's setpoint would set the reference back by its
 * lateness), and takes the acceleration feedforward from the change of
 * velocity over the stamps' interval.
 *
 * The device-specific part (the controller, its hold, its gravity model) is
 * the FwController interface at the end, implemented once per device
 * (elbow.c, …). */
#ifndef FW_DEVICE_H
#define FW_DEVICE_H

#include "supervisor.h"
#include "wearer.h"
/* the device's controller, chosen at build time: its FwControllerParameters/State */
#if defined(FW_DEVICE_ELBOW)
#include "elbow.h"
#elif defined(FW_DEVICE_KNEE_ANKLE)
#include "knee_ankle.h"
#elif defined(FW_DEVICE_SIT_TO_STAND)
#include "sit_to_stand.h"
#else
#error "define the device: FW_DEVICE_ELBOW, FW_DEVICE_KNEE_ANKLE or FW_DEVICE_SIT_TO_STAND"
#endif

#define FW_BATCH 10       /* control ticks per state batch */
#define FW_UNSTAMPED (-1.0) /* FwCommands.setpoint_stamp of a setpoint without one */
#define FW_MAX_SENSORS 8
#define FW_MAX_EVENTS 16  /* per batch; more are counted, not kept */
/* one sample in the layout of the protocol's state batch (docs/device-protocol.md
 * §4.2), every field as a double: seq, t, safety, run_state, then per joint
 * angle, velocity, setpoint, device torque, human torque, motor command, then
 * the sensors */
#define FW_SAMPLE_MAX (4 + 6 * FW_MAX_JOINTS + FW_MAX_SENSORS)

typedef enum { FW_IDLE = 0, FW_RUNNING = 1, FW_PAUSED = 2, FW_STOPPED = 3 } FwRunState;
typedef enum { FW_ASSIST = 0, FW_POSITION = 1, FW_TORQUE = 2 } FwMode;

typedef struct {
    double setpoint[FW_MAX_JOINTS], setpoint_velocity[FW_MAX_JOINTS];
    double setpoint_count;
    /* the seq of the first sample the setpoint is valid for (its setpoint field
     * shows the angle itself), an integer; FW_UNSTAMPED: from the tick it arrives */
    double setpoint_stamp;
    double mode, load_torque[FW_MAX_JOINTS];
    double assist_gain[FW_MAX_JOINTS];
    double range_low[FW_MAX_JOINTS], range_high[FW_MAX_JOINTS], range_count;
    double run_command, run_count;   /* requested FwRunState */
    double estop;                     /* 1: e-stop pressed (latches) */
    double clear_count;               /* clear the e-stop and faults (when estop is 0) */
    double heard_count;               /* any word from the session (watchdog) */
    /* the simulated wearer's instructions (a real device has no such input) */
    double cue_active, cue_target[FW_MAX_JOINTS], cue_velocity[FW_MAX_JOINTS];
    double cue_push[FW_MAX_JOINTS], repetitions_done;
} FwCommands;

typedef struct {
    double angle[FW_MAX_JOINTS];         /* rad */
    double velocity[FW_MAX_JOINTS];      /* rad/s */
    double device_torque[FW_MAX_JOINTS]; /* N·m at the joint */
    double sensors[FW_MAX_SENSORS];
} FwMeasured;

typedef struct {
    double command[FW_MAX_JOINTS];       /* motor command, the device's unit */
    double human_torque[FW_MAX_JOINTS];  /* N·m, from the simulated wearer */
    double brake;                        /* 0 released … 1 full */
} FwActuation;

/* What the controller is asked for at one tick. */
typedef struct {
    FwMode mode;
    const double *target, *target_velocity, *target_acceleration; /* rad, rad/s, rad/s² */
    const double *assist_gain, *load_torque;
    double (*range)[2];
    double dt;
    double ahead; /* s since the sample the setpoint is valid for (its extrapolation) */
} FwControlInput;

typedef struct {
    int n_joints, n_sensors;
    double dt;
    FwControllerParameters controller;
    FwControllerState state;
    FwSupervisor sup;
    FwWearer wearer;
    int has_wearer;
    unsigned long long tick;             /* ticks completed */
    FwRunState run_state;
    FwMode mode;
    double assist_gain[FW_MAX_JOINTS], load_torque[FW_MAX_JOINTS];
    double target[FW_MAX_JOINTS], target_velocity[FW_MAX_JOINTS];
    double target_acceleration[FW_MAX_JOINTS];
    unsigned long long setpoint_seq;     /* the sample seq whose setpoint is `target` */
    int holding_angle_valid;
    double hold_angle[FW_MAX_JOINTS];
    double seen[5];                      /* counters of FwCommands last acted on */
    double torque_capacity[FW_MAX_JOINTS]; /* N·m, the most each joint's actuators deliver */
    FwMeasured measured;                 /* at the end of the last tick */
    /* this tick, for its sample */
    double setpoint[FW_MAX_JOINTS];
    FwActuation act;
    /* the batch being filled */
    int n_samples;
    double samples[FW_BATCH][FW_SAMPLE_MAX];
    int n_events, events_lost;
    double events[FW_MAX_EVENTS][4];     /* tick, code, joint, value */
} FwDevice;

/* Returns NULL or what is wrong.  mechanical/cap/speed_cap per joint. */
const char *fw_device_init(FwDevice *d, int n_joints, int n_sensors, double dt,
                           const FwControllerParameters *controller, const double mechanical[][2],
                           const double cap[], const double speed_cap[], double margin,
                           double watchdog, const FwWearerParameters *wearer,
                           unsigned long long seed);
/* Start a new batch (clears the samples and events of the last one). */
void fw_begin_batch(FwDevice *d);
/* The first half of a tick: commands, checks, control; fills d->act. */
void fw_begin_tick(FwDevice *d, const FwCommands *c, const FwMeasured *m);
/* The second half: the measured state after the plant moved; one sample. */
void fw_end_tick(FwDevice *d, const FwMeasured *m);
int fw_sample_width(const FwDevice *d);

/* Why the firmware refuses a motion request: a latched safe stop forbids motion; no
 * joint is asked to move faster than its speed cap (that would latch a safe stop) or to
 * bear more torque than its actuators deliver.  A refused setpoint, mode or load is not
 * applied; a host reads the status first to tell its sender why. */
typedef enum {
    FW_REQUEST_OK = 0,
    FW_REQUEST_FAULT = 1,      /* a safe stop is latched: clear it first */
    FW_REQUEST_TOO_FAST = 2,   /* a velocity beyond the joint's speed cap */
    FW_REQUEST_TOO_STRONG = 3, /* a torque beyond the joint's torque capacity */
    /* a setpoint's stamp (docs/device-protocol.md §5.1): */
    FW_REQUEST_STAMP_AHEAD = 4,  /* for a sample after the next one: not ours to guess */
    FW_REQUEST_STAMP_STALE = 5,  /* older than the watchdog time: the session is not live */
    FW_REQUEST_STAMP_BEHIND = 6  /* before the reference in force's: out of order */
} FwRequest;
/* velocity (rad/s) or torque (N·m) per joint may be NULL; *joint gets the joint at fault
 * (-1 for the whole device or none). */
FwRequest fw_motion_request(const FwDevice *d, const double velocity[], const double torque[],
                            int *joint);
/* A setpoint's request: its velocities (fw_motion_request), then its stamp (FW_UNSTAMPED
 * or the seq of the first sample it is valid for). */
FwRequest fw_setpoint_request(const FwDevice *d, const double velocity[], double stamp,
                              int *joint);

/* ---- implemented once per device (elbow.c, knee_ankle.c, sit_to_stand.c) ---- */
/* Motor commands for this tick. */
void fw_control(const FwControllerParameters *p, FwControllerState *s, const FwMeasured *m,
                const FwControlInput *c, double command[]);
/* Hold the joints at hold_angle (the brakes are on as well). */
void fw_hold(const FwControllerParameters *p, FwControllerState *s, const FwMeasured *m,
             const double hold_angle[], double dt, double command[]);
/* Joint torques that hold the posture still against gravity (N·m): what the
 * wearer's internal model expects. */
void fw_static_torque(const FwControllerParameters *p, const double angle[], double out[]);
/* Clear integrators and filters for a new run. */
void fw_controller_reset(FwControllerState *s);

#endif
