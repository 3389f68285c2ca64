"""The committed scenario folders are what ssp/make_scenarios.py writes, and they validate."""
import importlib.util
import subprocess
import sys

from tests.conftest import REPO

_spec = importlib.util.spec_from_file_location("make_scenarios", REPO / "ssp" / "make_scenarios.py")
make_scenarios = importlib.util.module_from_spec(_spec)  # a script of ssp/, not a package
sys.modules["make_scenarios"] = make_scenarios  # its dataclasses look their module up there
_spec.loader.exec_module(make_scenarios)


def test_committed_scenarios_are_what_the_generator_writes(tmp_path):
    for scenario in make_scenarios.SCENARIOS:
        for name, text in make_scenarios.scenario_files(scenario).items():
            assert (REPO / "ssp" / scenario.name / name).read_text() == text, f"{scenario.name}/{name}"
        committed = {p.name for p in (REPO / "ssp" / scenario.name).iterdir()}
        assert committed == set(make_scenarios.scenario_files(scenario)), scenario.name


def test_every_scenario_validates(archives):
    for name, archive in archives.items():
        done = subprocess.run([sys.executable, "-m", "master", "validate", str(archive)],
                              capture_output=True, text=True)
        assert done.returncode == 0, (name, done.stdout, done.stderr)
