"""activetrack's operator side: the viser dashboard and the ``activetrack`` command line.

Public surface (imported lazily, so ``activetrack --help`` stays fast)::

    from webui import Dashboard, DashboardOptions, build_demo
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "Dashboard", "DashboardOptions", "cycle_record",
    "SceneView", "PanelsView", "ControlsView", "SimulationControl",
    "weight_colors", "utility_colors", "belief_html", "draw_camera_image", "ray_floor_point",
    "build_demo", "DemoApp", "ReplayPlayer",
]

_WHERE = {
    "Dashboard": "webui.dashboard", "DashboardOptions": "webui.dashboard", "cycle_record": "webui.dashboard",
    "SceneView": "webui._scene", "weight_colors": "webui._scene", "utility_colors": "webui._scene",
    "PanelsView": "webui._panels", "belief_html": "webui._panels", "draw_camera_image": "webui._panels",
    "ControlsView": "webui._controls", "SimulationControl": "webui._controls", "ray_floor_point": "webui._controls",
    "build_demo": "webui.demo", "DemoApp": "webui.demo",
    "ReplayPlayer": "webui.replay",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'webui' has no attribute {name!r}")
