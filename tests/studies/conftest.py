"""Fixtures of the stability-map tests: a cheap scenario whose docking threshold is known
(one MsDecay FMU named "tracker", see fmus/ms_decay.py) and its exact docking predicate."""
from __future__ import annotations

import math
from pathlib import Path

import pytest


FMU_SOURCE = Path(__file__).parent / "fmus" / "ms_decay.py"
SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
 xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" version="1.0" name="decay">
<ssd:System name="system"><ssd:Elements>
<ssd:Component name="tracker" source="resources/MsDecay.fmu"><ssd:Connectors>
<ssd:Connector name="e[1]" kind="output"><ssc:Real/></ssd:Connector>
<ssd:Connector name="e[2]" kind="output"><ssc:Real/></ssd:Connector>
<ssd:Connector name="e[3]" kind="output"><ssc:Real/></ssd:Connector>
</ssd:Connectors></ssd:Component>
</ssd:Elements></ssd:System>
<ssd:DefaultExperiment startTime="0.0" stopTime="1.5"/>
</ssd:SystemStructureDescription>
"""


@pytest.fixture(scope="session")
def decay_scenario(tmp_path_factory) -> Path:
    """The unpacked scenario folder "decay" (stop 1.5 s) holding the built MsDecay FMU."""
    from pythonfmu import FmuBuilder
    folder = tmp_path_factory.mktemp("scenarios") / "decay"
    (folder / "resources").mkdir(parents=True)
    FmuBuilder.build_FMU(FMU_SOURCE, dest=folder / "resources")
    (folder / "SystemStructure.ssd").write_text(SSD, encoding="utf-8")
    return folder


@pytest.fixture(scope="session")
def decay_docks():
    """The exact docking predicate of the decay scenario, docks(period, rate, stop)."""
    return _decay_docks


def _decay_docks(period: float, rate: float, stop: float) -> bool:
    """Whether the decay scenario docks at T = `period` (s). MsDecay is sampled (it declares
    feedthrough), so, as for every sampled FMU (docs/metrics.md), the value it computes in the
    step from t_j, (1 - rate*T)^(j+1), is its sample at t_j. It docks when the first j with
    |1 - rate*T|^(j+1) < 1e-3 exists within the run (j + 1 <= n, n = ceil(stop/T) steps) and
    has t_j = j*T <= 1 s; later samples stay below since |1 - rate*T| < 1 there."""
    ratio = abs(1.0 - rate * period)
    if ratio >= 1.0:
        return False
    steps = math.ceil(stop / period - 1e-9)
    first = next((j for j in range(steps) if ratio ** (j + 1) < 1e-3), None)
    return first is not None and first * period <= 1.0 + 1e-9 * period


@pytest.fixture(scope="session")
def docking_case2(archives) -> Path:
    """docking_case2.ssp packed with the FMUs built for the test session."""
    return archives["docking_case2"]


@pytest.fixture(scope="session")
def scheduler_address(tmp_path_factory):
    """A Dask scheduler with one worker process on loopback, as a user's cluster would be,
    its temporary files in a folder of the session's."""
    import dask
    from distributed import LocalCluster
    temporary = str(tmp_path_factory.mktemp("scheduler"))
    with dask.config.set({"temporary-directory": temporary}), LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=":0", env={"TMPDIR": temporary}, local_directory=temporary) as cluster:
        yield cluster.scheduler_address
