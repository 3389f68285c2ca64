"""Every built FMU in a plain C program that links no Python and preloads nothing: it loads,
instantiates twice, steps, exits 0, and gives FMPy's results."""
import numpy as np
import pytest
from fmpy import simulate_fmu

pytestmark = pytest.mark.slow  # FMU processes of other hosts, many of them

FMUS = ("plant", "target", "tracker", "lqr")
T = 1e-3
STEPS = 20


def outputs(extracted):
    return [v.name for v in extracted.md.modelVariables if v.causality == "output"]


@pytest.mark.parametrize("name", FMUS)
def test_a_c_host_runs_two_instances_and_gets_fmpys_results(name, c_host, extracted, built_fmus):
    fmu = extracted[name]
    names = outputs(fmu)
    run = [f"run:{STEPS}:0:{T}:{fmu.refs(*names)}"]
    start = ["instantiate", "setup:0", "enter", "exit"]
    done = fmu.run(c_host, *start, *run, *start, *run, "use:0", "terminate", "free", "use:1", "terminate", "free")
    assert done.returncode == 0, done.log
    assert [status for _, status in done.statuses] == ["instance", *["OK"] * 4, "instance", *["OK"] * 4,
                                                      "instance", "OK", "done", "instance", "OK", "done"], done.log
    first, second = np.array(done.rows[:STEPS]), np.array(done.rows[STEPS:])
    assert first.shape == (STEPS, 1 + len(names)) and np.array_equal(first, second)
    theirs = simulate_fmu(str(built_fmus[name]), start_time=0.0, stop_time=STEPS * T, step_size=T,
                          output_interval=T, output=names)
    assert len(theirs) == STEPS + 1
    for column, variable in enumerate(names, start=1):
        np.testing.assert_allclose(first[:, column], theirs[variable][1:], rtol=1e-15, atol=1e-15, err_msg=variable)
    assert np.isfinite(first).all()


@pytest.mark.parametrize("name", ["plant", "lqr"])
def test_threads_of_a_c_host_step_their_own_instances_at_once(name, c_host, extracted):
    """Four threads of a host without Python instantiate and step at the same time: the
    interpreter is started once, each call takes the GIL; each thread gets one thread's results."""
    fmu = extracted[name]
    refs = fmu.refs(*outputs(fmu)[:64])
    alone = fmu.run(c_host, f"threads:1:{STEPS}:{T}:{refs}")
    together = fmu.run(c_host, f"threads:4:{STEPS}:{T}:{refs}")
    assert alone.returncode == 0 and together.returncode == 0, together.log
    assert alone.statuses[-1][1] == "OK" and together.statuses[-1][1] == "OK", together.log
    assert len(together.rows) == 4 and all(row[1:] == alone.rows[0][1:] for row in together.rows)
