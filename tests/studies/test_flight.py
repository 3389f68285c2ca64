"""The flight studies' figures (fsr_cosim.flight): which runs a figure shows, and the figure
of a study drawn from real edge runs of docking_case2."""
from __future__ import annotations

import pytest

from fsr_cosim.flight import Study, draw_edges, edge_requests, edge_values
from fsr_cosim.runs import RunRequest, run_apart
from fsr_cosim.search import BisectSpec, SingleRun
from fsr_cosim.sweep_lines import Line
from master.api import RunOptions


def bisected(spec: BisectSpec, threshold: float) -> Line:
    """A line whose search ran to its end on `value <= threshold` docking."""
    search = spec.search()
    while not search.done:
        for value in search.take():
            search.record(value, value <= threshold, "")
    return Line("base", {}, RunRequest(None), search)


def grid_line(value, docked: bool) -> Line:
    return Line(f"rate:lqr={value}", {"rate:lqr": value}, RunRequest(None), SingleRun(), [{"docked": docked}])


def test_a_bisection_shows_its_two_edges_and_a_grid_its_last_docking_and_first_failing_value():
    study = Study("s", "", bisect=BisectSpec("plant.m3", 2.0, 40.0, tolerance=0.05))
    line = bisected(study.bisect, 5.0)
    (docks, low), (fails, high) = edge_values(study, [line])
    assert (docks, fails) == ("docks", "fails") and low <= 5.0 < high and high / low <= 1.05
    grid = Study("g", "", vary=(("rate:lqr", (1, 2, 5, 10)),))
    lines = [grid_line(1, True), grid_line(2, True), grid_line(5, False), grid_line(10, False)]
    assert edge_values(grid, lines) == [("docks", 2), ("fails", 5)]
    assert edge_values(grid, lines[:2]) == [("docks", 2)]  # nothing failed: one run shown


@pytest.mark.slow
def test_the_figure_of_a_study_shows_its_edge_runs_to_their_end(archives, tmp_path):
    """Two edge runs of a payload study, each run to its end with the truth and the tips
    recorded (1.5 s of docking_case2), drawn into one PNG."""
    study = Study("m3", "payload", bisect=BisectSpec("plant.m3", 2.0, 40.0))
    base = RunRequest(archives["docking_case2"], RunOptions(stop_time=1.5))
    line = bisected(study.bisect, 4.0)
    edges = edge_requests(study, base, [line], tmp_path / "edges")
    assert [label.split(" at ")[0] for label, _ in edges] == ["docks", "fails"]
    assert all(request.options.overrides[-1].name == "m3" and not request.stop_when_undockable
               for _, request in edges)
    results = run_apart([request for _, request in edges], 2)
    draw_edges(study, [(label, request.out, result) for (label, request), result in zip(edges, results)],
               tmp_path / "runs.png")
    assert (tmp_path / "runs.png").read_bytes()[:4] == b"\x89PNG"
    header = (tmp_path / "edges" / "docks" / "results.csv").read_text().splitlines()[0]
    assert "target.yt_true[1]" in header and "plant.u_tip[2]" in header


def test_the_monte_carlo_table_counts_each_scheme_and_splits_its_failures(tmp_path):
    """Hand-made sweep.json of the two schemes: the probability, its interval and the docked
    counts on each side of every split, as the table shows them."""
    import json

    from fsr_cosim.flight import MONTE_CARLO, SCHEMES, monte_carlo_table
    from fsr_cosim.monte_carlo import wilson_interval
    values = [{"delay:tracker+delay:lqr": d, "plant.EI1+plant.EI2": ei, "plant.m3": m3, "target.noise_std": n}
              for d, ei, m3, n in ((0, 9000.0, 1.5, 1e-4), (1, 20000.0, 3.0, 8e-4), (0, 12000.0, 2.5, 6e-4),
                                   (1, 8500.0, 1.2, 2e-4))]
    docked = [True, False, True, False]
    folder, _, what, _ = SCHEMES[0]
    low, high = wilson_interval(2, 4)
    document = {"runs": 4, "docked": 2, "docking_probability": 0.5, "docking_probability_interval": [low, high],
                "lines": [{"values": v, "runs": [{"docked": d}]} for v, d in zip(values, docked)]}
    (tmp_path / MONTE_CARLO / folder).mkdir(parents=True)
    (tmp_path / MONTE_CARLO / folder / "sweep.json").write_text(json.dumps(document))
    table = monte_carlo_table(tmp_path).splitlines()
    row = next(line for line in table if line.startswith(f"| {what} |"))
    assert f"| 4 | 2 | 0.500 [{low:.3f}, {high:.3f}] | 2/2 / 0/2 | 1/2 / 1/2 | 1/2 / 1/2 | 1/2 / 1/2 |" in row
    assert f"| {SCHEMES[1][2]} | (not run) |" in "\n".join(table)


def test_both_schemes_draw_the_same_values_and_the_flight_variant_is_told_its_delay():
    from fsr_cosim.flight import DECLARED_DELAY, DELAY, MONTE_CARLO_SAMPLES, SCHEMES
    from fsr_cosim.monte_carlo import draws, parse_sample
    drawn = [draws([parse_sample(t.format(delay=key)) for t in MONTE_CARLO_SAMPLES], 50, 1)
             for *_, key in SCHEMES]
    paper, flight = ([list(d.values()) for d in scheme] for scheme in drawn)
    assert paper == flight
    assert SCHEMES[0][3] == DELAY and DECLARED_DELAY.startswith(DELAY + "+")
    assert {"tracker.delay_compensation", "tracker.command_lead", "lqr.delay_samples"} <= set(DECLARED_DELAY.split("+"))
