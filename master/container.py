"""A scenario as a container description of fmu-manipulation-toolbox (`fmucontainer`): its FMUs
and a JSON file listing them, their connections (`link`) and the parameter values of the SSD
and .ssv files (`start`), which fmucontainer's own SSP reader does not apply.

The container identifies an embedded FMU by its file name: each component needs a file of its
own, and it has no linear transformation of a connection; it embeds FMI 2.0 and 3.0 FMUs, not
FMI 1.0 ones. Each is refused with the place.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

from .errors import Problem, SspError
from .plan import RunPlan


def container_description(plan: RunPlan, outputs: tuple[str, ...] = ()) -> dict:
    """The fmucontainer JSON document of `plan`: name, step_size, fmu (file names), link,
    start, and `outputs` (``instance.variable``) exposed as container outputs named
    ``instance_variable`` with the brackets dropped (``plant.q[1]`` as ``plant_q_1``)."""
    files = {c.name: c.fmu_path.name for c in plan.description.components}
    problems = [Problem(c.location, f"{c.name}: the FMU file {files[c.name]} serves another component too "
                                    "(a container names its FMUs by file)")
                for c in plan.description.components if list(files.values()).count(files[c.name]) > 1]
    problems += [Problem(c.connection.location, f"{c.connection.start} -> {c.connection.end}: a container "
                                                "takes no linear transformation")
                 for c in plan.couplings if (c.connection.factor, c.connection.offset) != (1.0, 0.0)]
    problems += [Problem(c.location, f"{c.name}: an FMI 1.0 FMU (a container embeds FMI 2.0 and 3.0 FMUs)")
                 for c in plan.description.components if plan.fmus[c.name].fmi_version == "1.0"]
    if problems:
        raise SspError(problems)
    links = [[files[c.connection.start_element], c.connection.start_connector,
              files[c.connection.end_element], c.connection.end_connector] for c in plan.couplings]
    starts = [[files[p.component], p.name, _text(p.value)] for p in plan.parameters]
    exposed = [[files[name.partition(".")[0]], name.partition(".")[2], _exposed(name)] for name in outputs]
    return {"name": f"{plan.description.run_name}.fmu", "step_size": plan.experiment.step_size,
            "fmu": sorted(set(files.values())), "link": links, "start": starts, "output": exposed}


def write_container_folder(plan: RunPlan, out: Path, outputs: tuple[str, ...] = ()) -> Path:
    """out/ with the scenario's FMUs and out/<scenario>.json (a variant's: <scenario>-<variant
    stem>.json); -> the JSON file."""
    document = container_description(plan, outputs)
    out.mkdir(parents=True, exist_ok=True)
    for component in plan.description.components:
        shutil.copyfile(component.fmu_path, out / component.fmu_path.name)
    path = out / f"{plan.description.run_name}.json"
    path.write_text(json.dumps(document, indent=1) + "\n", encoding="utf-8")
    return path


def _text(value) -> str:
    if isinstance(value, bool):
        return "1" if value else "0"
    return repr(value) if isinstance(value, float) else str(value)


def _exposed(name: str) -> str:
    return name.replace(".", "_").replace("[", "_").replace("]", "")
