"""Safe unpacking of untrusted zip archives (.ssp scenarios and the .fmu files they hold).

Rejected: entries with absolute paths, drive letters, backslashes or ``..`` components,
symbolic links, encrypted entries, compression methods other than stored and deflated, more
entries or more bytes than the limits, entries whose compression ratio marks a zip bomb, an
entry repeated with other contents, and entries that inflate beyond their declared size or
whose data is damaged. An entry repeated with identical bytes (a build script that added a
folder twice) is read once, with one warning on the ``master.input`` logger. Nothing is written
outside `destination`. `unpack_archive` writes every entry; `CheckedArchive` makes the same
checks of every entry and then writes only the entries asked for (a scenario's: the chosen SSD
and the files it references).
"""
from __future__ import annotations

import logging
import stat
import zipfile
import zlib
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from .errors import Problem, SspError

CHUNK_BYTES = 1 << 16
ENCRYPTED = 0x1  # general purpose flag bit 0 (zip APPNOTE 4.4.4)
COMPRESSION_METHODS = (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED)  # what SSP and FMU archives use


@dataclass(frozen=True)
class ArchiveLimits:
    """Upper bounds for one archive: total unpacked bytes, entries, and inflate ratio."""

    max_total_bytes: int = 1 << 30
    max_entries: int = 10_000
    max_ratio: float = 200.0
    ratio_floor_bytes: int = 1 << 20  # entries smaller than this are not ratio-checked


DEFAULT_LIMITS = ArchiveLimits()
INPUT_LOGGER = logging.getLogger("master.input")  # what the master reads past; the CLI shows it


def unpack_archive(archive: Path, destination: Path, limits: ArchiveLimits = DEFAULT_LIMITS,
                   shown_as: str | None = None) -> Path:
    """Unpack `archive` into the (new or empty) folder `destination` and return it; problems
    name it `shown_as` (default: its file name).

    Raises SspError listing every unsafe entry, before anything is written."""
    with CheckedArchive(archive, destination, limits, shown_as) as checked:
        destination.mkdir(parents=True, exist_ok=True)
        for name in checked.names:
            checked.extract(name)
    return destination


class CheckedArchive:
    """An archive whose entries all passed `archive_problems` and whose local headers all
    read (SspError listing every unsafe entry otherwise, before anything is written), from
    which single entries are then extracted on demand into `destination` (a context manager:
    the archive stays open until the block ends).

    `names` are the file entries' names, normalized (``a/./b`` as ``a/b``), in archive order."""

    def __init__(self, archive: Path, destination: Path, limits: ArchiveLimits = DEFAULT_LIMITS,
                 shown_as: str | None = None):
        self.shown = shown_as or archive.name
        self.destination = destination
        self._extracted: dict[str, Path] = {}
        with _readable(self.shown):
            self._zipped = zipfile.ZipFile(archive)
        try:
            entries = self._zipped.infolist()
            problems = archive_problems(self.shown, entries, limits)
            if problems:
                raise SspError(problems)
            for entry in entries:
                _check_header(self._zipped, entry, self.shown)
            self._entries = self._first_of_each(entries)
        except BaseException:
            self._zipped.close()
            raise

    def _first_of_each(self, entries: list[zipfile.ZipInfo]) -> dict[str, zipfile.ZipInfo]:
        """{normalized name: its first entry} of the file entries; SspError for a repeated entry
        whose bytes differ from the first's, one warning for each repeated identically."""
        first: dict[str, zipfile.ZipInfo] = {}
        for entry in entries:
            name = PurePosixPath(entry.filename).as_posix()
            earlier = first.setdefault(name, entry)
            if earlier is entry or entry.is_dir():
                continue
            with _intact(f"{self.shown}!{entry.filename}"):
                if not _same_bytes(self._zipped, earlier, entry):
                    raise SspError([Problem(f"{self.shown}!{entry.filename}", _REPEATED_OTHERWISE)])
            INPUT_LOGGER.warning("%s!%s: the entry appears again with identical bytes: read once",
                                 self.shown, entry.filename)
        return {name: entry for name, entry in first.items() if not entry.is_dir()}

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._entries)

    def extract(self, name: str) -> Path:
        """The file of entry `name` (one of `names`), written into destination at the first
        call (refusing more bytes than the entry declares); KeyError for another name."""
        if name not in self._extracted:
            entry = self._entries[name]
            with _readable(self.shown):
                self._extracted[name] = _extract_entry(self._zipped, entry, self.destination, self.shown)
        return self._extracted[name]

    @property
    def extracted(self) -> tuple[str, ...]:
        """The names extracted so far."""
        return tuple(self._extracted)

    def close(self) -> None:
        self._zipped.close()

    def __enter__(self) -> "CheckedArchive":
        return self

    def __exit__(self, *exception) -> None:
        self.close()


@contextmanager
def _readable(name: str):
    """zipfile's errors for an archive it cannot read as one SspError naming it."""
    try:
        yield
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, NotImplementedError,
            UnicodeDecodeError) as error:  # the last: an entry name flagged UTF-8 that is not
        raise SspError([Problem(name, f"not a readable zip archive ({error})")]) from error


def _check_header(zipped: zipfile.ZipFile, entry: zipfile.ZipInfo, archive_name: str) -> None:
    """Read the local header of `entry` (its name as the central directory has it, its flags)
    without its data, so that an archive with an entry nobody extracts is refused as one
    whose every entry is extracted."""
    try:
        zipped.open(entry).close()
    except (zipfile.BadZipFile, EOFError, NotImplementedError, UnicodeDecodeError, OSError) as error:
        raise SspError([Problem(f"{archive_name}!{entry.filename}",
                                f"cannot be unpacked ({getattr(error, 'strerror', None) or error})")]) from error


def archive_problems(name: str, entries: list[zipfile.ZipInfo], limits: ArchiveLimits) -> list[Problem]:
    """Every reason to refuse these entries, each located as ``archive!entry``."""
    problems = [Problem(f"{name}!{entry.filename}", reason)
                for entry in entries for reason in _entry_problems(entry, limits)]
    if len(entries) > limits.max_entries:
        problems.append(Problem(name, f"{len(entries)} entries, more than {limits.max_entries}"))
    first: dict[tuple[str, ...], zipfile.ZipInfo] = {}
    for entry in entries:  # a repetition that may be identical is compared byte by byte later
        earlier = first.setdefault(PurePosixPath(entry.filename).parts, entry)
        if earlier is not entry and (earlier.is_dir(), earlier.file_size, earlier.CRC) != (
                entry.is_dir(), entry.file_size, entry.CRC):
            problems.append(Problem(f"{name}!{entry.filename}", _REPEATED_OTHERWISE))
    total = sum(entry.file_size for entry in entries)
    if total > limits.max_total_bytes:
        problems.append(Problem(name, f"unpacks to {total} bytes, more than {limits.max_total_bytes}"))
    return problems


_REPEATED_OTHERWISE = "entry appears twice, with different contents"


def _same_bytes(zipped: zipfile.ZipFile, one: zipfile.ZipInfo, other: zipfile.ZipInfo) -> bool:
    """Whether two entries (of the same declared size) hold the same bytes, read in chunks."""
    with zipped.open(one) as first, zipped.open(other) as second:
        while chunk := first.read(CHUNK_BYTES):
            if chunk != second.read(len(chunk)):
                return False
    return True


def _entry_problems(entry: zipfile.ZipInfo, limits: ArchiveLimits) -> list[str]:
    raw = entry.orig_filename
    parts = PurePosixPath(raw.replace("\\", "/")).parts
    reasons = []
    if raw.startswith(("/", "\\")) or (len(raw) > 1 and raw[1] == ":"):
        reasons.append("absolute path")
    if ".." in parts or "\\" in raw:
        reasons.append("path escapes the archive folder")
    if stat.S_ISLNK(entry.external_attr >> 16):
        reasons.append("symbolic link")
    if entry.flag_bits & ENCRYPTED:
        reasons.append("encrypted (not supported)")
    if entry.compress_type not in COMPRESSION_METHODS:
        reasons.append(f"compression method {entry.compress_type} is not supported (only stored and deflated)")
    if entry.file_size > limits.ratio_floor_bytes and \
            entry.file_size > limits.max_ratio * max(entry.compress_size, 1):
        reasons.append(f"inflates {entry.compress_size} to {entry.file_size} bytes (zip bomb)")
    return reasons


def _extract_entry(zipped: zipfile.ZipFile, entry: zipfile.ZipInfo, destination: Path,
                   archive_name: str) -> Path:
    """Copy one checked entry, refusing to write more bytes than it declares; -> its file."""
    target = destination.joinpath(*PurePosixPath(entry.filename).parts)
    location = f"{archive_name}!{entry.filename}"
    written = 0
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        with _intact(location), zipped.open(entry) as source, open(target, "xb") as sink:
            while chunk := source.read(CHUNK_BYTES):
                written += len(chunk)
                if written > entry.file_size:
                    raise SspError([Problem(location, "inflates beyond its declared size")])
                sink.write(chunk)
    except OSError as error:
        raise SspError([Problem(location, f"cannot be unpacked ({error.strerror or error})")]) from error
    return target


@contextmanager
def _intact(location: str):
    """What zipfile and zlib raise for a damaged entry (bad CRC or header, truncated or corrupt
    deflate data, a local name flagged UTF-8 that is not) as one SspError at `location`."""
    try:
        yield
    except (zipfile.BadZipFile, EOFError, zlib.error, UnicodeDecodeError) as error:
        raise SspError([Problem(location, f"cannot be unpacked ({error})")]) from error
