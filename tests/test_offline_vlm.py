"""The offline VLM on crafted semantic images: every task's decision, the reply format, the
seeded noise rates, and that it reads nothing but the request."""

from __future__ import annotations

import ast
import importlib.util
import inspect
import json
from pathlib import Path

import numpy as np
import pytest

from wmnav_plan.interfaces import VLM, CameraView, Marker, Panorama, SemanticLabel, VLMImage, VLMRequest
from wmnav_plan.viz.mosaic import panorama_mosaic, semantic_mosaic
from wmnav_plan.vlm.errors import VLMError
from wmnav_plan.vlm.offline import OfflineVLM, OfflineVLMConfig
from wmnav_plan.vlm.parsing import parse_reply
from wmnav_plan.vlm.priors import GOAL_CATEGORIES, load_priors
from wmnav_plan.vlm.prompts import render
from wmnav_plan.vlm.prompt_reading import history_entries, previous_subtask
from wmnav_plan.vlm.offline_world import seen_rooms
from wmnav_plan.vlm.scene_reading import read_scene

ROOT = Path(__file__).resolve().parents[1]
VLM_DIR = ROOT / "src" / "wmnav_plan" / "vlm"

# label ids of the crafted scenes
BG, F_BED, F_KIT, W_BED, W_KIT, BED, DRESSER, FRIDGE, F_LIV, W_LIV, COUNTER, TV = range(12)
LABELS: dict[int, SemanticLabel] = {
    F_BED: SemanticLabel("floor", room_type="bedroom"),
    F_KIT: SemanticLabel("floor", room_type="kitchen"),
    W_BED: SemanticLabel("wall", room_type="bedroom"),
    W_KIT: SemanticLabel("wall", room_type="kitchen"),
    BED: SemanticLabel("object", category="bed", instance="bed|1"),
    DRESSER: SemanticLabel("object", category="dresser", instance="dresser|1"),
    FRIDGE: SemanticLabel("object", category="fridge", instance="fridge|1"),
    F_LIV: SemanticLabel("floor", room_type="living_room"),
    W_LIV: SemanticLabel("wall", room_type="living_room"),
    COUNTER: SemanticLabel("object", category="counter", instance="counter|1"),
    TV: SemanticLabel("object", category="tv_monitor", instance="tv|1"),
}
ANGLES = (30, 90, 150, 210, 270, 330)


# -- crafted images -------------------------------------------------------------------------
def room(h: int, w: int, floor: int, wall: int, horizon: float = 0.45) -> np.ndarray:
    """Wall above `horizon` (fraction of the height), floor below."""
    img = np.full((h, w), floor, dtype=np.int32)
    img[: int(h * horizon)] = wall
    return img


def put(img: np.ndarray, label: int, v0: float, v1: float, u0: float, u1: float) -> np.ndarray:
    """Fill the box of fractional rows v0..v1 and columns u0..u1 with `label`."""
    h, w = img.shape
    img[int(v0 * h):int(v1 * h), int(u0 * w):int(u1 * w)] = label
    return img


def doorway(img: np.ndarray, floor: int, wall: int, u0: float = 0.4, u1: float = 0.6) -> np.ndarray:
    """An opening in the wall showing another room's wall and floor."""
    put(img, wall, 0.0, 0.45, u0, u1)
    return put(img, floor, 0.3, 0.45, u0, u1)


def open_far(img: np.ndarray, u0: float = 0.35, u1: float = 0.65) -> np.ndarray:
    """Open space beyond the floor in columns u0..u1 (no wall seen there: the room goes on)."""
    h, w = img.shape
    wall = img[0, int(u0 * w)]
    cols = slice(int(u0 * w), int(u1 * w))
    img[:, cols] = np.where(img[:, cols] == wall, BG, img[:, cols])
    return img


def bedroom(h=240, w=320):
    return put(room(h, w, F_BED, W_BED), DRESSER, 0.3, 0.5, 0.7, 0.9)


def kitchen(h=240, w=320):
    return put(room(h, w, F_KIT, W_KIT), FRIDGE, 0.1, 0.55, 0.75, 0.95)


def wall_only(h=240, w=320):
    return np.full((h, w), W_KIT, dtype=np.int32)


def with_bed(img: np.ndarray, close: bool = False) -> np.ndarray:
    if close:
        return put(img, BED, 0.45, 1.0, 0.15, 0.85)
    return put(img, BED, 0.4, 0.5, 0.45, 0.55)


def mosaic(tiles: list[np.ndarray]) -> np.ndarray:
    return np.vstack([np.hstack(tiles[:3]), np.hstack(tiles[3:])])


def image(sem: np.ndarray, markers: tuple[Marker, ...] = ()) -> VLMImage:
    return VLMImage(rgb=np.zeros(sem.shape + (3,), np.uint8), semantic=sem, labels=dict(LABELS), markers=markers)


def prompt(task: str, goal: str = "bed", **fields) -> str:
    """A rendered template of the task (wmnav_plan.vlm.prompts), the text a VLM receives."""
    name = {"predict": "predict", "plan": "plan"}.get(task, task)
    defaults = {"predict": {}, "plan": {"explanation": "", "previous_subtask": ""},
                "explore_action": {"subtask": "", "n_markers": 0}, "goal_action": {"n_markers": 0}, "goal_look": {},
                "stop": {"subtask": ""}, "predict_text_image": {"history": "", "map_span": "12"}}[fields.pop("template", name)]
    return render(fields.pop("name", name), goal=goal, **{**defaults, **fields})


def ask(vlm: OfflineVLM, task: str, img: VLMImage, goal: str = "bed", **fields) -> dict:
    text = vlm.complete(VLMRequest(task, prompt(task, goal, **fields), [img])).text
    return json.loads(text)


def scores(reply: dict) -> dict[int, int]:
    return {d["angle"]: d["score"] for d in reply["directions"]}


def shape_ok(task: str, obj) -> bool:
    """The documented reply shape, checked locally (independent of the parser)."""
    if not isinstance(obj, dict):
        return False
    if task == "predict":
        ds = obj.get("directions")
        return (set(obj) == {"directions"} and isinstance(ds, list) and [d.get("angle") for d in ds] == list(ANGLES)
                and all(set(d) == {"angle", "score", "explanation"} and type(d["score"]) is int
                        and 0 <= d["score"] <= 10 and isinstance(d["explanation"], str) and d["explanation"]
                        for d in ds))
    if task == "plan":
        return set(obj) == {"subtask", "goal_flag"} and isinstance(obj["subtask"], str) and \
            type(obj["goal_flag"]) is bool
    if task == "explore_action":
        return set(obj) == {"action", "reason"} and type(obj["action"]) is int and isinstance(obj["reason"], str)
    if task == "goal_action":
        box = obj.get("box")
        return (set(obj) == {"action", "reason", "box"} and type(obj["action"]) is int
                and isinstance(obj["reason"], str) and isinstance(box, list) and len(box) == 4
                and all(type(x) is int and 0 <= x <= 1000 for x in box)
                and (box == [0, 0, 0, 0] if obj["action"] == 0 else box[0] < box[2] and box[1] < box[3]))
    if task == "stop":
        return set(obj) == {"stop", "reason"} and type(obj["stop"]) is bool and isinstance(obj["reason"], str)
    return False


def well_formed(task: str, text: str) -> bool:
    try:
        return shape_ok(task, json.loads(text))
    except json.JSONDecodeError:
        return False


# -- priors ---------------------------------------------------------------------------------
def test_priors_table_is_complete_and_commonsense():
    pri = load_priors()
    for r in ("bedroom", "bathroom", "kitchen", "living_room", "dining_room", "hallway"):
        for g in GOAL_CATEGORIES:
            assert 0.0 < pri.room(r, g) < 1.0
    assert pri.best_room("bed") == "bedroom" and pri.best_room("toilet") == "bathroom"
    assert pri.best_room("sofa") == "living_room"
    assert pri.obj("dresser", "bed") > pri.obj("fridge", "bed")
    assert len({pri.room(r, "plant") for r in pri.room_table}) == 1  # flat, documented
    prov = pri.provenance
    assert "ProcTHOR" in prov["source"] and prov["date"] and prov["rooms_per_type"]["bedroom"] > 0


def test_packaged_priors_are_what_make_priors_computes(tmp_path):
    spec = importlib.util.spec_from_file_location("make_priors", ROOT / "bench" / "make_priors.py")
    make_priors = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make_priors)
    packaged = json.loads((VLM_DIR / "data" / "priors.json").read_text())
    packaged["provenance"].pop("date")
    # always: the computation on the 8 ProcTHOR houses shipped with wmnav_sim (a subset of the
    # source) gives a table of the same shape and the same most likely room per goal
    from importlib.resources import files

    data = Path(str(files("wmnav_sim") / "data"))
    small = make_priors.compute(data / "procthor_houses", data / "procthor_assets.json")
    assert small.keys() == packaged.keys() and small["room"].keys() == packaged["room"].keys()
    assert set(small["object"]) <= set(packaged["object"])
    (tmp_path / "small.json").write_text(json.dumps(small))
    assert all(load_priors(tmp_path / "small.json").best_room(g) == load_priors().best_room(g)
               for g in ("bed", "toilet", "sofa"))
    # exactly reproducible from the 60 source houses, on machines that have them
    if (make_priors.SHARED / "houses").is_dir():
        fresh = make_priors.compute(make_priors.SHARED / "houses", make_priors.SHARED / "assets.json")
        fresh["provenance"].pop("date")
        assert fresh == packaged
    assert load_priors().object_support("dresser") == packaged["provenance"]["rooms_with_object"]["dresser"] > 10


# -- scene reading ---------------------------------------------------------------------------
def test_scene_reading_fractions_rooms_and_goal_geometry():
    sem = room(100, 200, F_KIT, W_KIT, horizon=0.4)  # rows 0..39 wall
    doorway(sem, F_BED, W_BED, 0.0, 0.25)  # cols 0..49: bedroom wall 0..44, bedroom floor 30..44
    put(sem, BED, 0.8, 1.0, 0.5, 0.6)  # rows 80..99, cols 100..119
    r = read_scene(sem, LABELS, "bed")
    assert r.current_room == "kitchen" and r.dominant_room == "kitchen"
    # room types come from floor pixels only: walls carry none a camera could see
    assert r.room_frac["bedroom"] == pytest.approx(15 * 50 / 20000)
    assert r.other_rooms == {"bedroom": pytest.approx(15 * 50 / 20000)}
    assert r.floor_room_frac["bedroom"] == pytest.approx(15 * 50 / 20000)
    assert r.lower_floor_frac == pytest.approx(1 - 400 / 10000)
    assert r.goal_pixels == 400 and r.goal_visible and r.goal_bottom == 1.0 and r.goal_base == 1.0
    assert r.goal_center == pytest.approx((109.5, 89.5))
    assert r.object_frac == {"bed": pytest.approx(0.02)} and r.instance_frac == {"bed|1": pytest.approx(0.02)}
    far = read_scene(put(room(100, 200, F_BED, W_BED), BED, 0.45, 0.6, 0.4, 0.6), LABELS, "bed")
    assert far.goal_bottom == pytest.approx(0.6) and far.goal_base == pytest.approx(0.6)
    # a TV on the wall: the floor line below it gives its distance, not its lower edge
    tv = read_scene(put(room(100, 200, F_LIV, W_LIV, horizon=0.7), TV, 0.2, 0.4, 0.3, 0.7), LABELS, "tv_monitor")
    assert tv.goal_bottom == pytest.approx(0.4) and tv.goal_base == pytest.approx(0.7)


# -- predict ---------------------------------------------------------------------------------
def test_predict_scores_goal_wall_and_commonsense():
    tiles = [with_bed(bedroom()), wall_only(), bedroom(), open_far(kitchen()), room(240, 320, F_KIT, W_KIT),
             doorway(kitchen(), F_BED, W_BED)]
    vlm = OfflineVLM()
    reply = ask(vlm, "predict", image(mosaic(tiles)))
    s = scores(reply)
    assert shape_ok("predict", reply)
    assert s[30] == 10
    assert s[90] == 0
    assert s[150] > s[210] >= 1 and s[150] <= 9  # a dresser: a bed is likely near it
    assert s[270] == 0  # a plain kitchen seen to its walls: seen, and without the goal
    assert s[330] > s[210]  # the doorway into a bedroom beats a kitchen going on
    expl = {d["angle"]: d["explanation"] for d in reply["directions"]}
    assert "bedroom" in expl[150] and "dresser" in expl[150]
    assert "wall" in expl[90]
    assert "doorway to a bedroom" in expl[330]
    assert "seen to its walls" in expl[270] and "kitchen" in expl[270]


def test_predict_a_room_seen_whole_without_the_goal_scores_zero():
    """The paper's CVM: regions seen and found without the goal get 0; a room that goes on
    (open space beyond its floor) or shows an opening keeps a commonsense score."""
    vlm = OfflineVLM()
    tiles = [room(240, 320, F_LIV, W_LIV), open_far(room(240, 320, F_LIV, W_LIV)),
             doorway(room(240, 320, F_LIV, W_LIV), F_BED, W_BED, 0.3, 0.7), bedroom(), kitchen(), wall_only()]
    s = scores(ask(vlm, "predict", image(mosaic(tiles))))
    assert s[30] == 0 and s[90] >= 1 and s[150] >= 1
    assert s[210] >= 1  # a dresser in view: a bed is likely near it, not "seen empty"
    # the robot stands in the living room (most floor around it): a kitchen filling a tile is
    # a room looked into from outside, not seen whole - it keeps a commonsense score
    assert s[270] >= 1
    # the same rule for another goal: the living room seen to its walls holds no sofa there
    s = scores(ask(vlm, "predict", image(mosaic(tiles)), goal="sofa"))
    assert s[30] == 0 and s[90] >= 1


def test_predict_current_room_is_the_panoramas_not_the_tiles():
    """Standing at a threshold: one tile's bottom band shows the next room, the panorama's
    shows the current one; the tile must not count its own room as "another room"."""
    vlm = OfflineVLM()
    threshold = open_far(room(240, 320, F_BED, W_BED))
    threshold[int(0.85 * 240):] = F_KIT  # the kitchen floor under the robot at the bottom edge
    tiles = [threshold] + [open_far(room(240, 320, F_KIT, W_KIT)) for _ in range(5)]
    from wmnav_plan.vlm.offline_world import with_current_room

    readings = with_current_room([read_scene(t, LABELS, "bed") for t in tiles])
    assert all(r.current_room == "kitchen" for r in readings)
    assert readings[0].other_rooms.keys() == {"bedroom"}
    expl = {d["angle"]: d["explanation"] for d in ask(vlm, "predict", image(mosaic(tiles)))["directions"]}
    assert "doorway to a bedroom" in expl[30]


def test_predict_history_lowers_recently_explored_rooms():
    tiles = [open_far(t) for t in (kitchen(), bedroom(), kitchen(), bedroom(), kitchen(), bedroom())]
    vlm = OfflineVLM()
    base = scores(ask(vlm, "predict", image(mosaic(tiles)), goal="sofa"))
    history = "\n".join([  # the agent's style: the chosen direction's explanation
        "Step 1: went towards 90 degrees (score 2): I see a kitchen floor and a fridge; sofas are unlikely in kitchens.",
        "Step 2: went towards 30 degrees (score 3): I see a kitchen floor and a doorway to a bedroom; sofas are "
        "unlikely in bedrooms.",
        "Step 3: went towards 330 degrees (score 2): I see a kitchen floor and a counter."])
    text = prompt("predict", "sofa", name="predict_text_image", template="predict_text_image", history=history)
    assert len(history_entries(text)) == 3
    after = scores(json.loads(vlm.complete(VLMRequest("predict", text, [image(mosaic(tiles))])).text))
    for a in (30, 150, 270):  # kitchen tiles: named as seen in all three entries
        assert after[a] < base[a] or base[a] == 1
    for a in (90, 210, 330):  # the bedroom was only seen beyond a doorway: no penalty
        assert after[a] == base[a]
    assert max(after, key=after.get) in (90, 210, 330)


def test_seen_rooms_skips_rooms_beyond_doorways():
    assert seen_rooms("I see a kitchen floor and a doorway to a bedroom.") == {"kitchen"}
    assert seen_rooms("go through the doorway towards the living room") == set()
    assert seen_rooms("explore the hallway") == {"hallway"}
    assert seen_rooms("I see a hallway floor; beds are likely in bedrooms.") == {"hallway"}


# -- plan -----------------------------------------------------------------------------------
def test_plan_flag_exactly_when_goal_visible():
    vlm = OfflineVLM()
    seen = ask(vlm, "plan", image(with_bed(bedroom(480, 640))))
    assert seen["goal_flag"] is True and "bed" in seen["subtask"]
    unseen = ask(vlm, "plan", image(bedroom(480, 640)))
    assert unseen["goal_flag"] is False and "bedroom" in unseen["subtask"]
    tiny = put(bedroom(480, 640), BED, 0.4, 0.41, 0.5, 0.51)  # 0.01% of the image: not "visible"
    assert ask(vlm, "plan", image(tiny))["goal_flag"] is False


def test_plan_subtask_doorway_and_previous():
    vlm = OfflineVLM()
    door = doorway(kitchen(480, 640), F_BED, W_BED)
    reply = ask(vlm, "plan", image(door), previous_subtask="explore the kitchen")
    assert reply["subtask"] == "go through the doorway towards the bedroom" and not reply["goal_flag"]
    prev = "go through the open doorway towards the bedroom on the left"
    assert ask(vlm, "plan", image(door), previous_subtask=prev)["subtask"] == prev
    blank = ask(vlm, "plan", image(wall_only(480, 640)), previous_subtask=prev)
    assert blank["subtask"] == prev
    text = prompt("plan", previous_subtask=prev)
    assert previous_subtask(text) == prev


# -- explore_action ---------------------------------------------------------------------------
def test_explore_prefers_the_doorway_into_a_likely_room():
    sem = doorway(kitchen(480, 640), F_BED, W_BED, 0.45, 0.6)
    markers = (Marker(1, 100, 400), Marker(2, 330, 190), Marker(3, 560, 420))
    vlm = OfflineVLM()
    reply = ask(vlm, "explore_action", image(sem, markers), n_markers=3)
    assert reply["action"] == 2, reply
    # one room, no doorway: the farther marker (higher in the image) explores more
    sem2 = kitchen(480, 640)
    far_near = (Marker(1, 200, 300), Marker(2, 400, 450))
    assert ask(vlm, "explore_action", image(sem2, far_near), n_markers=2)["action"] == 1


def test_explore_avoids_walls_and_turns_around_when_all_poor():
    sem = room(480, 640, F_BED, W_BED, horizon=0.5)
    vlm = OfflineVLM()
    on_wall = (Marker(1, 100, 100), Marker(2, 500, 380))
    assert ask(vlm, "explore_action", image(sem, on_wall), n_markers=2)["action"] == 2
    all_wall = (Marker(1, 100, 100), Marker(2, 500, 120))
    assert ask(vlm, "explore_action", image(sem, all_wall), n_markers=2)["action"] == 0
    assert ask(vlm, "explore_action", image(sem, ()), n_markers=0)["action"] == 0


def test_explore_follows_the_subtask_room():
    sem = room(480, 640, F_LIV, W_LIV)
    doorway(sem, F_KIT, W_KIT, 0.1, 0.25)
    doorway(sem, F_BED, W_BED, 0.75, 0.9)
    markers = (Marker(1, 110, 200), Marker(2, 530, 200))
    vlm = OfflineVLM()
    assert ask(vlm, "explore_action", image(sem, markers), goal="chair", n_markers=2,
               subtask="go through the doorway towards the kitchen")["action"] == 1


def test_explore_heads_towards_a_goal_in_view_that_no_marker_reaches():
    sem = put(bedroom(480, 640), BED, 0.35, 0.4, 0.8, 0.9)  # small and far off, on the right
    markers = (Marker(1, 100, 300), Marker(2, 450, 330))    # neither ends at it
    vlm = OfflineVLM()
    reply = ask(vlm, "explore_action", image(sem, markers), n_markers=2)
    assert reply["action"] == 2 and "towards the bed" in reply["reason"], reply
    # without the bed the farther marker wins
    assert ask(vlm, "explore_action", image(bedroom(480, 640), markers), n_markers=2)["action"] == 1


# -- goal_action -----------------------------------------------------------------------------
def test_goal_action_picks_the_marker_at_the_goal():
    sem = put(bedroom(480, 640), BED, 0.5, 0.7, 0.55, 0.85)  # rows 240..335, cols 352..543
    markers = (Marker(1, 150, 400), Marker(2, 450, 345), Marker(3, 600, 420))
    vlm = OfflineVLM()
    reply = ask(vlm, "goal_action", image(sem, markers), n_markers=3)
    assert reply["action"] == 2 and reply["box"] == [550, 500, 850, 700]  # the bed's pixels
    away = (Marker(1, 150, 400), Marker(2, 600, 440))  # none ends at the bed: the closest one
    assert ask(vlm, "goal_action", image(sem, away), n_markers=2) == {
        "action": 2, "reason": "The bed is in view; marker 2 is the move closest to it.", "box": [550, 500, 850, 700]}
    assert ask(vlm, "goal_action", image(bedroom(480, 640), markers), n_markers=3) == {
        "action": 0, "reason": "There is no bed in this view after all.", "box": [0, 0, 0, 0]}


def test_goal_action_boxes_the_instance_its_marker_points_at():
    other = 20  # a second bed
    sem = put(put(bedroom(480, 640), BED, 0.5, 0.7, 0.05, 0.3), other, 0.5, 0.7, 0.6, 0.9)
    labels = {**LABELS, other: SemanticLabel("object", category="bed", instance="bed|2")}
    for number, u, box in ((1, 100, [50, 500, 300, 700]), (2, 480, [600, 500, 900, 700])):
        img = VLMImage(rgb=np.zeros(sem.shape + (3,), np.uint8), semantic=sem, labels=labels,
                       markers=(Marker(number, u, 345),))
        assert ask(OfflineVLM(), "goal_action", img, n_markers=1) == {
            "action": number, "reason": f"Marker {number} ends on the floor right at the bed.", "box": box}


def test_goal_action_on_the_floor_below_a_wall_tv():
    sem = put(room(480, 640, F_LIV, W_LIV, horizon=0.7), TV, 0.2, 0.4, 0.35, 0.65)  # floor from row 336
    markers = (Marker(1, 100, 420), Marker(2, 320, 340), Marker(3, 560, 400))
    vlm = OfflineVLM()
    assert ask(vlm, "goal_action", image(sem, markers), goal="tv_monitor", n_markers=3)["action"] == 2
    far = ask(vlm, "goal_action", image(sem, markers[::2]), goal="tv_monitor", n_markers=2)
    assert far["action"] in (1, 2) and far["box"] == [350, 200, 650, 400]  # the TV, not the floor below


def test_the_marker_free_look_says_whether_the_goal_is_there_and_boxes_the_nearest():
    """goal_look (an image without markers): 1 with the box of the instance nearest the
    bottom centre (in front of the robot), 0 without the goal; the detection noise flips it."""
    other = 20  # a second bed, farther off (higher in the image)
    sem = put(put(bedroom(480, 640), BED, 0.6, 1.0, 0.3, 0.7), other, 0.3, 0.4, 0.8, 0.95)
    labels = {**LABELS, other: SemanticLabel("object", category="bed", instance="bed|2")}
    img = VLMImage(rgb=np.zeros(sem.shape + (3,), np.uint8), semantic=sem, labels=labels)
    look = ask(OfflineVLM(), "goal_action", img, name="goal_look", template="goal_look")
    assert look["action"] == 1 and look["box"] == [300, 600, 700, 1000] and shape_ok("goal_action", look)
    empty = ask(OfflineVLM(), "goal_action", image(bedroom(480, 640)), name="goal_look", template="goal_look")
    assert empty["action"] == 0 and shape_ok("goal_action", empty)
    missing = OfflineVLM(OfflineVLMConfig(missed_detection_prob=1.0))
    assert ask(missing, "goal_action", img, name="goal_look", template="goal_look")["action"] == 0
    seeing = OfflineVLM(OfflineVLMConfig(false_detection_prob=1.0))
    assert ask(seeing, "goal_action", image(bedroom(480, 640)), name="goal_look", template="goal_look") == {
        "action": 1, "reason": "A bed is right in front of the robot.", "box": [0, 0, 0, 0]}


# -- stop ------------------------------------------------------------------------------------
def test_stop_on_a_close_goal_only():
    vlm = OfflineVLM()
    assert ask(vlm, "stop", image(with_bed(bedroom(480, 640), close=True)))["stop"] is True
    assert ask(vlm, "stop", image(with_bed(bedroom(480, 640))))["stop"] is False
    assert ask(vlm, "stop", image(bedroom(480, 640)))["stop"] is False
    mid = put(bedroom(480, 640), BED, 0.45, 0.7, 0.35, 0.65)  # 2 m-ish: lower edge at 0.7
    assert ask(vlm, "stop", image(mid))["stop"] is False
    # a TV on a wall: judged by the floor line below it, not by its own lower edge
    near_tv = put(room(480, 640, F_LIV, W_LIV, horizon=0.95), TV, 0.2, 0.5, 0.2, 0.8)
    far_tv = put(room(480, 640, F_LIV, W_LIV, horizon=0.6), TV, 0.3, 0.45, 0.4, 0.6)
    assert ask(vlm, "stop", image(near_tv), goal="tv_monitor")["stop"] is True
    assert ask(vlm, "stop", image(far_tv), goal="tv_monitor")["stop"] is False
    # its floor line 0.88 of the way down: about 1.1 m off, outside the success distance
    tv_11 = put(room(480, 640, F_LIV, W_LIV, horizon=0.88), TV, 0.2, 0.5, 0.2, 0.8)
    assert ask(vlm, "stop", image(tv_11), goal="tv_monitor")["stop"] is False


# -- reply format, tokens, errors -------------------------------------------------------------
def _requests() -> list[VLMRequest]:
    tiles = [with_bed(bedroom(120, 160)), wall_only(120, 160), bedroom(120, 160), kitchen(120, 160),
             kitchen(120, 160), bedroom(120, 160)]
    view = with_bed(bedroom(240, 320), close=True)
    marks = (Marker(1, 75, 200), Marker(2, 160, 235), Marker(3, 300, 210))
    return [VLMRequest("predict", prompt("predict"), [image(mosaic(tiles))]),
            VLMRequest("plan", prompt("plan"), [image(view)]),
            VLMRequest("explore_action", prompt("explore_action", n_markers=3), [image(view, marks)]),
            VLMRequest("goal_action", prompt("goal_action", n_markers=3), [image(view, marks)]),
            VLMRequest("stop", prompt("stop"), [image(view)])]


def test_replies_are_strict_json_of_the_documented_shape():
    vlm = OfflineVLM()
    assert isinstance(vlm, VLM) and vlm.name == "offline"
    for req in _requests():
        reply = vlm.complete(req)
        assert well_formed(req.task, reply.text), (req.task, reply.text)
        assert reply.model == "offline" and reply.latency_s > 0
        # the documented estimate, counted here: 4 characters a token, 258 tokens an image
        assert reply.tokens_in == -(-len(req.prompt) // 4) + 258 * len(req.images)
        assert reply.tokens_out == -(-len(reply.text) // 4)
        n = len(req.images[0].markers) or None
        assert parse_reply(req.task, reply.text, n_markers=n).status == "strict"
    req = _requests()[1]
    longer = vlm.complete(VLMRequest(req.task, req.prompt + "x" * 40, req.images * 2))
    assert longer.tokens_in == vlm.complete(req).tokens_in + 10 + 258


def test_unknown_task_and_unreadable_requests_raise():
    vlm = OfflineVLM()
    with pytest.raises(VLMError, match="unknown VLM task"):
        vlm.complete(VLMRequest("navigate", prompt("plan"), [image(bedroom())]))
    with pytest.raises(VLMError, match="Goal category"):
        vlm.complete(VLMRequest("plan", "find a bed", [image(bedroom())]))
    no_sem = VLMImage(rgb=np.zeros((240, 320, 3), np.uint8))
    with pytest.raises(VLMError, match="semantic"):
        vlm.complete(VLMRequest("plan", prompt("plan"), [no_sem]))


def test_max_tokens_cuts_the_reply():
    req = _requests()[0]
    req.max_tokens = 20
    assert len(OfflineVLM().complete(req).text) == 80


# -- noise -----------------------------------------------------------------------------------
def _rate(hits: int, n: int, p: float) -> bool:
    """hits/n within 4 binomial standard deviations of p."""
    return abs(hits / n - p) <= 4.0 * np.sqrt(p * (1 - p) / n) + 1e-9


def test_detection_noise_rates_match_the_config():
    small = {"h": 120, "w": 160}
    tiles = [with_bed(bedroom(**small)), bedroom(**small), kitchen(**small), with_bed(kitchen(**small)),
             bedroom(**small), kitchen(**small)]
    req = VLMRequest("predict", prompt("predict"), [image(mosaic(tiles))])
    vlm = OfflineVLM(OfflineVLMConfig(false_detection_prob=0.1, missed_detection_prob=0.2, seed=3))
    false = missed = 0
    n = 300
    for _ in range(n):
        s = scores(json.loads(vlm.complete(req).text))
        missed += (s[30] != 10) + (s[210] != 10)
        false += sum(s[a] == 10 for a in (90, 150, 270, 330))
    assert _rate(false, 4 * n, 0.1) and _rate(missed, 2 * n, 0.2), (false, missed)
    plan_req = VLMRequest("plan", prompt("plan"), [image(bedroom(**small))])
    flags = sum(json.loads(vlm.complete(plan_req).text)["goal_flag"] for _ in range(n))
    assert _rate(flags, n, 0.1)


def test_wrong_marker_and_malformed_rates_match_the_config():
    sem = doorway(kitchen(240, 320), F_BED, W_BED, 0.45, 0.6)
    markers = (Marker(1, 50, 200), Marker(2, 165, 95), Marker(3, 280, 210))
    req = VLMRequest("explore_action", prompt("explore_action", n_markers=3), [image(sem, markers)])
    assert json.loads(OfflineVLM().complete(req).text)["action"] == 2
    vlm = OfflineVLM(OfflineVLMConfig(wrong_marker_prob=0.25, seed=1))
    n = 400
    wrong = sum(json.loads(vlm.complete(req).text)["action"] != 2 for _ in range(n))
    assert _rate(wrong, n, 0.25)

    bad = OfflineVLM(OfflineVLMConfig(malformed_prob=0.3, seed=2))
    reqs = _requests()
    broken = 0
    kinds = set()
    for k in range(n):
        r = reqs[k % len(reqs)]
        text = bad.complete(r).text
        ok = well_formed(r.task, text)
        broken += not ok
        if not ok:
            kinds.add("fence" if "```" in text else "quote" if text.startswith("{'") else
                      "cut" if text.startswith("{") else "prose")
        status = parse_reply(r.task, text, n_markers=len(r.images[0].markers) or None).status
        assert (status == "strict") == ok, (text, status)
    assert _rate(broken, n, 0.3)
    assert kinds == {"fence", "quote", "cut", "prose"}


def test_seeded_noise_is_reproducible():
    cfg = OfflineVLMConfig(score_noise_std=1.5, false_detection_prob=0.2, malformed_prob=0.2, seed=7)
    a, b = OfflineVLM(cfg), OfflineVLM(cfg)
    for req in _requests() * 3:
        assert a.complete(req).text == b.complete(req).text


def test_score_noise_spreads_scores_within_bounds():
    tiles = [bedroom(120, 160)] * 6
    req = VLMRequest("predict", prompt("predict"), [image(mosaic(tiles))])
    clean = scores(json.loads(OfflineVLM().complete(req).text))[30]
    vlm = OfflineVLM(OfflineVLMConfig(score_noise_std=1.0, seed=5))
    got = np.array([list(scores(json.loads(vlm.complete(req).text)).values()) for _ in range(100)]).ravel()
    assert got.min() >= 0 and got.max() <= 10
    assert abs(got.mean() - clean) < 0.3 and 0.6 < got.std() < 1.4


# -- the mosaic ------------------------------------------------------------------------------
def test_semantic_mosaic_has_the_rgb_mosaic_geometry():
    rng = np.random.default_rng(0)
    views = []
    for k, yaw in enumerate(ANGLES):
        sem = np.full((48, 64), k + 1, dtype=np.int32)
        sem[:, :8] = 99
        views.append(CameraView(rgb=rng.integers(0, 255, (48, 64, 3), dtype=np.uint8),
                                depth=np.ones((48, 64), np.float32), yaw_offset=np.radians(yaw), spec=None,
                                semantic=sem))
    pano = Panorama(views=tuple(views), stamp=0.0)
    sm = semantic_mosaic(pano, width=300)
    assert sm.dtype == np.int32 and sm.shape == panorama_mosaic(pano, width=300).shape[:2]
    th, tw = sm.shape[0] // 2, sm.shape[1] // 3
    for k in range(6):
        tile = sm[(k // 3) * th:(k // 3 + 1) * th, (k % 3) * tw:(k % 3 + 1) * tw]
        assert set(np.unique(tile)) == {k + 1, 99}
        assert abs((tile == 99).mean() - 8 / 64) < 0.02


# -- it reads nothing but the request ---------------------------------------------------------
def test_offline_vlm_imports_nothing_of_the_simulator():
    for name in ("offline.py", "offline_world.py", "offline_actions.py", "scene_reading.py", "prompt_reading.py",
                 "priors.py"):
        tree = ast.parse((VLM_DIR / name).read_text())
        for node in ast.walk(tree):
            mods = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            for m in mods:
                assert m.split(".")[0] in {"__future__", "wmnav_plan", "numpy", "cv2", "json", "re", "math",
                                           "time", "logging", "dataclasses", "collections", "functools",
                                           "importlib", "pathlib"}, (name, m)
                assert not m.startswith("wmnav_plan.") or m.startswith(("wmnav_plan.vlm", "wmnav_plan.interfaces", "wmnav_plan.vocabulary")), \
                    (name, m)
    params = list(inspect.signature(OfflineVLM.complete).parameters)
    assert params == ["self", "request"]


def test_an_unreadable_request_is_the_clients_counted_fallback():
    from wmnav_plan.policy.records import StepRecord
    from wmnav_plan.vlm.client import VLMClient
    from wmnav_plan.vlm.parsing import fallback_value

    client, rec = VLMClient(OfflineVLM()), StepRecord(0)
    no_sem = VLMImage(rgb=np.zeros((240, 320, 3), np.uint8))
    value = client.ask(rec, "plan", "plan", [no_sem], goal="bed", explanation="", previous_subtask="")
    assert value == fallback_value("plan")
    assert client.errors == 1 and rec.vlm_calls[-1].status == "error" and "semantic" in rec.vlm_calls[-1].error
