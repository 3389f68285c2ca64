"""ssp/make_scenarios.py as a module (a script of ssp/, not an importable package)."""
import importlib.util
import sys

from tests.conftest import REPO

_spec = importlib.util.spec_from_file_location("make_scenarios", REPO / "ssp" / "make_scenarios.py")
make_scenarios = importlib.util.module_from_spec(_spec)
sys.modules["make_scenarios"] = make_scenarios  # its dataclasses look their module up there
_spec.loader.exec_module(make_scenarios)
