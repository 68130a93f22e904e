/* The FMI 3.0 co-simulation interface of the project's FMUs (the drives, the controller), on the
 * shared core (fmu_core.h).
 * It holds no equations.  The functions this FMU does not offer are in fmi3_stubs.c, which
 * fmu/export.py writes from the FMI 3.0 header.  The independent variable (time) has the
 * value reference N_REALS.
 */
#include "fmi3Functions.h"
#include "fmu_core.h"

typedef struct {
    FmuCore core;
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log;
    int logging;
} Instance;

static fmi3Status report(Instance* inst, const char* error) {
    if (!error) return fmi3OK;
    if (inst->log) inst->log(inst->environment, fmi3Error, "error", error);
    return fmi3Error;
}

const char* fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)nCategories; (void)categories;
    ((Instance*)instance)->logging = loggingOn;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    Instance* inst;
    (void)instanceName; (void)resourcePath; (void)visible; (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables; (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
    if (!instantiationToken || strcmp(instantiationToken, MODEL_GUID) != 0 || eventModeUsed) {
        if (logMessage) logMessage(instanceEnvironment, fmi3Error, "error",
                                   "wrong instantiation token, or event mode asked of an FMU without events");
        return NULL;
    }
    inst = (Instance*)calloc(1, sizeof(Instance));
    if (!inst) return NULL;
    inst->environment = instanceEnvironment;
    inst->log = logMessage;
    inst->logging = loggingOn;
    if (!core_init(&inst->core)) { core_free(&inst->core); free(inst); return NULL; }
    return inst;
}

void fmi3FreeInstance(fmi3Instance instance) {
    Instance* inst = (Instance*)instance;
    if (!inst) return;
    core_free(&inst->core);
    free(inst);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    Instance* inst = (Instance*)instance;
    const char* error;
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    error = core_set_start_time(&inst->core, "enterInitializationMode", startTime);
    return report(inst, error ? error : core_enter_initialization(&inst->core));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    Instance* inst = (Instance*)instance;
    return report(inst, core_exit_initialization(&inst->core));
}

/* without event mode the FMU is in step mode from the end of initialization on: entering it
 * again is a call out of sequence */
fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    return report((Instance*)instance, "enterStepMode leaves event mode, which this FMU does not have: it is in "
                                       "step mode from exitInitializationMode on");
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    Instance* inst = (Instance*)instance;
    return report(inst, core_terminate(&inst->core));
}
fmi3Status fmi3Reset(fmi3Instance instance) { core_start_values(&((Instance*)instance)->core); return fmi3OK; }

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Float64 values[], size_t nValues) {
    Instance* inst = (Instance*)instance;
    size_t i;
    const char* error = NULL;
    if (nValues != nValueReferences) return report(inst, "one value per value reference (no arrays here)");
    for (i = 0; i < nValueReferences && !error; i++) {
        if (valueReferences[i] == N_REALS) {
            error = core_allowed(&inst->core, "get", CORE_GET_STATES);
            if (!error) values[i] = inst->core.time;
        } else {
            error = core_get(&inst->core, &valueReferences[i], 1, &values[i]);
        }
    }
    return report(inst, error);
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Float64 values[], size_t nValues) {
    Instance* inst = (Instance*)instance;
    size_t i;
    if (nValues != nValueReferences) return report(inst, "one value per value reference (no arrays here)");
    for (i = 0; i < nValueReferences; i++)
        if (valueReferences[i] == N_REALS) return report(inst, "time is the independent variable: it cannot be set");
    return report(inst, core_set(&inst->core, valueReferences, nValueReferences, values));
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean* eventHandlingNeeded, fmi3Boolean* terminateSimulation, fmi3Boolean* earlyReturn,
                      fmi3Float64* lastSuccessfulTime) {
    Instance* inst = (Instance*)instance;
    const char* error;
    (void)noSetFMUStatePriorToCurrentPoint;
    error = core_do_step(&inst->core, currentCommunicationPoint, communicationStepSize);
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = error != NULL;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = inst->core.time;
    return report(inst, error);
}
