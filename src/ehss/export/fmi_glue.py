"""The FMI 2.0 interface in C around the exported controller and plant (docs/export.md).

This is glue only (instances, value references, the FMI calling sequence); the numerics are
the generated sources it calls. ``COMMON`` is shared by both FMUs; ``CONTROLLER`` adds
co-simulation, ``PLANT`` model exchange. The placeholders in braces are filled by
:mod:`ehss.export.fmu`.
"""

from __future__ import annotations

__all__ = ["COMMON", "CONTROLLER", "PLANT"]

COMMON = r"""
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

static void *inst_alloc(const fmi2CallbackFunctions *cb, size_t n)
{
    if (cb != NULL && cb->allocateMemory != NULL) return cb->allocateMemory(n, 1);
    return calloc(n, 1);
}

static void inst_free(const fmi2CallbackFunctions *cb, void *p)
{
    if (cb != NULL && cb->freeMemory != NULL) cb->freeMemory(p);
    else free(p);
}

#define LOG_ERROR(inst, msg) do { \
    if ((inst)->cb.logger != NULL) \
        (inst)->cb.logger((inst)->cb.componentEnvironment, (inst)->name, fmi2Error, "error", \
                          "%s", msg); \
} while (0)

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[])
{
    (void)c; (void)on; (void)n; (void)cat;
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Integer v[])
{
    (void)c; (void)vr; (void)v;
    return n == 0 ? fmi2OK : fmi2Error;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer v[])
{
    (void)c; (void)vr; (void)v;
    return n == 0 ? fmi2OK : fmi2Error;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Boolean v[])
{
    (void)c; (void)vr; (void)v;
    return n == 0 ? fmi2OK : fmi2Error;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Boolean v[])
{
    (void)c; (void)vr; (void)v;
    return n == 0 ? fmi2OK : fmi2Error;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String v[])
{
    (void)c; (void)vr; (void)v;
    return n == 0 ? fmi2OK : fmi2Error;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String v[])
{
    (void)c; (void)vr; (void)v;
    return n == 0 ? fmi2OK : fmi2Error;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    (void)c; (void)s;
    return fmi2Error;
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n)
{
    (void)c; (void)s; (void)n;
    return fmi2Error;
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
{
    (void)c; (void)s; (void)b; (void)n;
    return fmi2Error;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                   fmi2FMUstate *s)
{
    (void)c; (void)b; (void)n; (void)s;
    return fmi2Error;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[])
{
    (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return fmi2Error;
}
"""

# The controller as a co-simulation FMU. Value references: 0..7 the inputs (position,
# velocity, pressure, acceleration, r, r1, r2, r3), 8 the output u. u at a sample instant
# is computed from the inputs set there: when u is read after the inputs were set (direct
# feedthrough, the loop of ehss), or at the doStep that leaves the instant; it is held
# until the next instant.
CONTROLLER = r"""
#include "{header}"

#define N_IN 8
#define VR_U 8
#define PERIOD {period_macro}

typedef struct {{
    fmi2CallbackFunctions cb;
    char name[128];
    {prefix}_state s;
    double in[N_IN];
    double u;
    int stepped;      /* the law ran at this sample instant */
    int fresh;        /* an input was set since the last doStep */
    double time;
}} Instance;

static void take_sample(Instance *m)
{{
    m->u = (double){prefix}_step(&m->s, m->in[0], m->in[1], m->in[2], m->in[3],
                                  m->in[4], m->in[5], m->in[6], m->in[7]);
    m->stepped = 1;
}}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String location, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean logging)
{{
    Instance *m;
    (void)location; (void)visible; (void)logging;
    if (type != fmi2CoSimulation || guid == NULL || strcmp(guid, "{guid}") != 0) return NULL;
    m = (Instance *)inst_alloc(cb, sizeof(Instance));
    if (m == NULL) return NULL;
    memset(m, 0, sizeof(Instance));
    if (cb != NULL) m->cb = *cb;
    strncpy(m->name, name != NULL ? name : "", sizeof(m->name) - 1);
    {prefix}_init(&m->s);
    return m;
}}

void fmi2FreeInstance(fmi2Component c)
{{
    Instance *m = (Instance *)c;
    if (m != NULL) {{
        fmi2CallbackFunctions cb = m->cb;
        inst_free(&cb, m);
    }}
}}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol,
                               fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop)
{{
    Instance *m = (Instance *)c;
    (void)tol_defined; (void)tol; (void)stop_defined; (void)stop;
    m->time = start;
    return fmi2OK;
}}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {{ (void)c; return fmi2OK; }}
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {{ (void)c; return fmi2OK; }}
fmi2Status fmi2Terminate(fmi2Component c) {{ (void)c; return fmi2OK; }}

fmi2Status fmi2Reset(fmi2Component c)
{{
    Instance *m = (Instance *)c;
    {prefix}_reset(&m->s);
    memset(m->in, 0, sizeof(m->in));
    m->u = 0.0;
    m->stepped = 0;
    m->fresh = 0;
    m->time = 0.0;
    return fmi2OK;
}}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{{
    Instance *m = (Instance *)c;
    size_t i;
    for (i = 0; i < n; i++) {{
        if (vr[i] < N_IN) v[i] = m->in[vr[i]];
        else if (vr[i] == VR_U) {{
            if (!m->stepped && m->fresh) take_sample(m);
            v[i] = m->u;
        }} else return fmi2Error;
    }}
    return fmi2OK;
}}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[])
{{
    Instance *m = (Instance *)c;
    size_t i;
    for (i = 0; i < n; i++) {{
        if (vr[i] >= N_IN) {{
            LOG_ERROR(m, "only the inputs can be set");
            return fmi2Error;
        }}
        m->in[vr[i]] = v[i];
        m->fresh = 1;
    }}
    return fmi2OK;
}}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[])
{{
    (void)c; (void)vr; (void)order; (void)v;
    return n == 0 ? fmi2OK : fmi2Error;
}}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[])
{{
    (void)c; (void)vr; (void)order; (void)v;
    return n == 0 ? fmi2OK : fmi2Error;
}}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior)
{{
    Instance *m = (Instance *)c;
    (void)no_prior;
    /* the law runs once per sample period: the communication step is that period */
    if (h < PERIOD * (1.0 - 1e-9) || h > PERIOD * (1.0 + 1e-9)) {{
        LOG_ERROR(m, "the communication step must equal the sample period");
        return fmi2Error;
    }}
    if (!m->stepped) take_sample(m);
    m->time = t + h;
    m->stepped = 0;
    m->fresh = 0;
    return fmi2OK;
}}

fmi2Status fmi2CancelStep(fmi2Component c) {{ (void)c; return fmi2Error; }}
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v)
{{
    (void)c; (void)k; (void)v;
    return fmi2Discard;
}}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
{{
    Instance *m = (Instance *)c;
    if (k != fmi2LastSuccessfulTime) return fmi2Discard;
    *v = m->time;
    return fmi2OK;
}}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v)
{{
    (void)c; (void)k; (void)v;
    return fmi2Discard;
}}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)
{{
    (void)c; (void)k; (void)v;
    return fmi2Discard;
}}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v)
{{
    (void)c; (void)k; (void)v;
    return fmi2Discard;
}}
"""

# The plant as a model-exchange FMU. Value references: 0 .. N_X - 1 the states, N_X ..
# 2 N_X - 1 their derivatives, 2 N_X the input u, 2 N_X + 1 .. 2 N_X + 4 the outputs
# (position, velocity, pressure, acceleration), 100 + slot the parameters (slots of the
# plant's parameter vector).
PLANT = r"""
#include "{header}"

#define N_X {n_x}
#define VR_U (2 * N_X)
#define VR_Y (2 * N_X + 1)
#define N_Y 4
#define VR_PAR 100

typedef struct {{
    fmi2CallbackFunctions cb;
    char name[128];
    double x[N_X];
    double p[{n_params}];
    double u;
    double time;
}} Instance;

static const double X0[N_X] = {{ {x0} }};
static const double NOMINAL[N_X] = {{ {nominal} }};

static void start_values(Instance *m)
{{
    int i;
    for (i = 0; i < {n_params}; i++) m->p[i] = {prefix}_defaults[i];
    for (i = 0; i < N_X; i++) m->x[i] = X0[i];
    m->u = 0.0;
    m->time = 0.0;
}}

static int is_parameter(fmi2ValueReference vr)
{{
    static const int slots[] = {{ {slots} }};
    size_t i;
    for (i = 0; i < sizeof(slots) / sizeof(slots[0]); i++)
        if (vr == (fmi2ValueReference)(VR_PAR + slots[i])) return 1;
    return 0;
}}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String location, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean logging)
{{
    Instance *m;
    (void)location; (void)visible; (void)logging;
    if (type != fmi2ModelExchange || guid == NULL || strcmp(guid, "{guid}") != 0) return NULL;
    m = (Instance *)inst_alloc(cb, sizeof(Instance));
    if (m == NULL) return NULL;
    memset(m, 0, sizeof(Instance));
    if (cb != NULL) m->cb = *cb;
    strncpy(m->name, name != NULL ? name : "", sizeof(m->name) - 1);
    start_values(m);
    return m;
}}

void fmi2FreeInstance(fmi2Component c)
{{
    Instance *m = (Instance *)c;
    if (m != NULL) {{
        fmi2CallbackFunctions cb = m->cb;
        inst_free(&cb, m);
    }}
}}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol,
                               fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop)
{{
    Instance *m = (Instance *)c;
    (void)tol_defined; (void)tol; (void)stop_defined; (void)stop;
    m->time = start;
    return fmi2OK;
}}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {{ (void)c; return fmi2OK; }}
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {{ (void)c; return fmi2OK; }}
fmi2Status fmi2Terminate(fmi2Component c) {{ (void)c; return fmi2OK; }}
fmi2Status fmi2Reset(fmi2Component c) {{ start_values((Instance *)c); return fmi2OK; }}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{{
    Instance *m = (Instance *)c;
    double dx[N_X], y[N_Y];
    size_t i;
    {prefix}_rhs(m->time, m->x, m->u, m->p, dx);
    {prefix}_outputs(m->time, m->x, m->u, m->p, y);
    for (i = 0; i < n; i++) {{
        fmi2ValueReference r = vr[i];
        if (r < N_X) v[i] = m->x[r];
        else if (r < 2 * N_X) v[i] = dx[r - N_X];
        else if (r == VR_U) v[i] = m->u;
        else if (r < VR_Y + N_Y) v[i] = y[r - VR_Y];
        else if (is_parameter(r)) v[i] = m->p[r - VR_PAR];
        else return fmi2Error;
    }}
    return fmi2OK;
}}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[])
{{
    Instance *m = (Instance *)c;
    size_t i;
    for (i = 0; i < n; i++) {{
        fmi2ValueReference r = vr[i];
        if (r < N_X) m->x[r] = v[i];
        else if (r == VR_U) m->u = v[i];
        else if (is_parameter(r)) m->p[r - VR_PAR] = v[i];
        else {{
            LOG_ERROR(m, "this variable cannot be set");
            return fmi2Error;
        }}
    }}
    return fmi2OK;
}}

fmi2Status fmi2EnterEventMode(fmi2Component c) {{ (void)c; return fmi2OK; }}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info)
{{
    (void)c;
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return fmi2OK;
}}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {{ (void)c; return fmi2OK; }}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean no_prior,
                                       fmi2Boolean *enter_event, fmi2Boolean *terminate)
{{
    (void)c; (void)no_prior;
    *enter_event = fmi2False;
    *terminate = fmi2False;
    return fmi2OK;
}}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) {{ ((Instance *)c)->time = t; return fmi2OK; }}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t n)
{{
    Instance *m = (Instance *)c;
    size_t i;
    if (n != N_X) return fmi2Error;
    for (i = 0; i < n; i++) m->x[i] = x[i];
    return fmi2OK;
}}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t n)
{{
    Instance *m = (Instance *)c;
    if (n != N_X) return fmi2Error;
    {prefix}_rhs(m->time, m->x, m->u, m->p, dx);
    return fmi2OK;
}}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t n)
{{
    (void)c; (void)z;
    return n == 0 ? fmi2OK : fmi2Error;
}}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t n)
{{
    Instance *m = (Instance *)c;
    size_t i;
    if (n != N_X) return fmi2Error;
    for (i = 0; i < n; i++) x[i] = m->x[i];
    return fmi2OK;
}}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t n)
{{
    size_t i;
    (void)c;
    if (n != N_X) return fmi2Error;
    for (i = 0; i < n; i++) x[i] = NOMINAL[i];
    return fmi2OK;
}}
"""
