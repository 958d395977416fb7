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
from dataclasses import dataclass

import numpy as np

from .. import plant as _plant
from ..plant import N_PLANT, P_UMAX, Plant
from . import loop
from .translate import INT, PTR, REAL, Translator

__all__ = ["controller_sources", "plant_sources", "valve_cylinder_sources", "PlantC",
           "PLANT_SLOTS", "slot_names", "c_prefix"]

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
# Slots the exported rates do not read: the sensors (the loop's, not the plant's), the
# integrators' frozen branch, the plant seam's model code and tail size, and the spool
# (a plant with a spool is refused by plant_sources).
_NOT_DYNAMICS = ("P_SNX", "P_SNV", "P_SNP", "P_SNA", "P_SQX", "P_SDELAY", "P_SSEED", "P_UMODE",
                 "P_MODEL", "P_NTAIL", "P_SPW", "P_SPZ")  # fmt: skip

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
        "    /* t = k T as the kernel computes it (ehss.kernels.fixed.zoh_lanes) */",
        f"    {R} t = ({R})s->k * {prefix.upper()}_SAMPLE_PERIOD;",
        f"    {R} u = {prefix}_digital_step(t, position, velocity, pressure, acceleration, "
        f"s->z, CP, DP, r, r1, r2, r3, s->zdot, {prefix.upper()}_SAMPLE_PERIOD, {n});",
        "    s->k += 1;",
        "    return u;",
        "}",
        "",
    ])  # fmt: skip
    return hname, header, source


@dataclass(frozen=True)
class PlantC:
    """The generated C of a plant model and what its FMU needs: states (name, unit,
    meaning), their start and nominal values, the parameter table (slot, name, unit,
    meaning, value) and the length of the parameter vector."""

    prefix: str
    title: str
    hname: str
    header: str
    source: str
    states: tuple
    x0: tuple
    nominal: tuple
    table: tuple
    n_params: int


def _plant_c(tr, prefix, title, what, pv, labels, n_x, rhs_body, out_body) -> tuple[str, str]:
    R = tr.real
    hname = f"{prefix}.h"
    header = f"""\
/* {title}, generated by ehss.export from {what} (docs/export.md).
 * x: the states; u [A]; p the parameter vector ({len(pv)} slots, {prefix}_defaults). */
#ifndef {prefix.upper()}_H
#define {prefix.upper()}_H

#define {prefix.upper()}_N_STATES {n_x}
#define {prefix.upper()}_N_PARAMS {len(pv)}

/* the parameter vector of the exported plant */
extern const {R} {prefix}_defaults[{len(pv)}];
/* x' into out[0 .. N_STATES - 1] at time t [s] under the valve current u [A] */
void {prefix}_rhs({R} t, const {R} *x, {R} u, const {R} *p, {R} *out);
/* the measured position [m], velocity [m/s], load pressure [Pa], acceleration [m/s^2] */
void {prefix}_outputs({R} t, const {R} *x, {R} u, const {R} *p, {R} *y);

#endif
"""
    source = "\n".join([
        f"/* {title}, generated by ehss.export; see the header. */",
        "#include <math.h>",
        "#include <stdint.h>",
        f'#include "{hname}"',
        "",
        _HELPERS.format(r=R),
        *_array(tr, f"{prefix}_defaults", pv, labels, storage="const "),
        "",
        tr.emit(),
        f"void {prefix}_rhs({R} t, const {R} *x, {R} u, const {R} *p, {R} *out)",
        "{", *rhs_body, "}", "",
        f"void {prefix}_outputs({R} t, const {R} *x, {R} u, const {R} *p, {R} *y)",
        "{", *out_body, "}", "",
    ])  # fmt: skip
    return hname, header, source


def plant_sources(plant: Plant, real: str = "double", prefix: str = "ehss_plant") -> PlantC:
    """The paper's plant (its load model, disturbance and variation): the rates
    (:func:`ehss.plant.plant_rhs`, u limited to p's current limit as the loop applies it)
    and the measured signals (:func:`ehss.export.outputs.ehss_outputs`)."""
    from . import outputs

    if plant.spool is not None:
        raise ValueError(
            "plant.spool: a paper plant with spool dynamics cannot be exported (its rates "
            "are MyEq4's three states); export the valve-cylinder model with its spool instead"
        )
    tr = Translator(real)
    tr.add(outputs.ehss_rhs, [REAL, PTR, REAL, PTR, PTR])
    tr.add(outputs.ehss_outputs, [REAL, PTR, REAL, PTR, PTR])
    pv = plant.to_vector()
    names = slot_names(_plant, N_PLANT, "P_")
    table = tuple((i, *PLANT_SLOTS[nm], float(pv[i])) for i, nm in enumerate(names)
                  if nm not in _NOT_DYNAMICS)  # fmt: skip
    labels = [_plant_label(nm) if nm in PLANT_SLOTS else f"{nm} (unused here)" for nm in names]
    title = f"The electro-hydraulic servo plant of ehss (MyEq4), {plant.load.name} load"
    hname, header, source = _plant_c(
        tr, prefix, title, "ehss.plant.plant_rhs and ehss.export.outputs", pv, labels, 3,
        ["    outputs_ehss_rhs(t, x, u, p, out);"],
        ["    outputs_ehss_outputs(t, x, u, p, y);"],
    )  # fmt: skip
    states = (("xi1", "m", "rod position"), ("xi2", "m/s", "rod velocity"),
              ("xi3", "Pa", "load pressure"))  # fmt: skip
    return PlantC(prefix, title, hname, header, source, states, tuple(plant.x0),
                  (0.1, 0.1, 1e6), table, N_PLANT)  # fmt: skip


# (unit, meaning) of each slot of the valve-cylinder vector (ehss.plants.valve_cylinder)
VC_UNITS = {
    "ps": ("Pa", "supply pressure"), "pt": ("Pa", "tank pressure"),
    "aa": ("m2", "cap-side area A"), "ab": ("m2", "rod-side area B"),
    "stroke": ("m", "stroke"), "v0a": ("m3", "dead and hose volume of A"),
    "v0b": ("m3", "dead and hose volume of B"),
    "vol_mode": ("1", "0 position-dependent volumes, 1 frozen at mid-stroke"),
    "c_ip": ("m3/(s.Pa)", "cross-port leakage"), "c_epa": ("m3/(s.Pa)", "external leakage A"),
    "c_epb": ("m3/(s.Pa)", "external leakage B"),
    "kv": ("m3/(s.Pa(1/2))", "land flow coefficient"), "i_rated": ("A", "rated current"),
    "overlap": ("1", "spool overlap, fraction of the rated opening"),
    "k_leak": ("m3/(s.Pa(1/2))", "internal leakage coefficient of a land"),
    "p_lam": ("Pa", "laminar-transition pressure"),
    "spool": ("1", "0 none, 1 first-order, 2 second-order spool"),
    "tau": ("s", "spool time constant"), "omega": ("rad/s", "spool natural frequency"),
    "zeta": ("1", "spool damping ratio"), "beta": ("Pa", "bulk modulus of the oil"),
    "air": ("1", "entrained air fraction at atmospheric pressure"),
    "poly": ("1", "polytropic index of the air"),
    "p_floor": ("Pa", "cavitation floor (gauge)"), "p_relief": ("Pa", "relief pressure"),
    "k_relief": ("m3/(s.Pa)", "relief valve gain"),
    "fric": ("1", "0 Stribeck, 1 LuGre friction"), "f_visc": ("N.s/m", "viscous friction"),
    "f_coul": ("N", "Coulomb friction"), "f_stri": ("N", "Stribeck (static) friction"),
    "v_stri": ("m/s", "Stribeck velocity"), "v_smooth": ("m/s", "smoothing velocity"),
    "sigma0": ("N/m", "LuGre bristle stiffness"), "sigma1": ("N.s/m", "LuGre bristle damping"),
    "k_stop": ("N/m", "end-stop stiffness"), "c_stop": ("N.s/m", "end-stop damping"),
    "mass": ("kg", "moving mass"), "k_spring": ("N/m", "load spring"),
    "x_spring": ("m", "spring's neutral position"), "f_ext": ("N", "external force"),
}  # fmt: skip


def valve_cylinder_sources(vc, real: str = "double",
                           prefix: str = "ehss_plant_valve_cylinder") -> PlantC:
    """The valve-cylinder axis (:class:`ehss.plants.valve_cylinder.ValveCylinder`): the
    rates of :func:`ehss.plants.valve_cylinder.vc_rhs` and the measured signals of
    :func:`ehss.export.outputs.vc_outputs` (position from the start position)."""
    from ..plants import valve_cylinder as vcm
    from . import outputs

    tr = Translator(real)
    tr.add(vcm.vc_rhs, [REAL, PTR, REAL, PTR, PTR, PTR])
    tr.add(outputs.vc_outputs, [REAL, PTR, REAL, PTR, PTR, PTR, PTR])
    x0 = np.asarray(vc.initial_state(), dtype=float)
    n = int(x0.size)
    pv = np.concatenate([vc.to_vector(), [float(x0[0])]])
    slots = (*vcm._SLOTS, "x_start")
    units = {**VC_UNITS, "x_start": ("m", "start position the position output is from")}
    table = tuple((i, nm, *units[nm], float(pv[i])) for i, nm in enumerate(slots))
    labels = [f"{nm} [{units[nm][0]}]: {units[nm][1]}" for nm in slots]
    title = "The valve-cylinder axis of ehss (docs/plants.md)"
    S = outputs.VC_SCRATCH
    hname, header, source = _plant_c(
        tr, prefix, title, "ehss.plants.valve_cylinder.vc_rhs and ehss.export.outputs", pv,
        labels, n,
        [f"    {tr.real} f[{S}];", "    valve_cylinder_vc_rhs(t, x, u, p, f, out);"],
        [f"    {tr.real} f[{S}], dx[{n}];", "    outputs_vc_outputs(t, x, u, p, f, dx, y);"],
    )  # fmt: skip
    meaning = {"x": ("m", "piston position from the retracted end"),
               "v": ("m/s", "piston velocity"), "p_a": ("Pa", "pressure of chamber A"),
               "p_b": ("Pa", "pressure of chamber B"), "s": ("1", "spool position"),
               "s_dot": ("1/s", "spool velocity"), "z": ("m", "LuGre bristle deflection")}
    states = tuple((lab, *meaning[lab]) for lab in vc.state_labels)
    nominal = {"x": 0.1, "v": 0.1, "p_a": 1e6, "p_b": 1e6, "s": 1.0, "s_dot": 100.0,
               "z": 1e-5}  # fmt: skip
    return PlantC(prefix, title, hname, header, source, states, tuple(float(v) for v in x0),
                  tuple(nominal[lab] for lab in vc.state_labels), table, len(pv))  # fmt: skip
