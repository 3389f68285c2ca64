"""Packing scenario folders ssp/<name>/ (SystemStructure.ssd, optional variants: other .ssd
files of the folder, and .ssv files) with the FMUs they name (source="resources/<fmu>.fmu",
taken from build/fmus/<fmu>.fmu) into build/ssp/<name>.ssp archives, each variant checked by
reading it back."""
from __future__ import annotations

import tempfile
import zipfile
from pathlib import Path, PurePosixPath

from .errors import Problem, SspError
from .plan import read_scenario
from .ssp import SSD_NAME
from .xmlio import read_xml, tag

RESOURCES = "resources"


def pack_scenarios(scenarios: Path, fmu_dir: Path, out_dir: Path) -> list[Path]:
    """Pack every folder of `scenarios` that holds a SystemStructure.ssd; SspError lists
    every problem of every scenario."""
    packed, problems = [], []
    for folder in sorted(p for p in scenarios.iterdir() if (p / SSD_NAME).is_file()):
        try:
            packed.append(pack_scenario(folder, fmu_dir, out_dir / f"{folder.name}.ssp"))
        except SspError as error:
            problems.extend(Problem(f"{folder.name}/{p.location}", p.message) for p in error.problems)
    if problems:
        raise SspError(problems)
    return packed


def pack_scenario(folder: Path, fmu_dir: Path, archive: Path) -> Path:
    """Write `archive` from one scenario folder and the FMUs it references; returns it."""
    variants = [SSD_NAME] + sorted(p.name for p in folder.glob("*.ssd") if p.name != SSD_NAME)
    members = {name: folder / name for name in variants}
    members.update({p.relative_to(folder).as_posix(): p for p in sorted(folder.rglob("*.ssv"))})
    for name in variants:
        members.update(_fmu_members(folder, name, fmu_dir))
    archive.parent.mkdir(parents=True, exist_ok=True)
    partial = archive.with_suffix(".ssp.partial")
    with zipfile.ZipFile(partial, "w", compression=zipfile.ZIP_DEFLATED) as zipped:
        for name, path in members.items():
            zipped.write(path, arcname=name)
    try:
        for name in variants:
            with tempfile.TemporaryDirectory(prefix="master-pack-") as workdir:
                read_scenario(partial, Path(workdir), name)
    except SspError:
        partial.unlink()
        raise
    partial.replace(archive)
    return archive


def _fmu_members(folder: Path, ssd_name: str, fmu_dir: Path) -> dict[str, Path]:
    document = read_xml(folder / ssd_name, ssd_name)
    members, problems = {}, []
    for component in document.iter(tag("ssd", "Component")):
        source = PurePosixPath(component.get("source", ""))
        if len(source.parts) != 2 or source.parts[0] != RESOURCES or source.suffix != ".fmu":
            problems.append(Problem(f"{ssd_name}:{component.sourceline}",
                                    f"source {str(source)!r} is not resources/<name>.fmu"))
            continue
        built = fmu_dir / source.name
        if not built.is_file():
            problems.append(Problem(f"{ssd_name}:{component.sourceline}", f"{built} has not been built"))
            continue
        members[source.as_posix()] = built
    if problems:
        raise SspError(problems)
    return members
