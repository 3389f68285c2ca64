"""The stability map on Dask: every probe of every variant's bisection (fsr_cosim.stability)
is one run (master.api.run_scenario) in a worker process, and each variant's next probe is
submitted as soon as its last one returned, so the variants' searches run concurrently.

Workers: a LocalCluster of `workers` processes (one thread each, BLAS on one thread) unless
the address of a running scheduler is given; there the workers need this project installed
and nothing else: the scenario travels to them as data and the run results come back to the
client, which writes them (fsr_cosim.cluster, docs/cluster.md). Each run loads its FMUs in the
worker's own process (pythonfmu FMUs cannot be unloaded).

Output folder: stability_map.json, stability_map.csv, stability_map.png and runs/<variant>/
step_<T>/ with each run's summary.json and probe.json (the verdict); the runs write no CSV
(the engine records only what the metrics read).
"""
from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from master.api import RunOptions
from master.plotting import DPI, new_figure

from .cluster import dask_client
from .runs import RunRequest
from .search import BisectSpec, Bracket, Probe
from .stability import Variant
from .sweep import run_lines
from .sweep_lines import Line

MAP_JSON, MAP_CSV, MAP_PNG = "stability_map.json", "stability_map.csv", "stability_map.png"
CSV_FIELDS = ("variant", "description", "overrides", "algorithm", "largest_docking_T_s",
              "smallest_failing_T_s", "failing_run", "runs", "violations")


@dataclass(frozen=True)
class MapSettings:
    """The search of every variant: bracket ends t_min < t_max (s), relative tolerance,
    grid points on the bracket (2: the ends), the runs' stop time (s; None: the scenario's
    own, which the docking contract's "to the end" refers to) and the SSP variant of the
    scenario they read (an .ssd of its root; None: SystemStructure.ssd)."""

    t_min: float
    t_max: float
    tolerance: float
    grid_points: int
    stop_time: float | None
    ssd_variant: str | None = None


@dataclass(frozen=True)
class VariantMap:
    """One variant's line of the map."""

    variant: Variant
    bracket: Bracket

    def as_dict(self) -> dict:
        """The JSON form: the variant, the bracket (s), the failing run, every probe."""
        bracket = self.bracket
        variant = self.variant
        return {"variant": variant.name, "description": variant.description,
                "overrides": [str(o) for o in variant.overrides], "algorithm": variant.algorithm,
                "largest_docking_T_s": bracket.largest_docking,
                "smallest_failing_T_s": bracket.smallest_failing, "failing_run": bracket.failing_outcome,
                "runs": len(bracket.probes), "violations": [_probe(p) for p in bracket.violations],
                "probes": [_probe(p) for p in bracket.probes]}


def _probe(probe: Probe) -> dict:
    """A probe of the map as JSON data: the period T (s), the verdict, what the run did."""
    return {"period": probe.value, "docks": probe.docks, "outcome": probe.outcome}


def make_map(scenario: Path, variants: Sequence[Variant], settings: MapSettings, out: Path,
             workers: int | None = None, scheduler: str | None = None,
             progress: bool = True) -> list[VariantMap]:
    """The map of `scenario` for `variants`, written into `out` (see the module docstring):
    a sweep (fsr_cosim.sweep) with a line per variant, each a bisection on the step. On a
    LocalCluster of `workers` processes (default: the machine's cores) unless `scheduler`
    (tcp://HOST:PORT) is given."""
    bisect = BisectSpec("step", settings.t_min, settings.t_max, settings.tolerance, settings.grid_points)
    lines = [Line(variant.name, {}, RunRequest(scenario.resolve(), RunOptions(
        stop_time=settings.stop_time, algorithm=variant.algorithm, overrides=variant.overrides,
        variant=settings.ssd_variant)), bisect.search()) for variant in variants]
    out.mkdir(parents=True, exist_ok=True)
    with dask_client(workers, scheduler) as client:
        run_lines(client, lines, bisect.key, out, "stability map", progress)
    maps = [VariantMap(variant, line.search.result()) for variant, line in zip(variants, lines)]
    write_map(maps, scenario, settings, out)
    return maps


def write_map(lines: Sequence[VariantMap], scenario: Path, settings: MapSettings, out: Path) -> None:
    """stability_map.json (settings and every line with its probes), stability_map.csv (one
    row per variant) and stability_map.png (largest docking T per variant, log scale)."""
    document = {"scenario": scenario.name, "settings": asdict(settings),
                "docking": "completed, and |e[1..2]| < 1e-3 m and |e[3]| < 1e-3 rad at every row "
                           "from some t <= 1 s to the end",
                "variants": [line.as_dict() for line in lines]}
    (out / MAP_JSON).write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
    with open(out / MAP_CSV, "w", newline="", encoding="utf-8") as file:
        writer = csv.DictWriter(file, CSV_FIELDS)
        writer.writeheader()
        for line in lines:
            row = line.as_dict()
            writer.writerow({**{key: row[key] for key in CSV_FIELDS},
                             "overrides": " ".join(str(o) for o in line.variant.overrides),
                             "violations": " ".join(repr(p["period"]) for p in row["violations"])})
    _plot(lines, scenario.stem, settings, out / MAP_PNG)


def _plot(lines: Sequence[VariantMap], title: str, settings: MapSettings, path: Path) -> None:
    figure = new_figure(height=4.5)
    axes = figure.add_subplot()
    axes.set_yscale("log")
    names = [line.variant.name for line in lines]
    docking = [line.bracket.largest_docking or settings.t_min for line in lines]
    failing = [line.bracket.smallest_failing or settings.t_max for line in lines]
    colors = ["tab:blue" if line.bracket.largest_docking else "tab:gray" for line in lines]
    axes.bar(names, docking, color=colors, label="largest T that docks")
    axes.scatter(names, failing, marker="v", color="tab:red", zorder=3, label="smallest T that fails")
    axes.axhline(1e-3, color="black", linestyle=":", linewidth=1, label="paper's T = 1 ms")
    axes.set_ylim(settings.t_min / 1.5, settings.t_max * 1.5)
    axes.set_ylabel("sampling period T (s)")
    stop = "the scenario's" if settings.stop_time is None else f"{settings.stop_time:g} s"
    axes.set_title(f"{title}: stability map (stop {stop}, tolerance {settings.tolerance:.0%})\n"
                   f"gray: nothing docks down to t_min = {settings.t_min:g} s", fontsize="medium")
    axes.tick_params(axis="x", labelrotation=20)
    axes.legend(fontsize="small")
    figure.savefig(path, dpi=DPI)
