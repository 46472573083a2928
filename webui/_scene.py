"""The dashboard's 3D scene: world, robot, belief and plan, drawn once and updated through handles.

Every node is created once (or when the world changes) and then moved, recoloured or refilled
by assigning to its handle each cycle, so a browser never re-downloads the scene. Node names:

    /world/...                 static geometry (simulator meshes, or the tracker's WorldMap boxes)
    /robot                     base_footprint (x, y, theta); /robot/body, /robot/head (pan), /robot/head/tilt
    /camera                    T_map_camera of the frame (optical frame axes); /camera/fov the FOV frustum
    /plan/q_star               ghost frustum at the chosen configuration q* (eq. 21); /plan/q_star_arrow
    /plan/candidates           scored candidate bases coloured by utility J (eq. 18), light to dark green
    /belief/particles          the particle cloud, float32, coloured by weight (eq. 7-12), yellow to dark red
    /belief/estimate           the weighted mean (magenta), labelled
    /belief/taker              the person believed to carry the target (Snapshot.taker), a purple disc, labelled
    /belief/targets/<name>/... several targets: each one not served, particles and estimate in its colour, labelled
    /detections                the last frame's detection points (target green, person orange, object grey)
    /occluders/k               occluders the tracker used that are not operator markers (pooled)
    /truth/target, /truth/target_<n>, /truth/person_k   ground truth (simulator only, toggleable); /truth/target_label

The robot, the estimate, the taker and the true target carry text labels in the view, and
:func:`legend_html` is the legend of every kind of node, drawn from the same colours
(:data:`SCENE_COLORS`, :data:`WEIGHT_ANCHORS`, :data:`UTILITY_ANCHORS`). The two colour maps cannot
be confused: particles go from yellow to dark red, candidate views from light to dark green, and
no colour of one is near a colour of the other (a test checks the distance). Operator markers
(with their drag gizmos) are drawn by :mod:`webui._controls`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from tracker.config import TrackerConfig
from tracker.kinematics import camera_pose, camera_poses
from tracker.snapshot import Snapshot
from tracker.types import BoxOccluder, Frame, SphereOccluder, WorldMap

__all__ = ["SceneOptions", "SceneView", "SCENE_COLORS", "TARGET_COLORS", "target_color", "WEIGHT_ANCHORS", "UTILITY_ANCHORS", "DETECTION_COLORS",
           "LEGEND_ITEMS", "colormap", "weight_colors", "utility_colors", "legend_html", "rotation_wxyz", "yaw_wxyz"]

WEIGHT_ANCHORS = np.array([[250, 215, 60], [245, 140, 40], [210, 40, 30], [120, 0, 20]], dtype=np.float64)
"""Anchor colours of the particles' weight colour map, light -> heavy (yellow, orange, red, dark red)."""

UTILITY_ANCHORS = np.array([[200, 230, 200], [116, 196, 118], [35, 139, 69], [0, 68, 27]], dtype=np.float64)
"""Anchor colours of the candidate views' utility colour map, low -> high (light to dark green)."""

DETECTION_COLORS: dict[str, tuple[int, int, int]] = {
    "target": (30, 200, 60), "person": (250, 140, 20), "object": (140, 140, 140)}
"""Colour of a detection by label, in the 3D view (points) and on the camera image (boxes)."""

SCENE_COLORS: dict[str, tuple[int, int, int]] = {
    "robot": (90, 90, 110),
    "head": (60, 60, 70),
    "fov": (20, 120, 255),
    "q_star": (40, 200, 90),
    "estimate": (220, 30, 200),
    "taker": (90, 40, 140),
    "occluder": (240, 120, 40),
    "marker": (240, 120, 40),
    "true_target": (0, 255, 0),
    "person": (250, 140, 20),
    "obstacle": (170, 160, 140),
}
"""Colour of each kind of scene node (the legend shows the same ones)."""

TARGET_COLORS: tuple[tuple[int, int, int], ...] = (
    (220, 30, 200), (30, 160, 230), (150, 90, 230), (0, 190, 170), (40, 60, 160), (250, 120, 200))
"""With several targets, each one's colour in the targets' order (cycled): its particles, its
estimate and its line on the targets panel; none near the particles' weight map or the candidates'
utility map. The first is the estimate's colour."""


def target_color(index: int) -> tuple[int, int, int]:
    """The colour of the ``index``-th target."""
    return TARGET_COLORS[index % len(TARGET_COLORS)]

LEGEND_ITEMS: tuple[tuple[str, str, str, bool], ...] = (
    ("robot", "robot", "base and head", False),
    ("fov", "camera view", "FOV frustum", False),
    ("q_star", "next view q*", "frustum + arrow", False),
    ("candidates", "candidate views", "utility low → high", False),
    ("particles", "particles", "weight low → high", False),
    ("estimate", "estimate", "mean of the particles", False),
    ("taker", "taker", "believed to carry it", False),
    ("detections", "detections", "target, person, object", False),
    ("occluder", "occluders", "used by the tracker; markers solid", False),
    ("true_target", "true target", "simulator's truth", True),
    ("person", "people", "simulator, world colours", True),
)
"""(colour key, name, what it shows, ground truth only) of each legend entry, in order. The robot,
the estimate, the taker and the true target are also labelled in the view."""


_KEEPER_Z = -1.0e5
"""Height (m) of the program keepers' points: beyond any view's far plane, so never on screen."""


@dataclass(frozen=True)
class SceneOptions:
    """Sizes and colours of the scene (display only; no tracker parameter lives here)."""

    particle_size: float = 0.02
    """Point size (m) of a particle."""
    candidate_size: float = 0.06
    """Point size (m) of a scored candidate base."""
    frustum_scale: float = 0.5
    """Drawn depth (m) of the FOV frustums."""
    robot_radius: float = 0.22
    """Radius (m) of the drawn base (HSR: about 0.22 m)."""
    person_height: float = 1.7
    """Height (m) of a drawn person."""
    estimate_radius: float = 0.06
    """Radius (m) of the estimate's sphere."""
    taker_radius: float = 0.45
    """Radius (m) of the disc drawn under the person believed to carry the target."""
    truth_marker_radius: float = 0.1
    """Radius (m) of the wireframe sphere around the true target."""
    label_height: float = 0.25
    """Labels sit this far (m) above what they name."""


def colormap(x: np.ndarray, anchors: np.ndarray = WEIGHT_ANCHORS) -> np.ndarray:
    """Map values in [0, 1] to uint8 RGB by linear interpolation between evenly spaced anchors.

    Args:
        x: the values; outside [0, 1] they are clipped, NaN maps to 0.
        anchors: (K, 3) anchor colours for 0, 1/(K-1), ..., 1 (default: the particles' map).
    """
    x = np.nan_to_num(np.asarray(x, dtype=np.float64), nan=0.0)
    s = np.clip(x, 0.0, 1.0) * (len(anchors) - 1)
    i = np.minimum(np.floor(s).astype(np.int64), len(anchors) - 2)
    f = (s - i)[..., None]
    rgb = anchors[i] * (1.0 - f) + anchors[i + 1] * f
    return np.rint(rgb).astype(np.uint8)


def weight_colors(weights: np.ndarray) -> np.ndarray:
    """Colour of each particle from its weight relative to the largest weight (eq. 12 weights).

    The heaviest particle is dark red, a zero-weight particle yellow; equal weights are all dark red.
    """
    w = np.nan_to_num(np.asarray(weights, dtype=np.float64).ravel(), nan=0.0)
    w = np.maximum(w, 0.0)
    top = w.max(initial=0.0)
    rel = w / top if top > 0 else np.ones_like(w)
    return colormap(rel)


def utility_colors(utility: np.ndarray) -> np.ndarray:
    """Colour of each candidate from its utility J (eq. 18), min -> light green, max -> dark green."""
    u = np.asarray(utility, dtype=np.float64).ravel()
    finite = np.isfinite(u)
    if not finite.any():
        return colormap(np.zeros_like(u), UTILITY_ANCHORS)
    lo, hi = u[finite].min(), u[finite].max()
    rel = (u - lo) / (hi - lo) if hi > lo else np.ones_like(u)
    rel[~finite] = 0.0
    return colormap(rel, UTILITY_ANCHORS)


def _css(rgb: Sequence[float]) -> str:
    return "rgb({},{},{})".format(*(int(round(c)) for c in rgb[:3]))


def _gradient(anchors: np.ndarray) -> str:
    return "linear-gradient(to right, " + ", ".join(_css(a) for a in anchors) + ")"


def legend_html(*, with_truth: bool) -> str:
    """The legend of the 3D view: one row per kind of node (:data:`LEGEND_ITEMS`), with its colour.

    Args:
        with_truth: include the ground-truth rows (true target, people).
    """
    rows = []
    for key, name, what, truth_only in LEGEND_ITEMS:
        if truth_only and not with_truth:
            continue
        if key == "particles":
            swatch = f"background:{_gradient(WEIGHT_ANCHORS)};width:34px;border-radius:2px"
        elif key == "candidates":
            swatch = f"background:{_gradient(UTILITY_ANCHORS)};width:34px;border-radius:2px"
        elif key == "detections":
            swatch = ("background:linear-gradient(to right, " + ", ".join(
                f"{_css(c)} {100 * i / 3:.0f}% {100 * (i + 1) / 3:.0f}%" for i, c in enumerate(DETECTION_COLORS.values()))
                + ");width:34px;border-radius:2px")
        elif key == "person":   # drawn in the world file's colours: an outline, not a colour
            swatch = "border:2px dashed #868e96;width:10px;border-radius:7px;box-sizing:content-box;height:8px"
        else:
            swatch = f"background:{_css(SCENE_COLORS[key])};width:14px;border-radius:7px"
        rows.append(f'<div class="legend-row" data-item="{key}" style="display:flex;align-items:center;gap:5px;'
                    f'line-height:1.15"><span style="display:inline-block;height:12px;{swatch};flex:none"></span>'
                    f'<span><b>{name}</b> <span style="color:#495057;font-size:0.9em">{what}</span></span></div>')
    return ('<div class="scene-legend" style="font-size:0.8em;display:grid;grid-template-columns:1fr 1fr;'
            'gap:2px 8px">' + "".join(rows) + "</div>")


def rotation_wxyz(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a 3x3 rotation matrix."""
    import viser.transforms as vtf

    return np.asarray(vtf.SO3.from_matrix(np.asarray(r, dtype=np.float64)).wxyz)


def yaw_wxyz(yaw: float) -> np.ndarray:
    """Unit quaternion of a rotation by ``yaw`` about z."""
    return np.array([np.cos(yaw / 2.0), 0.0, 0.0, np.sin(yaw / 2.0)])


def _tilt_wxyz(tilt: float) -> np.ndarray:
    # Rotation about -y by tilt (positive tilt looks up), as in tracker.kinematics.
    return np.array([np.cos(tilt / 2.0), 0.0, -np.sin(tilt / 2.0), 0.0])


def _truth_array(truth: Any, names: Sequence[str]) -> np.ndarray:
    """The first of ``names`` that ``truth`` has, as an (n, 3) array (z = 0 added to (n, 2))."""
    for name in names:
        value = getattr(truth, name, None)
        if value is not None:
            arr = np.asarray(value, dtype=np.float64)
            if arr.size == 0:
                return np.zeros((0, 3))
            arr = arr.reshape(len(arr), -1)
            if arr.shape[1] == 2:
                arr = np.column_stack([arr, np.zeros(len(arr))])
            return arr[:, :3]
    return np.zeros((0, 3))


def _truth_people(truth: Any) -> np.ndarray:
    return _truth_array(truth, ("people_positions", "people", "person_positions", "people_xy"))


class SceneView:
    """Owns every scene node of the dashboard except operator markers.

    Args:
        scene: ``server.scene`` (server-level, so every connected browser sees the same scene).
        config: the tracker configuration (FOV, head chain, robot radius).
        world_map: what the tracker knows of the static world (drawn when no meshes are given).
        meshes: ``(name, trimesh.Trimesh, (r, g, b))`` triples from the simulator's ``world.meshes()``.
        show_truth: whether ground-truth nodes exist (demo mode); they start visible.
    """

    def __init__(self, scene: Any, config: TrackerConfig, *, world_map: WorldMap | None = None,
                 meshes: Sequence[tuple[str, Any, tuple[int, int, int]]] | None = None,
                 show_truth: bool = False, options: SceneOptions = SceneOptions()) -> None:
        self._scene = scene
        self._config = config
        self._opt = options
        self._fov = float(np.radians(config.sensor.fov_vertical_deg))
        self._aspect = float(np.tan(np.radians(config.sensor.fov_horizontal_deg) / 2) / np.tan(self._fov / 2))
        self.world_nodes: list[Any] = []
        self.truth_enabled = show_truth
        self._truth_visible = show_truth
        self.truth_target = None
        self.truth_people: list[Any] = []
        self.set_world(world_map or WorldMap(), meshes)

        s, o = scene, options
        self.robot = s.add_frame("/robot", show_axes=True, axes_length=0.3, axes_radius=0.01)
        self.robot_body = s.add_cylinder("/robot/body", radius=o.robot_radius, height=0.4, color=SCENE_COLORS["robot"],
                                         position=(0.0, 0.0, 0.2), opacity=0.85)
        self.robot_label = s.add_label("/robot/label", "robot", position=(0.0, 0.0, 0.0), anchor="top-center")
        ph = config.head.pan_joint_xyz
        self.head = s.add_frame("/robot/head", show_axes=False, position=tuple(ph))
        self.head_tilt = s.add_frame("/robot/head/tilt", show_axes=False, position=tuple(config.head.tilt_joint_xyz))
        self.head_box = s.add_box("/robot/head/tilt/box", color=SCENE_COLORS["head"], dimensions=(0.14, 0.2, 0.12),
                                  position=(0.0, 0.0, 0.12))
        self.camera = s.add_frame("/camera", show_axes=True, axes_length=0.15, axes_radius=0.008)
        self.fov = s.add_camera_frustum("/camera/fov", fov=self._fov, aspect=self._aspect, scale=o.frustum_scale,
                                        color=SCENE_COLORS["fov"])
        self.q_star = s.add_camera_frustum("/plan/q_star", fov=self._fov, aspect=self._aspect, scale=o.frustum_scale,
                                           color=SCENE_COLORS["q_star"], visible=False)
        self.q_star_arrow = s.add_arrows("/plan/q_star_arrow", points=np.zeros((1, 2, 3), np.float32),
                                         colors=SCENE_COLORS["q_star"], shaft_radius=0.015, head_radius=0.04,
                                         head_length=0.08, visible=False)
        self.candidates = s.add_point_cloud("/plan/candidates", points=np.zeros((1, 3), np.float32),
                                            colors=(0, 0, 0), point_size=o.candidate_size, precision="float32",
                                            point_shape="square", visible=False)
        self.particles = s.add_point_cloud("/belief/particles", points=np.zeros((1, 3), np.float32),
                                           colors=(0, 0, 0), point_size=o.particle_size, precision="float32",
                                           point_shape="circle", visible=False)
        self.estimate = s.add_icosphere("/belief/estimate", radius=o.estimate_radius, color=SCENE_COLORS["estimate"],
                                        visible=False)
        self.estimate_label = s.add_label("/belief/estimate/label", "estimate", position=(0.0, 0.0, o.label_height),
                                          anchor="bottom-center")
        self.taker = s.add_cylinder("/belief/taker", radius=o.taker_radius, height=0.03, color=SCENE_COLORS["taker"],
                                    opacity=0.7, visible=False)
        self.taker_label = s.add_label("/belief/taker/label", "taker (believed)",
                                       position=(0.0, 0.0, o.person_height + o.label_height), anchor="bottom-center")
        self.detections = s.add_point_cloud("/detections", points=np.zeros((1, 3), np.float32), colors=(0, 0, 0),
                                            point_size=0.08, precision="float32", point_shape="diamond",
                                            visible=False)
        self.program_keepers = [
            s.add_point_cloud(f"/program_keepers/{kind}", points=np.full((2, 3), _KEEPER_Z, np.float32), colors=colors,
                              point_size=o.particle_size, precision="float32", point_shape="circle")
            # two points: the browser takes colours of three values or fewer for one colour
            for kind, colors in (("per_point", np.zeros((2, 3), np.uint8)), ("uniform", (0, 0, 0)))]
        """Two point clouds that never change, one per kind of point-cloud material (colours per point
        or one colour), drawn out of sight. The browser builds a point cloud's material anew whenever
        its colours change, which the particles' and candidates' do every cycle, and three.js frees a
        shader program with the last material using it. Compiling the program again waits for the
        GPU to finish everything queued: with software WebGL 100-300 ms in which the page handles no
        click, Stop included (``bench/stop_latency.py``). These two keep both programs in use."""
        self._occluder_boxes: list[Any] = []
        self._occluder_spheres: list[Any] = []
        self.target_nodes: dict[str, tuple[Any, Any, Any]] = {}  # several targets: (particles, estimate, label) each
        self.truth_label = None
        if show_truth:
            # Around the target's mesh (or alone, without meshes): a green wireframe sphere and a label.
            self.truth_target = s.add_icosphere("/truth/target_marker", radius=o.truth_marker_radius,
                                                color=SCENE_COLORS["true_target"], wireframe=True, visible=False)
            self.truth_label = s.add_label("/truth/target_marker/label", "true target",
                                           position=(0.0, 0.0, -o.label_height), anchor="top-center")

    # ----------------------------------------------------------------------------------- world
    def set_world(self, world_map: WorldMap, meshes: Sequence[tuple[str, Any, tuple[int, int, int]]] | None = None) -> None:
        """Replace the static geometry (called once, and on a world switch; never per cycle).

        Meshes named ``movable/<n>``, ``target`` and ``person/<n>`` (the simulator's naming) are
        dynamic: they are drawn once where the world file puts them and then shifted each cycle to
        the ground truth's positions. ``target`` and ``person/*`` are ground truth and toggleable.
        """
        for h in self.world_nodes:
            h.remove()
        self.world_nodes = []
        self._movables: list[tuple[Any, np.ndarray]] = []
        self._truth_meshes: dict[str, tuple[Any, np.ndarray]] = {}
        self._people_meshes: list[tuple[Any, np.ndarray]] = []
        s = self._scene
        x0, x1, y0, y1 = world_map.bounds
        self.world_nodes.append(s.add_grid("/world/floor_grid", width=x1 - x0, height=y1 - y0, cell_size=0.5,
                                           section_size=1.0, position=((x0 + x1) / 2, (y0 + y1) / 2, 0.001)))
        if meshes:
            for i, (name, mesh, color) in enumerate(meshes):
                name = str(name)
                safe = "".join(c if c.isalnum() or c in "_-" else "_" for c in name) or f"mesh{i}"
                center = np.asarray(mesh.bounds, dtype=np.float64).mean(axis=0)
                is_truth = name == "target" or name.startswith(("person/", "target/"))
                node = f"/truth/{safe}" if is_truth else f"/world/{safe}"
                # A plain coloured mesh (matte, flat shaded): lighter in the browser than a GLB.
                h = s.add_mesh_simple(node, np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32),
                                      color=tuple(int(c) for c in color[:3]), flat_shading=True,
                                      cast_shadow=False, receive_shadow=False,
                                      visible=not is_truth or self._truth_visible)
                self.world_nodes.append(h)
                if name.startswith("movable/"):
                    self._movables.append((h, center))
                elif name == "target" or name.startswith("target/"):
                    self._truth_meshes[name] = (h, center)
                elif name.startswith("person/"):
                    self._people_meshes.append((h, center))
        else:
            for i, box in enumerate(world_map.obstacles):
                self.world_nodes.append(s.add_box(f"/world/obstacle_{i:03d}", color=SCENE_COLORS["obstacle"],
                                                  dimensions=tuple(box.size), position=tuple(box.center)))
        self._world_map = world_map

    # --------------------------------------------------------------------------------- truth
    @property
    def truth_visible(self) -> bool:
        return self._truth_visible

    @truth_visible.setter
    def truth_visible(self, value: bool) -> None:
        self._truth_visible = bool(value) and self.truth_enabled
        for h in self._truth_handles():
            h.visible = self._truth_visible

    def _truth_handles(self) -> list[Any]:
        out = [h for h, _ in self._truth_meshes.values()] + [h for h, _ in self._people_meshes]
        if self.truth_target is not None:
            out.append(self.truth_target)
        return out + list(self.truth_people)

    def _update_truth(self, truth: Any) -> None:
        if truth is None:
            return
        boxes = _truth_array(truth, ("box_centers", "movable_centers", "box_centres", "movable_box_centers"))
        for (h, c0), c in zip(self._movables, boxes):
            if np.all(np.isfinite(c)):
                h.position = c - c0
        if not (self.truth_enabled and self._truth_visible):
            return
        # The true target where the tracker's estimate should be: in the frame the robot believes
        # it is in (the map position where the truth has no odometry frame).
        odom = getattr(truth, "target_position_odom", None)
        pos = np.asarray(odom if odom is not None else getattr(truth, "target_position", np.full(3, np.nan)),
                         dtype=np.float64).ravel()
        present = pos.shape == (3,) and bool(np.all(np.isfinite(pos))) and getattr(truth, "target_status", "") != "hidden"
        if "target" in self._truth_meshes:
            h, c0 = self._truth_meshes["target"]
            if present:
                h.position = pos - c0
            h.visible = present
        for part in getattr(truth, "targets", ()):  # several targets: each mesh where its truth is
            if f"target/{part.name}" in self._truth_meshes:
                h, c0 = self._truth_meshes[f"target/{part.name}"]
                shown = part.status != "hidden" and bool(np.all(np.isfinite(part.position_odom)))
                if shown:
                    h.position = np.asarray(part.position_odom, dtype=np.float64) - c0
                h.visible = shown
        if self.truth_target is not None:
            if present:
                self.truth_target.position = pos
            self.truth_target.visible = present
        people = _truth_people(truth)
        if self._people_meshes:
            for (h, c0), p in zip(self._people_meshes, people):
                if np.all(np.isfinite(p[:2])):
                    h.position = (p[0] - c0[0], p[1] - c0[1], 0.0)
            return
        while len(self.truth_people) < len(people):
            k = len(self.truth_people)
            self.truth_people.append(self._scene.add_cylinder(f"/truth/person_{k}", radius=0.2,
                                                              height=self._opt.person_height,
                                                              color=SCENE_COLORS["person"],
                                                              opacity=0.6))
        for k, h in enumerate(self.truth_people):
            if k < len(people) and np.all(np.isfinite(people[k])):
                h.position = (people[k, 0], people[k, 1], self._opt.person_height / 2)
                h.visible = True
            else:
                h.visible = False

    # -------------------------------------------------------------------------------- update
    def update(self, snapshot: Snapshot, frame: Frame | None = None, truth: Any = None,
               operator_names: frozenset[str] = frozenset()) -> None:
        """Move every node to this cycle's state (assignments only)."""
        q = snapshot.q
        self.robot.position = (q.x, q.y, 0.0)
        self.robot.wxyz = yaw_wxyz(q.theta)
        self.head.wxyz = yaw_wxyz(q.pan)
        self.head_tilt.wxyz = _tilt_wxyz(q.tilt)
        t_cam = camera_pose(q, self._config.head)
        self.camera.position = t_cam[:3, 3]
        self.camera.wxyz = rotation_wxyz(t_cam[:3, :3])

        # q* ghost frustum and the arrow from the current base to q*'s base.
        qs = snapshot.q_star
        if qs is not None and np.all(np.isfinite(qs)):
            qs = np.asarray(qs, dtype=np.float64)
            t_star = camera_poses(qs, self._config.head)
            self.q_star.position = t_star[:3, 3]
            self.q_star.wxyz = rotation_wxyz(t_star[:3, :3])
            self.q_star.visible = True
            start = np.array([q.x, q.y, 0.05])
            end = np.array([qs[0], qs[1], 0.05])
            if np.linalg.norm(end - start) > 1e-3:
                self.q_star_arrow.points = np.stack([start, end])[None].astype(np.float32)
                self.q_star_arrow.visible = True
            else:
                self.q_star_arrow.visible = False
        else:
            self.q_star.visible = False
            self.q_star_arrow.visible = False

        # Scored candidates at their base positions, coloured by utility.
        cand = np.asarray(snapshot.candidates, dtype=np.float64).reshape(-1, 5) if np.size(snapshot.candidates) else np.zeros((0, 5))
        util = np.asarray(snapshot.candidate_utility, dtype=np.float64).ravel()
        if len(cand) and len(util) == len(cand):
            pts = np.column_stack([cand[:, 0], cand[:, 1], np.full(len(cand), 0.03)]).astype(np.float32)
            self._set_cloud(self.candidates, pts, utility_colors(util))
        else:
            self.candidates.visible = False

        # Particles coloured by weight.
        p = np.asarray(snapshot.particles, dtype=np.float32).reshape(-1, 3)
        if len(p):
            self._set_cloud(self.particles, p, weight_colors(snapshot.weights))
        else:
            self.particles.visible = False
        est = np.asarray(snapshot.estimate, dtype=np.float64)
        if est.shape == (3,) and np.all(np.isfinite(est)):
            self.estimate.position = est
            self.estimate.visible = True
        else:
            self.estimate.visible = False
        taker = np.asarray(snapshot.taker, dtype=np.float64).reshape(-1, 3)
        if len(taker) and np.all(np.isfinite(taker[0, :2])):
            self.taker.position = (float(taker[0, 0]), float(taker[0, 1]), 0.015)
            self.taker.visible = True
        else:
            self.taker.visible = False

        # Detection points.
        dets = [d for d in snapshot.detections if d.point is not None]
        if dets:
            pts = np.array([d.point for d in dets], dtype=np.float32)
            cols = np.array([DETECTION_COLORS.get(d.label, (255, 255, 255)) for d in dets], dtype=np.uint8)
            self._set_cloud(self.detections, pts, cols)
        else:
            self.detections.visible = False

        self._update_targets(snapshot)
        self._update_occluders([o for o in snapshot.occluders if o.name not in operator_names])
        self._update_truth(truth)

    def _update_targets(self, snapshot: Snapshot) -> None:
        """Several targets: each one not served in its own colour (particles, estimate, name); the
        served one is drawn by the nodes above, its estimate labelled with its name."""
        parts = snapshot.targets
        for name in [n for n in self.target_nodes if n not in {p.name for p in parts}]:
            for h in reversed(self.target_nodes.pop(name)):  # the label before the estimate it hangs from
                h.remove()
        served = next((p.name for p in parts if p.served), None)
        self.estimate_label.text = "estimate" if served is None else f"{served} (served)"
        o = self._opt
        for k, part in enumerate(parts):
            if part.name not in self.target_nodes:
                safe = "".join(c if c.isalnum() or c in "_-" else "_" for c in part.name)
                color = target_color(k)
                cloud = self._scene.add_point_cloud(f"/belief/targets/{safe}/particles", points=np.zeros((1, 3), np.float32),
                                                    colors=color, point_size=o.particle_size, precision="float32",
                                                    point_shape="circle", visible=False)
                sphere = self._scene.add_icosphere(f"/belief/targets/{safe}/estimate", radius=o.estimate_radius,
                                                   color=color, visible=False)
                label = self._scene.add_label(f"/belief/targets/{safe}/estimate/label", part.name,
                                              position=(0.0, 0.0, o.label_height), anchor="bottom-center")
                self.target_nodes[part.name] = (cloud, sphere, label)
            cloud, sphere, label = self.target_nodes[part.name]
            est = np.asarray(part.estimate, dtype=np.float64)
            shown = not part.served and len(part.particles) > 0 and est.shape == (3,) and bool(np.all(np.isfinite(est)))
            label.text = part.name + (" (lost)" if part.failed else "")
            if shown:
                pts = np.asarray(part.particles, dtype=np.float32).reshape(-1, 3)
                self._set_cloud(cloud, pts, np.tile(np.asarray(target_color(k), np.uint8), (len(pts), 1)))
                sphere.position = est
            else:
                cloud.visible = False
            sphere.visible = shown

    def _set_cloud(self, handle: Any, points: np.ndarray, colors: np.ndarray) -> None:
        # Points and colours of a new length must arrive together: assign both before the flush.
        with self._scene_atomic():
            handle.points = points
            handle.colors = colors
            handle.visible = True

    def _scene_atomic(self):
        srv = getattr(self._scene, "_viser_server", None) or getattr(self._scene, "_owner", None)
        atomic = getattr(srv, "atomic", None)
        if atomic is None:
            import contextlib

            return contextlib.nullcontext()
        return atomic()

    def _update_occluders(self, occluders: Sequence[Any]) -> None:
        obstacles = set(self._world_map.obstacles)
        boxes = [o for o in occluders if isinstance(o, BoxOccluder) and o not in obstacles]
        spheres = [o for o in occluders if isinstance(o, SphereOccluder)]
        while len(self._occluder_boxes) < len(boxes):
            k = len(self._occluder_boxes)
            self._occluder_boxes.append(self._scene.add_box(f"/occluders/box_{k}", color=SCENE_COLORS["occluder"],
                                                            wireframe=True, visible=False))
        while len(self._occluder_spheres) < len(spheres):
            k = len(self._occluder_spheres)
            self._occluder_spheres.append(self._scene.add_icosphere(f"/occluders/sphere_{k}", radius=1.0,
                                                                    color=SCENE_COLORS["occluder"], wireframe=True,
                                                                    visible=False))
        for h, o in zip(self._occluder_boxes, boxes + [None] * len(self._occluder_boxes)):
            if o is None:
                h.visible = False
            else:
                h.position, h.dimensions, h.visible = tuple(o.center), tuple(o.size), True
        for h, o in zip(self._occluder_spheres, spheres + [None] * len(self._occluder_spheres)):
            if o is None:
                h.visible = False
            else:
                h.position, h.radius, h.visible = tuple(o.center), float(o.radius), True
