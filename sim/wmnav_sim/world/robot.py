"""A differential-drive robot in pybullet: a cylinder body, two driven wheels, two casters.

Frames: the base frame sits on the robot's vertical axis at wheel-axle height, x forward,
y left, z up. The 2-D pose (x, y, yaw) is the base frame's, in world metres/radians.

The body is a cylinder of the robot's radius up to its full height (body, mast and camera
head in one collision envelope, so anything the camera height could hit is hit). Two wheels
on the y axis are revolute joints driven by VELOCITY_CONTROL with a torque limit. Their
collision shape is a sphere of the wheel radius: Bullet's cylinder-on-box contact point
wanders across the tread (a 1.8 cm offset measured), which made the robot drift ~1.5 cm
while turning in place; a sphere touches the floor at exactly one point under the axle
(drift < 0.2 mm). Two
sphere casters (front and back) are fixed links with zero friction, which behaves like a
free castor on a flat floor. All links carry only a 10-micron visual sphere inside the
robot: pybullet has no per-camera body exclusion, TinyRenderer hides alpha-0 shapes but the
EGL renderer still writes them into the segmentation mask, so an invisible robot is the one
way its own camera never sees it in either renderer.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as p

from wmnav_plan.interfaces import Pose2D, RobotSpec, VelocityCommand, wrap_angle

from ..config import DriveConfig


def clip_command(cmd: VelocityCommand, prev: tuple[float, float], spec: RobotSpec,
                 dt: float | None = None) -> tuple[float, float]:
    """Clip (v, omega) to the speed/turn-rate limits and to what the acceleration limits allow
    over dt seconds (default: one control period) from the previous clipped command `prev`.
    m/s, rad/s."""
    v, w = float(cmd.v), float(cmd.omega)
    if not (math.isfinite(v) and math.isfinite(w)):
        raise ValueError(f"velocity command must be finite, got v={cmd.v!r}, omega={cmd.omega!r}")
    dt = spec.control_dt if dt is None else dt
    dv, dw = spec.accel_max * dt, spec.alpha_max * dt
    v = min(max(v, prev[0] - dv), prev[0] + dv)
    w = min(max(w, prev[1] - dw), prev[1] + dw)
    return min(max(v, -spec.v_max), spec.v_max), min(max(w, -spec.omega_max), spec.omega_max)


class DiffDriveRobot:
    """The robot body in one pybullet client."""

    LEFT, RIGHT = 0, 1
    """Joint indices of the driven wheels."""

    def __init__(self, client: int, spec: RobotSpec, drive: DriveConfig | None = None) -> None:
        self.client = client
        self.spec = spec
        self.drive = drive or DriveConfig()
        reach = self.drive.wheel_base / 2.0 + self.drive.wheel_radius
        if reach > spec.radius + 1e-9:
            raise ValueError(f"wheels reach {reach:.3f} m from the axis, beyond the robot radius {spec.radius} m")
        self.body = self._create()

    # -- construction --------------------------------------------------------------------
    def _create(self) -> int:
        c, d, s = self.client, self.drive, self.spec
        r = d.wheel_radius
        hidden = p.createVisualShape(p.GEOM_SPHERE, radius=1e-5, rgbaColor=[0, 0, 0, 0], physicsClientId=c)
        body_len = s.height - d.body_clearance
        body_col = p.createCollisionShape(p.GEOM_CYLINDER, radius=s.radius, height=body_len,
                                          collisionFramePosition=[0, 0, d.body_clearance + body_len / 2 - r],
                                          physicsClientId=c)
        wheel_col = p.createCollisionShape(p.GEOM_SPHERE, radius=r, physicsClientId=c)
        caster_col = p.createCollisionShape(p.GEOM_SPHERE, radius=d.caster_radius, physicsClientId=c)
        zc = d.caster_radius - r
        body = p.createMultiBody(
            baseMass=d.mass, baseCollisionShapeIndex=body_col, baseVisualShapeIndex=hidden,
            basePosition=[0, 0, r], baseInertialFramePosition=[d.com_ahead, 0, 0],
            linkMasses=[0.5, 0.5, 0.1, 0.1],
            linkCollisionShapeIndices=[wheel_col, wheel_col, caster_col, caster_col],
            linkVisualShapeIndices=[hidden] * 4,
            linkPositions=[[0, d.wheel_base / 2, 0], [0, -d.wheel_base / 2, 0], [d.caster_offset, 0, zc],
                           [-d.caster_offset, 0, zc + d.rear_caster_gap]],
            linkOrientations=[[0, 0, 0, 1]] * 4,
            linkInertialFramePositions=[[0, 0, 0]] * 4,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 4,
            linkParentIndices=[0] * 4,
            linkJointTypes=[p.JOINT_REVOLUTE, p.JOINT_REVOLUTE, p.JOINT_FIXED, p.JOINT_FIXED],
            linkJointAxis=[[0, 1, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1]],
            physicsClientId=c,
        )
        if body < 0:
            raise RuntimeError("pybullet could not create the robot body")
        p.changeDynamics(body, -1, linearDamping=0.0, angularDamping=0.0, physicsClientId=c)
        for j in (self.LEFT, self.RIGHT):
            p.changeDynamics(body, j, lateralFriction=d.wheel_friction, rollingFriction=0.0, spinningFriction=0.0,
                             jointDamping=0.0, physicsClientId=c)
        for j in (2, 3):
            p.changeDynamics(body, j, lateralFriction=0.0, rollingFriction=0.0, spinningFriction=0.0,
                             physicsClientId=c)
        return body

    # -- state ---------------------------------------------------------------------------
    def reset(self, pose: Pose2D) -> None:
        """Place the robot at rest at `pose` (wheels on the floor, motors stopped)."""
        c = self.client
        q = p.getQuaternionFromEuler([0, 0, pose.yaw])
        # pybullet places (and reports) the base by its centre of mass, com_ahead of the axle
        a = self.drive.com_ahead
        p.resetBasePositionAndOrientation(self.body, [pose.x + a * math.cos(pose.yaw), pose.y + a * math.sin(pose.yaw),
                                                      self.drive.wheel_radius], q, physicsClientId=c)
        p.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0], physicsClientId=c)
        for j in (self.LEFT, self.RIGHT):
            p.resetJointState(self.body, j, 0.0, 0.0, physicsClientId=c)
        self.set_wheel_rates(0.0, 0.0)

    def pose(self) -> Pose2D:
        """Ground-truth 2-D pose of the base (the wheel axle's centre), world metres/radians."""
        pos, q = p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        yaw = float(p.getEulerFromQuaternion(q)[2])
        a = self.drive.com_ahead  # pybullet reports the centre of mass
        return Pose2D(float(pos[0]) - a * math.cos(yaw), float(pos[1]) - a * math.sin(yaw), wrap_angle(yaw))

    def velocity(self) -> tuple[float, float]:
        """Ground-truth forward speed (m/s, base x) and yaw rate (rad/s)."""
        lin, ang = p.getBaseVelocity(self.body, physicsClientId=self.client)
        yaw = self.pose().yaw
        return float(lin[0] * math.cos(yaw) + lin[1] * math.sin(yaw)), float(ang[2])

    def wheel_velocities(self) -> np.ndarray:
        """Joint rates (left, right) of the driven wheels, rad/s."""
        st = p.getJointStates(self.body, [self.LEFT, self.RIGHT], physicsClientId=self.client)
        return np.array([st[0][1], st[1][1]], dtype=float)

    def wheel_angles(self) -> np.ndarray:
        """Joint angles (left, right) of the driven wheels, radians (unwrapped)."""
        st = p.getJointStates(self.body, [self.LEFT, self.RIGHT], physicsClientId=self.client)
        return np.array([st[0][0], st[1][0]], dtype=float)

    # -- actuation -----------------------------------------------------------------------
    def wheel_rates_for(self, v: float, omega: float) -> tuple[float, float]:
        """Wheel angular rates (left, right), rad/s, for body speed v (m/s) and turn rate omega
        (rad/s)."""
        d = self.drive
        return (v - omega * d.wheel_base / 2.0) / d.wheel_radius, (v + omega * d.wheel_base / 2.0) / d.wheel_radius

    def set_wheel_rates(self, left: float, right: float) -> None:
        """Velocity targets of the wheel motors, rad/s."""
        p.setJointMotorControlArray(self.body, [self.LEFT, self.RIGHT], p.VELOCITY_CONTROL,
                                    targetVelocities=[left, right], forces=[self.drive.max_wheel_torque] * 2,
                                    physicsClientId=self.client)
