"""activetrack's operator side: the viser dashboard and the ``activetrack`` command line.

Public surface::

    from webui import Dashboard, DashboardOptions, build_demo

The names are the ``TYPE_CHECKING`` imports below. At run time each one is imported on first use,
from the module ``_LAZY`` names: they all need viser, whose import alone takes several times as
long as ``activetrack --help``, which imports this package.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ._controls import ControlsView as ControlsView
    from ._controls import SimulationControl as SimulationControl
    from ._controls import ray_floor_point as ray_floor_point
    from ._panels import PanelsView as PanelsView
    from ._panels import belief_html as belief_html
    from ._panels import draw_camera_image as draw_camera_image
    from ._scene import SceneView as SceneView
    from ._scene import utility_colors as utility_colors
    from ._scene import weight_colors as weight_colors
    from .dashboard import Dashboard as Dashboard
    from .dashboard import DashboardOptions as DashboardOptions
    from .dashboard import cycle_record as cycle_record
    from .demo import DemoApp as DemoApp
    from .demo import build_demo as build_demo
    from .replay import ReplayPlayer as ReplayPlayer

_LAZY: dict[str, str] = {
    "ControlsView": "webui._controls", "SimulationControl": "webui._controls", "ray_floor_point": "webui._controls",
    "PanelsView": "webui._panels", "belief_html": "webui._panels", "draw_camera_image": "webui._panels",
    "SceneView": "webui._scene", "utility_colors": "webui._scene", "weight_colors": "webui._scene",
    "Dashboard": "webui.dashboard", "DashboardOptions": "webui.dashboard", "cycle_record": "webui.dashboard",
    "DemoApp": "webui.demo", "build_demo": "webui.demo",
    "ReplayPlayer": "webui.replay",
}
"""Public name -> the module it is imported from at first use (the same as the imports above)."""


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'webui' has no attribute {name!r}")
