"""Frozen dataclasses from plain mappings (TOML, YAML, JSON), every value checked against its type hint.

The one loader behind :class:`tracker.config.TrackerConfig` and :class:`hsr_bridge.ros.params.RosParams`.
A field's type hint says what it holds, its :func:`bounds` metadata the range of its numbers:

- ``bool``, ``int``, ``float`` (finite; an integer is taken as a float), ``str``, ``Literal[...]``;
- ``tuple[float, float]`` exactly two entries, ``tuple[int, ...]`` any number, ``tuple`` anything;
  a list in the mapping becomes a tuple;
- a union (``A | B``) takes the first alternative that fits;
- a nested dataclass is a nested table.

A key the mapping has but the dataclass lacks is an error; :func:`from_mapping` can be told where
keys of earlier versions have moved, and then names the new place.

Every error is ``error(f"{dotted key}: {what is wrong}")``, e.g.
``config.particles.num_particles: 0 is below the allowed minimum >= 1``. Classes that derive from
:class:`Validated` are checked whenever they are constructed (their key is then the class name,
unless :func:`from_mapping` builds them); plain dataclasses are checked by the validated dataclass
that holds them, or by :func:`from_mapping` when they are the root.
"""

from __future__ import annotations

import contextvars
import dataclasses
import functools
import math
import numbers
import types
import typing
from typing import Any, ClassVar, Literal, Mapping, TypeVar

__all__ = ["Validated", "bounds", "check_fields", "from_mapping"]

T = TypeVar("T")

_BUILDING: contextvars.ContextVar[tuple[type, str] | None] = contextvars.ContextVar("activetrack_schema_building", default=None)
"""(class, dotted key) of the dataclass :func:`from_mapping` is constructing right now, else None."""


def bounds(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False, hi_open: bool = False) -> dict[str, Any]:
    """Field metadata: every number of the field lies in [lo, hi] (an open end excludes the limit).

    Example: ``rate_hz: float = field(default=20.0, metadata=bounds(0.0, lo_open=True))``.
    """
    return {"range": (lo, hi, lo_open, hi_open)}


class Validated:
    """Mixin of frozen dataclasses whose fields are checked at construction (:func:`check_fields`).

    Subclasses set :attr:`error_type` and may override :meth:`_check` for rules across fields.
    """

    error_type: ClassVar[type[Exception]] = ValueError
    """The exception raised for a bad value (e.g. ``ConfigError``)."""

    def __post_init__(self) -> None:
        building = _BUILDING.get()
        # A section made by a default factory while its parent is built is named by its class.
        key = building[1] if building is not None and building[0] is type(self) else type(self).__name__
        check_fields(self, key=key, error=self.error_type)
        self._check(key)

    def _check(self, key: str) -> None:
        """Checks across fields; raise ``error_type`` naming ``key.field``. Nothing by default."""


def _join(key: str, name: object) -> str:
    return f"{key}.{name}" if key else str(name)


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _is_dataclass_type(hint: Any) -> bool:
    return isinstance(hint, type) and dataclasses.is_dataclass(hint)


def _is_union(hint: Any) -> bool:
    return typing.get_origin(hint) in (typing.Union, types.UnionType)


def _is_tuple(hint: Any) -> bool:
    return hint is tuple or typing.get_origin(hint) is tuple


def _entry_hints(hint: Any, n: int) -> list[Any] | None:
    """Hints of the entries of a tuple of ``n`` values; None when the length does not fit."""
    args = typing.get_args(hint)
    if not args:  # bare tuple
        return [Any] * n
    if len(args) == 2 and args[1] is Ellipsis:
        return [args[0]] * n
    return list(args) if len(args) == n else None


def check_fields(obj: Any, *, key: str, error: type[Exception]) -> None:
    """Check every field of the dataclass ``obj`` against its type hint and :func:`bounds`.

    A field holding a plain (not :class:`Validated`) dataclass is checked too, as ``key.field``.

    Raises:
        error: ``"{key}.{field}: ..."`` for the first field that does not fit.
    """
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        _check_value(_join(key, f.name), getattr(obj, f.name), hints[f.name], f.metadata.get("range"), error)


def _check_value(key: str, value: Any, hint: Any, limits: tuple | None, error: type[Exception]) -> None:
    if _is_union(hint):
        first: Exception | None = None
        for alternative in typing.get_args(hint):
            try:
                _check_value(key, value, alternative, limits, error)
                return
            except error as err:
                first = first or err
        raise first  # type: ignore[misc]
    if hint is type(None):
        if value is not None:
            raise error(f"{key}: expected nothing (null), got {value!r}")
    elif typing.get_origin(hint) is Literal:
        if value not in typing.get_args(hint):
            raise error(f"{key}: {value!r} is not one of {list(typing.get_args(hint))}")
    elif hint is bool:
        if not isinstance(value, bool):
            raise error(f"{key}: expected true or false, got {value!r}")
    elif hint is int:
        if not isinstance(value, int) or isinstance(value, bool):
            raise error(f"{key}: expected an integer, got {value!r}")
        _check_range(key, value, limits, error)
    elif hint is float:
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise error(f"{key}: expected a number, got {value!r}")
        if not _finite(value):
            raise error(f"{key}: must be finite, got {value!r}")
        _check_range(key, value, limits, error)
    elif hint is str:
        if not isinstance(value, str):
            raise error(f"{key}: expected a string, got {value!r}")
    elif _is_tuple(hint):
        if not isinstance(value, tuple):
            raise error(f"{key}: expected a list, got {value!r}")
        entries = _entry_hints(hint, len(value))
        if entries is None:
            raise error(f"{key}: expected {len(typing.get_args(hint))} values, got {len(value)}")
        for i, (v, h) in enumerate(zip(value, entries)):
            _check_value(f"{key}[{i}]", v, h, limits, error)
    elif _is_dataclass_type(hint):
        if not isinstance(value, hint):
            raise error(f"{key}: expected a table of {hint.__name__}, got {value!r}")
        if not isinstance(value, Validated):
            check_fields(value, key=key, error=error)


def _finite(value: float) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # an integer too large for a float
        return False


def _check_range(key: str, value: float, limits: tuple | None, error: type[Exception]) -> None:
    if limits is None:
        return
    lo, hi, lo_open, hi_open = limits
    if lo is not None and (value < lo or (lo_open and value == lo)):
        raise error(f"{key}: {value!r} is below the allowed minimum {'>' if lo_open else '>='} {lo}")
    if hi is not None and (value > hi or (hi_open and value == hi)):
        raise error(f"{key}: {value!r} is above the allowed maximum {'<' if hi_open else '<='} {hi}")


def from_mapping(
    cls: type[T],
    data: Any,
    *,
    key: str,
    error: type[Exception],
    moved: Mapping[str, str] | None = None,
) -> T:
    """Build the dataclass ``cls`` from nested mappings; missing keys keep their defaults.

    Args:
        cls: the dataclass to build.
        data: its table: a mapping of field names to values (nested tables for nested dataclasses).
        key: dotted name of the table in error messages (e.g. ``"config"``; ``""`` names keys alone).
        error: the exception to raise.
        moved: keys that have moved, as dotted paths below the root, e.g.
            ``{"agent.cycle_stall_s": "safety.cycle_stall_s"}``; using one is an error naming the new key.

    Raises:
        error: ``"{dotted key}: ..."``: not a table, an unknown or moved key, a value that does
            not fit its type hint or range, or a rule of the class's own ``_check``.
    """
    obj = _build(cls, data, key, (), error, moved or {})
    if not isinstance(obj, Validated):
        check_fields(obj, key=key, error=error)
    return obj


def _build(cls: type[T], data: Any, key: str, path: tuple[str, ...], error: type[Exception], moved: Mapping[str, str]) -> T:
    if not isinstance(data, Mapping):
        raise error(f"{key}: expected a table, got {type(data).__name__}")
    hints = _hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        sub = _join(key, name)
        if name not in names:
            new = moved.get(".".join((*path, str(name))))
            if new is not None:
                raise error(f"{sub} moved to {new}")
            raise error(f"{sub}: unknown key (known: {', '.join(sorted(names))})")
        hint = hints[name]
        if _is_dataclass_type(hint):
            kwargs[name] = _build(hint, value, sub, (*path, name), error, moved)
        else:
            kwargs[name] = _convert(value, hint)
    token = _BUILDING.set((cls, key))
    try:
        return cls(**kwargs)
    finally:
        _BUILDING.reset(token)


def _convert(value: Any, hint: Any) -> Any:
    """The value as the hint holds it: lists as tuples, integers as floats where a float is meant.

    Values that do not fit are returned unchanged, for :func:`check_fields` to name.
    """
    if hint is float and isinstance(value, numbers.Integral) and not isinstance(value, bool) and _finite(value):
        return float(value)
    if isinstance(value, (list, tuple)):
        if _is_union(hint):
            hint = next((h for h in typing.get_args(hint) if _is_tuple(h)), tuple)
        if hint is Any or _is_tuple(hint):
            entries = _entry_hints(hint, len(value)) or [Any] * len(value)
            return tuple(_convert(v, h) for v, h in zip(value, entries))
    return value
