"""The master's own overhead per step: wall time of the stepping loop minus the time spent
inside the FMUs' FMI calls, divided by the number of steps (the whole run's wall time, with
instantiation and initialization, is printed too).

usage: python benchmarks/master_overhead.py [SCENARIO] [--steps N] [--step T] [--algorithm A]
                                           [--set INSTANCE.PARAM=VALUE]...

Without SCENARIO it builds the master's test FMUs (tests/master/fmus) and runs a chain of
four of them: clock -> gain -> integrator -> faulty (never failing). With SCENARIO (an .ssp
or folder, e.g. build/ssp/docking_case1.ssp) it runs that. Each system is run twice: with no
observer, and with the CSV writer of every Real output and input.
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from master.plan import parse_override
from master.engine import run
from master.observers import CsvWriter
from master.plan import RunOptions, prepare

REPO = Path(__file__).resolve().parents[1]
TEST_FMUS = REPO / "tests" / "master" / "fmus"
CHAIN = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" name="chain4" version="1.0">
  <ssd:System name="chain4">
    <ssd:Elements>
      <ssd:Component name="clock" source="resources/MtClock.fmu"><ssd:Connectors>
        <ssd:Connector name="t" kind="output"/></ssd:Connectors></ssd:Component>
      <ssd:Component name="gain" source="resources/MtGain.fmu"><ssd:Connectors>
        <ssd:Connector name="u" kind="input"/><ssd:Connector name="y" kind="output"/></ssd:Connectors></ssd:Component>
      <ssd:Component name="integrator" source="resources/MtIntegrator.fmu"><ssd:Connectors>
        <ssd:Connector name="u" kind="input"/><ssd:Connector name="x" kind="output"/></ssd:Connectors></ssd:Component>
      <ssd:Component name="relay" source="resources/MtFaulty.fmu"><ssd:Connectors>
        <ssd:Connector name="u" kind="input"/></ssd:Connectors></ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="clock" startConnector="t" endElement="gain" endConnector="u"/>
      <ssd:Connection startElement="gain" startConnector="y" endElement="integrator" endConnector="u"/>
      <ssd:Connection startElement="integrator" startConnector="x" endElement="relay" endConnector="u"/>
    </ssd:Connections>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="1"/>
</ssd:SystemStructureDescription>
"""


def build_chain(folder: Path) -> Path:
    """The four-FMU chain of the master's test FMUs, unpacked in `folder`."""
    from pythonfmu import FmuBuilder
    resources = folder / "resources"
    resources.mkdir(parents=True)
    for source in sorted(TEST_FMUS.glob("mt_*.py")):
        FmuBuilder.build_FMU(source, dest=resources)
    (folder / "SystemStructure.ssd").write_text(CHAIN, encoding="utf-8")
    return folder


def measure(scenario: Path, workdir: Path, options: RunOptions, with_csv: bool) -> dict[str, float]:
    """One run; wall, in-FMU and master time per step (µs) of the stepping loop, and the
    wall time of the whole run (s, with instantiation and initialization)."""
    plan = prepare(scenario, workdir / "work", options)
    observers = [CsvWriter(workdir / "results.csv")] if with_csv else []
    outcome = run(plan, observers)
    if outcome.status != "completed":
        raise SystemExit(f"the run did not complete: {outcome.message}")
    per_step = 1e6 / outcome.steps
    return {"wall": outcome.stepping_wall_time_s * per_step, "fmus": outcome.stepping_fmu_time_s * per_step,
            "master": outcome.overhead_per_step_s * 1e6, "steps": outcome.steps,
            "instances": len(outcome.fmu_time_s), "columns": len(plan.variables),
            "run": outcome.wall_time_s}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", type=Path, help=".ssp or folder (default: test FMU chain)")
    parser.add_argument("--steps", type=int, default=20_000, help="steps to run (default 20000)")
    parser.add_argument("--step", type=float, default=1e-3, help="communication step (s)")
    parser.add_argument("--algorithm", default="gauss-seidel", choices=("gauss-seidel", "jacobi"))
    parser.add_argument("--set", action="append", default=[], dest="overrides", metavar="I.P=V",
                        help="set a parameter, as for master run")
    arguments = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="master-bench-") as temporary:
        workdir = Path(temporary)
        scenario = arguments.scenario or build_chain(workdir / "chain")
        options = RunOptions(step_size=arguments.step, algorithm=arguments.algorithm,
                             stop_time=arguments.steps * arguments.step,
                             overrides=tuple(map(parse_override, arguments.overrides)))
        for with_csv in (False, True):
            result = measure(scenario, workdir / ("csv" if with_csv else "bare"), options, with_csv)
            print(f"{'CSV of every row' if with_csv else 'no observer':16s}: {result['instances']} FMUs, "
                  f"{result['columns']} columns, {result['steps']} steps: wall {result['wall']:.1f} µs/step, "
                  f"inside FMUs {result['fmus']:.1f} µs/step, master overhead {result['master']:.1f} µs/step; "
                  f"whole run {result['run']:.2f} s")


if __name__ == "__main__":
    main()
