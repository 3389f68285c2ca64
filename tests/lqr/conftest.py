"""Fixtures of the LQR's tests."""
from pathlib import Path

import pytest

from fsr import lqr_native


@pytest.fixture(scope="session")
def kernel(tmp_path_factory) -> Path:
    """The folder of an LQR kernel compiled from the current source, as `master build`
    compiles it into the FMUs (into a folder of the session: the source tree holds none)."""
    folder = tmp_path_factory.mktemp("lqr_kernel")
    lqr_native.build_lqr_kernel(folder)
    assert lqr_native.library(folder) is not None
    return folder
