"""The simulated robot's settings (`SimConfig`, the named `SIM_PRESETS`, the drive's
`DriveConfig`), apart from the simulator itself so that configs can be built, saved and read
without loading pybullet."""

from __future__ import annotations

from dataclasses import dataclass, field

from wmnav_plan.interfaces import CameraSpec, RobotSpec

from .world.sensors import OdometryNoise, PoseFixConfig


@dataclass(frozen=True)
class DriveConfig:
    """Physical parameters of the drive (not part of RobotSpec: the stack never sees them)."""

    wheel_radius: float = 0.05
    """Driven wheel radius, metres."""
    wheel_base: float = 0.26
    """Distance between the two driven wheels' contact points (track), metres. The wheels
    (spheres) must stay inside the footprint, wheel_base / 2 + wheel_radius <= RobotSpec.radius:
    with 0.30 they reached 0.20 m from the axis, 2 cm past the 0.18 m disc that the planner, the
    nav grid and the episode starts assume, and touched furniture while turning in place."""
    caster_radius: float = 0.025
    """Caster sphere radius, metres."""
    caster_offset: float = 0.13
    """Casters' distance ahead of/behind the axle, metres."""
    rear_caster_gap: float = 0.003
    """Height of the rear caster above the floor when the robot stands level, metres. With
    the centre of mass ahead of the axle the robot rests on three points (two wheels and the
    front caster): four rigid contacts on a plane are statically indeterminate, and Bullet
    sometimes put the whole weight on the two casters, leaving the wheels spinning in place."""
    com_ahead: float = 0.02
    """Centre of mass of the body ahead of the wheel axle, metres (see rear_caster_gap)."""
    body_clearance: float = 0.06
    """Gap between the floor and the body cylinder's bottom, metres."""
    mass: float = 12.0
    """Body mass, kg (wheels 0.5 kg and casters 0.1 kg each come on top)."""
    max_wheel_torque: float = 5.0
    """Torque limit of each wheel motor, N m."""
    wheel_friction: float = 1.0
    """Lateral friction coefficient of the wheels."""


@dataclass(frozen=True)
class SimConfig:
    """Everything that defines a simulated robot; identical configs and commands give
    identical runs."""

    camera: CameraSpec = field(default_factory=CameraSpec)
    """Camera intrinsics, mounting and depth range."""
    robot: RobotSpec = field(default_factory=RobotSpec)
    """Footprint, limits and control period."""
    drive: DriveConfig = field(default_factory=DriveConfig)
    """Wheel/caster geometry and motor limits."""
    physics_hz: float = 120.0
    """Physics rate, steps per second. 120 Hz: at the robot's 0.5 m/s the drive, the contacts
    and the odometry are indistinguishable from 240 Hz in the tests, and physics is the largest
    cost of a decision step (issue 12; bench/step_cost.py, bench/sim_timing.py)."""
    renderer: str = "auto"
    """"auto", "tiny" or "egl" (see world.camera.RenderConfig)."""
    near: float = 0.1
    """Camera near plane, metres (see world.camera.RenderConfig)."""
    far: float = 50.0
    """Camera far plane, metres."""
    odometry: OdometryNoise = field(default_factory=OdometryNoise)
    """Wheel odometry errors."""
    pose_fix: PoseFixConfig = field(default_factory=PoseFixConfig)
    """Pose-fix rate and noise (rate 0 = no fixes)."""
    contact_release_s: float = 0.25
    """A contact with a body ends after this long without touching it, seconds."""
    seed: int = 0
    """Seed of the noise rng (numpy default_rng) and of the build colours."""

    def render_config(self):
        """The camera's world.camera.RenderConfig (imports pybullet)."""
        from .world.camera import RenderConfig

        return RenderConfig(renderer=self.renderer, near=self.near, far=self.far)



REALISTIC_ODOMETRY = OdometryNoise(rate_std=0.02, rate_std_frac=0.01, scale_bias=(0.005, -0.003),
                                   wheel_base_error=0.01)
"""Wheel odometry errors that drift about 1 m in 60 s of driving at 0.3 m/s with turns
(measured: 0.92-0.96 m over three seeds), in line with the prototype's ~1.2 m in 60 s."""

SIM_PRESETS: dict[str, SimConfig] = {
    "ideal": SimConfig(),
    "realistic": SimConfig(odometry=REALISTIC_ODOMETRY, pose_fix=PoseFixConfig(rate_hz=1.0)),
    "odometry_only": SimConfig(odometry=REALISTIC_ODOMETRY),
}
"""Named simulator configurations: "ideal" (perfect encoders, no fixes), "realistic" (noisy
biased odometry + 1 Hz pose fixes of 5 cm / 3 deg; the navigation default) and
"odometry_only" (the same odometry, no fixes)."""
