"""Where the shipped assets (config, worlds, scenarios, meshes, parameter files) live."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["assets_dir", "asset_path"]


def assets_dir() -> Path:
    """The ``assets/`` folder: ``$ACTIVETRACK_ASSETS`` if set, else the one beside the packages."""
    env = os.environ.get("ACTIVETRACK_ASSETS")
    return Path(env) if env else Path(__file__).resolve().parents[1] / "assets"


def asset_path(*parts: str) -> Path:
    """Path of a shipped asset, e.g. ``asset_path("worlds", "lab.toml")``."""
    return assets_dir().joinpath(*parts)
