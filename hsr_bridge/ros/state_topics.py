"""The tracker's state on ROS 2 topics, for people who watch the robot in rviz2 or Foxglove.

Published during ``activetrack run --ros`` under ``state_topics.namespace`` (default ``/activetrack``):

=========================  =========================================  ============================================
topic                      type                                       content
=========================  =========================================  ============================================
``<ns>/estimate``          geometry_msgs/PoseWithCovarianceStamped    the target estimate (weighted particle mean);
                                                                      covariance rows/columns x, y, z: the weighted
                                                                      particle covariance (m^2); orientation identity,
                                                                      its rows/columns 0 (a point target has none)
``<ns>/particles``         sensor_msgs/PointCloud2                    one point per particle: fields ``x y z weight``,
                                                                      float32 little-endian, 16 bytes a point,
                                                                      height 1; weights sum to 1
``<ns>/markers``           visualization_msgs/MarkerArray             DELETEALL, then by ``ns``: ``fov`` (the camera's
                                                                      FOV cone), ``q_star`` (the cone at q* and an
                                                                      arrow to its base), ``candidates`` (scored
                                                                      candidate bases, purple = low J, green = high),
                                                                      ``world`` (known obstacles), ``occluders``
                                                                      (found by the context features),
                                                                      ``operator_markers``, ``people`` (persons seen),
                                                                      ``taker`` (the person believed to carry the target)
``<ns>/context_belief``    std_msgs/Float32MultiArray                 b(s), 4 values in the order of
                                                                      :class:`tracker.types.Context`; one dimension,
                                                                      its label the names in that order
``<ns>/action``            std_msgs/String                            the action being executed: ``track``,
                                                                      ``search``, ``active_move``, or ``none``
                                                                      before the first decision
=========================  =========================================  ============================================

With several targets the topics above are the served target's, and besides them (created when a
target first appears; :data:`TARGET_TOPICS`):

==================================  =======================================  ===============================
``<ns>/served``                     std_msgs/String                          the name of the target served
``<ns>/targets/<name>/estimate``    geometry_msgs/PoseWithCovarianceStamped  that target's, as ``estimate``
                                                                             (``<name>``: :func:`target_topic`)
``<ns>/targets/<name>/context_belief``  std_msgs/Float32MultiArray           that target's b(s)
==================================  =======================================  ===============================

Every stamped message is in ``state_topics.frame_id`` (default ``frames.odom``: the frame the tracker
works in) at the ROS time of the cycle's frame (:attr:`RosRobot.time_origin` + ``Snapshot.t``). No TF
is published. The agent's thread only hands its snapshot over (:meth:`StatePublisher.offer`); a timer
on the robot's node converts and publishes the newest one at most ``state_topics.rate_hz`` times a
second, so publishing never slows a cycle. Every topic is reliable with a depth of 1.
"""

from __future__ import annotations

import threading
from typing import Any, Callable, Iterable

import numpy as np
from geometry_msgs.msg import Point, PoseWithCovarianceStamped
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import ColorRGBA, Float32MultiArray, Header, MultiArrayDimension, String
from visualization_msgs.msg import Marker, MarkerArray

from tracker.config import SensorConfig, TrackerConfig
from tracker.kinematics import camera_poses
from tracker.snapshot import Snapshot, TargetSnapshot
from tracker.types import BoxOccluder, Context, Frame, Occluder, WorldMap

from .decoding import seconds_to_stamp

__all__ = [
    "STATE_TOPICS",
    "TARGET_TOPICS",
    "CONTEXT_LABEL",
    "PARTICLE_DTYPE",
    "state_topic_names",
    "target_topic",
    "particle_covariance",
    "estimate_msg",
    "particles_msg",
    "belief_msg",
    "action_msg",
    "fov_segments",
    "markers_msg",
    "StatePublisher",
]

STATE_TOPICS: dict[str, Any] = {
    "estimate": PoseWithCovarianceStamped,
    "particles": PointCloud2,
    "markers": MarkerArray,
    "context_belief": Float32MultiArray,
    "action": String,
}
"""Topic name under the namespace -> message type."""

TARGET_TOPICS: dict[str, Any] = {"estimate": PoseWithCovarianceStamped, "context_belief": Float32MultiArray}
"""With several targets, each one's topics under ``<ns>/targets/<name>/``."""

CONTEXT_LABEL = ",".join(c.name.lower() for c in Context)
"""Label of the context belief's one dimension: the contexts in belief order."""

PARTICLE_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("weight", "<f4")])
"""One point of the particle cloud."""

_COLORS = {
    "fov": (0.1, 0.45, 1.0, 1.0),
    "q_star": (0.15, 0.8, 0.35, 1.0),
    "world": (0.65, 0.62, 0.55, 0.35),
    "occluders": (0.95, 0.47, 0.15, 0.5),
    "operator_markers": (0.9, 0.2, 0.9, 0.5),
    "people": (0.98, 0.55, 0.08, 0.5),
    "taker": (0.9, 0.1, 0.1, 0.7),
}
_CANDIDATE_LOW = np.array([0.45, 0.2, 0.6, 1.0])
_CANDIDATE_HIGH = np.array([0.1, 0.85, 0.3, 1.0])


def target_topic(name: str) -> str:
    """A target's name as a ROS topic name token: characters other than letters, digits and ``_``
    become ``_``, and a leading digit gets a ``t`` in front (``cell phone`` -> ``cell_phone``)."""
    token = "".join(c if (c.isascii() and c.isalnum()) or c == "_" else "_" for c in name) or "_"
    return f"t{token}" if token[0].isdigit() else token


def state_topic_names(namespace: str) -> dict[str, str]:
    """Full topic names under ``namespace``, e.g. ``{"estimate": "/activetrack/estimate", ...}``."""
    return {key: f"{namespace}/{key}" for key in STATE_TOPICS}


def particle_covariance(particles: np.ndarray, weights: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """(3, 3) weighted covariance of the particles about ``mean`` (the estimate): sum_i w_i d_i d_i^T."""
    d = np.asarray(particles, dtype=np.float64).reshape(-1, 3) - np.asarray(mean, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64).ravel()
    return (d * w[:, None]).T @ d


def estimate_msg(snapshot: Snapshot | TargetSnapshot, header: Header) -> PoseWithCovarianceStamped:
    """The estimate with the particles' covariance (see the module docstring), of the served target
    or of one of several."""
    msg = PoseWithCovarianceStamped(header=header)
    p = msg.pose.pose.position
    p.x, p.y, p.z = (float(v) for v in snapshot.estimate)
    cov = np.zeros((6, 6))
    cov[:3, :3] = particle_covariance(snapshot.particles, snapshot.weights, snapshot.estimate)
    msg.pose.covariance = cov.ravel()
    return msg


def particles_msg(snapshot: Snapshot, header: Header) -> PointCloud2:
    """The particles and their weights as one unordered cloud of :data:`PARTICLE_DTYPE` points."""
    cloud = np.empty(len(snapshot.weights), dtype=PARTICLE_DTYPE)
    xyz = np.asarray(snapshot.particles, dtype=np.float32).reshape(-1, 3)
    cloud["x"], cloud["y"], cloud["z"] = xyz.T
    cloud["weight"] = snapshot.weights
    fields = [PointField(name=name, offset=PARTICLE_DTYPE.fields[name][1], datatype=PointField.FLOAT32, count=1)
              for name in PARTICLE_DTYPE.names]
    return PointCloud2(header=header, height=1, width=len(cloud), fields=fields, is_bigendian=False,
                       point_step=PARTICLE_DTYPE.itemsize, row_step=PARTICLE_DTYPE.itemsize * len(cloud),
                       data=cloud.tobytes(), is_dense=bool(np.isfinite(xyz).all()))


def belief_msg(snapshot: Snapshot | TargetSnapshot) -> Float32MultiArray:
    """b(s) with a one-dimension layout labelled :data:`CONTEXT_LABEL`."""
    msg = Float32MultiArray(data=np.asarray(snapshot.context_belief, dtype=np.float32))
    msg.layout.dim = [MultiArrayDimension(label=CONTEXT_LABEL, size=len(Context), stride=len(Context))]
    return msg


def action_msg(snapshot: Snapshot) -> String:
    """The action's name in lower case (``track``, ``search``, ``active_move``), ``none`` before the first decision."""
    return String(data="none" if snapshot.action is None else snapshot.action.name.lower())


def fov_segments(poses: np.ndarray, sensor: SensorConfig, depth: float) -> np.ndarray:
    """(16, 3) LINE_LIST end points of the FOV pyramid of one optical-frame pose ``T_map_camera`` (4, 4).

    Four edges from the camera centre to the corners at ``depth`` along the optical axis (z), then
    the rectangle through the corners; the half-angles are the sensor's FOV.
    """
    hx = depth * np.tan(np.radians(sensor.fov_horizontal_deg) / 2.0)
    hy = depth * np.tan(np.radians(sensor.fov_vertical_deg) / 2.0)
    corners = np.array([[-hx, -hy, depth], [hx, -hy, depth], [hx, hy, depth], [-hx, hy, depth]])
    apex = np.zeros((4, 3))
    local = np.concatenate([np.stack([apex, corners], axis=1), np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)])
    return local.reshape(-1, 3) @ poses[:3, :3].T + poses[:3, 3]


def _points(xyz: np.ndarray) -> list[Point]:
    return [Point(x=x, y=y, z=z) for x, y, z in np.asarray(xyz, dtype=np.float64).tolist()]


def _color(rgba: Iterable[float]) -> ColorRGBA:
    r, g, b, a = (float(c) for c in rgba)
    return ColorRGBA(r=r, g=g, b=b, a=a)


def _marker(header: Header, ns: str, marker_id: int, kind: int, *, scale: Iterable[float], color: Iterable[float],
            position: Iterable[float] = (0.0, 0.0, 0.0), points: np.ndarray | None = None) -> Marker:
    m = Marker(header=header, ns=ns, id=marker_id, type=kind, action=Marker.ADD, color=_color(color))
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in position)
    m.scale.x, m.scale.y, m.scale.z = (float(v) for v in scale)
    if points is not None:
        m.points = _points(points)
    return m


def _occluder_marker(header: Header, ns: str, marker_id: int, occluder: Occluder) -> Marker:
    if isinstance(occluder, BoxOccluder):
        return _marker(header, ns, marker_id, Marker.CUBE, scale=occluder.size, color=_COLORS[ns], position=occluder.center)
    return _marker(header, ns, marker_id, Marker.SPHERE, scale=[2.0 * occluder.radius] * 3, color=_COLORS[ns],
                   position=occluder.center)


def _occluder_groups(occluders: Iterable[Occluder], world: WorldMap, operator_names: frozenset[str]) -> dict[str, list[Occluder]]:
    """The snapshot's occluders by source: world obstacles, operator markers, persons seen, found occluders."""
    obstacles = set(world.obstacles)
    groups: dict[str, list[Occluder]] = {"world": [], "operator_markers": [], "people": [], "occluders": []}
    for o in occluders:
        key = ("world" if o in obstacles else "operator_markers" if o.name in operator_names
               else "people" if o.name == "person" else "occluders")
        groups[key].append(o)
    return groups


def markers_msg(snapshot: Snapshot, header: Header, config: TrackerConfig, world: WorldMap, *,
                fov_depth: float, operator_names: frozenset[str] = frozenset()) -> MarkerArray:
    """The scene of one cycle as markers (namespaces in the module docstring), after a DELETEALL.

    Args:
        snapshot: the cycle.
        header: frame and stamp of every marker.
        config: the tracker configuration (FOV, head chain).
        world: the static world the tracker knows (its obstacles go to ``ns`` world).
        fov_depth: drawn depth (m) of the FOV cones.
        operator_names: names of the operator's occlusion markers among ``snapshot.occluders``.
    """
    out = [Marker(header=header, action=Marker.DELETEALL)]
    line = (0.01, 0.0, 0.0)
    out.append(_marker(header, "fov", 0, Marker.LINE_LIST, scale=line, color=_COLORS["fov"],
                       points=fov_segments(camera_poses(snapshot.q.as_array(), config.head), config.sensor, fov_depth)))
    qs = snapshot.q_star
    if qs is not None and np.all(np.isfinite(qs)):
        out.append(_marker(header, "q_star", 0, Marker.LINE_LIST, scale=line, color=_COLORS["q_star"],
                           points=fov_segments(camera_poses(np.asarray(qs, dtype=np.float64), config.head), config.sensor, fov_depth)))
        q = snapshot.q
        out.append(_marker(header, "q_star", 1, Marker.ARROW, scale=(0.03, 0.08, 0.1), color=_COLORS["q_star"],
                           points=np.array([[q.x, q.y, 0.05], [qs[0], qs[1], 0.05]])))
    cand = np.asarray(snapshot.candidates, dtype=np.float64).reshape(-1, 5)
    util = np.asarray(snapshot.candidate_utility, dtype=np.float64).ravel()
    if len(cand) and len(util) == len(cand):
        finite = np.isfinite(util)
        lo, hi = (util[finite].min(), util[finite].max()) if finite.any() else (0.0, 0.0)
        rel = np.where(finite, (util - lo) / (hi - lo) if hi > lo else 1.0, 0.0)
        m = _marker(header, "candidates", 0, Marker.SPHERE_LIST, scale=(0.08, 0.08, 0.08), color=_CANDIDATE_HIGH,
                    points=np.column_stack([cand[:, :2], np.full(len(cand), 0.03)]))
        m.colors = [_color(c) for c in (1.0 - rel)[:, None] * _CANDIDATE_LOW + rel[:, None] * _CANDIDATE_HIGH]
        out.append(m)
    for ns, group in _occluder_groups(snapshot.occluders, world, operator_names).items():
        out.extend(_occluder_marker(header, ns, k, o) for k, o in enumerate(group))
    for k, p in enumerate(np.asarray(snapshot.taker, dtype=np.float64).reshape(-1, 3)):
        r, h = config.agent.person_radius, config.agent.person_height
        out.append(_marker(header, "taker", k, Marker.CYLINDER, scale=(2 * r, 2 * r, h), color=_COLORS["taker"],
                           position=(p[0], p[1], h / 2)))
    return MarkerArray(markers=out)


class StatePublisher:
    """Publishes the newest snapshot on the state topics, at most ``state_topics.rate_hz`` times a second.

    :meth:`offer` is the runner's listener: it keeps the snapshot (and the names of the operator's
    markers at that cycle) and returns; the conversion and the publishing run in a timer of the
    robot's node, in its executor's thread.

    Args:
        robot: the :class:`~hsr_bridge.ros.ros_robot.RosRobot` (node, parameters, time origin).
        config: the tracker configuration (FOV, head chain).
        world: the static world the tracker knows.
        operator_markers: returns the operator's occlusion markers now (``TrackerAgent.occluders``).

    Attributes:
        topics: the full topic names, by key of :data:`STATE_TOPICS`.
        frame_id: the frame of every message.
        published: number of cycles published.
    """

    def __init__(self, robot: Any, config: TrackerConfig, world: WorldMap, *,
                 operator_markers: Callable[[], Iterable[Occluder]] = tuple) -> None:
        p = robot.params.state_topics
        self._robot, self._config, self._world, self._operator_markers = robot, config, world, operator_markers
        self._fov_depth = p.fov_depth_m
        self.topics = state_topic_names(p.namespace)
        self.frame_id = p.frame_id or robot.params.frames.odom
        self._namespace = p.namespace
        self._qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        self._pubs = {key: robot.node.create_publisher(STATE_TOPICS[key], topic, self._qos) for key, topic in self.topics.items()}
        self._target_pubs: dict[str, Any] = {}  # several targets: "served" and "targets/<name>/<key>"
        self._lock = threading.Lock()
        self._latest: tuple[Snapshot, frozenset[str]] | None = None
        self.published = 0
        self._timer = robot.node.create_timer(1.0 / p.rate_hz, self.publish_latest)

    def offer(self, snapshot: Snapshot, frame: Frame | None = None) -> None:
        """Keep this cycle's snapshot for the next publication (a :data:`tracker.runner.Listener`)."""
        names = frozenset(o.name for o in self._operator_markers())
        with self._lock:
            self._latest = (snapshot, names)

    def publish_latest(self) -> bool:
        """Publish the snapshot offered last, unless it was published already; True when one went out."""
        with self._lock:
            latest, self._latest = self._latest, None
        if latest is None:
            return False
        snapshot, names = latest
        sec, nanosec = seconds_to_stamp(self._robot.time_origin + snapshot.t)
        header = Header(frame_id=self.frame_id)
        header.stamp.sec, header.stamp.nanosec = int(sec), int(nanosec)
        msgs = {
            "estimate": estimate_msg(snapshot, header),
            "particles": particles_msg(snapshot, header),
            "markers": markers_msg(snapshot, header, self._config, self._world, fov_depth=self._fov_depth, operator_names=names),
            "context_belief": belief_msg(snapshot),
            "action": action_msg(snapshot),
        }
        for key, msg in msgs.items():
            self._pubs[key].publish(msg)
        if snapshot.targets:
            served = next((p.name for p in snapshot.targets if p.served), "")
            self._target_pub("served", String).publish(String(data=served))
            for part in snapshot.targets:
                token = target_topic(part.name)
                self._target_pub(f"targets/{token}/estimate", TARGET_TOPICS["estimate"]).publish(estimate_msg(part, header))
                self._target_pub(f"targets/{token}/context_belief", TARGET_TOPICS["context_belief"]).publish(belief_msg(part))
        self.published += 1
        return True

    def _target_pub(self, key: str, msg_type: Any) -> Any:
        if key not in self._target_pubs:
            self._target_pubs[key] = self._robot.node.create_publisher(msg_type, f"{self._namespace}/{key}", self._qos)
        return self._target_pubs[key]
