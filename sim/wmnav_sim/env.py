"""The simulated robot environment: a House in pybullet, a differential-drive robot with an
RGB-D + semantic camera, wheel odometry and optional pose fixes. Implements
wmnav_plan.interfaces.Robot, plus reset / ground truth / contacts for episodes and metrics.

Time: the sim clock starts at 0 at every reset and advances by round(control_dt *
physics_hz) physics steps of 1/physics_hz seconds per `step`. Rendering takes no sim time.

Each env owns one pybullet DIRECT client (never the default client), so several envs can
coexist in a process; with the "egl" renderer only one env may be open at a time (a second
EGL plugin in the same process breaks the first one's rendering), which is checked. The
default renderer "auto" takes EGL when it loads and no other env of the process holds it,
else TinyRenderer (`SimEnv.renderer` tells which); depth and labels agree between the two.
"""

from __future__ import annotations

import logging
import math
import tempfile
import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pybullet as p
from shapely.geometry import Point, Polygon

from wmnav_plan.interfaces import (
    CameraSpec, CameraView, Odometry, Panorama, Pose2D, RobotSpec, SemanticLabel, StepResult,
    VelocityCommand, wrap_angle,
)
from wmnav_plan.vocabulary import PANORAMA_HEADINGS_DEG

from .config import REALISTIC_ODOMETRY, SIM_PRESETS, SimConfig
from .house.model import House, HouseError
from .world.builder import BuiltWorld, build_house
from .world.camera import Camera, load_egl_plugin, unload_egl_plugin
from .world.contacts import ContactEvent, ContactTracker
from .world.robot import DiffDriveRobot, clip_command
from .world.sensors import PoseFixSource, WheelOdometry

log = logging.getLogger(__name__)


class SimEnv:
    """A pybullet world + robot implementing interfaces.Robot. Call `reset(house)` first."""

    _egl_open = 0
    """Number of open envs using the EGL plugin in this process (at most one works)."""
    _egl_error: str | None = None
    """Why the EGL plugin failed to load in this process ("auto" then stops trying)."""
    _egl_lock = threading.Lock()

    def __init__(self, config: SimConfig | None = None) -> None:
        self.config = config or SimConfig()
        c = self.config
        if c.physics_hz <= 0:
            raise ValueError(f"physics_hz must be positive, got {c.physics_hz}")
        self.render_config = c.render_config()
        self.spec: RobotSpec = c.robot
        self.camera: CameraSpec = c.camera
        self.substeps = max(1, round(c.robot.control_dt * c.physics_hz))
        self.odometry_model = WheelOdometry(c.odometry, c.drive.wheel_radius, c.drive.wheel_base)
        self.pose_fixes = PoseFixSource(c.pose_fix)
        self.rng = np.random.default_rng(c.seed)
        self._mesh_root = tempfile.TemporaryDirectory(prefix="wmnav_sim_")
        self._builds = 0
        self._client: int | None = None
        self._egl_plugin: int | None = None
        self.world: BuiltWorld | None = None
        self.robot: DiffDriveRobot | None = None
        self._cam: Camera | None = None
        self._tracker: ContactTracker | None = None
        self._house: House | None = None
        self._rooms: list[Polygon] = []
        self._steps = 0
        self._cmd = (0.0, 0.0)
        self._closed = False
        self.renderer: str = "tiny" if self.render_config.renderer == "tiny" else ""
        """The renderer in use: "tiny" or "egl" ("" until the first client of an "auto" or
        "egl" env exists)."""

    # -- lifecycle ------------------------------------------------------------------------
    def _new_client(self) -> int:
        self._drop_client()
        want = self.render_config.renderer
        with SimEnv._egl_lock:
            if want == "egl" and SimEnv._egl_open > 0:
                raise RuntimeError("another SimEnv with the EGL renderer is open in this process; close it first "
                                   "(pybullet's EGL plugin supports one client per process)")
            client = p.connect(p.DIRECT)
            if client < 0:
                raise RuntimeError("could not start a pybullet DIRECT client")
            self._client = client
            egl = want == "egl" or (want == "auto" and SimEnv._egl_open == 0 and SimEnv._egl_error is None)
            if egl:
                try:
                    self._egl_plugin = load_egl_plugin(client)
                except RuntimeError as e:
                    if want == "egl":
                        p.disconnect(client)
                        self._client = None
                        raise
                    SimEnv._egl_error = str(e)
                    log.warning("EGL renderer unavailable (%s): rendering with TinyRenderer", e)
                    egl = False
                else:
                    SimEnv._egl_open += 1
            elif want == "auto":
                log.debug("EGL renderer held by another env of this process: this one uses TinyRenderer")
            self.renderer = "egl" if egl else "tiny"
        p.setGravity(0, 0, -9.81, physicsClientId=client)
        p.setTimeStep(1.0 / self.config.physics_hz, physicsClientId=client)
        return client

    def _drop_client(self) -> None:
        if self._client is None:
            return
        with SimEnv._egl_lock:
            if self._egl_plugin is not None:
                unload_egl_plugin(self._client, self._egl_plugin)
                self._egl_plugin = None
                SimEnv._egl_open -= 1
            p.disconnect(self._client)
        self._client = None
        self.world = self.robot = self._cam = self._tracker = None
        self._house = None

    def close(self) -> None:
        """Disconnect the pybullet client and delete the floor meshes. Idempotent."""
        if self._closed:
            return
        self._drop_client()
        self._mesh_root.cleanup()
        self._closed = True

    def __enter__(self) -> SimEnv:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:  # best effort; close() is the contract
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass

    # -- reset ----------------------------------------------------------------------------
    def _build(self, house: House) -> None:
        client = self._new_client()
        self._builds += 1
        mesh_dir = Path(self._mesh_root.name) / f"build_{self._builds:04d}"
        mesh_dir.mkdir()
        self.world = build_house(house, client, mesh_dir, seed=self.config.seed)
        self.robot = DiffDriveRobot(client, self.config.robot, self.config.drive)
        self.world.labels[self.robot.body] = SemanticLabel("robot")
        self._cam = Camera(client, self.config.camera, replace(self.render_config, renderer=self.renderer),
                           self.world.labels)
        self._tracker = ContactTracker(client, self.robot.body, self.world.obstacles, self.world.labels,
                                       release_s=self.config.contact_release_s)
        self._house = house
        self._rooms = [Polygon(r.polygon) for r in house.rooms]

    def reset(self, house: House, start: tuple[float, float, float] | None = None,
              seed: int | None = None) -> StepResult:
        """Put the robot at rest at `start` (x, y, yaw; default house.start) in `house`,
        clock 0. The same house (equal) is not rebuilt; another one is. `seed` reseeds the
        noise rng (None continues it). Returns the initial reading (zero odometry, a pose fix
        if fixes are on). Raises HouseError for a start outside the house or in collision."""
        if self._closed:
            raise RuntimeError("SimEnv is closed")
        if self._house is None or not (house is self._house or house == self._house):
            self._build(house)
        assert self.robot is not None and self._tracker is not None
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        sx, sy, syaw = house.start if start is None else start
        if not all(math.isfinite(float(a)) for a in (sx, sy, syaw)):
            raise ValueError(f"start pose must be finite, got {(sx, sy, syaw)!r}")
        pose = Pose2D(float(sx), float(sy), wrap_angle(float(syaw)))
        if not any(r.covers(Point(pose.x, pose.y)) for r in self._rooms):
            raise HouseError(f"house {house.id}: start ({pose.x:.2f}, {pose.y:.2f}) is outside every room")
        self.robot.reset(pose)
        hit = self._colliding()
        if hit:
            raise HouseError(f"house {house.id}: start ({pose.x:.2f}, {pose.y:.2f}) puts the robot in collision "
                             f"with {', '.join(hit)}")
        self._steps = 0
        self._cmd = (0.0, 0.0)
        self._tracker.reset()
        self.pose_fixes.reset(0.0)
        fix = self.pose_fixes.poll(0.0, pose, self.rng)
        return StepResult(0.0, Odometry(0.0, (0.0, 0.0, 0.0), 0.0, 0.0), fix, 0)

    def _colliding(self) -> list[str]:
        """Names of obstacles the robot overlaps at its current pose."""
        assert self.robot is not None and self.world is not None
        c, body = self._client, self.robot.body
        lo, hi = p.getAABB(body, -1, physicsClientId=c)
        near = p.getOverlappingObjects(lo, hi, physicsClientId=c) or []
        names = {v: k for k, v in {**self.world.walls, **self.world.objects}.items()}
        out = []
        for b in sorted({o[0] for o in near} & self.world.obstacles):
            if any(pt[8] < 0.0 for pt in p.getClosestPoints(body, b, 0.0, physicsClientId=c)):
                out.append(names[b])
        return out

    # -- Robot protocol -------------------------------------------------------------------
    def _require(self) -> tuple[DiffDriveRobot, ContactTracker, Camera]:
        if self.robot is None or self._tracker is None or self._cam is None:
            raise RuntimeError("SimEnv.reset(house) must be called first")
        return self.robot, self._tracker, self._cam

    def step(self, cmd: VelocityCommand) -> StepResult:
        """Apply (v, omega) clipped to the speed, turn-rate and acceleration limits for one
        control period. The wheel targets ramp linearly from the previous command to the new
        one over the period's physics steps."""
        return self.advance(cmd, self.substeps)

    def advance(self, cmd: VelocityCommand, substeps: int) -> StepResult:
        """`step` over `substeps` physics steps instead of one control period (the real-time
        base runs shorter periods); the acceleration limits apply over that time."""
        robot, tracker, _ = self._require()
        n, dt_phys = max(1, int(substeps)), 1.0 / self.config.physics_hz
        v, w = clip_command(cmd, self._cmd, self.spec, None if n == self.substeps else n * dt_phys)
        l0, r0 = robot.wheel_rates_for(*self._cmd)
        l1, r1 = robot.wheel_rates_for(v, w)
        angles = np.empty((n + 1, 2))
        angles[0] = robot.wheel_angles()
        new_contacts = 0
        for k in range(1, n + 1):
            a = k / n
            robot.set_wheel_rates(l0 + (l1 - l0) * a, r0 + (r1 - r0) * a)
            p.stepSimulation(physicsClientId=self._client)
            self._steps += 1
            angles[k] = robot.wheel_angles()
            new_contacts += tracker.update(self._steps * dt_phys)
        self._cmd = (v, w)
        t = self.time
        odo = self.odometry_model.measure(np.diff(angles, axis=0), n * dt_phys, self.rng)
        fix = self.pose_fixes.poll(t, robot.pose(), self.rng)
        return StepResult(t, odo, fix, new_contacts)

    def brake(self) -> None:
        """Wheel targets to zero at once, bypassing the acceleration ramp (a watchdog stop)."""
        robot, _, _ = self._require()
        self._cmd = (0.0, 0.0)
        robot.set_wheel_rates(0.0, 0.0)

    def wheel_rates(self) -> tuple[float, float]:
        """Measured (true) wheel joint rates (left, right), rad/s."""
        left, right = self._require()[0].wheel_velocities()
        return float(left), float(right)

    def capture(self, yaw_offset: float = 0.0, scale: int = 1) -> CameraView:
        """One RGB-D + semantic view at yaw_offset radians (CCW) from the current heading,
        rendered at `camera.scaled(scale)`."""
        robot, _, cam = self._require()
        pose = robot.pose()
        return cam.render(pose.x, pose.y, pose.yaw, yaw_offset, scale)

    def capture_panorama(self) -> Panorama:
        """The six views at PANORAMA_HEADINGS_DEG from the current heading, rendered as a
        six-camera rig from the current pose.

        Why a rig and not a spin: in simulation it costs no sim time, adds no odometry drift
        and no contacts while turning, and it is exactly what the VLM method assumes (six
        views from one point). A real single-camera robot would implement this same method as
        a 360-degree spin in place, capturing at each heading."""
        robot, _, cam = self._require()
        pose = robot.pose()
        views = tuple(cam.render(pose.x, pose.y, pose.yaw, math.radians(h)) for h in PANORAMA_HEADINGS_DEG)
        return Panorama(views, self.time)

    # -- ground truth and bookkeeping --------------------------------------------------------
    def ground_truth_pose(self) -> Pose2D:
        """The robot's true pose (for metrics only; the stack must not use it)."""
        return self._require()[0].pose()

    @property
    def time(self) -> float:
        """Sim clock since reset, seconds."""
        return self._steps / self.config.physics_hz

    @property
    def contacts(self) -> list[ContactEvent]:
        """Contact events since reset, in order."""
        return list(self._tracker.events) if self._tracker else []

    @property
    def contact_count(self) -> int:
        return len(self._tracker.events) if self._tracker else 0

    @property
    def house(self) -> House | None:
        return self._house

    @property
    def client(self) -> int:
        """The pybullet physicsClientId (for tests and tools)."""
        if self._client is None:
            raise RuntimeError("no world built yet")
        return self._client

    @property
    def last_command(self) -> tuple[float, float]:
        """The last (v, omega) actually applied after clipping, m/s and rad/s."""
        return self._cmd
