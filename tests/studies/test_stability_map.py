"""The stability map end to end on Dask: a LocalCluster made by make_map, and a scheduler
started here on loopback given to `master map --scheduler`; both on real FMU runs."""
from __future__ import annotations

import csv
import json

import pytest

from master.cli import main

pytestmark = pytest.mark.slow
from fsr_cosim.stability import DEFAULT_VARIANTS, Variant
from master.plan import Override
from fsr_cosim.stability_map import MAP_CSV, MAP_JSON, MAP_PNG, MapSettings, make_map

T_MIN, T_MAX, STOP = 0.01, 0.3, 1.5


def assert_bracket_is_exact(line: dict, rate: float, docks, tolerance: float) -> None:
    """The map's line brackets the decay scenario's threshold, judged by its exact predicate."""
    lo, hi = line["largest_docking_T_s"], line["smallest_failing_T_s"]
    assert docks(lo, rate, STOP) and not docks(hi, rate, STOP)
    assert hi / lo <= 1 + tolerance
    for probe in line["probes"]:  # every run's verdict is the predicate's
        assert probe["docks"] == docks(probe["period"], rate, STOP), probe


def test_local_cluster_map_of_two_variants(decay_scenario, decay_docks, tmp_path):
    variants = (Variant("slow", "rate 10 /s", (Override("tracker", "rate", 10.0),)),
                Variant("fast", "rate 20 /s", (Override("tracker", "rate", 20.0),)))
    # stop_time None: the scenario's own stopTime, 1.5 s (= STOP)
    settings = MapSettings(t_min=T_MIN, t_max=T_MAX, tolerance=0.1, grid_points=2, stop_time=None)
    lines = make_map(decay_scenario, variants, settings, tmp_path, workers=2, progress=False)
    document = json.loads((tmp_path / MAP_JSON).read_text())
    by_name = {line["variant"]: line for line in document["variants"]}
    assert_bracket_is_exact(by_name["slow"], 10.0, decay_docks, 0.1)
    assert_bracket_is_exact(by_name["fast"], 20.0, decay_docks, 0.1)
    # thresholds 0.137 s and 0.078 s (from the predicate): the variants really differ
    assert by_name["fast"]["smallest_failing_T_s"] < by_name["slow"]["largest_docking_T_s"]
    assert [line.bracket.largest_docking for line in lines] == \
        [by_name["slow"]["largest_docking_T_s"], by_name["fast"]["largest_docking_T_s"]]
    with open(tmp_path / MAP_CSV, newline="") as file:
        table = list(csv.DictReader(file))
    assert [row["variant"] for row in table] == ["slow", "fast"]
    assert float(table[0]["largest_docking_T_s"]) == by_name["slow"]["largest_docking_T_s"]
    assert int(table[1]["runs"]) == len(by_name["fast"]["probes"])
    assert (tmp_path / MAP_PNG).stat().st_size > 5000
    # one folder per run with its summary, no CSV
    runs = sorted((tmp_path / "runs" / "fast").iterdir())
    assert len(runs) == len(by_name["fast"]["probes"])
    for folder in runs:
        summary = json.loads((folder / "summary.json").read_text())
        assert summary["step_size"] == float(folder.name.removeprefix("step_"))
        assert summary["stop_time"] == STOP
        assert not (folder / "results.csv").exists()


def test_cli_map_on_a_running_scheduler(decay_scenario, decay_docks, scheduler_address, tmp_path, capsys):
    code = main(["map", str(decay_scenario), "--variants", "base", "--t-min", str(T_MIN),
                 "--t-max", str(T_MAX), "--stop", str(STOP), "--tolerance", "0.2",
                 "--scheduler", scheduler_address, "--out", str(tmp_path), "--quiet"])
    assert code == 0, capsys.readouterr().err
    line, = json.loads((tmp_path / MAP_JSON).read_text())["variants"]
    assert_bracket_is_exact(line, 10.0, decay_docks, 0.2)  # "base": the FMU's default rate 10 /s
    assert "base: docks up to T=" in capsys.readouterr().out


def test_cli_map_of_an_ssp_variant(decay_scenario, decay_docks, scheduler_address, tmp_path, capsys):
    """--variant names the scenario's SSD (not a prefix of --variants): the runs read it."""
    import shutil
    scenario = shutil.copytree(decay_scenario, tmp_path / "decay")
    (scenario / "Twin.ssd").write_text((scenario / "SystemStructure.ssd").read_text())
    (scenario / "SystemStructure.ssd").write_text("<not an ssd")
    arguments = ["map", str(scenario), "--variants", "base", "--t-min", str(T_MIN), "--t-max", str(T_MAX),
                 "--stop", str(STOP), "--tolerance", "0.2", "--scheduler", scheduler_address, "--quiet"]
    assert main([*arguments, "--out", str(tmp_path / "default")]) == 2
    assert "SystemStructure.ssd:1" in capsys.readouterr().err
    assert main([*arguments, "--variant", "Twin", "--out", str(tmp_path / "twin")]) == 0, capsys.readouterr().err
    document = json.loads((tmp_path / "twin" / MAP_JSON).read_text())
    assert document["settings"]["ssd_variant"] == "Twin"
    assert_bracket_is_exact(document["variants"][0], 10.0, decay_docks, 0.2)


def test_cli_map_of_docking_case2_reports_what_failing_runs_did(docking_case2, scheduler_address, tmp_path):
    # 50 ms runs cannot dock (docking is decided at 1 s); Jacobi diverges within a few steps
    code = main(["map", str(docking_case2), "--variants", "base,jacobi", "--t-min", "1e-3",
                 "--t-max", "2e-3", "--stop", "0.05", "--scheduler", scheduler_address,
                 "--out", str(tmp_path), "--quiet"])
    assert code == 0
    with open(tmp_path / MAP_CSV, newline="") as file:
        base, jacobi = csv.DictReader(file)
    assert (base["largest_docking_T_s"], base["smallest_failing_T_s"], base["runs"]) == ("", "0.001", "2")
    assert base["failing_run"].startswith("not settled (final error")
    assert jacobi["algorithm"] == "jacobi"
    assert jacobi["failing_run"].startswith(("diverged at t=", "stopped by FMU at t="))


def test_every_default_variant_is_a_valid_run_of_docking_case2(docking_case2, capsys):
    for variant in DEFAULT_VARIANTS:
        argv = ["validate", str(docking_case2), *[a for o in variant.overrides for a in ("--set", str(o))]]
        argv += ["--algorithm", variant.algorithm] if variant.algorithm else []
        assert main(argv) == 0, (variant.name, capsys.readouterr())


def test_a_variant_setting_an_unknown_parameter_stops_the_map(decay_scenario, tmp_path):
    settings = MapSettings(t_min=T_MIN, t_max=T_MAX, tolerance=0.1, grid_points=2, stop_time=STOP)
    from fsr_cosim.sweep import SweepError
    with pytest.raises(SweepError, match="tracker.nope"):
        make_map(decay_scenario, (Variant("bad", "", (Override("tracker", "nope", 1),)),), settings, tmp_path,
                 workers=1, progress=False)
