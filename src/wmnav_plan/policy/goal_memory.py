"""Goal evidence kept per object instance, and the stop rule.

Every goal sighting (a world point where the goal was located: the end point of the marker
GoalVLM chose, or a detector's point) joins the nearest cluster within `merge_radius`, or
starts a new one; a cluster's point is the mean of its sightings weighted by 1 / range^2 (a
sighting from close by locates better than one from across the room; two chairs 3 m apart
stay two clusters, where one running mean would put the goal between them). The target is the
cluster confirmed most recently (ties: more sightings). Evidence the goal-stage VLM does not
confirm is dropped: `reject_in_view` removes every cluster the robot is looking at (within
the view's field of view and range) when the VLM says the goal is not really there, and a
cluster the robot has failed to get close to `max_failed_approaches` times is dropped too, and
later sightings there are ignored (given up: out of reach) - except once, from at least
`regain_distance` from where its failed approaches ended (from another side).

Stop rule: stop only inside the success region - within `success_distance - margin` of the
target's nearest part (`nearest_part`: its point, or the nearest point of the object's
visible width a box sighting measured - its sightings lie on the object's floor line, so this
is the distance to the object's footprint) and in line of sight of that part on the occupancy
map - and only once the target has been seen from close by (a sighting within
`verify_distance`): a target seen only from afar is approached to `standoff` metres, where
the camera still sees the floor at its base (or, with that place in furniture, to where it
can be looked at: `reachable_look`), and looked at again (GoalVLM on the view facing it, or
the camera detector), so a point located wrongly from across a room is corrected or dropped
instead of stopped at.
Closer than `blind_distance` the pitched camera cannot see the floor before the object, so no
look there drops a target; an object whose lower edge is above the camera (a TV on a wall)
leaves the top of the image within its `blind_range`, so it is looked at from beyond that and
not dropped within it. Nothing stops outside the region.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from wmnav_plan.grid import nearest_on_segment
from wmnav_plan.interfaces import Pose2D, wrap_angle
from wmnav_plan.planning.grid_search import cell_distances


@dataclass(frozen=True)
class GoalMemoryConfig:
    """How goal sightings are grouped, dropped, and when the robot stops."""

    merge_radius: float = 1.0
    """A sighting this close to a cluster's point joins it, metres."""
    success_distance: float = 1.0
    """Habitat's success distance to the goal object, metres (paper: d_thres = 1.0)."""
    margin: float = 0.2
    """Stop this much inside the success distance (pose and localisation errors), metres."""
    max_failed_approaches: int = 2
    """Drop a cluster after this many approaches that did not get `min_progress` closer to it
    (also from within the stop distance: a target the robot stands by but may not stop at,
    its line of sight blocked, is not approached again and again by moves too short to
    drive)."""
    min_progress: float = 0.25
    """An approach that got at least this much closer to the target is not a failure, metres."""
    regain_distance: float = 1.5
    """A goal given up as out of reach is taken up again (once) when seen from at least this
    far from every place its failed approaches ended: from another side it may be reachable
    (ProcTHOR 41: a TV approached into the kitchen behind its wall, then seen five times
    from the bedroom it faces and ignored for 36 steps), metres."""
    max_regains: int = 1
    """How often the goal at one place is taken up again after being given up (0: never)."""
    verify_distance: float = 2.0
    """Within this distance of the target, look at it again each step; a sighting from
    within it is "close" (needed to stop), metres."""
    standoff: float = 1.3
    """A target seen only from afar is approached to this distance first, metres."""
    approach_gap: float = 0.55
    """A target seen from close by is approached to this distance, well inside the stop
    distance (its point lies on the object: driving to the point itself ends against it),
    metres."""
    blind_distance: float = 1.0
    """Closer than this, a look that does not find the goal does not drop the target (the
    floor before it is out of view), metres."""
    blind_margin: float = 0.4
    """A target whose lower edge is above the camera (a TV on a wall) leaves the top of the
    image within some range of it (its `blind_range`): it is looked at again from this much
    beyond that range, and a look from within it does not drop it, metres."""
    arrive_slack: float = 0.25
    """A high object is approached to blind_range + blind_margin and looked at from there;
    the look counts as close within this much beyond that distance (the executor's tolerance
    and the pose error: an approach to a distance ends near it, not inside it), metres."""
    min_range: float = 0.5
    """Sighting ranges below this count as this in the 1 / range^2 weights, metres."""
    los_clearance: float = 0.3
    """Line of sight: the last this-many metres before the goal point may be occupied (the
    object itself), metres."""
    sight_height: float = 0.8
    """Line of sight: only occupied cells whose highest seen point reaches this height block
    it (walls, tall furniture), metres: the camera at 0.88 m sees over a TV stand or a bed to
    the object on or behind it. Beyond the paper (which has no line-of-sight rule)."""
    span_side_tolerance: float = 0.1
    """Line of sight: a place more than this beyond the line of every span of the target
    (GoalCluster.spans: the visible width of a flat object on a wall), on the other side from
    where the robot saw it, is behind the object, metres. The test on the direction to the
    sightings' robot positions alone let a TV on a bedroom wall, seen along the wall from
    the bedroom, count as in sight from the kitchen behind that wall, 0.7 m from its point
    (ProcTHOR 41: a false-positive stop for f and for frontier)."""
    sighted_end: bool = True
    """A final approach whose end point is reachable but out of sight of the target goes to
    the nearest reachable place with the target in sight instead (`sighted_end`; beyond the
    paper)."""
    sighted_margin: float = 0.1
    """sighted_end looks for a place in sight of the target also from this far from it
    (along and across the line of sight), and this far from the robot at least, so that the
    robot, stopping within the executor's tolerance of it, still is in sight: the nearest
    place in sight lies on the region's edge (a move of 1 cm there, shorter than the
    tolerance, was "reached" without driving and left the target out of sight), metres."""
    sight_halfwidth: float = 0.2
    """Line of sight is a band: the segment and its two parallels this far either side must
    all be clear, metres (at most the occupancy map's inflation radius, so the band never
    fails at the robot's own position). The located point is one point of an object that
    extends beside and towards the robot; a sight line grazing a wall corner (a door jamb)
    leaves the object's near part hidden behind it, outside the success region (which
    needs its nearest part in sight). A band narrowing to 0.05 m at the robot (its place is
    known to the pose error) was measured and not kept
    (bench/results/f_frontier_c7f4a9e_narrow_band_all):
    it won the two episodes where a chair back 0.4 m from the robot, 0.2 m beside a clear
    centre line, kept the robot from ever stopping (seed-1 ProcTHOR 1, benchmark 41), and lost
    two as false stops 0.15-0.30 m outside Habitat's region with the same geometry (benchmark
    20, seed-1 33)."""

    @property
    def stop_distance(self) -> float:
        """Stop within this distance of the target's point, metres."""
        return self.success_distance - self.margin


@dataclass
class GoalCluster:
    """The sightings of (probably) one object instance."""

    id: int
    """Cluster number, in the order they were started."""
    points: list[tuple[float, float]] = field(default_factory=list)
    """World (x, y) sightings, metres."""
    weights: list[float] = field(default_factory=list)
    """Weight of each sighting: 1 / range^2 (range from the robot at the sighting)."""
    last_step: int = 0
    """Decision step of the latest sighting."""
    failed_approaches: int = 0
    """Approaches that ended outside the stop distance."""
    blind_range: float = 0.0
    """Within this range the object is out of the camera's view (above the image's top edge:
    CameraSpec.out_of_view_below of its lower edge's height), metres; 0 when unknown or low."""
    seen_from: list[tuple[float, float]] = field(default_factory=list)
    """Where the robot stood at each sighting that said so (world x, y), metres."""
    failed_at: list[tuple[float, float]] = field(default_factory=list)
    """Where the robot stood when each failed approach ended (those given so), metres."""
    regains: int = 0
    """How often the goal at this place was taken up again after being given up."""
    spans: list[tuple[tuple[float, float], tuple[float, float]]] = field(default_factory=list)
    """The object's visible width (two world ends, metres) of each sighting that measured it
    (policy.detect.BoxFix.span), for an object above the camera's view from close by (a
    sighting with blind_range > 0: a TV on a wall) only. Such an object cannot be seen from
    beside it, so its near end is known only from afar; an object on the floor is located
    from close by, where a span adds nothing but the risk of what stands beside it in the box
    (a bed's span reached the wall beside the window it was seen through, ProcTHOR 20: a
    false stop outside the bed's room)."""
    span_from: list[tuple[float, float] | None] = field(default_factory=list)
    """Where the robot stood at the sighting of each span (None: not said), metres."""

    @property
    def best_range(self) -> float:
        """Range of the closest sighting, metres."""
        return min(1.0 / math.sqrt(w) for w in self.weights) if self.weights else math.inf

    @property
    def point(self) -> tuple[float, float]:
        """Weighted mean of the sightings, world metres."""
        w = np.asarray(self.weights, float) if len(self.weights) == len(self.points) else None
        a = np.average(np.asarray(self.points, float), axis=0, weights=w)
        return float(a[0]), float(a[1])


class GoalMemory:
    """Goal clusters of one episode (see the module doc)."""

    def __init__(self, config: GoalMemoryConfig | None = None) -> None:
        self.config = config or GoalMemoryConfig()
        self.clusters: list[GoalCluster] = []
        self._next_id = 0
        self.dropped = 0
        """Clusters dropped so far (rejected or given up)."""
        self.given_up: list[tuple[float, float]] = []
        """Points of clusters given up after max_failed_approaches: sightings within
        merge_radius of one are ignored (the object is there, but out of reach from every
        side tried; re-adding it would send the robot back to it forever) - unless seen from
        another side (`regain_distance`, at most `max_regains` times)."""
        self._given_up_from: dict[tuple[float, float], tuple[list[tuple[float, float]], int]] = {}
        """Given-up point -> (where its failed approaches ended, regains so far); a point
        without an entry is never taken up again."""
        self.regained = 0
        """Goals taken up again after being given up, so far."""

    def add(self, point: tuple[float, float], step: int, seen_from: tuple[float, float] | None = None,
            blind_range: float = 0.0,
            span: tuple[tuple[float, float], tuple[float, float]] | None = None) -> GoalCluster | None:
        """Record a sighting (made with the robot at `seen_from`, if given: it sets the
        sighting's weight; `blind_range`, `span`: see GoalCluster); returns the cluster it
        joined or started, or None for a sighting at a given-up cluster (ignored)."""
        x, y = float(point[0]), float(point[1])
        regains = self._regain((x, y), seen_from)
        if self.is_given_up((x, y)):
            return None
        rng = math.hypot(x - seen_from[0], y - seen_from[1]) if seen_from is not None else 1.0
        weight = 1.0 / max(rng, self.config.min_range) ** 2
        best, best_d = None, math.inf
        for c in self.clusters:
            cx, cy = c.point
            d = math.hypot(cx - x, cy - y)
            if d <= self.config.merge_radius and d < best_d:
                best, best_d = c, d
        if best is None:
            best = GoalCluster(self._next_id)
            self._next_id += 1
            self.clusters.append(best)
        best.points.append((x, y))
        best.weights.append(weight)
        if seen_from is not None:
            best.seen_from.append((float(seen_from[0]), float(seen_from[1])))
        best.last_step = step
        best.regains = max(best.regains, regains)
        best.blind_range = max(best.blind_range, float(blind_range))
        if span is not None and blind_range > 0.0:
            best.spans.append(((float(span[0][0]), float(span[0][1])), (float(span[1][0]), float(span[1][1]))))
            best.span_from.append(None if seen_from is None else (float(seen_from[0]), float(seen_from[1])))
        return best

    def look_distance(self, cluster: GoalCluster) -> float:
        """Within this distance the target is looked at again, and a sighting from within it
        is "close" (needed to stop): verify_distance, or more for a high object (beyond the
        distance it is approached to by arrive_slack)."""
        cfg = self.config
        return max(cfg.verify_distance, cluster.blind_range + cfg.blind_margin + cfg.arrive_slack)

    def blind(self, cluster: GoalCluster) -> float:
        """Closer than this to the cluster, a look that misses it does not drop it."""
        return max(self.config.blind_distance, cluster.blind_range)

    def near_blind(self, pose: Pose2D) -> bool:
        """Whether the robot is within `blind` of the target."""
        t = self.target
        return t is not None and math.hypot(t.point[0] - pose.x, t.point[1] - pose.y) < self.blind(t)

    @property
    def target(self) -> GoalCluster | None:
        """The cluster confirmed most recently (ties: more sightings), or None."""
        if not self.clusters:
            return None
        return max(self.clusters, key=lambda c: (c.last_step, len(c.points), -c.id))

    def summary(self) -> list[dict]:
        """Every cluster as plain data for the step record: id, point (x, y), sightings, and
        the spans of its sightings ([[x0, y0], [x1, y1]] each)."""
        return [{"id": c.id, "point": list(c.point), "sightings": len(c.points),
                 "spans": [[list(a), list(b)] for a, b in c.spans]} for c in self.clusters]

    def drop(self, cluster: GoalCluster) -> None:
        if cluster in self.clusters:
            self.clusters.remove(cluster)
            self.dropped += 1

    def reject_in_view(self, pose: Pose2D, bearing: float, half_fov: float, max_range: float) -> int:
        """Drop the clusters inside a view (robot at `pose`, view at robot-frame `bearing`,
        half field of view and range in radians/metres) that the VLM did not confirm;
        returns how many were dropped."""
        gone = [c for c in self.clusters if in_view(c.point, pose, bearing, half_fov, max_range)]
        for c in gone:
            self.drop(c)
        return len(gone)

    def _regain(self, point: tuple[float, float], seen_from: tuple[float, float] | None) -> int:
        """Take up again the given-up places within merge_radius of `point` that a sighting
        from `seen_from` sees from another side (at least regain_distance from where each of
        their failed approaches ended) and that have regains left; returns the most regains
        any of them has now (0 when none was taken up)."""
        cfg = self.config
        if seen_from is None or cfg.max_regains <= 0:
            return 0
        most = 0
        for g in list(self.given_up):
            entry = self._given_up_from.get(g)
            if entry is None or math.hypot(g[0] - point[0], g[1] - point[1]) > cfg.merge_radius:
                continue
            ended, regains = entry
            if regains >= cfg.max_regains or not ended or any(
                    math.hypot(seen_from[0] - ex, seen_from[1] - ey) < cfg.regain_distance for ex, ey in ended):
                continue
            self.given_up.remove(g)
            del self._given_up_from[g]
            self.regained += 1
            most = max(most, regains + 1)
        return most

    def is_given_up(self, point: tuple[float, float]) -> bool:
        """Whether `point` lies within merge_radius of a given-up cluster."""
        return any(math.hypot(gx - point[0], gy - point[1]) <= self.config.merge_radius for gx, gy in self.given_up)

    def given_up_in_view(self, pose: Pose2D, bearing: float, half_fov: float, max_range: float) -> bool:
        """Whether a given-up cluster lies inside a view (as reject_in_view): a goal seen that
        way is probably the one out of reach."""
        return any(in_view(p, pose, bearing, half_fov, max_range) for p in self.given_up)

    def approach_ended(self, cluster_id: int | None, start_distance: float, pose: Pose2D,
                       occupancy=None) -> None:
        """Judge the approach to `cluster_id` that started `start_distance` from it and ended
        at `pose`: failed when not min_progress closer (a look from inside the success region
        stops before the failures add up).

        With the `occupancy` map: an approach that ended inside the success region of the
        target (`in_success_region`), seen more than once, is not judged by its progress but
        left to the look from there (the agent stops, or counts the failure when the goal is
        not found). A move of 0.16 m to a TV on a wall, from 0.85 to 0.69 m of it, was the
        second "failure" and dropped the target the robot then stood by (ProcTHOR episode 31,
        4 sightings). One sighting from 2 m may be 0.8 m off (ProcTHOR 41): there the rule
        stands, as a stop would be a false positive."""
        c = next((c for c in self.clusters if c.id == cluster_id), None)
        if c is None:
            return
        if (occupancy is not None and c is self.target and len(c.points) >= 2
                and in_success_region(self, pose, occupancy)):
            return
        d = math.hypot(c.point[0] - pose.x, c.point[1] - pose.y)
        if d > start_distance - self.config.min_progress:
            self.approach_failed(c, (pose.x, pose.y))

    def approach_failed(self, cluster: GoalCluster, at: tuple[float, float] | None = None) -> bool:
        """Count a failed approach (that ended with the robot `at`, if given); drops the
        cluster (returns True) at the limit: given up, to be taken up again only from
        regain_distance of every `at` given (and max_regains times)."""
        cluster.failed_approaches += 1
        if at is not None:
            cluster.failed_at.append((float(at[0]), float(at[1])))
        if cluster.failed_approaches >= self.config.max_failed_approaches:
            point = cluster.point
            self.given_up.append(point)
            self._given_up_from[point] = (list(cluster.failed_at), cluster.regains)
            self.drop(cluster)
            return True
        return False


def in_view(point: tuple[float, float], pose: Pose2D, bearing: float, half_fov: float, max_range: float) -> bool:
    """World `point` is within `max_range` of `pose` and within `half_fov` of the view at
    robot-frame `bearing` (radians)."""
    d = math.hypot(point[0] - pose.x, point[1] - pose.y)
    a = wrap_angle(math.atan2(point[1] - pose.y, point[0] - pose.x) - pose.yaw - bearing)
    return d <= max_range and abs(a) <= half_fov


def approach_move(memory: GoalMemory, pose: Pose2D, occupancy=None) -> tuple[float, float, float] | None:
    """(r, theta, start distance) of the move towards the target: to `approach_gap` short of
    it once it has been seen from close by, else to `standoff` short of it; None without a
    target. With the `occupancy` map, a final approach whose end point cannot be reached
    (inside or walled off behind the furniture around the object) ends instead at the
    reachable place nearest by path from which the target is within the stop distance and in
    sight (`reachable_end`), if there is one; an approach to a target seen only from afar
    whose end point cannot be reached ends at the nearest reachable place from which it can
    be looked at (`reachable_look`), if there is one. With the config's `sighted_end`, a
    final approach whose end point can be reached but would not put the robot inside the
    success region (the target out of sight from there) ends at the nearest reachable place
    that would (`sighted_end`), also when the robot stands within approach_gap already."""
    t = memory.target
    if t is None:
        return None
    gx, gy = t.point
    d = math.hypot(gx - pose.x, gy - pose.y)
    theta = wrap_angle(math.atan2(gy - pose.y, gx - pose.x) - pose.yaw)
    far = t.best_range > memory.look_distance(t)
    if far:
        r = max(0.0, d - max(memory.config.standoff, t.blind_range + memory.config.blind_margin))
    else:
        r = max(0.0, d - memory.config.approach_gap)
    if occupancy is not None and (r > 0.0 or (not far and memory.config.sighted_end)):
        aim = (pose.x + r * math.cos(pose.yaw + theta), pose.y + r * math.sin(pose.yaw + theta))
        if far:
            end = reachable_look(memory, pose, occupancy, aim)
        else:
            end = reachable_end(memory, pose, occupancy, aim) if r > 0.0 else None
            if end is None and memory.config.sighted_end:
                end = sighted_end(memory, pose, occupancy, aim)
        if end is not None:
            r, theta = math.hypot(end[0] - pose.x, end[1] - pose.y), \
                wrap_angle(math.atan2(end[1] - pose.y, end[0] - pose.x) - pose.yaw)
    return r, theta, d


def nearest_part(cluster: GoalCluster, xs, ys) -> tuple[np.ndarray, np.ndarray]:
    """For world points (xs, ys) (arrays or scalars), the nearest part of the object the
    cluster locates: its point, or the nearest point of one of its sightings' spans (the
    object's visible width), whichever is nearer; returns (qx, qy) arrays of their shape."""
    px, py = np.asarray(xs, float), np.asarray(ys, float)
    gx, gy = cluster.point
    qx, qy = np.full(px.shape, gx), np.full(py.shape, gy)
    best = np.hypot(px - gx, py - gy)
    for a, b in cluster.spans:
        cx, cy = nearest_on_segment(px, py, a, b)
        d = np.hypot(px - cx, py - cy)
        closer = d < best
        qx, qy, best = np.where(closer, cx, qx), np.where(closer, cy, qy), np.where(closer, d, best)
    return qx, qy


REACH_MARGIN = 0.1
"""A re-aimed final approach ends this much inside the stop distance (the executor stops
within its goal tolerance of the end point), metres."""


def _reachable_cells(memory: GoalMemory, pose: Pose2D, occupancy, end: tuple[float, float],
                     end_reachable: bool = False):
    """(xs, ys, path distances) of the cell centres reachable from the pose over the map's
    non-inflated cells (unknown counts as free, as in the executor's planning grid), within
    the target's distance + 4 m; None without a target or a map, with the robot off the map,
    or when `end` (world x, y) is reachable itself (with `end_reachable`: when it is not)."""
    t = memory.target
    if t is None or occupancy.state.size == 0:
        return None
    i0, j0 = occupancy.to_cell(pose.x, pose.y)
    if not occupancy.in_bounds(i0, j0):
        return None
    free = ~occupancy.inflated
    free[i0, j0] = True
    gx, gy = t.point
    reach = math.hypot(gx - pose.x, gy - pose.y) + 4.0
    dist, _ = cell_distances(free, occupancy.resolution, (i0, j0), limit=reach)
    ie, je = occupancy.to_cell(*end)
    if (occupancy.in_bounds(ie, je) and bool(np.isfinite(dist[ie, je]))) != end_reachable:
        return None
    ii, jj = np.nonzero(np.isfinite(dist))
    xs, ys = occupancy.frame.centres(ii, jj)
    return xs, ys, dist[ii, jj]


def reachable_end(memory: GoalMemory, pose: Pose2D, occupancy,
                  end: tuple[float, float]) -> tuple[float, float] | None:
    """Where the final approach to the target should end when `end` (world x, y) cannot be
    reached from the pose over the map's non-inflated cells (unknown counts as free, as in
    the executor's planning grid): the reachable cell centre nearest by path that lies within
    stop_distance - REACH_MARGIN of the target's nearest part (`nearest_part`) with that
    part in sight (`target_in_sight`). None when `end` is reachable, or nothing qualifies (the
    approach then goes as it was)."""
    cells = _reachable_cells(memory, pose, occupancy, end)
    return None if cells is None else _nearest_sighted(memory, occupancy, cells)


def sighted_end(memory: GoalMemory, pose: Pose2D, occupancy,
                end: tuple[float, float]) -> tuple[float, float] | None:
    """Where the final approach to the target should end when from `end` (world x, y), which
    can be reached, the target's nearest part is not within stop_distance - REACH_MARGIN and
    in sight (`target_in_sight`), so that no stop could follow: the reachable place nearest
    by path from which it is (as `reachable_end`). None when `end` will do, cannot be
    reached (`reachable_end`'s case), or nothing qualifies. Beyond the paper: standing 0.5 m from an armchair, its line of sight crossing
    a stray mark beside it, the robot took two approach moves of 0.13 m (the straight
    approach's end, 0.55 m short of the chair) and gave the chair up (ProcTHOR h0041,
    episode 35 of the seed-1 episodes)."""
    t = memory.target
    if t is None or occupancy.state.size == 0:
        return None
    qx, qy = (float(v) for v in nearest_part(t, end[0], end[1]))
    if (math.hypot(qx - end[0], qy - end[1]) <= memory.config.stop_distance - REACH_MARGIN
            and target_in_sight(memory, occupancy, end[0], end[1], (qx, qy))):
        return None
    cells = _reachable_cells(memory, pose, occupancy, end, end_reachable=True)
    return None if cells is None else _nearest_sighted(memory, occupancy, cells, memory.config.sighted_margin,
                                                       (pose.x, pose.y))


def _nearest_sighted(memory: GoalMemory, occupancy, cells, margin: float = 0.0,
                     away_from: tuple[float, float] | None = None) -> tuple[float, float] | None:
    """The first of `cells` (xs, ys, path distances), nearest by path, within stop_distance -
    REACH_MARGIN of the target's nearest part with that part in sight; with `margin` > 0,
    in sight also from the four places `margin` metres from the cell centre along and
    across the line of sight (and within the stop distance from them), and at least
    `margin` from `away_from` (the robot, out of sight where it stands: the cell under it
    can pass where the robot's own place does not, a sight line grazing one cell); None if
    none is."""
    xs, ys, dist = cells
    t, cfg = memory.target, memory.config
    qx, qy = nearest_part(t, xs, ys)
    near = np.hypot(xs - qx, ys - qy) <= cfg.stop_distance - REACH_MARGIN
    for k in np.flatnonzero(near)[np.argsort(dist[near], kind="stable")]:
        x, y, q = float(xs[k]), float(ys[k]), (float(qx[k]), float(qy[k]))
        if margin > 0.0 and away_from is not None and math.hypot(x - away_from[0], y - away_from[1]) < margin:
            continue
        if not target_in_sight(memory, occupancy, x, y, q):
            continue
        if margin > 0.0:
            d = math.hypot(q[0] - x, q[1] - y)
            ux, uy = ((q[0] - x) / d, (q[1] - y) / d) if d > 1e-9 else (1.0, 0.0)
            around = [(x + margin * a, y + margin * b) for a, b in ((ux, uy), (-ux, -uy), (-uy, ux), (uy, -ux))]
            if not all(math.hypot(q[0] - ax, q[1] - ay) <= cfg.stop_distance
                       and target_in_sight(memory, occupancy, ax, ay, q) for ax, ay in around):
                continue
        return x, y
    return None


def reachable_look(memory: GoalMemory, pose: Pose2D, occupancy,
                   end: tuple[float, float]) -> tuple[float, float] | None:
    """Where the approach to a target seen only from afar (to be looked at again from close
    by) should end when `end` cannot be reached (see `reachable_end`): the reachable cell
    centre nearest by path from which a look counts as close (within look_distance -
    REACH_MARGIN of the target's point) and shows the object (beyond `blind` + REACH_MARGIN of
    it), with the point in sight over everything lower than the map's tallest obstacles
    (walls and tall furniture reach obstacle_max_height; a look from there goes over a bed or
    a table, to a TV on the wall above it: ProcTHOR 33, where the straight approach ended in
    the bed under the TV, twice, and the TV was given up). None when `end` is reachable or
    nothing qualifies."""
    cells = _reachable_cells(memory, pose, occupancy, end)
    if cells is None:
        return None
    xs, ys, dist = cells
    t = memory.target
    gx, gy = t.point
    r = np.hypot(xs - gx, ys - gy)
    ok = (r <= memory.look_distance(t) - REACH_MARGIN) & (r >= memory.blind(t) + REACH_MARGIN)
    tall = occupancy.config.obstacle_max_height - 1e-3
    for k in np.flatnonzero(ok)[np.argsort(dist[ok], kind="stable")]:
        if target_in_sight(memory, occupancy, float(xs[k]), float(ys[k]), sight_height=tall):
            return float(xs[k]), float(ys[k])
    return None


def facing_view(yaw_offsets, pose: Pose2D, point: tuple[float, float]) -> int:
    """Index of the view (robot-frame headings `yaw_offsets`, radians) nearest the bearing of
    world `point` from `pose`."""
    bearing = math.atan2(point[1] - pose.y, point[0] - pose.x) - pose.yaw
    return min(range(len(yaw_offsets)), key=lambda k: abs(wrap_angle(yaw_offsets[k] - bearing)))


def line_of_sight(blocked, x0: float, y0: float, x1: float, y1: float, clearance: float,
                  step: float) -> bool:
    """True when no point of the segment (x0, y0) -> (x1, y1) is blocked, except within
    `clearance` metres of its end (the object the segment points at). `blocked(xs, ys)`
    returns a bool array for world points; `step` is the sampling interval, metres."""
    d = math.hypot(x1 - x0, y1 - y0)
    keep = d - clearance
    if keep <= 0:
        return True
    t = np.arange(0.0, keep, max(step, 1e-3)) / d
    return not bool(np.any(blocked(x0 + t * (x1 - x0), y0 + t * (y1 - y0))))


def target_in_sight(memory: GoalMemory, occupancy, x: float, y: float,
                    at: tuple[float, float] | None = None, sight_height: float | None = None) -> bool:
    """The target (its part at world `at`; default its point) is in sight from world (x, y):
    (x, y) lies on a side of that part it was seen from (less than 90 degrees off the
    direction to one of its sightings' robot positions: the line of sight's last
    los_clearance metres are not checked, and a flat object on a wall, its point on the
    wall, would otherwise count as seen through the wall from behind), not behind the line
    of its spans (`behind_spans`, span_side_tolerance), and `line_of_sight`
    over low furniture (obstacles below `sight_height`, default the config's) holds on the
    segment to that part and on its parallels sight_halfwidth either side. False without a
    target."""
    t = memory.target
    if t is None:
        return False
    cfg = memory.config
    gx, gy = t.point if at is None else at
    if t.seen_from and not any((x - gx) * (sx - gx) + (y - gy) * (sy - gy) > 0.0 for sx, sy in t.seen_from):
        return False  # behind it: a TV on a wall seen from the next room, through the wall
    if behind_spans(t, x, y, cfg.span_side_tolerance):
        return False
    blocked = blocked_on(occupancy, cfg.sight_height if sight_height is None else sight_height)
    d = math.hypot(gx - x, gy - y)
    nx, ny = ((y - gy) / d, (gx - x) / d) if d > 1e-9 else (0.0, 0.0)
    return all(line_of_sight(blocked, x + s * nx, y + s * ny, gx + s * nx, gy + s * ny, cfg.los_clearance,
                             0.5 * occupancy.resolution)
               for s in (0.0, cfg.sight_halfwidth, -cfg.sight_halfwidth))


def behind_spans(cluster: GoalCluster, x: float, y: float, tolerance: float) -> bool:
    """Whether world (x, y) lies more than `tolerance` beyond the line of every span of the
    cluster whose robot position is known, on the side away from that position (False
    without such a span)."""
    sides = []
    for ((ax, ay), (bx, by)), f in zip(cluster.spans, cluster.span_from):
        n = math.hypot(bx - ax, by - ay)
        if f is None or n < 1e-6:
            continue
        seen = ((bx - ax) * (f[1] - ay) - (by - ay) * (f[0] - ax)) / n  # signed distance of the robot then
        here = ((bx - ax) * (y - ay) - (by - ay) * (x - ax)) / n
        if abs(seen) < 1e-6:
            continue
        sides.append(here * math.copysign(1.0, seen) < -tolerance)
    return bool(sides) and all(sides)


def blocked_on(occupancy, min_height: float = -np.inf):
    """`blocked(xs, ys)` for `line_of_sight` on an occupancy map: occupied cells whose highest
    seen obstacle point (OccupancyMap.top_heights) is at least `min_height` (unknown and
    off-map cells are not blocked: the object's far side is never seen)."""
    from wmnav_plan.perception.occupancy import OCCUPIED

    def blocked(xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        if occupancy.state.size == 0:
            return np.zeros(len(xs), bool)
        i, j = occupancy.cells(xs, ys)
        h, w = occupancy.shape
        inb = (i >= 0) & (i < h) & (j >= 0) & (j < w)
        out = np.zeros(len(xs), bool)
        ii, jj = i[inb], j[inb]
        out[inb] = (occupancy.state[ii, jj] == OCCUPIED) & (occupancy.top_heights[ii, jj] >= min_height)
        return out

    return blocked


def in_success_region(memory: GoalMemory, pose: Pose2D, occupancy) -> bool:
    """The stop rule: the target has been seen from close by, and its nearest part
    (`nearest_part`) is within stop_distance of the pose and in sight (`target_in_sight`:
    over low furniture, a band 2 * sight_halfwidth wide)."""
    t = memory.target
    if t is None:
        return False
    cfg = memory.config
    if t.best_range > memory.look_distance(t):
        return False
    qx, qy = (float(v) for v in nearest_part(t, pose.x, pose.y))
    if math.hypot(qx - pose.x, qy - pose.y) > cfg.stop_distance:
        return False
    return target_in_sight(memory, occupancy, pose.x, pose.y, (qx, qy))
