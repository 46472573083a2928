"""Depth image errors of a structured-light camera (the HSR's Xtion, like the Kinect v1).

From the rendered (true) optical-axis depth z, per frame (parameters
:class:`hsr_bridge.sim.sensing.DepthNoiseParams`, values and sources in ``docs/sensing.md``):

* **noise**: ``z_meas = z + k z^2 n``, ``n ~ N(0, 1)`` per pixel: the std ``sigma_z = k z^2`` grows
  with the square of the range, because depth comes from disparity, ``z = f b / d``, and a
  disparity error maps to ``dz = z^2 / (f b) dd`` (Khoshelham & Oude Elberink 2012);
* **edge dropouts**: a pixel whose 4-neighbour is nearer by more than ``edge_jump_fraction`` of
  its own depth lies on the far side of a depth edge, where the projector's pattern is shadowed
  or smeared; it has no depth with probability ``edge_dropout``;
* **surface dropouts**: a pixel of an object with ``surface = "dark"`` (absorbs the infrared
  pattern) or ``"shiny"`` (reflects it away) has no depth with probability ``dark_dropout`` or
  ``shiny_dropout``; the two causes combine as independent losses, ``1 - (1 - a)(1 - b)``;
* **range**: measured depth outside ``[depth_min_m, depth_max_m]`` is NaN.

With all of them zero and the depth range equal to the render's, the rendered depth is returned
unchanged and nothing is drawn. Noise draws come from one stream (a full image per frame), dropout
draws from another (one per candidate pixel).
"""

from __future__ import annotations

import numpy as np

from .camera import RenderResult
from .sensing import CameraSensing, DepthNoiseParams
from .world import Instance

__all__ = ["depth_edges", "DepthNoise"]


def depth_edges(z: np.ndarray, jump_fraction: float) -> np.ndarray:
    """(H, W) bool: pixels with a 4-neighbour nearer by more than ``jump_fraction`` of their own depth.

    NaN (no depth) neighbours never make an edge.
    """
    edge = np.zeros(z.shape, dtype=bool)
    jump = np.float32(jump_fraction) * z
    every, head, tail = slice(None), slice(None, -1), slice(1, None)
    neighbours = (((every, head), (every, tail)), ((head, every), (tail, every)))  # (v, u)-(v, u + 1), (v, u)-(v + 1, u)
    with np.errstate(invalid="ignore"):
        for a, b in neighbours:
            diff = z[a] - z[b]
            edge[a] |= diff > jump[a]  # a is the far side
            np.negative(diff, out=diff)
            edge[b] |= diff > jump[b]  # b is the far side
    return edge


class DepthNoise:
    """The depth errors of one run.

    Args:
        params: noise and dropout parameters.
        camera: the depth range.
        instances: the world's instance table (their surfaces).
        noise_rng: per-pixel Gaussian noise.
        dropout_rng: per-pixel dropout draws.
    """

    def __init__(self, params: DepthNoiseParams, camera: CameraSensing, instances: tuple[Instance, ...], *,
                 noise_rng: np.random.Generator, dropout_rng: np.random.Generator):
        self.params = params
        self.camera = camera
        self.noise_rng = noise_rng
        self.dropout_rng = dropout_rng
        by_surface = {"matte": 0.0, "dark": params.dark_dropout, "shiny": params.shiny_dropout}
        self.surface_dropout = np.array([by_surface[i.surface] for i in instances], dtype=np.float32)
        """(num_ids,) dropout probability of each instance's pixels."""
        self.passthrough = params.exact and camera.depth_max_m >= camera.image_range_m

    def apply(self, render: RenderResult) -> np.ndarray:
        """The measured (H, W) float32 depth of a render (the render's own array when nothing applies)."""
        if self.passthrough:
            return render.depth
        p = self.params
        z = render.depth
        if p.noise_k > 0:
            out = self.noise_rng.standard_normal(z.shape, dtype=np.float32)
            out *= z
            out *= z
            out *= np.float32(p.noise_k)
            out += z  # z + k z^2 n
        else:
            out = z.copy()
        lossy = [iid for iid in render.rects if self.surface_dropout[iid] > 0]
        drop = self.surface_dropout[render.labels] if lossy else np.zeros(z.shape, dtype=np.float32)
        if p.edge_dropout > 0:
            edge = depth_edges(z, p.edge_jump_fraction)
            drop[edge] = 1.0 - (1.0 - drop[edge]) * np.float32(1.0 - p.edge_dropout)
        candidates = np.flatnonzero(drop > 0)
        if candidates.size:
            lost = self.dropout_rng.random(candidates.size, dtype=np.float32) < drop.ravel()[candidates]
            out.ravel()[candidates[lost]] = np.nan
        with np.errstate(invalid="ignore"):
            out[(out < self.camera.depth_min_m) | (out > self.camera.depth_max_m)] = np.nan
        return out
