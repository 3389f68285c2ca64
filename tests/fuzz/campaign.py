"""The fuzz campaign of the master's readers (not part of the test suite: pytest collects no
file of this folder).

    python -m tests.fuzz.campaign --out fuzz-out [--max N] [--seconds S] [--seed K]
                                  [--cli-fraction F] [--timeout S]
    python -m tests.fuzz.campaign --replay fuzz-out [...]    (the kept inputs, read again)

Starts from the valid scenarios of ssp/ (their FMUs from build/fmus, after `master build`)
and from the test kit of tests/master/conftest.py (clock -> gain -> integrator, an inline
parameter set, an .ssv file), and mutates the SSD, the .ssv files, the FMUs' model
descriptions, the zip structure of the FMUs and of the .ssp archive, the scenario folder and
the command-line options. Each input is read in a worker process by master.plan.prepare (or
read_scenario), or, for a fraction of them, through `master validate` or `master run` in a
subprocess. The only good outcomes are: accepted, or refused with SspError (exit code 2) on
one line without a traceback. Anything else is a failure -- another exception, a message on
more than one line, a traceback, exit code 1 or a signal, a hang past the timeout, a crash
of the worker -- and its input is kept in OUT/failures/<n>-<kind>/ with reason.txt.

Prints counts every 10 s and at the end (inputs, by outcome, inputs per second); writes
OUT/report.json.
"""
from __future__ import annotations

import argparse
import ast
import collections
import io
import json
import multiprocessing
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time
import traceback
import warnings
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from tests.fuzz import mutators

REPO = Path(__file__).resolve().parents[2]
KIT_FMUS = ("MtClock", "MtGain", "MtIntegrator", "MtFaulty")
GOOD = ("accepted", "rejected", "cli accepted", "cli rejected", "cli usage error", "cli stopped run")
NOT_INPUTS = ("mutator error (not an input)",)
MAX_KEPT = 5000


@dataclass
class Seed:
    """A valid scenario as {relative path: bytes}. FMUs are their model description only
    (what the readers look at); `full` holds the built FMUs, for the runs of `master run`."""

    name: str
    files: dict[str, bytes]
    full: dict[str, bytes] = field(default_factory=dict)


def small_fmu(fmu: bytes) -> bytes:
    """The FMU's modelDescription.xml and the first bytes of its libraries (what the readers
    look at) as a new FMU."""
    with zipfile.ZipFile(io.BytesIO(fmu)) as zipped:
        names = zipped.namelist()
        kept = {name: zipped.read(name) for name in names if name == "modelDescription.xml"}
        kept.update({name: zipped.read(name)[:64] for name in names
                     if name.startswith("binaries/") and not name.endswith("/")})
    return mutators.write_zip(kept)


def kit_seeds(fmu_dir: Path) -> list[Seed]:
    from tests.master.conftest import Scenario
    chain = (Scenario().add("clock", "MtClock").add("gain", "MtGain", k=2.0).add("integrator", "MtIntegrator")
             .connect("clock.t", "gain.u", factor=2.0, offset=0.5).connect("gain.y", "integrator.u"))
    chain.ssv["integrator"] = ("integrator.ssv", {"x0": 1.25})
    osp = (Scenario(annotation="osp").add("clock", "MtClock").add("faulty", "MtFaulty", mode=0)
           .connect("clock.t", "faulty.u"))
    seeds = []
    for name, scenario in (("kit chain", chain), ("kit osp", osp)):
        with tempfile.TemporaryDirectory() as folder:
            written = scenario.write(Path(folder), fmu_dir)
            full = {p.relative_to(written).as_posix(): p.read_bytes() for p in sorted(written.rglob("*"))
                    if p.is_file()}
        files = {k: small_fmu(v) if k.endswith(".fmu") else v for k, v in full.items()}
        seeds.append(Seed(name, files, full))
    return seeds


def robot_seeds(fmu_dir: Path) -> list[Seed]:
    seeds = []
    for folder in sorted(p for p in (REPO / "ssp").iterdir() if (p / "SystemStructure.ssd").is_file()):
        files = {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}
        for fmu in sorted(fmu_dir.glob("*.fmu")):
            files[f"resources/{fmu.name}"] = small_fmu(fmu.read_bytes())
        seeds.append(Seed(f"robot {folder.name}", files))
    return seeds


def build_kit_fmus(out: Path) -> Path:
    from pythonfmu import FmuBuilder
    from tests.master.conftest import FMU_SOURCES, TEST_FMUS
    out.mkdir(parents=True, exist_ok=True)
    for name, source in TEST_FMUS.items():
        if not (out / f"{name}.fmu").is_file():
            FmuBuilder.build_FMU(FMU_SOURCES / source, dest=out)
    return out


# ------------------------------------------------------------------------------ inputs
@dataclass
class Input:
    seed: Seed
    files: dict[str, bytes]
    archive: float | None = None          # the scenario as an .ssp, mutated from this seed; else a folder
    extras: list[tuple[str, str]] = field(default_factory=list)  # (kind, path): link, folder
    what: list[str] = field(default_factory=list)


def make_input(rng: random.Random, seeds: list[Seed]) -> Input:
    """A mutated copy of a seed; the kit's and the robot's seeds are drawn equally often."""
    family = rng.choice(sorted({s.name.split()[0] for s in seeds}))
    seed = rng.choice([s for s in seeds if s.name.startswith(family)])
    item = Input(seed, dict(seed.files))
    for _ in range(1 if rng.random() < 0.7 else 2):
        rng.choice(OPERATIONS)(rng, item)
    return item


def make_input_or_report(rng: random.Random, seeds: list[Seed], counts) -> Input:
    """make_input, counting (and printing) a failure of the campaign's own mutators instead of
    ending a long campaign on it: they are random code, and the readers are what is tested."""
    while True:
        try:
            return make_input(rng, seeds)
        except Exception:  # noqa: BLE001 -- see the docstring
            counts["mutator error (not an input)"] += 1
            traceback.print_exc()


def _mutate_ssd(rng, item):
    if "SystemStructure.ssd" not in item.files:
        return
    item.files["SystemStructure.ssd"] = mutators.mutate_xml(rng, item.files["SystemStructure.ssd"])
    item.what.append("ssd")


def _mutate_ssv(rng, item):
    names = [n for n in item.files if n.endswith(".ssv")]
    if not names:
        return _mutate_ssd(rng, item)
    name = rng.choice(names)
    item.files[name] = mutators.mutate_xml(rng, item.files[name])
    item.what.append(name)


def _fmu_entries(item, name) -> dict[str, bytes] | None:
    """The entries of an FMU of the input; None once an earlier mutation broke its zip."""
    try:
        with zipfile.ZipFile(io.BytesIO(item.files[name])) as zipped:
            return {info.filename: zipped.read(info) for info in zipped.infolist()}
    except (zipfile.BadZipFile, EOFError, zlib.error, RuntimeError, NotImplementedError, ValueError, OSError):
        return None


def _mutate_model_description(rng, item):
    names = [n for n in item.files if n.endswith(".fmu")]
    if not names:
        return _mutate_ssd(rng, item)
    name = rng.choice(names)
    entries = _fmu_entries(item, name)
    if entries is None or "modelDescription.xml" not in entries:
        return _mutate_ssd(rng, item)
    entries["modelDescription.xml"] = mutators.mutate_xml(rng, entries["modelDescription.xml"])
    item.files[name] = mutators.write_zip(entries)
    item.what.append(f"{name}!modelDescription.xml")


def _mutate_fmu_zip(rng, item):
    names = [n for n in item.files if n.endswith(".fmu")]
    if not names:
        return _mutate_ssd(rng, item)
    name = rng.choice(names)
    entries = _fmu_entries(item, name)
    if entries is None:
        return _mutate_ssd(rng, item)
    item.files[name] = mutators.mutate_zip(rng, entries)
    item.what.append(f"{name} (zip)")


def _mutate_folder(rng, item):
    choice = rng.random()
    names = list(item.files)
    if choice < 0.3:
        del item.files[rng.choice(names)]
        item.what.append("file removed")
    elif choice < 0.55:
        item.files[rng.choice(["notes.txt", "resources/x.fmu", "extra/a/b", "x.ssv", ".hidden"])] = b"x"
        item.what.append("file added")
    elif choice < 0.8:
        item.extras.append(("link", rng.choice(names)))
        item.what.append("symbolic link")
    else:
        name = rng.choice(names)
        del item.files[name]
        item.extras.append(("folder", name))
        item.what.append("folder in place of a file")


def _as_archive(rng, item):
    item.archive = rng.random()
    item.what.append("archive")


OPERATIONS = [_mutate_ssd] * 5 + [_mutate_ssv] * 2 + [_mutate_model_description] * 2 + \
             [_mutate_fmu_zip, _mutate_folder, _as_archive, _as_archive]


def write_input(item: Input, folder: Path, full_fmus: bool) -> Path:
    """The input on disk below `folder`: the scenario folder or the .ssp archive."""
    files = dict(item.files)
    if full_fmus:  # the built FMUs where the input did not change them
        files.update({k: v for k, v in item.seed.full.items() if item.files.get(k) == item.seed.files.get(k)
                      and k in item.files})
    if item.archive is not None:
        rng = random.Random(item.archive)
        path = folder / "scenario.ssp"
        path.write_bytes(mutators.mutate_zip(rng, files) if rng.random() < 0.8 else mutators.write_zip(files))
        return path
    root = folder / "scenario"
    for name, data in files.items():
        target = root / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
    for kind, name in item.extras:
        target = root / name
        target.parent.mkdir(parents=True, exist_ok=True)
        if kind == "link":
            target.unlink(missing_ok=True)
            target.symlink_to(folder / "outside")
            (folder / "outside").write_bytes(b"outside")
        elif not target.is_dir():
            target.unlink(missing_ok=True)
            target.mkdir(parents=True)
    return root


# ------------------------------------------------------------------------------ worker
def _worker(connection) -> None:
    """Reads each input sent by the campaign with master.plan; answers (outcome, detail)."""
    from master.errors import SspError
    from master.plan import RunOptions, prepare, read_scenario
    while True:
        job = connection.recv()
        if job is None:
            return
        mode, path, workdir = job
        try:
            if mode == "prepare":
                prepare(Path(path), Path(workdir), RunOptions())
            else:
                read_scenario(Path(path), Path(workdir))
            answer = ("accepted", "")
        except SspError as error:
            text = str(error)
            answer = ("rejected", "") if "\n" not in text and "\r" not in text else \
                ("multi-line message", text)
        except BaseException as error:  # the campaign's purpose: every other exception is a finding
            answer = (f"exception {type(error).__name__}", traceback.format_exc())
        connection.send(answer)


class Worker:
    def __init__(self):
        self.context = multiprocessing.get_context("fork")
        self.start()

    def start(self):
        self.parent, child = self.context.Pipe()
        self.process = self.context.Process(target=_worker, args=(child,), daemon=True)
        self.process.start()

    def read(self, mode: str, path: Path, workdir: Path, timeout: float) -> tuple[str, str]:
        self.parent.send((mode, str(path), str(workdir)))
        if not self.parent.poll(timeout):
            self.process.kill()
            self.process.join()
            self.start()
            return "hang", f"no answer within {timeout} s"
        try:
            return self.parent.recv()
        except EOFError:
            self.process.join()
            code = self.process.exitcode
            self.start()
            return "crash", f"worker ended with exit code {code}"


def run_cli(path: Path, options: list[str], folder: Path, timeout: float) -> tuple[str, str]:
    """`master validate|run` on the input; (outcome, detail)."""
    command = [sys.executable, "-m", "master", *options[:1], str(path), *options[1:]]
    if options[0] == "run":
        command += ["--out", str(folder / "out"), "--quiet"]
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=timeout, cwd=folder,
                              env={**os.environ, "OPENBLAS_NUM_THREADS": "1"}, errors="replace")
    except subprocess.TimeoutExpired:
        return "cli hang", " ".join(command)
    detail = f"command: {command}\nexit code: {done.returncode}\nstderr:\n{done.stderr}\nstdout:\n{done.stdout[-4000:]}"
    lines = done.stderr.splitlines()
    if "Traceback" in done.stderr:
        return "cli traceback", detail
    if done.returncode == 0:
        return "cli accepted", ""
    if done.returncode in (3, 4) and options[0] == "run":
        return "cli stopped run", ""
    if done.returncode == 2 and len(lines) == 1 and lines[0].startswith("master: "):
        return "cli rejected", ""
    if done.returncode == 2 and len(lines) == 1 and lines[0].startswith("master"):
        return "cli usage error", ""
    if done.returncode == 2:
        return "cli not one line", detail
    return f"cli exit code {done.returncode}", detail


# ------------------------------------------------------------------------------ campaign
def main(argv: list[str] | None = None) -> int:
    arguments = _parser().parse_args(argv)
    warnings.simplefilter("ignore")  # zipfile's "Duplicate name" when an input duplicates an entry
    if arguments.replay:
        return replay(arguments.replay, arguments.timeout, arguments.cli_timeout)
    out = arguments.out
    (out / "failures").mkdir(parents=True, exist_ok=True)
    rng = random.Random(arguments.seed)
    built = REPO / "build" / "fmus"
    seeds = kit_seeds(build_kit_fmus(out / "kit_fmus")) + (robot_seeds(built) if built.is_dir() else [])
    worker = Worker()
    counts: collections.Counter[str] = collections.Counter()
    kept = 0
    started = last_report = time.monotonic()
    scratch = Path(tempfile.mkdtemp(prefix="fuzz-"))
    try:
        while _inputs(counts) < arguments.max and time.monotonic() - started < arguments.seconds:
            item = make_input_or_report(rng, seeds, counts)
            cli = rng.random() < arguments.cli_fraction
            folder = scratch / "input"
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir()
            path = write_input(item, folder, full_fmus=cli and bool(item.seed.full))
            if cli:
                # `run` only with the built FMUs: a changed FMU has a stub for a library
                unchanged = all(item.files.get(k) == v for k, v in item.seed.files.items() if k.endswith(".fmu"))
                command = rng.choice(["validate", "validate", "run"]) if unchanged and item.seed.full else "validate"
                options = [command, *mutators.arguments(rng)] if command == "validate" else \
                    ["run", "--step", "0.1", "--stop", "0.3"]
                outcome, detail = run_cli(path, options, folder, arguments.cli_timeout)
            else:
                # prepare reads the FMUs too: always for the kit's small ones, for the robot's
                # (four model descriptions of hundreds of variables) when one was mutated or
                # one input in five
                fmu_mutated = any(".fmu" in what for what in item.what)
                robot = item.seed.name.startswith("robot")
                mode = "prepare" if (fmu_mutated or not robot or rng.random() < 0.2) and rng.random() < 0.9 \
                    else "read"
                options = [mode]
                outcome, detail = worker.read(mode, path, folder / "work", arguments.timeout)
            counts[outcome] += 1
            if outcome not in GOOD and kept < MAX_KEPT:
                kept += 1
                _keep(out / "failures" / f"{_inputs(counts):07d}-{_slug(outcome)}", folder, path, item,
                      options, outcome, detail)
            if time.monotonic() - last_report > 10:
                last_report = time.monotonic()
                print(_line(counts, last_report - started), flush=True)
    finally:
        worker.parent.send(None)
        shutil.rmtree(scratch, ignore_errors=True)
    elapsed = time.monotonic() - started
    report = {"inputs": _inputs(counts), "seconds": round(elapsed, 1),
              "inputs_per_second": round(_inputs(counts) / elapsed, 1), "outcomes": dict(counts.most_common()),
              "failures": sum(n for k, n in counts.items() if k not in GOOD + NOT_INPUTS), "seed": arguments.seed}
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    print(_line(counts, elapsed))
    print(json.dumps(report, indent=2))
    return 1 if report["failures"] else 0


def replay(folders: list[Path], timeout: float, cli_timeout: float) -> int:
    """Read again every input kept in FOLDER/failures/ (as it was read then: in process or
    through the command line), with the code as it is now; print each outcome."""
    worker = Worker()
    counts: collections.Counter[str] = collections.Counter()
    try:
        for kept in sorted(k for folder in folders for k in (folder / "failures").iterdir()):
            how = next(line for line in (kept / "reason.txt").read_text().splitlines() if line.startswith("how: "))
            options = ast.literal_eval(how.removeprefix("how: "))
            path = next(p for p in kept.iterdir() if p.name in ("scenario", "scenario.ssp"))
            with tempfile.TemporaryDirectory(prefix="fuzz-replay-") as folder:
                if options[0] in ("validate", "run"):
                    outcome, _detail = run_cli(path, options, Path(folder), cli_timeout)
                else:
                    outcome, _detail = worker.read(options[0], path, Path(folder) / "work", timeout)
            counts[outcome] += 1
            print(f"{kept.name}: {outcome}", flush=True)
    finally:
        worker.parent.send(None)
    failures = sum(n for k, n in counts.items() if k not in GOOD)
    print(f"{counts.total()} kept inputs read again: {dict(counts.most_common())}; {failures} still fail")
    return 1 if failures else 0


def _keep(target: Path, folder: Path, path: Path, item: Input, options, outcome: str, detail: str) -> None:
    target.mkdir(parents=True, exist_ok=True)
    if path.is_dir():
        shutil.copytree(path, target / path.name, symlinks=True)
    else:
        shutil.copy(path, target / path.name)
    (target / "reason.txt").write_text(f"outcome: {outcome}\nseed scenario: {item.seed.name}\n"
                                       f"mutated: {', '.join(item.what)}\nhow: {options}\n\n{detail}\n",
                                       errors="replace")


def _inputs(counts) -> int:
    return counts.total() - sum(counts[k] for k in NOT_INPUTS)


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in text)[:40]


def _line(counts, elapsed: float) -> str:
    total = _inputs(counts)
    outcomes = ", ".join(f"{k} {n}" for k, n in counts.most_common())
    return f"{total} inputs in {elapsed:.0f} s ({total / max(elapsed, 1e-9):.1f}/s): {outcomes}"


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m tests.fuzz.campaign",
                                     description=__doc__.splitlines()[0])
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--out", type=Path, help="folder for failures/ and report.json")
    what.add_argument("--replay", type=Path, nargs="+", metavar="OUT",
                      help="instead: read again the failing inputs kept in these OUT folders")
    parser.add_argument("--max", type=int, default=10**9, help="stop after N inputs")
    parser.add_argument("--seconds", type=float, default=float("inf"), help="stop after S seconds")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--cli-fraction", type=float, default=0.01,
                        help="fraction of the inputs run through the CLI instead (default 0.01)")
    parser.add_argument("--timeout", type=float, default=30.0, help="per input, in process (s)")
    parser.add_argument("--cli-timeout", type=float, default=120.0, help="per CLI run (s)")
    return parser


if __name__ == "__main__":
    sys.exit(main())
