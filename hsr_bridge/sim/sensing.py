"""Sensing profiles of the simulator: what its camera, detector, odometry and head encoders get wrong.

The simulator does not read the tracker's sensor model (``TrackerConfig.sensor``): its sensing
lives here, as two named profiles, and scenario files may select one and override any of its
parameters (``[sensing]``, format in ``hsr_bridge/sim/README.md``; every value and its source in
``docs/sensing.md``).

* ``"ideal"``: the world the tracker's filter assumes, as the simulator had it before: detection
  with probability p_d * xi(d) (eq. 13, 32), false target detections at rate p_e when the target
  is missed, 2 cm isotropic point noise, noise-free depth, exact odometry and joint readings.
* ``"realistic"`` (the default): a detector that is not the filter's model (misses in bursts from
  a Gilbert-Elliott channel, recall falling with apparent size, occlusion and image-border
  truncation, jittered boxes, look-alikes taken for the target, label confusion, latency), depth
  noise sigma_z = k z^2 with dropouts at depth edges and on dark or shiny surfaces, odometry that
  drifts and head joint readings with offsets and noise.

A profile is a :class:`SensingParams` of five sections; :func:`resolve_sensing` turns a name,
a parameter object or a scenario's ``[sensing]`` table (:class:`SensingSpec`) into one.

Every random draw of the simulator comes from its own stream of the run's
``numpy.random.SeedSequence``, numbered in :data:`STREAMS`; a stream's number never changes, so
adding a noise source (a new number) does not shift the draws of the others.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal, Mapping

import numpy as np

from tracker.schema import Validated, bounds, from_mapping

__all__ = [
    "ProfileName",
    "PROFILE_NAMES",
    "STREAMS",
    "stream",
    "CameraSensing",
    "IdealDetectorParams",
    "RealisticDetectorParams",
    "DepthNoiseParams",
    "OdometryNoiseParams",
    "EncoderNoiseParams",
    "SensingParams",
    "IDEAL",
    "REALISTIC",
    "SENSING_PROFILES",
    "SensingSpec",
    "resolve_sensing",
]

ProfileName = Literal["realistic", "ideal"]
PROFILE_NAMES: tuple[str, ...] = ("realistic", "ideal")
"""The named profiles; the first is the default of :class:`hsr_bridge.sim.SimulatedHSR`."""

STREAMS: dict[str, int] = {
    "start": 0,
    "scenario": 1,
    "detector": 2,
    "detector_channel": 3,
    "detector_boxes": 4,
    "detector_clutter": 5,
    "depth_noise": 6,
    "depth_dropout": 7,
    "odometry": 8,
    "encoders": 9,
}
"""Child number (spawn key) of each random stream of a run in ``SeedSequence(seed)``. The first
three are the simulator's streams from before the sensing profiles (same numbers, same draws).
New sources get new numbers; never renumber."""


def stream(seed: int, name: str) -> np.random.Generator:
    """The generator of one named stream of a run: ``SeedSequence(seed).spawn(n)[STREAMS[name]]``."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(STREAMS[name],)))


class _Section(Validated):
    """A section of a sensing profile: checked at construction (type hints and :func:`bounds`)."""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)  # type: ignore[call-overload]


# ---------------------------------------------------------------------------------------------
# Sections


@dataclass(frozen=True)
class CameraSensing(_Section):
    """Optics and range of the head's RGB-D camera (ASUS Xtion PRO Live)."""

    fov_horizontal_deg: float = field(default=58.0, metadata=bounds(1.0, 179.0))
    """Horizontal field of view (deg); intrinsics are ``CameraIntrinsics.from_fov`` of the image size."""
    fov_vertical_deg: float = field(default=45.0, metadata=bounds(1.0, 179.0))
    """Vertical field of view (deg)."""
    depth_min_m: float = field(default=0.4, metadata=bounds(0.0))
    """Depth nearer than this (m, optical-axis z) is NaN."""
    depth_max_m: float = field(default=10.0, metadata=bounds(0.0, lo_open=True))
    """Depth farther than this (m) is NaN."""
    image_range_m: float = field(default=10.0, metadata=bounds(0.0, lo_open=True))
    """The label (RGB) image extends this far (m): farther surfaces are not rendered and so never
    detected. At least ``depth_max_m``."""

    def _check(self, key: str) -> None:
        if not self.depth_min_m < self.depth_max_m <= self.image_range_m:
            raise self.error_type(f"{key}: need depth_min_m < depth_max_m <= image_range_m, got "
                                  f"{self.depth_min_m}, {self.depth_max_m}, {self.image_range_m}")


@dataclass(frozen=True)
class IdealDetectorParams(_Section):
    """The detector the tracker's filter assumes (eq. 13 and 32), the simulator's rule before the profiles.

    An instance with a detector label (target, person, movable box) is detected with probability
    ``p_d * xi(d)``, ``xi(d) = 1 / (1 + exp(depth_slope (d - recognition_range_m)))``, if it has
    at least ``min_visible_pixels`` visible pixels and ``min_visible_fraction`` of its unoccluded
    pixels; look-alikes are never detected. With no target detection, a false one appears with
    probability ``p_e``.
    """

    p_d: float = field(default=0.95, metadata=bounds(0.0, 1.0))
    """True-positive probability inside the FOV (paper appendix: 0.95)."""
    p_e: float = field(default=0.01, metadata=bounds(0.0, 1.0))
    """Per-frame probability of a false target detection when the target is not detected."""
    recognition_range_m: float = field(default=10.0, metadata=bounds(0.0, lo_open=True))
    """d_max of xi(d) (m; paper appendix: 10)."""
    depth_slope: float = field(default=2.0, metadata=bounds(0.0))
    """beta of xi(d) (1/m)."""
    min_visible_pixels: int = field(default=4, metadata=bounds(1))
    """Fewer visible pixels than this: never detected."""
    min_visible_fraction: float = field(default=0.2, metadata=bounds(0.0, 1.0))
    """Visible / unoccluded pixels below this: never detected."""
    point_noise_std_m: float = field(default=0.02, metadata=bounds(0.0))
    """Std (m) per map axis of the Gaussian noise added to a detection's 3D point."""
    label_confusion: float = field(default=0.0, metadata=bounds(0.0, 1.0))
    """Probability that a detection's label is swapped for another detector label."""
    false_positive_size_px: int = field(default=6, metadata=bounds(1))
    """Side (pixels) of a false detection's box."""
    latency_frames: int = field(default=0, metadata=bounds(0))
    """Detections describe the image this many perception frames earlier."""


@dataclass(frozen=True)
class RealisticDetectorParams(_Section):
    """A detector that is not the filter's model (see :mod:`.realistic_detector`).

    Recall of an instance = ``recall_max`` x channel factor (1 in the good state,
    ``recall_bad`` in the bad one) x size factor x visibility ramp x truncation ramp.
    """

    recall_max: float = field(default=0.9, metadata=bounds(0.0, 1.0))
    """Recall of a large, fully visible, untruncated object in the channel's good state."""
    size_half_recall_px: float = field(default=24.0, metadata=bounds(0.0, lo_open=True))
    """Apparent height (pixels of the detector's image) at which the size factor is 1/2."""
    size_recall_width_px: float = field(default=6.0, metadata=bounds(0.0, lo_open=True))
    """Width (pixels) of the logistic size factor ``1 / (1 + exp(-(h - h_half) / width))``."""
    detector_image_height_px: int = field(default=480, metadata=bounds(8))
    """Rows of the image the detector runs on (the Xtion's 640x480 RGB stream); apparent sizes
    are measured in its pixels, whatever the simulator's render size."""
    min_visible_pixels: int = field(default=4, metadata=bounds(1))
    """Fewer visible render pixels than this: never detected."""
    min_visible_fraction: float = field(default=0.2, metadata=bounds(0.0, 1.0))
    """Visible / unoccluded pixels at or below this: never detected (the ramp's zero)."""
    full_visible_fraction: float = field(default=0.65, metadata=bounds(0.0, 1.0))
    """... at or above this: no loss from occlusion (linear ramp in between)."""
    min_in_image_fraction: float = field(default=0.5, metadata=bounds(0.0, 1.0))
    """Share of the object's projected box inside the image at or below which it is never
    detected (border truncation)..."""
    full_in_image_fraction: float = field(default=0.85, metadata=bounds(0.0, 1.0))
    """... at or above which truncation costs nothing (linear ramp in between)."""
    channel_p_good_to_bad: float = field(default=0.03, metadata=bounds(0.0, 1.0))
    """Gilbert-Elliott channel, per instance and perception frame: P(good -> bad)."""
    channel_p_bad_to_good: float = field(default=0.35, metadata=bounds(0.0, 1.0, lo_open=True))
    """P(bad -> good); a bad spell lasts 1 / this frames on average."""
    recall_bad: float = field(default=0.1, metadata=bounds(0.0, 1.0))
    """Recall factor in the bad state."""
    bbox_center_jitter: float = field(default=0.05, metadata=bounds(0.0))
    """Std of the box centre's offset, as a fraction of the box's width (u) and height (v)."""
    bbox_scale_std: float = field(default=0.1, metadata=bounds(0.0))
    """Std of the log of the box's width and height scale factors."""
    lookalike_confusion: float = field(default=0.25, metadata=bounds(0.0, 1.0, hi_open=True))
    """Share of the time a look-alike of similarity 1 is labelled "target" (times its ``similarity``)."""
    confusion_mean_frames: float = field(default=5.0, metadata=bounds(1.0))
    """Mean length (perception frames) of one such confusion (a two-state channel per look-alike)."""
    target_as_object: float = field(default=0.03, metadata=bounds(0.0, 1.0))
    """Probability that a detected target is labelled "object" (taken for a distractor)."""
    clutter_rate: float = field(default=0.02, metadata=bounds(0.0, 1.0))
    """Per-frame probability of a false target detection on a random pixel with depth."""
    score_noise_std: float = field(default=0.05, metadata=bounds(0.0))
    """Std of the Gaussian noise on a detection's score (its recall probability)."""
    latency_frames: int = field(default=2, metadata=bounds(0))
    """Detections describe the image this many perception frames earlier."""

    def _check(self, key: str) -> None:
        if not self.min_visible_fraction < self.full_visible_fraction:
            raise self.error_type(f"{key}: need min_visible_fraction < full_visible_fraction, got "
                                  f"{self.min_visible_fraction} and {self.full_visible_fraction}")
        if not self.min_in_image_fraction < self.full_in_image_fraction:
            raise self.error_type(f"{key}: need min_in_image_fraction < full_in_image_fraction, got "
                                  f"{self.min_in_image_fraction} and {self.full_in_image_fraction}")
        share = self.lookalike_confusion
        if share / (1.0 - share) > self.confusion_mean_frames:
            raise self.error_type(f"{key}: a confusion share of {share} needs confusion_mean_frames >= "
                                  f"{share / (1.0 - share):.3g} (the channel's P(off -> on) would exceed 1)")


@dataclass(frozen=True)
class DepthNoiseParams(_Section):
    """Depth image errors of a structured-light sensor (see :mod:`.depth_noise`); zeros: exact depth."""

    noise_k: float = field(default=0.0, metadata=bounds(0.0))
    """k of sigma_z = k z^2 (1/m): std of per-pixel Gaussian depth noise at optical depth z."""
    edge_jump_fraction: float = field(default=0.05, metadata=bounds(0.0, lo_open=True))
    """A pixel is a depth edge when a 4-neighbour is nearer by more than this fraction of its depth."""
    edge_dropout: float = field(default=0.0, metadata=bounds(0.0, 1.0))
    """Probability that an edge pixel (the farther side of the jump) has no depth."""
    dark_dropout: float = field(default=0.0, metadata=bounds(0.0, 1.0))
    """Probability that a pixel of a ``surface = "dark"`` object has no depth."""
    shiny_dropout: float = field(default=0.0, metadata=bounds(0.0, 1.0))
    """Probability that a pixel of a ``surface = "shiny"`` object has no depth."""

    @property
    def exact(self) -> bool:
        """True when the depth image is the rendered one, untouched (no random draws)."""
        return self.noise_k == 0.0 and self.edge_dropout == 0.0 and self.dark_dropout == 0.0 and self.shiny_dropout == 0.0


@dataclass(frozen=True)
class OdometryNoiseParams(_Section):
    """Wheel odometry errors (see :mod:`.odometry`); zeros: the believed pose is the true one.

    Per physics step the measured body-frame displacement is the true one times (1 + scale
    error) plus Gaussian noise whose variance grows linearly with the distance and rotation of
    the step, so the integrated pose error's variance grows linearly with distance travelled.
    """

    translation_noise: float = field(default=0.0, metadata=bounds(0.0))
    """Std (m / sqrt(m)) of the position error per axis after 1 m of travel."""
    heading_noise_per_translation: float = field(default=0.0, metadata=bounds(0.0))
    """Std (rad / sqrt(m)) of the heading error after 1 m of travel."""
    heading_noise_per_rotation: float = field(default=0.0, metadata=bounds(0.0))
    """Std (rad / sqrt(rad)) of the heading error after 1 rad of rotation."""
    scale_error_std: float = field(default=0.0, metadata=bounds(0.0))
    """Std of the run's systematic translation scale error (wheel radius), drawn once per run."""
    rotation_scale_error_std: float = field(default=0.0, metadata=bounds(0.0))
    """Std of the run's systematic rotation scale error (wheel base), drawn once per run."""

    @property
    def exact(self) -> bool:
        return (self.translation_noise == 0.0 and self.heading_noise_per_translation == 0.0
                and self.heading_noise_per_rotation == 0.0 and self.scale_error_std == 0.0
                and self.rotation_scale_error_std == 0.0)


@dataclass(frozen=True)
class EncoderNoiseParams(_Section):
    """Head pan/tilt joint readings (see :mod:`.odometry`); zeros: the readings are the true angles.

    reading = quantise(true angle + offset + noise); the joint controller closes its loop on the
    reading, so with an offset b a head goal g is reached at the true angle g - b.
    """

    offset_std_rad: float = field(default=0.0, metadata=bounds(0.0))
    """Std (rad) of each joint's calibration offset, drawn once per run."""
    noise_std_rad: float = field(default=0.0, metadata=bounds(0.0))
    """Std (rad) of each reading's white noise."""
    resolution_rad: float = field(default=0.0, metadata=bounds(0.0))
    """Quantisation step (rad) of a reading; 0 = none."""

    @property
    def exact(self) -> bool:
        return self.offset_std_rad == 0.0 and self.noise_std_rad == 0.0 and self.resolution_rad == 0.0


_SECTIONS: dict[str, type] = {
    "camera": CameraSensing,
    "depth": DepthNoiseParams,
    "odometry": OdometryNoiseParams,
    "encoders": EncoderNoiseParams,
}


@dataclass(frozen=True)
class SensingParams:
    """One complete sensing profile.

    Attributes:
        profile: the named profile it is based on.
        camera: optics and depth range.
        detector: the ideal (filter's-model) or the realistic detector.
        depth: depth image noise and dropouts.
        odometry: base odometry drift.
        encoders: head joint readings.
    """

    profile: ProfileName
    camera: CameraSensing
    detector: IdealDetectorParams | RealisticDetectorParams
    depth: DepthNoiseParams
    odometry: OdometryNoiseParams
    encoders: EncoderNoiseParams

    def __post_init__(self) -> None:
        if self.profile not in PROFILE_NAMES:
            raise ValueError(f"sensing.profile: {self.profile!r} is not one of {list(PROFILE_NAMES)}")
        want = IdealDetectorParams if self.profile == "ideal" else RealisticDetectorParams
        if not isinstance(self.detector, want):
            raise ValueError(f"sensing.detector: the {self.profile!r} profile needs {want.__name__}, "
                             f"got {type(self.detector).__name__}")

    def with_overrides(self, overrides: Mapping[str, Mapping[str, Any]], *, key: str = "sensing") -> "SensingParams":
        """This profile with some parameters replaced, e.g. ``{"depth": {"noise_k": 0.002}}``.

        Raises:
            ValueError: ``"sensing.<section>.<name>: ..."`` for an unknown section or parameter,
                or a value of the wrong type or range.
        """
        changes: dict[str, Any] = {}
        for section, values in overrides.items():
            cls = type(self.detector) if section == "detector" else _SECTIONS.get(section)
            if cls is None:
                known = ", ".join(sorted([*_SECTIONS, "detector"]))
                raise ValueError(f"{key}.{section}: unknown section (known: {known})")
            current = getattr(self, section)
            changes[section] = from_mapping(cls, {**current.to_dict(), **dict(values)}, key=f"{key}.{section}", error=ValueError)
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The profile as nested plain values (the ``[sensing]`` layout, every parameter written out)."""
        names = ("camera", "detector", "depth", "odometry", "encoders")
        return {"profile": self.profile, **{name: getattr(self, name).to_dict() for name in names}}


# ---------------------------------------------------------------------------------------------
# The two profiles (values and sources: docs/sensing.md)

IDEAL = SensingParams(
    profile="ideal",
    camera=CameraSensing(),
    detector=IdealDetectorParams(),
    depth=DepthNoiseParams(),
    odometry=OdometryNoiseParams(),
    encoders=EncoderNoiseParams(),
)
"""The world the filter assumes; the simulator's behaviour before the sensing profiles."""

ENCODER_12BIT_STEP_RAD = 2.0 * math.pi / 4096
"""One count of a 12-bit absolute joint encoder (rad)."""

REALISTIC = SensingParams(
    profile="realistic",
    camera=CameraSensing(depth_min_m=0.5, depth_max_m=5.0, image_range_m=10.0),
    detector=RealisticDetectorParams(),
    depth=DepthNoiseParams(noise_k=0.0016, edge_jump_fraction=0.05, edge_dropout=0.5, dark_dropout=0.4, shiny_dropout=0.6),
    odometry=OdometryNoiseParams(translation_noise=0.02, heading_noise_per_translation=0.01, heading_noise_per_rotation=0.02,
                                 scale_error_std=0.01, rotation_scale_error_std=0.01),
    encoders=EncoderNoiseParams(offset_std_rad=0.005, noise_std_rad=0.001, resolution_rad=ENCODER_12BIT_STEP_RAD),
)
"""A detector, depth camera, odometry and head readings as on the robot (the default)."""

SENSING_PROFILES: dict[str, SensingParams] = {"ideal": IDEAL, "realistic": REALISTIC}


# ---------------------------------------------------------------------------------------------
# Scenario files and the simulator's argument


@dataclass(frozen=True)
class SensingSpec:
    """A scenario's ``[sensing]`` table: a profile name and per-parameter overrides.

    Attributes:
        profile: the named profile.
        overrides: section -> parameter -> value (already checked against the profile).
    """

    profile: ProfileName = "realistic"
    overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)

    def resolve(self) -> SensingParams:
        return SENSING_PROFILES[self.profile].with_overrides(self.overrides)

    @classmethod
    def from_table(cls, data: Mapping[str, Any], *, key: str = "sensing") -> "SensingSpec":
        """Parse ``{"profile": ..., "<section>": {...}, ...}``; raises ValueError naming the dotted key."""
        if not isinstance(data, Mapping):
            raise ValueError(f"{key}: expected a table, got {type(data).__name__}")
        profile = data.get("profile", PROFILE_NAMES[0])
        if profile not in PROFILE_NAMES:
            raise ValueError(f"{key}.profile: {profile!r} is not one of {list(PROFILE_NAMES)}")
        overrides: dict[str, dict[str, Any]] = {}
        for section, values in data.items():
            if section == "profile":
                continue
            if not isinstance(values, Mapping):
                raise ValueError(f"{key}.{section}: expected a table of parameters, got {values!r}")
            overrides[section] = dict(values)
        spec = cls(profile=profile, overrides=overrides)
        SENSING_PROFILES[profile].with_overrides(overrides, key=key)  # check now, at load time
        return spec


def resolve_sensing(sensing: "str | SensingParams | None", scenario_spec: SensingSpec | None = None) -> SensingParams:
    """The profile a simulator runs with.

    Args:
        sensing: the simulator's argument: None (the scenario's ``[sensing]``, else ``"realistic"``),
            a profile name (that profile; the scenario's overrides apply only if the scenario names
            the same profile), or a :class:`SensingParams` (used as it is).
        scenario_spec: the scenario's ``[sensing]`` table, if any.

    Raises:
        ValueError: an unknown profile name.
    """
    if isinstance(sensing, SensingParams):
        return sensing
    if sensing is None:
        return scenario_spec.resolve() if scenario_spec is not None else SENSING_PROFILES[PROFILE_NAMES[0]]
    if sensing not in SENSING_PROFILES:
        raise ValueError(f"sensing: {sensing!r} is not one of {list(PROFILE_NAMES)} (or a SensingParams)")
    if scenario_spec is not None and scenario_spec.profile == sensing:
        return scenario_spec.resolve()
    return SENSING_PROFILES[sensing]
