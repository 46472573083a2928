"""The packages' public surfaces: one convention, each name one object, and a CLI that stays light."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EAGER_FACES = ["tracker", "tracker.domains", "hsr_bridge", "hsr_bridge.sim", "hsr_bridge.runlog"]


def _reexports(package: str) -> list[tuple[str, str, str | None]]:
    """(module, name, asname) of every ``from .module import name as asname`` in a package's ``__init__``."""
    init = REPO / package.replace(".", "/") / "__init__.py"
    out = []
    for node in ast.walk(ast.parse(init.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            out.extend((f"{package}.{node.module}", a.name, a.asname) for a in node.names)
    return out


@pytest.mark.parametrize("package", [*EAGER_FACES, "webui"])
def test_every_public_name_is_written_as_an_explicit_reexport_of_its_module(package):
    names = _reexports(package)
    assert names and all(asname == name for _, name, asname in names), names
    face = importlib.import_module(package)
    for module, name, _ in names:
        assert getattr(face, name) is getattr(importlib.import_module(module), name), (package, name)


def test_the_lazy_webui_table_lists_exactly_the_typed_reexports():
    import webui

    assert {name: module for module, name, _ in _reexports("webui")} == webui._LAZY
    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        webui.Nope  # noqa: B018


def test_one_public_name_is_one_object_across_the_packages():
    seen: dict[str, tuple[str, object]] = {}
    for package in [*EAGER_FACES, "webui"]:
        face = importlib.import_module(package)
        for _, name, _ in _reexports(package):
            obj = getattr(face, name)
            first = seen.setdefault(name, (package, obj))
            assert first[1] is obj, f"{name}: {first[0]}.{name} and {package}.{name} are different things"


def test_a_library_user_starts_from_tracker():
    import tracker
    from tracker.agent import TrackerAgent
    from tracker.config import TrackerConfig
    from tracker.runner import AgentRunner

    assert (tracker.TrackerAgent, tracker.AgentRunner, tracker.TrackerConfig) == (TrackerAgent, AgentRunner, TrackerConfig)
    for name in ("Robot", "Frame", "Command", "Snapshot", "GroundTruth", "CycleRecord", "compute_metrics"):
        assert hasattr(tracker, name), name


def test_activetrack_help_imports_neither_viser_nor_the_tracker():
    code = ("import contextlib, io, sys\n"
            "from webui import cli\n"
            "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
            "    cli.main(['--help'])\n"
            "heavy = sorted({m.split('.')[0] for m in sys.modules} & {'viser', 'numpy', 'tracker', 'hsr_bridge'})\n"
            "print(heavy, 'metrics' in out.getvalue())\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    assert out.stdout.strip() == "[] True"
