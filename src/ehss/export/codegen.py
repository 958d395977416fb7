"""C99 sources of a controller's digital loop and of a plant, from the package's own source.

:func:`controller_sources` writes ``<prefix>.h`` and ``<prefix>.c``: a state struct, init,
reset and step (one sample of :func:`ehss.export.loop.digital_step` bound to the
controller's ``law`` and ``project``), with the controller vector, the design model and the
initial states as constants, a unit in the comment of each. :func:`plant_sources` writes the
plant's right-hand side and measured signals (:func:`ehss.plant.plant_rhs`,
:func:`ehss.plant.acceleration_at`) for the model-exchange FMU. Both go through
:class:`~ehss.export.translate.Translator` (docs/export.md, section "One source").
"""

from __future__ import annotations

import math
import sys

import numpy as np

from .. import plant as _plant
from ..plant import N_PLANT, P_UMAX, Plant
from . import loop
from .translate import INT, PTR, REAL, Translator

__all__ = ["controller_sources", "plant_sources", "PLANT_SLOTS", "slot_names", "c_prefix"]

# Every slot of the plant vector (ehss.plant.Plant.to_vector): (name, unit, meaning).
# The sensor slots and the valve branch are not the plant's dynamics (the sampled loop's
# measurement, an integrator's switch): the FMU leaves them out.
PLANT_SLOTS = {
    "P_B": ("bulk_modulus", "Pa", "bulk modulus B"),
    "P_VT": ("total_volume", "m3", "total volume V_t of both chambers"),
    "P_S": ("piston_area", "m2", "net piston area S"),
    "P_M": ("mass", "kg", "load and piston mass m_t"),
    "P_B0": ("damping", "kg/s", "nominal viscous friction b0"),
    "P_K": ("valve_gain", "m3/(s.A.Pa(1/2))", "valve flow gain k"),
    "P_ALPHA": ("leakage", "m3/(s.Pa)", "leakage coefficient alpha"),
    "P_GAMMA": ("leakage_gain", "1/A", "leakage gain gamma"),
    "P_PD": ("pressure_difference", "Pa", "P_d = P_s - P_r"),
    "P_THETA": ("theta0", "N/m", "stiffness coefficient of 1"),
    "P_THETA+1": ("theta1", "N/m3", "stiffness coefficient of xi1^2"),
    "P_THETA+2": ("theta2", "N.s2/m3", "stiffness coefficient of xi2^2"),
    "P_THETA+3": ("theta3", "N/(m.Pa2)", "stiffness coefficient of xi3^2"),
    "P_FC": ("friction_offset", "kg/s", "friction perturbation offset c"),
    "P_FA": ("friction_amplitude", "kg/s", "friction perturbation amplitude a"),
    "P_FV": ("friction_velocity", "m/s", "friction velocity scale v"),
    "P_D0": ("disturbance_offset", "m/s", "constant part of d(t)"),
    "P_DAMP": ("disturbance_amplitude", "m/s", "sine amplitude of d(t)"),
    "P_DW": ("disturbance_omega", "rad/s", "sine frequency of d(t)"),
    "P_DPH": ("disturbance_phase", "rad", "sine phase of d(t)"),
    "P_PLAM": ("laminar_pressure", "Pa", "laminar-transition pressure of the orifice law"),
    "P_UMAX": ("current_limit", "A", "valve current limit (INF = none)"),
    "P_MAMP": ("mass_amplitude", "1", "relative amplitude of m_t(t)"),
    "P_MW": ("mass_omega", "rad/s", "frequency of m_t(t)"),
    "P_MPH": ("mass_phase", "rad", "phase of m_t(t)"),
    "P_PSDROP": ("supply_drop", "Pa", "depth of the supply-pressure dip"),
    "P_PST0": ("drop_start", "s", "start of the dip"),
    "P_PSDUR": ("drop_duration", "s", "duration of the dip"),
    "P_PSDRIFT": ("supply_drift", "Pa/s", "supply-pressure drift"),
    "P_DSTEP": ("disturbance_step", "m/s", "step added to d(t)"),
    "P_DSTEPT": ("disturbance_step_time", "s", "time of the step"),
    "P_DNOISE": ("noise_amplitude", "m/s", "bound of the piecewise-constant noise of d(t)"),
    "P_DNHOLD": ("noise_hold", "s", "hold interval of the noise"),
    "P_DNSEED": ("noise_seed", "1", "seed of the noise"),
}
_NOT_DYNAMICS = ("P_SNX", "P_SNV", "P_SNP", "P_SNA", "P_SQX", "P_SDELAY", "P_SSEED", "P_UMODE")

_HELPERS = """\
/* numba's max(a, b) and min(a, b): the second argument where it compares greater (less) */
static inline {r} ehss_max({r} a, {r} b) {{ return b > a ? b : a; }}
static inline {r} ehss_min({r} a, {r} b) {{ return b < a ? b : a; }}
"""


def c_prefix(name: str) -> str:
    """A C identifier prefix from a controller or plant name ("adaptive-robust" ->
    "ehss_adaptive_robust")."""
    return "ehss_" + "".join(c if c.isalnum() else "_" for c in name)


def slot_names(module, n: int, family: str) -> list[str]:
    """The name of each slot of a flat vector of length ``n`` from the integer constants of
    ``module`` that start with ``family`` (a block of entries is "NAME+i")."""
    named = {}
    for k, v in vars(module).items():
        if k.startswith(family) and isinstance(v, int) and not isinstance(v, bool) \
                and 0 <= v < n:  # fmt: skip
            named.setdefault(v, k)
    out = []
    for i in range(n):
        if i in named:
            out.append(named[i])
            continue
        below = [j for j in named if j < i]
        out.append(f"{named[max(below)]}+{i - max(below)}" if below else f"slot {i}")
    return out


def _family(module) -> str:
    for k, v in vars(module).items():
        if k.endswith("_CODE") and v == 0:
            return k[: -len("CODE")]
    raise ValueError(f"{module.__name__} names no *_CODE slot")


def _controller_units(controller) -> dict[int, str]:
    """Slot -> 'name [unit]' of the gains and tunable settings."""
    out = {}
    gt = controller.gains_type
    for name, slot, unit in zip(gt.NAMES, controller.gain_slots, gt.UNITS, strict=True):
        out[slot] = f"gain {name} [{unit}]"
    for name, (slot, _b, _s, unit) in controller.SETTING_SLOTS.items():
        out[slot] = f"setting {name} [{unit}]"
    return out


def _plant_label(name: str) -> str:
    if name in PLANT_SLOTS:
        n, unit, what = PLANT_SLOTS[name]
        return f"{n} [{unit}]: {what}"
    return f"{name} (not read by the law)"


def _array(tr, cname, values, labels, storage="static const ") -> list[str]:
    q = storage
    lines = [f"{q}{tr.real} {cname}[{len(values)}] = {{"]
    for i, (v, lab) in enumerate(zip(values, labels, strict=True)):
        lines.append(f"    {tr.literal(float(v))},  /* [{i}] {lab} */")
    return lines + ["};"]


def controller_sources(controller, plant: Plant, real: str = "double",
                       prefix: str | None = None) -> tuple[str, str, str]:
    """(header name, header text, source text) of the controller's digital loop.

    ``plant`` gives the valve current limit and the start of the controller states
    (``controller.initial_state(plant)``); the sample period is ``controller.sample_period``.
    """
    T = controller.sample_period
    if T is None or not (math.isfinite(T) and T > 0):
        raise ValueError(f"sample_period must be a period > 0 [s], got {T!r}")
    mod = sys.modules[type(controller).__module__]
    prefix = prefix or c_prefix(controller.name)
    project = getattr(mod, "project", None) or loop.no_projection
    tr = Translator(real, bind={"law": mod.law, "project": project})
    step = tr.add(loop.digital_step, [REAL] * 5 + [PTR] * 3 + [REAL] * 4 + [PTR, REAL, INT],
                  cname=f"{prefix}_digital_step")  # fmt: skip
    del step
    cp = controller.to_vector()
    dp = controller.design_vector()
    dp[P_UMAX] = math.inf if plant.current_limit is None else float(plant.current_limit)
    z0 = np.asarray(controller.initial_state(plant), dtype=float)
    n = int(z0.size)
    units = _controller_units(controller)
    cnames = slot_names(mod, cp.size, _family(mod))
    clabels = [f"{nm}: {units[i]}" if i in units else nm for i, nm in enumerate(cnames)]
    dlabels = [_plant_label(nm) for nm in slot_names(_plant, N_PLANT, "P_")]
    zlabels = [f"{lab} at t = 0" for lab in controller.state_labels()]
    R = tr.real
    nz = max(n, 1)
    hname = f"{prefix}.h"
    guard = prefix.upper() + "_H"
    header = f"""\
/* {controller.title}: the digital controller of ehss, generated by `ehss export controller`.
 * Source: {mod.__name__}.law{' and .project' if project is not loop.no_projection else ''},
 * composed by ehss.export.loop.digital_step and translated to C99 by ehss.export.translate
 * (docs/export.md). Units SI: position [m], velocity [m/s], load pressure [Pa],
 * acceleration [m/s^2], reference r [m] and its derivatives [m/s, m/s^2, m/s^3], u [A].
 * No allocation; only sqrt, exp, fabs, copysign and the like from libm. */
#ifndef {guard}
#define {guard}

#include <stdint.h>

typedef {R} {prefix}_real;

#define {prefix.upper()}_SAMPLE_PERIOD {tr.literal(T)} /* [s] */
#define {prefix.upper()}_N_STATES {n}

typedef struct {{
    {R} z[{nz}];    /* controller states ({', '.join(controller.state_labels()) or 'none'}) */
    {R} zdot[{nz}]; /* their rates at the last sample */
    int64_t k;      /* samples taken */
}} {prefix}_state;

/* Set the states to their values at t = 0. */
void {prefix}_init({prefix}_state *s);
/* The same as init: back to t = 0. */
void {prefix}_reset({prefix}_state *s);
/* Set the controller states to z[0 .. N_STATES - 1] (a bumpless start, a test). */
void {prefix}_set_states({prefix}_state *s, const {R} *z);
/* One sample period: the valve current u [A] to hold until the next sample, from the
 * measured signals and the reference at this sample; advances the states. */
{R} {prefix}_step({prefix}_state *s, {R} position, {R} velocity, {R} pressure,
    {R} acceleration, {R} r, {R} r1, {R} r2, {R} r3);

#endif
"""
    z0_lines = _array(tr, "Z0", z0 if n else [0.0], zlabels if n else ["no states"])
    source = "\n".join([
        f"/* {controller.title}: generated by `ehss export controller`; see {hname}. */",
        "#include <math.h>",
        "#include <stdint.h>",
        f'#include "{hname}"',
        "",
        _HELPERS.format(r=R),
        f"/* controller vector of {type(controller).__name__} ({mod.__name__}) */",
        *_array(tr, "CP", cp, clabels),
        "",
        "/* design model the law assumes (ehss.plant.Plant.to_vector layout); slot "
        f"{P_UMAX} is the valve current limit */",
        *_array(tr, "DP", dp, dlabels),
        "",
        *z0_lines,
        "",
        tr.emit(),
        f"void {prefix}_init({prefix}_state *s)",
        "{",
        "    int i;",
        f"    for (i = 0; i < {nz}; i++) {{",
        "        s->z[i] = Z0[i];",
        f"        s->zdot[i] = {tr.literal(0.0)};",
        "    }",
        "    s->k = 0;",
        "}",
        "",
        f"void {prefix}_reset({prefix}_state *s)",
        "{",
        f"    {prefix}_init(s);",
        "}",
        "",
        f"void {prefix}_set_states({prefix}_state *s, const {R} *z)",
        "{",
        "    int i;",
        f"    for (i = 0; i < {n}; i++) {{",
        "        s->z[i] = z[i];",
        "    }",
        "}",
        "",
        f"{R} {prefix}_step({prefix}_state *s, {R} position, {R} velocity, {R} pressure,",
        f"    {R} acceleration, {R} r, {R} r1, {R} r2, {R} r3)",
        "{",
        "    /* t = k T as the kernel computes it (ehss.kernels.fixed.fixed_run) */",
        f"    {R} t = ({R})s->k * {prefix.upper()}_SAMPLE_PERIOD;",
        f"    {R} u = {prefix}_digital_step(t, position, velocity, pressure, acceleration, "
        f"s->z, CP, DP, r, r1, r2, r3, s->zdot, {prefix.upper()}_SAMPLE_PERIOD, {n});",
        "    s->k += 1;",
        "    return u;",
        "}",
        "",
    ])  # fmt: skip
    return hname, header, source


def plant_sources(plant: Plant, real: str = "double", prefix: str = "ehss_plant"):
    """(header name, header text, source text, parameter table) of the plant model: the
    rates ``{prefix}_rhs(t, x, u, p, out)`` (u limited to p's current limit, as the loop
    applies it) and the measured acceleration ``{prefix}_acceleration(t, x, p)``.

    The parameter table lists (slot, name, unit, meaning, value) of each slot the FMU
    exposes; the vector default is ``plant.to_vector()``.
    """
    tr = Translator(real)
    tr.add(_plant.saturate_current, [REAL, PTR])
    tr.add(_plant.plant_rhs, [REAL, PTR, REAL, PTR, PTR])
    tr.add(_plant.acceleration_at, [REAL, REAL, REAL, REAL, PTR])
    pv = plant.to_vector()
    names = slot_names(_plant, N_PLANT, "P_")
    table = []
    for i, nm in enumerate(names):
        if nm in _NOT_DYNAMICS:
            continue
        n, unit, what = PLANT_SLOTS[nm]
        table.append((i, n, unit, what, float(pv[i])))
    R = tr.real
    hname = f"{prefix}.h"
    header = f"""\
/* The electro-hydraulic servo plant of ehss (MyEq4), generated by ehss.export from
 * ehss.plant.plant_rhs and ehss.plant.acceleration_at (docs/export.md).
 * x = (xi1 [m], xi2 [m/s], xi3 [Pa]); u [A]; p the parameter vector of
 * ehss.plant.Plant.to_vector ({N_PLANT} slots). */
#ifndef {prefix.upper()}_H
#define {prefix.upper()}_H

#define {prefix.upper()}_N_PARAMS {N_PLANT}

/* x' into out[0..2] at time t [s] under the valve current u [A] (limited here). */
void {prefix}_rhs({R} t, const {R} *x, {R} u, const {R} *p, {R} *out);
/* the parameter vector of the exported plant */
extern const {R} {prefix}_defaults[{N_PLANT}];
/* the rod acceleration [m/s^2] the law measures */
{R} {prefix}_acceleration({R} t, const {R} *x, const {R} *p);

#endif
"""
    labels = [_plant_label(nm) if nm in PLANT_SLOTS else f"{nm} (unused here)" for nm in names]
    source = "\n".join([
        "/* The plant of ehss, generated by ehss.export; see the header. */",
        "#include <math.h>",
        "#include <stdint.h>",
        f'#include "{hname}"',
        "",
        _HELPERS.format(r=R),
        f"/* the defaults of the exported plant ({plant.load.name} load) */",
        *_array(tr, f"{prefix}_defaults", pv, labels, storage="const "),
        "",
        tr.emit(),
        f"void {prefix}_rhs({R} t, const {R} *x, {R} u, const {R} *p, {R} *out)",
        "{",
        "    plant_plant_rhs(t, x, plant_saturate_current(u, p), p, out);",
        "}",
        "",
        f"{R} {prefix}_acceleration({R} t, const {R} *x, const {R} *p)",
        "{",
        "    return plant_acceleration_at(t, x[0], x[1], x[2], p);",
        "}",
        "",
    ])  # fmt: skip
    return hname, header, source, table
