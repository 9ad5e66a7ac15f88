"""PoseEKF on a seeded synthetic unicycle run (60 s at 10 Hz, biased noisy odometry, 1 Hz fixes
with a few gross outliers), checked against stored golden numbers and error bounds.

Regenerate the golden file (only after an intended change of behaviour) with
`python tests/test_ekf.py --regen`.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from wmnav_plan.estimation.ekf import EKFConfig, PoseEKF
from wmnav_plan.interfaces import Odometry, Pose2D, PoseFix, wrap_angle

GOLDEN = Path(__file__).parent / "golden" / "ekf_golden.json"
GOLDEN_STEPS = (50, 100, 200, 300, 400, 500, 600)
DT = 0.1
FIX_EVERY = 10
OUTLIER_FIXES = (12, 31, 47)
"""Indices (in fix order) of the gross outliers."""


@dataclass
class Run:
    truth: np.ndarray
    """(N+1, 3) true poses."""
    odom: list[Odometry]
    fixes: dict[int, PoseFix]
    """Step index (after which the fix arrives) -> fix."""
    outlier_steps: set[int]


def make_run(seed: int = 7, n_steps: int = 600) -> Run:
    rng = np.random.default_rng(seed)
    truth = np.zeros((n_steps + 1, 3))
    truth[0] = (1.0, -2.0, 2.9)  # starts near +pi so the heading wraps early
    odom: list[Odometry] = []
    fixes: dict[int, PoseFix] = {}
    outliers: set[int] = set()
    for k in range(n_steps):
        t = k * DT
        v = 0.35 + 0.15 * math.sin(0.21 * t)
        w = 0.35 + 0.6 * math.sin(0.13 * t + 0.5)
        x, y, yaw = truth[k]
        dyaw = w * DT
        dx = v / w * math.sin(dyaw) if abs(w) > 1e-9 else v * DT
        dy = v / w * (1.0 - math.cos(dyaw)) if abs(w) > 1e-9 else 0.0
        c, s = math.cos(yaw), math.sin(yaw)
        truth[k + 1] = (x + c * dx - s * dy, y + s * dx + c * dy, wrap_angle(yaw + dyaw))
        # Odometry: 3% scale error forward, a small yaw-rate bias, white noise on top.
        mdx = dx * 1.03 + rng.normal(0.0, 0.002)
        mdy = dy + rng.normal(0.0, 0.001)
        mdyaw = dyaw + 0.007 * DT + rng.normal(0.0, 0.003)
        odom.append(Odometry(DT, (mdx, mdy, mdyaw), mdx / DT, mdyaw / DT))
        if (k + 1) % FIX_EVERY == 0:
            n = (k + 1) // FIX_EVERY - 1
            tx, ty, tyaw = truth[k + 1]
            fx = tx + rng.normal(0.0, 0.05)
            fy = ty + rng.normal(0.0, 0.05)
            fyaw = wrap_angle(tyaw + rng.normal(0.0, math.radians(3.0)))
            if n in OUTLIER_FIXES:
                ang = rng.uniform(-math.pi, math.pi)
                fx, fy = fx + 1.5 * math.cos(ang), fy + 1.5 * math.sin(ang)
                fyaw = wrap_angle(fyaw + 1.2)
                outliers.add(k)
            fixes[k] = PoseFix(Pose2D(fx, fy, fyaw), 0.05, math.radians(3.0))
    return Run(truth, odom, fixes, outliers)


def run_filter(run: Run, config: EKFConfig | None = None, use_fixes: bool = True):
    ekf = PoseEKF(config)
    x0 = run.truth[0]
    ekf.reset(Pose2D(*x0), 0.05, math.radians(3.0))
    est = [x0.copy()]
    covs = [ekf.covariance]
    accepted: dict[int, bool] = {}
    for k, od in enumerate(run.odom):
        fix = run.fixes.get(k) if use_fixes else None
        before = ekf.n_accepted
        p = ekf.step(od, fix)
        if fix is not None:
            accepted[k] = ekf.n_accepted > before
        est.append(p.as_array())
        covs.append(ekf.covariance)
    return ekf, np.array(est), np.array(covs), accepted


@pytest.fixture(scope="module")
def run() -> Run:
    return make_run()


@pytest.fixture(scope="module")
def filtered(run):
    return run_filter(run)


def golden_record(est: np.ndarray, covs: np.ndarray, ekf: PoseEKF) -> dict:
    return {
        "steps": list(GOLDEN_STEPS),
        "pose": [est[k].tolist() for k in GOLDEN_STEPS],
        "cov_diag": [np.diag(covs[k]).tolist() for k in GOLDEN_STEPS],
        "n_accepted": ekf.n_accepted,
        "n_rejected": ekf.n_rejected,
    }


def test_golden_run(filtered):
    ekf, est, covs, _ = filtered
    golden = json.loads(GOLDEN.read_text())
    got = golden_record(est, covs, ekf)
    assert got["steps"] == golden["steps"]
    np.testing.assert_allclose(got["pose"], golden["pose"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got["cov_diag"], golden["cov_diag"], rtol=1e-7, atol=1e-14)
    assert (got["n_accepted"], got["n_rejected"]) == (golden["n_accepted"], golden["n_rejected"])


def _pos_err(est: np.ndarray, truth: np.ndarray) -> np.ndarray:
    return np.hypot(est[:, 0] - truth[:, 0], est[:, 1] - truth[:, 1])


def test_fixes_hold_position_far_below_odometry_drift(run, filtered):
    _, est, _, _ = filtered
    _, est_odo, _, _ = run_filter(run, use_fixes=False)
    err = _pos_err(est, run.truth)
    rmse = float(np.sqrt(np.mean(err ** 2)))
    drift = float(_pos_err(est_odo, run.truth)[-1])
    assert drift > 0.6, f"odometry-only drift {drift:.2f} m: the synthetic bias is too weak to test anything"
    assert rmse <= 0.10, f"position RMSE with fixes {rmse:.3f} m"
    assert rmse < 0.15 * drift
    yaw_err = np.abs([wrap_angle(a) for a in est[:, 2] - run.truth[:, 2]])
    assert float(np.sqrt(np.mean(yaw_err ** 2))) < math.radians(3.0)


def test_outliers_are_gated(run, filtered):
    ekf, est, _, accepted = filtered
    for k in run.outlier_steps:
        assert accepted[k] is False, f"outlier fix after step {k} was accepted"
    assert ekf.n_rejected >= len(run.outlier_steps)
    assert ekf.n_rejected <= len(run.outlier_steps) + 2  # the 99% gate may drop a rare good fix
    assert ekf.n_reinitialised == 0
    # Without the gate the outliers pull the estimate far off.
    _, est_nogate, _, _ = run_filter(run, EKFConfig(gate_chi2=None))
    k = min(run.outlier_steps) + 1
    assert _pos_err(est_nogate[k:k + 1], run.truth[k:k + 1])[0] > 0.3
    assert _pos_err(est[k:k + 1], run.truth[k:k + 1])[0] < 0.15


def test_covariance_symmetric_positive_definite_and_consistent(run, filtered):
    _, est, covs, _ = filtered
    for P in covs:
        assert np.array_equal(P, P.T)
        assert np.linalg.eigvalsh(P).min() > 0
    # Errors mostly within 3 sigma of the filter's own x-y uncertainty (bias makes it imperfect).
    err = _pos_err(est, run.truth)
    sigma = np.sqrt(np.maximum(covs[:, 0, 0], covs[:, 1, 1]))
    assert np.mean(err <= 3.0 * math.sqrt(2.0) * sigma) > 0.9


def test_angle_wraps_across_pi():
    ekf = PoseEKF()
    ekf.reset(Pose2D(0.0, 0.0, math.pi - 0.02), 0.02, 0.01)
    ekf.predict(Odometry(0.1, (0.0, 0.0, 0.05), 0.0, 0.5))
    assert ekf.pose.yaw == pytest.approx(-math.pi + 0.03, abs=1e-12)
    # A fix just on the other side of +-pi is a small innovation, not ~2 pi.
    assert ekf.update(PoseFix(Pose2D(0.0, 0.0, math.pi - 0.01), 0.02, 0.02))
    assert ekf.last_mahalanobis2 < 11.0
    yaw = ekf.pose.yaw
    assert -math.pi <= yaw < math.pi
    assert abs(wrap_angle(yaw - (math.pi + 0.01))) < 0.03
    # Composition uses the heading: driving 1 m forward at yaw ~pi moves along -x.
    ekf.predict(Odometry(1.0, (1.0, 0.0, 0.0), 1.0, 0.0))
    assert ekf.pose.x == pytest.approx(-1.0, abs=0.05)


def test_jacobian_matches_finite_differences():
    ekf = PoseEKF(EKFConfig(trans_noise=0.0, yaw_noise_per_rad=0.0, yaw_noise_per_m=0.0,
                            floor_xy=0.0, floor_yaw=0.0))
    odom = Odometry(0.1, (0.3, -0.1, 0.2), 3.0, 2.0)
    base = np.array([0.5, -0.3, 1.1])
    ekf.reset(Pose2D(*base), 1.0, 1.0)
    ekf.predict(odom)
    F = ekf._kf.F
    for i in range(3):
        e = np.zeros(3)
        e[i] = 1e-6
        ekf.reset(Pose2D(*(base + e)), 1.0, 1.0)
        ekf.predict(odom)
        plus = ekf.pose.as_array()
        ekf.reset(Pose2D(*(base - e)), 1.0, 1.0)
        ekf.predict(odom)
        minus = ekf.pose.as_array()
        np.testing.assert_allclose((plus - minus) / 2e-6, F[:, i], atol=1e-6)


def test_lost_filter_reinitialises_from_persistent_fixes():
    ekf = PoseEKF(EKFConfig(reinit_after_rejections=4, widen_on_rejection=None))
    ekf.reset(Pose2D(0.0, 0.0, 0.0), 0.05, 0.05)
    far = PoseFix(Pose2D(3.0, 1.0, 0.5), 0.05, 0.05)
    results = []
    for _ in range(4):
        ekf.predict(Odometry(0.1, (0.0, 0.0, 0.0), 0.0, 0.0))
        results.append(ekf.update(far))
    assert results == [False, False, False, True]
    assert ekf.n_rejected == 3 and ekf.n_reinitialised == 1
    assert ekf.pose.x == pytest.approx(3.0)


def test_uninitialised_use_is_an_error_or_starts_from_a_fix():
    ekf = PoseEKF()
    with pytest.raises(RuntimeError):
        ekf.predict(Odometry(0.1, (0.0, 0.0, 0.0), 0.0, 0.0))
    p = ekf.step(Odometry(0.1, (0.1, 0.0, 0.0), 1.0, 0.0), PoseFix(Pose2D(1.0, 2.0, 3.0), 0.1, 0.1))
    assert (p.x, p.y, p.yaw) == (1.0, 2.0, 3.0)
    with pytest.raises(ValueError):
        ekf.update(PoseFix(Pose2D(0.0, 0.0, 0.0), 0.0, 0.1))


def test_reset_takes_the_config_stds_by_default_and_checks_each():
    cfg = EKFConfig(initial_std_xy=0.2, initial_std_yaw=0.1)
    ekf = PoseEKF(cfg)
    assert not ekf.initialised and ekf.last_mahalanobis2 is None
    ekf.reset(Pose2D(1.0, 2.0, 7.0))  # yaw wrapped
    assert ekf.initialised and ekf.pose.yaw == pytest.approx(wrap_angle(7.0))
    np.testing.assert_allclose(ekf.covariance, np.diag([0.04, 0.04, 0.01]))
    ekf.reset(Pose2D(0.0, 0.0, 0.0), std_xy=0.3)  # only the one given
    np.testing.assert_allclose(np.diag(ekf.covariance), [0.09, 0.09, 0.01])
    ekf.reset(Pose2D(0.0, 0.0, 0.0), std_yaw=0.5)
    np.testing.assert_allclose(np.diag(ekf.covariance), [0.04, 0.04, 0.25])
    for bad in ((0.0, 0.1), (0.1, 0.0), (-0.1, 0.1)):
        with pytest.raises(ValueError, match="positive stds"):
            ekf.reset(Pose2D(0.0, 0.0, 0.0), *bad)
    with pytest.raises(RuntimeError, match="not initialised"):
        _ = PoseEKF().pose


def test_odometry_checks_allow_a_zero_period_only():
    ekf = PoseEKF()
    ekf.reset(Pose2D(0.0, 0.0, 0.0), 0.1, 0.1)
    before = ekf.covariance
    ekf.predict(Odometry(0.0, (0.0, 0.0, 0.0), 0.0, 0.0))  # a zero period changes nothing
    np.testing.assert_allclose(ekf.covariance, before)
    for bad in (Odometry(-0.1, (0.0, 0.0, 0.0), 0.0, 0.0), Odometry(0.1, (math.nan, 0.0, 0.0), 0.0, 0.0),
                Odometry(math.inf, (0.0, 0.0, 0.0), 0.0, 0.0)):
        with pytest.raises(ValueError, match="invalid odometry"):
            ekf.predict(bad)


def test_a_first_fix_starts_the_filter_with_its_own_stds_and_counts():
    ekf = PoseEKF()
    assert ekf.update(PoseFix(Pose2D(1.0, -1.0, 0.2), 0.3, 0.2)) is True
    assert ekf.n_accepted == 1 and (ekf.n_rejected, ekf.n_reinitialised) == (0, 0)
    np.testing.assert_allclose(ekf.covariance, np.diag([0.09, 0.09, 0.04]))
    assert ekf.update(PoseFix(Pose2D(1.01, -1.0, 0.2), 0.3, 0.2)) is True
    assert ekf.n_accepted == 2 and ekf.last_mahalanobis2 is not None and ekf.last_mahalanobis2 < 1.0
    for bad in ((0.1, 0.0), (0.0, 0.1)):
        with pytest.raises(ValueError, match="positive stds"):
            ekf.update(PoseFix(Pose2D(0.0, 0.0, 0.0), *bad))


def test_reinitialising_needs_consecutive_rejections_and_takes_the_fix_stds():
    ekf = PoseEKF(EKFConfig(reinit_after_rejections=3, widen_on_rejection=None))
    ekf.reset(Pose2D(0.0, 0.0, 0.0), 0.05, 0.05)
    far = PoseFix(Pose2D(3.0, 1.0, 0.5), 0.2, 0.1)
    near = PoseFix(Pose2D(0.0, 0.0, 0.0), 0.05, 0.05)
    assert [ekf.update(f) for f in (far, far, near, far, far)] == [False, False, True, False, False]
    assert ekf.n_reinitialised == 0 and ekf.n_rejected == 4  # an accepted fix restarts the count
    assert ekf.update(far) is True and ekf.n_reinitialised == 1
    assert (ekf.pose.x, ekf.pose.y, ekf.pose.yaw) == pytest.approx((3.0, 1.0, 0.5))
    np.testing.assert_allclose(ekf.covariance, np.diag([0.04, 0.04, 0.01]))
    back = PoseFix(Pose2D(0.0, 0.0, 0.0), 0.2, 0.1)
    assert [ekf.update(back) for _ in range(3)] == [False, False, True] and ekf.n_reinitialised == 2
    ungated = PoseEKF(EKFConfig(gate_chi2=None))
    ungated.reset(Pose2D(0.0, 0.0, 0.0), 0.05, 0.05)
    assert ungated.update(far) is True and ungated.n_rejected == 0


def _slipped(config: EKFConfig | None = None, slip=(0.0, 0.0, 0.4), n_fixes: int = 3):
    """Driving at 0.4 m/s along +x with exact 1 Hz fixes (10 Hz odometry); after the first second the
    body slips by `slip` (x, y, yaw; a collision) where the odometry cannot see it. The filter's
    position error after each later fix, and whether each was used."""
    ekf = PoseEKF(config)
    ekf.reset(Pose2D(0.0, 0.0, 0.0), 0.05, math.radians(3.0))
    x = np.zeros(3)
    errs, used = [], []
    for k in range(10 * (1 + n_fixes)):
        x += (0.04 * math.cos(x[2]), 0.04 * math.sin(x[2]), 0.0)
        if k == 9:
            x += slip
        fix = PoseFix(Pose2D(*x), 0.05, math.radians(3.0)) if k % 10 == 9 and k > 9 else None
        before = ekf.n_accepted + ekf.n_reinitialised
        e = ekf.step(Odometry(DT, (0.04, 0.0, 0.0), 0.4, 0.0), fix)
        if fix is not None:
            used.append(ekf.n_accepted + ekf.n_reinitialised > before)
            errs.append(math.hypot(e.x - x[0], e.y - x[1]))
    return errs, used, ekf


def test_a_slip_the_odometry_missed_is_taken_from_the_second_fix():
    errs, used, ekf = _slipped()
    assert used == [False, True, True]  # the first fix after the slip is gated, the next agrees with it
    assert errs[1] < 0.05 and errs[2] < 0.05 and ekf.n_reinitialised == 0
    # without widening, the filter stays off until reinit_after_rejections fixes were gated out
    errs, used, ekf = _slipped(EKFConfig(widen_on_rejection=None), n_fixes=5)
    assert used == [False, False, False, False, True] and ekf.n_reinitialised == 1
    assert min(errs[:4]) > 0.15


def test_after_an_outlier_the_filter_follows_the_good_fixes():
    ekf = PoseEKF()
    ekf.reset(Pose2D(0.0, 0.0, 0.0), 0.05, 0.05)
    still = Odometry(1.0, (0.0, 0.0, 0.0), 0.0, 0.0)
    assert ekf.step(still, PoseFix(Pose2D(1.5, -1.0, 1.2), 0.05, 0.05)) == Pose2D(0.0, 0.0, 0.0)  # gated
    p = ekf.covariance
    assert p[0, 0] > 1.5 ** 2 and p[1, 1] > 1.0 and p[2, 2] > 1.2 ** 2  # widened by the innovation
    e = ekf.step(still, PoseFix(Pose2D(0.01, 0.0, 0.0), 0.05, 0.05))
    assert ekf.n_accepted == 1 and abs(e.x - 0.01) < 0.005 and abs(e.y) < 0.005 and abs(e.yaw) < 0.005
    assert ekf.covariance[0, 0] < 0.05 ** 2  # and confident again


if __name__ == "__main__" and "--regen" in sys.argv:
    ekf_, est_, covs_, _ = run_filter(make_run())
    GOLDEN.write_text(json.dumps(golden_record(est_, covs_, ekf_), indent=1) + "\n")
    print(f"wrote {GOLDEN}")
