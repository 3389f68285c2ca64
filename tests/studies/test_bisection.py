"""The studies' plain logic: the searches (fsr_cosim.search) on a synthetic predicate with a
known threshold, the docking verdict (fsr_cosim.verdict) on hand-made metrics, the map's
variants (fsr_cosim.stability)."""
from __future__ import annotations

import math

import pytest

from fsr_cosim.search import Bisection, BisectSpec, SearchError, SingleRun, log_grid
from fsr_cosim.stability import DEFAULT_VARIANTS, StabilityError, variants_named
from fsr_cosim.verdict import Tracking, VerdictError, describe, tracking_of_metrics
from master.outcome import COMPLETED, STOPPED_BY_FMU, STOPPED_BY_OBSERVER, Outcome
from master.plan import Override


def search(predicate, t_min=1e-4, t_max=1e-2, tolerance=0.05, grid_points=2) -> Bisection:
    """Run a Bisection to the end on `predicate(T) -> bool`, probes handed out one batch at a time."""
    bisection = Bisection(t_min, t_max, tolerance, grid_points)
    while not bisection.done:
        batch = bisection.take()
        assert batch, "a search that is not done must ask for a period"
        for period in batch:
            bisection.record(period, predicate(period), "docks" if predicate(period) else "fails")
    return bisection


@pytest.mark.parametrize("threshold", [1.05e-4, 3.3e-4, 1e-3, 2.345e-3, 9.9e-3])
@pytest.mark.parametrize("tolerance", [0.01, 0.05, 0.3])
def test_bracket_holds_the_threshold_within_the_tolerance(threshold, tolerance):
    bisection = search(lambda period: period <= threshold, tolerance=tolerance)
    result = bisection.result()
    lo, hi = result.largest_docking, result.smallest_failing
    assert lo <= threshold < hi
    assert hi / lo <= 1 + tolerance
    # not refined past need: the step before was wider than the tolerance
    assert hi / lo > math.sqrt(1 + tolerance) * (1 - 1e-3)
    assert len(result.probes) <= bisection.expected_runs()
    assert result.violations == ()
    assert result.failing_outcome == "fails"


def test_probes_are_log_midpoints_of_the_bracket():
    result = search(lambda period: period <= 2e-3).result()
    periods = [p.value for p in result.probes]
    assert periods[:2] == [1e-4, 1e-2]
    assert periods[2] == pytest.approx(1e-3, rel=1e-3)  # sqrt(1e-4 * 1e-2)
    assert periods[3] == pytest.approx(math.sqrt(1e-3 * 1e-2), rel=1e-3)


def test_everything_docks_or_nothing_docks_ends_after_the_bracket():
    docks = search(lambda period: True).result()
    assert (docks.largest_docking, docks.smallest_failing, len(docks.probes)) == (1e-2, None, 2)
    fails = search(lambda period: False).result()
    assert (fails.largest_docking, fails.smallest_failing, len(fails.probes)) == (None, 1e-4, 2)


def test_a_grid_reports_a_docking_period_above_a_failing_one():
    # docks below 5e-4 and again in a window around 3e-3: not monotonic
    predicate = lambda period: period < 5e-4 or 2e-3 < period < 4e-3  # noqa: E731
    bisection = search(predicate, grid_points=5)
    result = bisection.result()
    grid = log_grid(1e-4, 1e-2, 5)
    assert grid[3] == pytest.approx(3.162e-3)
    assert [p.value for p in result.violations] == [grid[3]]
    assert result.largest_docking < 5e-4 <= result.smallest_failing < grid[2]
    assert result.smallest_failing / result.largest_docking <= 1.05


def test_the_ends_contradicting_each_other_are_a_violation():
    result = search(lambda period: period > 5e-3).result()
    assert result.largest_docking is None and result.smallest_failing == 1e-4
    assert [p.value for p in result.violations] == [1e-2]


def test_bad_brackets_tolerances_and_unasked_periods_are_refused():
    for t_min, t_max in [(1e-2, 1e-4), (0.0, 1e-2), (1e-3, 1e-3), (1e-3, math.inf)]:
        with pytest.raises(SearchError):
            Bisection(t_min, t_max)
    with pytest.raises(SearchError):
        Bisection(1e-4, 1e-2, tolerance=0.0)
    with pytest.raises(SearchError):
        Bisection(1e-4, 1e-2, grid_points=1)
    bisection = Bisection(1e-4, 1e-2)
    bisection.take()
    with pytest.raises(SearchError):
        bisection.record(5e-3, True, "docks")


# ---------------------------------------------------------------------- docking verdict
def test_the_verdict_is_the_runs_own_tracking_metrics():
    """The map judges a run by its tracking metrics (fsr_cosim/metrics.py, tested in
    tests/studies/test_metrics.py): one definition of docking for the whole project."""
    tracking = {"docked": True, "settling_time": 0.88, "error_final": {"position": 1e-6, "orientation": 2e-7}}
    assert tracking_of_metrics(tracking) == Tracking(True, 0.88, (1e-6, 2e-7))
    stopped = {"docked": False, "settling_time": None, "error_final": {"position": None, "orientation": None}}
    assert tracking_of_metrics(stopped) == Tracking(False, None, None)
    with pytest.raises(VerdictError, match="no tracking metrics"):
        tracking_of_metrics({})


def test_outcome_texts_name_what_the_run_did():
    def ended(status, time, message=""):
        return Outcome(status=status, time=time, message=message, steps=0, wall_time_s=0.0)
    assert describe(ended(COMPLETED, 2.0), Tracking(True, 0.5, (0.0, 0.0))).startswith("docked")
    assert "after the 1 s deadline" in describe(ended(COMPLETED, 2.0), Tracking(False, 1.2, (0.0, 0.0)))
    assert "final error 0.1 m" in describe(ended(COMPLETED, 2.0), Tracking(False, None, (0.1, 0.0)))
    assert describe(ended(STOPPED_BY_OBSERVER, 0.25), None) == "diverged at t=0.25 s"
    assert describe(ended(STOPPED_BY_OBSERVER, 1.5, "cannot dock: ..."), None).startswith("not docked")
    assert describe(ended(STOPPED_BY_FMU, 0.125), None) == "stopped by FMU at t=0.125 s"


# ---------------------------------------------------------------------- variants
def test_default_variants_change_one_choice_each_through_typed_overrides():
    names = [v.name for v in DEFAULT_VARIANTS]
    assert names == ["base", "original_law", "tip_acceleration", "tip_acceleration_filtered",
                     "compensation_eq50", "design_model_Me", "jacobi"]
    for variant in DEFAULT_VARIANTS:
        assert all(isinstance(o, Override) and not isinstance(o.value, str) for o in variant.overrides)
    assert str(DEFAULT_VARIANTS[1].overrides[0]) == "tracker.algorithm=1"
    assert variants_named(["jacobi", "base"]) == (DEFAULT_VARIANTS[-1], DEFAULT_VARIANTS[0])
    with pytest.raises(StabilityError, match="unknown"):
        variants_named(["base", "nope"])
    with pytest.raises(StabilityError, match="twice"):
        variants_named(["base", "base"])


def run_to_the_end(search, predicate):
    """Drive any search (take, record, done) on `predicate(value) -> bool`."""
    while not search.done:
        for value in search.take():
            search.record(value, predicate(value), "docks" if predicate(value) else "fails")
    return search.result()


def test_a_log_search_from_the_large_end_speaks_the_values_it_was_given():
    """Docking at the large end (a stiffness that may not fall below 7100): the search runs
    in 1 / x, and its bracket, probes and edges are values of x."""
    found = run_to_the_end(BisectSpec("plant.EI1", 1e4, 2e3, tolerance=0.01).search(), lambda x: x >= 7100.0)
    assert 7100.0 <= found.largest_docking and found.smallest_failing < 7100.0
    assert found.largest_docking / found.smallest_failing <= 1.0101
    assert [p.value for p in found.probes[:2]] == [1e4, 2e3]
    assert found.edges()["docking_edge"] == found.largest_docking


def test_a_single_run_takes_one_value_and_has_no_bracket():
    single = SingleRun()
    assert single.take() == [None] and single.take() == []
    single.record(None, True, "docks")
    assert single.done and single.result() is None
