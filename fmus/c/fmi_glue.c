/* FMI 3.0 co-simulation glue shared by every exotwin FMU.
 *
 * All variables are Float64 and live in one array indexed by value
 * reference (model_variables.h, generated).  doStep integrates the model's
 * continuous states with an error-controlled Dormand-Prince 5(4) in segments
 * no longer than the `internal_step` parameter, inputs held constant over the
 * communication step (zero-order hold), and calls the model's event handler
 * after every accepted step.  Inputs and parameters are checked on every set: NaN,
 * infinities and values outside the declared [min, max] are refused with
 * fmi3Error and a logged message, never integrated.
 *
 * Every function first checks its instance and the instance's mode against
 * the call table below; an illegal call is refused with fmi3Error and a
 * logged message and changes nothing.  A refused call leaves the instance in
 * its mode (FMI would allow treating it as terminated): a clinician's
 * out-of-range value must not end the session's plant. */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi_glue.h"

/* One bit per mode (FMI 3.0's names in messages), so that a function's
 * allowed modes form a mask.  There is no event, configuration or clock
 * mode: the FMUs declare none. */
typedef enum {
    MODE_INSTANTIATED = 1 << 0,
    MODE_INITIALIZATION = 1 << 1,
    MODE_STEP = 1 << 2,
    MODE_TERMINATED = 1 << 3
} Mode;

#define ANY_MODE (MODE_INSTANTIATED | MODE_INITIALIZATION | MODE_STEP | MODE_TERMINATED)

static const struct {
    Mode mode;
    const char *name;
} MODE_NAMES[] = {
    {MODE_INSTANTIATED, "Instantiated"},
    {MODE_INITIALIZATION, "Initialization Mode"},
    {MODE_STEP, "Step Mode"},
    {MODE_TERMINATED, "Terminated"},
};

typedef enum {
    CALL_SetDebugLogging,
    CALL_EnterInitializationMode,
    CALL_ExitInitializationMode,
    CALL_Terminate,
    CALL_Reset,
    CALL_GetFloat64,
    CALL_SetFloat64,
    CALL_DoStep,
    CALL_GetFMUState,
    CALL_SetFMUState,
    CALL_FreeFMUState,
    CALL_SerializedFMUStateSize,
    CALL_SerializeFMUState,
    CALL_DeserializeFMUState,
    CALL_GetNumberOfContinuousStates,
    CALL_GetContinuousStates,
    CALL_SetContinuousStates,
    N_CALLS
} Call;

/* The FMI 3.0 co-simulation state machine, restricted to our modes.  Which
 * variables a set may change in a mode is decided per variable (settable). */
static const struct {
    const char *name;
    unsigned modes;
} CALLS[N_CALLS] = {
    [CALL_SetDebugLogging] = {"fmi3SetDebugLogging", ANY_MODE},
    [CALL_EnterInitializationMode] = {"fmi3EnterInitializationMode", MODE_INSTANTIATED},
    [CALL_ExitInitializationMode] = {"fmi3ExitInitializationMode", MODE_INITIALIZATION},
    [CALL_Terminate] = {"fmi3Terminate", MODE_STEP},
    [CALL_Reset] = {"fmi3Reset", ANY_MODE},
    [CALL_GetFloat64] = {"fmi3GetFloat64", ANY_MODE},
    [CALL_SetFloat64] = {"fmi3SetFloat64",
                         MODE_INSTANTIATED | MODE_INITIALIZATION | MODE_STEP},
    [CALL_DoStep] = {"fmi3DoStep", MODE_STEP},
    [CALL_GetFMUState] = {"fmi3GetFMUState", ANY_MODE},
    [CALL_SetFMUState] = {"fmi3SetFMUState", ANY_MODE},
    [CALL_FreeFMUState] = {"fmi3FreeFMUState", ANY_MODE},
    [CALL_SerializedFMUStateSize] = {"fmi3SerializedFMUStateSize", ANY_MODE},
    [CALL_SerializeFMUState] = {"fmi3SerializeFMUState", ANY_MODE},
    [CALL_DeserializeFMUState] = {"fmi3DeserializeFMUState", ANY_MODE},
    [CALL_GetNumberOfContinuousStates] = {"exotwinGetNumberOfContinuousStates", ANY_MODE},
    [CALL_GetContinuousStates] = {"exotwinGetContinuousStates", MODE_STEP | MODE_TERMINATED},
    [CALL_SetContinuousStates] = {"exotwinSetContinuousStates", MODE_STEP},
};

typedef struct {
    ModelData data;
    Mode mode;
    char *name;
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log_message;
    int logging_on;
} Instance;

/* What fmi3GetFMUState copies and fmi3SerializeFMUState writes, byte for
 * byte: the tag and size let a restore refuse a foreign or stale blob. */
typedef struct {
    unsigned int magic;
    unsigned int size;
    Mode mode;
    ModelData data;
} Snapshot;

#define SNAPSHOT_MAGIC 0x45584f32u /* "EXO2": the second layout */

static void log_error(Instance *inst, const char *fmt, ...) {
    char buffer[512];
    va_list args;
    va_start(args, fmt);
    vsnprintf(buffer, sizeof buffer, fmt, args);
    va_end(args);
    if (inst && inst->log_message) {
        inst->log_message(inst->environment, fmi3Error, "logStatusError", buffer);
    }
}

/* NULL for a value that is not one of the modes (a corrupt snapshot). */
static const char *mode_name(Mode mode) {
    for (size_t i = 0; i < sizeof MODE_NAMES / sizeof MODE_NAMES[0]; i++) {
        if (MODE_NAMES[i].mode == mode) return MODE_NAMES[i].name;
    }
    return NULL;
}

/* The instance if `call` is allowed in its mode; NULL (logged) otherwise. */
static Instance *enter(fmi3Instance instance, Call call) {
    Instance *inst = instance;
    if (!inst) return NULL; /* nothing to log to */
    if (inst->mode & CALLS[call].modes) return inst;
    char allowed[128] = "";
    for (size_t i = 0; i < sizeof MODE_NAMES / sizeof MODE_NAMES[0]; i++) {
        if (!(CALLS[call].modes & MODE_NAMES[i].mode)) continue;
        if (allowed[0]) strncat(allowed, ", ", sizeof allowed - strlen(allowed) - 1);
        strncat(allowed, MODE_NAMES[i].name, sizeof allowed - strlen(allowed) - 1);
    }
    log_error(inst, "%s refused in state %s (allowed in: %s)", CALLS[call].name,
              mode_name(inst->mode), allowed);
    return NULL;
}

#define ENTER(call)                               \
    Instance *inst = enter(instance, CALL_##call); \
    if (!inst) return fmi3Error

static void reset_to_start_values(Instance *inst) {
    memset(&inst->data, 0, sizeof inst->data);
    for (int i = 0; i < NSLOTS; i++) inst->data.v[i] = START_VALUES[i];
}

/* ---------------------------------------------------------------- life cycle */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)nCategories;
    (void)categories;
    ENTER(SetDebugLogging);
    inst->logging_on = loggingOn;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    Instance tmp = {.environment = instanceEnvironment, .log_message = logMessage};
    if (instantiationToken && strcmp(instantiationToken, INSTANTIATION_TOKEN) != 0) {
        log_error(&tmp, "instantiation token %s does not match %s", instantiationToken,
                  INSTANTIATION_TOKEN);
        return NULL;
    }
    if (eventModeUsed) {
        log_error(&tmp, "%s has no event mode", MODEL_NAME);
        return NULL;
    }
    Instance *inst = calloc(1, sizeof(Instance));
    if (!inst) return NULL;
    *inst = tmp;
    inst->logging_on = loggingOn;
    const char *name = instanceName ? instanceName : MODEL_NAME;
    inst->name = malloc(strlen(name) + 1);
    if (inst->name) strcpy(inst->name, name);
    reset_to_start_values(inst);
    inst->mode = MODE_INSTANTIATED;
    return inst;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName,
                                          fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible;
    (void)loggingOn;
    Instance tmp = {.environment = instanceEnvironment, .log_message = logMessage};
    log_error(&tmp, "%s supports co-simulation only", MODEL_NAME);
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible;
    (void)loggingOn, (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    Instance tmp = {.environment = instanceEnvironment, .log_message = logMessage};
    log_error(&tmp, "%s supports co-simulation only", MODEL_NAME);
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    Instance *inst = instance; /* allowed in every mode; NULL is a no-op */
    if (!inst) return;
    free(inst->name);
    free(inst);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined, (void)tolerance, (void)stopTimeDefined, (void)stopTime;
    ENTER(EnterInitializationMode);
    inst->data.v[AT_time] = startTime;
    inst->mode = MODE_INITIALIZATION;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    ENTER(ExitInitializationMode);
    if (!(INTERNAL_STEP(&inst->data) > 0)) {
        log_error(inst, "internal_step must be positive");
        return fmi3Error;
    }
    const char *problem = model_initialize(&inst->data);
    if (problem) {
        log_error(inst, "%s", problem);
        return fmi3Error;
    }
    model_outputs(&inst->data);
#ifdef VIRTUAL_DEVICE
    problem = device_initialize(&inst->data);
    if (problem) {
        log_error(inst, "%s", problem);
        return fmi3Error;
    }
    device_outputs(&inst->data);
#endif
    inst->mode = MODE_STEP;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    log_error(instance, "%s has no event mode", MODEL_NAME);
    return fmi3Error;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    ENTER(Terminate);
    inst->mode = MODE_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    ENTER(Reset);
    reset_to_start_values(inst);
    inst->mode = MODE_INSTANTIATED;
    return fmi3OK;
}

/* ---------------------------------------------------------------- variables */

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 values[], size_t nValues) {
    ENTER(GetFloat64);
    size_t needed = 0;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= NV) {
            log_error(inst, "getFloat64: unknown value reference %u", vr[i]);
            return fmi3Error;
        }
        needed += (size_t)VARIABLES[vr[i]].size;
    }
    if (needed != nValues) {
        log_error(inst, "getFloat64: the value references have %zu elements but %zu values "
                  "were asked for", needed, nValues);
        return fmi3Error;
    }
    size_t k = 0;
    for (size_t i = 0; i < nvr; i++) {
        const VariableInfo *info = &VARIABLES[vr[i]];
        memcpy(&values[k], &inst->data.v[info->offset], (size_t)info->size * sizeof(double));
        k += (size_t)info->size;
    }
    return fmi3OK;
}

static int settable(const Instance *inst, const VariableInfo *info) {
    switch (info->causality) {
    case CAUSALITY_INPUT: return 1;
    case CAUSALITY_PARAMETER:
        return info->variability == VARIABILITY_TUNABLE ||
               (inst->mode & (MODE_INSTANTIATED | MODE_INITIALIZATION));
    default: return 0;
    }
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    ENTER(SetFloat64);
    /* Check everything first so a refused call changes nothing. */
    size_t k = 0;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= NV) {
            log_error(inst, "setFloat64: unknown value reference %u", vr[i]);
            return fmi3Error;
        }
        const VariableInfo *info = &VARIABLES[vr[i]];
        if (!settable(inst, info)) {
            log_error(inst, "setFloat64: %s cannot be set in %s", info->name,
                      mode_name(inst->mode));
            return fmi3Error;
        }
        if (k + (size_t)info->size > nValues) {
            log_error(inst, "setFloat64: %zu values are too few for the value references",
                      nValues);
            return fmi3Error;
        }
        for (int e = 0; e < info->size; e++, k++) {
            double value = values[k];
            if (!isfinite(value)) {
                log_error(inst, "setFloat64: %s = %g refused (not a finite number)",
                          info->name, value);
                return fmi3Error;
            }
            if (value < info->min || value > info->max) {
                log_error(inst, "setFloat64: %s = %g refused (allowed range [%g, %g])",
                          info->name, value, info->min, info->max);
                return fmi3Error;
            }
        }
    }
    if (k != nValues) {
        log_error(inst, "setFloat64: the value references have %zu elements but %zu values "
                  "were given", k, nValues);
        return fmi3Error;
    }
    k = 0;
    int parameters = 0;
    for (size_t i = 0; i < nvr; i++) {
        const VariableInfo *info = &VARIABLES[vr[i]];
        memcpy(&inst->data.v[info->offset], &values[k], (size_t)info->size * sizeof(double));
        k += (size_t)info->size;
        parameters |= info->causality != CAUSALITY_INPUT;
    }
    if (inst->mode == MODE_STEP) {
#ifdef VIRTUAL_DEVICE
        /* A virtual device's inputs are the session's commands: they reach the plant
         * only through the firmware at the next tick, so between steps they change
         * nothing but the firmware's verdicts on them (set once or twice per batch). */
        if (!parameters) {
            device_request_outputs(&inst->data);
            return fmi3OK;
        }
        model_outputs(&inst->data);
        device_outputs(&inst->data);
#else
        (void)parameters;
        model_outputs(&inst->data);
#endif
    }
    return fmi3OK;
}

/* ---------------------------------------------------------------- stepping */

/* Dormand-Prince 5(4): a fifth-order step with a fourth-order error estimate,
 * so that each step is as long as the dynamics allow.  A smooth stretch takes
 * one step per control period, where classic RK4 needed ten fixed ones to
 * resolve the stiff moments (a brake's or the seat's regularised friction,
 * the SEA spring, a contact); those now get short steps only while they act. */
static const double DP_A[7][6] = {
    {0},
    {1.0 / 5},
    {3.0 / 40, 9.0 / 40},
    {44.0 / 45, -56.0 / 15, 32.0 / 9},
    {19372.0 / 6561, -25360.0 / 2187, 64448.0 / 6561, -212.0 / 729},
    {9017.0 / 3168, -355.0 / 33, 46732.0 / 5247, 49.0 / 176, -5103.0 / 18656},
    {35.0 / 384, 0.0, 500.0 / 1113, 125.0 / 192, -2187.0 / 6784, 11.0 / 84}};
/* fifth-order weights minus the embedded fourth-order ones: the error estimate */
static const double DP_E[7] = {71.0 / 57600, 0.0, -71.0 / 16695, 71.0 / 1920,
                               -17253.0 / 339200, 22.0 / 525, -1.0 / 40};

/* Local error allowed per state, relative to its size plus an absolute floor (the
 * states are rad, rad/s and the SEA sliders' m): well below what a sensor resolves,
 * so that the telemetry is the model's and not the integrator's. */
#define STEP_RELATIVE_TOLERANCE 1e-6
#define STEP_ABSOLUTE_TOLERANCE 1e-6
/* A segment is halved at most this often (1 ms down to 7.8 us); the shortest step
 * is taken whatever its error, so that a step always ends. */
#define STEP_MAX_HALVINGS 7

/* One step of h from m->x, whose derivative is k[0]; the new state in x1, its
 * derivative in k[6]; returns the error estimate over the tolerance (<= 1 fits). */
static double dp_step(ModelData *m, double h, double k[7][NX], double *x1) {
    double tmp[NX];
    for (int s = 1; s < 7; s++) {
        for (int i = 0; i < NX; i++) {
            double acc = 0.0;
            for (int r = 0; r < s; r++) acc += DP_A[s][r] * k[r][i];
            tmp[i] = m->x[i] + h * acc;
        }
        model_derivatives(m, tmp, k[s]);
    }
    /* the last stage is evaluated at the fifth-order solution itself (FSAL) */
    memcpy(x1, tmp, sizeof tmp);
    double worst = 0.0;
    for (int i = 0; i < NX; i++) {
        double e = 0.0;
        for (int s = 0; s < 7; s++) e += DP_E[s] * k[s][i];
        double scale = STEP_ABSOLUTE_TOLERANCE +
                       STEP_RELATIVE_TOLERANCE * fmax(fabs(m->x[i]), fabs(x1[i]));
        double ratio = fabs(h * e) / scale;
        if (!(ratio <= worst)) worst = ratio; /* NaN counts as too large */
    }
    return worst;
}

/* An engaged brake's regularised friction is stiff (its slope holding / slip over a
 * joint's inertia): an explicit error-controlled step is then held at its stability
 * limit and rejected over and over, costing several times the fixed RK4 that resolves
 * it, so a braked segment (a device that is idle or holds) keeps classic RK4 at the
 * step that always resolved it. */
#define STIFF_STEP 1e-4

static void rk4_step(ModelData *m, double h) {
    double k1[NX], k2[NX], k3[NX], k4[NX], tmp[NX];
    model_derivatives(m, m->x, k1);
    for (int i = 0; i < NX; i++) tmp[i] = m->x[i] + 0.5 * h * k1[i];
    model_derivatives(m, tmp, k2);
    for (int i = 0; i < NX; i++) tmp[i] = m->x[i] + 0.5 * h * k2[i];
    model_derivatives(m, tmp, k3);
    for (int i = 0; i < NX; i++) tmp[i] = m->x[i] + h * k3[i];
    model_derivatives(m, tmp, k4);
    for (int i = 0; i < NX; i++) m->x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}

static void integrate_stiff(ModelData *m, double span) {
    unsigned long n = (unsigned long)ceil(span / STIFF_STEP - 1e-9);
    if (n == 0) n = 1;
    for (unsigned long k = 0; k < n; k++) {
        rk4_step(m, span / (double)n);
        model_events(m);
    }
}

/* Integrate m->x over `span` s with the inputs held: steps of span / 2^k, halved
 * while the error is too large and doubled again once it is small, applying the
 * model's events after each accepted step.  The step starts whole in every
 * segment and depends on nothing else, so a batch stepped whole or tick by tick
 * is bit-identical and the FMU state needs no integrator memory. */
static void integrate(ModelData *m, double span) {
    if (model_stiff(m)) {
        integrate_stiff(m, span);
        return;
    }
    const unsigned long whole = 1UL << STEP_MAX_HALVINGS;
    unsigned long done = 0, size = whole;
    double k[7][NX], x1[NX];
    model_derivatives(m, m->x, k[0]);
    while (done < whole) {
        while (done % size != 0 || done + size > whole) size >>= 1;
        double error = dp_step(m, span * (double)size / (double)whole, k, x1);
        if (error > 1.0 && size > 1) {
            size >>= 1;
            continue;
        }
        memcpy(m->x, x1, sizeof x1);
        model_events(m);
        done += size;
        if (done == whole) break;
        if (memcmp(m->x, x1, sizeof x1) == 0) memcpy(k[0], k[6], sizeof k[0]);
        else model_derivatives(m, m->x, k[0]); /* an event moved the state */
        /* an error under 1/32 leaves room for twice the step at fifth order */
        if (error < 1.0 / 32 && size < whole) size <<= 1;
    }
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(DoStep);
    ModelData *m = &inst->data;
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = m->v[AT_time];
    if (!(communicationStepSize > 0) || !isfinite(communicationStepSize)) {
        log_error(inst, "doStep: communication step %g must be positive", communicationStepSize);
        return fmi3Error;
    }
#ifdef VIRTUAL_DEVICE
    unsigned long ticks, segments;
    double h;
    const char *problem = device_begin_step(m, communicationStepSize, &ticks, &segments, &h);
    if (problem) {
        log_error(inst, "doStep: %s", problem);
        return fmi3Error;
    }
    for (unsigned long t = 0; t < ticks; t++) {
        device_begin_tick(m);
        for (unsigned long s = 0; s < segments; s++) integrate(m, h);
        device_end_tick(m);
    }
#else
    double h_max = INTERNAL_STEP(m);
    unsigned long n = (unsigned long)ceil(communicationStepSize / h_max - 1e-9);
    if (n == 0) n = 1;
    double h = communicationStepSize / (double)n;
    for (unsigned long s = 0; s < n; s++) integrate(m, h);
#endif
    for (int i = 0; i < NX; i++) {
        if (!isfinite(m->x[i])) {
            log_error(inst, "doStep: state %d became non-finite at t = %g", i,
                      currentCommunicationPoint);
            *terminateSimulation = fmi3True;
            return fmi3Error;
        }
    }
    m->v[AT_time] = currentCommunicationPoint + communicationStepSize;
    model_outputs(m);
#ifdef VIRTUAL_DEVICE
    device_outputs(m);
#endif
    *lastSuccessfulTime = m->v[AT_time];
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    log_error(instance, "%s has no event mode", MODEL_NAME);
    return fmi3Error;
}

/* ---------------------------------------------------------------- continuous states */

fmi3Status exotwinGetNumberOfContinuousStates(fmi3Instance instance, size_t *nx) {
    ENTER(GetNumberOfContinuousStates);
    if (!nx) {
        log_error(inst, "exotwinGetNumberOfContinuousStates: nx is NULL");
        return fmi3Error;
    }
    *nx = NX;
    return fmi3OK;
}

static int states_array_ok(Instance *inst, const char *what, const fmi3Float64 x[], size_t nx) {
    if (nx != NX) {
        log_error(inst, "%s: %zu states given, %s has %d", what, nx, MODEL_NAME, NX);
        return 0;
    }
    if (!x && nx > 0) {
        log_error(inst, "%s: x is NULL", what);
        return 0;
    }
    return 1;
}

fmi3Status exotwinGetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t nx) {
    ENTER(GetContinuousStates);
    if (!states_array_ok(inst, CALLS[CALL_GetContinuousStates].name, x, nx)) return fmi3Error;
    memcpy(x, inst->data.x, sizeof inst->data.x);
    return fmi3OK;
}

fmi3Status exotwinSetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t nx) {
    ENTER(SetContinuousStates);
    const char *what = CALLS[CALL_SetContinuousStates].name;
    if (!states_array_ok(inst, what, x, nx)) return fmi3Error;
    for (size_t i = 0; i < nx; i++) {
        if (!isfinite(x[i])) {
            log_error(inst, "%s: state %zu = %g refused (not a finite number)", what, i, x[i]);
            return fmi3Error;
        }
    }
    memcpy(inst->data.x, x, sizeof inst->data.x);
    model_outputs(&inst->data);
    return fmi3OK;
}

/* ---------------------------------------------------------------- FMU state */

static void take_snapshot(const Instance *inst, Snapshot *s) {
    memset(s, 0, sizeof *s);
    s->magic = SNAPSHOT_MAGIC;
    s->size = (unsigned int)sizeof(Snapshot);
    s->mode = inst->mode;
    s->data = inst->data;
}

static int snapshot_ok(const Snapshot *s) {
    return s->magic == SNAPSHOT_MAGIC && s->size == sizeof(Snapshot) &&
           mode_name(s->mode) != NULL;
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *state) {
    ENTER(GetFMUState);
    if (!state) {
        log_error(inst, "getFMUState: state is NULL");
        return fmi3Error;
    }
    if (*state == NULL) {
        *state = malloc(sizeof(Snapshot));
        if (!*state) {
            log_error(inst, "getFMUState: out of memory");
            return fmi3Error;
        }
    }
    take_snapshot(inst, *state);
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState state) {
    ENTER(SetFMUState);
    const Snapshot *s = state;
    if (!s || !snapshot_ok(s)) {
        log_error(inst, "setFMUState: not a state of %s", MODEL_NAME);
        return fmi3Error;
    }
    inst->data = s->data;
    inst->mode = s->mode;
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *state) {
    ENTER(FreeFMUState);
    if (!state) {
        log_error(inst, "freeFMUState: state is NULL");
        return fmi3Error;
    }
    free(*state);
    *state = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState state,
                                      size_t *size) {
    (void)state;
    ENTER(SerializedFMUStateSize);
    *size = sizeof(Snapshot);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState state,
                                 fmi3Byte serializedState[], size_t size) {
    ENTER(SerializeFMUState);
    if (size != sizeof(Snapshot)) {
        log_error(inst, "serializeFMUState: buffer of %zu bytes, need %zu", size,
                  sizeof(Snapshot));
        return fmi3Error;
    }
    if (!state || !snapshot_ok(state)) {
        log_error(inst, "serializeFMUState: not a state of %s", MODEL_NAME);
        return fmi3Error;
    }
    memcpy(serializedState, state, sizeof(Snapshot));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *state) {
    ENTER(DeserializeFMUState);
    Snapshot s;
    if (size != sizeof(Snapshot)) {
        log_error(inst, "deserializeFMUState: %zu bytes, expected %zu", size, sizeof(Snapshot));
        return fmi3Error;
    }
    memcpy(&s, serializedState, sizeof s);
    if (!snapshot_ok(&s)) {
        log_error(inst, "deserializeFMUState: not a serialized %s state", MODEL_NAME);
        return fmi3Error;
    }
    if (*state == NULL) {
        *state = malloc(sizeof(Snapshot));
        if (!*state) {
            log_error(inst, "deserializeFMUState: out of memory");
            return fmi3Error;
        }
    }
    memcpy(*state, &s, sizeof s);
    return fmi3OK;
}

/* ---------------------------------------------------------------- unsupported
 * fmpy binds every FMI 3 function, so all are exported; the ones that do
 * not apply to a Float64-only co-simulation FMU refuse with fmi3Error. */

#define REFUSE(what)                                                      \
    do {                                                                  \
        log_error(instance, "%s: %s is not supported", MODEL_NAME, what); \
        return fmi3Error;                                                 \
    } while (0)

#define UNSUPPORTED_GET_SET(T)                                                               \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                          fmi3##T values[], size_t nValues) {                                \
        (void)vr, (void)nvr, (void)values, (void)nValues;                                    \
        REFUSE("fmi3Get" #T);                                                                \
    }                                                                                        \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                          const fmi3##T values[], size_t nValues) {                          \
        (void)vr, (void)nvr, (void)values, (void)nValues;                                    \
        REFUSE("fmi3Set" #T);                                                                \
    }

UNSUPPORTED_GET_SET(Float32)
UNSUPPORTED_GET_SET(Int8)
UNSUPPORTED_GET_SET(UInt8)
UNSUPPORTED_GET_SET(Int16)
UNSUPPORTED_GET_SET(UInt16)
UNSUPPORTED_GET_SET(Int32)
UNSUPPORTED_GET_SET(UInt32)
UNSUPPORTED_GET_SET(Int64)
UNSUPPORTED_GET_SET(UInt64)
UNSUPPORTED_GET_SET(Boolean)
UNSUPPORTED_GET_SET(String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)vr, (void)nvr, (void)valueSizes, (void)values, (void)nValues;
    REFUSE("fmi3GetBinary");
}
fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)vr, (void)nvr, (void)valueSizes, (void)values, (void)nValues;
    REFUSE("fmi3SetBinary");
}
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Clock values[]) {
    (void)vr, (void)nvr, (void)values;
    REFUSE("fmi3GetClock");
}
fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Clock values[]) {
    (void)vr, (void)nvr, (void)values;
    REFUSE("fmi3SetClock");
}
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference vr,
                                               size_t *n) {
    (void)vr, (void)n;
    REFUSE("fmi3GetNumberOfVariableDependencies");
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent, (void)elementIndicesOfDependent, (void)independents;
    (void)elementIndicesOfIndependents, (void)dependencyKinds, (void)nDependencies;
    REFUSE("fmi3GetVariableDependencies");
}
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference u[],
                                        size_t nu, const fmi3ValueReference k[], size_t nk,
                                        const fmi3Float64 seed[], size_t ns,
                                        fmi3Float64 sensitivity[], size_t nsens) {
    (void)u, (void)nu, (void)k, (void)nk, (void)seed, (void)ns, (void)sensitivity, (void)nsens;
    REFUSE("fmi3GetDirectionalDerivative");
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference u[],
                                    size_t nu, const fmi3ValueReference k[], size_t nk,
                                    const fmi3Float64 seed[], size_t ns,
                                    fmi3Float64 sensitivity[], size_t nsens) {
    (void)u, (void)nu, (void)k, (void)nk, (void)seed, (void)ns, (void)sensitivity, (void)nsens;
    REFUSE("fmi3GetAdjointDerivative");
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    REFUSE("fmi3EnterConfigurationMode");
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    REFUSE("fmi3ExitConfigurationMode");
}
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t nvr, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)vr, (void)nvr, (void)intervals, (void)qualifiers;
    REFUSE("fmi3GetIntervalDecimal");
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t nvr, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions, (void)qualifiers;
    REFUSE("fmi3GetIntervalFraction");
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               fmi3Float64 shifts[]) {
    (void)vr, (void)nvr, (void)shifts;
    REFUSE("fmi3GetShiftDecimal");
}
fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                size_t nvr, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    REFUSE("fmi3GetShiftFraction");
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t nvr, const fmi3Float64 intervals[]) {
    (void)vr, (void)nvr, (void)intervals;
    REFUSE("fmi3SetIntervalDecimal");
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t nvr, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    REFUSE("fmi3SetIntervalFraction");
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[]) {
    (void)vr, (void)nvr, (void)shifts;
    REFUSE("fmi3SetShiftDecimal");
}
fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                size_t nvr, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    REFUSE("fmi3SetShiftFraction");
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    REFUSE("fmi3EvaluateDiscreteStates");
}
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *needUpdate,
                                    fmi3Boolean *terminate, fmi3Boolean *nominalsChanged,
                                    fmi3Boolean *valuesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    (void)needUpdate, (void)terminate, (void)nominalsChanged, (void)valuesChanged;
    (void)nextEventTimeDefined, (void)nextEventTime;
    REFUSE("fmi3UpdateDiscreteStates");
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    REFUSE("fmi3EnterContinuousTimeMode");
}
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUState,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminate) {
    (void)noSetFMUState, (void)enterEventMode, (void)terminate;
    REFUSE("fmi3CompletedIntegratorStep");
}
fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    REFUSE("fmi3SetTime");
}
fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t nx) {
    (void)x, (void)nx;
    REFUSE("fmi3SetContinuousStates");
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 dx[],
                                             size_t nx) {
    (void)dx, (void)nx;
    REFUSE("fmi3GetContinuousStateDerivatives");
}
fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 z[], size_t nz) {
    (void)z, (void)nz;
    REFUSE("fmi3GetEventIndicators");
}
fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t nx) {
    (void)x, (void)nx;
    REFUSE("fmi3GetContinuousStates");
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nx) {
    (void)nominals, (void)nx;
    REFUSE("fmi3GetNominalsOfContinuousStates");
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nz) {
    (void)nz;
    REFUSE("fmi3GetNumberOfEventIndicators");
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nx) {
    (void)nx;
    REFUSE("fmi3GetNumberOfContinuousStates");
}
fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[],
                                    size_t nvr, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    (void)vr, (void)nvr, (void)orders, (void)values, (void)nValues;
    REFUSE("fmi3GetOutputDerivatives");
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference, (void)activationTime;
    REFUSE("fmi3ActivateModelPartition");
}
