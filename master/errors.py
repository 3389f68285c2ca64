"""The master's own exceptions. The CLI maps them to exit codes; nothing else does."""
from __future__ import annotations

from dataclasses import dataclass

from .outcome import FmuFailure


class MasterError(Exception):
    """Base of every error the master reports on purpose."""


@dataclass(frozen=True)
class Problem:
    """One thing wrong with the input, and where it is (``file:line`` or an option name).
    Shown on one line: characters that are not printable (a line break in a name read from
    the input) appear as their Python escapes."""

    location: str
    message: str

    def __str__(self) -> str:
        return printable(f"{self.location}: {self.message}")


def printable(text: str) -> str:
    """`text` on one line: every character that is not printable written as its escape."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class SspError(MasterError):
    """The scenario (SSP archive or folder, options) cannot be run; lists every problem found."""

    def __init__(self, problems: list[Problem] | tuple[Problem, ...]):
        self.problems = tuple(problems)
        count = len(self.problems)
        head = f"{count} problem{'s' if count != 1 else ''}: "
        super().__init__(head + "; ".join(map(str, self.problems)))


class FmuStatusError(MasterError):
    """An FMI call returned Discard, Error or Fatal (or the FMU could not be loaded);
    `failure` says which instance, call, status and time, and what the FMU logged."""

    def __init__(self, failure: FmuFailure):
        self.failure = failure
        texts = [text for _, text in failure.messages]
        said = f": {' | '.join(texts)}" if texts else ""
        super().__init__(f"{failure.instance}: {failure.call} returned {failure.status} "
                         f"at t={failure.time!r} s{said}")
