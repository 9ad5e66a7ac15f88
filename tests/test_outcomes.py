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
