"""Figures like the paper's Figs. 3-9 (PNG, matplotlib Agg) from runs' results.csv.

`master report RUN_DIR... [--bursting DISCRETE_DIR FINE_DIR] --out DIR` draws, for each run
folder (written by `master run`), the figures whose columns it holds:
<scenario>_fig4_configuration.png (time-lapse of the robot, Fig. 4), _fig5_orientation.png
(e[3], ed[3], Fig. 5), _fig6_tip.png (u_tip[1], Fig. 6), _fig7_commands.png (Fx, M0, M3,
Fig. 7), _fig8_disturbance_rejection.png (Q_er of arm 2, Fig. 8), _fig9_lqr.png (Q_ee of arm 2
and tau2(3), Fig. 9); and with --bursting fig3_bursting.png (Fx of a discrete and a fine-step
run, Fig. 3). The stability map draws its own figure (`master map`).
"""
from __future__ import annotations

import csv
import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from master.errors import MasterError
from master.plotting import DPI, new_figure

from .names import PLANT

SNAPSHOTS = 11
BASE_COLOR, ARM_COLORS = "0.4", ("tab:blue", "tab:green", "tab:red")


class ReportError(MasterError):
    """A run folder cannot be read for the figures."""


@dataclass(frozen=True)
class RunResults:
    """One run's results: `times` (n,) s, `columns` name -> (n,) values, `name` the scenario,
    `step_size` (s) and `status` from summary.json."""

    name: str
    times: np.ndarray
    columns: dict[str, np.ndarray]
    step_size: float
    status: str
    parameters: dict[str, object]

    def has(self, *names: str) -> bool:
        return all(name in self.columns for name in names)

    def vector(self, base: str, count: int) -> np.ndarray:
        """(n, count) of base[1..count]."""
        return np.column_stack([self.columns[f"{base}[{i}]"] for i in range(1, count + 1)])


def read_run(folder: Path) -> RunResults:
    """The results.csv and summary.json of a `master run` folder."""
    try:
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
        with open(folder / "results.csv", encoding="utf-8", newline="") as file:
            names = next(csv.reader(file))
            table = np.loadtxt(file, delimiter=",", ndmin=2)
    except (OSError, ValueError, StopIteration) as error:
        raise ReportError(f"{folder}: cannot read the run's results ({error})") from error
    return RunResults(name=summary["scenario"], times=table[:, 0],
                      columns={name: table[:, i] for i, name in enumerate(names) if i},
                      step_size=summary["step_size"], status=summary["status"],
                      parameters=summary.get("parameters", {}))


def plant_robot(run: RunResults):
    """The Robot the run's plant simulated: its robot parameters as the run applied them,
    the FMU's defaults (Eq. 65) for those it did not set."""
    from fsr.robot import Robot, RobotParameters
    defaults = asdict(RobotParameters())
    applied = {name: float(run.parameters.get(f"{PLANT}.{name}", value)) for name, value in defaults.items()}
    return Robot(RobotParameters(**applied))


def _figure(rows: int = 1, height: float = 3.2):
    figure = new_figure(height=height * rows)
    return figure, figure.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]


def _series(run: RunResults, panels: Sequence[tuple[str, Sequence[str]]], title: str, path: Path) -> Path:
    """One panel per (y label, columns) against time; saved to `path`."""
    figure, axes = _figure(len(panels))
    for ax, (label, names) in zip(axes, panels):
        for name in names:
            ax.plot(run.times, run.columns[name], label=name, linewidth=0.9)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if len(names) > 1:
            ax.legend(fontsize="small")
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(f"{title}: {run.name}, T = {run.step_size:g} s ({run.status})")
    figure.savefig(path, dpi=DPI)
    return path


def configuration_figure(run: RunResults, path: Path) -> Path:
    """Fig. 4: the robot (base, flexible arms 1 and 2, end effector) at SNAPSHOTS evenly spaced
    times, the end effector's path and the target's, in the inertial plane (m)."""
    robot = plant_robot(run)
    q = run.vector("plant.q", 16)
    figure, (ax,) = _figure(height=6.5)
    half = robot.parameters.L0
    square = np.array([[-half, -half], [half, -half], [half, half], [-half, half], [-half, -half]])
    for k in np.linspace(0, len(run.times) - 1, SNAPSHOTS).astype(int):
        shade = 0.25 + 0.75 * k / max(len(run.times) - 1, 1)
        c, s = np.cos(q[k, 2]), np.sin(q[k, 2])
        base = q[k, :2] + square @ np.array([[c, s], [-s, c]])
        ax.plot(base[:, 0], base[:, 1], color=BASE_COLOR, alpha=shade, linewidth=0.8)
        joints = robot.joint_positions(q[k])
        for b, (body, color) in enumerate(zip(robot.body_points(q[k], points=12), ARM_COLORS)):
            end = body.positions[-1] if b == 2 else joints[b + 1]
            line = np.vstack([joints[b], body.positions, end])
            ax.plot(line[:, 0], line[:, 1], color=color, alpha=shade, linewidth=1.2)
    if run.has("plant.ye[1]", "plant.ye[2]"):
        ax.plot(run.columns["plant.ye[1]"], run.columns["plant.ye[2]"], "k-", linewidth=0.8,
                label="end effector")
    if run.has("target.yt[1]", "target.yt[2]"):
        ax.plot(run.columns["target.yt[1]"], run.columns["target.yt[2]"], "k--", linewidth=0.8,
                label="target")
        ax.legend(fontsize="small")
    ax.set_aspect("equal")
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")
    ax.set_title(f"Robot configuration every {run.times[-1] / (SNAPSHOTS - 1):.2g} s: {run.name}, "
                 f"T = {run.step_size:g} s")
    figure.savefig(path, dpi=DPI)
    return path


RUN_FIGURES: tuple[tuple[str, tuple[str, ...], Callable[[RunResults, Path], Path]], ...] = (
    ("fig4_configuration", tuple(f"plant.q[{i}]" for i in range(1, 17)), configuration_figure),
    ("fig5_orientation", ("tracker.e[3]", "tracker.ed[3]"), lambda run, path: _series(
        run, [("e(3) (rad)", ["tracker.e[3]"]), ("de(3)/dt (rad/s)", ["tracker.ed[3]"])],
        "Orientation error and rate", path)),
    ("fig6_tip", ("plant.u_tip[1]",), lambda run, path: _series(
        run, [("u_1(L1) (m)", ["plant.u_tip[1]"])], "Tip deflection of arm 1", path)),
    ("fig7_commands", ("tracker.F[1]", "tracker.F[3]", "tracker.F[6]"), lambda run, path: _series(
        run, [("Fx (N)", ["tracker.F[1]"]), ("M0 (N m)", ["tracker.F[3]"]), ("M3 (N m)", ["tracker.F[6]"])],
        "Rigid-body commands", path)),
    ("fig8_disturbance_rejection", tuple(f"lqr.Q_er[{i}]" for i in range(6, 11)), lambda run, path: _series(
        run, [("Q_er, arm 2", [f"lqr.Q_er[{i}]" for i in range(6, 11)])],
        "Disturbance rejection on body 2 (generalized elastic forces)", path)),
    ("fig9_lqr", ("lqr.tau[8]",) + tuple(f"lqr.Q_ee[{i}]" for i in range(6, 11)), lambda run, path: _series(
        run, [("Q_ee, arm 2", [f"lqr.Q_ee[{i}]" for i in range(6, 11)]), ("tau2(3) (N m)", ["lqr.tau[8]"])],
        "LQR on body 2", path)),
)


def run_figures(run: RunResults, out: Path) -> list[Path]:
    """Every figure of RUN_FIGURES whose columns the run has, as out/<scenario>_<figure>.png."""
    out.mkdir(parents=True, exist_ok=True)
    return [draw(run, out / f"{run.name}_{name}.png") for name, needed, draw in RUN_FIGURES
            if run.has(*needed)]


def bursting_figure(discrete: RunResults, fine: RunResults, path: Path, column: str = "tracker.F[1]") -> Path:
    """Fig. 3: `column` of a discrete run (dashed) over a fine-step run (solid)."""
    for run in (discrete, fine):
        if not run.has(column):
            raise ReportError(f"{run.name} (T = {run.step_size:g} s) has no column {column}")
    figure, (ax,) = _figure(height=4.0)
    ax.plot(fine.times, fine.columns[column], "-", linewidth=1.0, label=f"T = {fine.step_size:g} s")
    ax.plot(discrete.times, discrete.columns[column], "--", linewidth=0.7,
            label=f"T = {discrete.step_size:g} s")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(f"{column} (N)")
    ax.set_title(f"Bursting: {discrete.name}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=DPI)
    return path
