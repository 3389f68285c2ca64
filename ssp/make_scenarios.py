"""Write the robot scenarios (what each must show: docs/findings.md) into ssp/<name>/ (SystemStructure.ssd and one
.ssv file per component whose parameters differ from the FMU's defaults).

All scenarios but free_vibration (the plant alone) share one wiring of the four FMUs (the
closed loop of the paper); they differ in parameters, step and stop time. Run
`python ssp/make_scenarios.py` after changing this file; a test checks that the committed
folders are what it writes.

Written so that other SSP tools take the files as they are:
* each component declares each connector once, however many connections read it;
* the step is in the master's own annotation and in OSP's (osp:FixedStepAlgorithm, which
  libcosim reads from ssd:DefaultExperiment by the literal prefix osp, declared on the root:
  libcosim takes every XML attribute of osp:Algorithm, an xmlns one too, for an algorithm);
* every .ssv ParameterSet has the same name, PARAMETER_SET: ecos collects the sets of all
  components by that name and applies one name per initialization.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
NAMESPACES = ('xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
              'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
              'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"')
OSP_NAMESPACE = "http://opensimulationplatform.com/SSP/OSPAnnotations"
PARAMETER_SET = "initialValues"
LOOP = ("target", "tracker", "lqr", "plant")


def _vector(start: str, end: str, n: int, start_offset: int = 0, end_offset: int = 0):
    """Connections start[i + start_offset] -> end[i + end_offset], i = 1..n."""
    (se, sv), (ee, ev) = start.split("."), end.split(".")
    return [((se, f"{sv}[{i + start_offset}]"), (ee, f"{ev}[{i + end_offset}]")) for i in range(1, n + 1)]


def closed_loop(ahead: bool = False) -> list[tuple[tuple[str, str], tuple[str, str]]]:
    """The connections of the paper's loop: target -> tracker -> lqr -> plant -> both. ahead:
    the LQR reads the tracker's ahead command (u_r_ahead, F_ahead: the torques its moments
    will meet, fsr.tracking.CommandSchedule) instead of u_r and F[5..6], all of F_ahead as F_r
    (for its compensation = 3)."""
    command, torque = ("u_r_ahead", "F_ahead") if ahead else ("u_r", "F")
    wires = []
    for name in ("yt", "ytd", "ytdd"):
        wires += _vector(f"target.{name}", f"tracker.{name}", 3)
    for name in ("q", "qd"):
        wires += _vector(f"plant.{name}", f"tracker.{name}", 6)
    for name in ("u_tip", "u_tip_d", "u_tip_dd"):
        wires += _vector(f"plant.{name}", f"tracker.{name}", 2)
    wires += _vector("tracker.F", "plant.F", 6)
    wires += _vector("lqr.tau", "plant.F", 10, end_offset=6)
    for name in ("w1", "w2", "w1d", "w2d"):
        wires += _vector(f"plant.{name}", f"lqr.{name}", 5)
    for name in ("q", "qd"):
        wires += _vector(f"plant.{name}", f"lqr.{name}", 16)
    wires += _vector("plant.qdd", "lqr.qdd", 6)
    wires += _vector(f"tracker.{command}", "lqr.u_r", 6)
    wires += [(("tracker", f"{torque}[5]"), ("lqr", "M2")), (("tracker", f"{torque}[6]"), ("lqr", "M3"))]
    if ahead:
        wires += _vector("tracker.F_ahead", "lqr.F_r", 6)
    return wires


@dataclass(frozen=True)
class Scenario:
    """`components` in SSD order; the closed loop wires them when they are LOOP (`ahead`: see
    closed_loop), else `outputs` lists the (instance, output) connectors to declare."""

    name: str
    purpose: str
    step: float
    stop: float = 5.0
    parameters: dict[str, dict[str, float | int]] = field(default_factory=dict)
    components: tuple[str, ...] = LOOP
    outputs: tuple[tuple[str, str], ...] = ()
    ahead: bool = False


# The paper's final scheme: modified tracker (Sec. IV, delta_i = 20, eps_sat = 0.02), LQR on
# Eq. (64) with the Eq. (59) compensation. tip_acceleration = 0: see docs/findings.md.
FINAL_TRACKER = {"algorithm": 2, "case": 2, "eps_sat": 0.02, "tip_acceleration": 0}
FINAL_LQR = {"compensation": 2, "design_model": 1}

# The flight variant (docs/flight-variant.md): the same laws made robust by FMU parameters.
# The tracker's command every second sample (an LQR at half rate compensates one command over
# its step), its band twice as wide (stable with that hold); the LQR designed on the softest
# arm expected (EI 8000 N m^2) with the Eq. (62)-(63) model (no spurious eigenvalue at the
# stiff-arm start), its Eq. (59) compensation formed from the acceleration the tracker's
# command gives at the measured state, reading the tracker's ahead command. A host that
# applies both controllers' outputs one sample late also sets FLIGHT_DELAY.
FLIGHT_TRACKER = {**FINAL_TRACKER, "eps_sat": 0.04, "command_period": 2}
FLIGHT_LQR = {**FINAL_LQR, "compensation": 3, "design_model": 2, "EI1": 8000.0, "EI2": 8000.0}
FLIGHT_DELAY = {"tracker": {"delay_compensation": 1, "command_lead": 1}, "lqr": {"delay_samples": 1}}

SCENARIOS = [
    Scenario("docking_case2", "the paper's final scheme, case 2 (Eq. 70)", step=1e-3,
             parameters={"tracker": FINAL_TRACKER, "lqr": FINAL_LQR}),
    Scenario("docking_case1", "the paper's final scheme, case 1 (Eq. 69)", step=1e-3,
             parameters={"tracker": {**FINAL_TRACKER, "case": 1}, "lqr": FINAL_LQR}),
    Scenario("docking_paper_T", "docking_case2 at the paper's T = 1 ms", step=1e-3,
             parameters={"tracker": FINAL_TRACKER, "lqr": FINAL_LQR}),
    Scenario("bursting", "the original law of Sec. III on the rigid plant, T = 2 ms", step=2e-3,
             parameters={"tracker": {"algorithm": 1, "case": 1}, "lqr": {"enabled": 0},
                         "plant": {"rigid": 1}}),
    Scenario("instability", "docking_case2 with the Eq. (50) compensation", step=1e-3,
             parameters={"tracker": FINAL_TRACKER, "lqr": {**FINAL_LQR, "compensation": 1}}),
    Scenario("no_vibration_control", "docking_case2 with the LQR disabled", step=1e-3,
             parameters={"tracker": FINAL_TRACKER, "lqr": {**FINAL_LQR, "enabled": 0}}),
    Scenario("docking_flight", "the flight variant of docking_case2: robust to model error, delay and "
             "a half-rate LQR by FMU parameters", step=1e-3,
             parameters={"tracker": FLIGHT_TRACKER, "lqr": FLIGHT_LQR}, ahead=True),
    Scenario("free_vibration", "the plant alone, free of control, from Eq. (67): the arms vibrate, energy "
             "and momenta are conserved", step=1e-3, stop=1.0, components=("plant",),
             outputs=(("plant", "energy"),)),
]


def _parameter_set(values: dict[str, float | int]) -> str:
    lines = [f'<?xml version="1.0" encoding="UTF-8"?>',
             f'<ssv:ParameterSet {NAMESPACES} version="1.0" name="{PARAMETER_SET}">', "  <ssv:Parameters>"]
    for parameter, value in values.items():
        kind = "Integer" if isinstance(value, int) else "Real"
        lines.append(f'    <ssv:Parameter name="{parameter}"><ssv:{kind} value="{value!r}"/></ssv:Parameter>')
    lines += ["  </ssv:Parameters>", "</ssv:ParameterSet>", ""]
    return "\n".join(lines)


def _system(scenario: Scenario) -> str:
    wires = closed_loop(scenario.ahead) if scenario.components == LOOP else []
    # {instance: {connector: kind}}: an output read by two connections is declared once
    connectors: dict[str, dict[str, str]] = {n: {} for n in scenario.components}
    for (se, sv), (ee, ev) in wires:
        connectors[se][sv] = "output"
        connectors[ee][ev] = "input"
    for instance, output in scenario.outputs:
        connectors[instance][output] = "output"
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f"<!-- {scenario.name}: {scenario.purpose}. Written by ssp/make_scenarios.py. -->",
             f'<ssd:SystemStructureDescription {NAMESPACES} xmlns:osp="{OSP_NAMESPACE}" version="1.0" '
             f'name="{scenario.name}">',
             '  <ssd:System name="robot">', "    <ssd:Elements>"]
    for instance, ports in connectors.items():
        lines.append(f'      <ssd:Component name="{instance}" type="application/x-fmu-sharedlibrary" '
                     f'source="resources/{instance}.fmu">')
        lines.append("        <ssd:Connectors>")
        lines += [f'          <ssd:Connector name="{port}" kind="{kind}"><ssc:Real/></ssd:Connector>'
                  for port, kind in ports.items()]
        lines.append("        </ssd:Connectors>")
        if instance in scenario.parameters:
            lines.append(f'        <ssd:ParameterBindings><ssd:ParameterBinding source="{instance}.ssv"/>'
                         "</ssd:ParameterBindings>")
        lines.append("      </ssd:Component>")
    lines.append("    </ssd:Elements>")
    if wires:
        lines.append("    <ssd:Connections>")
        lines += [f'      <ssd:Connection startElement="{se}" startConnector="{sv}" endElement="{ee}" '
                  f'endConnector="{ev}"/>' for (se, sv), (ee, ev) in wires]
        lines.append("    </ssd:Connections>")
    lines += ["  </ssd:System>",
              f'  <ssd:DefaultExperiment startTime="0.0" stopTime="{scenario.stop!r}">',
              "    <ssd:Annotations>",
              '      <ssc:Annotation type="org.fsr-cosim.master">',
              f'        <master:FixedStep xmlns:master="urn:fsr-cosim:master:1" stepSize="{scenario.step!r}" '
              'algorithm="gauss-seidel"/>',
              "      </ssc:Annotation>",
              '      <ssc:Annotation type="com.opensimulationplatform">',
              f'        <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="{scenario.step!r}"/></osp:Algorithm>',
              "      </ssc:Annotation>",
              "    </ssd:Annotations>", "  </ssd:DefaultExperiment>",
              "</ssd:SystemStructureDescription>", ""]
    return "\n".join(lines)


def scenario_files(scenario: Scenario) -> dict[str, str]:
    """{file name: text} of one scenario folder."""
    files = {"SystemStructure.ssd": _system(scenario)}
    for instance, values in scenario.parameters.items():
        files[f"{instance}.ssv"] = _parameter_set(values)
    return files


def write_all(root: Path = HERE) -> list[Path]:
    written = []
    for scenario in SCENARIOS:
        folder = root / scenario.name
        folder.mkdir(parents=True, exist_ok=True)
        for stale in folder.glob("*.ssv"):
            stale.unlink()
        for name, text in scenario_files(scenario).items():
            (folder / name).write_text(text)
            written.append(folder / name)
    return written


if __name__ == "__main__":
    for path in write_all(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE):
        print(path)
