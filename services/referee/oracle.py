"""The oracle: the shortest collision-free route from the robot's start to a good standpoint.

A good standpoint is any point of the follow zone (default 2-3 m) around the subject's
FINAL position from which the depth camera (at ``eye_z``) sees her chest
(``CHEST_FRACTION * height``) past walls, obstacles (each occludes over its own z range)
and the other people.

The robot is a disc. It collides with walls, with people (cylinders at their final
positions) and with obstacles whose z range meets ``[0, ROBOT_TOP_M]``. The route is found
on a visibility graph: the start and points on small polygons around every convex corner
of the configuration space (box corners, cylinders, people, reflex room corners), every edge
checked exactly against the inflated geometry, then a last straight leg to a sampling (every
GOAL_STEP_M) of the goal set's boundary. Arcs are replaced by circumscribed polygons, so the
length is at most a fraction of a percent above the true shortest, plus about the sampling
step. ``side_oracle_length`` closes one side of the first blocking obstacle with a virtual
wall, giving the best route that passes it on the other side.

All geometry here is plain numpy on (..., 2) arrays; the same helpers serve the generator
and the report.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, replace

import numpy as np

from services.common.robot import robot

ROBOT_RADIUS_M = robot().radius_m
FOLLOW_ZONE_M = robot().follow_zone_m
EYE_Z_M = robot().eye_height_m  # depth camera height
ROBOT_TOP_M = 1.2  # the body collides with anything whose z range meets [0, this]
CHEST_FRACTION = robot().chest_height_ratio  # chest height / body height: where to see her
CLEAR_MARGIN_M = 1e-3  # keeps graph vertices strictly outside the inflated obstacles
CORNER_SIDES = 16  # polygon around a corner's arc
DISC_SIDES = 32  # polygon around a cylinder or a person
GOAL_STEP_M = 0.02  # goal set sampling step
CHUNK = 4096  # segments checked per batch
FIRST_CHUNK = 64  # goal legs checked in the first batch from a vertex


# ---------------------------------------------------------------- geometry primitives


def cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z component of the cross product of 2-D vectors."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p to segments a-b (broadcast over leading axes)."""
    ab = b - a
    denom = np.maximum(np.sum(ab * ab, axis=-1), 1e-18)
    t = np.clip(np.sum((p - a) * ab, axis=-1) / denom, 0.0, 1.0)
    closest = a + t[..., None] * ab
    return np.linalg.norm(p - closest, axis=-1)


def segments_cross(p0, p1, q0, q1) -> np.ndarray:
    """True where segment p0-p1 meets segment q0-q1 (touching counts; collinear excluded)."""
    d = p1 - p0
    e = q1 - q0
    o1 = cross2(d, q0 - p0)
    o2 = cross2(d, q1 - p0)
    o3 = cross2(e, p0 - q0)
    o4 = cross2(e, p1 - q0)
    collinear = (np.abs(o1) < 1e-15) & (np.abs(o2) < 1e-15)
    return (o1 * o2 <= 0) & (o3 * o4 <= 0) & ~collinear


def segment_segment_distance(p0, p1, q0, q1) -> np.ndarray:
    """Distance between segments p0-p1 and q0-q1: 0 where they meet, else an endpoint's."""
    d = np.minimum(
        np.minimum(point_segment_distance(p0, q0, q1), point_segment_distance(p1, q0, q1)),
        np.minimum(point_segment_distance(q0, p0, p1), point_segment_distance(q1, p0, p1)),
    )
    return np.where(segments_cross(p0, p1, q0, q1), 0.0, d)


def point_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd rule: True for points (N, 2) strictly inside the simple polygon (M, 2)."""
    x = points[:, 0][:, None]
    y = points[:, 1][:, None]
    ax, ay = polygon[:, 0][None, :], polygon[:, 1][None, :]
    bx, by = np.roll(polygon[:, 0], -1)[None, :], np.roll(polygon[:, 1], -1)[None, :]
    straddles = (ay > y) != (by > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = ax + (y - ay) * (bx - ax) / (by - ay)
    return np.sum(straddles & (x < x_cross), axis=1) % 2 == 1


def box_corners(center, size, yaw) -> np.ndarray:
    """The four corners (4, 2) of a box footprint, counter-clockwise."""
    hx, hy = size[0] / 2.0, size[1] / 2.0
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s], [s, c]])
    return local @ rot.T + np.asarray(center, dtype=float)


def polygon_edges(polygon: np.ndarray) -> np.ndarray:
    """Edges (M, 2, 2) of a closed polygon."""
    return np.stack([polygon, np.roll(polygon, -1, axis=0)], axis=1)


def reflex_vertices(polygon: np.ndarray) -> np.ndarray:
    """Vertices of a counter-clockwise polygon whose interior angle exceeds 180 degrees."""
    prev = np.roll(polygon, 1, axis=0)
    nxt = np.roll(polygon, -1, axis=0)
    turn = cross2(polygon - prev, nxt - polygon)
    return polygon[turn < 0]


def signed_area(polygon: np.ndarray) -> float:
    """Shoelace area: positive for a counter-clockwise polygon."""
    return 0.5 * float(np.sum(cross2(polygon, np.roll(polygon, -1, axis=0))))


def ring(center, radius: float, sides: int) -> np.ndarray:
    """Vertices (sides, 2) of a regular polygon circumscribing the circle (center, radius)."""
    r_out = radius / math.cos(math.pi / sides)
    ang = np.arange(sides) * (2.0 * math.pi / sides)
    return np.asarray(center, dtype=float) + r_out * np.stack([np.cos(ang), np.sin(ang)], 1)


def path_length(points) -> float:
    """Length of a polyline."""
    pts = np.asarray(points, dtype=float)
    if len(pts) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


# ---------------------------------------------------------------- the world as seen by the oracle


def final_position(person) -> tuple[float, float]:
    """Where a person stands at the end of her path."""
    if person.path:
        return (float(person.path[-1][0]), float(person.path[-1][1]))
    return (float(person.pose[0]), float(person.pose[1]))


def blocks_body(z: tuple[float, float], top: float = ROBOT_TOP_M) -> bool:
    """True when an obstacle's z range meets the robot body's [0, top]."""
    return z[0] <= top and z[1] >= 0.0


@dataclass(frozen=True)
class BodyWorld:
    """What the robot's disc can touch: wall edges, box footprints, discs (x, y, R)."""

    room: np.ndarray  # (M, 2) counter-clockwise
    edges: np.ndarray  # (E, 2, 2): walls and box sides
    boxes: tuple[np.ndarray, ...]  # (4, 2) corners each
    discs: np.ndarray  # (D, 3)


def body_world(scenario) -> BodyWorld:
    """The collision geometry of a scenario (people at their final positions)."""
    room = np.asarray(scenario.room, dtype=float)
    boxes, discs = [], []
    for ob in scenario.obstacles:
        if not blocks_body(ob.z):
            continue
        if ob.kind == "box":
            boxes.append(box_corners(ob.center, ob.size, ob.yaw))
        else:
            discs.append((ob.center[0], ob.center[1], ob.radius))
    for person in scenario.persons:
        x, y = final_position(person)
        discs.append((x, y, person.radius))
    edges = [polygon_edges(room)] + [polygon_edges(b) for b in boxes]
    return BodyWorld(
        room=room,
        edges=np.concatenate(edges, axis=0),
        boxes=tuple(boxes),
        discs=np.asarray(discs, dtype=float).reshape(-1, 3),
    )


def point_clearance(world: BodyWorld, points: np.ndarray) -> np.ndarray:
    """Distance from each point (N, 2) to the nearest thing it could touch (<0 inside one)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    p = pts[:, None, :]
    d = point_segment_distance(p, world.edges[None, :, 0], world.edges[None, :, 1]).min(axis=1)
    if len(world.discs):
        dc = np.linalg.norm(p - world.discs[None, :, :2], axis=-1) - world.discs[None, :, 2]
        d = np.minimum(d, dc.min(axis=1))
    inside = ~point_in_polygon(pts, world.room)
    for corners in world.boxes:
        inside |= point_in_polygon(pts, corners)
    return np.where(inside, -1.0, d)


def segment_clearance(world: BodyWorld, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """Distance from each segment p0[i]-p1[i] to walls, box sides and discs.

    Valid as the disc's clearance only when both endpoints are free: then a segment that
    keeps a positive distance from every edge cannot have entered a box or left the room.
    """
    a = p0[:, None, :]
    b = p1[:, None, :]
    d = segment_segment_distance(a, b, world.edges[None, :, 0], world.edges[None, :, 1])
    d = d.min(axis=1)
    if len(world.discs):
        dc = point_segment_distance(world.discs[None, :, :2], a, b) - world.discs[None, :, 2]
        d = np.minimum(d, dc.min(axis=1))
    return d


# ---------------------------------------------------------------- line of sight


@dataclass(frozen=True)
class Occluder:
    """Something that hides what is behind it between heights z0 and z1."""

    kind: str  # "box" or "disc"
    center: tuple[float, float]
    half: tuple[float, float]  # box half sizes along its own axes
    yaw: float
    radius: float
    z0: float
    z1: float


def occluders(scenario, skip_person: str | None = None) -> list[Occluder]:
    """Every obstacle and every person except ``skip_person`` (at final positions)."""
    out = []
    for ob in scenario.obstacles:
        if ob.kind == "box":
            half = (ob.size[0] / 2.0, ob.size[1] / 2.0)
            out.append(Occluder("box", ob.center, half, ob.yaw, 0.0, ob.z[0], ob.z[1]))
        else:
            out.append(Occluder("disc", ob.center, (0, 0), 0.0, ob.radius, ob.z[0], ob.z[1]))
    for person in scenario.persons:
        if person.id == skip_person:
            continue
        c = final_position(person)
        out.append(Occluder("disc", c, (0, 0), 0.0, person.radius, 0.0, person.height))
    return out


def sightline_blocked(
    points: np.ndarray, eye_z: float, target, target_z: float, occ: Occluder
) -> np.ndarray:
    """True where the 3-D line from (point, eye_z) to (target, target_z) passes through occ."""
    p0 = np.broadcast_to(np.asarray(target, dtype=float), points.shape)
    t0, t1 = clip_rows(p0, points - p0, occ)
    hit = t0 <= t1
    # z along the line from the target (t=0, target_z) to the point (t=1, eye_z)
    za = target_z + t0 * (eye_z - target_z)
    zb = target_z + t1 * (eye_z - target_z)
    return hit & (np.minimum(za, zb) <= occ.z1) & (np.maximum(za, zb) >= occ.z0)


def clip_rows(p0: np.ndarray, d: np.ndarray, occ: Occluder) -> tuple[np.ndarray, np.ndarray]:
    """Clip segments p0[i] + t d[i] against an occluder's footprint, row by row vectorised."""
    if occ.kind == "box":
        c, s = math.cos(occ.yaw), math.sin(occ.yaw)
        rel = p0 - np.asarray(occ.center)
        lp = np.stack([rel[:, 0] * c + rel[:, 1] * s, -rel[:, 0] * s + rel[:, 1] * c], 1)
        ld = np.stack([d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c], 1)
        t0 = np.zeros(len(p0))
        t1 = np.ones(len(p0))
        for axis in (0, 1):
            h = occ.half[axis]
            small = np.abs(ld[:, axis]) < 1e-15
            safe = np.where(small, 1.0, ld[:, axis])
            ta = (-h - lp[:, axis]) / safe
            tb = (h - lp[:, axis]) / safe
            lo = np.where(small, np.where(np.abs(lp[:, axis]) > h, 2.0, 0.0), np.minimum(ta, tb))
            hi = np.where(small, 1.0, np.maximum(ta, tb))
            t0 = np.maximum(t0, lo)
            t1 = np.minimum(t1, hi)
        return t0, t1
    rel = p0 - np.asarray(occ.center)
    a = np.maximum(np.sum(d * d, axis=1), 1e-18)
    b = 2.0 * np.sum(rel * d, axis=1)
    cc = np.sum(rel * rel, axis=1) - occ.radius**2
    disc = b * b - 4.0 * a * cc
    root = np.sqrt(np.maximum(disc, 0.0))
    t0 = np.maximum((-b - root) / (2.0 * a), 0.0)
    t1 = np.minimum((-b + root) / (2.0 * a), 1.0)
    return np.where(disc < 0, 2.0, t0), t1


def line_of_sight(
    points,
    target,
    room,
    occs: list[Occluder],
    eye_z: float = EYE_Z_M,
    target_z: float = CHEST_FRACTION * 1.1,
) -> np.ndarray:
    """True where a camera at (point, eye_z) sees (target, target_z) inside the room."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    room = np.asarray(room, dtype=float)
    ok = point_in_polygon(pts, room)
    walls = polygon_edges(room)
    tgt = np.broadcast_to(np.asarray(target, dtype=float), pts.shape)
    crosses = segments_cross(pts[:, None], tgt[:, None], walls[None, :, 0], walls[None, :, 1])
    ok &= ~crosses.any(axis=1)
    for occ in occs:
        ok &= ~sightline_blocked(pts, eye_z, target, target_z, occ)
    return ok


# ---------------------------------------------------------------- search


def graph_vertices(world: BodyWorld, radius: float) -> np.ndarray:
    """Candidate bend points: small polygons round every convex corner of the c-space."""
    grow = radius + CLEAR_MARGIN_M
    rings = [ring(v, grow, CORNER_SIDES) for v in reflex_vertices(world.room)]
    for corners in world.boxes:
        rings += [ring(v, grow, CORNER_SIDES) for v in corners]
    for x, y, r in world.discs:
        rings.append(ring((x, y), r + grow, DISC_SIDES))
    if not rings:
        return np.zeros((0, 2))
    pts = np.concatenate(rings, axis=0)
    return pts[point_clearance(world, pts) >= radius]


def visibility_matrix(world: BodyWorld, nodes: np.ndarray, radius: float) -> np.ndarray:
    """Boolean (N, N): the disc can slide straight from node i to node j."""
    n = len(nodes)
    i, j = np.triu_indices(n, k=1)
    free = np.zeros(len(i), dtype=bool)
    for lo in range(0, len(i), CHUNK):
        sl = slice(lo, lo + CHUNK)
        free[sl] = segment_clearance(world, nodes[i[sl]], nodes[j[sl]]) >= radius
    vis = np.zeros((n, n), dtype=bool)
    vis[i[free], j[free]] = True
    return vis | vis.T


def dijkstra(nodes: np.ndarray, vis: np.ndarray, source: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Shortest distances from ``source`` over the visibility graph, and predecessors."""
    n = len(nodes)
    dist = np.full(n, math.inf)
    prev = np.full(n, -1)
    dist[source] = 0.0
    heap = [(0.0, source)]
    done = np.zeros(n, dtype=bool)
    while heap:
        d, u = heapq.heappop(heap)
        if done[u]:
            continue
        done[u] = True
        nbrs = np.nonzero(vis[u] & ~done)[0]
        cand = d + np.linalg.norm(nodes[nbrs] - nodes[u], axis=1)
        better = cand < dist[nbrs]
        for v, dv in zip(nbrs[better], cand[better], strict=True):
            dist[v] = dv
            prev[v] = u
            heapq.heappush(heap, (float(dv), int(v)))
    return dist, prev


def good_standpoints(world, scenario, pts, radius, zone, eye_z) -> np.ndarray:
    """Mask of points in the follow zone where the disc is free and the camera sees her."""
    subject = scenario.subject
    s = np.asarray(final_position(subject))
    rho = np.linalg.norm(pts - s, axis=1)
    ok = (rho >= zone[0]) & (rho <= zone[1])
    ok[ok] = point_clearance(world, pts[ok]) >= radius
    occs = occluders(scenario, skip_person=subject.id)
    tz = CHEST_FRACTION * subject.height
    ok[ok] = line_of_sight(pts[ok], s, world.room, occs, eye_z, tz)
    return ok


def goal_samples(
    world: BodyWorld, scenario, radius: float, zone: tuple[float, float], eye_z: float
) -> np.ndarray:
    """Samples of the goal set's boundary (where a shortest route first enters it).

    A grid over the zone keeps the good cells with a neighbour that is not good; points
    on the zone's two circles are added, as the route mostly ends on the far one.
    """
    s = np.asarray(final_position(scenario.subject))
    axis = np.arange(-zone[1], zone[1] + GOAL_STEP_M / 2, GOAL_STEP_M)
    gx, gy = np.meshgrid(axis, axis)
    grid = s + np.stack([gx.ravel(), gy.ravel()], 1)
    good = good_standpoints(world, scenario, grid, radius, zone, eye_z).reshape(gx.shape)
    pad = np.pad(good, 1, constant_values=False)
    inner = pad[:-2, 1:-1] & pad[2:, 1:-1] & pad[1:-1, :-2] & pad[1:-1, 2:]
    edge = grid[(good & ~inner).ravel()]
    rims = [ring(s, r, max(16, int(2 * math.pi * r / GOAL_STEP_M))) for r in zone]
    rims = np.concatenate([s + (rim - s) * math.cos(math.pi / len(rim)) for rim in rims])
    rims = rims[good_standpoints(world, scenario, rims, radius, zone, eye_z)]
    return np.concatenate([edge, rims], axis=0)


def best_final_leg(
    world: BodyWorld, nodes, dist, goals: np.ndarray, radius: float
) -> tuple[float, int, int]:
    """min over reachable nodes v and goals g with a free leg of dist[v] + |v - g|."""
    best, best_v, best_g = math.inf, -1, -1
    for v in np.argsort(dist):
        if not math.isfinite(dist[v]) or dist[v] >= best:
            break
        tot = dist[v] + np.linalg.norm(goals - nodes[v], axis=1)
        cand = np.nonzero(tot < best)[0]
        cand = cand[np.argsort(tot[cand])]
        lo, size = 0, FIRST_CHUNK
        while lo < len(cand):
            idx = cand[lo : lo + size]
            src = np.broadcast_to(nodes[v], (len(idx), 2))
            free = segment_clearance(world, src, goals[idx]) >= radius
            if free.any():
                k = idx[np.argmax(free)]
                best, best_v, best_g = float(tot[k]), int(v), int(k)
                break
            lo, size = lo + size, min(4 * size, CHUNK)  # the nearest legs are free most often
    return best, best_v, best_g


def oracle_path(
    scenario,
    robot_radius: float = ROBOT_RADIUS_M,
    zone: tuple[float, float] = FOLLOW_ZONE_M,
    eye_z: float = EYE_Z_M,
) -> tuple[float, list[tuple[float, float]]]:
    """The shortest route's length and its polyline; (inf, []) when no standpoint is reachable."""
    world = body_world(scenario)
    start = np.asarray(scenario.robot_pose[:2], dtype=float)
    if point_clearance(world, start[None])[0] < robot_radius:
        return math.inf, []
    goals = goal_samples(world, scenario, robot_radius, zone, eye_z)
    if len(goals) == 0:
        return math.inf, []
    if start_is_goal(world, scenario, start, zone, eye_z):
        return 0.0, [(float(start[0]), float(start[1]))]
    nodes = np.concatenate([start[None], graph_vertices(world, robot_radius)], axis=0)
    vis = visibility_matrix(world, nodes, robot_radius)
    dist, prev = dijkstra(nodes, vis)
    best, v, g = best_final_leg(world, nodes, dist, goals, robot_radius)
    if not math.isfinite(best):
        return math.inf, []
    chain = [tuple(goals[g])]
    while v >= 0:
        chain.append(tuple(nodes[v]))
        v = int(prev[v])
    return best, [(float(x), float(y)) for x, y in reversed(chain)]


def start_is_goal(world, scenario, start, zone, eye_z) -> bool:
    """True when the robot already stands in the zone and sees the subject."""
    s = np.asarray(final_position(scenario.subject))
    rho = float(np.linalg.norm(start - s))
    if not zone[0] <= rho <= zone[1]:
        return False
    occs = occluders(scenario, skip_person=scenario.subject.id)
    tz = CHEST_FRACTION * scenario.subject.height
    return bool(line_of_sight(start[None], s, world.room, occs, eye_z, tz)[0])


def oracle_length(
    scenario,
    robot_radius: float = ROBOT_RADIUS_M,
    zone: tuple[float, float] = FOLLOW_ZONE_M,
    eye_z: float = EYE_Z_M,
) -> float:
    """Length (m) of the shortest collision-free route to a standpoint that sees the subject."""
    return oracle_path(scenario, robot_radius, zone, eye_z)[0]


# ---------------------------------------------------------------- one side only

BARRIER_M = 50.0  # length of the virtual wall that closes one side (beyond any room)


def segment_obstacle_gap(a, b, ob) -> float:
    """Distance from the segment a-b to one obstacle's footprint (0 when they meet)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if ob.kind == "cylinder":
        return max(0.0, float(point_segment_distance(np.asarray(ob.center), a, b)) - ob.radius)
    corners = box_corners(ob.center, ob.size, ob.yaw)
    if point_in_polygon(np.stack([a, b]), corners).any():
        return 0.0
    sides = polygon_edges(corners)
    return float(segment_segment_distance(a, b, sides[:, 0], sides[:, 1]).min())


def first_blocking(scenario, robot_radius: float = ROBOT_RADIUS_M):
    """The body-blocking obstacle the robot meets first on its straight line to the subject."""
    start = np.asarray(scenario.robot_pose[:2], dtype=float)
    goal = np.asarray(final_position(scenario.subject))
    hits = [
        (float(np.dot(np.asarray(ob.center) - start, goal - start)), k)
        for k, ob in enumerate(scenario.obstacles)
        if blocks_body(ob.z) and segment_obstacle_gap(start, goal, ob) < robot_radius
    ]
    return scenario.obstacles[min(hits)[1]] if hits else None


def side_barrier(scenario, ob, side: str):
    """A thin wall from the obstacle's centre out through the walls on the side NOT taken."""
    start = np.asarray(scenario.robot_pose[:2], dtype=float)
    goal = np.asarray(final_position(scenario.subject))
    d = (goal - start) / np.linalg.norm(goal - start)
    left = np.array([-d[1], d[0]])
    closed = -left if side == "left" else left
    centre = np.asarray(ob.center) + closed * BARRIER_M / 2
    yaw = math.atan2(d[1], d[0])
    return type(ob)("box", tuple(centre), (0.02, BARRIER_M), yaw, None, (0.0, 0.01))


def side_oracle_length(
    scenario,
    side: str,
    robot_radius: float = ROBOT_RADIUS_M,
    zone: tuple[float, float] = FOLLOW_ZONE_M,
    eye_z: float = EYE_Z_M,
) -> float:
    """The oracle with the route forced to pass the first blocking obstacle on ``side``.

    Without any obstacle on the straight line both sides give the plain oracle.
    """
    ob = first_blocking(scenario, robot_radius)
    if ob is None:
        return oracle_length(scenario, robot_radius, zone, eye_z)
    barrier = side_barrier(scenario, ob, side)
    closed = replace(scenario, obstacles=(*scenario.obstacles, barrier))
    return oracle_length(closed, robot_radius, zone, eye_z)
