"""Safe unpacking of untrusted zip archives (.ssp scenarios and the .fmu files they hold).

Rejected: entries with absolute paths, drive letters, backslashes or ``..`` components,
symbolic links, encrypted entries, compression methods other than stored and deflated, more
entries or more bytes than the limits, entries whose compression ratio marks a zip bomb, and
entries that inflate beyond their declared size or whose data is damaged. Nothing is written
outside `destination`.
"""
from __future__ import annotations

import stat
import zipfile
import zlib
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


def unpack_archive(archive: Path, destination: Path, limits: ArchiveLimits = DEFAULT_LIMITS,
                   shown_as: str | None = None) -> Path:
    """Unpack `archive` into the (new or empty) folder `destination` and return it; problems
    name it `shown_as` (default: its file name).

    Raises SspError listing every unsafe entry, before anything is written."""
    name = shown_as or archive.name
    try:
        with zipfile.ZipFile(archive) as zipped:
            entries = zipped.infolist()
            problems = archive_problems(name, entries, limits)
            if problems:
                raise SspError(problems)
            destination.mkdir(parents=True, exist_ok=True)
            for entry in entries:
                if not entry.is_dir():
                    _extract_entry(zipped, entry, destination, name)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, NotImplementedError,
            UnicodeDecodeError) as error:  # the last: an entry name flagged UTF-8 that is not
        raise SspError([Problem(name, f"not a readable zip archive ({error})")]) from error
    return destination


def archive_problems(name: str, entries: list[zipfile.ZipInfo], limits: ArchiveLimits) -> list[Problem]:
    """Every reason to refuse these entries, each located as ``archive!entry``."""
    problems = [Problem(f"{name}!{entry.filename}", reason)
                for entry in entries for reason in _entry_problems(entry, limits)]
    if len(entries) > limits.max_entries:
        problems.append(Problem(name, f"{len(entries)} entries, more than {limits.max_entries}"))
    seen: set[tuple[str, ...]] = set()
    for entry in entries:
        key = PurePosixPath(entry.filename).parts
        if key in seen:
            problems.append(Problem(f"{name}!{entry.filename}", "entry appears twice"))
        seen.add(key)
    total = sum(entry.file_size for entry in entries)
    if total > limits.max_total_bytes:
        problems.append(Problem(name, f"unpacks to {total} bytes, more than {limits.max_total_bytes}"))
    return problems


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
                   archive_name: str) -> None:
    """Copy one checked entry, refusing to write more bytes than it declares."""
    target = destination.joinpath(*PurePosixPath(entry.filename).parts)
    location = f"{archive_name}!{entry.filename}"
    written = 0
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        with zipped.open(entry) as source, open(target, "xb") as sink:
            while chunk := source.read(CHUNK_BYTES):
                written += len(chunk)
                if written > entry.file_size:
                    raise SspError([Problem(location, "inflates beyond its declared size")])
                sink.write(chunk)
    except (zipfile.BadZipFile, EOFError, zlib.error, UnicodeDecodeError) as error:  # bad CRC or
        # header, truncated or corrupt deflate data, a local name flagged UTF-8 that is not:
        # what zipfile and zlib raise for damaged entries
        raise SspError([Problem(location, f"cannot be unpacked ({error})")]) from error
    except OSError as error:
        raise SspError([Problem(location, f"cannot be unpacked ({error.strerror or error})")]) from error
