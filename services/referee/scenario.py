"""Scenario files: the frozen dataclasses the referee runs on, and their strict loader.

Format: /work/shared/design/SCENARIOS.md. Units: metres, seconds, radians.

One extension beyond that format: an optional table ``[ir]`` with ``strays = N``
(int >= 0, default 0): N stray bright spots (sun patches, reflections) fixed in the
world, placed from the scenario seed, that the IR camera sees like vest LEDs.
"""

from __future__ import annotations

from dataclasses import dataclass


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
