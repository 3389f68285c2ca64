"""The corpus's `stairs` scenario (tests/master/corpus/stairs): FMUs that end the run and that
exchange every scalar type, in each FMI version, in files written as other tools write them
(an SSD in ISO-8859-1, one in UTF-16, an .ssv in windows-1252, model descriptions in ISO-8859-1
and UTF-16). `up` (a Stair FMU, tests/master/foreign/c/stair_model.h: height 0.5 from up.ssv,
stop_at 0.75 inline) counts its steps of 0.1 s and asks to end the run at 0.75 s; `down` takes
its count (Integer, and as a Real), odd (Boolean) and mode (Enumeration). Gauss-Seidel: down
steps first (up's outputs are states), so its inputs in row k are up's outputs of row k - 1.
Every row is checked against the model's equations; the runs go through the command line."""
from __future__ import annotations

import csv
import json
import re
import zipfile
from pathlib import Path

import pytest

from tests.master.foreign.builders import LATIN1_DESCRIPTION
from tests.master.test_master_corpus import corpus_scenario, foreign_fmus, master  # noqa: F401 (fixture)

VARIANTS = {"SystemStructure": "fmi2DoStep", "Fmi1": "fmi1DoStep", "Fmi3": "fmi3DoStep", "Encodings": "fmi2DoStep"}
# the connector of up that feeds down.n_in and down.r_in in each variant, and its value in row k
COUNT_AS = {"Fmi3": ("c8", "half", lambda k: k / 2)}


@pytest.fixture(scope="module")
def stairs(foreign_fmus, tmp_path_factory) -> Path:
    return corpus_scenario("stairs", foreign_fmus, tmp_path_factory.mktemp("stairs"))


def run(scenario: Path, out: Path, variant: str, *options) -> tuple:
    """(the finished process, the header, the rows as text cells, summary.json)."""
    done = master("run", scenario, "--out", out, "--quiet", "--variant", variant, *options)
    with open(out / "results.csv", newline="") as file:
        header, *rows = list(csv.reader(file))
    return done, header, rows, json.loads((out / "summary.json").read_text())


def _expected_row(k: int, variant: str) -> dict[str, float]:
    """The model's values in row k (k >= 0) of every column but the clocks."""
    real_of = COUNT_AS.get(variant, ("count", "count", float))[2]
    previous = max(k - 1, 0)  # down's inputs: up's outputs of the row before (row 0: the initial ones)
    n, b, e, r = previous, previous % 2, 1 + previous % 3, real_of(previous)
    row = {"up.count": k, "up.level": 0.5 * k, "up.odd": k % 2, "up.mode": 1 + k % 3,
           "down.n_in": n, "down.b_in": b, "down.e_in": e, "down.r_in": r, "down.count": k,
           "down.echo": (r + n + 10 * b + 100 * e) if k else 0.0, "down.twice": 2 * n if k else 0}
    if variant == "Fmi3":
        row.update({f"up.{width}": k for width in ("c8", "u8", "c16", "u16", "u32", "c64")})
        row.update({"up.u64": 2 ** 40 + k, "up.half": k / 2})
    return row


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_an_fmu_that_ends_the_run_ends_it_normally_with_its_step_recorded(stairs, tmp_path, variant):
    """up's step from 0.7 over 0.1 reaches stop_at = 0.75: the run ends there, exit 0, one
    line; the last row is at up's last successful time, 0.75, with up's values there and
    down's after the step it completed (to 0.8)."""
    done, header, rows, summary = run(stairs, tmp_path / "out", variant)
    assert done.returncode == 0 and done.stderr == "", done.stderr
    run_name = "stairs" if variant == "SystemStructure" else f"stairs-{variant}"
    assert done.stdout.splitlines() == [f"{run_name}: terminated: up ended the simulation at "
                                        f"t=0.75 s after 8 steps -> {tmp_path / 'out'}"]
    assert (summary["status"], summary["ended_by"], summary["time"], summary["steps"]) == ("terminated", ["up"], 0.75, 8)
    column = {name: i for i, name in enumerate(header)}
    assert [float(row[0]) for row in rows] == [k * 0.1 for k in range(8)] + [0.75]
    for k, row in enumerate(rows):
        for name, value in _expected_row(k, variant).items():
            assert float(row[column[name]]) == value, (k, name)
        assert float(row[column["up.clock"]]) == pytest.approx(float(row[0]), rel=1e-15), k
    assert float(rows[-1][column["down.clock"]]) == pytest.approx(0.8, rel=1e-15)


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_integer_boolean_and_enumeration_columns_are_written_as_integers(stairs, tmp_path, variant):
    _, header, rows, _ = run(stairs, tmp_path / "out", variant)
    last = dict(zip(header, rows[-1]))
    assert (last["up.count"], last["up.odd"], last["up.mode"], last["down.b_in"], last["down.e_in"]) == (
        "8", "0", "3", "1", "2")
    assert (last["up.level"], last["down.echo"]) == ("4.0", repr(_expected_row(8, variant)["down.echo"]))
    if variant == "Fmi3":
        assert (last["up.u64"], last["up.c8"], last["up.half"], last["down.n_in"]) == ("1099511627784", "8", "4.0", "7")


@pytest.mark.parametrize("variant", ["SystemStructure", "Fmi1", "Fmi3"])
def test_a_step_the_fmu_completes_as_it_ends_the_run_is_the_row_at_t_k_plus_1(stairs, tmp_path, variant):
    done, header, rows, summary = run(stairs, tmp_path / "out", variant, "--set", "up.stop_at=0.8")
    assert done.returncode == 0 and (summary["status"], summary["time"]) == ("terminated", 0.8)
    assert float(rows[-1][0]) == 0.8 and len(rows) == 9
    assert rows[-1][header.index("up.count")] == "8"


@pytest.mark.parametrize("variant", ["SystemStructure", "Fmi1", "Fmi3"])
def test_a_discard_without_ending_the_run_stays_a_failure(stairs, tmp_path, variant):
    """terminates = false: the same step returns Discard (FMI 1.0/2.0: terminated status false;
    FMI 3.0: without terminateSimulation): stopped by FMU, exit 3, results up to 0.7 s."""
    done, header, rows, summary = run(stairs, tmp_path / "out", variant, "--set", "up.terminates=false")
    assert done.returncode == 3
    assert done.stderr == f"master: up: {VARIANTS[variant]} returned Discard at t=0.7000000000000001 s\n"
    assert summary["status"] == "stopped by FMU" and summary["failure"]["status"] == "Discard"
    assert [float(row[0]) for row in rows] == [k * 0.1 for k in range(8)]


def _ssd_text(stairs: Path, variant: str) -> str:
    """The variant's SSD as text (in whatever encoding it is written), declared UTF-8."""
    data = (stairs / f"{variant}.ssd").read_bytes()
    text = data.decode("utf-16") if data.startswith((b"\xff\xfe", b"\xfe\xff")) else data.decode("latin-1")
    return re.sub(r'encoding="[^"]*"', 'encoding="UTF-8"', text, count=1)


@pytest.mark.parametrize("variant, edit, message", [
    ("SystemStructure", lambda ssd: ssd.replace('startConnector="count" endElement="down" endConnector="n_in"',
                                                'startConnector="level" endElement="down" endConnector="n_in"'),
     "up.level -> down.n_in: the Real output (Real) cannot drive the Integer input (Integer): SSP 1.0 converts only "
     "Integer to Real"),
    ("SystemStructure", lambda ssd: ssd.replace('startConnector="odd" endElement="down" endConnector="b_in"',
                                                'startConnector="odd" endElement="down" endConnector="r_in"').replace(
        'startConnector="count" endElement="down" endConnector="r_in"',
        'startConnector="count" endElement="down" endConnector="b_in"'),
     "up.odd -> down.r_in: the Boolean output (Boolean) cannot drive the Real input (Real)"),
    ("SystemStructure", lambda ssd: ssd.replace(
        'endConnector="n_in"/>', 'endConnector="n_in"><ssc:LinearTransformation factor="2"/></ssd:Connection>'),
     "up.count -> down.n_in: a linear transformation into the Integer input is not supported (only into a Real)"),
    ("Fmi3", lambda ssd: ssd.replace('"c8"', '"c64"'), "up.c64 -> down.n_in: Int64 values do not all fit the Int32 input"),
    ("Fmi3", lambda ssd: ssd.replace('startConnector="half"', 'startConnector="u64"'),
     "up.u64 -> down.r_in: "),
], ids=["Real to Integer", "Boolean to Real", "transformation into Integer", "Int64 into Int32", "UInt64 to Real"])
def test_connections_ssp_does_not_convert_are_refused_with_their_place(stairs, tmp_path, variant, edit, message):
    (stairs / "Edited.ssd").write_text(edit(_ssd_text(stairs, variant)), encoding="utf-8")
    try:
        done = master("validate", stairs, "--variant", "Edited")
    finally:
        (stairs / "Edited.ssd").unlink()
    if message.endswith(": "):  # Integer to Real is SSP's one conversion: valid
        assert done.returncode == 0, done.stdout
        return
    assert done.returncode == 2
    assert re.search(r"^Edited\.ssd:\d+: " + re.escape(message), done.stdout, re.MULTILINE), done.stdout


def test_model_descriptions_in_latin1_and_utf16_are_read_with_their_text(foreign_fmus, tmp_path):
    """The bytes are what 20-sim and other tools write; the text read is the text written."""
    from master.fmus import load_fmu
    from master.xmlio import read_xml
    for name, head, encoding in (("C2StairLatin1", b'<?xml version="1.0" encoding="ISO-8859-1"?>', "latin-1"),
                                 ("C2StairUtf16", b"\xff\xfe<\x00?\x00x\x00m\x00l\x00", "utf-16")):
        with zipfile.ZipFile(foreign_fmus[name]) as fmu:
            data = fmu.read("modelDescription.xml")
        assert data.startswith(head)
        interface = load_fmu(foreign_fmus[name], name, tmp_path / name)
        assert interface.variables["count"].fmi_type == "Integer"
        root = read_xml(tmp_path / name / "modelDescription.xml", name)
        expected = LATIN1_DESCRIPTION if encoding == "latin-1" else data.decode("utf-16").split('description="')[1].split('"')[0]
        assert root.get("description") == expected and "\u00e4" in LATIN1_DESCRIPTION
        assert root.find("ModelVariables/ScalarVariable").get("description") == expected
