"""Random rooms in the scenario format, for wider tests than the paper's seven.

``generate_rooms(out_dir, count, seed)`` writes ``room-<seed>-<k>.toml`` for k < count:
a rectangular or L-shaped room of 6-10 m, the subject (sometimes walking a short way),
0-3 decoys, the robot 3.5-6 m from her, 0-8 obstacles (blocks, long bars, cylinders and
hanging shelves, one often across the way), every spawn clear of the rest, the subject in
sight from the start. A room is drawn again when it does not validate, when she is hidden
from the start, or when the oracle finds no reachable standpoint. Room k depends
only on (seed, k), so the same seed always gives the same files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from services.common.params import load_params
from services.referee import oracle
from services.referee.scenario import ScenarioError, parse_scenario

ROOM_SIDE_M = (6.0, 10.0)
L_SHAPE_SHARE = 0.4  # share of rooms with a corner cut out
L_CUT_SHARE = (0.3, 0.5)  # the cut's share of each side
ROBOT_GAP_M = (3.5, 6.0)  # robot to subject
MAX_DECOYS = 3
MAX_OBSTACLES = 8
WALL_MARGIN_M = 0.5  # people and robot at least this far from a wall
SPAWN_MARGIN_M = 0.15  # spare gap between any two spawned things
BLOCKING_SHARE = 0.6  # rooms with an obstacle across the robot-subject line
WALKING_SHARE = 0.3  # rooms where the subject walks a short way
ROBOT_RADIUS_M = oracle.ROBOT_RADIUS_M
PERSON_RADIUS_M = 0.15
TRIES = 200  # draws per room before giving up
TIME_LIMIT_S = 240
TRIALS = 3
STRAYS_SHARE = 0.3  # rooms with 1-3 stray bright spots for the IR camera ([ir] strays)


# --category: "default" is the rooms above; the others are drawn by homes.py
CATEGORIES = ("default", "table", "passage", "hidden-start", "mixed")
MIXED = ("default", "table", "passage", "hidden-start")  # room k of a mixed batch: MIXED[k % 4]
HIDDEN_KINDS = ("low", "block", "beside", "doorway")  # where she hides at the start
PASSAGE_KINDS = ("wall", "between")  # furniture to a wall, or between two pieces


def room_kind(category: str, k: int) -> tuple[str, str | None]:
    """(category, sub-kind) of room k. The sub-kind depends on k alone, so room k of a
    mixed batch is room k of its category's batch: (k + k // 4) cycles through every
    sub-kind in each 4 rooms of a category's batch and in the 4 rooms of a category in
    16 of a mixed one."""
    kind = MIXED[k % len(MIXED)] if category == "mixed" else category
    kinds = {"hidden-start": HIDDEN_KINDS, "passage": PASSAGE_KINDS}.get(kind)
    return kind, None if kinds is None else kinds[(k + k // 4) % len(kinds)]


def room_name(seed: int, k: int, category: str = "default") -> str:
    """room-<seed>-<k> for a default room, <category>-<seed>-<k> for the others."""
    kind, _ = room_kind(category, k)
    return f"room-{seed}-{k}" if kind == "default" else f"{kind}-{seed}-{k}"


@dataclass
class Room:
    """A room being drawn: everything a scenario file holds."""

    polygon: list[tuple[float, float]]
    robot: tuple[float, float, float] = (0.0, 0.0, 0.0)
    persons: list[dict] = field(default_factory=list)
    obstacles: list[dict] = field(default_factory=list)
    strays: int = 0


# ---------------------------------------------------------------- drawing


def draw_polygon(rng: np.random.Generator) -> list[tuple[float, float]]:
    """A counter-clockwise rectangle, or an L with one corner cut away."""
    w, h = (float(v) for v in rng.uniform(*ROOM_SIDE_M, size=2))
    if rng.random() >= L_SHAPE_SHARE:
        return [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)]
    cw, ch = w * rng.uniform(*L_CUT_SHARE), h * rng.uniform(*L_CUT_SHARE)
    # the L with its top-right corner cut, then turned so the cut lands on any corner
    pts = np.array([[0, 0], [w, 0], [w, h - ch], [w - cw, h - ch], [w - cw, h], [0, h]])
    turns = int(rng.integers(4))
    for _ in range(turns):
        pts = np.stack([-pts[:, 1], pts[:, 0]], 1)
    pts -= pts.min(axis=0)
    return [(float(x), float(y)) for x, y in pts]


def draw_point(rng, polygon, margin: float) -> tuple[float, float] | None:
    """A uniform point of the polygon at least ``margin`` from every wall (None if unlucky)."""
    poly = np.asarray(polygon)
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    for _ in range(50):
        p = rng.uniform(lo, hi)
        if wall_gap(poly, p) >= margin:
            return (float(p[0]), float(p[1]))
    return None


def wall_gap(poly: np.ndarray, p) -> float:
    """Distance from a point to the walls; negative outside the room."""
    p = np.asarray(p, dtype=float)
    edges = oracle.polygon_edges(poly)
    d = float(oracle.point_segment_distance(p[None], edges[:, 0], edges[:, 1]).min())
    return d if oracle.point_in_polygon(p[None], poly)[0] else -d


def discs(room: Room) -> list[tuple[float, float, float]]:
    """(x, y, radius) of the robot and every person at start and end of her path."""
    out = [(room.robot[0], room.robot[1], ROBOT_RADIUS_M)]
    for p in room.persons:
        out += [(x, y, PERSON_RADIUS_M) for x, y in [p["pose"][:2], *p.get("path", [])]]
    return out


def clear_of_discs(room: Room, xy, radius: float) -> bool:
    """True when a disc at xy keeps SPAWN_MARGIN_M from every spawned disc and her walk."""
    if any(math.dist(xy, (x, y)) < radius + r + SPAWN_MARGIN_M for x, y, r in discs(room)):
        return False
    walk = room.persons[0].get("path") if room.persons else None
    if walk:
        gap = float(oracle.point_segment_distance(np.asarray(xy), *np.asarray(walk)))
        return gap >= radius + PERSON_RADIUS_M + SPAWN_MARGIN_M
    return True


def facing(frm, to) -> float:
    """Yaw (rad) looking from one point to another."""
    return math.atan2(to[1] - frm[1], to[0] - frm[0])


def draw_subject_and_robot(rng, room: Room) -> bool:
    """The subject (sometimes with a short walk), the robot 3.5-6 m away facing about her."""
    poly = np.asarray(room.polygon)
    s = draw_point(rng, poly, WALL_MARGIN_M)
    if s is None:
        return False
    gap, ang = rng.uniform(*ROBOT_GAP_M), rng.uniform(-math.pi, math.pi)
    r = (s[0] + gap * math.cos(ang), s[1] + gap * math.sin(ang))
    if wall_gap(poly, r) < WALL_MARGIN_M:
        return False
    room.robot = (r[0], r[1], facing(r, s) + rng.uniform(-0.6, 0.6))
    subject = {"id": "child", "role": "subject", "pose": (*s, facing(s, r))}
    if rng.random() < WALKING_SHARE:
        walk = draw_walk(rng, poly, s, r)
        if walk is not None:
            subject["path"] = walk
    room.persons.append(subject)
    return True


def draw_walk(rng, poly: np.ndarray, s, robot) -> list | None:
    """A straight walk of 1-3 m from s that keeps off the walls and clear of the robot."""
    ang, length = rng.uniform(-math.pi, math.pi), rng.uniform(1.0, 3.0)
    end = (s[0] + length * math.cos(ang), s[1] + length * math.sin(ang))
    if wall_gap(poly, end) < WALL_MARGIN_M:
        return None
    walls = oracle.polygon_edges(poly)
    a, b = np.asarray(s, dtype=float), np.asarray(end)
    if oracle.segment_segment_distance(a, b, walls[:, 0], walls[:, 1]).min() < WALL_MARGIN_M:
        return None  # an L room's inner corner can cut the way between two inside points
    gap = float(oracle.point_segment_distance(np.asarray(robot), np.asarray(s), np.asarray(end)))
    if gap < ROBOT_RADIUS_M + PERSON_RADIUS_M + SPAWN_MARGIN_M:
        return None
    return [s, end]


def draw_decoys(rng, room: Room) -> None:
    """0-3 decoys, most within 0.5-1.5 m of the subject, the rest anywhere."""
    poly = np.asarray(room.polygon)
    s, r = room.persons[0]["pose"][:2], room.robot[:2]
    for k in range(int(rng.integers(MAX_DECOYS + 1))):
        near = rng.random() < 0.6
        for _ in range(20):
            if near:
                a, d = rng.uniform(-math.pi, math.pi), rng.uniform(0.5, 1.5)
                xy = (s[0] + d * math.cos(a), s[1] + d * math.sin(a))
            else:
                xy = draw_point(rng, poly, WALL_MARGIN_M)
            ok = xy is not None and wall_gap(poly, xy) >= WALL_MARGIN_M
            if ok and clear_of_discs(room, xy, PERSON_RADIUS_M):
                pose = (float(xy[0]), float(xy[1]), facing(xy, r))
                room.persons.append({"id": f"decoy-{k + 1}", "role": "decoy", "pose": pose})
                break


def draw_obstacle(rng, centre) -> dict:
    """One piece of furniture at ``centre``: block, long bar, cylinder or hanging shelf.

    No mid-air table tops: a top at 0.4-0.75 m with no legs is seen by no sensor of this
    robot once it is near (the ring beams at 0.2 m, the depth array is trimmed to leave the
    floor out), so such a room would test the sensor suite, not the navigation. Shelves
    hang above the body (the robot passes under them; the depth camera's top trim must
    leave them out, as the paper's trims intend).
    """
    kind = rng.choice(["block", "bar", "cylinder", "shelf"], p=[0.4, 0.15, 0.15, 0.3])
    yaw = float(rng.choice([0.0, math.pi / 2, rng.uniform(-math.pi, math.pi)]))
    c = (float(centre[0]), float(centre[1]))
    if kind == "cylinder":
        top = float(rng.uniform(0.5, 1.2))
        return {"kind": "cylinder", "center": c, "radius": float(rng.uniform(0.15, 0.4)),
                "z": (0.0, top)}  # fmt: skip
    if kind == "shelf":
        size = (float(rng.uniform(0.8, 1.6)), float(rng.uniform(0.3, 0.6)))
        bottom = float(rng.uniform(1.3, 1.6))
        return {"kind": "box", "center": c, "size": size, "yaw": yaw, "z": (bottom, bottom + 0.3)}
    if kind == "bar":
        size = (float(rng.uniform(0.4, 0.8)), float(rng.uniform(2.0, 3.0)))
    else:
        size = (float(rng.uniform(0.3, 1.2)), float(rng.uniform(0.3, 1.2)))
    top = float(rng.choice([0.6, 0.8, 1.0, 1.8]))
    return {"kind": "box", "center": c, "size": size, "yaw": yaw, "z": (0.0, top)}


def footprint(ob: dict) -> np.ndarray:
    """Outline (N, 2) of an obstacle's footprint."""
    if ob["kind"] == "box":
        return oracle.box_corners(ob["center"], ob["size"], ob["yaw"])
    return oracle.ring(ob["center"], ob["radius"], 16)


def obstacle_fits(room: Room, ob: dict) -> bool:
    """Inside the walls and clear of every spawned disc and of the subject's walk."""
    outline = footprint(ob)
    poly = np.asarray(room.polygon)
    if not oracle.point_in_polygon(outline, poly).all():
        return False
    walls = oracle.polygon_edges(poly)
    sides = oracle.polygon_edges(outline)
    gap = oracle.segment_segment_distance(
        sides[:, None, 0], sides[:, None, 1], walls[None, :, 0], walls[None, :, 1]
    )
    if gap.min() < 0.05:
        return False
    world = oracle.BodyWorld(room=poly, edges=sides, boxes=(outline,), discs=np.zeros((0, 3)))
    pts = np.array([(x, y) for x, y, _ in discs(room)])
    radii = np.array([r for _, _, r in discs(room)])
    clear = point_gap(world, pts, outline)
    if (clear < radii + SPAWN_MARGIN_M).any():
        return False
    walk = room.persons[0].get("path")
    if walk:
        a, b = np.asarray(walk[0])[None], np.asarray(walk[1])[None]
        if oracle.segment_clearance(world, a, b)[0] < PERSON_RADIUS_M + SPAWN_MARGIN_M:
            return False
    return True


def point_gap(world: oracle.BodyWorld, pts: np.ndarray, outline: np.ndarray) -> np.ndarray:
    """Distance from points to one footprint (negative inside it)."""
    d = oracle.point_segment_distance(
        pts[:, None], world.edges[None, :, 0], world.edges[None, :, 1]
    )
    inside = oracle.point_in_polygon(pts, outline)
    return np.where(inside, -1.0, d.min(axis=1))


def draw_obstacles(
    rng, room: Room, most: int = MAX_OBSTACLES, blocking: float = BLOCKING_SHARE
) -> None:
    """0-`most` obstacles; the first often (`blocking`) across the way from the robot to
    the subject."""
    poly = np.asarray(room.polygon)
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    s = np.asarray(room.persons[0]["pose"][:2])
    r = np.asarray(room.robot[:2])
    for k in range(int(rng.integers(most + 1))):
        for _ in range(20):
            if k == 0 and rng.random() < blocking:
                centre = r + rng.uniform(0.3, 0.6) * (s - r) + rng.normal(0, 0.2, 2)
            else:
                centre = rng.uniform(lo, hi)
            ob = draw_obstacle(rng, centre)
            if obstacle_fits(room, ob):
                room.obstacles.append(ob)
                break


# ---------------------------------------------------------------- writing


def num(v: float) -> str:
    """A TOML float with 3 decimals."""
    return f"{float(v):.3f}"


def vec(vals) -> str:
    """A TOML array of floats."""
    return "[" + ", ".join(num(v) for v in vals) + "]"


def scenario_toml(name: str, seed: int, room: Room) -> str:
    """The scenario file's text."""
    lines = [
        f'name = "{name}"',
        f'description = "Generated room {name}: {len(room.obstacles)} obstacles, '
        f'{len(room.persons) - 1} decoys"',
        f"time_limit_s = {TIME_LIMIT_S}",
        f"trials = {TRIALS}",
        f"seed = {seed}",
        "",
        "[room]",
        "polygon = [" + ", ".join(vec(p) for p in room.polygon) + "]",
        "",
        "[robot]",
        f"pose = {vec(room.robot)}",
    ]
    for p in room.persons:
        lines += ["", "[[person]]", f'id = "{p["id"]}"', f'role = "{p["role"]}"']
        lines.append(f"pose = {vec(p['pose'])}")
        if p.get("path"):
            lines.append("path = [" + ", ".join(vec(w) for w in p["path"]) + "]")
    for ob in room.obstacles:
        lines += ["", "[[obstacle]]", f'kind = "{ob["kind"]}"', f"center = {vec(ob['center'])}"]
        if ob["kind"] == "box":
            lines += [f"size = {vec(ob['size'])}", f"yaw = {num(ob['yaw'])}"]
        else:
            lines.append(f"radius = {num(ob['radius'])}")
        lines.append(f"z = {vec(ob['z'])}")
    if room.strays:
        lines += ["", "[ir]", f"strays = {room.strays}"]
    lines += ["", "[expect]", 'outcome = "success"', ""]
    return "\n".join(lines)


def seen_from_start(sc) -> bool:
    """The subject is in sight from the robot's start, once the head turns to her: her chest
    to the depth camera, and enough of her vest's LEDs to the IR camera for airmt to call
    it a marker (its `min_blobs`).

    The paper's robot halts and scans in place until it finds her; it has no search. A
    room where she is hidden from the start tests a search the model does not have. The
    chest alone was not enough: in room 67 of seed 1002 a decoy 0.64 m in front of her hid
    every LED facing the robot while the chest's centre showed past him, so nothing was
    ever locked and the robot scanned for the whole time limit.
    """
    from services.referee.profile import load_profile
    from services.referee.world import World

    profile = load_profile(sc.robot_profile)
    world = World(sc, profile, 0)
    chest = world.subject_chest()
    world.head = head_toward(world, chest)
    eye = world.depth_camera_pose()[:3]
    reach = profile["depth"].get("body_max_range_m", profile["depth"]["max_range_m"])
    near = math.dist(eye[:2], chest[:2]) <= reach
    if not (near and world.line_of_sight(eye, chest, ignore=(sc.subject.id,))):
        return False
    return vest_leds_in_view(world) >= load_params("airmt")["min_blobs"]


def head_toward(world, xyz) -> float:
    """The head angle that points the cameras at a world point (past the turntable's limit
    the scan turns the body, so any bearing is reached)."""
    from services.referee.world import wrap_angle

    return wrap_angle(math.atan2(xyz[1] - world.y, xyz[0] - world.x) - world.yaw)


def vest_leds_in_view(world) -> int:
    """How many of the subject's vest LEDs the IR camera sees now (strays left out)."""
    from services.referee import sensors

    return len(sensors.ir_spots(world, strays=False))


def draw_room(seed: int, k: int, category: str = "default") -> str:
    """The text of room k for this seed: drawn until it validates and can be solved.

    `category` is one of CATEGORIES; "mixed" picks room k's category from MIXED.
    """
    kind, sub = room_kind(category, k)
    if kind != "default":
        from services.referee.homes import draw_special_room

        return draw_special_room(seed, k, kind, sub)
    rng = np.random.default_rng([seed, k])
    name = f"room-{seed}-{k}"
    for _ in range(TRIES):
        room = Room(polygon=draw_polygon(rng))
        if not draw_subject_and_robot(rng, room):
            continue
        draw_decoys(rng, room)
        draw_obstacles(rng, room)
        room.strays = int(rng.integers(1, 4)) if rng.random() < STRAYS_SHARE else 0
        text = scenario_toml(name, seed * 1000 + k, room)
        try:
            sc = parse_scenario(text, file=f"{name}.toml")
        except ScenarioError:
            continue
        if seen_from_start(sc) and math.isfinite(oracle.oracle_length(sc)):
            return text
    raise RuntimeError(f"{name}: no solvable room in {TRIES} draws")


def generate_rooms(out_dir, count: int, seed: int, category: str = "default") -> list[Path]:
    """Write ``count`` random rooms of a category into ``out_dir``; their paths, in order."""
    if category not in CATEGORIES:
        raise ValueError(f"unknown category {category!r} (one of {', '.join(CATEGORIES)})")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in range(count):
        path = out / f"{room_name(seed, k, category)}.toml"
        path.write_text(draw_room(seed, k, category))
        paths.append(path)
    return paths
