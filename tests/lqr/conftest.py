"""Fixtures of the LQR's tests."""
from pathlib import Path

import pytest

from fsr.native import lqr as lqr_native
from fsr.robot import Robot
from fsr.vibration_model import DesignModel


@pytest.fixture(scope="session")
def robot() -> Robot:
    """The paper's robot, Eq. (65)."""
    return Robot()


@pytest.fixture(scope="session")
def design(robot) -> DesignModel:
    """The LQR's design model of the paper's robot, fitted once for the session."""
    return DesignModel(robot)


@pytest.fixture(scope="session")
def kernel(tmp_path_factory) -> Path:
    """The folder of an LQR kernel compiled from the current source, as `master build`
    compiles it into the FMUs (into a folder of the session: the source tree holds none)."""
    folder = tmp_path_factory.mktemp("lqr_kernel")
    lqr_native.build_lqr_kernel(folder)
    assert lqr_native.library(folder) is not None
    return folder
