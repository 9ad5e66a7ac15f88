"""The interfaces between the navigation stack and a robot, in one place.

Frames and units, everywhere in the package:
- world: x-y horizontal, z up, metres; a heading/yaw is radians counter-clockwise from +x,
  wrapped to [-pi, pi).
- robot (base) frame: x forward, y left, z up, origin at the base centre on the floor.
- camera (image) frame: pixel (u, v) with u to the right and v down; depth is metres along
  the optical axis (z-depth, not ray length).

The stack sees a robot only through `Robot`; the simulator (`wmnav_sim`) implements it and
a real robot would implement the same. Nothing here gives ground truth: the pose a robot
reports is a noisy fix, and its motion is wheel odometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Protocol, runtime_checkable

import numpy as np

def wrap_angle(a: float) -> float:
    """Wrap an angle in radians to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class Pose2D:
    x: float
    """World x, metres."""
    y: float
    """World y, metres."""
    yaw: float
    """Heading, radians CCW from world +x."""

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.yaw], dtype=float)


@dataclass(frozen=True)
class CameraSpec:
    width: int = 640
    """Image width, pixels."""
    height: int = 480
    """Image height, pixels."""
    hfov_deg: float = 79.0
    """Horizontal field of view, degrees."""
    height_m: float = 0.88
    """Optical centre above the floor, metres."""
    pitch_deg: float = -14.0
    """Pitch of the optical axis, degrees; negative looks down."""
    min_depth: float = 0.5
    """Depth readings below this are clipped up to it, metres (Habitat convention)."""
    max_depth: float = 5.0
    """Depth readings beyond this (or with no surface) are clipped down to it, metres."""

    @property
    def fx(self) -> float:
        """Focal length in pixels (square pixels: fx = fy)."""
        return (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def vfov_deg(self) -> float:
        return math.degrees(2.0 * math.atan((self.height / 2.0) / self.fx))

    def out_of_view_below(self, z: float) -> float:
        """Horizontal range within which a point `z` metres above the floor is above the top
        of the image (a TV on a wall seen from close by), metres; 0 for points no higher than
        the camera, inf when the image's top edge does not look upward."""
        top = math.radians(self.pitch_deg + 0.5 * self.vfov_deg)
        if z <= self.height_m:
            return 0.0
        return (z - self.height_m) / math.tan(top) if top > 0 else math.inf

    def scaled(self, scale: int) -> CameraSpec:
        """The same camera at 1/`scale` of the resolution in each axis (same field of view and
        pose): pixel (u, v) of the scaled image is the centre of the full image's
        `scale` x `scale` block (scale*u .. scale*u + scale - 1, same for v); the width and
        height must be multiples of `scale`. Raises ValueError otherwise."""
        if (isinstance(scale, bool) or not isinstance(scale, (int, np.integer)) or scale < 1
                or self.width % scale or self.height % scale):
            raise ValueError(f"scale must be a positive integer dividing {self.width}x{self.height}, got {scale!r}")
        k = int(scale)
        return self if k == 1 else replace(self, width=self.width // k, height=self.height // k)

    @property
    def cx(self) -> float:
        return (self.width - 1) / 2.0

    @property
    def cy(self) -> float:
        return (self.height - 1) / 2.0


@dataclass(frozen=True)
class SemanticLabel:
    """What a semantic label id stands for (simulation only; a real robot may give none)."""

    kind: str
    """"object", "floor", "wall", "ceiling", "door" or "robot"."""
    category: str | None = None
    """Object category (goal or distractor name) for kind "object"."""
    instance: str | None = None
    """Object instance id for kind "object"."""
    room_type: str | None = None
    """Room type for "floor" and "wall" pixels (and objects, when known)."""


@dataclass
class CameraView:
    rgb: np.ndarray
    """uint8 (H, W, 3) RGB image."""
    depth: np.ndarray
    """float32 (H, W) z-depth, metres, clipped to [min_depth, max_depth]."""
    yaw_offset: float
    """Heading of this view relative to the robot's heading at capture, radians CCW."""
    spec: CameraSpec
    semantic: np.ndarray | None = None
    """int32 (H, W) label ids, keys of `labels`; 0 = nothing (background)."""
    labels: dict[int, SemanticLabel] = field(default_factory=dict)
    """Meaning of each label id present in `semantic`."""

    def downscaled(self, scale: int) -> CameraView:
        """This view at `spec.scaled(scale)`, for a camera that cannot capture smaller: each
        image keeps one pixel per `scale` x `scale` block (the block's pixel at offset
        scale // 2 in each axis: its centre for odd scale, half a full pixel off it for even
        scale); depth and labels are sampled, not averaged, so no depth is invented between
        two surfaces. The view itself when scale is 1."""
        spec = self.spec.scaled(scale)
        if spec is self.spec:
            return self
        k, o = int(scale), int(scale) // 2

        def sub(a: np.ndarray) -> np.ndarray:
            return np.ascontiguousarray(a[o::k, o::k])  # exactly spec's size: k divides both

        sem = None if self.semantic is None else sub(self.semantic)
        present = set() if sem is None else set(np.unique(sem).tolist())
        labels = {i: lab for i, lab in self.labels.items() if sem is None or i in present}
        return CameraView(sub(self.rgb), sub(self.depth), self.yaw_offset, spec, sem, labels)


@dataclass
class Panorama:
    views: tuple[CameraView, ...]
    """One view per entry of vocabulary.PANORAMA_HEADINGS_DEG, in that order."""
    stamp: float
    """Robot clock time at capture, seconds."""


@dataclass(frozen=True)
class VelocityCommand:
    v: float
    """Forward speed, m/s (robot x)."""
    omega: float
    """Turn rate, rad/s (CCW positive)."""


@dataclass(frozen=True)
class Odometry:
    """Wheel odometry over one control period."""

    dt: float
    """Length of the period, seconds."""
    delta: tuple[float, float, float]
    """Measured motion (dx, dy, dyaw) in the robot frame at the start of the period,
    metres/radians."""
    v: float
    """Measured forward speed, m/s."""
    omega: float
    """Measured turn rate, rad/s."""


@dataclass(frozen=True)
class PoseFix:
    """An absolute pose measurement (e.g. localisation against a map), with its noise."""

    pose: Pose2D
    std_xy: float
    """Standard deviation of x and y, metres."""
    std_yaw: float
    """Standard deviation of the heading, radians."""


@dataclass(frozen=True)
class RobotSpec:
    radius: float = 0.18
    """Footprint radius, metres."""
    height: float = 0.88
    """Height of the body (and camera), metres."""
    v_max: float = 0.5
    """Speed limit, m/s (forward and backward)."""
    omega_max: float = 1.5
    """Turn-rate limit, rad/s."""
    accel_max: float = 1.0
    """Linear acceleration limit applied to commands, m/s^2."""
    alpha_max: float = 3.0
    """Angular acceleration limit applied to commands, rad/s^2."""
    control_dt: float = 0.1
    """Control period: each `step` applies one command for this long, seconds."""


@dataclass(frozen=True)
class StepResult:
    time: float
    """Robot clock after the step, seconds."""
    odometry: Odometry
    pose_fix: PoseFix | None
    """A pose measurement, when one arrived during the step."""
    contacts: int
    """New contacts with walls or furniture that began during this step."""


class RobotInterrupted(RuntimeError):
    """A robot's motion was cut short from outside the stack (a link drop, frozen odometry,
    an emergency stop) and the robot is stopped; the stack ends the current action with the
    reason "interrupted" and the agent goes on."""


@runtime_checkable
class Robot(Protocol):
    """A wheeled robot with a camera, as the navigation stack sees it."""

    spec: RobotSpec
    camera: CameraSpec

    def step(self, cmd: VelocityCommand) -> StepResult:
        """Apply (v, omega), clipped to the limits, for one control period. May raise
        RobotInterrupted (a real-time robot whose motion was cut short)."""
        ...

    def capture(self, yaw_offset: float = 0.0, scale: int = 1) -> CameraView:
        """One RGB-D view at `yaw_offset` radians from the current heading, at
        `camera.scaled(scale)` (a consumer that needs fewer pixels, like the map's look-ahead
        while driving, asks for them; a camera that cannot capture smaller returns its full
        view's `downscaled(scale)`)."""
        ...

    def capture_panorama(self) -> Panorama:
        """The six views at vocabulary.PANORAMA_HEADINGS_DEG from the current heading."""
        ...


# -- vision-language models ---------------------------------------------------------------
@dataclass(frozen=True)
class Marker:
    """A numbered action marker drawn on an image (see policy.proposer)."""

    number: int
    """The number printed in the marker's circle (1..n, left to right)."""
    u: float
    """Pixel column of the marker's centre (the ray's end point)."""
    v: float
    """Pixel row of the marker's centre."""


@dataclass
class VLMImage:
    """One image of a VLM request. A real VLM receives `rgb` only; the offline VLM may also
    read the semantic labels (what a recogniser would see in the picture) and the markers
    drawn on it — never depth, poses or maps."""

    rgb: np.ndarray
    """uint8 (H, W, 3) RGB, exactly as sent (markers and labels already drawn on it)."""
    semantic: np.ndarray | None = None
    """int32 (H, W) label ids aligned with rgb (simulation only)."""
    labels: dict[int, SemanticLabel] = field(default_factory=dict)
    """Meaning of the ids in `semantic`."""
    markers: tuple[Marker, ...] = ()
    """Markers drawn on the image."""
    caption: str = ""
    """A short name for logs ("mosaic", "direction 90", ...)."""


@dataclass
class VLMRequest:
    task: str
    """"predict", "plan", "explore_action", "goal_action" or "stop" (for logging, caching,
    per-task fallbacks)."""
    prompt: str
    """The rendered prompt text."""
    images: list[VLMImage] = field(default_factory=list)
    schema: dict | None = None
    """JSON schema the reply should follow (for backends with structured output)."""
    max_tokens: int = 500
    temperature: float = 0.0


@dataclass
class VLMReply:
    text: str
    """The raw reply text (parsed separately, by wmnav_plan.vlm.parsing)."""
    tokens_in: int = 0
    tokens_out: int = 0
    latency_s: float = 0.0
    model: str = ""


@runtime_checkable
class VLM(Protocol):
    """A vision-language model backend."""

    name: str

    def complete(self, request: VLMRequest) -> VLMReply:
        """Answer one request. Raises `VLMError` (wmnav_plan.vlm.errors) when no reply could
        be had; a reply that cannot be parsed is not an error here."""
        ...


@runtime_checkable
class Agent(Protocol):
    """An ObjectNav policy: one decision step at a time on a `policy.stack.NavStack`."""

    name: str

    def reset(self, goal_category: str, stack) -> None:
        """Start an episode towards `goal_category` on `stack` (robot, EKF, map, executor)."""
        ...

    def step(self):
        """Observe, decide, execute one action; returns a `policy.records.StepRecord` whose
        `stop` ends the episode."""
        ...
