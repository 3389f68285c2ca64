"""The scenarios of ssp/ packed with the FMUs built for the test session."""
from pathlib import Path

import pytest

from master.pack import pack_scenarios
from tests.conftest import REPO


@pytest.fixture(scope="session")
def archives(built_fmus, tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("ssp")
    fmu_dir = next(iter(built_fmus.values())).parent
    return {path.stem: path for path in pack_scenarios(REPO / "ssp", fmu_dir, out)}
