"""The colours of the four contexts, one definition for the dashboard and the evaluation report's figures.

Imports point ``tracker <- hsr_bridge <- webui``, so the colours live here, where both the report
(:mod:`hsr_bridge.evaluation`) and the dashboard (:mod:`webui`) can import them. The order is the
order of :class:`tracker.types.Context` (Visible, Occluded, Disappearance, Irrecoverable). The four
are far apart in hue and lightness, so that they stay apart for the common colour-vision deficiencies
(blue, orange, purple, dark grey).
"""

from __future__ import annotations

__all__ = ["CONTEXT_NAMES", "CONTEXT_COLORS", "hex_to_rgb"]

CONTEXT_NAMES: tuple[str, str, str, str] = ("Visible", "Occluded", "Disappearance", "Irrecoverable")
"""Display names of the contexts, indexed by :class:`tracker.types.Context`."""

CONTEXT_COLORS: tuple[str, str, str, str] = ("#1c7ed6", "#f08c00", "#ae3ec9", "#495057")
"""``#rrggbb`` colour of each context, indexed by :class:`tracker.types.Context`; matplotlib and HTML take them as they are."""


def hex_to_rgb(color: str) -> tuple[int, int, int]:
    """``"#rrggbb"`` as a (r, g, b) tuple of 0-255 ints.

    Raises:
        ValueError: ``color`` is not of the form ``#rrggbb``.
    """
    text = str(color).strip()
    if len(text) != 7 or text[0] != "#":
        raise ValueError(f"colour {color!r}: expected #rrggbb")
    return int(text[1:3], 16), int(text[3:5], 16), int(text[5:7], 16)
