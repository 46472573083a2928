"""``activetrack config``: print the defaults as commented TOML, or check a file."""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import textwrap
import typing
from typing import Any, Literal

import tomli_w

from ._cli import CommandParser
from .config import ConfigError, TrackerConfig

__all__ = ["commented_toml", "field_docs", "main"]

_HEADER = """\
activetrack configuration. Defaults follow Kim & Sentis, appendix tables ("Parameters for Particle
Filter", "Parameters for POMDP"), where the paper gives a value; each key's comment says what it
means, its unit and where its default comes from (eq. N: the paper's equation).
Check a file with `activetrack config FILE`; load one with `--config FILE`.
Keys left out take their default."""


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """The docstring written under each field of the dataclass ``cls``, by field name.

    Python keeps no attribute docstrings, so they are read from the class's source: the string
    literal that follows a field's annotated assignment.
    """
    body = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node, after in zip(body, body[1:]):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str)):
            docs[node.target.id] = inspect.cleandoc(after.value.value)
    return docs


def commented_toml(config: TrackerConfig) -> str:
    """``config`` as TOML with a comment above each section and key, loadable by :meth:`TrackerConfig.load`.

    A key's comment is its field's docstring (meaning, unit, source in the paper), then what values
    are allowed where the field has a range or a fixed set of choices.
    """
    out = [_comment(_HEADER)]
    for section in dataclasses.fields(config):
        value = getattr(config, section.name)
        out.append(f"\n{_comment(inspect.cleandoc(type(value).__doc__ or ''))}\n[{section.name}]\n")
        docs, hints = field_docs(type(value)), typing.get_type_hints(type(value))
        for f in dataclasses.fields(value):
            allowed = _allowed(hints[f.name], f.metadata.get("range"))
            text = docs.get(f.name, "") + (f"\nAllowed: {allowed}." if allowed else "")
            out.append(f"{_comment(text)}\n{f.name} = {_toml_value(getattr(value, f.name))}\n")
    return "\n".join(out)


def _comment(text: str) -> str:
    return "\n".join(f"# {line}".rstrip() for line in text.splitlines())


def _allowed(hint: Any, limits: tuple | None) -> str:
    """The values a field takes, in words (``> 0``, ``>= 0 and <= 1``, ``residual or systematic``), or ''."""
    if typing.get_origin(hint) is Literal:
        return " or ".join(str(v) for v in typing.get_args(hint))
    if limits is None:
        return ""
    lo, hi, lo_open, hi_open = limits
    parts = ([f"{'>' if lo_open else '>='} {lo}"] if lo is not None else []) + \
            ([f"{'<' if hi_open else '<='} {hi}"] if hi is not None else [])
    return ("each " if typing.get_origin(hint) is tuple else "") + " and ".join(parts)


def _toml_value(value: Any) -> str:
    """One TOML value: a table (list of lists) one row a line, other lists inline."""
    if isinstance(value, tuple):
        if any(isinstance(v, tuple) for v in value):
            return "[\n" + "".join(f"    {_toml_value(v)},\n" for v in value) + "]"
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return tomli_w.dumps({"v": value}).removeprefix("v = ").rstrip("\n")


def main(argv: list[str] | None = None) -> int:
    """``activetrack config [FILE]``: exit code 0, or 1 for an invalid file (the reason on stdout)."""
    parser = CommandParser(prog="activetrack config", description=__doc__)
    parser.add_argument("file", nargs="?", help="a TOML file to check; without it, print the defaults")
    args = parser.parse_args(argv)
    if args.file is None:
        print(commented_toml(TrackerConfig()), end="")
        return 0
    try:
        TrackerConfig.load(args.file)
    except ConfigError as err:
        print(f"invalid: {err}")
        return 1
    print(f"{args.file}: ok")
    return 0
