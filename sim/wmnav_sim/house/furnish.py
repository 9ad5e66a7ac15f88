"""Furniture for the procedural house generator, placed the way people furnish rooms.

Each room is furnished on its own with a `placer.Placer` (see there for the placement
rules). Per room type, essential pieces are placed first (bed, toilet, sofa facing a TV on a
stand, kitchen counters and fridge, dining table with chairs); if an essential piece does
not fit, the room fails and the caller draws again. Optional pieces (nightstands, dressers,
wardrobes, desks, shelves, armchairs, coffee tables, bathtubs, plants, ...) are added when
they fit. Sizes are typical furniture sizes jittered by a few per cent.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .floorplan import Rect
from .placer import GAP, SIDE_YAW, Item, Placer, make_item

if TYPE_CHECKING:
    from .generator_config import GeneratorConfig

# (side, end) of a corner -> the other side meeting there and its end (0 = lo, 1 = hi).
_CORNER = {(0, 0): (3, 0), (0, 1): (1, 0), (2, 0): (3, 1), (2, 1): (1, 1),
           (1, 0): (0, 1), (1, 1): (2, 1), (3, 0): (0, 0), (3, 1): (2, 0)}


def _j(rng: np.random.Generator, v: float, rel: float = 0.06) -> float:
    """A size jittered by up to +-rel, rounded to 1 cm."""
    return round(v * float(rng.uniform(1.0 - rel, 1.0 + rel)), 2)


def _chair_size(rng: np.random.Generator) -> tuple[float, float, float]:
    return (_j(rng, 0.48), _j(rng, 0.5), _j(rng, 0.9))


def _table_group(rng: np.random.Generator, tw: float, td: float, per_side: int, ends: bool,
                 along_x: bool, src: str) -> list[tuple[Rect, Item]]:
    """A table centred on the origin with chairs facing it, tucked 0.12 m under its edge."""
    size = (tw, td, _j(rng, 0.75, 0.03))
    hx, hy = (tw / 2.0, td / 2.0) if along_x else (td / 2.0, tw / 2.0)
    parts = [(Rect(-hx, -hy, hx, hy), Item("table", (0.0, 0.0, size[2] / 2.0), size,
                                           0.0 if along_x else math.pi / 2.0, src))]
    cs = _chair_size(rng)
    off = cs[1] / 2.0 - 0.12

    def chair(x: float, y: float, yaw: float) -> None:
        ex, ey = (cs[0] / 2.0, cs[1] / 2.0) if abs(math.sin(yaw)) < 0.5 else (cs[1] / 2.0, cs[0] / 2.0)
        parts.append((Rect(x - ex, y - ey, x + ex, y + ey), Item("chair", (x, y, cs[2] / 2.0), cs, yaw, "dining_chair")))

    long_h, short_h = (hx, hy) if along_x else (hy, hx)
    slots = [(-long_h + (k + 0.5) * 2.0 * long_h / per_side) for k in range(per_side)]
    for t in slots:
        for sgn in (1.0, -1.0):
            d = sgn * (short_h + off)
            if along_x:  # chair on the +y side faces -y (yaw 0)
                chair(t, d, 0.0 if sgn > 0 else -math.pi)
            else:  # chair on the +x side faces -x
                chair(d, t, -math.pi / 2.0 if sgn > 0 else math.pi / 2.0)
    if ends:
        for sgn in (1.0, -1.0):
            d = sgn * (long_h + off)
            if along_x:
                chair(d, 0.0, -math.pi / 2.0 if sgn > 0 else math.pi / 2.0)
            else:
                chair(0.0, d, 0.0 if sgn > 0 else -math.pi)
    return parts


def _plant(p: Placer, prefer: str = "corner") -> None:
    rng = p.rng
    s = _j(rng, 0.4, 0.15)
    p.on_wall("plant", (s, s, round(float(rng.uniform(0.6, 1.3)), 2)), "potted_plant", front=0.0, prefer=prefer)


def _desk_with_chair(p: Placer) -> bool:
    rng = p.rng
    dw, dd = _j(rng, 1.1, 0.1), _j(rng, 0.6)
    cs = _chair_size(rng)
    depth = dd + cs[1] - 0.1
    for side in p.sides():
        for a0 in p.positions(side, dw):
            b = p.box(side, a0, a0 + dw, 0.0, depth)
            zone = p.box(side, a0, a0 + dw, depth, depth + 0.5)
            if p.ok([b], [zone]):
                desk = p.box(side, a0, a0 + dw, 0.0, dd)
                am = a0 + dw / 2.0
                chair = p.box(side, am - cs[0] / 2.0, am + cs[0] / 2.0, dd - 0.1, depth)
                p.commit([b], [zone], [make_item("desk", desk, (dw, dd, _j(rng, 0.75, 0.03)), SIDE_YAW[side], "desk"),
                                       make_item("chair", chair, cs, SIDE_YAW[(side + 2) % 4], "desk_chair")])
                return True
    return False


# -- rooms --------------------------------------------------------------------------------
def _bedroom(p: Placer) -> bool:
    rng = p.rng
    short = min(p.r.w, p.r.h)
    double = short >= 2.9 and rng.random() < 0.75
    bw, bl, bh = (_j(rng, 1.6), _j(rng, 2.05, 0.03), _j(rng, 0.6)) if double else (_j(rng, 1.0), _j(rng, 2.0, 0.03), _j(rng, 0.55))
    placed = None
    for side in p.sides():
        if p.across(side) < bl + 0.6:
            continue
        for a0 in p.positions(side, bw, "center" if double else "any"):
            b = p.box(side, a0, a0 + bw, 0.0, bl)
            # Keep clear: the foot end, and each long side that is not against a wall (the
            # side zones run past the foot so nothing closes the corner).
            zones = [p.box(side, a0, a0 + bw, bl, bl + 0.6), p.box(side, a0 - 0.6, a0, 0.5, bl + 0.6),
                     p.box(side, a0 + bw, a0 + bw + 0.6, 0.5, bl + 0.6)]
            lo, hi = p.span(side)
            if a0 - lo < 0.6 - 1e-6 and hi - (a0 + bw) < 0.6 - 1e-6:
                continue  # neither long side reachable
            if a0 - lo < 0.6 - 1e-6:
                zones.pop(1)
            elif hi - (a0 + bw) < 0.6 - 1e-6:
                zones.pop(2)
            if p.ok([b], zones):
                p.commit([b], zones, [make_item("bed", b, (bw, bl, bh), SIDE_YAW[side], "double_bed" if double else "single_bed")])
                placed = (side, a0)
                break
        if placed:
            break
    if placed is None:
        return False
    side, a0 = placed
    ns = (_j(rng, 0.45), _j(rng, 0.4), _j(rng, 0.55))
    for a in (a0 - ns[0] - GAP, a0 + bw + GAP):
        b = p.box(side, a, a + ns[0], 0.0, ns[1])
        if rng.random() < 0.7 and p.ok([b], []):
            p.commit([b], [], [make_item("cabinet", b, ns, SIDE_YAW[side], "nightstand")])
    p.on_wall("dresser", (_j(rng, 1.2, 0.15), _j(rng, 0.5), _j(rng, 0.85)), "dresser")
    if rng.random() < 0.5:
        p.on_wall("cabinet", (_j(rng, 1.2, 0.2), _j(rng, 0.6), _j(rng, 2.0, 0.03)), "wardrobe", prefer="corner")
    if rng.random() < 0.35:
        _desk_with_chair(p)
    if rng.random() < 0.5:
        _plant(p)
    return True


def _bathroom(p: Placer) -> bool:
    rng = p.rng
    ts = (_j(rng, 0.4), _j(rng, 0.7), _j(rng, 0.8))
    if p.on_wall("toilet", ts, "toilet", front=0.6, lateral=0.15, margin=0.15) is None:
        return False
    if p.r.area >= 4.5 and rng.random() < 0.6:
        p.on_wall("other", (_j(rng, 1.7, 0.03), _j(rng, 0.75), _j(rng, 0.55)), "bathtub", front=0.5, prefer="corner")
    p.on_wall("cabinet", (_j(rng, 0.8, 0.2), _j(rng, 0.5), _j(rng, 0.85)), "vanity", front=0.6)
    if rng.random() < 0.3:
        _plant(p)
    return True


def _counters(p: Placer) -> bool:
    rng = p.rng
    depth = _j(rng, 0.6, 0.03)
    height = _j(rng, 0.9, 0.03)
    want = float(rng.uniform(1.8, 3.6))
    sides = sorted(p.sides(), key=lambda s: -(p.span(s)[1] - p.span(s)[0]))
    for side in sides:
        lo, hi = p.span(side)
        for length in np.arange(min(want, hi - lo), 1.19, -0.3):
            length = round(float(length), 2)
            for end in (int(e) for e in rng.permutation(2)):
                a0 = lo if end == 0 else hi - length
                b = p.box(side, a0, a0 + length, 0.0, depth)
                s2, e2 = _CORNER[(side, end)]
                l2 = round(min(float(rng.uniform(1.2, 2.4)), p.span(s2)[1] - p.span(s2)[0] - depth - 1.0), 2)
                if rng.random() < 0.5 and l2 >= 1.2:
                    lo2, hi2 = p.span(s2)
                    b0 = lo2 + depth + GAP if e2 == 0 else hi2 - depth - GAP - l2
                    b2 = p.box(s2, b0, b0 + l2, 0.0, depth)
                    z1 = (p.box(side, a0 + depth, a0 + length, depth, depth + 0.9) if end == 0 else
                          p.box(side, a0, a0 + length - depth, depth, depth + 0.9))
                    z2 = p.box(s2, b0, b0 + l2, depth, depth + 0.9)
                    if p.ok([b, b2], [z1, z2]):
                        p.commit([b, b2], [z1, z2], [
                            make_item("counter", b, (length, depth, height), SIDE_YAW[side], "kitchen_counter"),
                            make_item("counter", b2, (l2, depth, height), SIDE_YAW[s2], "kitchen_counter")])
                        return True
                zone = p.box(side, a0, a0 + length, depth, depth + 0.9)
                if p.ok([b], [zone]):
                    p.commit([b], [zone], [make_item("counter", b, (length, depth, height), SIDE_YAW[side], "kitchen_counter")])
                    return True
    return False


def _kitchen(p: Placer) -> bool:
    rng = p.rng
    if not _counters(p):
        return False
    if p.on_wall("fridge", (_j(rng, 0.7, 0.05), _j(rng, 0.7, 0.05), _j(rng, 1.8, 0.05)), "fridge",
                 front=0.8, prefer="adjacent") is None:
        return False
    if rng.random() < 0.75:
        for tw, td, per_side in ((_j(rng, 1.2), _j(rng, 0.8), 2), (_j(rng, 0.9), _j(rng, 0.75), 1)):
            along_x = (p.r.w >= p.r.h) == (rng.random() < 0.8)
            if p.in_open(_table_group(rng, tw, td, per_side, False, along_x, "kitchen_table"), 0.5):
                break
    if rng.random() < 0.3:
        p.on_wall("shelf", (_j(rng, 0.8, 0.1), _j(rng, 0.35), _j(rng, 1.8, 0.05)), "kitchen_shelf")
    if rng.random() < 0.3:
        _plant(p)
    return True


def _living_room(p: Placer) -> bool:
    rng = p.rng
    sw, sd, sh = _j(rng, 2.0, 0.1), _j(rng, 0.9), _j(rng, 0.85)
    tw, th = _j(rng, 1.15, 0.12), _j(rng, 0.65, 0.1)
    stw, std, sth = max(_j(rng, 1.6, 0.1), tw + 0.2), _j(rng, 0.45), _j(rng, 0.5, 0.1)
    placed = None
    for side in p.sides():
        opp = (side + 2) % 4
        if p.across(side) < sd + std + 1.6:
            continue
        for a0 in p.positions(side, sw, "center"):
            sofa = p.box(side, a0, a0 + sw, 0.0, sd)
            zone = p.box(side, a0, a0 + sw, sd, sd + 0.45)
            mid = a0 + sw / 2.0
            for off in (0.0, 0.3, -0.3, 0.6, -0.6):
                b0 = mid + off - stw / 2.0
                stand = p.box(opp, b0, b0 + stw, 0.0, std)
                szone = p.box(opp, b0, b0 + stw, std, std + 0.6)
                if p.ok([sofa, stand], [zone, szone]):
                    placed = (side, a0, sofa, stand, zone, szone)
                    break
            if placed:
                break
        if placed:
            break
    if placed is None:
        return False
    side, a0, sofa, stand, zone, szone = placed
    opp = (side + 2) % 4
    sa0, sa1, _ = p.along_of(opp, stand)
    am = (sa0 + sa1) / 2.0
    tv = p.box(opp, am - tw / 2.0, am + tw / 2.0, std / 2.0 - 0.05, std / 2.0 + 0.05)
    p.commit([sofa, stand], [zone, szone], [
        make_item("sofa", sofa, (sw, sd, sh), SIDE_YAW[side], "sofa"),
        make_item("cabinet", stand, (stw, std, sth), SIDE_YAW[opp], "tv_stand"),
        make_item("tv_monitor", tv, (tw, 0.1, th), SIDE_YAW[opp], "television", z0=sth + 0.02)])
    free = p.across(side) - sd - std
    if free >= 0.45 + 0.55 + 0.8 and rng.random() < 0.65:
        ct = (_j(rng, 1.0, 0.1), _j(rng, 0.55), _j(rng, 0.45))
        mid = a0 + sw / 2.0
        b = p.box(side, mid - ct[0] / 2.0, mid + ct[0] / 2.0, sd + 0.45, sd + 0.45 + ct[1])
        zones = [p.box(side, mid - ct[0] / 2.0 - 0.5, mid - ct[0] / 2.0, sd + 0.45, sd + 0.45 + ct[1]),
                 p.box(side, mid + ct[0] / 2.0, mid + ct[0] / 2.0 + 0.5, sd + 0.45, sd + 0.45 + ct[1]),
                 p.box(side, mid - ct[0] / 2.0, mid + ct[0] / 2.0, sd + 0.45 + ct[1], sd + 1.05 + ct[1])]
        if p.ok([b], zones):
            p.commit([b], zones, [make_item("table", b, ct, SIDE_YAW[side], "coffee_table")])
    n_arm = int(rng.choice([0, 1, 1, 2]))
    for _ in range(n_arm):
        s = _j(rng, 0.8, 0.08)
        p.on_wall("chair", (s, s, _j(rng, 0.85)), "armchair", sides=p.sides(exclude=(side, opp)) + [side])
    if rng.random() < 0.5:
        p.on_wall("shelf", (_j(rng, 0.9, 0.1), _j(rng, 0.35), _j(rng, 1.8, 0.05)), "bookshelf")
    if rng.random() < 0.15:
        _desk_with_chair(p)
    for k in range(int(rng.choice([0, 1, 1, 2]))):
        _plant(p, "adjacent" if k == 0 and rng.random() < 0.4 else "corner")
    return True


def _dining_room(p: Placer) -> bool:
    rng = p.rng
    along_x = p.r.w >= p.r.h
    options = [(_j(rng, 1.8), _j(rng, 0.95), 3, rng.random() < 0.5), (_j(rng, 1.5), _j(rng, 0.9), 2, rng.random() < 0.5),
               (_j(rng, 1.2), _j(rng, 0.85), 2, False), (_j(rng, 1.0), _j(rng, 0.8), 1, False)]
    if not any(p.in_open(_table_group(rng, tw, td, k, ends, along_x, "dining_table"), 0.55, near_centre=True)
               for tw, td, k, ends in options):
        return False
    if rng.random() < 0.6:
        p.on_wall("cabinet", (_j(rng, 1.4, 0.15), _j(rng, 0.45), _j(rng, 0.85)), "sideboard")
    if rng.random() < 0.25:
        p.on_wall("shelf", (_j(rng, 0.9, 0.1), _j(rng, 0.35), _j(rng, 1.8, 0.05)), "bookshelf")
    if rng.random() < 0.6:
        _plant(p)
    return True


def _hallway(p: Placer) -> bool:
    rng = p.rng
    if min(p.r.w, p.r.h) >= 1.35 and rng.random() < 0.4:
        long_sides = [0, 2] if p.r.w >= p.r.h else [1, 3]
        p.on_wall("cabinet", (_j(rng, 0.9, 0.1), 0.35, _j(rng, 0.9)), "hall_cabinet", front=0.0,
                  sides=[int(s) for s in rng.permutation(long_sides)])
    if rng.random() < 0.5:
        _plant(p)
    return True


_FURNISH = {"bedroom": _bedroom, "bathroom": _bathroom, "kitchen": _kitchen, "living_room": _living_room,
            "dining_room": _dining_room, "hallway": _hallway}


def furnish_room(room_type: str, rect: Rect, doors: list[tuple[int, float, float]], cfg: GeneratorConfig,
                 rng: np.random.Generator) -> list[Item] | None:
    """Furniture for one room (rect: floor up to the wall centre lines; doors as
    (side, lo, hi) world ranges along the sides); None if an essential piece does not fit."""
    p = Placer(rect, doors, cfg, rng)
    if not _FURNISH[room_type](p):
        return None
    return p.items
