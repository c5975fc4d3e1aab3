"""What the loops remember between ticks: the shared part (her sightings, the body's last
pose and commands, the committed side) and each behaviour's own memory."""

from dataclasses import dataclass, field

import numpy as np

from .behaviours.escape import EscapeMemory
from .behaviours.explore import ExploreMemory
from .behaviours.follow_path import FollowPathMemory
from .behaviours.head import ScanMemory
from .behaviours.maneuver import ManeuverMemory
from .behaviours.pathfinding import PathfindingMemory
from .behaviours.peek import PeekMemory
from .behaviours.retreat import RetreatMemory
from .behaviours.search import SearchMemory


@dataclass
class Memory:
    """What the loops remember between ticks; a new trial starts from a fresh one.

    The shared part is what more than one behaviour (or logic.py) reads: her sightings and
    her dead-reckoned place, the body's last pose and commands, and the side committed for
    the current encounter. Each behaviour's own memory is the field under its name."""

    last_seen_t: float | None = None
    subject_xy: tuple[float, float] | None = None  # odometry frame, from the last sighting
    theta: float | None = None  # last subject direction in the body frame
    round_t: float | None = None  # last tick the base was going round an obstruction
    last_pose: tuple[float, float, float] | None = None
    map_stop_t: float | None = None  # since when the map's stop has held a forward command
    stop_t: float | None = None  # since when the ring's or the map's stop has held one
    back_stop_t: float | None = None  # since when a stop has held a backward command
    still_t: float | None = None  # since when the body has neither moved nor turned
    chest_hidden_t: float | None = None  # since when her chest has been reported inferred
    last_w: float = 0.0  # rad/s, last tick's body turn (fed forward to the head)
    head_target: float = 0.0  # rad, last tick's head command
    echoes: list = field(default_factory=list)  # [(t, clock, points, margins, by motion)]
    echo_clock: float = 0.0  # s the body has moved or turned (the echoes age by it)
    echo_t: float | None = None  # the last tick's time
    people: dict = field(default_factory=dict)  # body id -> (odom xy, echo_clock seen, margin)
    side: int | None = None  # committed side for the current encounter
    scan: ScanMemory = field(default_factory=ScanMemory)
    search: SearchMemory = field(default_factory=SearchMemory)
    retreat: RetreatMemory = field(default_factory=RetreatMemory)
    peek: PeekMemory = field(default_factory=PeekMemory)
    pathfinding: PathfindingMemory = field(default_factory=PathfindingMemory)
    maneuver: ManeuverMemory = field(default_factory=ManeuverMemory)
    escape: EscapeMemory = field(default_factory=EscapeMemory)
    explore: ExploreMemory = field(default_factory=ExploreMemory)
    follow_path: FollowPathMemory = field(default_factory=FollowPathMemory)

    def keep_echoes(
        self,
        t: float,
        moving: bool,
        points: np.ndarray,
        margins: np.ndarray,
        keep_s: float,
        by_motion: np.ndarray,
    ):
        """This tick's unmapped near echoes (and each one's margin) added, those that have
        aged keep_s forgotten. Those of `by_motion` (a person's, most likely) age only while
        the body moves or turns: standing, the cones sweep nothing new, so she stays unseen
        in the gap between two of them however long the wait (choice room 9106-9: held 2 s by
        an echo stop, the decoy's echoes forgotten, the body drove on into the decoy in the
        gap beside the front cone); the rest age by the clock."""
        if moving and self.echo_t is not None:
            self.echo_clock += t - self.echo_t
        self.echo_t = t
        kept = []
        for e in self.echoes:
            young = np.where(e[4], self.echo_clock - e[1], t - e[0]) < keep_s
            if young.any():
                kept.append((e[0], e[1], e[2][young], e[3][young], e[4][young]))
        self.echoes = kept + [(t, self.echo_clock, points, margins, np.asarray(by_motion, bool))]

    def keep_people(self, ids, xy: np.ndarray, margin: float, keep_s: float) -> None:
        """The bodies seen this tick at their place now (by id), and those not seen for
        keep_s of the body moving or turning (the echoes' clock: `keep_echoes` runs first)
        forgotten."""
        for k, body in enumerate(ids):
            self.people[body] = (np.asarray(xy[k], dtype=float), self.echo_clock, margin)
        self.people = {k: v for k, v in self.people.items() if self.echo_clock - v[1] < keep_s}

    def echo_points(self) -> tuple[np.ndarray, np.ndarray]:
        """(K, 2) odom points of the echoes and the people kept, and (K,) the margin each
        asks for."""
        pts = [e[2] for e in self.echoes] + [v[0][None, :] for v in self.people.values()]
        margins = [e[3] for e in self.echoes] + [np.array([v[2]]) for v in self.people.values()]
        if not pts:
            return np.zeros((0, 2)), np.zeros(0)
        return np.concatenate(pts).reshape(-1, 2), np.concatenate(margins)

    def end_encounter(self) -> None:
        """Halted or arrived: no side is committed, and what went round it, peeked or
        retreated stops (the escape's trap memory is left to the caller)."""
        self.side = None
        self.maneuver.stop()
        self.peek.stop()
        self.retreat.stop()
        self.follow_path.stop()
