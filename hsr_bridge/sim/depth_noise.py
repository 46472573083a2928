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

import threading

import numba
import numpy as np

from .camera import RenderResult
from .sensing import CameraSensing, DepthNoiseParams
from .world import Instance

__all__ = ["depth_edges", "DepthNoise"]


@numba.njit(cache=True, nogil=True, inline="always")
def _is_edge(z, jump, v: int, u: int) -> bool:
    """Pixel (v, u) has a 4-neighbour nearer by more than ``jump`` times its own depth (float32)."""
    h, w = z.shape
    zz = z[v, u]
    lim = jump * zz
    return ((u > 0 and zz - z[v, u - 1] > lim) or (u + 1 < w and zz - z[v, u + 1] > lim)
            or (v > 0 and zz - z[v - 1, u] > lim) or (v + 1 < h and zz - z[v + 1, u] > lim))


@numba.njit(cache=True, nogil=True)
def _edges(z, jump, out) -> None:
    for v in range(z.shape[0]):
        for u in range(z.shape[1]):
            out[v, u] = _is_edge(z, jump, v, u)


def depth_edges(z: np.ndarray, jump_fraction: float) -> np.ndarray:
    """(H, W) bool: pixels with a 4-neighbour nearer by more than ``jump_fraction`` of their own depth.

    NaN (no depth) neighbours never make an edge.
    """
    out = np.empty(z.shape, dtype=bool)
    _edges(np.asarray(z, dtype=np.float32), np.float32(jump_fraction), out)
    return out


@numba.njit(cache=True, nogil=True)
def _dropout_chances(z, labels, surface, lossy, edges, jump, keep, drop, candidates) -> int:
    """drop = each pixel's chance of no depth: its surface's (``lossy``), combined on the far side of
    a depth edge (``edges``; a jump of more than ``jump`` of the depth) with the edge's as
    1 - (1 - a)(1 - b), ``keep`` = 1 - b (float32);
    the pixels with a chance > 0 go to ``candidates`` in row-major order. Returns their number."""
    one = np.float32(1.0)
    count = 0
    for v in range(z.shape[0]):
        for u in range(z.shape[1]):
            d = surface[labels[v, u]] if lossy else np.float32(0.0)
            if edges and _is_edge(z, jump, v, u):
                d = one - (one - d) * keep
            drop[v, u] = d
            if d > 0:
                candidates[count] = v * z.shape[1] + u
                count += 1
    return count


@numba.njit(cache=True, nogil=True)
def _drop_and_range(out, drop, candidates, draws, lo, hi) -> None:
    """NaN where a candidate's draw falls below its chance, then where the depth is outside [lo, hi]."""
    flat = out.reshape(-1)
    chance = drop.reshape(-1)
    for k in range(draws.shape[0]):
        i = candidates[k]
        if draws[k] < chance[i]:
            flat[i] = np.nan
    for i in range(flat.shape[0]):
        if flat[i] < lo or flat[i] > hi:
            flat[i] = np.nan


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
        self._drop, self._candidates = np.empty((0, 0), dtype=np.float32), np.empty(0, dtype=np.int64)
        """Each frame's dropout chances and candidate pixels, written in place (per-frame temporaries
        of an image's size are mapped and faulted in anew by the allocator), under ``_lock``."""
        self._lock = threading.Lock()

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
        lossy = any(self.surface_dropout[iid] > 0 for iid in render.rects)
        with self._lock:
            return self._dropouts(out, render, lossy)

    def _dropouts(self, out: np.ndarray, render: RenderResult, lossy: bool) -> np.ndarray:
        """Dropouts (surface and depth edge) and the depth range on the noisy depth ``out``, in place."""
        p, z = self.params, render.depth
        if self._drop.shape != z.shape:
            self._drop, self._candidates = np.empty(z.shape, dtype=np.float32), np.empty(z.size, dtype=np.int64)
        drop, candidates = self._drop, self._candidates
        count = _dropout_chances(z, render.labels, self.surface_dropout, lossy, p.edge_dropout > 0, np.float32(p.edge_jump_fraction),
                                 np.float32(1.0 - p.edge_dropout), drop, candidates)
        draws = self.dropout_rng.random(count, dtype=np.float32) if count else np.empty(0, dtype=np.float32)
        _drop_and_range(out, drop, candidates, draws, np.float32(self.camera.depth_min_m), np.float32(self.camera.depth_max_m))
        return out
