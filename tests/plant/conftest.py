"""Fixtures of the plant's tests."""
import pytest

from fsr import native


@pytest.fixture(scope="session")
def kernel_folder(tmp_path_factory):
    """A kernel compiled from the current sources (as `master build` compiles it), in a
    folder of the session: the source tree holds none."""
    folder = tmp_path_factory.mktemp("kernel")
    native.build_kernel(folder)
    return folder
