"""What every ``activetrack`` command shares in parsing its options.

:class:`CommandParser` refuses a bad option in one line (``activetrack sim: argument --seed:
must be an integer >= 0, got '-1' (see activetrack sim --help)``, exit code 2) and its ``--help``
shows each option's default; the argument types below refuse the values that would otherwise
crash or hang a command later (a negative seed, a NaN duration).
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any, Callable, NoReturn

__all__ = ["CommandParser", "seed", "count", "positive_seconds", "seconds"]


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Keeps the description's line breaks and appends ``(default: ...)`` to each option's help.

    Not to options whose help already says ``default: ...`` (``--token``'s default comes from the
    environment and is not printed), nor to those without one worth printing (None, a flag's
    False): their help says what happens when they are left out.
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False or "default:" in (action.help or ""):
            return action.help
        return super()._get_help_string(action)


class CommandParser(argparse.ArgumentParser):
    """The parser of one ``activetrack`` command: defaults in ``--help``, errors in one line."""

    def __init__(self, **kwargs: Any) -> None:
        """Takes ``argparse.ArgumentParser``'s arguments; ``formatter_class`` defaults to :class:`HelpFormatter`."""
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(**kwargs)

    def error(self, message: str) -> NoReturn:
        """Print ``prog: message (see prog --help)`` and exit with code 2 (argparse's code)."""
        print(f"{self.prog}: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(2)


def _number(text: str, kind: Callable[[str], Any], ok: Callable[[Any], bool], requirement: str) -> Any:
    """``text`` as ``kind`` if it parses and ``ok`` holds for it, else argparse's error."""
    try:
        value = kind(text)
    except ValueError:
        value = None
    if value is None or not ok(value):
        raise argparse.ArgumentTypeError(f"must be {requirement}, got {text!r}")
    return value


def seed(text: str) -> int:
    """A random seed: an integer >= 0 (numpy refuses negative seeds)."""
    return _number(text, int, lambda v: v >= 0, "an integer >= 0")


def count(text: str) -> int:
    """A number of things (trials, workers): an integer >= 1."""
    return _number(text, int, lambda v: v >= 1, "an integer >= 1")


def positive_seconds(text: str) -> float:
    """A duration that must pass before anything is measured: a finite number of seconds > 0."""
    return _number(text, float, lambda v: math.isfinite(v) and v > 0, "a finite number of seconds > 0")


def seconds(text: str) -> float:
    """A time limit: a finite number of seconds >= 0 (0: stop as soon as started, for smoke tests)."""
    return _number(text, float, lambda v: math.isfinite(v) and v >= 0, "a finite number of seconds >= 0")
