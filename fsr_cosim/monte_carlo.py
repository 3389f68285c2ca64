"""Monte Carlo of docking on Dask: `master sweep SCENARIO --sample KEY=DIST ... --runs N
--seed S` draws N parameter sets, runs each once (a sweep line of its own, fsr_cosim.sweep)
and estimates the docking probability with its 95 % Wilson score interval.

A KEY is a sweep key (fsr_cosim.sweep_keys; ``+``-joined keys get the same draw). A DIST is
``uniform:LO:HI``, ``normal:MEAN:SD`` or ``choice:V1,V2,...`` (each value equally likely; an
integer stays an integer). The draws are made on the client from numpy's PCG64 generator
seeded with S, key after key in the order given, so the same command gives the same draws on
any cluster and any number of workers.

Output: sweep.csv (a row per run: the drawn values, outcome, docked, the metrics), sweep.json
(the definition, every run, `docking_probability` and `docking_probability_interval`) and
sweep.png (the runs in their two leading parameters, docked and failed marked).
"""
from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from master.errors import Problem, SspError
from master.plan import ParameterValue
from master.plotting import DPI, new_figure

from .cluster import dask_client
from .runs import RunRequest
from .search import SingleRun
from .sweep import run_lines
from .sweep_files import SWEEP_JSON, SWEEP_PNG, write_sweep
from .sweep_keys import apply, check_key, typed
from .sweep_lines import Line

#: the normal quantile of a two-sided 95 % interval
Z_95 = 1.959963984540054


@dataclass(frozen=True)
class Sample:
    """One --sample: the key, the distribution's name and its parameters (numbers, or the
    values of a choice)."""

    key: str
    distribution: str
    parameters: tuple[ParameterValue, ...]

    def draw(self, generator: np.random.Generator, runs: int) -> list[ParameterValue]:
        """`runs` values of this distribution from `generator`."""
        if self.distribution == "uniform":
            low, high = self.parameters
            return [float(v) for v in generator.uniform(low, high, runs)]
        if self.distribution == "normal":
            mean, deviation = self.parameters
            return [float(v) for v in generator.normal(mean, deviation, runs)]
        return [self.parameters[int(i)] for i in generator.integers(0, len(self.parameters), runs)]

    def __str__(self) -> str:
        separator = "," if self.distribution == "choice" else ":"
        return f"{self.key}={self.distribution}:{separator.join(map(str, self.parameters))}"


def parse_sample(text: str) -> Sample:
    """``KEY=uniform:LO:HI``, ``KEY=normal:MEAN:SD`` or ``KEY=choice:V1,V2,...`` -> Sample;
    SspError naming the option for another shape."""
    where = f"--sample {text}"
    key, equals, definition = text.partition("=")
    name, _, rest = definition.partition(":")
    problems = check_key(key, where) if equals else [Problem(where, "expected KEY=DISTRIBUTION:PARAMETERS")]
    if name == "choice":
        values = tuple(typed(v.strip()) for v in rest.split(",")) if rest else ()
        if not values or any(v == "" for v in values):
            problems.append(Problem(where, "expected choice:V1,V2,..."))
        if problems:
            raise SspError(problems)
        return Sample(key, name, values)
    numbers = _numbers(rest.split(":"))
    if name not in ("uniform", "normal"):
        problems.append(Problem(where, f"unknown distribution {name!r}: uniform:LO:HI, normal:MEAN:SD or "
                                       "choice:V1,V2,..."))
    elif numbers is None or len(numbers) != 2:
        problems.append(Problem(where, f"expected {name}:" + ("LO:HI" if name == "uniform" else "MEAN:SD")
                                       + " with two finite numbers"))
    elif name == "uniform" and not numbers[0] < numbers[1]:
        problems.append(Problem(where, "uniform needs LO < HI"))
    elif name == "normal" and not numbers[1] > 0:
        problems.append(Problem(where, "normal needs SD > 0"))
    if problems:
        raise SspError(problems)
    return Sample(key, name, tuple(numbers))


def _numbers(texts: Sequence[str]) -> list[float] | None:
    try:
        numbers = [float(t) for t in texts]
    except ValueError:
        return None
    return numbers if all(math.isfinite(n) for n in numbers) else None


def draws(samples: Sequence[Sample], runs: int, seed: int) -> list[dict[str, ParameterValue]]:
    """`runs` parameter sets {key: value}, drawn key after key from one generator seeded with
    `seed`: the same arguments give the same draws everywhere."""
    generator = np.random.default_rng(seed)
    columns = {sample.key: sample.draw(generator, runs) for sample in samples}
    return [{key: values[i] for key, values in columns.items()} for i in range(runs)]


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (two-sided, `z` the normal
    quantile: 95 % by default); (0, 1) with no trials."""
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    return max(0.0, centre - half), min(1.0, centre + half)


def sampled_lines(base: RunRequest, samples: Sequence[Sample], runs: int, seed: int) -> list[Line]:
    """A line per draw, named run_<index>, each one run of `base` with its drawn values."""
    lines = []
    width = len(str(runs - 1))
    for index, values in enumerate(draws(samples, runs, seed)):
        request = base
        for key, value in values.items():
            request = apply(request, key, value)
        lines.append(Line(f"run_{index:0{width}d}", values, request, SingleRun()))
    return lines


def monte_carlo(base: RunRequest, samples: Sequence[Sample], runs: int, seed: int, out: Path,
                workers: int | None = None, scheduler: str | None = None, progress: bool = True) -> dict:
    """Run the Monte Carlo on a Dask client of its own (a LocalCluster of `workers`, or the
    scheduler at `scheduler`) into `out`; -> its estimate: runs, docked,
    docking_probability and docking_probability_interval (95 %, Wilson)."""
    if runs < 1:
        raise SspError([Problem(f"--runs {runs}", "must be at least 1")])
    if len({s.key for s in samples}) != len(samples):
        raise SspError([Problem("--sample", "a key is sampled twice")])
    with dask_client(workers, scheduler) as client:
        return monte_carlo_on(client, base, samples, runs, seed, out, progress)


def monte_carlo_on(client, base: RunRequest, samples: Sequence[Sample], runs: int, seed: int, out: Path,
                   progress: bool = True) -> dict:
    """`monte_carlo` on a given Dask client (several studies can share one cluster)."""
    lines = sampled_lines(base, samples, runs, seed)
    out.mkdir(parents=True, exist_ok=True)
    run_lines(client, lines, None, out, "monte carlo", progress)
    keys = [s.key for s in samples]
    write_sweep(lines, keys, None, base, out, plot=False)  # plot_draws draws sweep.png
    docked = sum(1 for line in lines if line.runs[0]["docked"])
    low, high = wilson_interval(docked, runs)
    estimate = {"runs": runs, "docked": docked, "docking_probability": docked / runs,
                "docking_probability_interval": [low, high], "interval": "95 % Wilson score"}
    document = json.loads((out / SWEEP_JSON).read_text(encoding="utf-8"))
    document.update(samples=[str(s) for s in samples], seed=seed, **estimate)
    (out / SWEEP_JSON).write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
    plot_draws(lines, keys, estimate, base.scenario.stem, out / SWEEP_PNG)
    return estimate


def plot_draws(lines: Sequence[Line], keys: Sequence[str], estimate: dict, title: str, path: Path) -> None:
    """The runs in their two leading sampled parameters (one: against the run's index),
    docked as blue dots and failed as red crosses, the probability and interval in the title."""
    figure = new_figure(height=4.5)
    axes = figure.add_subplot()
    x_key, y_key = (keys[0], keys[1]) if len(keys) > 1 else (keys[0], None)
    for docked, marker, color, label in ((True, "o", "tab:blue", "docked"), (False, "x", "tab:red", "failed")):
        chosen = [(index, line) for index, line in enumerate(lines) if line.runs[0]["docked"] == docked]
        xs = [_plotted(line.values[x_key]) for _, line in chosen]
        ys = [_plotted(line.values[y_key]) if y_key else index for index, line in chosen]
        axes.scatter(xs, ys, marker=marker, color=color, s=16, label=f"{label} ({len(chosen)})")
    axes.set_xlabel(x_key)
    axes.set_ylabel(y_key or "run")
    low, high = estimate["docking_probability_interval"]
    axes.set_title(f"{title}: P(dock) = {estimate['docking_probability']:.3f} "
                   f"[{low:.3f}, {high:.3f}] (95 %), {estimate['runs']} runs", fontsize="medium")
    axes.legend(fontsize="small")
    axes.grid(alpha=0.3)
    figure.savefig(path, dpi=DPI)


def _plotted(value: ParameterValue) -> float:
    return float(value) if not isinstance(value, str) else math.nan
