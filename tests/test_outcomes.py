"""Typed outcomes: stop reasons, execution outcomes and failure causes are str-valued enums, so
the JSON outputs keep their words."""

import json

from wmnav_plan.control.drive import ExecutionOutcome, ExecutionReport, PolarAction
from wmnav_plan.experiment.sim_episode import FailureCause
from wmnav_plan.policy.records import StepRecord, StopReason, summarise_execution


def test_the_records_serialise_to_the_words():
    rec = StepRecord(3, stop=True, stop_reason=StopReason.IN_SUCCESS_REGION)
    rep = ExecutionReport("naive", PolarAction(1.0, 0.0), (1.0, 0.0), reason=ExecutionOutcome.NO_PATH)
    rec.execution = summarise_execution(rep)
    d = json.loads(json.dumps(rec.to_dict()))
    assert d["stop_reason"] == "in_success_region" and d["execution"]["reason"] == "no_path"
    assert json.loads(json.dumps(StepRecord(0).to_dict()))["stop_reason"] == ""
    assert json.dumps({"failure_cause": FailureCause.OUT_OF_STEPS}) == '{"failure_cause": "out_of_steps"}'


def test_read_back_words_compare_equal_to_the_members():
    assert "stop_vlm" == StopReason.STOP_VLM and ExecutionOutcome("reached") is ExecutionOutcome.REACHED
    assert FailureCause("") is FailureCause.NONE and f"{FailureCause.STUCK}" == "stuck"


def test_an_execution_summary_keeps_the_reports_figures_and_the_medians_of_its_timings():
    rep = ExecutionReport("optimising", PolarAction(1.5, 0.2), (1.0, 2.0), reached=False,
                          reason=ExecutionOutcome.COLLISION, goal_used=(1.1, 1.9), collisions=2, replans=3,
                          recoveries=["back_off"], fallbacks={"trajopt": 1}, looks=4, looks_skipped=1, turns_first=1,
                          detail="  contact at the door \n", wall_s=0.7)
    rep.executed = [(0.0, 0.0, 0.0, 0.0), (1.0, 3.0, 0.0, 0.0), (2.5, 3.0, 4.0, 0.0)]
    rep.ompl_ms, rep.traj_ms, rep.mpc_ms = [4.0, 1.0, 9.0], [2.0, 6.0], []
    rep.tracking_errors = [0.3, 0.4]
    s = summarise_execution(rep)
    assert s == {
        "executor": "optimising", "reached": False, "reason": "collision", "goal": [1.0, 2.0], "goal_used": [1.1, 1.9],
        "collisions": 2, "replans": 3, "recoveries": ["back_off"], "fallbacks": {"trajopt": 1}, "looks": 4,
        "looks_skipped": 1, "turns_first": 1, "duration_s": 2.5, "path_length_m": 7.0,
        "ompl_ms": 4.0, "traj_ms": 4.0, "mpc_ms": None, "tracking_rmse_m": (0.125) ** 0.5, "wall_s": 0.7,
        "detail": "contact at the door",
    }
    bare = ExecutionReport("naive", PolarAction(0.0, 1.0), (0.0, 0.0))
    assert summarise_execution(bare)["goal_used"] is None
    bare.mpc_ms = [0.5, 0.7, 0.2]
    assert summarise_execution(bare)["mpc_ms"] == 0.5 and summarise_execution(bare)["ompl_ms"] is None


def test_a_fresh_step_record_is_an_explore_step_without_a_stop_and_shares_no_lists():
    a, b = StepRecord(0), StepRecord(1)
    assert (a.stage, a.stop, a.stop_reason, a.goal_flag, a.turned_around, a.goal_unconfirmed) == \
        ("explore", False, StopReason.NONE, False, False, False)
    assert (a.direction, a.choice, a.action, a.goal_point, a.scores, a.execution) == (None,) * 6
    assert a.subtask == "" and a.goal_located_by == ""
    a.vlm_calls.append("call")
    a.candidates.append({})
    a.goal_clusters.append({})
    a.goal_views.append(1)
    a.timing["observe"] = 1.0
    assert (b.vlm_calls, b.candidates, b.goal_clusters, b.goal_views, b.timing) == ([], [], [], [], {})
    assert not StopReason.NONE and StopReason.NONE == ""  # "did not stop" reads as false
