"""Extensions of the generic master: what a project adds to `master` without the master
knowing it.

An extension is an `Extension` published under the entry-point group ``master.extensions``
(in pyproject.toml: ``[project.entry-points."master.extensions"] NAME = "module:OBJECT"``).
It may give

* `add_commands(commands, common)`: add subcommands to the CLI's argparse subparsers
  (`common` is the parent parser with the shared options such as --debug); each sets a
  ``handler(arguments) -> exit code``, and may raise a MasterError (exit code 2);
* `observers(plan)`: the observers to add to every `master run` of `plan` (their metrics go
  into summary.json);
* `run_context()`: a context manager the CLI enters around every command (process-wide
  settings such as thread limits).

Loading one that fails is reported, not hidden: ExtensionError names it and why.
"""
from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, ExitStack
from dataclasses import dataclass
from functools import cache
from importlib.metadata import entry_points
from typing import TYPE_CHECKING

from .errors import MasterError

if TYPE_CHECKING:  # at run time the CLI imports them only for a command that runs
    from .observers import Observer
    from .plan import RunPlan

GROUP = "master.extensions"


class ExtensionError(MasterError):
    """An installed extension could not be loaded, or is not an Extension."""


@dataclass(frozen=True)
class Extension:
    """What one project adds to the master (see the module docstring)."""

    name: str
    add_commands: Callable[[argparse._SubParsersAction, argparse.ArgumentParser], None] | None = None
    observers: Callable[[RunPlan], Sequence[Observer]] | None = None
    run_context: Callable[[], AbstractContextManager] | None = None


@cache
def installed() -> tuple[Extension, ...]:
    """Every Extension published under GROUP, sorted by entry-point name."""
    extensions = []
    for point in sorted(entry_points(group=GROUP), key=lambda p: p.name):
        try:
            extension = point.load()
        except (ImportError, AttributeError) as error:
            raise ExtensionError(f"extension {point.name} ({point.value}) cannot be loaded: {error}") from error
        if not isinstance(extension, Extension):
            raise ExtensionError(f"extension {point.name} ({point.value}) is not a master.extensions.Extension")
        extensions.append(extension)
    return tuple(extensions)


def run_observers(plan: RunPlan, extensions: Sequence[Extension]) -> list[Observer]:
    """The observers every extension adds to a run of `plan`, in extension order."""
    return [observer for extension in extensions if extension.observers
            for observer in extension.observers(plan)]


def entered(stack: ExitStack, extensions: Sequence[Extension]) -> None:
    """Enter every extension's run_context on `stack`."""
    for extension in extensions:
        if extension.run_context:
            stack.enter_context(extension.run_context())
