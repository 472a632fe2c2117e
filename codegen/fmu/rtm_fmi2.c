/*
 * rtm_fmi2.c -- FMI 2.0 co-simulation interface of a generated rtmhempc controller.
 *
 * Hand-written and identical for every controller: everything problem-specific (the kind, the
 * prefix, the dimensions, the value references, the GUID, the sample time) comes from the
 * generated "rtm_fmu_config.h" (rtmhempc.codegen.fmu). RTM_FMU_KIND selects the step: the
 * output-feedback controller (step_applied: y -> u, x_hat), the estimator (estimate: y,
 * u_applied -> x_hat) or the state-feedback MPC (step_state: x -> u). The controller is the
 * tree's one static instance, so this FMU has one instance per process
 * (canBeInstantiatedOnlyOncePerProcess): a second fmi2Instantiate before fmi2FreeInstance
 * returns NULL with a logger message.
 *
 * Step semantics (docs/fmu.md): fmi2DoStep(t_k, Ts) runs one controller step on the inputs set
 * before the call (y_k, and u_applied, the references and p when given) and writes u_k, x_hat =
 * x_{k|k}, status, faults and iterations to the outputs, which hold them until the next doStep:
 * the outputs read after the doStep from t_k are the input to apply on [t_k, t_k + Ts). The
 * step size must be the sample time (relative tolerance RTM_FMU_TS_RTOL); another is an
 * fmi2Error that changes nothing. Non-finite y entries are missing measurements; a non-finite
 * u_applied (when used) or x (state feedback) is an fmi2Error that changes nothing.
 */
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "fmi2Functions.h"
#include "rtm_fmu_config.h"
#include RTM_FMU_CONTROLLER_H

#define RTM_FMU_CAT_(a, b) a##b
#define RTM_FMU_CAT(a, b) RTM_FMU_CAT_(a, b)
#define CTRL(name) RTM_FMU_CAT(RTM_FMU_PREFIX, name)
typedef CTRL(real) real;

/* relative tolerance on the communication step size: masters compute it as a difference of
 * communication points, a few ulps off the sample time */
#define RTM_FMU_TS_RTOL 1e-6
#define RTM_FMU_NAME_LEN 64
#define RTM_FMU_KIND_CONTROLLER 0
#define RTM_FMU_KIND_ESTIMATOR 1
#define RTM_FMU_KIND_MPC 2
#define RTM_FMU_DIM(n) ((n) > 0 ? (n) : 1)           /* C99 has no empty arrays */
#define RTM_FMU_NREF (RTM_FMU_N_X_REF + RTM_FMU_N_U_REF)  /* x_ref, u_ref inputs (consecutive) */
#define RTM_FMU_NXREF_TRAJ ((RTM_FMU_NC + 1) * RTM_FMU_NX)
#define RTM_FMU_NUREF_TRAJ (RTM_FMU_NC * RTM_FMU_NU)

typedef enum { MODE_INSTANTIATED, MODE_INIT, MODE_STEP, MODE_TERMINATED } fmu_mode;

typedef struct {
    char name[RTM_FMU_NAME_LEN];
    fmi2CallbackFunctions cb;
    int logging;
    fmu_mode mode;
    fmi2Real r[RTM_FMU_N_REAL];        /* every Real variable, indexed by value reference */
    fmi2Integer status, faults, iterations;
    fmi2Boolean use_u_applied;
    fmi2Real ref_applied[RTM_FMU_DIM(RTM_FMU_NREF)];   /* x_ref, u_ref last handed to the C */
    fmi2Real last_time;                /* end of the last doStep */
} fmu_instance;

static fmu_instance the_instance;
static int in_use;
/* the references of the generated code, read before any instance changes them */
#if RTM_FMU_REF
static int have_default_ref;
static real default_x_ref[RTM_FMU_NXREF_TRAJ];
static real default_u_ref[RTM_FMU_NUREF_TRAJ];
#endif

static void logmsg(const fmu_instance *c, fmi2Status st, const char *category, const char *msg)
{
    if (c && c->cb.logger && (c->logging || st >= fmi2Warning))
        c->cb.logger(c->cb.componentEnvironment, c->name, st, category, "%s", msg);
}

static fmu_instance *checked(fmi2Component comp)
{
    fmu_instance *c = (fmu_instance *)comp;
    return (c == &the_instance && in_use) ? c : NULL;
}

/* error for a call in the wrong mode (fn names the call) */
static fmi2Status wrong_mode(const fmu_instance *c, const char *fn)
{
    char msg[128];
    static const char *names[] = {"instantiated", "initialization", "step", "terminated"};
    strcpy(msg, fn);
    strcat(msg, ": not allowed in the ");
    strcat(msg, names[c->mode]);
    strcat(msg, " mode");
    logmsg(c, fmi2Error, "logStatusError", msg);
    return fmi2Error;
}

static void set_defaults(fmu_instance *c)
{
    for (int i = 0; i < RTM_FMU_N_REAL; ++i) c->r[i] = rtm_fmu_start[i];
    for (int i = 0; i < RTM_FMU_NREF; ++i) c->ref_applied[i] = c->r[RTM_FMU_VR_X_REF + i];
    c->status = c->faults = c->iterations = 0;
    c->use_u_applied = fmi2False;
    c->mode = MODE_INSTANTIATED;
    c->last_time = 0;
}

/* ---- common functions ---------------------------------------------------------------- */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    fmu_instance *c = checked(comp);
    (void)nCategories; (void)categories;
    if (!c) return fmi2Error;
    c->logging = loggingOn != fmi2False;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    fmu_instance probe;           /* logs through the caller's logger before an instance exists */
    (void)fmuResourceLocation; (void)visible;
    memset(&probe, 0, sizeof probe);
    if (functions) probe.cb = *functions;
    strncpy(probe.name, instanceName ? instanceName : "", RTM_FMU_NAME_LEN - 1);
    if (in_use) {
        logmsg(&probe, fmi2Error, "logStatusError", "fmi2Instantiate: the controller has one "
               "static instance per process and it is in use (free it with fmi2FreeInstance "
               "first, or load the FMU from another directory)");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        logmsg(&probe, fmi2Error, "logStatusError",
               "fmi2Instantiate: this FMU supports co-simulation only");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, RTM_FMU_GUID) != 0) {
        logmsg(&probe, fmi2Error, "logStatusError",
               "fmi2Instantiate: GUID differs from the binary's (" RTM_FMU_GUID ")");
        return NULL;
    }
#if RTM_FMU_REF
    if (!have_default_ref) {
        memcpy(default_x_ref, CTRL(x_ref)(), sizeof default_x_ref);
        memcpy(default_u_ref, CTRL(u_ref)(), sizeof default_u_ref);
        have_default_ref = 1;
    }
#endif
    the_instance = probe;
    the_instance.logging = loggingOn != fmi2False;
    set_defaults(&the_instance);
    in_use = 1;
    return &the_instance;
}

void fmi2FreeInstance(fmi2Component comp)
{
    if (checked(comp)) in_use = 0;
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    fmu_instance *c = checked(comp);
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    if (!c) return fmi2Error;
    if (c->mode != MODE_INSTANTIATED) return wrong_mode(c, "fmi2SetupExperiment");
    c->last_time = startTime;
    return fmi2OK;
}

/* a mode change from -> to (fn: the FMI call, for the message) */
static fmi2Status transition(fmi2Component comp, fmu_mode from, fmu_mode to, const char *fn)
{
    fmu_instance *c = checked(comp);
    if (!c) return fmi2Error;
    if (c->mode != from) return wrong_mode(c, fn);
    c->mode = to;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp)
{
    return transition(comp, MODE_INSTANTIATED, MODE_INIT, "fmi2EnterInitializationMode");
}

/* the outputs from the controller's state: u = its last input, x_hat its estimate */
static void read_outputs(fmu_instance *c)
{
    const real *u = CTRL(u_last)(), *x = CTRL(x_hat)();
    for (int i = 0; i < RTM_FMU_N_U; ++i) c->r[RTM_FMU_VR_U + i] = (fmi2Real)u[i];
    for (int i = 0; i < RTM_FMU_N_X_HAT; ++i) c->r[RTM_FMU_VR_X_HAT + i] = (fmi2Real)x[i];
    c->status = (fmi2Integer)CTRL(last_status)();
    c->faults = (fmi2Integer)CTRL(last_faults)();
    c->iterations = (fmi2Integer)CTRL(last_iterations)();
}

static void to_real(real *dst, const fmi2Real *src, int n)
{
    for (int i = 0; i < n; ++i) dst[i] = (real)src[i];
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{
    fmu_instance *c = checked(comp);
    real xp[RTM_FMU_DIM(RTM_FMU_NX)], up[RTM_FMU_DIM(RTM_FMU_NU)];
    if (!c) return fmi2Error;
    if (c->mode != MODE_INIT) return wrong_mode(c, "fmi2ExitInitializationMode");
    /* a fresh controller: the generated references again (a previous instance may have set
     * others), then init() (which also forgets a previous p) */
#if RTM_FMU_REF
    if (CTRL(set_reference)(default_x_ref, default_u_ref) != 0) {
        logmsg(c, fmi2Error, "logStatusError", "fmi2ExitInitializationMode: set_reference "
               "refused the generated references");
        return fmi2Error;
    }
#endif
    to_real(xp, &c->r[RTM_FMU_VR_X_PRIOR], RTM_FMU_N_X_PRIOR);
    to_real(up, &c->r[RTM_FMU_VR_U_PREV], RTM_FMU_N_U_PREV);   /* estimator: none, zeros */
    if (CTRL(init)(xp, RTM_FMU_N_U_PREV ? up : NULL) != 0) {
        logmsg(c, fmi2Error, "logStatusError", "fmi2ExitInitializationMode: init refused "
               "x_prior/u_prev (non-finite in the controller's precision, or u_prev outside "
               "the input bounds)");
        return fmi2Error;
    }
    read_outputs(c);
    c->mode = MODE_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp)
{
    return transition(comp, MODE_STEP, MODE_TERMINATED, "fmi2Terminate");
}

fmi2Status fmi2Reset(fmi2Component comp)
{
    fmu_instance *c = checked(comp);
    if (!c) return fmi2Error;
    set_defaults(c);
    return fmi2OK;
}

/* ---- getters and setters --------------------------------------------------------------- */
static int bad_refs(const fmu_instance *c, const fmi2ValueReference vr[], size_t nvr,
                    const void *value, const char *fn)
{
    if (nvr > 0 && (!vr || !value)) {
        char msg[96];
        strcpy(msg, fn);
        strcat(msg, ": NULL vr or value array");
        logmsg(c, fmi2Error, "logStatusError", msg);
        return 1;
    }
    return 0;
}

static fmi2Status unknown_vr(const fmu_instance *c, const char *fn)
{
    char msg[96];
    strcpy(msg, fn);
    strcat(msg, ": unknown value reference");
    logmsg(c, fmi2Error, "logStatusError", msg);
    return fmi2Error;
}

/* the instance of a getter/setter call with valid arrays, else NULL (logged) */
static fmu_instance *access(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                            const void *value, const char *fn)
{
    fmu_instance *c = checked(comp);
    return (c && !bad_refs(c, vr, nvr, value, fn)) ? c : NULL;
}

/* a type with no variable the call may access (String; Integer setters) */
static fmi2Status no_variable(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                              const void *value, const char *fn)
{
    fmu_instance *c = access(comp, vr, nvr, value, fn);
    if (!c) return fmi2Error;
    return nvr ? unknown_vr(c, fn) : fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    fmu_instance *c = access(comp, vr, nvr, value, "fmi2GetReal");
    if (!c) return fmi2Error;
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] >= RTM_FMU_N_REAL) return unknown_vr(c, "fmi2GetReal");
        value[i] = c->r[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    fmu_instance *c = access(comp, vr, nvr, value, "fmi2GetInteger");
    if (!c) return fmi2Error;
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] == RTM_FMU_VR_STATUS) value[i] = c->status;
        else if (vr[i] == RTM_FMU_VR_FAULTS) value[i] = c->faults;
        else if (vr[i] == RTM_FMU_VR_ITERATIONS) value[i] = c->iterations;
        else return unknown_vr(c, "fmi2GetInteger");
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
#if RTM_FMU_HAS_USE_U_APPLIED
    fmu_instance *c = access(comp, vr, nvr, value, "fmi2GetBoolean");
    if (!c) return fmi2Error;
    for (size_t i = 0; i < nvr; ++i)
        if (vr[i] != RTM_FMU_VR_USE_U_APPLIED) return unknown_vr(c, "fmi2GetBoolean");
    for (size_t i = 0; i < nvr; ++i) value[i] = c->use_u_applied;   /* the one Boolean */
    return fmi2OK;
#else
    return no_variable(comp, vr, nvr, value, "fmi2GetBoolean");
#endif
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    return no_variable(comp, vr, nvr, value, "fmi2GetString");
}

/* parameters (x_prior, u_prev, use_u_applied) are fixed: set before fmi2ExitInitializationMode */
#define FIXED_SETTABLE(c) ((c)->mode == MODE_INSTANTIATED || (c)->mode == MODE_INIT)
static int is_parameter_real(fmi2ValueReference vr)
{                                  /* RTM_FMU_VR_U: the first output (u may have no entries) */
    return vr >= RTM_FMU_VR_X_PRIOR && vr < RTM_FMU_VR_U;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    fmu_instance *c = access(comp, vr, nvr, value, "fmi2SetReal");
    if (!c) return fmi2Error;
    for (size_t i = 0; i < nvr; ++i) {          /* every check before anything changes */
        if (vr[i] >= RTM_FMU_VR_U) return unknown_vr(c, "fmi2SetReal (not an input or parameter)");
        if (is_parameter_real(vr[i]) && !FIXED_SETTABLE(c))
            return wrong_mode(c, "fmi2SetReal of a fixed parameter");
    }
    for (size_t i = 0; i < nvr; ++i) c->r[vr[i]] = value[i];
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    return no_variable(comp, vr, nvr, value, "fmi2SetInteger");
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
#if RTM_FMU_HAS_USE_U_APPLIED
    fmu_instance *c = access(comp, vr, nvr, value, "fmi2SetBoolean");
    if (!c) return fmi2Error;
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] != RTM_FMU_VR_USE_U_APPLIED) return unknown_vr(c, "fmi2SetBoolean");
        if (!FIXED_SETTABLE(c)) return wrong_mode(c, "fmi2SetBoolean of a fixed parameter");
    }
    for (size_t i = 0; i < nvr; ++i) c->use_u_applied = value[i] != fmi2False;
    return fmi2OK;
#else
    return no_variable(comp, vr, nvr, value, "fmi2SetBoolean");
#endif
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    return no_variable(comp, vr, nvr, value, "fmi2SetString");
}

/* ---- unsupported capabilities (declared false in modelDescription.xml) ------------------ */
static fmi2Status unsupported(fmi2Component comp, const char *fn)
{
    fmu_instance *c = checked(comp);
    char msg[128];
    strcpy(msg, fn);
    strcat(msg, ": not supported by this FMU");
    logmsg(c, fmi2Error, "logStatusError", msg);
    return fmi2Error;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    (void)s;
    return unsupported(c, "fmi2GetFMUstate");
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s)
{
    (void)s;
    return unsupported(c, "fmi2SetFMUstate");
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    (void)s;
    return unsupported(c, "fmi2FreeFMUstate");
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size)
{
    (void)s; (void)size;
    return unsupported(c, "fmi2SerializedFMUstateSize");
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size)
{
    (void)s; (void)b; (void)size;
    return unsupported(c, "fmi2SerializeFMUstate");
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size,
                                   fmi2FMUstate *s)
{
    (void)b; (void)size; (void)s;
    return unsupported(c, "fmi2DeSerializeFMUstate");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vu[],
                                        size_t nu, const fmi2ValueReference vk[], size_t nk,
                                        const fmi2Real dvk[], fmi2Real dvu[])
{
    (void)vu; (void)nu; (void)vk; (void)nk; (void)dvk; (void)dvu;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    return unsupported(c, "fmi2CancelStep");   /* doStep never returns fmi2Pending */
}

/* ---- the step ---------------------------------------------------------------------------- */
static int all_finite(const fmi2Real *v, int n)
{
    for (int i = 0; i < n; ++i)
        if (!isfinite(v[i])) return 0;
    return 1;
}

/* hand changed x_ref/u_ref inputs to the C (held over the window, as Python's (nx,) / (nu,)
 * references); fmi2Warning and the old references kept when the C refuses them */
static fmi2Status apply_references(fmu_instance *c)
{
#if RTM_FMU_REF
    static real xr[RTM_FMU_DIM(RTM_FMU_NXREF_TRAJ)];
    static real ur[RTM_FMU_DIM(RTM_FMU_NUREF_TRAJ)];
    const fmi2Real *in = &c->r[RTM_FMU_VR_X_REF];
    int changed = 0;
    for (int i = 0; i < RTM_FMU_NREF; ++i)
        if (in[i] != c->ref_applied[i]) changed = 1;
    if (!changed) return fmi2OK;
    for (int j = 0; j <= RTM_FMU_NC; ++j)
        for (int i = 0; i < RTM_FMU_N_X_REF; ++i) xr[j * RTM_FMU_NX + i] = (real)in[i];
    for (int j = 0; j < RTM_FMU_NC; ++j)
        for (int i = 0; i < RTM_FMU_N_U_REF; ++i)
            ur[j * RTM_FMU_NU + i] = (real)in[RTM_FMU_N_X_REF + i];
    if (!all_finite(in, RTM_FMU_NREF) || CTRL(set_reference)(xr, ur) != 0) {
        logmsg(c, fmi2Warning, "logStatusWarning", "fmi2DoStep: x_ref/u_ref refused by the "
               "controller (non-finite, x_ref outside the state bounds on a weighted state, or "
               "u_ref outside the input bounds): the previous references are kept");
        return fmi2Warning;
    }
    for (int i = 0; i < RTM_FMU_NREF; ++i) c->ref_applied[i] = in[i];
#else
    (void)c;
#endif
    return fmi2OK;
}

/* known parameters p_k (inputs p[1..n_p]), handed to the C every step */
static fmi2Status apply_parameters(fmu_instance *c)
{
    real p[RTM_FMU_DIM(RTM_FMU_NP)];
    if (RTM_FMU_NP == 0) return fmi2OK;
    to_real(p, &c->r[RTM_FMU_VR_P], RTM_FMU_NP);
    if (!all_finite(&c->r[RTM_FMU_VR_P], RTM_FMU_NP) || CTRL(set_parameter)(p) != 0) {
        logmsg(c, fmi2Warning, "logStatusWarning",
               "fmi2DoStep: non-finite p refused: the previous p_k is kept");
        return fmi2Warning;
    }
    return fmi2OK;
}

/* the message of a doStep refused for its inputs (nothing done), else NULL */
static const char *refused_inputs(const fmu_instance *c)
{
#if RTM_FMU_KIND == RTM_FMU_KIND_MPC
    if (!all_finite(&c->r[RTM_FMU_VR_X], RTM_FMU_N_X))
        return "fmi2DoStep: x must be finite (state feedback needs the whole state); nothing done";
#elif RTM_FMU_KIND == RTM_FMU_KIND_ESTIMATOR
    if (!all_finite(&c->r[RTM_FMU_VR_U_APPLIED], RTM_FMU_N_U_APPLIED))
        return "fmi2DoStep: u_applied must be finite; nothing done";
#else
    if (c->use_u_applied && !all_finite(&c->r[RTM_FMU_VR_U_APPLIED], RTM_FMU_N_U_APPLIED))
        return "fmi2DoStep: u_applied must be finite (use_u_applied is true); nothing done";
#endif
    return NULL;
}

/* one step of the controller of RTM_FMU_KIND on the inputs; its status */
static int controller_step(const fmu_instance *c)
{
    real in[RTM_FMU_DIM(RTM_FMU_NX > RTM_FMU_NY ? RTM_FMU_NX : RTM_FMU_NY)];
    real ua[RTM_FMU_DIM(RTM_FMU_NU)], out[RTM_FMU_DIM(RTM_FMU_NX > RTM_FMU_NU ? RTM_FMU_NX
                                                                              : RTM_FMU_NU)];
    to_real(ua, &c->r[RTM_FMU_VR_U_APPLIED], RTM_FMU_N_U_APPLIED);
#if RTM_FMU_KIND == RTM_FMU_KIND_MPC
    (void)ua;
    to_real(in, &c->r[RTM_FMU_VR_X], RTM_FMU_N_X);
    return CTRL(step_state)(in, out);
#else
    to_real(in, &c->r[RTM_FMU_VR_Y], RTM_FMU_N_Y);       /* NaN/Inf: missing, as the C step */
#if RTM_FMU_KIND == RTM_FMU_KIND_ESTIMATOR
    return CTRL(estimate)(in, RTM_FMU_N_U_APPLIED ? ua : NULL, out);   /* always u_applied */
#else
    return CTRL(step_applied)(in, c->use_u_applied ? ua : NULL, out);
#endif
#endif
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    fmu_instance *c = checked(comp);
    const char *refused;
    fmi2Status st = fmi2OK, s2;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!c) return fmi2Error;
    if (c->mode != MODE_STEP) return wrong_mode(c, "fmi2DoStep");
    if (!(fabs(communicationStepSize - RTM_FMU_TS) <= RTM_FMU_TS_RTOL * RTM_FMU_TS)) {
        logmsg(c, fmi2Error, "logStatusError", "fmi2DoStep: the communication step size must "
               "be the controller's sample time (DefaultExperiment stepSize); nothing done");
        return fmi2Error;
    }
    refused = refused_inputs(c);
    if (refused) {
        logmsg(c, fmi2Error, "logStatusError", refused);
        return fmi2Error;
    }
    st = apply_references(c);
    s2 = apply_parameters(c);
    if (s2 > st) st = s2;
    if (controller_step(c) == 2) {                                   /* BAD_ARGUMENT */
        logmsg(c, fmi2Error, "logStatusError", "fmi2DoStep: the controller refused the step");
        return fmi2Error;
    }
    read_outputs(c);
    if (c->faults && c->logging)
        logmsg(c, fmi2OK, "logFaults", CTRL(status_message)(c->status));
    c->last_time = currentCommunicationPoint + communicationStepSize;
    return st;
}

/* ---- status inquiry (doStep is synchronous: never pending, never terminating) ---------- */
static fmu_instance *inquiry(fmi2Component comp, const void *value, int known_kind)
{
    return (value && known_kind) ? checked(comp) : NULL;
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value)
{
    if (!inquiry(comp, value, s == fmi2DoStepStatus)) return fmi2Discard;
    *value = fmi2OK;
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value)
{
    fmu_instance *c = inquiry(comp, value, s == fmi2LastSuccessfulTime);
    if (!c) return fmi2Discard;
    *value = c->last_time;
    return fmi2OK;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value)
{
    if (!inquiry(comp, value, s == fmi2Terminated)) return fmi2Discard;
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)comp; (void)s; (void)value;
    return fmi2Discard;             /* no Integer status in co-simulation */
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value)
{
    (void)comp; (void)s; (void)value;
    return fmi2Discard;             /* fmi2PendingStatus: never pending */
}
