"""FMI 2.0 FMUs of a controller (co-simulation) and of a plant (model exchange).

Each FMU holds ``modelDescription.xml``, the C sources (``sources/``: the generated
numerics of :mod:`ehss.export.codegen` and the FMI glue of :mod:`ehss.export.fmi_glue`)
and ``binaries/linux64/<modelIdentifier>.so``, built at export time with the system C
compiler against the FMI 2.0 headers that FMPy ships (docs/export.md, "FMUs").
"""

from __future__ import annotations

import hashlib
import shutil
import tempfile
import zipfile
from pathlib import Path
from xml.sax.saxutils import escape

from .. import __version__
from .build import CFLAGS, compile_shared
from .codegen import c_prefix, controller_sources, plant_sources
from .fmi_glue import COMMON, CONTROLLER, PLANT

__all__ = ["fmi2_headers", "controller_fmu", "plant_fmu", "FMIHeadersMissing",
           "CONTROLLER_INPUTS", "PLANT_OUTPUTS"]  # fmt: skip

# (name, unit, meaning) of the controller FMU's inputs, value references 0..7
CONTROLLER_INPUTS = (
    ("position", "m", "measured rod position xi1"),
    ("velocity", "m/s", "measured rod velocity xi2"),
    ("pressure", "Pa", "measured load pressure xi3"),
    ("acceleration", "m/s2", "measured rod acceleration"),
    ("r", "m", "reference position"),
    ("r1", "m/s", "first derivative of the reference"),
    ("r2", "m/s2", "second derivative of the reference"),
    ("r3", "m/s3", "third derivative of the reference"),
)
# (name, unit, meaning) of the plant FMU's outputs, value references 7..10
PLANT_OUTPUTS = (
    ("position", "m", "rod position xi1"),
    ("velocity", "m/s", "rod velocity xi2"),
    ("pressure", "Pa", "load pressure xi3"),
    ("acceleration", "m/s2", "rod acceleration"),
)


class FMIHeadersMissing(RuntimeError):
    """The FMI 2.0 headers (shipped with FMPy, the ehss[fmi] extra) are not installed."""


def fmi2_headers() -> Path:
    """The folder with fmi2Functions.h: FMPy's ``c-code``."""
    try:
        import fmpy
    except ImportError:
        raise FMIHeadersMissing(
            "building an FMU needs the FMI 2.0 headers that FMPy ships: pip install 'ehss[fmi]'"
        ) from None
    path = Path(fmpy.__file__).parent / "c-code"
    if not (path / "fmi2Functions.h").exists():
        raise FMIHeadersMissing(f"fmi2Functions.h not found in {path}")
    return path


def _guid(*texts: str) -> str:
    h = hashlib.sha256("\n".join(texts).encode()).hexdigest()
    return "{" + f"{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}" + "}"


def _real(v: float) -> str:
    return "INF" if v == float("inf") else ("-INF" if v == float("-inf") else repr(float(v)))


def _var(name, vr, causality, variability, desc, unit, start=None, initial=None,
         derivative=None) -> str:  # fmt: skip
    attrs = f'name="{escape(name)}" valueReference="{vr}" causality="{causality}" ' \
            f'variability="{variability}"'  # fmt: skip
    if initial:
        attrs += f' initial="{initial}"'
    attrs += f' description="{escape(desc)}"'
    real = f'unit="{escape(unit)}"'
    if start is not None:
        real += f' start="{_real(start)}"'
    if derivative is not None:
        real += f' derivative="{derivative}"'
    return f"    <ScalarVariable {attrs}>\n      <Real {real}/>\n    </ScalarVariable>"


def _description(model_name, ident, guid, desc, kind_xml, units, variables, structure,
                 experiment) -> str:  # fmt: skip
    unit_xml = "\n".join(f'    <Unit name="{escape(u)}"/>' for u in sorted(set(units)))
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{escape(model_name)}" guid="{guid}"
  description="{escape(desc)}" generationTool="ehss {__version__}"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  {kind_xml.format(ident=ident)}
  <UnitDefinitions>
{unit_xml}
  </UnitDefinitions>
  {experiment}
  <ModelVariables>
{chr(10).join(variables)}
  </ModelVariables>
  <ModelStructure>
{structure}
  </ModelStructure>
</fmiModelDescription>
"""


def _package(out: Path, ident: str, xml: str, sources: dict[str, str]) -> Path:
    """Write the sources, compile the binary, zip everything into ``out``."""
    out = Path(out)
    with tempfile.TemporaryDirectory(prefix="ehss-fmu-") as tmp:
        root = Path(tmp)
        src = root / "sources"
        src.mkdir()
        for name, text in sources.items():
            (src / name).write_text(text)
        binaries = root / "binaries" / "linux64"
        binaries.mkdir(parents=True)
        c_files = sorted(src / n for n in sources if n.endswith(".c"))
        compile_shared(c_files, binaries / f"{ident}.so",
                       include_dirs=[src, fmi2_headers()],
                       flags=(*CFLAGS, "-fvisibility=hidden"))  # fmt: skip
        (root / "modelDescription.xml").write_text(xml)
        tmp_zip = out.with_name(out.name + ".part")
        with zipfile.ZipFile(tmp_zip, "w", zipfile.ZIP_DEFLATED) as z:
            for f in sorted(root.rglob("*")):
                if f.is_file():
                    z.write(f, f.relative_to(root).as_posix())
        shutil.move(tmp_zip, out)
    return out


def controller_fmu(controller, plant, out) -> Path:
    """The controller's digital loop as a co-simulation FMU at ``out`` (inputs: the
    measured signals and r..r'''; output u [A]; communication step = sample period)."""
    prefix = c_prefix(controller.name)
    hname, header, source = controller_sources(controller, plant)
    ident = prefix
    glue_src = COMMON + CONTROLLER.format(header=hname, prefix=prefix, guid="{guid}",
                                         period_macro=f"{prefix.upper()}_SAMPLE_PERIOD")
    guid = _guid(header, source, glue_src)
    glue_src = glue_src.replace("{guid}", guid)
    variables = [
        _var(n, i, "input", "continuous", d, u, start=0.0)
        for i, (n, u, d) in enumerate(CONTROLLER_INPUTS)
    ]
    variables.append(_var("u", 8, "output", "discrete", "valve current, held over the sample "
                          "period", "A", initial="calculated"))  # fmt: skip
    deps = " ".join(str(i + 1) for i in range(len(CONTROLLER_INPUTS)))
    structure = (f'    <Outputs>\n      <Unknown index="9" dependencies="{deps}"/>\n'
                 f'    </Outputs>\n    <InitialUnknowns>\n'
                 f'      <Unknown index="9" dependencies="{deps}"/>\n    </InitialUnknowns>')
    kind = ('<CoSimulation modelIdentifier="{ident}" canHandleVariableCommunicationStepSize='
            '"false" canNotUseMemoryManagementFunctions="false" '
            'canBeInstantiatedOnlyOncePerProcess="false"/>')  # fmt: skip
    T = controller.sample_period
    experiment = f'<DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="{T!r}"/>'
    units = [u for _, u, _ in CONTROLLER_INPUTS] + ["A"]
    xml = _description(controller.name, ident, guid, f"{controller.title} (ehss export)",
                       kind, units, variables, structure, experiment)  # fmt: skip
    sources = {hname: header, hname[:-2] + ".c": source, "fmu.c": f'{glue_src}'}
    return _package(out, ident, xml, sources)


def plant_fmu(plant, out, name: str | None = None) -> Path:
    """A plant model as a model-exchange FMU at ``out``: the paper's plant (an
    :class:`ehss.plant.Plant`: its load model, disturbance and variation) or a
    valve-cylinder axis (:class:`ehss.plants.valve_cylinder.ValveCylinder`). States, input
    u [A], the measured signals as outputs, the parameter vector's slots as parameters with
    their units (docs/export.md, "FMUs")."""
    from ..plants.valve_cylinder import ValveCylinder
    from .codegen import valve_cylinder_sources

    if isinstance(plant, ValveCylinder):
        name = name or "valve-cylinder"
        pc = valve_cylinder_sources(plant, prefix=c_prefix(f"plant_{name}"))
    else:
        name = name or plant.load.name
        pc = plant_sources(plant, prefix=c_prefix(f"plant_{name}"))
    n = len(pc.states)
    glue = COMMON + PLANT.format(
        header=pc.hname, prefix=pc.prefix, guid="{guid}", n_params=pc.n_params, n_x=n,
        x0=", ".join(repr(v) for v in pc.x0), nominal=", ".join(repr(v) for v in pc.nominal),
        slots=", ".join(str(row[0]) for row in pc.table),
    )  # fmt: skip
    guid = _guid(pc.header, pc.source, glue)
    glue = glue.replace("{guid}", guid)
    variables = []
    for i, (sn, u, d) in enumerate(pc.states):
        variables.append(_var(sn, i, "local", "continuous", d, u, start=pc.x0[i],
                              initial="exact"))  # fmt: skip
    for i, (sn, u, d) in enumerate(pc.states):
        variables.append(_var(f"der({sn})", n + i, "local", "continuous", f"rate of {d}",
                              f"{u}/s", initial="calculated", derivative=i + 1))  # fmt: skip
    variables.append(_var("u", 2 * n, "input", "continuous", "valve current", "A", start=0.0))
    for i, (on, u, d) in enumerate(PLANT_OUTPUTS):
        variables.append(_var(on, 2 * n + 1 + i, "output", "continuous", d, u,
                              initial="calculated"))  # fmt: skip
    for slot, pn, u, d, v in pc.table:
        variables.append(_var(pn, 100 + slot, "parameter", "fixed", d, u, start=v,
                              initial="exact"))  # fmt: skip
    # 1-based indices in ModelVariables: outputs follow the states, derivatives and u
    outs = "\n".join(f'      <Unknown index="{2 * n + 2 + i}"/>' for i in range(len(PLANT_OUTPUTS)))
    ders = "\n".join(f'      <Unknown index="{n + 1 + i}"/>' for i in range(n))
    structure = (f"    <Outputs>\n{outs}\n    </Outputs>\n    <Derivatives>\n{ders}\n"
                 f"    </Derivatives>\n    <InitialUnknowns>\n{outs}\n{ders}\n"
                 f"    </InitialUnknowns>")  # fmt: skip
    kind = ('<ModelExchange modelIdentifier="{ident}" '
            'canNotUseMemoryManagementFunctions="false" '
            'canBeInstantiatedOnlyOncePerProcess="false"/>')  # fmt: skip
    experiment = '<DefaultExperiment startTime="0.0" stopTime="1.0"/>'
    units = [u for _, u, _ in pc.states] + [f"{u}/s" for _, u, _ in pc.states] + ["A"]
    units += [u for _, u, _ in PLANT_OUTPUTS] + [row[2] for row in pc.table]
    xml = _description(f"ehss plant {name}", pc.prefix, guid, f"{pc.title} (ehss export)",
                       kind, units, variables, structure, experiment)  # fmt: skip
    sources = {pc.hname: pc.header, pc.hname[:-2] + ".c": pc.source, "fmu.c": glue}
    return _package(out, pc.prefix, xml, sources)
