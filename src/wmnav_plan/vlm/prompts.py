"""VLM prompt templates (files of the package `wmnav_prompts`) and the JSON reply schemas.

Templates are `str.format` texts with named fields. Every template uses `{goal}` (the goal's
plain name, "TV monitor") and `{goal_category}` (its key, "tv_monitor", for the
machine-readable `Goal category: <key>` line). Callers pass one field for both: `goal=` with
the category key (a plain name is accepted too); `render` fills the two. So the caller-facing
fields of a template (`template_fields`) contain `goal`, never `goal_category`. The panorama's
layout and angles (`VOCABULARY_FIELDS`) are filled by `render` too.
"""

from __future__ import annotations

import copy
import functools
import importlib.resources
import re
import string
from typing import Any

from wmnav_plan.vocabulary import GOAL_NAMES, MOSAIC_SHAPE, PANORAMA_ANGLES

TEMPLATE_TASK: dict[str, str] = {
    "predict": "predict",
    "predict_text_image": "predict",
    "plan_first": "plan",
    "plan": "plan",
    "explore_action": "explore_action",
    "goal_action": "goal_action",
    "goal_look": "goal_action",
    "stop": "stop",
}
"""Template name -> the reply task (key of REPLY_SCHEMAS, `VLMRequest.task`) it asks for."""

PACKAGE = "wmnav_prompts"
"""The package the template files ship in."""

_ROWS = [PANORAMA_ANGLES[r * MOSAIC_SHAPE[1]:(r + 1) * MOSAIC_SHAPE[1]] for r in range(MOSAIC_SHAPE[0])]
VOCABULARY_FIELDS: dict[str, str] = {
    "mosaic_layout": f"{MOSAIC_SHAPE[0]}x{MOSAIC_SHAPE[1]}",
    "angles": " ".join(map(str, PANORAMA_ANGLES)),
    "top_row_angles": ", ".join(map(str, _ROWS[0])),
    "bottom_row_angles": ", ".join(map(str, _ROWS[-1])),
    "first_angle": str(PANORAMA_ANGLES[0]),
    "last_angle": str(PANORAMA_ANGLES[-1]),
}
"""Fields every template may use that `render` fills from `wmnav_plan.vocabulary` (the
panorama's mosaic layout and angles); callers never pass them."""
_DERIVED = "goal_category"
_FILLED = {_DERIVED, *VOCABULARY_FIELDS}


def _reason_object(key: str, key_schema: dict) -> dict:
    return {
        "type": "object",
        "properties": {key: key_schema, "reason": {"type": "string"}},
        "required": [key, "reason"],
        "additionalProperties": False,
    }


BOX_SCALE = 1000
"""A goal box's coordinates run 0..BOX_SCALE across the image (left to right, top to bottom)."""


def _with_box(schema: dict) -> dict:
    """`schema` with "box": [left, top, right, bottom], integers 0..BOX_SCALE ([0, 0, 0, 0]
    for none). Required, so that strict structured-output modes (all properties required)
    take the schema; a reply without it still parses tolerantly."""
    schema["properties"]["box"] = {"type": "array", "minItems": 4, "maxItems": 4,
                                   "items": {"type": "integer", "minimum": 0, "maximum": BOX_SCALE}}
    schema["required"].append("box")
    return schema


REPLY_SCHEMAS: dict[str, dict] = {
    "predict": {
        "type": "object",
        "properties": {
            "directions": {
                "type": "array",
                "minItems": 6,
                "maxItems": 6,
                "items": {
                    "type": "object",
                    "properties": {
                        "angle": {"type": "integer", "enum": list(PANORAMA_ANGLES)},
                        "score": {"type": "integer", "minimum": 0, "maximum": 10},
                        "explanation": {"type": "string"},
                    },
                    "required": ["angle", "score", "explanation"],
                    "additionalProperties": False,
                },
            }
        },
        "required": ["directions"],
        "additionalProperties": False,
    },
    "plan": {
        "type": "object",
        "properties": {"subtask": {"type": "string"}, "goal_flag": {"type": "boolean"}},
        "required": ["subtask", "goal_flag"],
        "additionalProperties": False,
    },
    "explore_action": _reason_object("action", {"type": "integer", "minimum": 0}),
    "goal_action": _with_box(_reason_object("action", {"type": "integer", "minimum": 0})),
    "stop": _reason_object("stop", {"type": "boolean"}),
}
"""Task -> JSON schema of its reply (the subset: type, properties, required,
additionalProperties false, items, minItems, maxItems, enum, minimum, maximum). The action
schemas have no upper bound; `reply_schema(task, n_markers=n)` adds it."""


def reply_schema(task: str, *, n_markers: int | None = None) -> dict:
    """A copy of the task's schema; for the action tasks `n_markers` caps the action."""
    if task not in REPLY_SCHEMAS:
        raise KeyError(f"unknown VLM task {task!r}; known: {sorted(REPLY_SCHEMAS)}")
    schema = copy.deepcopy(REPLY_SCHEMAS[task])
    if n_markers is not None and task in ("explore_action", "goal_action"):
        schema["properties"]["action"]["maximum"] = int(n_markers)
    return schema


def schema_errors(value: Any, schema: dict, path: str = "$") -> list[str]:
    """Where `value` breaks `schema` (the subset REPLY_SCHEMAS uses); [] when it conforms.
    Booleans are not integers or numbers here, and 7.0 is not an integer."""
    kind = schema.get("type")
    checks = {
        "object": lambda v: isinstance(v, dict),
        "array": lambda v: isinstance(v, list),
        "string": lambda v: isinstance(v, str),
        "boolean": lambda v: isinstance(v, bool),
        "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
        "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
    }
    if kind is not None and not checks[kind](value):
        return [f"{path}: expected {kind}, got {type(value).__name__}"]
    errors: list[str] = []
    if "enum" in schema and value not in schema["enum"]:
        errors.append(f"{path}: {value!r} not one of {schema['enum']}")
    if "minimum" in schema and value < schema["minimum"]:
        errors.append(f"{path}: {value!r} below the minimum {schema['minimum']}")
    if "maximum" in schema and value > schema["maximum"]:
        errors.append(f"{path}: {value!r} above the maximum {schema['maximum']}")
    if isinstance(value, dict):
        props = schema.get("properties", {})
        errors += [f"{path}: missing key {k!r}" for k in schema.get("required", []) if k not in value]
        if schema.get("additionalProperties", True) is False:
            errors += [f"{path}: unexpected key {k!r}" for k in value if k not in props]
        for k, sub in props.items():
            if k in value:
                errors += schema_errors(value[k], sub, f"{path}.{k}")
    if isinstance(value, list):
        if len(value) < schema.get("minItems", 0):
            errors.append(f"{path}: {len(value)} items, fewer than {schema['minItems']}")
        if "maxItems" in schema and len(value) > schema["maxItems"]:
            errors.append(f"{path}: {len(value)} items, more than {schema['maxItems']}")
        if "items" in schema:
            for i, item in enumerate(value):
                errors += schema_errors(item, schema["items"], f"{path}[{i}]")
    return errors


# -- templates -------------------------------------------------------------------------------
@functools.cache
def template_names() -> tuple[str, ...]:
    """Names of the shipped templates (file names without `.txt`), sorted."""
    root = importlib.resources.files(PACKAGE)
    return tuple(sorted(p.name[:-4] for p in root.iterdir() if p.name.endswith(".txt")))


@functools.cache
def template(name: str) -> str:
    """The raw text of template `name`. Raises KeyError for an unknown name."""
    names = template_names()
    if name not in names:
        raise KeyError(f"unknown prompt template {name!r}; known: {list(names)}")
    return importlib.resources.files(PACKAGE).joinpath(f"{name}.txt").read_text(encoding="utf-8")


@functools.cache
def _placeholders(name: str) -> frozenset[str]:
    found = set()
    for _, field, spec, conversion in string.Formatter().parse(template(name)):
        if field is None:
            continue
        if not field.isidentifier() or spec or conversion:
            raise ValueError(f"template {name!r}: placeholder {{{field}}} must be a plain name")
        found.add(field)
    return frozenset(found)


def template_fields(name: str) -> set[str]:
    """The fields a caller passes to `render(name, ...)` (always including `goal`)."""
    return (set(_placeholders(name)) - _FILLED) | {"goal"}


def goal_category(goal: str) -> str:
    """The category key for a key or a plain name ("TV monitor" -> "tv_monitor")."""
    if goal in GOAL_NAMES:
        return goal
    by_name = {v.lower(): k for k, v in GOAL_NAMES.items()}
    if goal.strip().lower() in by_name:
        return by_name[goal.strip().lower()]
    raise ValueError(f"unknown goal category {goal!r}; known: {sorted(GOAL_NAMES)}")


def render(name: str, **fields: str | int) -> str:
    """Template `name` filled in. `goal` is a category key (or plain name); the text gets the
    plain name and the `Goal category:` line the key. Raises KeyError for an unknown template,
    ValueError for missing, unexpected or invalid fields, TypeError for non-text values."""
    wanted = template_fields(name)
    missing, extra = sorted(wanted - fields.keys()), sorted(fields.keys() - wanted)
    if missing or extra:
        parts = ([f"missing {missing}"] if missing else []) + ([f"unexpected {extra}"] if extra else [])
        raise ValueError(f"template {name!r}: {', '.join(parts)} (fields: {sorted(wanted)})")
    for key, value in fields.items():
        if isinstance(value, bool) or not isinstance(value, (str, int)):
            raise TypeError(f"template {name!r}: field {key!r} must be str or int, got {type(value).__name__}")
    if "n_markers" in fields and (not isinstance(fields["n_markers"], int) or fields["n_markers"] < 0):
        raise ValueError(f"template {name!r}: n_markers must be an int >= 0, got {fields['n_markers']!r}")
    key = goal_category(str(fields["goal"]))
    values = {**fields, **VOCABULARY_FIELDS, "goal": GOAL_NAMES[key], _DERIVED: key}
    text = template(name).format(**{k: values[k] for k in _placeholders(name)})
    text = re.sub(r"\n[ \t]*\n(?:[ \t]*\n)+", "\n\n", text)  # an empty paragraph field leaves no gap
    return text.strip() + "\n"
