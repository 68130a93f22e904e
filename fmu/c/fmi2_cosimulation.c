/* A generic FMI 2.0 co-simulation wrapper around one CasADi-generated step function.
 *
 * It holds no equations.  model_config.h (written by fmu/export.py) gives the sizes, the
 * value references and the start values; the step function
 *     STEP_FUNCTION(x, u, p, h) -> (x after h, y after h)
 * comes from CasADi's code generator.  Value references index one array of reals laid
 * out as [parameters | inputs | outputs | states].
 */
#include <stdlib.h>
#include <string.h>
#include <stdio.h>

#include "fmi2Functions.h"
#include "model_config.h"

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)

typedef long long casadi_int;
int STEP_FUNCTION(const double** arg, double** res, casadi_int* iw, double* w, int mem);
int CAT(STEP_FUNCTION, _work)(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);

#define N_REALS (N_PARAMETERS + N_INPUTS + N_OUTPUTS + N_STATES)
#define VR_INPUTS N_PARAMETERS
#define VR_OUTPUTS (N_PARAMETERS + N_INPUTS)
#define VR_STATES (N_PARAMETERS + N_INPUTS + N_OUTPUTS)

typedef enum { INSTANTIATED, INITIALIZING, STEPPING, TERMINATED } Phase;

typedef struct {
    double r[N_REALS];
    double time;
    int outputs_stale;
    Phase phase;
    char* name;
    fmi2CallbackFunctions callbacks;
    int logging;
    casadi_int* iw;
    double* w;
    const double** arg;
    double** res;
} Instance;

static void log_message(Instance* inst, fmi2Status status, const char* category, const char* message) {
    if (inst->callbacks.logger && (inst->logging || status >= fmi2Warning))
        inst->callbacks.logger(inst->callbacks.componentEnvironment, inst->name, status, category, "%s", message);
}

static void set_start_values(Instance* inst) {
    static const double parameters[] = PARAMETER_START;
    static const double inputs[] = INPUT_START;
    static const double states[] = STATE_START;
    memcpy(inst->r, parameters, sizeof(parameters));
    memcpy(inst->r + VR_INPUTS, inputs, sizeof(inputs));
    memset(inst->r + VR_OUTPUTS, 0, N_OUTPUTS * sizeof(double));
    memcpy(inst->r + VR_STATES, states, sizeof(states));
    inst->time = 0.0;
    inst->outputs_stale = 1;
}

/* one call of the generated function over h; h = 0 only refreshes the outputs */
static int advance(Instance* inst, double h) {
    double x_next[N_STATES];
    inst->arg[0] = inst->r + VR_STATES;
    inst->arg[1] = inst->r + VR_INPUTS;
    inst->arg[2] = inst->r;
    inst->arg[3] = &h;
    inst->res[0] = x_next;
    inst->res[1] = inst->r + VR_OUTPUTS;
    if (STEP_FUNCTION(inst->arg, inst->res, inst->iw, inst->w, 0) != 0) return 0;
    memcpy(inst->r + VR_STATES, x_next, sizeof(x_next));
    inst->outputs_stale = 0;
    return 1;
}

static int finite_values(const double* v, size_t n) {
    size_t i;
    for (i = 0; i < n; i++) if (!(v[i] == v[i]) || v[i] > 1e300 || v[i] < -1e300) return 0;
    return 1;
}

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories; (void)categories;
    ((Instance*)c)->logging = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions* functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance* inst;
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    (void)fmuResourceLocation; (void)visible;
    if (fmuType != fmi2CoSimulation || !fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "error",
                              "this FMU is co-simulation only, with GUID %s", MODEL_GUID);
        return NULL;
    }
    inst = (Instance*)calloc(1, sizeof(Instance));
    if (!inst) return NULL;
    inst->name = (char*)malloc(strlen(instanceName ? instanceName : "") + 1);
    strcpy(inst->name, instanceName ? instanceName : "");
    if (functions) inst->callbacks = *functions;
    inst->logging = loggingOn;
    CAT(STEP_FUNCTION, _work)(&sz_arg, &sz_res, &sz_iw, &sz_w);
    inst->arg = (const double**)calloc(sz_arg > 4 ? sz_arg : 4, sizeof(double*));
    inst->res = (double**)calloc(sz_res > 2 ? sz_res : 2, sizeof(double*));
    inst->iw = (casadi_int*)calloc(sz_iw > 0 ? sz_iw : 1, sizeof(casadi_int));
    inst->w = (double*)calloc(sz_w > 0 ? sz_w : 1, sizeof(double));
    set_start_values(inst);
    inst->phase = INSTANTIATED;
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance* inst = (Instance*)c;
    if (!inst) return;
    free(inst->arg); free(inst->res); free(inst->iw); free(inst->w); free(inst->name); free(inst);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    ((Instance*)c)->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ((Instance*)c)->phase = INITIALIZING;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance* inst = (Instance*)c;
    if (!finite_values(inst->r, VR_OUTPUTS) || !finite_values(inst->r + VR_STATES, N_STATES)) {
        log_message(inst, fmi2Error, "error", "a parameter, input or state start value is not finite");
        return fmi2Error;
    }
    inst->phase = STEPPING;
    return advance(inst, 0.0) ? fmi2OK : fmi2Error;
}

fmi2Status fmi2Terminate(fmi2Component c) { ((Instance*)c)->phase = TERMINATED; return fmi2OK; }

fmi2Status fmi2Reset(fmi2Component c) {
    Instance* inst = (Instance*)c;
    set_start_values(inst);
    inst->phase = INSTANTIATED;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    Instance* inst = (Instance*)c;
    size_t i;
    if (inst->outputs_stale && inst->phase == STEPPING && !advance(inst, 0.0)) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= N_REALS) { log_message(inst, fmi2Error, "error", "unknown value reference"); return fmi2Error; }
        value[i] = inst->r[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    Instance* inst = (Instance*)c;
    size_t i;
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= N_REALS || (vr[i] >= VR_OUTPUTS && vr[i] < VR_STATES)) {
            log_message(inst, fmi2Error, "error", "only parameters, inputs and (before initialization) states "
                        "can be set");
            return fmi2Error;
        }
        if ((vr[i] < VR_INPUTS || vr[i] >= VR_STATES) && inst->phase == STEPPING) {
            log_message(inst, fmi2Error, "error", "parameters and start states are fixed after initialization");
            return fmi2Error;
        }
        if (!finite_values(&value[i], 1)) {
            log_message(inst, fmi2Error, "error", "values must be finite");
            return fmi2Error;
        }
        inst->r[vr[i]] = value[i];
    }
    inst->outputs_stale = 1;
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Instance* inst = (Instance*)c;
    double left = communicationStepSize, h;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (inst->phase != STEPPING || communicationStepSize < 0) return fmi2Error;
    while (left > 0) {
        h = left < MAX_STEP ? left : MAX_STEP;
        if (!advance(inst, h)) return fmi2Error;
        left -= h;
    }
    if (!finite_values(inst->r + VR_STATES, N_STATES)) {
        log_message(inst, fmi2Error, "error", "the drive states diverged");
        return fmi2Error;
    }
    inst->time = currentCommunicationPoint + communicationStepSize;
    return fmi2OK;
}

/* what this FMU does not offer */
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    (void)c; (void)vr; (void)value; return nvr == 0 ? fmi2OK : fmi2Error;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    (void)c; (void)vr; (void)value; return nvr == 0 ? fmi2OK : fmi2Error;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)c; (void)vr; (void)value; return nvr == 0 ? fmi2OK : fmi2Error;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    (void)c; (void)vr; (void)value; return nvr == 0 ? fmi2OK : fmi2Error;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    (void)c; (void)vr; (void)value; return nvr == 0 ? fmi2OK : fmi2Error;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    (void)c; (void)vr; (void)value; return nvr == 0 ? fmi2OK : fmi2Error;
}
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t* size) {
    (void)c; (void)s; (void)size; return fmi2Error;
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[], size_t size) {
    (void)c; (void)s; (void)bytes; (void)size; return fmi2Error;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate* s) {
    (void)c; (void)bytes; (void)size; (void)s; return fmi2Error;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[], size_t nUnknown,
                                        const fmi2ValueReference vKnown[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)c; (void)vUnknown; (void)nUnknown; (void)vKnown; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    return fmi2Error;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)c; (void)vr; (void)nvr; (void)order; (void)value; return fmi2Error;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)c; (void)vr; (void)nvr; (void)order; (void)value; return fmi2Error;
}
fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status* value) {
    (void)c; (void)s; *value = fmi2OK; return fmi2OK;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real* value) {
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *value = ((Instance*)c)->time;
    return fmi2OK;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer* value) {
    (void)c; (void)s; (void)value; return fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean* value) {
    (void)c; (void)s; (void)value; return fmi2Discard;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String* value) {
    (void)c; (void)s; (void)value; return fmi2Discard;
}
