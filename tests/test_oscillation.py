"""The oscillation metric on hand-made step records and paths, and its aggregate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmnav_plan.eval.aggregate import aggregate, oscillation_summary
from wmnav_plan.eval.oscillation import OscillationConfig, distance_to_polyline, oscillation
from wmnav_plan.policy.records import StepRecord


def drive(moves, start=(0.0, 0.0, 0.0), ticks_per_move: int = 5):
    """Records and the true path of moves (r, theta) executed exactly: each step starts at
    the end of the last, the pose estimate equals the truth, the path has `ticks_per_move`
    poses per move (a pure turn only rotates)."""
    x, y, yaw = start
    path = [(x, y, yaw)]
    records, step_start = [], []
    for k, (r, theta) in enumerate(moves):
        step_start.append(len(path) - 1)
        records.append(StepRecord(step=k, action=(r, theta), pose_est=(x, y, yaw)))
        yaw = math.atan2(math.sin(yaw + theta), math.cos(yaw + theta))
        for i in range(1, ticks_per_move + 1):
            d = r * i / ticks_per_move
            path.append((x + d * math.cos(yaw), y + d * math.sin(yaw), yaw))
        x, y = path[-1][:2]
    step_start.append(len(path) - 1)
    return records, np.array(path), step_start


def test_back_and_forth_counts_every_reversal():
    records, path, starts = drive([(1.0, 0.0), (1.0, math.pi), (1.0, math.pi), (1.0, math.pi)])
    o = oscillation(records, path, starts)
    assert o == {"moves": 4, "turn_backs": 3, "oscillation": 0.75}


def test_straight_and_gentle_turns_are_not_turn_backs():
    records, path, starts = drive([(1.0, 0.0), (1.0, math.radians(60)), (1.0, math.radians(-90)),
                                   (1.5, math.radians(140))])
    assert oscillation(records, path, starts)["turn_backs"] == 0


def test_reversal_into_new_ground_is_not_a_turn_back():
    # 3 m east, 1 m north, then 1 m back at 175 deg: ends on the first leg
    records, path, starts = drive([(3.0, 0.0), (1.0, math.radians(90)), (1.0, math.radians(175))])
    assert oscillation(records, path, starts)["turn_backs"] == 1
    # 3 m east, 0.3 m north, then 2 m at 170 deg: the heading reverses, but it ends 1.7 m
    # south of anything driven
    records, path, starts = drive([(3.0, 0.0), (0.3, math.radians(90)), (2.0, math.radians(170))])
    assert oscillation(records, path, starts)["turn_backs"] == 0
    assert oscillation(records, path, starts, OscillationConfig(revisit_radius_m=2.0))["turn_backs"] == 1


def test_pure_turns_are_not_moves_and_do_not_reset_the_previous_heading():
    # forward, turn in place 180 deg (r = 0), then forward in the original heading: no turn-back;
    # forward, turn in place, then back along the path: the move's heading (pose + theta) reverses
    records, path, starts = drive([(1.0, 0.0), (0.0, math.pi), (1.0, math.pi)])
    assert oscillation(records, path, starts) == {"moves": 2, "turn_backs": 0, "oscillation": 0.0}
    records, path, starts = drive([(1.0, 0.0), (0.05, math.pi), (1.0, 0.0)])
    assert oscillation(records, path, starts) == {"moves": 2, "turn_backs": 1, "oscillation": 0.5}


def test_threshold_is_strictly_more_than_150_degrees():
    for deg, expected in ((149.0, 0), (151.0, 1)):
        records, path, starts = drive([(1.0, 0.0), (1.0, math.radians(deg))])
        assert oscillation(records, path, starts)["turn_backs"] == expected, deg


def test_heading_from_the_estimate_end_point_from_the_truth():
    # the estimate's yaw is 40 deg off: the second move (140 deg in the robot frame) reverses
    # in the estimated frame, and its end point, taken from the true pose, is 0.32 m from the path
    records, path, starts = drive([(1.0, 0.0), (0.5, math.radians(140))])
    assert oscillation(records, path, starts)["turn_backs"] == 0
    records[1].pose_est = (1.0, 0.0, math.radians(40))
    assert oscillation(records, path, starts)["turn_backs"] == 1
    # the estimate's position plays no part (the end point is from the true pose)
    records[1].pose_est = (1.0, 5.0, math.radians(40))
    assert oscillation(records, path, starts)["turn_backs"] == 1


def test_no_moves_and_missing_actions():
    recs = [StepRecord(step=0), StepRecord(step=1, action=(0.0, 1.0), pose_est=(0, 0, 0))]
    o = oscillation(recs, np.zeros((1, 3)), [0, 0])
    assert o == {"moves": 0, "turn_backs": 0, "oscillation": None}
    with pytest.raises(ValueError, match="step_start"):
        oscillation(recs, np.zeros((1, 3)), [0])


def test_distance_to_polyline():
    path = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    assert distance_to_polyline((1.0, 0.5), path) == pytest.approx(0.5)
    assert distance_to_polyline((3.0, 1.0), path) == pytest.approx(1.0)
    assert distance_to_polyline((-1.0, 0.0), path) == pytest.approx(1.0)
    assert distance_to_polyline((1.0, 1.0), path[:1]) == pytest.approx(math.sqrt(2))
    assert distance_to_polyline((1.0, 1.0), np.zeros((0, 2))) == math.inf
    # repeated points (a robot standing still) do not break it
    assert distance_to_polyline((0.0, 1.0), np.zeros((3, 2))) == pytest.approx(1.0)


def _row(i, moves, backs, cause=""):
    return {"episode_id": str(i), "object_category": "bed", "success": not cause, "spl": 0.5, "soft_spl": 0.5,
            "distance_to_goal": 0.0, "steps": 5, "path_length": 3.0, "failure_cause": cause,
            "moves": moves, "turn_backs": backs, "oscillation": backs / moves if moves else None}


def test_aggregate_pools_moves_and_counts_false_positive_stops():
    rows = [_row(0, 4, 1), _row(1, 6, 3, "false_positive_stop"), _row(2, 0, 0, "never_saw_goal")]
    res = aggregate(rows)
    o = res["oscillation"]
    assert (o["moves"], o["turn_backs"], o["share"]["mean"]) == (10, 4, 0.4)
    lo, hi = o["share"]["ci95"]
    assert lo < 0.4 < hi
    assert o["per_episode"]["mean"] == pytest.approx((0.25 + 0.5) / 2) and o["per_episode"]["n"] == 2
    assert res["false_positive_stops"]["count"] == 1 and res["false_positive_stops"]["n"] == 3
    old = oscillation_summary([{"episode_id": "0"}])
    assert old["rows_without"] == 1 and old["share"]["mean"] is None
