"""``activetrack config``: print the defaults as TOML, or check a file."""

from __future__ import annotations

import argparse

import tomli_w

from .config import ConfigError, TrackerConfig


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="activetrack config", description=__doc__)
    parser.add_argument("file", nargs="?", help="a TOML file to check; without it, print the defaults")
    args = parser.parse_args(argv)
    if args.file is None:
        print(tomli_w.dumps(TrackerConfig().to_dict()), end="")
        return 0
    try:
        TrackerConfig.load(args.file)
    except ConfigError as err:
        print(f"invalid: {err}")
        return 1
    print(f"{args.file}: ok")
    return 0
