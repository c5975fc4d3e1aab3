"""What the loops remember between ticks: the shared part (her sightings, the body's last
pose and commands, the committed side) and each behaviour's own memory."""

from dataclasses import dataclass, field

from .behaviours.head import ScanMemory
from .behaviours.maneuver import ManeuverMemory
from .behaviours.pathfinding import PathfindingMemory
from .behaviours.peek import PeekMemory
from .behaviours.retreat import RetreatMemory
from .behaviours.search import SearchMemory


@dataclass
class Memory:
    """What the loops remember between ticks; a new trial starts from a fresh one."""

    last_seen_t: float | None = None
    subject_xy: tuple[float, float] | None = None  # odometry frame, from the last sighting
    theta: float | None = None  # last subject direction in the body frame
    scan: ScanMemory = field(default_factory=ScanMemory)
    last_pose: tuple[float, float, float] | None = None
    last_w: float = 0.0
    head_target: float = 0.0
    side: int | None = None  # committed side for the current encounter
    pathfinding: PathfindingMemory = field(default_factory=PathfindingMemory)
    maneuver: ManeuverMemory = field(default_factory=ManeuverMemory)
    # local-minimum escape
    aborts: int = 0
    waypoint: tuple[float, float] | None = None
    last_aborted_side: int | None = None
    returning: bool = False
    return_t0: float = 0.0
    peek: PeekMemory = field(default_factory=PeekMemory)
    round_t: float | None = None  # last tick the base was going round an obstruction
    # retreating sideways: she came too near and something stands behind the robot
    retreat: RetreatMemory = field(default_factory=RetreatMemory)
    search: SearchMemory = field(default_factory=SearchMemory)
