"""Foreign-style test FMUs of known answers: FMI 1.0 and 2.0 co-simulation FMUs written in C,
FMI 3.0 ones built with pythonfmu3, and two FMI 3.0 FMUs the master is to refuse (an array
variable, a clock).

    build_foreign_fmus(dest) -> {name: dest/<name>.fmu}

The C FMUs are compiled with `cc -shared -fPIC -O2 -Wall -Werror` in a temporary folder and
zipped with a modelDescription.xml written here from one template per FMI version, so that the
variants differ only where they should (C2Gain and C2GainNoDeps: the dependencies attributes).
Libraries go to binaries/<fmpy.platform>/ for FMI 1.0 and 2.0, binaries/<fmpy.platform_tuple>/
for FMI 3.0. Each GUID (instantiation token) follows from the FMU's sources and description, so
a rebuild of unchanged sources gives the same GUID.

Value references, as the tests and other code use them:
    Fmi1Integrator  u 0 (input), x 1 (output), k 2 (parameter), x0 3 (parameter), steps 4 (Integer output)
    C2Gain, C2GainNoDeps  u 0 (input), y 1 (output), k 2, b 3 (fixed parameters)
    C2Integrator    u 0 (input), x 1 (output), k 2 (tunable parameter), x0 3 (fixed parameter)
    C2Ramp          y 0 (output), a 1, b 2 (fixed parameters)
    Py3Gain         time 0, u 1 (input), y 2 (output), k 3, b 4, n 5 (Int32), negate 6 (Boolean)
    Py3Integrator   time 0, u 1 (input), x 2 (output), k 3, x0 4, steps 5 (Int32 output)
    F3Array         time 0, u 1 (input), v 2 (output, Dimension start="3")
    F3Clock         time 0, u 1 (input), y 2 (output), tick 3 (input Clock, triggered)
"""
from __future__ import annotations

import hashlib
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path

import fmpy

HERE = Path(__file__).parent
C_SOURCES = HERE / "c"
PY3_SOURCES = HERE / "py3"
CFLAGS = ("-shared", "-fPIC", "-O2", "-Wall", "-Werror")
GUID_NAMESPACE = uuid.UUID("6f3c1d52-6a43-4c1e-9a57-2f1c0c3e8b11")  # ours: the foreign test FMUs
GENERATION_TOOL = "fsr-cosim foreign test FMUs"


@dataclass(frozen=True)
class Real:
    """An FMI 1.0/2.0 Real variable; kind: input, output, fixed, tunable (parameters)."""

    name: str
    kind: str
    start: float | None = None
    description: str = ""


# ---- FMI 1.0 ---------------------------------------------------------------------------------

FMI1_TEMPLATE = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="1.0" modelName="{name}" modelIdentifier="{name}" guid="{guid}"
  description="{description}" generationTool="{tool}" numberOfContinuousStates="0" numberOfEventIndicators="0">
  <DefaultExperiment startTime="0" stopTime="1"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" description="input (held over a step)" causality="input"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="x" valueReference="1" description="integral of k*u from x0" causality="output"><Real/></ScalarVariable>
    <ScalarVariable name="k" valueReference="2" description="gain" variability="parameter" causality="internal"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="x0" valueReference="3" description="x at initialisation" variability="parameter" causality="internal"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="steps" valueReference="4" description="steps done" variability="discrete" causality="output"><Integer/></ScalarVariable>
  </ModelVariables>
  <Implementation>
    <CoSimulation_StandAlone>
      <Capabilities canHandleVariableCommunicationStepSize="true" canHandleEvents="false" canRejectSteps="false"
        canInterpolateInputs="false" maxOutputDerivativeOrder="0" canRunAsynchronuously="false"
        canSignalEvents="false" canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false"/>
    </CoSimulation_StandAlone>
  </Implementation>
</fmiModelDescription>
"""

# ---- FMI 2.0 ---------------------------------------------------------------------------------

FMI2_TEMPLATE = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{name}" guid="{guid}" description="{description}"
  generationTool="{tool}" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{name}" canHandleVariableCommunicationStepSize="true"
    canInterpolateInputs="false" maxOutputDerivativeOrder="0" canRunAsynchronuously="false"
    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false"
    canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false"/>
  <LogCategories>
    <Category name="logStatusError" description="why a call returned fmi2Error (always logged)"/>
    <Category name="logCalls" description="calls, with debug logging on"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="1"/>
  <ModelVariables>
{variables}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{outputs}
    </Outputs>
    <InitialUnknowns>
{initial_unknowns}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""

FMI2_KINDS = {  # kind -> causality, variability, initial
    "input": ("input", "continuous", None),
    "output": ("output", "continuous", "calculated"),
    "fixed": ("parameter", "fixed", "exact"),
    "tunable": ("parameter", "tunable", "exact"),
}


def fmi2_variables(reals: tuple[Real, ...]) -> str:
    lines = []
    for index, v in enumerate(reals, start=1):
        causality, variability, initial = FMI2_KINDS[v.kind]
        attributes = f'causality="{causality}" variability="{variability}"'
        if initial is not None:
            attributes += f' initial="{initial}"'
        start = "" if v.start is None else f' start="{v.start!r}"'
        lines.append(f'    <ScalarVariable name="{v.name}" valueReference="{index - 1}" '
                     f'description="{v.description}" {attributes}><Real{start}/></ScalarVariable>')
    return "\n".join(lines)


def unknown(index: int, dependencies: str | None) -> str:
    """An FMI 2.0 <Unknown>; dependencies None: no attribute (on every known), "": on none."""
    attribute = "" if dependencies is None else f' dependencies="{dependencies}"'
    return f'      <Unknown index="{index}"{attribute}/>'


@dataclass(frozen=True)
class C2Fmu:
    name: str
    source: str
    description: str
    reals: tuple[Real, ...]
    outputs: tuple[tuple[int, str | None], ...]  # (index, dependencies)
    initial_unknowns: tuple[tuple[int, str | None], ...]

    def description_xml(self) -> str:
        return FMI2_TEMPLATE.format(
            name=self.name, guid="{guid}", description=self.description, tool=GENERATION_TOOL,
            variables=fmi2_variables(self.reals),
            outputs="\n".join(unknown(i, d) for i, d in self.outputs),
            initial_unknowns="\n".join(unknown(i, d) for i, d in self.initial_unknowns))


GAIN_REALS = (Real("u", "input", 0.0, "input"), Real("y", "output", None, "k*u + b"),
              Real("k", "fixed", 2.0, "gain"), Real("b", "fixed", 0.0, "offset"))
C2_FMUS = (
    # indices: u 1, y 2, k 3, b 4; y at initialisation depends on u, k, b
    C2Fmu("C2Gain", "c2_gain.c", "y = k*u + b, direct feedthrough", GAIN_REALS,
          outputs=((2, "1"),), initial_unknowns=((2, "1 3 4"),)),
    C2Fmu("C2GainNoDeps", "c2_gain.c", "y = k*u + b, direct feedthrough, dependencies not declared",
          GAIN_REALS, outputs=((2, None),), initial_unknowns=((2, None),)),
    # indices: u 1, x 2, k 3, x0 4
    C2Fmu("C2Integrator", "c2_integrator.c", "x' = k*u (exact for a held input), x = x0 at initialisation",
          (Real("u", "input", 0.0, "input (held over a step)"), Real("x", "output", None, "integral of k*u from x0"),
           Real("k", "tunable", 1.0, "gain"), Real("x0", "fixed", 0.0, "x at initialisation")),
          outputs=((2, ""),), initial_unknowns=((2, "4"),)),
    # indices: y 1, a 2, b 3
    C2Fmu("C2Ramp", "c2_ramp.c", "y = a + b*t at the FMU's own time",
          (Real("y", "output", None, "a + b*t"), Real("a", "fixed", 0.0, "value at t = 0"),
           Real("b", "fixed", 1.0, "slope")),
          outputs=((1, ""),), initial_unknowns=((1, "2 3"),)),
)

# ---- FMI 3.0 refusal FMUs --------------------------------------------------------------------

FMI3_TEMPLATE = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="{name}" instantiationToken="{guid}"
  description="{description}" generationTool="{tool}" variableNamingConvention="structured">
  <CoSimulation modelIdentifier="{name}" canHandleVariableCommunicationStepSize="true"{cosimulation}/>
  <DefaultExperiment startTime="0" stopTime="1"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="u" valueReference="1" causality="input" start="0"/>
{variables}
  </ModelVariables>
  <ModelStructure>
{structure}
  </ModelStructure>
</fmiModelDescription>
"""

F3_FMUS = {
    "F3Array": dict(
        description="an array output (to be refused by a master of scalars)", cosimulation="",
        variables='    <Float64 name="v" valueReference="2" causality="output"><Dimension start="3"/></Float64>',
        structure='    <Output valueReference="2" dependencies="1"/>\n'
                  '    <InitialUnknown valueReference="2" dependencies="1"/>'),
    "F3Clock": dict(
        description="an input clock (to be refused by a master without clocks)", cosimulation=' hasEventMode="true"',
        variables='    <Float64 name="y" valueReference="2" causality="output"/>\n'
                  '    <Clock name="tick" valueReference="3" causality="input" intervalVariability="triggered"/>',
        structure='    <Output valueReference="2" dependencies="1"/>\n'
                  '    <InitialUnknown valueReference="2" dependencies="1"/>'),
}

PY3_SCRIPTS = {"Py3Gain": "py3_gain.py", "Py3Integrator": "py3_integrator.py"}


# ---- building --------------------------------------------------------------------------------

def guid_for(name: str, description_xml: str, *sources: Path) -> str:
    digest = hashlib.sha256(description_xml.encode())
    for source in sources:
        digest.update(source.read_bytes())
    return "{" + str(uuid.uuid5(GUID_NAMESPACE, f"{name}:{digest.hexdigest()}")) + "}"


def compile_library(source: Path, library: Path, defines: dict[str, str]) -> Path:
    """`cc -shared -fPIC -O2 -Wall -Werror` of one C file into `library`; raises with the
    compiler's messages when it fails."""
    command = ["cc", *CFLAGS, *(f"-D{k}={v}" for k, v in defines.items()), "-o", str(library), str(source), "-lm"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120)
    if done.returncode != 0:
        raise RuntimeError(f"compiling {source.name} failed ({' '.join(command)}):\n{done.stderr}")
    return library


def zip_fmu(fmu: Path, description_xml: str, library: Path, platform: str, model_identifier: str) -> Path:
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("modelDescription.xml", description_xml)
        archive.write(library, f"binaries/{platform}/{model_identifier}{fmpy.sharedLibraryExtension}")
    return fmu


def build_c_fmu(dest: Path, work: Path, name: str, fmi_version: str, source: str, template: str) -> Path:
    headers = ["instance_log.h"] + (["fmi2_frame.h"] if fmi_version == "2.0" else [])
    sources = [C_SOURCES / source] + [C_SOURCES / header for header in headers]
    guid = guid_for(name, template, *sources)
    description_xml = template.replace("{guid}", guid)
    defines = {"MODEL_IDENTIFIER": name, "MODEL_GUID": f'"{guid}"'}
    library = compile_library(C_SOURCES / source, work / f"{name}{fmpy.sharedLibraryExtension}", defines)
    platform = fmpy.platform_tuple if fmi_version == "3.0" else fmpy.platform
    return zip_fmu(dest / f"{name}.fmu", description_xml, library, platform, name)


def build_foreign_fmus(dest: Path) -> dict[str, Path]:
    """Every foreign test FMU into `dest` as <Name>.fmu; {Name: path}."""
    try:
        from pythonfmu3 import FmuBuilder
    except ImportError as missing:
        raise ImportError("the foreign test FMUs need pythonfmu3==0.3.4 (pip install pythonfmu3==0.3.4)") from missing

    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    built: dict[str, Path] = {}
    with tempfile.TemporaryDirectory(prefix="foreign_fmus_") as temporary:
        work = Path(temporary)
        fmi1 = FMI1_TEMPLATE.format(name="Fmi1Integrator", guid="{guid}", tool=GENERATION_TOOL,
                                    description="x' = k*u (exact for a held input), x = x0 at initialisation")
        built["Fmi1Integrator"] = build_c_fmu(dest, work, "Fmi1Integrator", "1.0", "fmi1_integrator.c", fmi1)
        for fmu in C2_FMUS:
            built[fmu.name] = build_c_fmu(dest, work, fmu.name, "2.0", fmu.source, fmu.description_xml())
        for name, parts in F3_FMUS.items():
            template = FMI3_TEMPLATE.format(name=name, guid="{guid}", tool=GENERATION_TOOL, **parts)
            built[name] = build_c_fmu(dest, work, name, "3.0", "empty.c", template)
        for name, script in PY3_SCRIPTS.items():
            # pythonfmu3 0.3.4 writes canHandleVariableCommunicationStepSize="false" unless told
            path = FmuBuilder.build_FMU(PY3_SOURCES / script, dest=dest,
                                        canHandleVariableCommunicationStepSize=True)
            assert path == dest / f"{name}.fmu", path
            built[name] = path
    return built


def session_fmu_dir(tmp_path_factory) -> Path:
    """The folder of the foreign FMUs for a pytest session, built once however many fixtures
    (conftests) ask for it: <basetemp>/foreign_fmus."""
    dest = Path(tmp_path_factory.getbasetemp()) / "foreign_fmus"
    done = dest / ".built"
    if not done.exists():
        if dest.exists():
            shutil.rmtree(dest)  # a build that did not finish
        build_foreign_fmus(dest)
        done.write_text("\n".join(sorted(p.name for p in dest.glob("*.fmu"))) + "\n")
    return dest
