"""The engine on test FMUs of known behaviour: time grid, algorithms, transformations,
parameters, status paths, observer stops, delay and rate."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

import master.engine
import master.plan
from master.description import CouplingOption
from master.errors import SspError
from master.observers import Observer
from master.plan import Override, RunOptions, prepare


def _run(kit, scenario, fmu_dir, tmp_path, **options):
    outcome = kit.simulate(scenario.write(tmp_path / "scenario", fmu_dir), tmp_path / "out",
                           RunOptions(**options))
    header, rows = kit.read_results(tmp_path / "out" / "results.csv")
    return outcome, {name: kit.column(header, rows, name) for name in header}


def test_gauss_seidel_passes_sampled_outputs_on_without_delay(kit, chain, fmu_dir, tmp_path):
    """The clock is a source of its own time (read at t_k before it steps), the gain sampled
    (its y reaches the integrator in the same step)."""
    outcome, r = _run(kit, chain, fmu_dir, tmp_path)
    assert outcome.status == "completed" and outcome.steps == 10
    assert r["time"] == [k * 0.1 for k in range(11)]
    assert r["clock.t"][1:] == [0.1 * k + 0.1 for k in range(10)]  # after doStep(t_k): t_k + T
    assert r["gain.u"][1:] == r["clock.t"][:-1] and r["gain.u"][0] == 0.0  # the time t_k of the step
    assert r["gain.y"] == [2 * t for t in r["gain.u"]]
    assert r["integrator.u"] == r["gain.y"]  # same row: no delay
    for k in range(10):  # x(t_k+1) = x(t_k) + T * u(t_k), u being the command of the same step
        assert r["integrator.x"][k + 1] == r["integrator.x"][k] + 0.1 * r["integrator.u"][k + 1]


def test_jacobi_delays_every_sampled_connection_by_exactly_one_sample(kit, chain, fmu_dir, tmp_path):
    outcome, r = _run(kit, chain, fmu_dir, tmp_path, algorithm="jacobi")
    assert outcome.status == "completed"
    assert r["gain.u"][1:] == r["clock.t"][:-1]  # a source's time: as in Gauss-Seidel
    assert r["gain.y"][1:] == [2 * u for u in r["gain.u"][1:]]
    assert r["integrator.u"][1:] == r["gain.y"][:-1]  # the sampled output: one sample late
    assert r["gain.u"][0] == r["clock.t"][0]  # the initial exchange


def test_gauss_seidel_order_lets_the_state_fmu_break_the_loop(kit, fmu_dir, tmp_path):
    scenario = (kit.Scenario().add("plant", "MtIntegrator", x0=1.0).add("controller", "MtGain", k=-1.0)
                .connect("plant.x", "controller.u").connect("controller.y", "plant.u"))
    plan = prepare(scenario.write(tmp_path / "s", fmu_dir), tmp_path / "w", RunOptions())
    assert plan.order == ("controller", "plant")
    outcome, r = _run(kit, scenario, fmu_dir, tmp_path)
    assert outcome.status == "completed"
    assert r["controller.u"][1:] == r["plant.x"][:-1]  # the state at t_k, sampled at t_k
    assert r["plant.u"] == r["controller.y"]  # the command reaches the plant in the same step
    assert r["plant.x"][-1] == pytest.approx(0.9 ** 10, rel=1e-12)


def test_open_chain_consumer_of_a_state_steps_before_it(kit, fmu_dir, tmp_path):
    scenario = (kit.Scenario().add("source", "MtIntegrator", x0=1.0).add("gain", "MtGain")
                .connect("source.x", "gain.u"))
    plan = prepare(scenario.write(tmp_path / "s", fmu_dir), tmp_path / "w", RunOptions())
    assert plan.order == ("gain", "source")


def test_algebraic_loop_is_reported_not_run_and_jacobi_runs_it(kit, fmu_dir, tmp_path):
    scenario = (kit.Scenario().add("a", "MtGain").add("b", "MtGain")
                .connect("a.y", "b.u").connect("b.y", "a.u"))
    folder = scenario.write(tmp_path / "s", fmu_dir)
    with pytest.raises(SspError, match=r"algebraic loop .*a -> b -> a"):
        prepare(folder, tmp_path / "w", RunOptions())
    assert prepare(folder, tmp_path / "w2", RunOptions(algorithm="jacobi")).order == ("a", "b")


def test_linear_transformation_is_applied(kit, fmu_dir, tmp_path):
    scenario = kit.Scenario().add("clock", "MtClock").add("gain", "MtGain").connect(
        "clock.t", "gain.u", factor=3.0, offset=-0.5)
    _, r = _run(kit, scenario, fmu_dir, tmp_path)
    assert r["gain.u"][1:] == [3.0 * t - 0.5 for t in r["clock.t"][:-1]]


def test_parameters_from_inline_set_ssv_file_and_set_option(kit, fmu_dir, tmp_path):
    scenario = (kit.Scenario().add("clock", "MtClock").add("gain", "MtGain")
                .add("integrator", "MtIntegrator", x0=7.0)
                .connect("clock.t", "gain.u").connect("gain.y", "integrator.u"))
    scenario.ssv["gain"] = ("gain.ssv", {"k": 5.0})
    _, r = _run(kit, scenario, fmu_dir, tmp_path)
    assert r["integrator.x"][0] == 7.0
    assert r["gain.y"] == [5.0 * u for u in r["gain.u"]]
    _, r = _run(kit, scenario, fmu_dir, tmp_path / "set",
                overrides=(Override("gain", "k", "-4"), Override("integrator", "x0", "1.5")))
    assert r["integrator.x"][0] == 1.5
    assert r["gain.y"] == [-4.0 * u for u in r["gain.u"]]


def test_time_grid_is_t0_plus_k_step_with_no_drift(kit, fmu_dir, tmp_path):
    """10^3 steps of 1e-3 s from 0.1 s: every t_k the FMU received equals 0.1 + k*1e-3
    exactly (the clock counts mismatches itself), and so does the time of every row; a
    running sum already differs from the 10th step on."""
    steps, every = 1_000, 10
    scenario = kit.Scenario(start=0.1, stop=0.1 + steps * 1e-3, step=1e-3).add("clock", "MtClock")
    outcome = kit.simulate(scenario.write(tmp_path / "s", fmu_dir), tmp_path / "out", every=every)
    header, rows = kit.read_results(tmp_path / "out" / "results.csv")
    r = {name: kit.column(header, rows, name) for name in header}
    assert outcome.status == "completed" and outcome.steps == steps
    assert r["clock.grid_errors"][-1] == 0.0 and r["clock.steps"][-1] == steps
    assert r["time"] == [0.1 + k * every * 1e-3 for k in range(steps // every + 1)]
    assert r["clock.t"][-1] == 0.1 + (steps - 1) * 1e-3 + 1e-3  # the last t_k it was given, + T
    accumulated = 0.1
    for _ in range(steps):
        accumulated += 1e-3
    assert accumulated != r["time"][-1]  # what t += T would have given


def test_time_grid_generator_over_a_million_steps():
    experiment = master.plan.Experiment(start_time=0.1, stop_time=1000.1, step_size=1e-3,
                                        steps=1_000_000, algorithm="jacobi")
    times = [experiment.time(k) for k in range(experiment.steps + 1)]
    assert times[-1] == 0.1 + 1_000_000 * 1e-3
    assert all(t == 0.1 + k * 1e-3 for k, t in enumerate(times))
    assert master.plan.step_count(0.1, 1000.1, 1e-3) == 1_000_000


def _faulty(kit, mode: int):
    return (kit.Scenario().add("clock", "MtClock").add("faulty", "MtFaulty", fail_at=0.35, mode=mode)
            .connect("clock.t", "faulty.u"))


def test_a_pythonfmu_discard_ends_the_run_where_the_fmu_stood(kit, fmu_dir, tmp_path):
    """pythonfmu returns fmi2Discard when do_step returns False and then says fmi2Terminated
    (true) and a last successful time of 0: it ended the simulation without completing the step
    from 0.4, so the run ends normally at the row of 0.4, the last one."""
    outcome, r = _run(kit, _faulty(kit, 1), fmu_dir, tmp_path)
    assert (outcome.status, outcome.ended_by, outcome.time, outcome.steps) == ("terminated", ("faulty",), 0.4, 4)
    assert outcome.message == "faulty ended the simulation at t=0.4 s after 4 steps"
    assert r["time"] == [0.0, 0.1, 0.2, 0.30000000000000004, 0.4]
    assert kit.read_summary(tmp_path / "out")["ended_by"] == ["faulty"]


@pytest.mark.parametrize("mode, status, text", [(2, "Fatal", "MtFaultyError('raising at t=0.4')")])
def test_fmu_failure_stops_the_run_and_keeps_the_results(kit, fmu_dir, tmp_path, mode, status, text):
    outcome, r = _run(kit, _faulty(kit, mode), fmu_dir, tmp_path)
    assert outcome.status == "stopped by FMU"
    assert f"faulty: fmi2DoStep returned {status} at t=0.4" in outcome.message
    assert text in outcome.message
    assert outcome.time == r["time"][-1] == 0.4 and outcome.steps == 4
    summary = kit.read_summary(tmp_path / "out")
    assert summary["status"] == "stopped by FMU" and summary["message"] == outcome.message
    assert summary["time"] == 0.4 and set(summary["fmu_time_s"]) == {"clock", "faulty"}


def test_error_status_stops_the_run(kit, fmu_dir, tmp_path, monkeypatch):
    """pythonfmu cannot return fmi2Error from Python, so the status comes from FMPy's call."""
    original = master.engine.Instance.do_step

    def error_at_half(instance, time, step_size):
        if instance.name == "faulty" and time >= 0.5:
            instance.time = time
            return instance._call(_raise_error_status)
        return original(instance, time, step_size)

    monkeypatch.setattr(master.engine.Instance, "do_step", error_at_half)
    outcome, r = _run(kit, _faulty(kit, 0), fmu_dir, tmp_path)
    assert outcome.status == "stopped by FMU"
    assert "faulty: fmi2DoStep returned Error at t=0.5" in outcome.message
    assert r["time"][-1] == 0.5


def _raise_error_status():
    raise FMICallException("fmi2DoStep", 3)


class StopAt(Observer):
    name = "stopper"

    def __init__(self, time, interrupt=False):
        self.time, self.interrupt = time, interrupt

    def on_step(self, time, values):
        if time >= self.time and self.interrupt:
            raise KeyboardInterrupt
        return f"diverged at t={time}" if time >= self.time else None

    def metrics(self):
        return {"threshold_s": self.time}


def test_observer_can_stop_the_run_cleanly(kit, chain, fmu_dir, tmp_path):
    outcome = kit.simulate(chain.write(tmp_path / "s", fmu_dir), tmp_path / "out",
                           observers=[StopAt(0.3)])
    assert outcome.status == "stopped by observer" and outcome.message == "diverged at t=0.30000000000000004"
    header, rows = kit.read_results(tmp_path / "out" / "results.csv")
    assert rows[-1][0] == pytest.approx(0.3)
    summary = kit.read_summary(tmp_path / "out")
    assert summary["metrics"]["stopper"] == {"threshold_s": 0.3}
    assert summary["metrics"]["csv"]["rows"] == 4


def test_interrupt_ends_the_run_with_files_written(kit, chain, fmu_dir, tmp_path):
    outcome = kit.simulate(chain.write(tmp_path / "s", fmu_dir), tmp_path / "out",
                           observers=[StopAt(0.5, interrupt=True)])
    assert outcome.status == "interrupted"
    assert kit.read_summary(tmp_path / "out")["status"] == "interrupted"
    _, rows = kit.read_results(tmp_path / "out" / "results.csv")
    assert math.isclose(rows[-1][0], 0.4)  # the row the interrupt arrived in is not complete


def test_outcome_accounts_for_time_inside_fmus(kit, chain, fmu_dir, tmp_path):
    outcome = kit.simulate(chain.write(tmp_path / "s", fmu_dir), tmp_path / "out")
    assert set(outcome.fmu_time_s) == {"clock", "gain", "integrator"}
    assert 0 < sum(outcome.fmu_time_s.values()) < outcome.wall_time_s
    assert outcome.master_time_s > 0
    assert 0 < outcome.stepping_fmu_time_s < outcome.stepping_wall_time_s < outcome.wall_time_s
    assert outcome.overhead_per_step_s == pytest.approx(
        (outcome.stepping_wall_time_s - outcome.stepping_fmu_time_s) / 10)


class Reads(Observer):
    """Asks for `wanted` and keeps what it is shown."""

    def __init__(self, wanted):
        self.wanted, self.variables, self.rows = wanted, (), []

    def columns(self, variables):
        return self.wanted

    def on_start(self, system, variables, experiment):
        self.variables = tuple(variables)

    def on_step(self, time, values):
        self.rows.append(dict(zip(self.variables, values.tolist())))


def test_only_what_observers_read_and_connections_carry_is_recorded(kit, chain, fmu_dir, tmp_path):
    plan = prepare(chain.write(tmp_path / "s", fmu_dir), tmp_path / "w", RunOptions())
    assert "integrator.x" in plan.variables and "gain.u" in plan.variables  # outputs and inputs
    observer = Reads(["integrator.x"])
    outcome = master.engine.run(plan, [observer])
    assert outcome.status == "completed"
    # the one asked for, and the two outputs that feed connections (clock.t, gain.y)
    assert set(observer.variables) == {"integrator.x", "clock.t", "gain.y"}
    assert [row["integrator.x"] for row in observer.rows][-1] == pytest.approx(2 * sum(0.1 * k * 0.1 for k in range(10)))
    everything = Reads(None)
    master.engine.run(plan, [observer, everything])
    assert everything.variables == plan.variables


def test_every_nth_row_and_the_last_one_are_written(kit, chain, fmu_dir, tmp_path):
    kit.simulate(chain.write(tmp_path / "s", fmu_dir), tmp_path / "out", every=3)
    header, rows = kit.read_results(tmp_path / "out" / "results.csv")
    assert kit.column(header, rows, "time") == pytest.approx([0.0, 0.3, 0.6, 0.9, 1.0])
    assert kit.column(header, rows, "clock.t")[-1] == pytest.approx(1.0)  # the row at t = 1 s itself


# ---------------------------------------------------------------------- delay and rate
@pytest.mark.parametrize("delay", [1, 3])
def test_a_delay_of_d_samples_reaches_the_readers_exactly_d_samples_later(kit, chain, fmu_dir, tmp_path, delay):
    """clock -> gain in Gauss-Seidel: without delay the gain is given t_k in the step from
    t_k; with --delay clock=D it is given t_k-D (the clock's initial output, t0 = 0, for the
    first D steps), while the clock's own column is unchanged."""
    outcome, r = _run(kit, chain, fmu_dir, tmp_path, delays=(CouplingOption("clock", str(delay), "--delay"),))
    assert outcome.status == "completed"
    assert r["clock.t"] == pytest.approx([k * 0.1 for k in range(11)], rel=1e-15)  # the clock adds T itself
    assert r["gain.u"][1:] == [r["clock.t"][max(k - delay, 0)] for k in range(10)]
    assert r["gain.y"][1:] == [2 * u for u in r["gain.u"][1:]]


def test_jacobi_is_one_sample_of_delay_on_every_sampled_connection(kit, chain, fmu_dir, tmp_path):
    """Jacobi equals Gauss-Seidel with a delay of one sample on the FMU whose outputs are
    sampled (the gain); the clock's and the integrator's are their state at t_k either way."""
    _, jacobi = _run(kit, chain, fmu_dir, tmp_path / "jacobi", algorithm="jacobi")
    _, delayed = _run(kit, chain, fmu_dir, tmp_path / "delayed", algorithm="gauss-seidel",
                      delays=(CouplingOption("gain", "1", "--delay"),))
    _, plain = _run(kit, chain, fmu_dir, tmp_path / "plain", algorithm="gauss-seidel")
    assert delayed == jacobi and plain != jacobi


def test_a_rate_of_m_steps_every_mth_step_over_m_steps_and_holds_its_outputs(kit, chain, fmu_dir, tmp_path):
    """The integrator at M = 3 over 10 steps of 0.1 s: doStep at t = 0, 0.3, 0.6, 0.9 over
    0.3, 0.3, 0.3 and the last 0.1 s; its input sampled at those times; x held in between."""
    outcome, r = _run(kit, chain, fmu_dir, tmp_path, rates=(CouplingOption("integrator", "3", "--rate"),))
    assert outcome.status == "completed" and outcome.steps == 10
    steps_at = [0, 3, 6, 9]
    sizes = [0.3, 0.3, 0.3, 0.1]
    x = 0.0
    for k in range(10):
        if k in steps_at:
            x += sizes[steps_at.index(k)] * r["gain.y"][k + 1]  # u set at t_k: the gain's output of step k
        assert r["integrator.x"][k + 1] == pytest.approx(x, rel=1e-15, abs=1e-15), k
    hs = r["integrator.h"]
    assert [hs[k + 1] for k in steps_at] == pytest.approx(sizes, rel=1e-15)
    assert all(hs[k + 1] == hs[k] for k in range(10) if k not in steps_at)  # held
    assert r["gain.u"][1:] == r["clock.t"][:-1]  # the others at the base rate
    assert r["gain.y"][1:] == [2 * u for u in r["gain.u"][1:]]


def test_delay_and_rate_from_the_ssd_annotation_and_the_options_win(kit, chain, fmu_dir, tmp_path):
    chain.coupling = {"clock": {"delay": 2}, "integrator": {"rate": 3}}
    folder = chain.write(tmp_path / "s", fmu_dir)
    plan = master.plan.prepare(folder, tmp_path / "w", RunOptions())
    assert plan.experiment.delays == {"clock": 2} and plan.experiment.rates == {"integrator": 3}
    plan = master.plan.prepare(folder, tmp_path / "w2", RunOptions(delays=(CouplingOption("clock", "0", "--delay"),)))
    assert plan.experiment.delays == {} and plan.experiment.rates == {"integrator": 3}


@pytest.mark.parametrize("option, text, message", [
    ("delays", ("nobody", "1"), "'nobody': unknown component"),
    ("delays", ("clock", "-1"), "delay '-1' must be an integer >= 0"),
    ("rates", ("clock", "0"), "rate '0' must be an integer >= 1"),
    ("rates", ("clock", "1.5"), "rate '1.5' must be an integer >= 1")])
def test_a_bad_delay_or_rate_is_refused_with_where_it_was_given(kit, chain, fmu_dir, tmp_path, option, text, message):
    folder = chain.write(tmp_path / "s", fmu_dir)
    with pytest.raises(SspError, match=re.escape(f"--x {text[0]}={text[1]}: {message}")):
        master.plan.prepare(folder, tmp_path / "w",
                            RunOptions(**{option: (CouplingOption(text[0], text[1], f"--x {text[0]}={text[1]}"),)}))


# ---------------------------------------------------------------------- results
def test_csv_lines_write_every_number_as_repr_does():
    """The fast CSV path (orjson, and repr for the magnitudes it writes otherwise) gives the
    very text of repr, so every number reads back to the same float."""
    from master.observers import csv_lines
    rng = np.random.default_rng(3)
    table = rng.normal(size=(2000, 40)) * 10.0 ** rng.integers(-30, 30, (2000, 40))
    table[0, :16] = [0.0, -0.0, 1e-5, 1e-4, 1.5e-5, -9.99e-5, 1e16, 1e15, 5e-324, 1.7976931348623157e308,
                     0.1, 1e-7, 10.000012, -10.00001, 1e-9, 9.99e-10]
    table[1, :3] = [np.nan, np.inf, -np.inf]
    lines = csv_lines(table).decode("ascii").split("\n")
    assert lines[-1] == "" and len(lines) == len(table) + 1
    assert lines[:-1] == [",".join(map(repr, row)) for row in table.tolist()]
    finite = np.isfinite(table).all(axis=1)
    assert np.array_equal(np.array([[float(x) for x in line.split(",")] for line in lines[:-1]])[finite],
                          table[finite])


def test_a_container_description_lists_links_and_parameters_and_refuses_what_it_cannot_hold(kit, fmu_dir, tmp_path):
    from master.container import container_description
    scenario = (kit.Scenario().add("clock", "MtClock").add("gain", "MtGain", k=3.0)
                .connect("clock.t", "gain.u"))
    plan = prepare(scenario.write(tmp_path / "plain", fmu_dir), tmp_path / "w1", RunOptions())
    document = container_description(plan, ("gain.y",))
    assert document["fmu"] == ["MtClock.fmu", "MtGain.fmu"] and document["step_size"] == 0.1
    assert document["link"] == [["MtClock.fmu", "t", "MtGain.fmu", "u"]]
    assert document["start"] == [["MtGain.fmu", "k", "3.0"]] and document["output"] == [["MtGain.fmu", "y", "gain_y"]]
    scaled = (kit.Scenario().add("clock", "MtClock").add("a", "MtGain").add("b", "MtGain")
              .connect("clock.t", "a.u", factor=2.0).connect("clock.t", "b.u"))
    plan = prepare(scaled.write(tmp_path / "scaled", fmu_dir), tmp_path / "w2", RunOptions())
    with pytest.raises(SspError, match="serves another component too.*no linear transformation"):
        container_description(plan)
