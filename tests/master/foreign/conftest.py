"""The foreign-style test FMUs (tests.master.foreign.builders), built once per session."""
from __future__ import annotations

from pathlib import Path

import pytest

from tests.master.foreign.builders import session_fmu_dir


@pytest.fixture(scope="session")
def foreign_fmu_dir(tmp_path_factory) -> Path:
    """The folder of the foreign FMUs, <Name>.fmu each (see builders.py for their variables);
    built once a session, however many conftests declare this fixture through session_fmu_dir."""
    return session_fmu_dir(tmp_path_factory)
