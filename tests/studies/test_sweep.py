"""`master sweep` on Dask, judged by the decay scenario's exact docking predicate
(tests/studies/conftest.py): a grid over a parameter and a coupling option, and bisections
towards either end, on a LocalCluster and on a scheduler started here on loopback."""
from __future__ import annotations

import csv
import json

import pytest

from fsr_cosim.runs import RunRequest
from fsr_cosim.search import BisectSpec
from fsr_cosim.sweep import sweep
from fsr_cosim.sweep_files import SWEEP_CSV, SWEEP_JSON, SWEEP_PNG
from fsr_cosim.sweep_keys import apply, parse_bisect, parse_vary, typed
from master.api import CouplingOption, Override, RunOptions
from master.cli import main
from master.errors import SspError

pytestmark = pytest.mark.slow
T, STOP = 0.05, 1.5


def rows_of(folder):
    with open(folder / SWEEP_CSV, newline="") as file:
        return list(csv.DictReader(file))


def test_a_grid_sweep_runs_every_combination_and_judges_each(decay_scenario, decay_docks, tmp_path):
    base = RunRequest(decay_scenario, RunOptions(step_size=T))
    vary = [parse_vary("tracker.rate=5,10,39"), parse_vary("step=0.05,0.1")]
    lines = sweep(base, vary, None, tmp_path, workers=2, progress=False)
    assert len(lines) == 6
    rows = rows_of(tmp_path)
    assert [(r["tracker.rate"], r["step"]) for r in rows] == [(a, b) for a in ("5", "10", "39") for b in ("0.05", "0.1")]
    for row in rows:
        assert (row["docked"] == "True") == decay_docks(float(row["step"]), float(row["tracker.rate"]), STOP), row
        if row["docked"] == "True":
            assert float(row["settling_time_s"]) <= 1.0 and row["outcome"].startswith("docked")
    assert {r["docked"] for r in rows} == {"True", "False"}  # the grid crosses the boundary
    assert (tmp_path / SWEEP_PNG).read_bytes()[:4] == b"\x89PNG"
    document = json.loads((tmp_path / SWEEP_JSON).read_text())
    assert document["vary"] == ["tracker.rate", "step"] and document["bisect"] is None


@pytest.mark.parametrize("ends, edge", [("10:40", (34.2, 34.4)), ("10:2", (5.6, 5.7))])
def test_a_bisection_finds_the_boundary_from_the_docking_end(decay_scenario, decay_docks, tmp_path, ends, edge):
    """At T = 0.05 s the decay docks when |1 - rate T|^21 < 1e-3 (the sample at t_20 = 1 s),
    for rates in (5.606, 34.39) /s: from 10 towards 40 the upper edge, from 10 towards 2 the
    lower one."""
    base = RunRequest(decay_scenario, RunOptions(step_size=T))
    line, = sweep(base, [], parse_bisect(f"tracker.rate={ends}", 0.01, 2), tmp_path, workers=2, progress=False)
    bracket = line.search.result()
    docking, failing = bracket.largest_docking, bracket.smallest_failing
    assert decay_docks(T, docking, STOP) and not decay_docks(T, failing, STOP)
    assert max(docking, failing) / min(docking, failing) <= 1.01
    assert edge[0] < docking < edge[1]
    for run in line.runs:
        assert run["docked"] == decay_docks(T, run["value"], STOP), run


def test_the_cli_sweep_on_a_running_scheduler_with_coupling_options(decay_scenario, scheduler_address,
                                                                    tmp_path, capsys):
    code = main(["sweep", str(decay_scenario), "--step", str(T), "--vary", "delay:tracker=0,1",
                 "--set", "tracker.rate=10", "--scheduler", scheduler_address, "--out", str(tmp_path), "--quiet"])
    assert code == 0, capsys.readouterr().err
    rows = rows_of(tmp_path)
    assert [r["delay:tracker"] for r in rows] == ["0", "1"]
    assert all(r["docked"] == "True" for r in rows)  # a delay on an output no one reads changes nothing
    summary = json.loads((tmp_path / "runs" / "delay_tracker=1" / "run" / "summary.json").read_text())
    assert summary["delays"] == {"tracker": 1} and summary["parameters"]["tracker.rate"] == 10.0
    assert "-> " in capsys.readouterr().out


def test_keys_set_what_they_name_as_typed_options():
    base = RunRequest(scenario=None)
    assert apply(base, "step", 0.002).options.step_size == 0.002
    assert apply(base, "algorithm", "jacobi").options.algorithm == "jacobi"
    delay, = apply(base, "delay:lqr", 1).options.delays
    assert (delay.component, delay.value) == ("lqr", 1) and isinstance(delay, CouplingOption)
    rate, = apply(base, "rate:lqr", 5).options.rates
    assert (rate.component, rate.value) == ("lqr", 5)
    assert apply(base, "plant.EI1", 8000.0).options.overrides == (Override("plant", "EI1", 8000.0),)
    assert apply(base, "plant.EI1+plant.EI2", 8000).options.overrides == (Override("plant", "EI1", 8000),
                                                                          Override("plant", "EI2", 8000))


def test_command_line_values_are_read_as_numbers_where_they_are_numbers():
    assert [typed(text) for text in ("1", "-2", "0.05", "1e3", "jacobi")] == [1, -2, 0.05, 1000.0, "jacobi"]
    assert parse_vary("rate:lqr=1,2,5") == ("rate:lqr", (1, 2, 5))


@pytest.mark.parametrize("text", ["nothing", "plant.EI1=", "plant=1,2", "delay:=1", "plant.EI1=1,1",
                                  "plant.EI1+plant=1,2"])
def test_a_bad_vary_is_refused(text):
    with pytest.raises(SspError, match="--vary"):
        parse_vary(text)


@pytest.mark.parametrize("text", ["step=1:1", "step=0:1", "step=a:b", "step=1e-3", "x=1:2"])
def test_a_bad_bisect_is_refused(text):
    with pytest.raises(SspError, match="--bisect"):
        parse_bisect(text, 0.05, 2)


def test_the_bisected_key_cannot_also_vary(decay_scenario, tmp_path):
    with pytest.raises(SspError, match="also varied"):
        sweep(RunRequest(decay_scenario), [parse_vary("step=0.1,0.2")], BisectSpec("step", 0.01, 0.3), tmp_path)


def test_a_bisection_whose_ends_both_dock_says_so(decay_scenario, decay_docks, tmp_path):
    """From 10 /s to 20 /s at T = 0.05 s every run docks: the line reports the docking end,
    no failing one, after its two runs, and the figure is drawn all the same."""
    line, = sweep(RunRequest(decay_scenario, RunOptions(step_size=T)), [], parse_bisect("tracker.rate=10:20", 0.05, 2),
                  tmp_path, workers=1, progress=False)
    bracket = line.search.result()
    assert bracket.largest_docking == 20.0 and bracket.smallest_failing is None and len(line.runs) == 2
    assert (tmp_path / SWEEP_PNG).read_bytes()[:4] == b"\x89PNG"
