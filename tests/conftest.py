"""Shared fixtures: the project's FMUs built once per test session, and what FMUs log."""
import logging
import os
import sys
from pathlib import Path

import pytest
import scipy.linalg  # noqa: F401 -- loads scipy's own OpenBLAS now, so that the one-thread
# limit below covers it too (the LQR FMU would load it later, outside the limit)
from hypothesis import settings
from threadpoolctl import threadpool_limits

from master.build import build_fmus, fmu_sources, repository_root

REPO = repository_root()

# The controllers work on 10x10..30x30 matrices, where multi-threaded OpenBLAS is 25x slower
# than one thread on this 2-core machine (LQR sample: 8 ms against 0.35 ms). `master run`
# limits BLAS the same way.
threadpool_limits(limits=1, user_api="blas")

# Property tests draw the same examples on every run and every machine: derandomized (the
# examples follow from each test's own code, whatever --hypothesis-seed says) and without the
# example database, so that nothing depends on a .hypothesis/ folder left by earlier runs.
settings.register_profile("repository", derandomize=True, database=None)
settings.load_profile("repository")


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory) -> dict[str, Path]:
    """{name: path to the built .fmu} for every FMU source in fmus/."""
    out = tmp_path_factory.mktemp("fmus")
    names = list(fmu_sources(REPO / "fmus"))
    paths = build_fmus(REPO, out, names)
    return dict(zip(names, paths))


@pytest.fixture
def fmu_messages(capfd, caplog):
    """A function returning what the FMUs have logged during the test. pythonfmu keeps the
    logger callback of the first instance of the process: FMPy's default prints to stdout,
    the master's forwards to the 'master.fmu' Python logger; read both."""
    caplog.set_level(logging.INFO, logger="master.fmu")

    def read() -> str:
        captured = capfd.readouterr()
        return "\n".join([captured.out, captured.err, *(r.getMessage() for r in caplog.records)])
    return read


def pytest_sessionfinish(session, exitstatus):
    session.config.stash[_EXIT_STATUS] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """End the process with pytest's own exit status, without interpreter teardown: the
    pythonfmu FMUs loaded by the tests cannot be unloaded, and tearing the interpreter down
    under them sometimes aborts ("corrupted double-linked list") after every test has run
    (the master's CLI ends its process the same way, master/cli.py)."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(config.stash.get(_EXIT_STATUS, 1))


_EXIT_STATUS = pytest.StashKey[int]()
