"""Tests of the procedural house generator (sim/wmnav_sim/house/generator.py and its parts)."""

from __future__ import annotations

import json
import math
from collections import defaultdict

import numpy as np
import pytest
from shapely.geometry import Point, Polygon, box

from wmnav_sim.house.generator import GeneratorConfig, check_connectivity, config_to_dict, generate_house
from wmnav_sim.house.io import house_from_dict, house_to_dict
from wmnav_sim.house.validate import validate_house
from wmnav_sim.house.model import DISTRACTOR_CATEGORIES, GOAL_CATEGORIES, ROOM_TYPES, House, HouseError
from wmnav_sim.house.navgrid import build_navgrid

SEEDS = list(range(40))


def _n_rooms(seed: int) -> int:
    return 1 + seed % 12


@pytest.fixture(scope="module")
def houses() -> list[House]:
    return [generate_house(s, GeneratorConfig(n_rooms=_n_rooms(s))) for s in SEEDS]


def _front(o) -> np.ndarray:
    """World direction of an object's front (its local -y)."""
    return np.array([math.sin(o.yaw), -math.cos(o.yaw)])


def _segment_dist(p, a, b) -> float:
    p, a, b = (np.asarray(v, dtype=float) for v in (p, a, b))
    ab = b - a
    t = float(np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


# -- connectivity -----------------------------------------------------------------------------
def test_connectivity_rule_spelled_out(houses):
    """Start navigable; every room and every goal object (within 1 m) reachable from it."""
    for h in houses:
        grid = build_navgrid(h, robot_radius=0.18, robot_height=0.88)
        assert grid.is_navigable(h.start[0], h.start[1]), h.id
        comp = grid.component_mask(h.start[0], h.start[1])
        for r in h.rooms:
            m = np.zeros(grid.shape, dtype=np.uint8)
            grid.fill_polygon(m, r.polygon)
            assert np.any(comp & m.astype(bool)), f"{h.id}: room {r.id} ({r.type}) not reachable"
        for o in h.objects:
            if o.is_goal:
                assert np.any(grid.within_of_object(o, 1.0) & comp), f"{h.id}: {o.id} not reachable"


def test_check_connectivity_passes_and_detects_a_blocked_room(houses):
    for h in houses:
        check_connectivity(h)
    h = next(h for h in houses if len(h.rooms) >= 4)
    # Block every door with a wardrobe-sized box: the rooms behind them become unreachable.
    from dataclasses import replace

    from wmnav_sim.house.model import HouseObject

    blockers = tuple(HouseObject(f"block_{k}", "cabinet", ((d.p0[0] + d.p1[0]) / 2, (d.p0[1] + d.p1[1]) / 2, 1.0),
                                 (1.4, 1.4, 2.0)) for k, d in enumerate(h.doors))
    with pytest.raises(HouseError, match="not \\(fully\\) reachable"):
        check_connectivity(replace(h, objects=h.objects + blockers))


def test_start_pose_is_clear_of_obstacles(houses):
    import cv2

    for h in houses:
        grid = build_navgrid(h)
        dist = cv2.distanceTransform(grid.free.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * grid.resolution
        i, j = grid.to_cell(h.start[0], h.start[1])
        assert dist[i, j] >= 0.45, h.id
        assert any(Polygon(r.polygon).contains(Point(h.start[:2])) for r in h.rooms)
        assert -math.pi <= h.start[2] <= math.pi


# -- structure --------------------------------------------------------------------------------
def test_validate_and_json_round_trip(houses):
    for h in houses:
        validate_house(h)
        d = house_to_dict(h)
        back = house_from_dict(json.loads(json.dumps(d)))
        assert back == h
        assert json.dumps(house_to_dict(back)) == json.dumps(d)


def test_deterministic_and_seed_dependent():
    cfg = GeneratorConfig(n_rooms=7)
    a = json.dumps(house_to_dict(generate_house(11, cfg)))
    b = json.dumps(house_to_dict(generate_house(11, GeneratorConfig(n_rooms=7))))
    c = json.dumps(house_to_dict(generate_house(12, cfg)))
    assert a == b
    assert a != c


def test_room_count_ids_and_source(houses):
    for s, h in zip(SEEDS, houses):
        assert len(h.rooms) == _n_rooms(s)
        assert h.id == f"gen-{s:05d}"
        src = h.source["generator"]
        assert src["seed"] == s and src["config"] == config_to_dict(GeneratorConfig(n_rooms=_n_rooms(s)))
        assert h.wall_height == 2.7 and h.wall_thickness == 0.1
    drawn = {len(generate_house(s).rooms) for s in range(12)}
    assert drawn <= set(range(1, 13)) and len(drawn) >= 4  # n drawn from the seed in 1..12


def test_room_type_mix(houses):
    for h in houses:
        types = [r.type for r in h.rooms]
        assert set(types) <= set(ROOM_TYPES)
        n = len(types)
        if n >= 2:
            assert "living_room" in types
        if n >= 4:
            assert {"kitchen", "bedroom", "bathroom"} <= set(types)
        assert ("hallway" in types) == (n >= 6)
        assert types.count("living_room") <= 1 and types.count("hallway") <= 1


def test_rooms_are_disjoint_axis_aligned_rectangles(houses):
    for h in houses:
        polys = [Polygon(r.polygon) for r in h.rooms]
        for r, p in zip(h.rooms, polys):
            xs, ys = {x for x, _ in r.polygon}, {y for _, y in r.polygon}
            assert len(r.polygon) == 4 and len(xs) == 2 and len(ys) == 2
            assert min(max(xs) - min(xs), max(ys) - min(ys)) >= 1.3 - 1e-9
        for i in range(len(polys)):
            for j in range(i + 1, len(polys)):
                assert polys[i].intersection(polys[j]).area < 1e-9, h.id


def test_doors_wide_connected_and_on_matching_faces(houses):
    for h in houses:
        assert len(h.doors) >= len(h.rooms) - 1
        parent = {r.id: r.id for r in h.rooms}

        def find(x):
            while parent[x] != x:
                x = parent[x]
            return x

        for d in h.doors:
            assert d.width >= 0.9 - 1e-9 and d.height == pytest.approx(2.1)
            assert d.rooms[1] is not None
            parent[find(d.rooms[0])] = find(d.rooms[1])
            faces = [w for w in h.walls if _segment_dist(d.p0, w.p0, w.p1) < 1e-6 and _segment_dist(d.p1, w.p0, w.p1) < 1e-6]
            assert sorted(w.room_id for w in faces) == sorted(d.rooms), h.id
            for w in faces:
                s0, s1 = math.dist(w.p0, d.p0), math.dist(w.p0, d.p1)
                assert any(abs(min(s0, s1) - a) < 1e-6 and abs(max(s0, s1) - b) < 1e-6 and top == pytest.approx(2.1)
                           for a, b, top in w.openings)
        assert len({find(r.id) for r in h.rooms}) == 1, f"{h.id}: doors do not join all rooms"
        for r in h.rooms:
            if r.type == "bathroom":  # never a passage between rooms
                assert sum(r.id in d.rooms for d in h.doors) == 1, f"{h.id}: bathroom {r.id}"


def test_wall_faces_match_and_cover_room_sides(houses):
    for h in houses:
        rooms = {r.id: Polygon(r.polygon) for r in h.rooms}
        groups = defaultdict(list)
        for w in h.walls:
            groups[(w.p0, w.p1)].append(w)
            assert (w.p1, w.p0) not in groups or (w.p1, w.p0) == (w.p0, w.p1), "faces must share p0/p1 ordering"
        for (p0, p1), faces in groups.items():
            assert len(faces) <= 2
            mid = np.array([(p0[0] + p1[0]) / 2, (p0[1] + p1[1]) / 2])
            u = np.subtract(p1, p0) / math.dist(p0, p1)
            normal = np.array([-u[1], u[0]])
            sides = [next((rid for rid, p in rooms.items() if p.contains(Point(*(mid + sgn * 0.1 * normal)))), None)
                     for sgn in (1, -1)]
            if len(faces) == 2:
                assert faces[0].room_id != faces[1].room_id
                assert faces[0].openings == faces[1].openings
                assert sorted(sides, key=str) == sorted([f.room_id for f in faces], key=str)
            else:
                assert faces[0].openings == ()
                assert sorted(sides, key=str) == sorted([faces[0].room_id, None], key=str), "exterior face"
        # Each room's faces cover its perimeter exactly.
        for r in h.rooms:
            total = sum(w.length for w in h.walls if w.room_id == r.id)
            assert total == pytest.approx(rooms[r.id].length, abs=1e-6)


# -- furniture --------------------------------------------------------------------------------
_ONLY_IN = {"bed": {"bedroom"}, "toilet": {"bathroom"}, "sofa": {"living_room"}, "tv_monitor": {"living_room"},
            "fridge": {"kitchen"}, "counter": {"kitchen"}, "dresser": {"bedroom"}}
_ALWAYS = {"bedroom": {"bed"}, "bathroom": {"toilet"}, "living_room": {"sofa", "tv_monitor"},
           "kitchen": {"counter", "fridge"}, "dining_room": {"table", "chair"}}


def test_categories_by_room_type(houses):
    seen = set()
    for h in houses:
        rtype = {r.id: r.type for r in h.rooms}
        by_room = defaultdict(set)
        for o in h.objects:
            assert o.category in GOAL_CATEGORIES + DISTRACTOR_CATEGORIES
            assert o.source_type.startswith("generator:")
            assert o.id.startswith(o.category + "_")
            by_room[o.room_id].add(o.category)
            if o.category in _ONLY_IN:
                assert rtype[o.room_id] in _ONLY_IN[o.category], f"{h.id}: {o.id} in a {rtype[o.room_id]}"
            seen.add(o.category)
        for r in h.rooms:
            assert _ALWAYS.get(r.type, set()) <= by_room[r.id], f"{h.id}: {r.type} {r.id} lacks {_ALWAYS[r.type]}"
        if len(h.rooms) >= 3:
            assert len(h.goal_categories()) >= 3, h.id
    assert set(GOAL_CATEGORIES) <= seen


def test_objects_inside_their_rooms_and_not_overlapping(houses):
    for h in houses:
        rooms = {r.id: Polygon(r.polygon).buffer(-h.wall_thickness / 2 + 1e-6, join_style=2) for r in h.rooms}
        floor = [o for o in h.objects if o.z_range[0] < 0.01]
        for o in h.objects:
            assert rooms[o.room_id].contains(Polygon(o.footprint())), f"{h.id}: {o.id} outside its room"
            assert 0.0 <= o.z_range[0] and o.z_range[1] < h.wall_height
        for i, a in enumerate(floor):
            for b in floor[i + 1:]:
                inter = Polygon(a.footprint()).intersection(Polygon(b.footprint())).area
                if {a.category, b.category} == {"chair", "table"}:
                    continue  # chairs are tucked under their table
                if {a.category, b.category} == {"chair", "desk"}:
                    continue
                assert inter < 1e-9, f"{h.id}: {a.id} overlaps {b.id}"


def test_realistic_sizes(houses):
    for h in houses:
        for o in h.objects:
            sx, sy, sz = o.size
            if o.category == "bed":
                assert 1.9 <= sy <= 2.15 and 0.9 <= sx <= 1.75 and 0.45 <= sz <= 0.7
            elif o.category == "toilet":
                assert 0.35 <= sx <= 0.45 and 0.6 <= sy <= 0.8 and 0.7 <= sz <= 0.9
            elif o.category == "sofa":
                assert 1.7 <= sx <= 2.3 and 0.8 <= sy <= 1.0
            elif o.category == "fridge":
                assert 1.6 <= sz <= 1.95
            elif o.category == "counter":
                assert 0.55 <= sy <= 0.65 and 0.85 <= sz <= 0.95


def test_against_wall_pieces_have_their_back_to_a_wall(houses):
    for h in houses:
        for o in h.objects:
            if o.category not in ("bed", "toilet", "sofa", "fridge", "counter", "dresser"):
                continue
            back = np.array(o.center[:2]) - _front(o) * o.size[1] / 2
            d = min(_segment_dist(back, w.p0, w.p1) for w in h.walls if w.room_id == o.room_id)
            assert d == pytest.approx(h.wall_thickness / 2, abs=0.011), f"{h.id}: {o.id} back {d:.3f} m from a wall"


def test_tv_stands_on_a_cabinet_facing_the_sofa(houses):
    n = 0
    for h in houses:
        for tv in h.objects_of("tv_monitor"):
            n += 1
            stands = [c for c in h.objects_of("cabinet") if Polygon(c.footprint()).contains(Point(tv.center[:2]))]
            assert len(stands) == 1 and abs(stands[0].z_range[1] - tv.z_range[0]) < 0.05
            assert 0.7 <= tv.center[2] <= 1.0
            sofas = [s for s in h.objects_of("sofa") if s.room_id == tv.room_id]
            assert sofas
            s = sofas[0]
            to_sofa = np.subtract(s.center[:2], tv.center[:2])
            to_sofa /= np.linalg.norm(to_sofa)
            assert np.dot(_front(tv), to_sofa) > 0.8, f"{h.id}: TV does not face the sofa"
            assert np.dot(_front(s), -to_sofa) > 0.8, f"{h.id}: sofa does not face the TV"
    assert n > 0


def test_chairs_face_their_table(houses):
    for h in houses:
        for c in h.objects_of("chair"):
            if c.source_type != "generator:dining_chair":
                continue
            tables = [t for t in h.objects_of("table") if t.room_id == c.room_id]
            t = min(tables, key=lambda t: math.dist(t.center[:2], c.center[:2]))
            to_t = np.subtract(t.center[:2], c.center[:2])
            assert np.dot(_front(c), to_t / np.linalg.norm(to_t)) > 0.3, f"{h.id}: {c.id}"


def test_doorways_kept_clear(houses):
    for h in houses:
        for d in h.doors:
            u = np.subtract(d.p1, d.p0) / d.width
            nrm = np.array([-u[1], u[0]])
            for sgn in (1, -1):
                a = np.array(d.p0) + sgn * 0.05 * nrm
                b = np.array(d.p1) + sgn * 0.65 * nrm
                zone = box(min(a[0], b[0]), min(a[1], b[1]), max(a[0], b[0]), max(a[1], b[1]))
                for o in h.objects:
                    assert Polygon(o.footprint()).intersection(zone).area < 1e-9, f"{h.id}: {o.id} blocks {d.id}"


# -- config, errors, speed ----------------------------------------------------------------------
def test_config_errors():
    with pytest.raises(ValueError, match="door_width"):
        generate_house(0, GeneratorConfig(door_width=0.8))
    with pytest.raises(ValueError, match="seed"):
        generate_house(-1)
    with pytest.raises(ValueError, match="n_rooms"):
        generate_house(0, GeneratorConfig(n_rooms=0))


def test_exhausted_attempts_raise_house_error():
    areas = {"living_room": (1.0, 2.0), "kitchen": (7.0, 13.0), "dining_room": (9.0, 15.0),
             "bedroom": (9.0, 16.0), "bathroom": (3.5, 7.0)}
    with pytest.raises(HouseError, match="3 attempts"):
        generate_house(5, GeneratorConfig(n_rooms=3, room_area=areas, max_attempts=3))


def test_wider_doors_are_honoured():
    h = generate_house(3, GeneratorConfig(n_rooms=5, door_width=1.2, hallway_width=(1.5, 1.8)))
    assert all(d.width == pytest.approx(1.2) for d in h.doors)
    check_connectivity(h)

