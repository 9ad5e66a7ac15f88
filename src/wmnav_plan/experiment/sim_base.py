"""The simulated base for the deployment link: a wmnav_sim SimEnv driven in short real-time
periods, implementing wmnav_plan.deploy.base_server.BaseHardware (the loop paces it to the
wall clock). The env is passed in; wmnav_sim is imported only when a base is built.

Its odometry is the SimEnv's noisy wheel odometry, integrated into a cumulative pose in the
odometry frame (origin = where the base started). It offers the episode it was started with
(house JSON, start, goal, d0) and the true pose, both for the brain's metrics only.
"""

from __future__ import annotations

import math
from typing import Any

from wmnav_plan.deploy.base_server import OdometryState
from wmnav_plan.interfaces import CameraView, Pose2D, PoseFix, VelocityCommand, wrap_angle

FAULTS = ("freeze_odometry",)

WHEEL_STOPPED_RAD_S = 0.05
"""Wheel rates below this count as stopped, rad/s (2.5 mm/s at the rim)."""


class SimBase:
    def __init__(self, env, house, start: tuple[float, float, float], goal_category: str = "",
                 seed: int = 0, episode_id: str = "0", scene_id: str = "",
                 geodesic_distance: float | None = None) -> None:
        from wmnav_sim.house.io import house_to_dict

        self.env = env
        """An open wmnav_sim.env.SimEnv."""
        self.spec = env.spec
        self.camera = env.camera
        first = env.reset(house, start, seed=seed)
        self._fix: PoseFix | None = first.pose_fix
        self._pose = (0.0, 0.0, 0.0)
        self._v = self._omega = 0.0
        self._seq = 0
        self._odom_t = 0.0
        self._frozen_until = -1.0
        self._carry = 0.0
        """Physics steps owed to the wall clock: a period need not be a whole number of them."""
        self._episode = {"house": house_to_dict(house), "start": [float(a) for a in start],
                         "goal_category": goal_category, "episode_id": episode_id, "scene_id": scene_id,
                         "geodesic_distance": geodesic_distance, "house_id": house.id}

    @property
    def time(self) -> float:
        return self.env.time

    def advance(self, v: float, omega: float, dt: float) -> None:
        owed = self._carry + dt * self.env.config.physics_hz
        n = max(1, math.floor(owed + 1e-9))
        self._carry = owed - n
        res = self.env.advance(VelocityCommand(v, omega), n)
        if res.pose_fix is not None:
            self._fix = res.pose_fix
        if self.env.time < self._frozen_until:
            return  # encoders frozen: the reading does not change
        dx, dy, dyaw = res.odometry.delta
        x, y, yaw = self._pose
        c, s = math.cos(yaw), math.sin(yaw)
        self._pose = (x + c * dx - s * dy, y + s * dx + c * dy, wrap_angle(yaw + dyaw))
        self._v, self._omega = res.odometry.v, res.odometry.omega
        self._seq += 1
        self._odom_t = res.time

    def brake(self) -> None:
        self.env.brake()

    def wheels_stopped(self) -> bool:
        return all(abs(r) < WHEEL_STOPPED_RAD_S for r in self.env.wheel_rates())

    def odometry(self) -> OdometryState:
        return OdometryState(self._odom_t, self._pose, self._v, self._omega, self._seq)

    def poll_fix(self) -> PoseFix | None:
        fix, self._fix = self._fix, None
        return fix

    @property
    def contacts(self) -> int:
        return self.env.contact_count

    def capture(self, yaw_offset: float, scale: int = 1) -> CameraView:
        return self.env.capture(yaw_offset, scale)

    def truth(self) -> Pose2D:
        return self.env.ground_truth_pose()

    def episode(self) -> dict[str, Any]:
        return self._episode

    def fault(self, name: str, seconds: float) -> bool:
        if name == "freeze_odometry" and 0 < seconds <= 600:
            self._frozen_until = self.env.time + seconds
            return True
        return False

    def close(self) -> None:
        self.env.close()
