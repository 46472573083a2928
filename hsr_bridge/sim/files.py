"""Reading world and scenario files: TOML tables with errors that name the file and the field.

Every value read from a file goes through :class:`TableReader`, so a malformed file raises
:class:`SimulationFileError` with a message like ``lab.toml: static[2].size: expected 3 numbers``.
Numbers that a scenario may randomise are read as :class:`RandomValue` (a plain number, or a
table ``{ uniform = [lo, hi] }`` or ``{ choice = [a, b, ...] }``).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["SimulationFileError", "TableReader", "RandomValue", "read_toml", "resolve_asset"]

_MISSING = object()


class SimulationFileError(ValueError):
    """A world or scenario file is missing, not valid TOML, or has a bad field.

    The message starts with the file name, then the dotted field, e.g.
    ``kitchen.toml: people[0].radius: must be > 0, got -1``.
    """


def resolve_asset(name_or_path: str | Path, kind: str) -> Path:
    """A bare name (``"lab"``) resolves to ``assets/<kind>/<name>.toml``; anything else is a path."""
    from tracker.assets import asset_path

    s = str(name_or_path)
    if isinstance(name_or_path, Path) or "/" in s or s.endswith(".toml"):
        return Path(name_or_path)
    return asset_path(kind, f"{s}.toml")


def read_toml(path: Path) -> dict[str, Any]:
    """Parse a TOML file, raising SimulationFileError naming the file on any failure."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise SimulationFileError(f"{path.name}: no such file ({path})") from None
    except OSError as err:
        raise SimulationFileError(f"{path.name}: cannot read: {err}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SimulationFileError(f"{path.name}: not valid TOML: {err}") from None


@dataclass(frozen=True)
class RandomValue:
    """A number a scenario may randomise: fixed, uniform in [lo, hi], or a choice among values."""

    kind: str  # "fixed" | "uniform" | "choice"
    values: tuple[float, ...]

    @classmethod
    def fixed(cls, value: float) -> "RandomValue":
        return cls("fixed", (float(value),))

    def sample(self, rng: np.random.Generator) -> float:
        """Draw one value; a fixed value draws nothing from ``rng`` (so seeds stay aligned)."""
        if self.kind == "fixed":
            return self.values[0]
        if self.kind == "uniform":
            return float(rng.uniform(self.values[0], self.values[1]))
        return float(self.values[int(rng.integers(len(self.values)))])

    @property
    def low(self) -> float:
        return min(self.values)

    @property
    def high(self) -> float:
        return max(self.values)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


class TableReader:
    """Typed access to one TOML table; remembers which keys were read to reject unknown ones."""

    def __init__(self, path: Path, data: Any, prefix: str = ""):
        self.path = path
        self.prefix = prefix
        if not isinstance(data, Mapping):
            self.fail("", f"expected a table, got {type(data).__name__}")
        self.data: Mapping[str, Any] = data
        self._used: set[str] = set()

    # -- errors -----------------------------------------------------------------------------
    def key(self, name: str) -> str:
        if not name:
            return self.prefix or "(top level)"
        return f"{self.prefix}.{name}" if self.prefix else name

    def fail(self, name: str, problem: str):
        raise SimulationFileError(f"{self.path.name}: {self.key(name)}: {problem}")

    def finish(self) -> None:
        """Raise if the table has keys nobody read (a typo must not be silently ignored)."""
        unknown = sorted(set(self.data) - self._used)
        if unknown:
            self.fail(unknown[0], "unknown field")

    # -- access ------------------------------------------------------------------------------
    def has(self, name: str) -> bool:
        return name in self.data

    def _get(self, name: str, default: Any):
        self._used.add(name)
        if name in self.data:
            return self.data[name]
        if default is _MISSING:
            self.fail(name, "missing required field")
        return default

    def raw(self, name: str, default: Any = _MISSING) -> Any:
        return self._get(name, default)

    def number(self, name: str, default: Any = _MISSING, *, min: float | None = None,
               max: float | None = None, positive: bool = False) -> float:
        v = self._get(name, default)
        if not _is_number(v):
            self.fail(name, f"expected a finite number, got {v!r}")
        v = float(v)
        if positive and v <= 0:
            self.fail(name, f"must be > 0, got {v!r}")
        if min is not None and v < min:
            self.fail(name, f"must be >= {min}, got {v!r}")
        if max is not None and v > max:
            self.fail(name, f"must be <= {max}, got {v!r}")
        return v

    def duration(self, name: str, default: Any = _MISSING) -> float:
        """A positive number of seconds; ``inf`` allowed (an endless run)."""
        v = self._get(name, default)
        if isinstance(v, float) and v == math.inf:
            return v
        if not _is_number(v) or v <= 0:
            self.fail(name, f"expected a positive number of seconds (or inf), got {v!r}")
        return float(v)

    def integer(self, name: str, default: Any = _MISSING, *, min: int | None = None) -> int:
        v = self._get(name, default)
        if not isinstance(v, int) or isinstance(v, bool):
            self.fail(name, f"expected an integer, got {v!r}")
        if min is not None and v < min:
            self.fail(name, f"must be >= {min}, got {v!r}")
        return int(v)

    def boolean(self, name: str, default: Any = _MISSING) -> bool:
        v = self._get(name, default)
        if not isinstance(v, bool):
            self.fail(name, f"expected true or false, got {v!r}")
        return v

    def string(self, name: str, default: Any = _MISSING, *, choices: Sequence[str] | None = None) -> str:
        v = self._get(name, default)
        if not isinstance(v, str):
            self.fail(name, f"expected a string, got {v!r}")
        if choices is not None and v not in choices:
            self.fail(name, f"{v!r} is not one of {list(choices)}")
        return v

    def vector(self, name: str, n: int, default: Any = _MISSING, *, positive: bool = False) -> tuple[float, ...]:
        v = self._get(name, default)
        if not isinstance(v, (list, tuple)) or len(v) != n or not all(_is_number(x) for x in v):
            self.fail(name, f"expected {n} finite numbers, got {v!r}")
        if positive and any(x <= 0 for x in v):
            self.fail(name, f"all values must be > 0, got {v!r}")
        return tuple(float(x) for x in v)

    def points(self, name: str, n: int, default: Any = _MISSING) -> tuple[tuple[float, ...], ...]:
        """A non-empty list of n-vectors (e.g. waypoints)."""
        v = self._get(name, default)
        if not isinstance(v, (list, tuple)) or not v:
            self.fail(name, f"expected a non-empty list of {n}-vectors, got {v!r}")
        out = []
        for i, p in enumerate(v):
            if not isinstance(p, (list, tuple)) or len(p) != n or not all(_is_number(x) for x in p):
                self.fail(f"{name}[{i}]", f"expected {n} finite numbers, got {p!r}")
            out.append(tuple(float(x) for x in p))
        return tuple(out)

    def color(self, name: str, default: Any = _MISSING) -> tuple[int, int, int]:
        v = self._get(name, default)
        if (not isinstance(v, (list, tuple)) or len(v) != 3
                or not all(isinstance(x, int) and not isinstance(x, bool) and 0 <= x <= 255 for x in v)):
            self.fail(name, f"expected 3 integers in 0..255 (RGB), got {v!r}")
        return (int(v[0]), int(v[1]), int(v[2]))

    def random(self, name: str, default: Any = _MISSING, *, min: float | None = None,
               max: float | None = None) -> RandomValue:
        """A number, ``{ uniform = [lo, hi] }`` or ``{ choice = [...] }``."""
        v = self._get(name, default)
        if isinstance(v, RandomValue):
            rv = v
        elif _is_number(v):
            rv = RandomValue.fixed(v)
        elif isinstance(v, Mapping) and len(v) == 1 and "uniform" in v:
            u = v["uniform"]
            if not isinstance(u, (list, tuple)) or len(u) != 2 or not all(_is_number(x) for x in u) or u[0] > u[1]:
                self.fail(f"{name}.uniform", f"expected [lo, hi] with lo <= hi, got {u!r}")
            rv = RandomValue("uniform", (float(u[0]), float(u[1])))
        elif isinstance(v, Mapping) and len(v) == 1 and "choice" in v:
            c = v["choice"]
            if not isinstance(c, (list, tuple)) or not c or not all(_is_number(x) for x in c):
                self.fail(f"{name}.choice", f"expected a non-empty list of numbers, got {c!r}")
            rv = RandomValue("choice", tuple(float(x) for x in c))
        else:
            self.fail(name, f"expected a number, {{ uniform = [lo, hi] }} or {{ choice = [...] }}, got {v!r}")
        if min is not None and rv.low < min:
            self.fail(name, f"must be >= {min}, got {v!r}")
        if max is not None and rv.high > max:
            self.fail(name, f"must be <= {max}, got {v!r}")
        return rv

    def table(self, name: str, default: Any = _MISSING) -> "TableReader":
        v = self._get(name, default)
        return TableReader(self.path, v, self.key(name))

    def tables(self, name: str, default: Any = _MISSING) -> list["TableReader"]:
        v = self._get(name, default)
        if not isinstance(v, (list, tuple)):
            self.fail(name, f"expected an array of tables, got {type(v).__name__}")
        return [TableReader(self.path, item, f"{self.key(name)}[{i}]") for i, item in enumerate(v)]
