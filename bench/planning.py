"""Benchmark of the execution layer: random reachable polar actions in generated and shared
ProcTHOR houses, executed by the optimising and the naive executor from the same starts.

For each trial: a random navigable start (ground truth, for the benchmark only), the
panorama integrated into a fresh occupancy map at the EKF pose, then a random polar action
(r in [0.75, 3] m, any bearing) whose goal is free in that map and reachable in the house.
Both executors run it from the same start with the same noise seed. Prints a table and writes
a JSON summary (--out). Ground truth is used only to pick trials and to score them.

    python bench/planning.py --n 20 --out /tmp/planning.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from wmnav_plan.control.drive import Driver, PolarAction
from wmnav_plan.control.executor import OptimisingExecutor
from wmnav_plan.control.naive import NaiveExecutor
from wmnav_plan.estimation.ekf import PoseEKF
from wmnav_plan.interfaces import CameraSpec, Pose2D, wrap_angle
from wmnav_plan.perception.occupancy import OccupancyMap
from wmnav_plan.planning.grid_search import shortest_path_length
from wmnav_sim.env import SIM_PRESETS, SimEnv
from wmnav_sim.house.generator import generate_house
from wmnav_sim.house.io import HouseError, load_house
from wmnav_sim.house.shipped import shipped_dir
from wmnav_sim.house.navgrid import build_navgrid
from wmnav_sim.world.sensors import PoseFixConfig

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "procthor" / "houses"
"""The 60 shared ProcTHOR houses; where absent, the 8 shipped with wmnav_sim."""


def houses(n_gen: int, n_procthor: int):
    out = [generate_house(s) for s in range(n_gen)]
    files = sorted((SHARED if SHARED.is_dir() else shipped_dir()).glob("*.json"))[: 3 * n_procthor]
    for f in files:
        if len([h for h in out if h.id.startswith("h")]) >= n_procthor:
            break
        try:
            out.append(load_house(f))
        except HouseError:
            continue
    return out


def sample_start(house, grid, clearance, rng):
    comp = grid.component_mask(*house.start[:2]) & (clearance > 0.1)
    ii, jj = np.nonzero(comp)
    k = rng.integers(len(ii))
    sx, sy = grid.to_world(int(ii[k]), int(jj[k]))
    return sx, sy, float(rng.uniform(-math.pi, math.pi))


def sample_action(occ, est: Pose2D, true: Pose2D, grid, clearance, rng, blocked_fraction: float,
                  tries: int = 300):
    """A polar action whose goal from the true pose is navigable and reachable in the house.
    With probability blocked_fraction its straight line is blocked (something to go around)
    and its goal (from the estimate) only needs to be not seen occupied; otherwise the line
    is clear and the goal seen free, like the proposer's rays. None if none found."""
    dist = grid.distance_field([(true.x, true.y)])
    want_blocked = bool(rng.random() < blocked_fraction)
    for k in range(tries):
        if k == tries // 2:
            want_blocked = not want_blocked  # none of that kind here: take the other
        r, th = float(rng.uniform(0.75, 3.0)), float(rng.uniform(-math.pi, math.pi))
        a = PolarAction(r, th)
        gx, gy = a.goal_from(true)
        i, j = grid.to_cell(gx, gy)
        if not grid.in_bounds(i, j) or not np.isfinite(dist[i, j]) or clearance[i, j] < 0.05:
            continue
        if straight_line_blocked(grid, (true.x, true.y), (gx, gy)) != want_blocked:
            continue
        if occ.is_free(*a.goal_from(est), unknown_is_free=want_blocked):
            return a
    return None


def straight_line_blocked(grid, a, b) -> bool:
    n = max(2, int(math.dist(a, b) / (0.5 * grid.resolution)))
    for t in np.linspace(0.0, 1.0, n):
        i, j = grid.to_cell(a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))
        if not grid.in_bounds(i, j) or not grid.navigable[i, j]:
            return True
    return False


def run_sequence(env, house, start, seed, executor_name, grid, clearance, n_actions, blocked_fraction):
    """Reset at `start` and execute up to n_actions sampled actions in a row (the map and the
    EKF carry over, as in an episode). Returns one row per action."""
    first = env.reset(house, start, seed=seed)
    rng = np.random.default_rng(seed)
    ekf = PoseEKF()
    ekf.reset(first.pose_fix.pose if first.pose_fix else Pose2D(*start), 0.05, math.radians(3))
    occ = OccupancyMap()
    truth, dead = [], [np.array(start, dtype=float)]

    def on_tick(res):
        truth.append(env.ground_truth_pose())
        x, y, yaw = dead[-1]
        dx, dy, dth = res.odometry.delta
        dead.append(np.array([x + dx * math.cos(yaw) - dy * math.sin(yaw),
                              y + dx * math.sin(yaw) + dy * math.cos(yaw), yaw + dth]))

    drv = Driver(env, ekf, on_tick=on_tick)
    ex = OptimisingExecutor(drv, occ) if executor_name == "optimising" else NaiveExecutor(drv)
    rows = []
    for _ in range(n_actions):
        for v in env.capture_panorama().views:
            occ.integrate(v, ekf.pose)
        true0 = env.ground_truth_pose()
        action = sample_action(occ, ekf.pose, true0, grid, clearance, rng, blocked_fraction)
        if action is None:
            break
        k0 = len(truth)
        rep = ex.execute(action)
        est = np.array([e[1:4] for e in rep.executed])
        tru = np.array([[p.x, p.y, p.yaw] for p in truth[k0:]])
        dr = np.array(dead[1 + k0:])
        goal_true = action.goal_from(true0)
        gt_clear = [float(clearance[grid.to_cell(p[0], p[1])]) for p in tru]
        row = {
            "r": action.r, "theta": action.theta,
            "line_blocked": straight_line_blocked(grid, (true0.x, true0.y), goal_true),
            "reached": rep.reached, "reason": rep.reason, "collisions": rep.collisions,
            "ompl_ms": rep.ompl_ms, "traj_ms": rep.traj_ms, "mpc_ms": rep.mpc_ms,
            "tracking_rmse_m": rep.tracking_rmse, "fallbacks": rep.fallbacks, "replans": rep.replans,
            "final_error_true_m": math.dist(tru[-1, :2], goal_true) if len(tru) else math.nan,
            "min_clearance_m": min(gt_clear) if gt_clear else math.nan,
            "ekf_pos_err": np.hypot(*(est[:, :2] - tru[:, :2]).T).tolist(),
            "ekf_yaw_err": np.abs([wrap_angle(a) for a in est[:, 2] - tru[:, 2]]).tolist(),
            "odom_pos_err": np.hypot(*(dr[:, :2] - tru[:, :2]).T).tolist(),
            "duration_s": rep.duration_s,
        }
        if executor_name == "optimising" and rep.planned_paths and rep.goal_used is not None:
            path = rep.planned_paths[0]
            planned = float(np.sum(np.hypot(*np.diff(path, axis=0).T)))
            try:  # optimum on the grid the path was planned on, between the same end points
                opt = shortest_path_length(ex.plan_grids[0], tuple(path[0]), tuple(path[-1]))
            except ValueError:  # the path starts by escaping an inflated cell: no grid optimum
                opt = math.nan
            row["path_ratio"] = planned / opt if opt > 0.05 and math.isfinite(opt) else math.nan
        rows.append(row)
    return rows


def summarise(rows):
    def med(key):
        vals = [v for r in rows for v in (r.get(key) if isinstance(r.get(key), list) else [r.get(key)])]
        vals = [v for v in vals if v is not None and math.isfinite(v)]
        return float(np.median(vals)) if vals else None

    mpc = [v for r in rows for v in r["mpc_ms"]]
    pos = [v for r in rows for v in r["ekf_pos_err"]]
    yaw = [v for r in rows for v in r["ekf_yaw_err"]]
    odo = [v for r in rows for v in r["odom_pos_err"]]
    s = {
        "n": len(rows),
        "reached_fraction": float(np.mean([r["reached"] for r in rows])),
        "collisions": int(sum(r["collisions"] for r in rows)),
        "trials_with_collision": int(sum(r["collisions"] > 0 for r in rows)),
        "tracking_rmse_m": med("tracking_rmse_m"),
        "min_clearance_m": float(min(r["min_clearance_m"] for r in rows)),
        "final_error_true_m_median": med("final_error_true_m"),
        "ekf_pos_rmse_m": float(np.sqrt(np.mean(np.square(pos)))) if pos else None,
        "ekf_heading_rmse_deg": float(np.degrees(np.sqrt(np.mean(np.square(yaw))))) if yaw else None,
        "odometry_only_pos_rmse_m": float(np.sqrt(np.mean(np.square(odo)))) if odo else None,
        "duration_s_median": med("duration_s"),
        "reached_fraction_line_blocked": (float(np.mean([r["reached"] for r in rows if r["line_blocked"]]))
                                          if any(r["line_blocked"] for r in rows) else None),
        "n_line_blocked": int(sum(r["line_blocked"] for r in rows)),
        "reasons": {k: sum(r["reason"] == k for r in rows) for k in sorted({r["reason"] for r in rows})},
    }
    if any(r["ompl_ms"] for r in rows):
        s.update({
            "ompl_ms_median": med("ompl_ms"),
            "path_ratio_median": med("path_ratio"),
            "traj_ms_median": med("traj_ms"),
            "mpc_ms_median": float(np.median(mpc)) if mpc else None,
            "mpc_ms_p99": float(np.percentile(mpc, 99)) if mpc else None,
            "replans": int(sum(r["replans"] for r in rows)),
            "fallbacks": {k: sum(r["fallbacks"].get(k, 0) for r in rows)
                          for k in sorted({k for r in rows for k in r["fallbacks"]})},
        })
    return s


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=12, help="trials (polar actions), split over the houses")
    ap.add_argument("--gen-houses", type=int, default=3)
    ap.add_argument("--procthor-houses", type=int, default=3)
    ap.add_argument("--fix-rate", type=float, default=1.0, help="pose fixes per second (0 = odometry only)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--blocked-fraction", type=float, default=0.5,
                    help="share of actions whose straight line is blocked (default 0.5)")
    ap.add_argument("--actions-per-sequence", type=int, default=4,
                    help="actions executed in a row from one start (map and EKF carry over)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    cam = CameraSpec(width=320, height=240)
    hs = houses(args.gen_houses, args.procthor_houses)
    rows = {"optimising": [], "naive": []}
    t0 = time.perf_counter()
    sim = replace(SIM_PRESETS["realistic"], camera=cam, pose_fix=PoseFixConfig(rate_hz=args.fix_rate))
    n_seq = math.ceil(args.n / args.actions_per_sequence)
    with SimEnv(sim) as env:
        for k in range(n_seq):
            house = hs[k % len(hs)]
            grid = build_navgrid(house)
            clearance = cv2.distanceTransform(grid.free.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE) \
                * grid.resolution - 0.5 * grid.resolution - grid.robot_radius
            start = sample_start(house, grid, clearance, rng)
            seed = int(rng.integers(2**31))
            for name in rows:
                rs = run_sequence(env, house, start, seed, name, grid, clearance, args.actions_per_sequence,
                                  args.blocked_fraction)
                for r in rs:
                    r["house"] = house.id
                rows[name].extend(rs)
                print(f"seq {k + 1:3d}/{n_seq} {house.id:10s} {name:10s} " + " ".join(
                    f"[{r['reason']} r={r['r']:.1f} coll={r['collisions']} err={r['final_error_true_m']:.2f}]"
                    for r in rs), flush=True)
    summary = {name: summarise(r) for name, r in rows.items() if r}
    summary["config"] = {"n": args.n, "houses": [h.id for h in hs], "fix_rate_hz": args.fix_rate, "seed": args.seed,
                         "camera": f"{cam.width}x{cam.height}", "wall_s": time.perf_counter() - t0}
    print(json.dumps(summary, indent=1))
    if args.out:
        args.out.write_text(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
