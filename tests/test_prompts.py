"""Prompt templates: fields, rendering, the machine-readable lines, the JSON examples against
REPLY_SCHEMAS, and that the templates ship with the package (and in a built wheel)."""

from __future__ import annotations

import importlib.resources
import json
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from wmnav_plan.vlm.parsing import parse_reply
from wmnav_plan.vlm.prompts import (
    GOAL_NAMES,
    REPLY_SCHEMAS,
    TEMPLATE_TASK,
    render,
    reply_schema,
    schema_errors,
    template,
    template_fields,
    template_names,
)

ROOT = Path(__file__).resolve().parents[1]
FIELDS = {
    "predict": {"goal"},
    "predict_text_image": {"goal", "history", "map_span"},
    "plan_first": {"goal", "explanation"},
    "plan": {"goal", "previous_subtask", "explanation"},
    "explore_action": {"goal", "subtask", "n_markers"},
    "goal_action": {"goal", "n_markers"},
    "goal_look": {"goal"},
    "stop": {"goal", "subtask"},
}
LAYOUT = "Layout: 2x3 mosaic, angles 30 90 150 210 270 330 (row-major)"


def _sample(name: str, goal: str = "tv_monitor", n_markers: int = 4) -> dict:
    values = {"goal": goal,
              "history": "Step 1: chose 90 (score 7): an open doorway.", "explanation": "An open doorway.",
              "previous_subtask": "go down the hallway", "subtask": "go through the doorway",
              "n_markers": n_markers, "map_span": "12"}
    return {k: values[k] for k in FIELDS[name]}


def _example_reply(prompt: str) -> dict:
    """The JSON example a prompt ends with (it starts on the last line that opens an object)."""
    start = max(m.start() for m in re.finditer(r"^\{", prompt, re.M))
    return json.loads(prompt[start:])


def test_the_shipped_templates_are_the_contract():
    assert set(template_names()) == set(FIELDS) == set(TEMPLATE_TASK)
    assert set(TEMPLATE_TASK.values()) == set(REPLY_SCHEMAS)
    for name, fields in FIELDS.items():
        assert template_fields(name) == fields


@pytest.mark.parametrize("name", sorted(FIELDS))
@pytest.mark.parametrize("goal", sorted(GOAL_NAMES))
def test_render_names_the_goal_both_ways(name, goal):
    text = render(name, **_sample(name, goal))
    assert re.findall(r"^Goal category: (.*)$", text, re.M) == [goal]
    assert GOAL_NAMES[goal] in text
    assert not re.search(r"\{[a-z_]+\}", text), "an unfilled placeholder"
    assert text.endswith("\n") and "\n\n\n" not in text


@pytest.mark.parametrize("name", sorted(FIELDS))
def test_rendered_prompt_carries_its_values_and_reply_format(name):
    fields = _sample(name, n_markers=6)
    text = render(name, **fields)
    for key, value in fields.items():
        if key != "goal":
            assert str(value) in text, key
    assert "JSON only" in text
    task = TEMPLATE_TASK[name]
    example = _example_reply(text)
    assert schema_errors(example, reply_schema(task, n_markers=6)) == []
    out = parse_reply(task, json.dumps(example), n_markers=6)
    assert out.status == "strict"
    if task == "predict":
        assert LAYOUT in text.splitlines()
        assert len(set(out.value.scores.values())) > 2  # the example is not one repeated score
    if name in ("explore_action", "goal_action"):
        assert "numbered 1 to 6 from left to right" in text
    if task in ("explore_action", "goal_action"):
        assert re.search(r"\b0\b[^\n]*(turn around|not really there)", text)
    if name == "goal_look":  # no markers: the action is yes (1) or no (0), parsed as a goal_action of one
        assert "no moves are marked" in text and out.value.action == 1 and out.value.box is not None
        assert parse_reply(task, json.dumps({**example, "action": 2}), n_markers=1).status != "strict"


def test_prompts_are_short_and_self_contained():
    for name in FIELDS:
        raw = template(name)
        assert len(raw.splitlines()) <= 40, name
        assert "{goal_category}" in raw and "{goal}" in raw
        assert "Goal category: {goal_category}\n" in raw


def test_predict_prompts_describe_the_rubric():
    for name in ("predict", "predict_text_image"):
        text = render(name, **_sample(name, "bed")).lower()
        for phrase in ("10", "0", "closed door", "stairs", "explored", "common sense"):
            assert phrase in text, (name, phrase)


def test_empty_paragraph_fields_leave_no_gap():
    text = render("predict", goal="sofa")
    assert "\n\n\n" not in text
    hist = render("predict_text_image", goal="sofa", history="", map_span="12").splitlines()
    k = next(i for i, line in enumerate(hist) if "earlier steps" in line)
    assert hist[k + 1] == ""  # an empty history is a blank line after its header


def test_values_are_inserted_literally():
    text = render("plan", goal="chair", previous_subtask="open {the} door", explanation="{goal} {0}")
    assert "open {the} door" in text and "{goal} {0}" in text


def test_goal_given_by_plain_name_or_key():
    assert render("stop", goal="potted plant", subtask="x") == render("stop", goal="plant", subtask="x")
    assert "Goal category: tv_monitor" in render("goal_action", goal="TV Monitor", n_markers=2)
    with pytest.raises(ValueError, match="unknown goal category 'lamp'.*tv_monitor"):
        render("stop", goal="lamp", subtask="x")


def test_missing_and_unexpected_fields_raise_naming_them():
    with pytest.raises(ValueError, match=r"missing \['explanation', 'previous_subtask'\]"):
        render("plan", goal="bed")
    with pytest.raises(ValueError, match=r"unexpected \['goal_category', 'subtask'\]"):
        render("predict", goal="bed", subtask="x", goal_category="bed")
    with pytest.raises(ValueError, match=r"missing \['goal', 'subtask'\]"):
        render("stop")


def test_bad_values_and_names_raise():
    with pytest.raises(TypeError, match="n_markers"):
        render("goal_action", goal="bed", n_markers=True)
    with pytest.raises(TypeError, match="subtask"):
        render("stop", goal="bed", subtask=None)
    with pytest.raises(ValueError, match="n_markers"):
        render("goal_action", goal="bed", n_markers=-2)
    with pytest.raises(KeyError, match="unknown prompt template 'nope'.*'predict'"):
        template("nope")
    with pytest.raises(KeyError):
        render("../pyproject", goal="bed")


def test_schema_errors_catches_each_kind_of_mismatch():
    plan = REPLY_SCHEMAS["plan"]
    assert schema_errors({"subtask": "x", "goal_flag": True}, plan) == []
    assert schema_errors({"subtask": "x"}, plan) == ["$: missing key 'goal_flag'"]
    assert schema_errors({"subtask": "x", "goal_flag": 1}, plan) == ["$.goal_flag: expected boolean, got int"]
    assert schema_errors({"subtask": "x", "goal_flag": False, "z": 1}, plan) == ["$: unexpected key 'z'"]
    assert schema_errors([], plan) == ["$: expected object, got list"]
    action = reply_schema("explore_action", n_markers=3)
    assert schema_errors({"action": True, "reason": ""}, action) == ["$.action: expected integer, got bool"]
    assert schema_errors({"action": 3.0, "reason": ""}, action) == ["$.action: expected integer, got float"]
    assert schema_errors({"action": 4, "reason": ""}, action) == ["$.action: 4 above the maximum 3"]
    assert schema_errors({"action": -1, "reason": ""}, action) == ["$.action: -1 below the minimum 0"]
    predict = REPLY_SCHEMAS["predict"]
    entry = {"angle": 30, "score": 5, "explanation": ""}
    assert schema_errors({"directions": [entry] * 5}, predict) == ["$.directions: 5 items, fewer than 6"]
    errors = schema_errors({"directions": [dict(entry, angle=45, score=11)] * 6}, predict)
    assert len(errors) == 12 and "$.directions[5].angle: 45 not one of" in errors[10]


def test_reply_schema_copies():
    capped = reply_schema("goal_action", n_markers=2)
    assert capped["properties"]["action"] == {"type": "integer", "minimum": 0, "maximum": 2}
    assert "maximum" not in REPLY_SCHEMAS["goal_action"]["properties"]["action"]
    assert reply_schema("stop", n_markers=2) == REPLY_SCHEMAS["stop"]
    with pytest.raises(KeyError):
        reply_schema("describe")


def test_jsonschema_agrees_on_the_examples():
    import jsonschema  # the test extra's: an independent validator of our schemas
    for name in FIELDS:
        task = TEMPLATE_TASK[name]
        example = _example_reply(render(name, **_sample(name)))
        jsonschema.Draft202012Validator.check_schema(REPLY_SCHEMAS[task])
        jsonschema.validate(example, reply_schema(task, n_markers=4))
        broken = dict(example, extra=1)
        assert schema_errors(broken, REPLY_SCHEMAS[task]) and not jsonschema.Draft202012Validator(
            REPLY_SCHEMAS[task]).is_valid(broken)


def test_templates_are_package_resources():
    root = importlib.resources.files("wmnav_prompts")
    shipped = {p.name for p in root.iterdir() if p.name.endswith(".txt")}
    assert shipped == {f"{n}.txt" for n in FIELDS}
    package_data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    assert "*.txt" in package_data["wmnav_prompts"]


@pytest.mark.slow
def test_templates_ship_in_the_wheel(tmp_path):
    src = tmp_path / "src"  # a copy, so the build leaves no build/ or egg-info in the checkout
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "*.pyc")
    for name in ("src", "sim", "prompts"):
        shutil.copytree(ROOT / name, src / name, ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    out = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path / "dist"),
                          str(src)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    (wheel,) = (tmp_path / "dist").glob("wmnav_plan-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for name in FIELDS:
        assert f"wmnav_prompts/{name}.txt" in names
    assert "wmnav_prompts/README.md" in names and "wmnav_plan/vlm/prompts.py" in names
