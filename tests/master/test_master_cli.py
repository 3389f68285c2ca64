"""The CLI end to end, through a subprocess as a user calls it."""
from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import master
from master.pack import pack_scenarios


def master_command(*arguments: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "master", *arguments], cwd=cwd, capture_output=True,
                          text=True, timeout=120)


@pytest.fixture
def archive(kit, chain, fmu_dir, tmp_path) -> Path:
    chain.ssv["integrator"] = ("integrator.ssv", {"x0": 2.0})
    return kit.zip_folder(chain.write(tmp_path / "chain", fmu_dir), tmp_path / "chain.ssp")


def test_run_writes_results_summary_and_plot(archive, kit, tmp_path):
    done = master_command("run", str(archive), "--out", "out", "--algorithm", "jacobi", "--step", "0.05",
                          "--set", "gain.k=3", "--plot", "gain.*", "--output", "clock.t",
                          "--output", "gain.y", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    assert "chain: completed" in done.stdout
    header, rows = kit.read_results(tmp_path / "out" / "results.csv")
    assert header == ["time", "clock.t", "gain.y"] and len(rows) == 21
    assert [row[2] for row in rows[2:]] == [3 * row[1] for row in rows[1:-1]]  # Jacobi, k = 3
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["steps"] == 20
    assert summary["algorithm"] == "jacobi" and summary["step_size"] == 0.05
    assert summary["metrics"]["plots"]["files"] == ["plot_1.png"]
    assert (tmp_path / "out" / "plot_1.png").read_bytes()[:4] == b"\x89PNG"


def test_run_stopped_by_an_fmu_exits_3_with_results_kept(kit, fmu_dir, tmp_path):
    scenario = (kit.Scenario().add("clock", "MtClock").add("faulty", "MtFaulty", fail_at=0.25, mode=2)
                .connect("clock.t", "faulty.u")).write(tmp_path / "faulty", fmu_dir)
    done = master_command("run", str(scenario), "--quiet", cwd=tmp_path)
    assert done.returncode == 3
    assert done.stderr.count("\n") == 1
    assert "faulty: fmi2DoStep returned Fatal at t=0.30000000000000004 s" in done.stderr
    assert "raising at t=0.30000000000000004" in done.stderr
    out = tmp_path / "results" / "faulty"
    _, rows = kit.read_results(out / "results.csv")
    assert rows[-1][0] == pytest.approx(0.3)
    assert json.loads((out / "summary.json").read_text())["status"] == "stopped by FMU"
    assert "raising" in (out / "fmu.log").read_text()


def test_run_an_fmu_ended_exits_0_on_one_line(kit, fmu_dir, tmp_path):
    """pythonfmu's Discard comes with fmi2Terminated true: the FMU ended the run."""
    scenario = (kit.Scenario().add("clock", "MtClock").add("faulty", "MtFaulty", fail_at=0.25, mode=1)
                .connect("clock.t", "faulty.u")).write(tmp_path / "faulty", fmu_dir)
    done = master_command("run", str(scenario), "--quiet", cwd=tmp_path)
    assert done.returncode == 0 and done.stderr == ""
    assert done.stdout == ("faulty: terminated: faulty ended the simulation at t=0.30000000000000004 s after 3 steps"
                           " -> results/faulty\n")
    summary = json.loads((tmp_path / "results" / "faulty" / "summary.json").read_text())
    assert (summary["status"], summary["ended_by"], summary["failure"]) == ("terminated", ["faulty"], None)


def test_validate_and_info(archive, tmp_path):
    done = master_command("validate", str(archive), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "valid; 3 components, 2 connections, 10 steps of 0.1 s with gauss-seidel in the order " \
           "gain -> clock -> integrator" in done.stdout
    done = master_command("info", str(archive), cwd=tmp_path)
    assert done.returncode == 0
    for text in ("gain: resources/MtGain.fmu", "clock.t -> gain.u", "gain.k = 2.0",
                 "integrator.x0 = 2.0 (integrator.ssv:", "step 0.1 s"):
        assert text in done.stdout
    assert list(tmp_path.iterdir()) == [tmp_path / "chain", archive]  # nothing else written


def test_bad_input_exit_2_one_line_and_traceback_only_with_debug(tmp_path):
    (tmp_path / "broken.ssp").write_bytes(b"not a zip")
    done = master_command("validate", "broken.ssp", cwd=tmp_path)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    done = master_command("validate", "--debug", "broken.ssp", cwd=tmp_path)
    assert done.returncode == 2 and "Traceback" in done.stderr


def test_usage_errors_help_and_version(tmp_path):
    done = master_command("run", cwd=tmp_path)
    assert done.returncode == 2 and done.stderr.count("\n") == 1
    assert master_command("run", "x.ssp", "--algorithm", "newton", cwd=tmp_path).returncode == 2
    for command in ([], ["run"], ["validate"], ["info"], ["build"]):
        assert master_command(*command, "--help", cwd=tmp_path).returncode == 0
    done = master_command("--version", cwd=tmp_path)
    assert done.returncode == 0 and done.stdout.strip() == f"master {master.__version__}"


def test_pack_scenarios_from_folders_and_built_fmus(kit, chain, fmu_dir, tmp_path):
    folder = tmp_path / "ssp" / "chain"
    folder.mkdir(parents=True)
    chain.ssv["gain"] = ("gain.ssv", {"k": 4.0})
    (folder / "SystemStructure.ssd").write_text(chain.ssd())
    (folder / "gain.ssv").write_text(kit.ssv_file({"k": 4.0}))
    chain.add("busy", "MtBusy")  # a variant with one more component, whose FMU is packed too
    (folder / "Twin.ssd").write_text(chain.ssd())
    packed = pack_scenarios(tmp_path / "ssp", fmu_dir, tmp_path / "build" / "ssp")
    assert packed == [tmp_path / "build" / "ssp" / "chain.ssp"]
    with zipfile.ZipFile(packed[0]) as archive:
        assert sorted(archive.namelist()) == ["SystemStructure.ssd", "Twin.ssd", "gain.ssv", "resources/MtBusy.fmu",
                                              "resources/MtClock.fmu", "resources/MtGain.fmu",
                                              "resources/MtIntegrator.fmu"]
    for variant in ([], ["--variant", "Twin"]):
        done = master_command("validate", str(packed[0]), *variant, cwd=tmp_path)
        assert done.returncode == 0, done.stderr
    assert "4 components" in done.stdout


def test_an_abbreviated_option_is_refused_not_guessed(archive, tmp_path):
    done = master_command("run", str(archive), "--algo", "jacobi", cwd=tmp_path)
    assert done.returncode == 2
    assert done.stderr == "master: unrecognized arguments: --algo jacobi (see master --help)\n"


@pytest.mark.parametrize("out", ["/etc/passwd/x", "/proc/forbidden"])
def test_an_os_error_on_the_users_path_is_bad_input_in_one_line(archive, tmp_path, out):
    done = master_command("run", str(archive), "--out", out, "--quiet", cwd=tmp_path)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr and "Errno" not in done.stderr
    assert done.stderr.startswith(f"master: {out}")


def test_info_of_an_fmu_says_what_it_is(built_fmus, tmp_path):
    done = master_command("info", str(built_fmus["plant"]), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert f"version: {master.__version__}" in done.stdout
    assert f"generation tool: fsr-cosim {master.__version__} with PythonFMU" in done.stdout
    assert "annotation fsr-cosim: Build version=" in done.stdout and "digest=" in done.stdout


def test_a_full_disk_is_bad_input_naming_the_file(archive, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.csv").symlink_to("/dev/full")  # every write fails with ENOSPC
    done = master_command("run", str(archive), "--out", str(out), "--quiet", cwd=tmp_path)
    assert done.returncode == 2
    assert done.stderr == f"master: {out / 'results.csv'}: no space left on device\n"
