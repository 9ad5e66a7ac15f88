"""VLM reply parsing: the corpus of real-model-like replies (tests/data/vlm_replies.json),
round trips of exact replies, fuzzing, and the statistics."""

from __future__ import annotations

import json
import random
from pathlib import Path

import pytest

from wmnav_plan.vlm.parsing import (
    ANGLES,
    FALLBACK_MOVE,
    FALLBACK_SCORE,
    ActionParse,
    ParseOutcome,
    ParseStats,
    PlanParse,
    PredictParse,
    StopParse,
    fallback_value,
    parse_reply,
)
from wmnav_plan.vlm.prompts import REPLY_SCHEMAS

CORPUS = json.loads((Path(__file__).parent / "data" / "vlm_replies.json").read_text(encoding="utf-8"))
TASKS = tuple(REPLY_SCHEMAS)


def _field(value, key: str, expected):
    got = getattr(value, key)
    if isinstance(got, dict):  # predict maps: the corpus keys angles as strings, checks a subset
        return {a: got[int(a)] for a in expected}
    return list(got) if isinstance(got, tuple) else got  # JSON has lists, the values tuples


@pytest.mark.parametrize("case", CORPUS, ids=[f"{c['task']}:{c['name']}" for c in CORPUS])
def test_corpus_reply(case):
    stats = ParseStats()
    out = parse_reply(case["task"], case["text"], n_markers=case.get("n_markers"), stats=stats)
    assert out.status == case["expect_status"], out.error
    for key, expected in case["expect_value"].items():
        assert _field(out.value, key, expected) == expected, (key, out.value, out.error)
    assert (out.error == "") == (out.status == "strict")
    assert stats.total() == 1 and stats.total(case["task"], out.status) == 1


def test_corpus_covers_every_task_and_status():
    seen = {(c["task"], c["expect_status"]) for c in CORPUS}
    assert seen == {(t, s) for t in TASKS for s in ("strict", "tolerant", "fallback")}


def _check_value(task: str, out: ParseOutcome, n_markers: int | None) -> None:
    v = out.value
    assert out.status in ("strict", "tolerant", "fallback")
    if task == "predict":
        assert isinstance(v, PredictParse)
        assert list(v.scores) == list(ANGLES) and list(v.explanations) == list(ANGLES)
        assert all(type(s) is int and 0 <= s <= 10 for s in v.scores.values())
        assert all(isinstance(e, str) for e in v.explanations.values())
    elif task == "plan":
        assert isinstance(v, PlanParse) and isinstance(v.subtask, str) and type(v.goal_flag) is bool
    elif task == "stop":
        assert isinstance(v, StopParse) and type(v.stop) is bool and isinstance(v.reason, str)
    else:
        assert isinstance(v, ActionParse) and type(v.action) is int and isinstance(v.reason, str)
        if out.status == "fallback":
            assert v.action == (FALLBACK_MOVE if task == "explore_action" else 0)
        else:
            assert v.action >= 0 and (n_markers is None or v.action <= n_markers)
    if out.status == "fallback":
        assert v == fallback_value(task) and out.error


def _random_exact(task: str, rng: random.Random, n_markers: int) -> tuple[str, dict]:
    words = ["hall", "door", "kitchen", "a \"quoted\" word", "ünïcode", "back\\slash", "new\nline", ""]
    if task == "predict":
        reply = {"directions": [{"angle": a, "score": rng.randint(0, 10), "explanation": rng.choice(words)}
                                for a in ANGLES]}
    elif task == "plan":
        reply = {"subtask": rng.choice(words), "goal_flag": rng.random() < 0.5}
    elif task == "stop":
        reply = {"stop": rng.random() < 0.5, "reason": rng.choice(words)}
    else:
        reply = {"action": rng.randint(0, n_markers), "reason": rng.choice(words)}
        if task == "goal_action":
            left, top = rng.randint(0, 999), rng.randint(0, 999)
            reply["box"] = [left, top, rng.randint(left + 1, 1000), rng.randint(top + 1, 1000)]
    items = list(reply.items())
    rng.shuffle(items)  # key order is free
    return json.dumps(dict(items), ensure_ascii=rng.random() < 0.5, indent=rng.choice([None, 2])), reply


@pytest.mark.parametrize("task", TASKS)
def test_exact_replies_parse_strictly_and_exactly(task):
    rng = random.Random(task)
    for _ in range(200):
        n = rng.randint(0, 9)
        text, reply = _random_exact(task, rng, n)
        out = parse_reply(task, text, n_markers=n)
        assert out.status == "strict", (text, out.error)
        v = out.value
        if task == "predict":
            assert v.scores == {d["angle"]: d["score"] for d in reply["directions"]}
            assert v.explanations == {d["angle"]: d["explanation"].strip() for d in reply["directions"]}
        elif task == "plan":
            assert (v.subtask, v.goal_flag) == (reply["subtask"].strip(), reply["goal_flag"])
        elif task == "stop":
            assert (v.stop, v.reason) == (reply["stop"], reply["reason"].strip())
        else:
            assert (v.action, v.reason) == (reply["action"], reply["reason"].strip())
            assert v.box == (tuple(reply["box"]) if task == "goal_action" else None)


def test_strict_predict_needs_six_distinct_angles():
    dirs = [{"angle": a, "score": 3, "explanation": ""} for a in ANGLES]
    dirs[5] = {"angle": 30, "score": 9, "explanation": "again"}
    out = parse_reply("predict", json.dumps({"directions": dirs}))
    assert out.status == "tolerant" and out.value.scores[30] == 3 and out.value.scores[330] == FALLBACK_SCORE


def test_strict_json_with_out_of_range_action_is_not_rescued_from_its_reason():
    out = parse_reply("goal_action", '{"action": 5, "reason": "the goal is by marker 1"}', n_markers=3)
    assert out.status == "fallback" and out.value == ActionParse(0, "") and "5" in out.error


def test_fallback_values():
    assert fallback_value("predict") == PredictParse({a: 5 for a in ANGLES}, {a: "" for a in ANGLES})
    assert fallback_value("plan") == PlanParse("", False)
    assert fallback_value("explore_action") == ActionParse(-1, "")
    assert fallback_value("goal_action") == ActionParse(0, "")
    assert fallback_value("stop") == StopParse(False, "")


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="unknown VLM task"):
        parse_reply("describe", "{}")
    for bad in (-1, 2.5, True, "3"):
        with pytest.raises(ValueError, match="n_markers"):
            parse_reply("explore_action", '{"action": 1, "reason": ""}', n_markers=bad)


def test_non_text_replies_do_not_raise():
    assert parse_reply("stop", b'{"stop": true, "reason": "x"}').value.stop is True
    assert parse_reply("stop", b"\xff\xfe\x00garbage").status == "fallback"
    assert parse_reply("plan", None).status == "fallback"


def _soup(rng: random.Random) -> str:
    pieces = ['{', '}', '[', ']', '"', "'", ':', ',', ' ', '\n', '\\', '`', '°', '#', '-', '.', '0', '3', '7',
              '30', '90', '330', '11', 'true', 'False', 'None', 'null', 'angle', 'score', 'action', 'Marker',
              'subtask', 'Flag', 'stop', 'yes', 'directions', 'explanation', '```json', '\u201c', '\x00']
    return "".join(rng.choice(pieces) for _ in range(rng.randrange(1, 120)))


def _cut_json(rng: random.Random) -> str:
    reply = {"directions": [{"angle": a, "score": rng.randint(-3, 14), "explanation": "x" * rng.randrange(4)}
                            for a in ANGLES],
             "subtask": "go", "goal_flag": rng.choice([True, "yes", 2]), "action": rng.randint(-2, 9),
             "stop": rng.choice([True, False, "maybe"]), "reason": "r"}
    text = json.dumps(reply)
    return text[:rng.randrange(len(text) + 1)]


def test_fuzz_never_raises_and_values_stay_valid():
    rng = random.Random(1234)
    makers = [lambda: bytes(rng.randrange(256) for _ in range(rng.randrange(200))).decode("latin-1"),
              lambda: _soup(rng), lambda: _cut_json(rng),
              lambda: rng.choice("{[") * rng.randrange(1, 3000) + rng.choice(["", "]", "}", '"a"'])]
    stats = ParseStats()
    for i in range(1500):
        text = makers[i % len(makers)]()
        task = TASKS[i % len(TASKS)]
        n = rng.choice([None, 0, 1, 4, 8])
        _check_value(task, parse_reply(task, text, n_markers=n, stats=stats), n)
    assert stats.total() == 1500
    assert all(stats.total(status=s) > 0 for s in ("tolerant", "fallback"))


@pytest.mark.parametrize("text", [
    "{" * 100_000, "[" * 100_000, '{"a": [' * 20_000, '{"reason": "' + "x" * 1_000_000, "7" * 1_000_000,
    '"' * 200_000, "Marker 3 " * 100_000, '{"angle": 30, ' * 20_000, "\x00" * 500_000,
], ids=["braces", "brackets", "nested", "long string", "long number", "quotes", "repeated prose", "keys", "nul"])
def test_huge_replies_are_handled(text):
    """Each is parsed to a valid value (how fast: bench/timing_checks.py)."""
    for task in TASKS:
        _check_value(task, parse_reply(task, text, n_markers=4), 4)


def test_stats_count_merge_and_export():
    a, b = ParseStats(), ParseStats()
    parse_reply("plan", '{"subtask": "go", "goal_flag": false}', stats=a)
    parse_reply("plan", "nonsense", stats=a)
    parse_reply("stop", '{"stop": "yes"}', stats=b)
    parse_reply("plan", "nonsense", stats=b)
    a.merge(b)
    assert a.as_dict() == {"plan": {"strict": 1, "tolerant": 0, "fallback": 2},
                           "stop": {"strict": 0, "tolerant": 1, "fallback": 0}}
    assert a.total() == 4 and a.total("plan") == 3 and a.total(status="fallback") == 2
    assert b.total() == 2  # merge leaves the other untouched
    assert ParseStats.from_dict(json.loads(json.dumps(a.as_dict()))) == a


def test_outcome_ok_flag():
    assert parse_reply("stop", '{"stop": true, "reason": ""}').ok
    assert not parse_reply("stop", "???").ok
