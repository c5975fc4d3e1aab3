"""Scenario files: the frozen dataclasses the referee runs on, and their strict loader.

Format: docs/scenarios.md. Units: metres, seconds, radians.

One extension beyond that format: an optional table ``[ir]`` with ``strays = N``
(int >= 0, default 0): N stray bright spots (sun patches, reflections) fixed in the
world, placed from the scenario seed, that the IR camera sees like vest LEDs.

Everything else is refused before a trial runs, as ``ScenarioError(file, field, problem)``:
unknown fields at any level, wrong types, missing required fields, a bad name, a room that
is not a simple counter-clockwise polygon of >= 3 corners, spawn poses that overlap (robot
disc, people, obstacles whose height range meets the body, walls), not exactly one subject,
duplicate person ids, bad enums, z bottom >= top, sizes or radii <= 0, an unknown profile.
One leniency: docs/scenarios.md's example gives a box a cylinder's ``radius``; a field of the
other obstacle kind is type-checked and then dropped, not refused.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from services.common.files import FileRefused, read_text
from services.referee.profile import load_profile
from services.referee.world import (
    point_box_distance,
    point_in_polygon,
    point_segment_distance,
    polygon_edges,
    polygon_is_simple,
    polygon_signed_area,
    z_ranges_meet,
)


class ScenarioError(Exception):
    """A scenario file that does not validate; str is "FILE: FIELD: PROBLEM"."""

    def __init__(self, file: str, field: str, problem: str):
        super().__init__(f"{file}: {field}: {problem}")
        self.file = file
        self.field = field
        self.problem = problem


@dataclass(frozen=True)
class Person:
    id: str
    role: str  # "subject" (wears the IR vest) or "decoy"
    pose: tuple[float, float, float]  # x, y (m), yaw (rad) faced
    radius: float  # m
    height: float  # m
    path: tuple[tuple[float, float], ...]  # waypoints walked in order, then stands
    speed: float  # m/s along the path
    start_s: float  # s: when walking starts


@dataclass(frozen=True)
class Obstacle:
    kind: str  # "box" or "cylinder"
    center: tuple[float, float]  # m
    size: tuple[float, float] | None  # box only: length along its own x, y (m)
    yaw: float  # rad, box only
    radius: float | None  # m, cylinder only
    z: tuple[float, float]  # bottom, top (m)


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    time_limit_s: float
    trials: int
    seed: int
    robot_profile: str
    room: tuple[tuple[float, float], ...]  # counter-clockwise simple polygon (m)
    wall_height: float  # m
    robot_pose: tuple[float, float, float]  # x, y (m), yaw (rad) of the body
    robot_head: float  # rad, turntable relative to the body
    persons: tuple[Person, ...]
    obstacles: tuple[Obstacle, ...]
    expect_first_verdict: str | None
    expect_outcome: str | None
    ir_strays: int
    file: str

    @property
    def subject(self) -> Person:
        """The one person with role "subject"."""
        return next(p for p in self.persons if p.role == "subject")


# ---------------------------------------------------------------- loading

_NAME = re.compile(r"[a-z0-9-]+")
_TOP = {
    "name",
    "description",
    "time_limit_s",
    "trials",
    "seed",
    "robot_profile",
    "room",
    "robot",
    "person",
    "obstacle",
    "expect",
    "ir",
}
_ROOM = {"polygon", "wall_height"}
_ROBOT = {"pose", "head"}
_PERSON = {"id", "role", "pose", "radius", "height", "path", "speed", "start_s"}
_OBSTACLE = {"kind", "center", "size", "yaw", "radius", "z"}
_EXPECT = {"first_verdict", "outcome"}
_IR = {"strays"}
ROLES = ("subject", "decoy")
KINDS = ("box", "cylinder")
VERDICTS = ("left", "right")
OUTCOMES = ("success", "collision", "timeout", "error")
_MISSING = object()


class _Reader:
    """Typed field access on one TOML table, raising ScenarioError named by file and field."""

    def __init__(self, file: str, table: dict, where: str, allowed: set[str]):
        self.file, self.table, self.where = file, table, where
        unknown = sorted(set(table) - allowed)
        if unknown:
            self.fail(unknown[0], f"unknown field (allowed: {', '.join(sorted(allowed))})")

    def field(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def fail(self, key: str, problem: str):
        raise ScenarioError(self.file, self.field(key), problem)

    def raw(self, key: str, default=_MISSING):
        if key in self.table:
            return self.table[key]
        if default is _MISSING:
            self.fail(key, "required field missing")
        return default

    def string(self, key, default=_MISSING, choices=None) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str):
            self.fail(key, f"expected a string, got {type(v).__name__}")
        if choices is not None and v not in choices:
            self.fail(key, f"{v!r} is not one of {', '.join(choices)}")
        return v

    def integer(self, key, default=_MISSING, minimum=None) -> int:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(key, f"expected an integer, got {type(v).__name__}")
        if minimum is not None and v < minimum:
            self.fail(key, f"must be >= {minimum}, got {v}")
        return v

    def number(self, key, default=_MISSING, positive=False, nonneg=False) -> float:
        v = self.raw(key, default)
        v = _as_number(v)
        if v is None:
            self.fail(key, f"expected a number, got {type(self.raw(key, default)).__name__}")
        if positive and not v > 0:
            self.fail(key, f"must be > 0, got {v}")
        if nonneg and v < 0:
            self.fail(key, f"must be >= 0, got {v}")
        return v

    def vector(self, key, n: int, default=_MISSING) -> tuple[float, ...]:
        return _as_vector(self, key, self.raw(key, default), n)

    def points(self, key, default=_MISSING) -> tuple[tuple[float, float], ...]:
        v = self.raw(key, default)
        if not isinstance(v, list):
            self.fail(key, f"expected a list of [x, y] points, got {type(v).__name__}")
        return tuple(_as_vector(self, f"{key}[{i}]", p, 2) for i, p in enumerate(v))


def _as_number(v) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    if not math.isfinite(v):
        return None
    return float(v)


def _as_vector(reader: _Reader, key: str, v, n: int) -> tuple[float, ...]:
    if not isinstance(v, list) or len(v) != n:
        reader.fail(key, f"expected a list of {n} numbers, got {v!r}")
    out = tuple(_as_number(x) for x in v)
    if any(x is None for x in out):
        reader.fail(key, f"expected {n} finite numbers, got {v!r}")
    return out


def _tables(reader: _Reader, key: str) -> list[dict]:
    v = reader.raw(key, [])
    if not isinstance(v, list) or not all(isinstance(t, dict) for t in v):
        reader.fail(key, "expected an array of tables ([[" + key + "]])")
    return v


def _table(reader: _Reader, key: str, default=_MISSING) -> dict:
    v = reader.raw(key, default)
    if not isinstance(v, dict):
        reader.fail(key, "expected a table ([" + key + "])")
    return v


def _parse_room(file, top: _Reader):
    r = _Reader(file, _table(top, "room"), "room", _ROOM)
    poly = r.points("polygon")
    if len(poly) < 3:
        r.fail("polygon", f"needs at least 3 points, got {len(poly)}")
    if not polygon_is_simple(poly):
        r.fail("polygon", "not a simple polygon (edges cross, overlap or repeat a corner)")
    if polygon_signed_area(poly) <= 0:
        r.fail("polygon", "must be counter-clockwise")
    return poly, r.number("wall_height", 2.4, positive=True)


def _parse_person(file, i: int, table: dict) -> Person:
    r = _Reader(file, table, f"person[{i}]", _PERSON)
    return Person(
        id=r.string("id"),
        role=r.string("role", choices=ROLES),
        pose=r.vector("pose", 3),
        radius=r.number("radius", 0.15, positive=True),
        height=r.number("height", 1.1, positive=True),
        path=r.points("path", []),
        speed=r.number("speed", 0.4, nonneg=True),
        start_s=r.number("start_s", 0.0, nonneg=True),
    )


def _parse_obstacle(file, i: int, table: dict) -> Obstacle:
    r = _Reader(file, table, f"obstacle[{i}]", _OBSTACLE)
    kind = r.string("kind", choices=KINDS)
    # docs/scenarios.md's example gives a box a radius too: a field of the other kind is
    # type-checked, then left out (stored as None / 0), not refused.
    size = r.vector("size", 2) if kind == "box" or "size" in table else None
    yaw = r.number("yaw", 0.0)
    radius = r.number("radius", positive=True) if kind == "cylinder" or "radius" in table else None
    if kind == "box":
        if min(size) <= 0:
            r.fail("size", f"must be > 0, got {list(size)}")
        radius = None
    else:
        size, yaw = None, 0.0
    z = r.vector("z", 2, [0.0, 1.0])
    if z[0] < 0:
        r.fail("z", f"bottom must be >= 0, got {z[0]}")
    if z[0] >= z[1]:
        r.fail("z", f"bottom must be below top, got {list(z)}")
    return Obstacle(kind=kind, center=r.vector("center", 2), size=size, yaw=yaw, radius=radius, z=z)


def _parse_persons(file, top: _Reader) -> tuple[Person, ...]:
    persons = tuple(_parse_person(file, i, t) for i, t in enumerate(_tables(top, "person")))
    if not persons:
        top.fail("person", "at least one [[person]] (the subject) is required")
    seen = set()
    for i, p in enumerate(persons):
        if p.id in seen:
            raise ScenarioError(file, f"person[{i}].id", f"duplicate id {p.id!r}")
        seen.add(p.id)
    subjects = [i for i, p in enumerate(persons) if p.role == "subject"]
    if len(subjects) != 1:
        where = "person" if not subjects else f"person[{subjects[1]}].role"
        raise ScenarioError(file, where, f"exactly one subject needed, found {len(subjects)}")
    return persons


def _parse_expect(file, top: _Reader) -> tuple[str | None, str | None]:
    r = _Reader(file, _table(top, "expect", {}), "expect", _EXPECT)
    fv = r.string("first_verdict", None, choices=VERDICTS) if "first_verdict" in r.table else None
    out = r.string("outcome", None, choices=OUTCOMES) if "outcome" in r.table else None
    return fv, out


def parse_scenario(text: str, file: str = "<text>") -> Scenario:
    """A validated Scenario from TOML text; ScenarioError names file, field and problem."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(file, "<toml>", str(e)) from None
    top = _Reader(file, data, "", _TOP)
    name = top.string("name")
    if not _NAME.fullmatch(name):
        top.fail("name", f"{name!r} does not match [a-z0-9-]+")
    profile_name = top.string("robot_profile", "carmi")
    try:
        profile = load_profile(profile_name)
    except KeyError as e:
        top.fail("robot_profile", str(e.args[0]))
    room, wall_height = _parse_room(file, top)
    robot = _Reader(file, _table(top, "robot"), "robot", _ROBOT)
    ir = _Reader(file, _table(top, "ir", {}), "ir", _IR)
    first_verdict, outcome = _parse_expect(file, top)
    sc = Scenario(
        name=name,
        description=top.string("description", ""),
        time_limit_s=top.number("time_limit_s", positive=True),
        trials=top.integer("trials", 5, minimum=1),
        seed=top.integer("seed", 0, minimum=0),
        robot_profile=profile_name,
        room=room,
        wall_height=wall_height,
        robot_pose=robot.vector("pose", 3),
        robot_head=robot.number("head", 0.0),
        persons=_parse_persons(file, top),
        obstacles=tuple(
            _parse_obstacle(file, i, t) for i, t in enumerate(_tables(top, "obstacle"))
        ),
        expect_first_verdict=first_verdict,
        expect_outcome=outcome,
        ir_strays=ir.integer("strays", 0, minimum=0),
        file=file,
    )
    check_head(sc, profile)
    check_spawn(sc, profile)
    return sc


def load_scenario(path) -> Scenario:
    """Read and validate one scenario file."""
    p = Path(path)
    try:
        text = read_text(p)  # a binary file is refused here, not half-parsed
    except FileRefused as e:
        raise ScenarioError(str(p), "<file>", e.problem) from None
    return parse_scenario(text, file=str(p))


# ---------------------------------------------------------------- spawn checks


def check_head(sc: Scenario, profile: dict) -> None:
    """The start head angle is within the turntable's limit."""
    limit = math.radians(profile["head"]["limit_deg"])
    if abs(sc.robot_head) > limit:
        raise ScenarioError(sc.file, "robot.head", f"beyond the turntable limit +-{limit:.3f} rad")


def _footprints(sc: Scenario, profile: dict) -> list[tuple[str, tuple, float, float]]:
    """(field, centre, radius, height) of every disc that spawns: the robot, then people."""
    out = [
        ("robot.pose", sc.robot_pose[:2], profile["body"]["radius_m"], profile["body"]["height_m"])
    ]
    for i, p in enumerate(sc.persons):
        out.append((f"person[{i}].pose", p.pose[:2], p.radius, p.height))
    return out


def _obstacle_gap(o: Obstacle, center, radius: float) -> float:
    """Gap (m) between a disc and an obstacle's footprint; <= 0 when they overlap."""
    if o.kind == "box":
        return float(point_box_distance([center], o.center, o.size, o.yaw)[0]) - radius
    return math.hypot(center[0] - o.center[0], center[1] - o.center[1]) - o.radius - radius


def check_spawn(sc: Scenario, profile: dict) -> None:
    """Robot and people start inside the room, clear of the walls, obstacles and each other."""
    discs = _footprints(sc, profile)
    wall_a, wall_b = polygon_edges(sc.room)
    for k, (field, c, r, h) in enumerate(discs):
        if not point_in_polygon([c], sc.room)[0]:
            raise ScenarioError(sc.file, field, f"{list(c)} is outside the room")
        wall_gap = float(np.min(point_segment_distance([c], wall_a, wall_b))) - r
        if wall_gap <= 0:
            raise ScenarioError(sc.file, field, f"overlaps a wall by {-wall_gap:.3f} m")
        for other_field, c2, r2, _ in discs[:k]:
            gap = math.hypot(c[0] - c2[0], c[1] - c2[1]) - r - r2
            if gap <= 0:
                raise ScenarioError(sc.file, field, f"overlaps {other_field} by {-gap:.3f} m")
        for j, o in enumerate(sc.obstacles):
            gap = _obstacle_gap(o, c, r)
            if z_ranges_meet(o.z, (0.0, h)) and gap <= 0:
                raise ScenarioError(sc.file, field, f"overlaps obstacle[{j}] by {-gap:.3f} m")
    for i, p in enumerate(sc.persons):
        for k, w in enumerate(p.path):
            if not point_in_polygon([w], sc.room)[0]:
                raise ScenarioError(
                    sc.file, f"person[{i}].path[{k}]", f"{list(w)} is outside the room"
                )
