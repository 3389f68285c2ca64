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
    Fmi1Stair, C2Stair, F3Stair (stair_model.h, the FMUs that end the run; every scalar type)
                    height 0, stop_at 1 (Real parameters), terminates 2 (Boolean parameter),
                    r_in 3 (Real), n_in 4 (Integer; FMI 3.0 Int32), b_in 5 (Boolean), e_in 6
                    (Enumeration) inputs; outputs clock 7 (Real), count 8 (Integer), level 9
                    (Real), odd 10 (Boolean), mode 11 (Enumeration), echo 12 (Real; depends on
                    the inputs), twice 13 (Integer; on n_in); F3Stair also c8 14 (Int8), u8 15,
                    c16 16, u16 17, u32 18, c64 19, u64 20 (UInt64), half 21 (Float32)
    C2StairLatin1, C2StairUtf16  C2Stair with its model description in ISO-8859-1 (non-ASCII
                    descriptions) and in UTF-16 with its byte-order mark

The Stair FMUs implement only the calls a co-simulation master makes; every other function FMPy
binds is a stub returning an error status, generated from the names FMPy's slave classes load
(the library must export them all).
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

# ---- the Stair FMUs (all three versions; stair_model.h) ---------------------------------------

STAIR_DESCRIPTION = "counts its steps (\u00b5s to s), ends the run at stop_at \u2265 t; the \u00c4nderung is held"
LATIN1_DESCRIPTION = "z\u00e4hlt Schritte, endet bei stop_at (\u00b5s, \u00b0C, \u00a7 3)"
# (name, causality, FMI 1.0/2.0 type, FMI 3.0 type, start, output dependencies as value references)
STAIR_VARIABLES = (
    ("height", "parameter", "Real", "Float64", "1", None), ("stop_at", "parameter", "Real", "Float64", "1e300", None),
    ("terminates", "parameter", "Boolean", "Boolean", "true", None),
    ("r_in", "input", "Real", "Float64", "0", None), ("n_in", "input", "Integer", "Int32", "0", None),
    ("b_in", "input", "Boolean", "Boolean", "false", None), ("e_in", "input", "Enumeration", "Enumeration", "1", None),
    ("clock", "output", "Real", "Float64", None, ()), ("count", "output", "Integer", "Int32", None, ()),
    ("level", "output", "Real", "Float64", None, ()), ("odd", "output", "Boolean", "Boolean", None, ()),
    ("mode", "output", "Enumeration", "Enumeration", None, ()),
    ("echo", "output", "Real", "Float64", None, (3, 4, 5, 6)), ("twice", "output", "Integer", "Int32", None, (4,)))
F3_STAIR_WIDTHS = (("c8", "Int8"), ("u8", "UInt8"), ("c16", "Int16"), ("u16", "UInt16"), ("u32", "UInt32"),
                   ("c64", "Int64"), ("u64", "UInt64"), ("half", "Float32"))
MODE_ITEMS = ("one", "two", "three")


def _declared(kind: str) -> str:
    return ' declaredType="Mode"' if kind == "Enumeration" else ""


def stair_fmi1(name: str) -> str:
    """The FMI 1.0 model description of a Stair FMU: outputs without feedthrough declare an
    empty DirectDependency (without one FMI 1.0 means every input)."""
    lines = []
    for vr, (variable, causality, kind, _, start, dependencies) in enumerate(STAIR_VARIABLES):
        discrete = kind != "Real" or (causality == "output" and variable != "clock")
        attributes = ('variability="parameter" causality="internal"' if causality == "parameter" else
                      f'causality="{causality}"' + (' variability="discrete"' if discrete else ""))
        value = f'<{kind}{_declared(kind)}{f" start={chr(34)}{start}{chr(34)}" if start else ""}/>'
        direct = "" if dependencies is None else "<DirectDependency>" + "".join(
            f"<Name>{STAIR_VARIABLES[d][0]}</Name>" for d in dependencies) + "</DirectDependency>"
        lines.append(f'    <ScalarVariable name="{variable}" valueReference="{vr}" {attributes}>{value}{direct}'
                     "</ScalarVariable>")
    items = "".join(f'<Item name="{item}"/>' for item in MODE_ITEMS)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="1.0" modelName="{name}" modelIdentifier="{name}" guid="{{guid}}"
  description="{STAIR_DESCRIPTION}" generationTool="{GENERATION_TOOL}" numberOfContinuousStates="0" numberOfEventIndicators="0">
  <TypeDefinitions><Type name="Mode"><EnumerationType>{items}</EnumerationType></Type></TypeDefinitions>
  <DefaultExperiment startTime="0" stopTime="1"/>
  <ModelVariables>
{chr(10).join(lines)}
  </ModelVariables>
  <Implementation><CoSimulation_StandAlone><Capabilities canHandleVariableCommunicationStepSize="true"/></CoSimulation_StandAlone></Implementation>
</fmiModelDescription>
"""


def stair_fmi2(name: str, encoding: str = "UTF-8", description: str = STAIR_DESCRIPTION) -> str:
    """The FMI 2.0 model description of a Stair FMU, its declaration naming `encoding`."""
    lines, outputs = [], []
    for vr, (variable, causality, kind, _, start, dependencies) in enumerate(STAIR_VARIABLES):
        attributes = {"parameter": 'causality="parameter" variability="fixed" initial="exact"',
                      "input": 'causality="input"' + ("" if kind == "Real" else ' variability="discrete"'),
                      "output": 'causality="output"' + ("" if variable == "clock" else ' variability="discrete"')}[causality]
        value = f'<{kind}{_declared(kind)}{f" start={chr(34)}{start}{chr(34)}" if start else ""}/>'
        lines.append(f'    <ScalarVariable name="{variable}" valueReference="{vr}" description="{description}" '
                     f"{attributes}>{value}</ScalarVariable>")
        if dependencies is not None:
            outputs.append((vr + 1, " ".join(str(d + 1) for d in dependencies)))
    items = "".join(f'<Item name="{item}" value="{n}"/>' for n, item in enumerate(MODE_ITEMS, start=1))
    return f"""<?xml version="1.0" encoding="{encoding}"?>
<fmiModelDescription fmiVersion="2.0" modelName="{name}" guid="{{guid}}" description="{description}"
  generationTool="{GENERATION_TOOL}" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{name}" canHandleVariableCommunicationStepSize="true"/>
  <TypeDefinitions><SimpleType name="Mode"><Enumeration>{items}</Enumeration></SimpleType></TypeDefinitions>
  <DefaultExperiment startTime="0" stopTime="1"/>
  <ModelVariables>
{chr(10).join(lines)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{chr(10).join(unknown(index, dependencies) for index, dependencies in outputs)}
    </Outputs>
    <InitialUnknowns>
{chr(10).join(unknown(index, None) for index, _ in outputs)}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def stair_fmi3(name: str) -> str:
    """The FMI 3.0 model description of F3Stair (time as value reference 99)."""
    variables = [(v, c, kind3, start, deps) for v, c, _, kind3, start, deps in STAIR_VARIABLES] + [
        (v, "output", kind, None, ()) for v, kind in F3_STAIR_WIDTHS]
    lines, outputs = [], []
    for vr, (variable, causality, kind, start, dependencies) in enumerate(variables):
        attributes = f'causality="{causality}"' + (' variability="fixed"' if causality == "parameter" else "")
        if causality == "output" and kind in ("Float64", "Float32") and variable != "clock":
            attributes += ' variability="discrete"'
        start_attribute = f' start="{start}"' if start else ""
        lines.append(f'    <{kind} name="{variable}" valueReference="{vr}"{_declared(kind)} {attributes}{start_attribute}/>')
        if dependencies is not None:
            outputs.append(f'    <Output valueReference="{vr}" dependencies="{" ".join(map(str, dependencies))}"/>')
    outputs += [line.replace("<Output", "<InitialUnknown").split(" dependencies")[0] + "/>" for line in outputs]
    items = "".join(f'<Item name="{item}" value="{n}"/>' for n, item in enumerate(MODE_ITEMS, start=1))
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="{name}" instantiationToken="{{guid}}"
  description="{STAIR_DESCRIPTION}" generationTool="{GENERATION_TOOL}" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="{name}" canHandleVariableCommunicationStepSize="true"/>
  <TypeDefinitions><EnumerationType name="Mode">{items}</EnumerationType></TypeDefinitions>
  <DefaultExperiment startTime="0" stopTime="1"/>
  <ModelVariables>
    <Float64 name="time" valueReference="99" causality="independent" variability="continuous"/>
{chr(10).join(lines)}
  </ModelVariables>
  <ModelStructure>
{chr(10).join(outputs)}
  </ModelStructure>
</fmiModelDescription>
"""


# name -> (FMI version, C source, model description template, the encoding it is written in)
STAIR_FMUS = {
    "Fmi1Stair": ("1.0", "fmi1_stair.c", stair_fmi1("Fmi1Stair"), "utf-8"),
    "C2Stair": ("2.0", "c2_stair.c", stair_fmi2("C2Stair"), "utf-8"),
    "F3Stair": ("3.0", "f3_stair.c", stair_fmi3("F3Stair"), "utf-8"),
    "C2StairLatin1": ("2.0", "c2_stair.c", stair_fmi2("C2StairLatin1", "ISO-8859-1", LATIN1_DESCRIPTION), "latin-1"),
    "C2StairUtf16": ("2.0", "c2_stair.c", stair_fmi2("C2StairUtf16", "UTF-16"), "utf-16"),
}
FMPY_SLAVES = {"1.0": ("FMU1Slave", "fmi1"), "2.0": ("FMU2Slave", "fmi2"), "3.0": ("FMU3Slave", "fmi3")}


def stub_source(library: Path, version: str, model_identifier: str) -> str:
    """C stubs (returning 3, the error status) of every function FMPy's slave class of
    `version` loads that `library` does not export (nm -D)."""
    import inspect
    import fmpy.fmi1, fmpy.fmi2, fmpy.fmi3
    class_name, prefix = FMPY_SLAVES[version]
    module = {"1.0": fmpy.fmi1, "2.0": fmpy.fmi2, "3.0": fmpy.fmi3}[version]
    wanted = [name if version != "1.0" else f"{model_identifier}_fmi{name[4:]}"
              for name, _ in inspect.getmembers(getattr(module, class_name)) if name.startswith(prefix)]
    listed = subprocess.run(["nm", "-D", "--defined-only", str(library)], capture_output=True, text=True,
                            check=True, timeout=60).stdout
    exported = {line.split()[-1] for line in listed.splitlines() if line.strip()}
    return "".join(f"int {name}(void) {{ return 3; }}\n" for name in wanted if name not in exported)


# ---- building --------------------------------------------------------------------------------

def guid_for(name: str, description_xml: str, *sources: Path) -> str:
    digest = hashlib.sha256(description_xml.encode())
    for source in sources:
        digest.update(source.read_bytes())
    return "{" + str(uuid.uuid5(GUID_NAMESPACE, f"{name}:{digest.hexdigest()}")) + "}"


def compile_library(source: Path, library: Path, defines: dict[str, str], *more: Path) -> Path:
    """`cc -shared -fPIC -O2 -Wall -Werror` of one C file (and `more`) into `library`; raises
    with the compiler's messages when it fails."""
    command = ["cc", *CFLAGS, *(f"-D{k}={v}" for k, v in defines.items()), "-o", str(library), str(source),
               *map(str, more), "-lm"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120)
    if done.returncode != 0:
        raise RuntimeError(f"compiling {source.name} failed ({' '.join(command)}):\n{done.stderr}")
    return library


def zip_fmu(fmu: Path, description_xml: str | bytes, library: Path, platform: str, model_identifier: str) -> Path:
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


def build_stair_fmu(dest: Path, work: Path, name: str) -> Path:
    """One of STAIR_FMUS: its model, then the stubs of what it does not export, in one library."""
    version, source, template, encoding = STAIR_FMUS[name]
    sources = [C_SOURCES / source, C_SOURCES / "stair_model.h"]
    guid = guid_for(name, template, *sources)
    defines = {"MODEL_IDENTIFIER": name, "MODEL_GUID": f'"{guid}"'}
    library = work / f"{name}{fmpy.sharedLibraryExtension}"
    compile_library(C_SOURCES / source, library, defines)
    stubs = work / f"{name}_stubs.c"
    stubs.write_text(stub_source(library, version, name))
    compile_library(C_SOURCES / source, library, defines, stubs)
    platform = fmpy.platform_tuple if version == "3.0" else fmpy.platform
    return zip_fmu(dest / f"{name}.fmu", template.replace("{guid}", guid).encode(encoding), library, platform, name)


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
        for name in STAIR_FMUS:
            built[name] = build_stair_fmu(dest, work, name)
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
