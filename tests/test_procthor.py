"""ProcTHOR importer: crafted houses, the ProcTHOR houses shipped with wmnav_sim (always), and
the 60 shared ProcTHOR houses of our machines (as well, when present)."""

from __future__ import annotations

import copy
import json
from importlib.resources import files
import math
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import LineString, Point, Polygon

from wmnav_sim.house.io import house_from_dict, house_to_dict, load_house
from wmnav_sim.house.validate import validate_house
from wmnav_sim.house.model import GOAL_CATEGORIES, House, HouseError, HouseObject
from wmnav_sim.house.navgrid import build_navgrid
from wmnav_sim.house.shipped import PREFIX, expand_ref, is_shipped_ref, shipped_house_text, shipped_names
from wmnav_sim.house.procthor import (
    CATEGORY_MAP,
    ImportConfig,
    bundled_assets,
    import_procthor,
    import_procthor_with_report,
)

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "procthor"
SHARED_FILES = sorted((SHARED / "houses").glob("h*.json")) if SHARED.is_dir() else []


# -- a crafted ProcTHOR house: bedroom (x 0-4, z 0-4) and living room (x 4-8) ---------------

def _v(x: float, z: float, y: float = 0.0) -> dict[str, float]:
    return {"x": x, "y": y, "z": z}


def _wall(owner: str, a: tuple[float, float], b: tuple[float, float], room: str, h: float = 2.5) -> dict:
    (x0, z0), (x1, z1) = sorted([a, b])
    wid = f"wall|{owner}|{x0:.2f}|{z0:.2f}|{x1:.2f}|{z1:.2f}"
    poly = [_v(*a), _v(*b), _v(*a, y=h), _v(*b, y=h)]
    if owner == "exterior":  # ProcTHOR lists exterior faces top vertices first
        poly = [_v(*a, y=h), _v(*b, y=h), _v(*a), _v(*b)]
    return {"id": wid, "roomId": room, "polygon": poly}


def _room_walls(n: int, corners: list[tuple[float, float]]) -> list[dict]:
    return [_wall(str(n), corners[k], corners[(k + 1) % len(corners)], f"room|{n}") for k in range(len(corners))]


BED = bundled_assets()["Bed_1"]["size"]  # [1.4668, 0.9102, 2.0747]
SOFA = bundled_assets()["RoboTHOR_sofa_alrid"]["size"]  # [1.5486, 0.8171, 0.947]


def crafted(door: bool = True, agent: tuple[float, float] = (6.0, 3.2)) -> dict:
    """Two rooms joined by a door at x = 4, z 2-3; a bed against z = 0, a sofa against x = 8."""
    c2 = [(0.0, 0.0), (0.0, 4.0), (4.0, 4.0), (4.0, 0.0)]  # ProcTHOR order: clockwise in x-z
    c3 = [(4.0, 0.0), (4.0, 4.0), (8.0, 4.0), (8.0, 0.0)]
    walls = _room_walls(2, c2) + _room_walls(3, c3) + [_wall("exterior", (0.0, 4.0), (0.0, 0.0), "room|2")]
    doors = [{"id": "door|1|2", "room0": "room|2", "room1": "room|2", "wall0": walls[0]["id"],
              "wall1": walls[-1]["id"], "boundingBox": {"min": _v(1.5, 0), "max": {"x": 2.5, "y": 2.0, "z": 0}}}]
    if door:
        doors.append({"id": "door|2|3", "room0": "room|2", "room1": "room|3", "wall0": walls[2]["id"],
                      "wall1": walls[4]["id"],
                      "boundingBox": {"min": _v(1.0, 0), "max": {"x": 2.0, "y": 2.1, "z": 0}}})
    return {
        "rooms": [{"id": "room|2", "roomType": "Bedroom", "floorPolygon": [_v(*p) for p in c2]},
                  {"id": "room|3", "roomType": "LivingRoom", "floorPolygon": [_v(*p) for p in c3]}],
        "walls": walls,
        "doors": doors,
        "windows": [],
        "objects": [
            {"id": "2|0", "assetId": "Bed_1", "position": _v(2.0, 0.025 + BED[2] / 2, BED[1] / 2),
             "rotation": _v(0, 0, 0)},
            {"id": "3|0", "assetId": "RoboTHOR_sofa_alrid", "position": _v(8.0 - 0.025 - SOFA[2] / 2, 1.0, SOFA[1] / 2),
             "rotation": _v(0, 0, 270)},
            {"id": "3|1", "assetId": "Wall_Decor_Painting_1", "position": _v(6.0, 4.0 - 0.005 - 0.0317 / 2, 1.6),
             "rotation": _v(0, 0, 180)},
        ],
        "metadata": {"agent": {"position": _v(agent[0], agent[1], 0.95), "rotation": _v(0, 0, 90)},
                     "roomSpecId": "test"},
    }


def _back_mid(o: HouseObject) -> tuple[float, float]:
    """Midpoint of the object's local +y (back) side, world x-y."""
    return o.center[0] - math.sin(o.yaw) * o.size[1] / 2, o.center[1] + math.cos(o.yaw) * o.size[1] / 2


def _obj(h: House, oid: str) -> HouseObject:
    return next(o for o in h.objects if o.id == oid)


def test_crafted_house_frames_and_yaw():
    h, rep = import_procthor_with_report(crafted(), house_id="crafted")
    assert rep.clean, rep.repairs() + rep.warnings()
    bed, sofa, painting = _obj(h, "2|0"), _obj(h, "3|0"), _obj(h, "3|1")
    # Unity (x, y, z) -> our (x, z, y); size (x, y, z) -> (x, z, y)
    assert bed.center == pytest.approx((2.0, 0.025 + BED[2] / 2, BED[1] / 2))
    assert bed.size == pytest.approx((BED[0], BED[2], BED[1]))
    # rotation 0: headboard (local +y) against the wall at y = 0; rotation 270: back against x = 8
    assert bed.yaw == pytest.approx(math.pi) and _back_mid(bed) == pytest.approx((2.0, 0.025))
    assert sofa.yaw == pytest.approx(-math.pi / 2) and _back_mid(sofa) == pytest.approx((8.0 - 0.025, 1.0))
    assert (bed.category, sofa.category, painting.category) == ("bed", "sofa", "other")
    assert (bed.room_id, sofa.room_id, bed.source_type) == ("room|2", "room|3", "Bed")
    # the painting (5 mm off the wall line) is moved out of the 2.5 cm wall face, keeping its height
    assert rep.pushed_out == 1 and _back_mid(painting)[1] == pytest.approx(4.0 - 0.025)
    assert painting.center[2] == pytest.approx(1.6)
    # agent rotation.y = 90 looks along Unity +x = our +x
    assert h.start == pytest.approx((6.0, 3.2, 0.0))
    assert h.wall_height == pytest.approx(2.5) and h.source == {"procthor": None, "room_spec": "test"}


def test_crafted_doors_become_openings_on_both_faces():
    h, rep = import_procthor_with_report(crafted())
    walls = {w.id: w for w in h.walls}
    inner = {d.id: d for d in h.doors}["door|2|3"]
    # measured from wall0's first base vertex (4, 4): s 1-2 m is z 3..2 on x = 4
    assert sorted([inner.p0, inner.p1]) == [pytest.approx((4.0, 2.0)), pytest.approx((4.0, 3.0))]
    assert walls["wall|2|4.00|0.00|4.00|4.00"].openings == (pytest.approx((1.0, 2.0, 2.1)),)
    assert walls["wall|3|4.00|0.00|4.00|4.00"].openings == (pytest.approx((2.0, 3.0, 2.1)),)
    # the door to the outside stays closed: no Door, no hole in either face
    assert "door|1|2" not in {d.id for d in h.doors} and rep.outside_doors == 1
    assert walls["wall|exterior|0.00|0.00|0.00|4.00"].room_id is None
    assert walls["wall|exterior|0.00|0.00|0.00|4.00"].openings == ()
    assert walls["wall|2|0.00|0.00|0.00|4.00"].openings == ()
    # the door really connects the rooms for the robot
    grid = build_navgrid(h)
    assert grid.geodesic((6.0, 3.2), (1.0, 3.0)) < 8.0


def test_walled_in_bed_is_removed_and_reported():
    h, rep = import_procthor_with_report(crafted(door=False))
    assert "2|0" not in {o.id for o in h.objects} and "3|0" in {o.id for o in h.objects}
    assert rep.removed_unreachable == ["2|0 (bed)"]
    assert rep.unreachable_rooms == ["room|2 (bedroom)"]
    assert any("removed unreachable goals: 2|0 (bed)" in line for line in rep.repairs())


def test_house_without_reachable_goal_is_rejected():
    d = crafted(door=False)
    d["objects"] = [o for o in d["objects"] if o["id"] != "3|0"]
    with pytest.raises(HouseError, match=r"no reachable goal object: none of its 1 goal objects .*2\|0 \(bed\)"):
        import_procthor(d, house_id="sealed")


def test_start_inside_furniture_is_snapped():
    h, rep = import_procthor_with_report(crafted(agent=(2.0, 1.0)))  # on the bed
    assert rep.start_snapped is not None and rep.start_snapped[0] == pytest.approx((2.0, 1.0))
    grid = build_navgrid(h)
    assert grid.is_navigable(h.start[0], h.start[1])
    assert math.dist(h.start[:2], (2.0, 1.0)) < 1.6  # nearest free cell beside the bed


def test_start_just_off_the_grid_stays_in_its_region():
    d = crafted(door=False, agent=(2.0, 2.2))  # 0.1 m in front of the bed: off-grid, in the bedroom
    h, rep = import_procthor_with_report(d)
    assert rep.start_snapped is not None and math.dist(h.start[:2], (2.0, 2.2)) < 0.5
    assert rep.removed_unreachable == ["3|0 (sofa)"]  # the sealed living room is the far side
    # radius 0: the plain "largest component" rule jumps to the (larger) living room instead
    h0, rep0 = import_procthor_with_report(d, config=ImportConfig(start_snap_radius=0.0))
    assert h0.start[0] > 4.0 and rep0.removed_unreachable == ["2|0 (bed)"]


def test_unknown_type_becomes_other_and_clutter_is_dropped():
    d = crafted()
    d["objects"] += [{"id": "3|2", "assetId": "Custom_Hammock", "position": _v(6.0, 2.0, 0.5), "rotation": _v(0, 0, 0)},
                     {"id": "3|3", "assetId": "Apple_1", "position": _v(5.0, 2.0, 0.05), "rotation": _v(0, 0, 0)}]
    assets = dict(bundled_assets(), Custom_Hammock={"objectType": "Hammock", "size": [1.0, 1.0, 0.5]})
    h, rep = import_procthor_with_report(d, assets=assets)
    assert _obj(h, "3|2").category == "other" and _obj(h, "3|2").source_type == "Hammock"
    assert rep.unmapped_types == {"Hammock": 1} and rep.dropped_small == ["3|3 (Apple)"]
    assert "3|3" not in {o.id for o in h.objects} and not rep.clean


def _mutations():
    def drop_polygon(d): del d["rooms"][0]["floorPolygon"]
    def garage(d): d["rooms"][1]["roomType"] = "Garage"
    def bad_asset(d): d["objects"][0]["assetId"] = "No_Such_Asset_9"
    def bow_tie(d): d["rooms"][0]["floorPolygon"] = [_v(0, 0), _v(4, 4), _v(4, 0), _v(0, 4)]
    def bad_wall(d): d["doors"][1]["wall1"] = "wall|9|0.00|0.00|1.00|0.00"
    def wide_door(d): d["doors"][1]["boundingBox"]["max"]["x"] = 4.5
    def no_agent(d): del d["metadata"]["agent"]
    def bad_position(d): d["objects"][1]["position"] = {"x": 1.0, "z": 2.0}
    def bad_wall_poly(d): d["walls"][3]["polygon"] = d["walls"][3]["polygon"][:3]
    def nan_vertex(d): d["rooms"][1]["floorPolygon"][2]["x"] = float("nan")
    return [
        (drop_polygon, r"room room\|2: missing key 'floorPolygon'"),
        (garage, r"room room\|3: unsupported roomType 'Garage'"),
        (bad_asset, r"object 2\|0: unknown assetId 'No_Such_Asset_9'"),
        (bow_tie, r"room room\|2 floorPolygon: not a simple polygon"),
        (bad_wall, r"door door\|2\|3: refers to unknown wall 'wall\|9"),
        (wide_door, r"door door\|2\|3: hole 1.00-4.50 m .* does not fit wall .* length 4.00 m"),
        (no_agent, r"metadata: missing key 'agent'"),
        (bad_position, r"object 3\|0 position: missing key 'y'"),
        (bad_wall_poly, r"wall wall\|2\|.*: polygon needs 4 vertices, has 3"),
        (nan_vertex, r"room room\|3 floorPolygon vertex 2.x: non-finite"),
    ]


@pytest.mark.parametrize("mutate,message", _mutations(), ids=lambda m: getattr(m, "__name__", ""))
def test_malformed_house_raises_clear_error(mutate, message):
    d = copy.deepcopy(crafted())
    mutate(d)
    with pytest.raises(HouseError, match=message):
        import_procthor(d)


def test_load_house_dispatches_procthor_and_names_the_file(tmp_path):
    good, bad = tmp_path / "crafted.json", tmp_path / "broken.json"
    good.write_text(json.dumps(crafted()))
    d = crafted()
    d["objects"][0]["assetId"] = "No_Such_Asset_9"
    bad.write_text(json.dumps(d))
    h = load_house(good)
    assert h.id == "crafted" and h.source["procthor"] == str(good)
    with pytest.raises(HouseError, match=rf"^{bad}: object 2\|0: unknown assetId"):
        load_house(bad)


def test_config_is_used():
    h = import_procthor(crafted(), config=ImportConfig(wall_thickness=0.1))
    assert h.wall_thickness == 0.1
    # with 5 cm half-thickness faces, the bed (2.5 cm off the wall line) is moved out by 2.5 cm
    assert _back_mid(_obj(h, "2|0")) == pytest.approx((2.0, 0.05))


# -- real ProcTHOR houses: the shipped ones, and the 60 shared ones when present ---------------

@pytest.fixture(scope="module")
def shared() -> dict[str, tuple[dict, House | HouseError]]:
    """Raw JSON and the imported house (or the importer's error), by name: every shipped house,
    plus every shared house when ../shared (beside the checkout) is there (names overlap: shared wins, same file)."""
    out: dict[str, tuple[dict, House | HouseError]] = {}
    refs = [PREFIX + n for n in shipped_names()] + SHARED_FILES
    for ref in refs:
        name = str(ref).removeprefix(PREFIX) if is_shipped_ref(ref) else ref.stem
        raw = json.loads(shipped_house_text(ref) if is_shipped_ref(ref) else ref.read_text())
        try:
            out[name] = (raw, load_house(ref))
        except HouseError as e:
            out[name] = (raw, e)
    return out


def _n(shared) -> int:
    """Houses that loaded."""
    return sum(isinstance(h, House) for _r, h in shared.values())


def _raw_types(raw: dict) -> set[str]:
    assets = bundled_assets()
    return {assets[o["assetId"]]["objectType"] for o in raw["objects"]}


def test_shipped_houses_are_the_shared_files_and_carry_their_notice():
    names = shipped_names()
    assert len(names) == 8 and "h0007" in names
    notice = (files("wmnav_sim") / "data" / "procthor_houses" / "NOTICE.md").read_text()
    assert "Apache License, Version 2.0" in notice and "allenai/procthor" in notice
    for n in names:
        if (SHARED / "houses" / f"{n}.json").exists():
            assert shipped_house_text(PREFIX + n) == (SHARED / "houses" / f"{n}.json").read_text()
    if (SHARED / "assets.json").exists():
        assert bundled_assets() == json.loads((SHARED / "assets.json").read_text())


def test_shipped_house_names(capsys):
    h = load_house("procthor:h0007")
    assert h.id == "h0007" and h.source["procthor"] == "procthor:h0007"
    for bad, needle in (("procthor:h9999", "no such shipped house"), ("procthor:", "names all")):
        with pytest.raises(HouseError, match=needle):
            load_house(bad)
    assert expand_ref("procthor:") == [PREFIX + n for n in shipped_names()]


def test_all_shared_houses_load_or_are_rightly_rejected(shared):
    assert len(shared) == (60 if SHARED_FILES else 8)
    goal_types = {t for t, c in CATEGORY_MAP.items() if c in GOAL_CATEGORIES}
    loaded = 0
    for hid, (raw, h) in shared.items():
        if not (_raw_types(raw) & goal_types):
            assert isinstance(h, HouseError) and "no reachable goal object" in str(h), hid
            continue
        assert isinstance(h, House), f"{hid}: {h}"
        loaded += 1
        validate_house(h)
        grid = build_navgrid(h)
        assert grid.is_navigable(h.start[0], h.start[1]), hid
        comp = grid.component_mask(h.start[0], h.start[1])
        goals = [o for o in h.objects if o.is_goal]
        assert goals and all((grid.within_of_object(o, 1.0) & comp).any() for o in goals), hid
    assert loaded >= 0.8 * len(shared)


def test_shared_objects_land_in_their_rooms(shared):
    """ProcTHOR object ids are "<room number>|<k>": the centre must lie in that room's polygon."""
    inside = total = 0
    for _raw, h in shared.values():
        if isinstance(h, HouseError):
            continue
        rooms = {r.id: Polygon(r.polygon) for r in h.rooms}
        for o in h.objects:
            total += 1
            inside += rooms[f"room|{o.id.split('|')[0]}"].contains(Point(o.center[:2]))
    assert total > 15 * _n(shared) and inside / total > 0.99


def test_shared_beds_sofas_toilets_have_their_back_to_a_wall(shared):
    back_close = front_close = n = 0
    for _raw, h in shared.values():
        if isinstance(h, HouseError):
            continue
        lines = [LineString([w.p0, w.p1]) for w in h.walls]
        for o in h.objects:
            if o.category not in ("bed", "sofa", "toilet"):
                continue
            n += 1
            back = _back_mid(o)
            front = (2 * o.center[0] - back[0], 2 * o.center[1] - back[1])
            back_close += min(l.distance(Point(back)) for l in lines) < 0.03
            front_close += min(l.distance(Point(front)) for l in lines) < 0.03
    assert n > 2.5 * _n(shared)
    assert back_close / n > 0.95 and front_close / n < 0.05


def test_shared_doors_cut_both_faces(shared):
    n = 0
    for _raw, h in shared.values():
        if isinstance(h, HouseError):
            continue
        for d in h.doors:
            assert d.width >= 0.9 and 1.9 < d.height < 2.3
            hits = 0
            for w in h.walls:
                ux, uy = (w.p1[0] - w.p0[0]) / w.length, (w.p1[1] - w.p0[1]) / w.length
                for s0, s1, top in w.openings:
                    ends = sorted([(w.p0[0] + ux * s0, w.p0[1] + uy * s0), (w.p0[0] + ux * s1, w.p0[1] + uy * s1)])
                    if np.allclose(ends, sorted([d.p0, d.p1]), atol=1e-6):
                        hits += 1
                        assert top == d.height
            assert hits == 2, (h.id, d.id)
            n += 1
    assert n > 2 * _n(shared)


def test_shared_reachable_rooms_match_the_door_graph(shared):
    """Rooms the robot can reach should be those joined to the start's room by doors (furniture
    may cut off a few)."""
    agree = total = 0
    for raw, h in shared.values():
        if isinstance(h, HouseError):
            continue
        total += 1
        rooms = {r.id: Polygon(r.polygon).buffer(0.01) for r in h.rooms}
        reach = {next(rid for rid, p in rooms.items() if p.covers(Point(h.start[:2])))}
        adj = [(d["room0"], d["room1"]) for d in raw["doors"]]
        for _ in rooms:
            reach |= {b for a, b in adj if a in reach} | {a for a, b in adj if b in reach}
        grid = build_navgrid(h)
        comp = grid.component_mask(h.start[0], h.start[1])
        nav = set()
        for r in h.rooms:
            mask = np.zeros(grid.shape, dtype=np.uint8)
            grid.fill_polygon(mask, r.polygon)
            if (comp & (mask == 1)).any():
                nav.add(r.id)
        agree += nav == reach
    assert agree >= total - max(1, total // 15)


def test_shared_categories(shared):
    expect = {"Bed": "bed", "Toilet": "toilet", "Sofa": "sofa", "Television": "tv_monitor", "ArmChair": "chair",
              "Chair": "chair", "DiningTable": "table", "Desk": "desk", "CounterTop": "counter", "TVStand": "cabinet",
              "Fridge": "fridge", "ShelvingUnit": "shelf", "Dresser": "dresser", "Painting": "other"}
    seen: dict[str, set[str]] = {}
    for _raw, h in shared.values():
        if isinstance(h, House):
            for o in h.objects:
                seen.setdefault(o.source_type, set()).add(o.category)
    assert {t: seen[t] for t in expect} == {t: {c} for t, c in expect.items()}
    paintings = [o for _r, h in shared.values() if isinstance(h, House) for o in h.objects if o.source_type == "Painting"]
    assert min(o.z_range[0] for o in paintings) > 0.5  # hung on walls, not on the floor


def test_shared_house_json_round_trip(shared):
    h = shared["h0002"][1]
    assert isinstance(h, House)
    back = house_from_dict(json.loads(json.dumps(house_to_dict(h))))
    assert back == h
