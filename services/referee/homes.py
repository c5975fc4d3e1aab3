"""Rooms drawn like real homes, for `carmi referee generate --category` (docs/rooms.md).

- ``table``: one or two legless table tops (top at 0.6-0.8 m, 4 cm thick) across the way
  from the robot to her; the rest of the room as in a default room, she in sight.
- ``passage``: a rectangular room split by a row of low furniture (0.6-0.9 m) from wall to
  wall between the robot and her, but for one passage 0.7-1.0 m wide: between the row's end
  and a wall (``wall``) or between two pieces (``between``); she in sight over the row.
- ``hidden-start``: she starts out of the depth camera's view: behind low furniture with
  her head above it (``low``), behind a full-height block (``block``), beside or behind
  the robot (``beside``), or in the next room through a doorway (``doorway``).

Every room is refused, and drawn again, when the oracle finds no standpoint the robot's
disc can reach and see her from (a subject that can never be reached or seen), or when the
robot would start blind to something it could drive into (`blind_start`).
Room k depends only on (seed, k, category).
"""

from __future__ import annotations

import math

import numpy as np

from services.referee import generate as G
from services.referee import oracle
from services.referee.scenario import ScenarioError, parse_scenario
from services.referee.world import wrap_angle

SALT = {"table": 0x7AB1E, "passage": 0x9A55, "hidden-start": 0x41DE}  # rng streams apart
TABLE_TOP_M = (0.6, 0.8)
TABLE_THICK_M = 0.04
TABLE_SIZE_M = ((0.8, 1.6), (0.6, 1.0))  # along, across the way
PASSAGE_M = (0.7, 1.0)
ROW_TOP_M = (0.6, 0.9)
ROW_DEPTH_M = (0.4, 0.8)
WALL_SLACK_M = 0.06  # the row's far end to the wall: no way through for anyone
SOFA_TOP_M = (0.8, 0.9)  # between a 1.1 m child's chest (0.79) and shoulders (0.90)
SOFA_SIZE_M = ((0.5, 0.9), (1.2, 2.2))  # depth along the sight line, length across
BLOCK_TOP_M = (1.8, 2.2)
BLOCK_SIZE_M = ((0.3, 0.6), (0.9, 1.6))
BEHIND_GAP_M = (0.05, 0.3)  # her disc to the furniture she hides behind
BESIDE_DEG = (60.0, 180.0)  # her bearing off the robot's heading (the depth view: +-35.3)
ROOM_M = (3.5, 6.0)  # each of the two rooms of a doorway room, along the wall between
DOOR_M = (0.8, 1.0)
INNER_WALL_M = 0.15


def draw_special_room(seed: int, k: int, category: str, sub: str | None) -> str:
    """The text of room k of a category: drawn until it validates and is acceptable."""
    rng = np.random.default_rng([seed, k, SALT[category]])
    name = f"{category}-{seed}-{k}"
    draw = {"table": draw_table_room, "passage": draw_passage_room, "hidden-start": draw_hidden}
    for _ in range(G.TRIES):
        room = draw[category](rng, sub)
        if room is None:
            continue
        room.strays = int(rng.integers(1, 4)) if rng.random() < G.STRAYS_SHARE else 0
        text = G.scenario_toml(name, seed * 1000 + k, room)
        try:
            sc = parse_scenario(text, file=f"{name}.toml")
        except ScenarioError:
            continue
        if acceptable(sc, category, sub):
            return describe(text, category, sub)
    raise RuntimeError(f"{name}: no acceptable room in {G.TRIES} draws")


def describe(text: str, category: str, sub: str | None) -> str:
    """The description line names the category and sub-kind."""
    tag = category if sub is None else f"{category} ({sub})"
    return text.replace('description = "Generated room', f'description = "{tag}: generated room', 1)


# ---------------------------------------------------------------- acceptance


def reachable(sc) -> bool:
    """The oracle finds a standpoint her follow zone offers that the disc reaches and that
    sees her chest: else she can never be reached or seen."""
    return math.isfinite(oracle.oracle_length(sc))


def start_view(sc, turned: bool):
    """(world, joints in sight (9,), tracked) at the start; `turned`: the head pointed at
    her first (as the robot's scan would)."""
    from services.referee import sensors
    from services.referee.profile import load_profile
    from services.referee.world import World

    profile = load_profile(sc.robot_profile)
    world = World(sc, profile, 0)
    if turned:
        world.head = G.head_toward(world, world.subject_chest())
    depth = profile["depth"]
    _, masks = sensors.joints_in_sight(world, [sc.subject], depth["body_max_range_m"])
    visible = masks[0]
    tracked = bool(visible.any()) and sensors.body_tracked(visible, depth["body_min_joint_share"])
    return world, visible, tracked


def near_sight_m(eye_z: float, z: tuple[float, float], vfov_deg: float, min_range_m: float):
    """The least horizontal distance from the depth camera at which it sees any part of
    heights `z` (bottom, top): the part nearest the eye's height, inside half the vertical
    field and no nearer than the camera's least range."""
    dz = abs(eye_z - min(max(eye_z, z[0]), z[1]))
    by_field = dz / math.tan(math.radians(vfov_deg) / 2.0)
    by_range = math.sqrt(max(min_range_m * min_range_m - dz * dz, 0.0))
    return max(by_field, by_range)


def footprint_gap(ob, xy) -> float:
    """Horizontal distance from point xy to an obstacle's footprint (0 inside it)."""
    p = np.asarray(xy, dtype=float)
    if ob.kind != "box":
        return max(math.dist(p, ob.center) - ob.radius, 0.0)
    corners = oracle.box_corners(ob.center, ob.size, ob.yaw)
    if oracle.point_in_polygon(p[None, :], corners)[0]:
        return 0.0
    sides = oracle.polygon_edges(corners)
    return float(oracle.point_segment_distance(p[None, :], sides[:, 0], sides[:, 1]).min())


def blind_start(sc) -> bool:
    """The robot starts where no sensor sees an obstacle it could drive into: one in the
    body's height whose underside is above the ring's beams, nearer the depth camera (on
    the body's axis) than it sees that obstacle's heights (`near_sight_m`). Room
    table-9528-25 started 0.40 m from a table top's corner at 0.57-0.61 m, which the
    camera sees from 0.50 m on: the robot drove into it at 1.0 s (docs/limits.md)."""
    from services.referee.profile import load_profile

    profile = load_profile(sc.robot_profile)
    depth, ring = profile["depth"], profile["ultrasonic"]
    eye = oracle.EYE_Z_M
    for ob in sc.obstacles:
        if not oracle.blocks_body(ob.z) or ob.z[0] <= ring["mount_height_m"]:
            continue
        need = near_sight_m(eye, ob.z, depth["vfov_deg"], depth["min_range_m"])
        if footprint_gap(ob, sc.robot_pose[:2]) < need:
            return True
    return False


def acceptable(sc, category: str, sub: str | None) -> bool:
    """Reachable, not a blind start, and what the category promises: in sight from the
    start (table, passage); out of the depth camera's view in the way the sub-kind says
    (hidden-start)."""
    if not reachable(sc) or blind_start(sc):
        return False
    if category != "hidden-start":
        return G.seen_from_start(sc)
    from services.referee.sensors import BODY_JOINTS

    names = [j[0] for j in BODY_JOINTS]
    if sub == "beside":  # out of view only for where she is: once turned to, she is seen
        return not start_view(sc, False)[2] and G.seen_from_start(sc)
    _, visible, tracked = start_view(sc, True)
    if sub == "low":  # her chest hidden, her head above the furniture
        return not visible[names.index("spine_chest")] and bool(visible[names.index("head")])
    return not visible.any() and not tracked  # block, doorway: nothing of her in sight


# ---------------------------------------------------------------- furniture


def box(center, size, yaw: float, z) -> dict:
    """A box obstacle as generate's Room holds it."""
    c = (float(center[0]), float(center[1]))
    return {"kind": "box", "center": c, "size": (float(size[0]), float(size[1])),
            "yaw": float(yaw), "z": (float(z[0]), float(z[1]))}  # fmt: skip


def in_the_way(ob: dict, a, b) -> bool:
    """The straight way from a to b passes within the robot's radius of the footprint."""
    corners = G.footprint(ob)
    if oracle.point_in_polygon(np.stack([np.asarray(a), np.asarray(b)]), corners).any():
        return True
    sides = oracle.polygon_edges(corners)
    gap = oracle.segment_segment_distance(np.asarray(a), np.asarray(b), sides[:, 0], sides[:, 1])
    return float(gap.min()) < G.ROBOT_RADIUS_M


def subject_and_robot(rng, polygon, walk: bool) -> G.Room | None:
    """A room with her and the robot as a default room draws them (no walk unless `walk`)."""
    room = G.Room(polygon=polygon)
    if not G.draw_subject_and_robot(rng, room):
        return None
    if not walk:
        room.persons[0].pop("path", None)
    return room


def draw_table_room(rng, _sub) -> G.Room | None:
    """Table tops across her way, then decoys and up to 5 other pieces."""
    room = subject_and_robot(rng, G.draw_polygon(rng), walk=True)
    if room is None:
        return None
    s, r = np.asarray(room.persons[0]["pose"][:2]), np.asarray(room.robot[:2])
    tables = 0
    for _ in range(int(rng.integers(1, 3))):
        for _ in range(20):
            centre = r + rng.uniform(0.35, 0.65) * (s - r) + rng.normal(0.0, 0.15, 2)
            size = (rng.uniform(*TABLE_SIZE_M[0]), rng.uniform(*TABLE_SIZE_M[1]))
            yaw = G.facing(r, s) + float(rng.choice([0.0, math.pi / 2])) + rng.normal(0, 0.2)
            top = float(rng.uniform(*TABLE_TOP_M))
            ob = box(centre, size, yaw, (top - TABLE_THICK_M, top))
            if G.obstacle_fits(room, ob) and in_the_way(ob, r, s):
                room.obstacles.append(ob)
                tables += 1
                break
    if not tables:
        return None
    G.draw_decoys(rng, room)
    G.draw_obstacles(rng, room, most=5, blocking=0.0)
    return room


def rectangle(rng) -> list[tuple[float, float]]:
    """A counter-clockwise rectangle of 6-10 m sides."""
    w, h = (float(v) for v in rng.uniform(*G.ROOM_SIDE_M, size=2))
    return [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)]


def row_pieces(lo: float, hi: float, gap: float, sub: str, rng) -> list[tuple[float, float]]:
    """Spans [a, b] of the row along [lo, hi] (wall to wall) leaving one passage `gap` wide:
    at one end against a wall, or between two pieces."""
    lo, hi = lo + WALL_SLACK_M, hi - WALL_SLACK_M
    if sub == "wall":
        if rng.random() < 0.5:
            return [(lo, hi + WALL_SLACK_M - gap)]
        return [(lo - WALL_SLACK_M + gap, hi)]
    piece = 0.4  # the shortest piece either side
    c_lo, c_hi = lo + piece + gap / 2, hi - piece - gap / 2
    if c_lo >= c_hi:
        return []
    c = float(rng.uniform(c_lo, c_hi))
    return [(lo, c - gap / 2), (c + gap / 2, hi)]


def draw_passage_room(rng, sub: str) -> G.Room | None:
    """A row of low furniture across the room between the robot and her, one passage
    through it; then decoys and up to 4 other pieces."""
    poly = rectangle(rng)
    room = subject_and_robot(rng, poly, walk=False)
    if room is None:
        return None
    s, r = np.asarray(room.persons[0]["pose"][:2]), np.asarray(room.robot[:2])
    axis = 0 if abs(s[0] - r[0]) >= abs(s[1] - r[1]) else 1  # the row lies across this axis
    if abs(s[axis] - r[axis]) < 2.5:
        return None
    at = r[axis] + rng.uniform(0.4, 0.6) * (s[axis] - r[axis])
    depth, top = float(rng.uniform(*ROW_DEPTH_M)), float(rng.uniform(*ROW_TOP_M))
    span = np.asarray(poly).max(axis=0)[1 - axis]
    gap = float(rng.uniform(*PASSAGE_M))
    pieces = row_pieces(0.0, float(span), gap, sub, rng)
    if not pieces:
        return None
    for a, b in pieces:
        centre = [0.0, 0.0]
        centre[axis], centre[1 - axis] = at, 0.5 * (a + b)
        size = (depth, b - a) if axis == 0 else (b - a, depth)
        ob = box(centre, size, 0.0, (0.0, top))
        if not G.obstacle_fits(room, ob):
            return None
        room.obstacles.append(ob)
    G.draw_decoys(rng, room)
    G.draw_obstacles(rng, room, most=4, blocking=0.0)
    return room


# ---------------------------------------------------------------- hidden starts


def draw_hidden(rng, sub: str) -> G.Room | None:
    """She starts out of the depth camera's view, as `sub` says; decoys and up to 5 other
    pieces as in a default room."""
    room = draw_doorway_room(rng) if sub == "doorway" else draw_hidden_in_one(rng, sub)
    if room is None:
        return None
    G.draw_decoys(rng, room)
    G.draw_obstacles(rng, room, most=5, blocking=0.0)
    return room


def draw_hidden_in_one(rng, sub: str) -> G.Room | None:
    """low / block: furniture just in front of her, seen from the robot; beside: the robot
    turned away from her."""
    room = subject_and_robot(rng, G.draw_polygon(rng), walk=False)
    if room is None:
        return None
    s, r = np.asarray(room.persons[0]["pose"][:2]), np.asarray(room.robot[:2])
    if sub == "beside":
        side = float(rng.choice([-1.0, 1.0]))
        off = math.radians(float(rng.uniform(*BESIDE_DEG)))
        room.robot = (room.robot[0], room.robot[1], wrap_angle(G.facing(r, s) + side * off))
        return room
    depth_m, length_m = SOFA_SIZE_M if sub == "low" else BLOCK_SIZE_M
    top_m = SOFA_TOP_M if sub == "low" else BLOCK_TOP_M
    depth, length = float(rng.uniform(*depth_m)), float(rng.uniform(*length_m))
    u = (r - s) / np.linalg.norm(r - s)
    centre = s + (G.PERSON_RADIUS_M + rng.uniform(*BEHIND_GAP_M) + depth / 2) * u
    ob = box(centre, (depth, length), G.facing(s, r), (0.0, float(rng.uniform(*top_m))))
    if not G.obstacle_fits(room, ob):
        return None
    room.obstacles.append(ob)
    return room


def doorway_polygon(rng) -> tuple[list[tuple[float, float]], float, float]:
    """Two rooms side by side along x, a wall INNER_WALL_M thick between them with one door
    0.8-1.0 m wide: (counter-clockwise polygon, x of the wall's near face, of its far face)."""
    w1, w2, h = (float(v) for v in rng.uniform(*ROOM_M, size=3))
    h = max(h, 4.0)
    door = float(rng.uniform(*DOOR_M))
    y0 = float(rng.uniform(0.5, h - 0.5 - door))
    x1, x2 = w1, w1 + INNER_WALL_M
    poly = [(0.0, 0.0), (x1, 0.0), (x1, y0), (x2, y0), (x2, 0.0), (x2 + w2, 0.0),
            (x2 + w2, h), (x2, h), (x2, y0 + door), (x1, y0 + door), (x1, h), (0.0, h)]  # fmt: skip
    return poly, x1, x2


def draw_doorway_room(rng) -> G.Room | None:
    """The robot in one room, she in the next, facing about the doorway's way."""
    poly, x1, x2 = doorway_polygon(rng)
    pts = np.asarray(poly)
    s = G.draw_point(rng, pts, G.WALL_MARGIN_M)
    r = G.draw_point(rng, pts, G.WALL_MARGIN_M)
    if s is None or r is None or not (s[0] > x2 + 0.3 and r[0] < x1 - 0.3):
        return None
    room = G.Room(polygon=poly)
    room.robot = (r[0], r[1], G.facing(r, s) + rng.uniform(-0.6, 0.6))
    room.persons.append({"id": "child", "role": "subject", "pose": (*s, G.facing(s, r))})
    return room
