"""The Monte Carlo of `master sweep --sample` (fsr_cosim.monte_carlo): the draws, the Wilson
interval against values computed by hand, and a run on the decay scenario whose every verdict
is known exactly (tests/studies/conftest.py)."""
from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from fsr_cosim.monte_carlo import Sample, draws, monte_carlo, parse_sample, wilson_interval
from fsr_cosim.runs import RunRequest
from fsr_cosim.sweep_files import SWEEP_CSV, SWEEP_JSON, SWEEP_PNG
from master.api import RunOptions
from master.cli import main
from master.errors import SspError

T, STOP = 0.05, 1.5


def test_a_sample_is_read_with_its_distribution_and_typed_values():
    assert parse_sample("plant.EI1+plant.EI2=uniform:8000:30000") == \
        Sample("plant.EI1+plant.EI2", "uniform", (8000.0, 30000.0))
    assert parse_sample("plant.m3=normal:2:0.5") == Sample("plant.m3", "normal", (2.0, 0.5))
    assert parse_sample("delay:tracker+delay:lqr=choice:0,1") == Sample("delay:tracker+delay:lqr", "choice", (0, 1))
    assert str(parse_sample("plant.m3=uniform:1:4")) == "plant.m3=uniform:1.0:4.0"


@pytest.mark.parametrize("text", ["plant.m3", "plant.m3=uniform:4:1", "plant.m3=uniform:1", "plant.m3=normal:2:0",
                                  "plant.m3=beta:1:2", "plant=uniform:1:2", "plant.m3=choice:", "plant.m3=uniform:a:b",
                                  "plant.m3=normal:nan:1"])
def test_a_bad_sample_is_refused_naming_the_option(text):
    with pytest.raises(SspError, match="--sample"):
        parse_sample(text)


def test_the_same_seed_gives_the_same_draws_and_each_distribution_its_law():
    samples = [parse_sample("plant.EI1=uniform:8000:30000"), parse_sample("plant.m3=normal:2:0.5"),
               parse_sample("delay:lqr=choice:0,1")]
    first, again, other = draws(samples, 4000, 7), draws(samples, 4000, 7), draws(samples, 4000, 8)
    assert first == again and first != other
    ei = np.array([d["plant.EI1"] for d in first])
    m3 = np.array([d["plant.m3"] for d in first])
    delays = [d["delay:lqr"] for d in first]
    assert ei.min() >= 8000.0 and ei.max() < 30000.0 and abs(ei.mean() - 19000.0) < 3 * 22000 / math.sqrt(12 * 4000)
    assert abs(m3.mean() - 2.0) < 3 * 0.5 / math.sqrt(4000) and abs(m3.std() - 0.5) < 0.02
    assert set(delays) == {0, 1} and all(isinstance(d, int) for d in delays)
    assert abs(np.mean(delays) - 0.5) < 3 * 0.5 / math.sqrt(4000)


def test_the_wilson_interval_is_the_score_interval():
    """Values computed by hand from p, n and z = 1.96: (p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)."""
    low, high = wilson_interval(8, 10)
    assert (low, high) == (pytest.approx(0.4902, abs=1e-4), pytest.approx(0.9433, abs=1e-4))
    assert wilson_interval(0, 20)[0] == 0.0 and wilson_interval(0, 20)[1] == pytest.approx(0.1611, abs=1e-4)
    assert wilson_interval(20, 20)[1] == 1.0 and wilson_interval(20, 20)[0] == pytest.approx(0.8389, abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)


@pytest.mark.slow
def test_a_monte_carlo_on_the_decay_scenario_judges_every_draw_exactly(decay_scenario, decay_docks, tmp_path):
    """rate uniform in 2..40 /s at T = 0.05 s: each run docks iff the decay predicate says so;
    the probability is the count over the runs, with its Wilson interval, and the files say it."""
    base = RunRequest(decay_scenario, RunOptions(step_size=T))
    samples = [parse_sample("tracker.rate=uniform:2:40")]
    estimate = monte_carlo(base, samples, 24, 3, tmp_path, workers=2, progress=False)
    drawn = [d["tracker.rate"] for d in draws(samples, 24, 3)]
    expected = sum(decay_docks(T, rate, STOP) for rate in drawn)
    assert 0 < expected < 24  # the sample crosses the boundary
    assert estimate["docked"] == expected and estimate["docking_probability"] == expected / 24
    assert estimate["docking_probability_interval"] == list(wilson_interval(expected, 24))
    with open(tmp_path / SWEEP_CSV, newline="") as file:
        rows = list(csv.DictReader(file))
    assert [float(r["tracker.rate"]) for r in rows] == drawn
    assert all((r["docked"] == "True") == decay_docks(T, float(r["tracker.rate"]), STOP) for r in rows)
    document = json.loads((tmp_path / SWEEP_JSON).read_text())
    assert document["seed"] == 3 and document["samples"] == ["tracker.rate=uniform:2.0:40.0"]
    assert document["docking_probability"] == expected / 24 and len(document["lines"]) == 24
    assert (tmp_path / SWEEP_PNG).read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_the_cli_monte_carlo_prints_the_probability_and_refuses_a_mixed_sweep(decay_scenario, tmp_path, capsys):
    code = main(["sweep", str(decay_scenario), "--step", str(T), "--sample", "tracker.rate=choice:10,20",
                 "--runs", "4", "--seed", "1", "--workers", "1", "--out", str(tmp_path), "--quiet"])
    assert code == 0, capsys.readouterr().err
    assert "docked 4 of 4: P(dock) = 1, 95 % interval [0.5101, 1]" in capsys.readouterr().out
    code = main(["sweep", str(decay_scenario), "--sample", "tracker.rate=choice:10,20", "--vary", "step=0.1,0.2",
                 "--out", str(tmp_path / "mixed")])
    assert code == 2 and "give no --vary or --bisect" in capsys.readouterr().err
