"""Shared fixtures: the project's FMUs built once per test session."""
from pathlib import Path

import pytest

from master.build import build_fmus, fmu_sources, repository_root

REPO = repository_root()


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory) -> dict[str, Path]:
    """{name: path to the built .fmu} for every FMU source in fmus/."""
    out = tmp_path_factory.mktemp("fmus")
    names = list(fmu_sources(REPO / "fmus"))
    paths = build_fmus(REPO, out, names)
    return dict(zip(names, paths))
