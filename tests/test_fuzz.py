"""Fuzzing with hypothesis: what reads outside input never raises anything but its own error.

- the VLM reply parser: 2,000 generated replies per task (slow; 10,000 per task, as before,
  took 5 minutes of the suite: almost all of it hypothesis drawing the replies, not the
  parser; raise PARSER_EXAMPLES for a longer run): never an exception, the value
  always valid for the task, every failure a counted fallback, never the parser's last-guard
  branch ("reader failed", which would hide a bug);
- the house loaders (ours and ProcTHOR): a HouseError with a message, or a valid house;
- the episodes reader: an EpisodeError, or a dataset whose episodes all have their goals;
- the experiment config loader: a ConfigError, or a validated ExperimentConfig.

Inputs are valid documents with random mutations (a value replaced by any JSON value, a key
dropped or added, a list cut), plus arbitrary text. `derandomize=True`: CI runs the same cases.
"""

from __future__ import annotations

import copy
import gzip
import json
import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wmnav_plan.experiment.config import ConfigError, ExperimentConfig
from wmnav_plan.vlm.parsing import ANGLES, FALLBACK_MOVE, ActionParse, ParseStats, PlanParse, PredictParse, StopParse, parse_reply
from wmnav_sim.episodes.generate import EpisodeConfig, generate_episodes
from wmnav_sim.episodes.habitat_format import dataset_from_dict, dataset_to_dict, load_dataset
from wmnav_sim.episodes.model import EpisodeError
from wmnav_sim.house.io import house_from_dict, house_to_dict, load_house, validate_house
from wmnav_sim.house.model import House, HouseError, HouseObject
from wmnav_sim.house.procthor import import_procthor
from wmnav_sim.house.shipped import shipped_house_text

from houses import rect_house

FUZZ = settings(derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much,
                                       HealthCheck.function_scoped_fixture])


def fuzz(n: int) -> settings:
    """The fuzzing settings with n examples."""
    return settings(FUZZ, max_examples=n)

# -- generic JSON values and mutations --------------------------------------------------------
SCALARS = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.integers(),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12))
JSON = st.recursive(SCALARS, lambda kids: st.one_of(st.lists(kids, max_size=4),
                                                     st.dictionaries(st.text(max_size=8), kids, max_size=4)),
                    max_leaves=12)


def _containers(doc, path=()):
    """Paths to every dict and list in a document."""
    if isinstance(doc, (dict, list)):
        yield path
        items = doc.items() if isinstance(doc, dict) else enumerate(doc)
        for k, v in items:
            yield from _containers(v, path + (k,))


def _at(doc, path):
    for k in path:
        doc = doc[k]
    return doc


@st.composite
def mutated(draw, base, n_max: int = 3):
    """`base` (a JSON document) with 1..n_max random edits."""
    doc = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, n_max))):
        paths = list(_containers(doc))
        node = _at(doc, paths[draw(st.integers(0, len(paths) - 1))])
        op = draw(st.sampled_from(["replace", "drop", "add", "cut", "numeric"]))
        if isinstance(node, dict):
            keys = sorted(node, key=str)
            if op == "add" or not keys:
                node[draw(st.text(max_size=10))] = draw(JSON)
                continue
            key = keys[draw(st.integers(0, len(keys) - 1))]
            if op == "drop":
                del node[key]
            elif op == "numeric":
                node[key] = draw(st.sampled_from([0, -1, 1e308, -1e-9, math.nan, math.inf, "1.5", True, [], {}]))
            else:
                node[key] = draw(JSON)
        elif isinstance(node, list):
            if not node or op == "add":
                node.append(draw(JSON))
            elif op == "cut":
                del node[draw(st.integers(0, len(node) - 1)):]
            elif op == "drop":
                del node[draw(st.integers(0, len(node) - 1))]
            else:
                node[draw(st.integers(0, len(node) - 1))] = draw(JSON)
    return doc


def _dumps(doc) -> str:
    return json.dumps(doc, allow_nan=True)


# -- the VLM reply parser ------------------------------------------------------------------
def _valid_reply(task: str) -> dict:
    if task == "predict":
        return {"directions": [{"angle": a, "score": 5, "explanation": "a hallway"} for a in ANGLES]}
    if task == "plan":
        return {"subtask": "go to the bedroom", "goal_flag": False}
    if task == "stop":
        return {"stop": True, "reason": "the bed is right here"}
    if task == "goal_action":
        return {"action": 2, "reason": "marker 2 ends at the bed", "box": [300, 200, 700, 800]}
    return {"action": 2, "reason": "marker 2 leads on"}


@st.composite
def replies(draw, task: str):
    """A reply text: a (mutated) JSON answer, possibly inside prose, fences, single quotes or
    cut off; or arbitrary text; or bytes-ish noise."""
    kind = draw(st.sampled_from(["json", "json", "wrapped", "cut", "quotes", "text", "prose", "jsonvalue"]))
    if kind == "text":
        return draw(st.text(max_size=300))
    if kind == "jsonvalue":
        return _dumps(draw(JSON))
    if kind == "prose":
        words = st.sampled_from(["Subtask:", "marker", "I choose", "stop", "yes", "no", "30°", "score", "{", "}",
                                 "[", "]", ":", ",", '"', "'", "angle", "10", "-3", "Goal flag: true", "\n", "```"])
        return " ".join(draw(st.lists(words, max_size=40)))
    doc = draw(st.one_of(st.just(_valid_reply(task)), mutated(_valid_reply(task))))
    text = _dumps(doc)
    if kind == "wrapped":
        text = f"{draw(st.text(max_size=40))}\n```json\n{text}\n```\n{draw(st.text(max_size=40))}"
    elif kind == "cut":
        text = text[:draw(st.integers(0, len(text)))]
    elif kind == "quotes":
        text = text.replace('"', "'").replace("true", "True").replace("false", "False")
    return text


def _check_value(task: str, value, n_markers: int) -> None:
    if task == "predict":
        assert isinstance(value, PredictParse)
        assert list(value.scores) == list(ANGLES) and all(isinstance(s, int) and 0 <= s <= 10
                                                         for s in value.scores.values())
        assert all(isinstance(e, str) for e in value.explanations.values())
    elif task == "plan":
        assert isinstance(value, PlanParse) and isinstance(value.subtask, str) and isinstance(value.goal_flag, bool)
    elif task == "stop":
        assert isinstance(value, StopParse) and isinstance(value.stop, bool) and isinstance(value.reason, str)
    else:
        assert isinstance(value, ActionParse) and isinstance(value.action, int) and not isinstance(value.action, bool)
        low = FALLBACK_MOVE if task == "explore_action" else 0
        assert value.action == low or 0 <= value.action <= n_markers


PARSER_EXAMPLES = 2_000
TASKS = ("predict", "plan", "explore_action", "goal_action", "stop")
PARSER_COUNTS: dict[str, dict[str, int]] = {}


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_reply_parser_never_raises_and_counts_every_fallback(task):
    stats = ParseStats()
    seen = {"n": 0, "fallback": 0}

    @fuzz(PARSER_EXAMPLES)
    @given(text=replies(task), n_markers=st.integers(0, 8))
    def one(text, n_markers):
        out = parse_reply(task, text, n_markers=n_markers, stats=stats)
        seen["n"] += 1
        seen["fallback"] += out.status == "fallback"
        assert out.status in ("strict", "tolerant", "fallback")
        assert "reader failed" not in out.error, out.error  # the last guard must never be needed
        _check_value(task, out.value, n_markers)
        assert (out.status == "fallback") == (not out.ok)

    one()
    assert seen["n"] >= PARSER_EXAMPLES
    assert stats.total(task) == seen["n"] and stats.total(task, "fallback") == seen["fallback"]
    counts = stats.as_dict()[task]
    assert counts["strict"] > 0 and counts["tolerant"] > 0 and counts["fallback"] > 0
    PARSER_COUNTS[task] = counts
    print(f"\n{task}: {seen['n']} replies -> {counts}")


def test_reply_parser_quick():
    """A short run of the same property in the fast suite."""
    stats = ParseStats()

    @fuzz(300)
    @given(task=st.sampled_from(TASKS), data=st.data(), n_markers=st.integers(0, 8))
    def one(task, data, n_markers):
        out = parse_reply(task, data.draw(replies(task)), n_markers=n_markers, stats=stats)
        assert "reader failed" not in out.error, out.error
        _check_value(task, out.value, n_markers)

    one()
    assert stats.total() >= 300


# -- house loaders ---------------------------------------------------------------------------
OURS = house_to_dict(rect_house([("a", "living_room", (0.0, 0.0, 4.0, 3.0)), ("b", "bedroom", (4.0, 0.0, 7.0, 3.0))],
                                [("d", "a", "b", (4.0, 1.0), (4.0, 2.0))], hid="fuzz"))
PROCTHOR = json.loads(shipped_house_text("procthor:h0023"))  # the smallest shipped house: one room


def _house_or_error(load) -> None:
    try:
        house = load()
    except HouseError as e:
        assert str(e).strip()
        return
    assert isinstance(house, House)
    validate_house(house)


@fuzz(400)
@given(doc=mutated(OURS))
def test_our_house_loader(doc):
    _house_or_error(lambda: house_from_dict(doc))


@fuzz(150)
@given(doc=mutated(PROCTHOR, n_max=2))
def test_procthor_importer(doc):
    _house_or_error(lambda: import_procthor(doc, house_id="fuzz"))


@fuzz(100)
@given(text=st.one_of(st.text(max_size=200), mutated(OURS).map(_dumps), mutated(PROCTHOR, n_max=1).map(_dumps)))
def test_load_house_from_any_file(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("house") / "h.json"
    path.write_text(text)
    _house_or_error(lambda: load_house(path))


# -- episodes reader --------------------------------------------------------------------------
def _dataset_doc() -> dict:
    house = rect_house([("a", "living_room", (0.0, 0.0, 4.0, 3.0)), ("b", "bedroom", (4.0, 0.0, 7.0, 3.0))],
                       [("d", "a", "b", (4.0, 1.0), (4.0, 2.0))],
                       [HouseObject("bed_0", "bed", (6.0, 1.5, 0.3), (1.0, 1.6, 0.6)),
                        HouseObject("sofa_0", "sofa", (1.0, 2.4, 0.4), (1.6, 0.8, 0.8))],
                       start=(2.0, 1.0, 0.0), hid="fuzz")
    ds = generate_episodes([("houses/fuzz.json", house)], EpisodeConfig(per_house=3, seed=0, max_view_points=3))
    assert ds.episodes
    return json.loads(json.dumps(dataset_to_dict(ds)))


EPISODES = _dataset_doc()


@fuzz(400)
@given(doc=mutated(EPISODES))
def test_episodes_reader(doc):
    try:
        ds = dataset_from_dict(doc)
    except EpisodeError as e:
        assert str(e).strip()
        return
    for e in ds.episodes:
        assert ds.goals_for(e) is not None
        assert all(math.isfinite(v) for v in e.start) and math.isfinite(e.geodesic_distance)


@fuzz(100)
@given(raw=st.one_of(st.binary(max_size=200), st.text(max_size=200).map(lambda t: gzip.compress(t.encode())),
                     mutated(EPISODES, n_max=1).map(lambda d: gzip.compress(_dumps(d).encode()))))
def test_load_dataset_from_any_bytes(tmp_path_factory, raw):
    path = tmp_path_factory.mktemp("eps") / "e.json.gz"
    path.write_bytes(raw)
    try:
        load_dataset(path)
    except EpisodeError as e:
        assert str(e).strip()


# -- experiment config loader --------------------------------------------------------------------
RUN_TOML = ExperimentConfig().to_toml()
TOML_WORDS = st.sampled_from(["[run]", "[agent]", "[[agent]]", "[agent.overrides]", "[episodes]", "name", "agent", "preset", "=", '"wmnav"', '"f"', "width",
                              "320", "-1", "true", "1e9", "max_steps", "house", '"procthor:h0000"', "\n", "#", "'",
                              "rooms", "13", "[", "]", "{", "}", ".", "seed", "nan", "inf"])


@fuzz(400)
@given(text=st.one_of(st.text(max_size=200), st.lists(TOML_WORDS, max_size=30).map(" ".join),
                      st.tuples(st.integers(0, len(RUN_TOML)), st.text(max_size=20)).map(
                          lambda c: RUN_TOML[:c[0]] + c[1] + RUN_TOML[c[0]:]),
                      st.lists(st.sampled_from(RUN_TOML.splitlines()), max_size=20).map("\n".join)))
def test_run_config_loader(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("cfg") / "config.toml"
    path.write_text(text)
    try:
        cfg = ExperimentConfig.load(Path(path))
    except ConfigError as e:
        assert str(e).strip()
        return
    cfg.validate()
