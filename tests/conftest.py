"""Shared fixtures: the project's FMUs built once per test session, and what FMUs log."""
import logging
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from hypothesis import settings

from fsr_cosim.build import fmu_sources, repository_root
from fsr_cosim.runs import single_threaded_blas

REPO = repository_root()

@pytest.fixture(scope="session", autouse=True)
def blas_on_one_thread():
    """BLAS on one thread for the whole session, as `master run` has it (fsr_cosim.runs)."""
    with single_threaded_blas():
        yield

# Property tests draw the same examples on every run and every machine: derandomized (the
# examples follow from each test's own code, whatever --hypothesis-seed says) and without the
# example database, so that nothing depends on a .hypothesis/ folder left by earlier runs.
settings.register_profile("repository", derandomize=True, database=None)
settings.load_profile("repository")


@pytest.fixture(scope="session")
def session_build(tmp_path_factory) -> subprocess.CompletedProcess:
    """`master build --repo REPO --out OUT` into a session folder, run once as a user runs it
    (the FMUs in OUT/fmus, the scenarios in OUT/ssp); the finished process, out in .args[-1]."""
    out = tmp_path_factory.mktemp("build")
    done = subprocess.run([sys.executable, "-m", "master", "build", "--repo", str(REPO), "--out", str(out)],
                          cwd=out, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return done


@pytest.fixture(scope="session")
def built_fmus(session_build) -> dict[str, Path]:
    """{name: path to the built .fmu} for every FMU source in fmus/."""
    out = Path(session_build.args[-1]) / "fmus"
    return {name: out / f"{name}.fmu" for name in fmu_sources(REPO / "fmus")}


@pytest.fixture(scope="session")
def archives(session_build) -> dict[str, Path]:
    """{name: .ssp} of every scenario of ssp/, packed with the session's FMUs."""
    return {path.stem: path for path in (Path(session_build.args[-1]) / "ssp").glob("*.ssp")}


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


@pytest.hookimpl(tryfirst=True)
def pytest_configure(config):
    """Every tmp_path of the session in one folder of its own (unless --basetemp names one),
    removed when the session passes and kept, with its place printed, when it fails: a green
    run leaves nothing in the temporary folder."""
    if config.option.basetemp is None:
        config.option.basetemp = tempfile.mkdtemp(prefix="fsr-tests-")
        config.stash[_OWN_BASETEMP] = Path(config.option.basetemp)


def pytest_sessionfinish(session, exitstatus):
    session.config.stash[_EXIT_STATUS] = int(exitstatus)
    own = session.config.stash.get(_OWN_BASETEMP, None)
    if own is None:
        return
    if exitstatus == 0:
        shutil.rmtree(own, ignore_errors=True)
    else:
        print(f"\nthe failed session's temporary files are kept in {own}", file=sys.stderr)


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
_OWN_BASETEMP = pytest.StashKey[Path]()
