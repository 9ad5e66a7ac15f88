"""Planar pose EKF: wheel odometry for prediction, absolute pose fixes for correction.

State (x, y, yaw) in the world frame (metres, radians CCW from +x, yaw wrapped to [-pi, pi)).
The filter core is filterpy's ExtendedKalmanFilter with our own motion model: the odometry
delta (dx, dy, dyaw), given in the robot frame at the start of the period, is composed with
the current pose. Process noise grows with the distance travelled, the angle turned and
(a small floor) with time, as random walks: variances are proportional to each, so the
accumulated uncertainty does not depend on the control period.

Fixes (interfaces.PoseFix) are checked with a chi-square gate on the squared Mahalanobis
distance of the innovation (3 dof) before they are used; gated fixes are counted. A gated fix
widens the covariance by its innovation, so that a next fix agreeing with it is taken: wheels
that slipped in a collision (odometry cannot see it) cost one fix period, while an outlier
costs one fix's worth of confidence. When many consecutive fixes are gated out all the same,
the filter is most likely lost rather than the fixes wrong, so it is re-initialised from the
fix (configurable).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from wmnav_plan.interfaces import Odometry, Pose2D, PoseFix, wrap_angle

log = logging.getLogger(__name__)

CHI2_3DOF_P99 = 11.345
"""Chi-square quantile for 3 degrees of freedom at p = 0.99."""


@dataclass(frozen=True)
class EKFConfig:
    initial_std_xy: float = 0.10
    """Default std of x and y at reset when none is given, metres."""
    initial_std_yaw: float = math.radians(5.0)
    """Default std of the heading at reset when none is given, radians."""
    trans_noise: float = 0.05
    """Translation random walk per metre travelled, m/sqrt(m): x and y variance each grow by
    trans_noise**2 * |distance| per prediction."""
    yaw_noise_per_rad: float = 0.05
    """Heading random walk per radian turned, rad/sqrt(rad): yaw variance grows by
    yaw_noise_per_rad**2 * |dyaw|."""
    yaw_noise_per_m: float = 0.03
    """Heading random walk per metre travelled (wheel slip, radius mismatch), rad/sqrt(m)."""
    floor_xy: float = 0.005
    """Time floor of the translation random walk, m/sqrt(s) (keeps a parked robot's
    covariance from collapsing)."""
    floor_yaw: float = 0.002
    """Time floor of the heading random walk, rad/sqrt(s)."""
    gate_chi2: float | None = CHI2_3DOF_P99
    """Reject a fix whose squared Mahalanobis innovation exceeds this (3 dof); None = no gate."""
    reinit_after_rejections: int | None = 5
    """After this many consecutive gated fixes, reset the filter to the latest one (the filter
    is taken to be lost); None = never."""
    widen_on_rejection: float | None = 1.0
    """A gated fix widens the covariance by this times its innovation squared (x, y and yaw
    variances): the filter may be as far off as the fix says. When the next fix agrees with it
    the filter was off (the wheels slipped in a collision, which odometry cannot see) and takes
    that fix within a fix period instead of after `reinit_after_rejections`; when it does not,
    the gated one was an outlier and cost one fix's worth of confidence. None = no widening."""


class _OdomEKF(ExtendedKalmanFilter):
    """filterpy EKF whose state prediction composes a robot-frame odometry delta."""

    def predict_x(self, u: np.ndarray = 0) -> None:  # type: ignore[override]
        dx, dy, dyaw = float(u[0]), float(u[1]), float(u[2])
        yaw = float(self.x[2, 0])
        c, s = math.cos(yaw), math.sin(yaw)
        self.x = np.array([[self.x[0, 0] + c * dx - s * dy],
                           [self.x[1, 0] + s * dx + c * dy],
                           [wrap_angle(yaw + dyaw)]])


def _residual(z: np.ndarray, hx: np.ndarray) -> np.ndarray:
    """Innovation z - h(x) with the yaw component wrapped to [-pi, pi)."""
    y = z - hx
    y[2, 0] = wrap_angle(float(y[2, 0]))
    return y


def _h_jacobian(_x: np.ndarray) -> np.ndarray:
    return np.eye(3)


def _hx(x: np.ndarray) -> np.ndarray:
    return x


class PoseEKF:
    """Pose filter; call `reset` (or give a first fix) before predicting."""

    def __init__(self, config: EKFConfig | None = None) -> None:
        self.config = config or EKFConfig()
        self._kf = _OdomEKF(dim_x=3, dim_z=3)
        self._initialised = False
        self.n_accepted = 0
        """Fixes used in an update."""
        self.n_rejected = 0
        """Fixes rejected by the gate."""
        self.n_reinitialised = 0
        """Resets forced by `reinit_after_rejections` consecutive rejections."""
        self._consecutive_rejections = 0
        self.last_mahalanobis2: float | None = None
        """Squared Mahalanobis distance of the latest fix's innovation (None before any)."""

    # -- state ------------------------------------------------------------------------
    def reset(self, pose: Pose2D, std_xy: float | None = None, std_yaw: float | None = None) -> None:
        """Start from `pose` with independent errors of std_xy (m) and std_yaw (rad)."""
        sxy = self.config.initial_std_xy if std_xy is None else std_xy
        syaw = self.config.initial_std_yaw if std_yaw is None else std_yaw
        if not (sxy > 0 and syaw > 0):
            raise ValueError(f"reset needs positive stds, got std_xy={sxy}, std_yaw={syaw}")
        self._kf.x = np.array([[pose.x], [pose.y], [wrap_angle(pose.yaw)]], dtype=float)
        self._kf.P = np.diag([sxy ** 2, sxy ** 2, syaw ** 2])
        self._initialised = True
        self._consecutive_rejections = 0

    @property
    def initialised(self) -> bool:
        return self._initialised

    @property
    def pose(self) -> Pose2D:
        """Current estimate, world frame."""
        self._require_init()
        x = self._kf.x
        return Pose2D(float(x[0, 0]), float(x[1, 0]), float(x[2, 0]))

    @property
    def covariance(self) -> np.ndarray:
        """(3, 3) covariance of (x, y, yaw), m^2 / m rad / rad^2 (a copy)."""
        self._require_init()
        return self._kf.P.copy()

    def _require_init(self) -> None:
        if not self._initialised:
            raise RuntimeError("PoseEKF is not initialised: call reset(pose) or give it a fix first")

    # -- filter -----------------------------------------------------------------------
    def predict(self, odom: Odometry) -> None:
        """Propagate by one odometry period (delta in the robot frame at its start)."""
        self._require_init()
        dx, dy, dyaw = (float(d) for d in odom.delta)
        if odom.dt < 0 or not all(math.isfinite(d) for d in (dx, dy, dyaw, odom.dt)):
            raise ValueError(f"invalid odometry: dt={odom.dt}, delta={odom.delta}")
        cfg = self.config
        yaw = float(self._kf.x[2, 0])
        c, s = math.cos(yaw), math.sin(yaw)
        dist = math.hypot(dx, dy)
        kf = self._kf
        kf.F = np.array([[1.0, 0.0, -s * dx - c * dy],
                         [0.0, 1.0, c * dx - s * dy],
                         [0.0, 0.0, 1.0]])
        var_xy = cfg.trans_noise ** 2 * dist + cfg.floor_xy ** 2 * odom.dt
        var_yaw = (cfg.yaw_noise_per_rad ** 2 * abs(dyaw) + cfg.yaw_noise_per_m ** 2 * dist
                   + cfg.floor_yaw ** 2 * odom.dt)
        # Isotropic x-y noise is invariant under the body-to-world rotation, so Q is diagonal.
        kf.Q = np.diag([var_xy, var_xy, var_yaw])
        kf.predict(u=np.array([dx, dy, dyaw]))
        kf.P = 0.5 * (kf.P + kf.P.T)

    def update(self, fix: PoseFix) -> bool:
        """Correct with an absolute fix; returns whether it was used (False = gated out).

        An uninitialised filter is reset to the fix (returns True)."""
        if not (fix.std_xy > 0 and fix.std_yaw > 0):
            raise ValueError(f"PoseFix needs positive stds, got {fix.std_xy}, {fix.std_yaw}")
        if not self._initialised:
            self.reset(fix.pose, fix.std_xy, fix.std_yaw)
            self.n_accepted += 1
            return True
        kf = self._kf
        z = np.array([[fix.pose.x], [fix.pose.y], [fix.pose.yaw]], dtype=float)
        R = np.diag([fix.std_xy ** 2, fix.std_xy ** 2, fix.std_yaw ** 2])
        y = _residual(z, kf.x)
        S = kf.P + R
        d2 = float(y[:, 0] @ np.linalg.solve(S, y[:, 0]))
        self.last_mahalanobis2 = d2
        gate = self.config.gate_chi2
        if gate is not None and d2 > gate:
            self._consecutive_rejections += 1
            limit = self.config.reinit_after_rejections
            if limit is not None and self._consecutive_rejections >= limit:
                log.warning("PoseEKF: %d consecutive fixes gated out (last d2=%.1f); re-initialising "
                            "from the fix", self._consecutive_rejections, d2)
                self.reset(fix.pose, fix.std_xy, fix.std_yaw)
                self.n_reinitialised += 1
                return True
            self.n_rejected += 1
            log.debug("PoseEKF: fix gated out (d2=%.1f > %.2f)", d2, gate)
            if self.config.widen_on_rejection is not None:
                kf.P = kf.P + self.config.widen_on_rejection * np.diag(y[:, 0] ** 2)
            return False
        kf.update(z, _h_jacobian, _hx, R=R, residual=_residual)
        kf.x[2, 0] = wrap_angle(float(kf.x[2, 0]))
        kf.P = 0.5 * (kf.P + kf.P.T)
        self._consecutive_rejections = 0
        self.n_accepted += 1
        return True

    def step(self, odom: Odometry, fix: PoseFix | None = None) -> Pose2D:
        """One tick: predict with `odom`, then update with `fix` when one came; the estimate.

        An uninitialised filter given a fix starts from it (that period's odometry is dropped)."""
        if not self._initialised and fix is not None:
            self.update(fix)
            return self.pose
        self.predict(odom)
        if fix is not None:
            self.update(fix)
        return self.pose
