/* The contract between the shared FMI 3 glue (fmi_glue.c) and one device's
 * model.c.  A model only states its physics: how its continuous states start,
 * their derivatives, the discrete events after each internal step (joint
 * stops, impacts) and its outputs.  The glue owns everything FMI: variables,
 * validation of inputs, the order of calls, fixed-step RK4 integration, FMU
 * state and logging. */
#ifndef FMI_GLUE_H
#define FMI_GLUE_H

#include <math.h>
#include <stddef.h>

#include "fmi3Functions.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

typedef enum {
    CAUSALITY_INDEPENDENT,
    CAUSALITY_PARAMETER,
    CAUSALITY_INPUT,
    CAUSALITY_OUTPUT,
    CAUSALITY_LOCAL
} Causality;

typedef enum {
    VARIABILITY_FIXED,
    VARIABILITY_TUNABLE,
    VARIABILITY_DISCRETE,
    VARIABILITY_CONTINUOUS
} Variability;

/* A variable is a scalar or an array (FMI 3 <Dimension>); its `size`
 * elements sit at v[offset …], row-major. */
typedef struct {
    const char *name;
    Causality causality;
    Variability variability;
    double min;
    double max;
    int offset;
    int size;
} VariableInfo;

#include "model_variables.h"

#ifdef VIRTUAL_DEVICE
#include "firmware/device.h"
#endif

/* Everything that evolves; copied whole by get/set FMU state, so a restored
 * state continues bit-identically. */
typedef struct {
    double v[NSLOTS]; /* every variable's elements, a variable at its offset (AT_name) */
    double x[NX]; /* continuous states */
    /* 1 while a virtual device's firmware reads its sensors, every tick: model_outputs
     * may then leave what no sensor reads (accelerations, energy) for the step's end */
    int sensing;
#ifdef VIRTUAL_DEVICE
    FwDevice fw; /* the device firmware and its simulated wearer */
#endif
} ModelData;

#define V(name) (m->v[AT_##name])
#define A(name) (&m->v[AT_##name]) /* an array variable's first element */

/* Provided by each device's model.c.
 * model_initialize: set the continuous states from the parameters; return
 *   NULL, or a message saying which parameter combination is invalid.
 * model_derivatives: dx = f(x) with inputs and parameters read from m->v.
 * model_events: after each accepted integration step, apply discrete changes (stops,
 *   contacts) to m->x.
 * model_outputs: compute the outputs in m->v from m->x and the inputs.
 * model_stiff: whether the dynamics are stiff with the inputs now (a brake
 *   engaged), integrated then at a fixed short step instead of the error control. */
const char *model_initialize(ModelData *m);
void model_derivatives(const ModelData *m, const double *x, double *dx);
void model_events(ModelData *m);
void model_outputs(ModelData *m);
int model_stiff(const ModelData *m);

#ifdef VIRTUAL_DEVICE
/* A virtual device (plant + firmware + simulated wearer, virtual_device.c):
 * the firmware runs once per control period of `control_period` s, at the
 * start of it, and each period is integrated in the same segments of at most
 * `internal_step`, so that a batch stepped whole or tick by tick is
 * bit-identical.  fmi3DoStep must cover 1 to FW_BATCH whole control periods:
 * device_begin_step says how many (`ticks`), in how many `segments` of `h` s. */
const char *device_initialize(ModelData *m);
const char *device_begin_step(ModelData *m, double step, unsigned long *ticks,
                              unsigned long *segments, double *h);
void device_begin_tick(ModelData *m);
void device_end_tick(ModelData *m);
void device_outputs(ModelData *m);
/* the outputs that depend on the device's inputs (its verdicts on requests) */
void device_request_outputs(ModelData *m);
#endif

/* The longest integration step (s) the model allows; read from a parameter
 * named `internal_step` that every model declares (the error control shortens it
 * where the dynamics need). */
#define INTERNAL_STEP(m) ((m)->v[AT_internal_step])

static inline double clamp(double value, double lo, double hi) {
    return value < lo ? lo : (value > hi ? hi : value);
}

/* Torque of a joint brake engaged to `engaged` (0..1) of its holding torque:
 * Coulomb friction regularised over `slip` rad/s so that it stops the joint
 * without chattering (the error control resolves the steep part with short steps). */
static inline double brake_torque(double engaged, double holding, double slip, double rate) {
    double direction = rate / slip;
    if (engaged == 0.0) {
        /* Released, as it always is on the error-controlled path: tanh, the costliest
         * call of a plant's derivative, only gives the zero's sign here, which
         * copysign gives bit for bit (tanh keeps the sign and a non-zero value). */
        return -engaged * holding * (isnan(direction) ? direction : copysign(1.0, direction));
    }
    return -engaged * holding * tanh(direction);
}

/* ------------------------------------------------------------------------
 * Exported beyond FMI 3: the continuous states, for co-simulation importers.
 *
 * FMI 3 offers fmi3GetContinuousStates/fmi3SetContinuousStates to Model
 * Exchange only.  The shadow twin re-synchronises a co-simulation instance to
 * measured joint states every horizon; these functions let it do so without
 * knowing how the glue lays out its memory.  x is in the order of the model's
 * own state enum (its model.c), SI units; NX states.
 *
 * exotwinGetNumberOfContinuousStates: *nx = NX, in any mode.
 * exotwinGetContinuousStates: copies the NX states into x (nx == NX), in step
 *   mode or after terminate (the states exist from exitInitializationMode on).
 * exotwinSetContinuousStates: replaces the NX states by x (nx == NX) and
 *   recomputes the outputs; time, inputs, parameters and the internal step
 *   count stay.  Step mode only: before, exitInitializationMode would
 *   overwrite the states from the parameters.  The model's events (joint
 *   stops) are not applied: the state is taken as given.
 * Each returns fmi3Error, changing nothing, for a NULL instance (silently:
 * there is no logger), a call in another mode, nx != NX, a NULL array, or
 * (set) a state that is not a finite number; the reason is logged. */
FMI3_Export fmi3Status exotwinGetNumberOfContinuousStates(fmi3Instance instance, size_t *nx);
FMI3_Export fmi3Status exotwinGetContinuousStates(fmi3Instance instance, fmi3Float64 x[],
                                                  size_t nx);
FMI3_Export fmi3Status exotwinSetContinuousStates(fmi3Instance instance, const fmi3Float64 x[],
                                                  size_t nx);

#endif
