"""One tick's context (inputs as numbers, parameters, memory, commands), the two sides, and
the ring readings every behaviour reads (no state beyond the tick, no I/O)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from . import sensing

if TYPE_CHECKING:
    from .memory import Memory

LEFT, RIGHT = 1, -1


def held_since(since: float | None, holding: bool, t: float) -> float | None:
    """Since when a condition has held: `since` kept while it holds (t on its first tick),
    None on a tick it does not."""
    if not holding:
        return None
    return t if since is None else since


SIDE_NAME = {LEFT: "left", RIGHT: "right"}
SIDE_OF = {"left": LEFT, "right": RIGHT}


@dataclass
class Ctx:
    """One tick: the inputs as numbers, the parameters, the memory, and the commands."""

    t: float
    p: dict
    mem: Memory
    base: str = "halted"  # loop 2's state as this tick begins
    subject: dict | None = None
    verdict: dict | None = None
    ranges: np.ndarray = field(default_factory=lambda: np.full(8, np.nan))
    bearings: np.ndarray = field(default_factory=lambda: np.arange(8) * (np.pi / 4))
    head: float = 0.0
    pose: tuple[float, float, float] | None = None
    grid: dict | None = None  # mapper/grid of this tick
    seen: bool = False
    theta: float | None = None  # subject direction, body frame (seen or dead-reckoned)
    range_m: float | None = None
    moved: float = 0.0  # odometry distance since the last tick
    turned: float = 0.0  # odometry yaw change since the last tick
    v: float = 0.0
    w: float = 0.0
    head_target: float = 0.0
    head_rate: float = 0.0
    scan_v: float = 0.0
    scan_w: float = 0.0
    decision: dict | None = None
    note: str = ""


def front_range(ctx: Ctx) -> float:
    return sensing.echo(ctx.ranges, sensing.FRONT)


def diagonal_range(ctx: Ctx) -> float:
    """Nearer of the two front-diagonal (+-45 deg) echoes."""
    return min(side_echoes(ctx.ranges, sensing.diagonal_index))


def diagonal_near(ctx: Ctx) -> bool:
    """A front-diagonal echo nearer than `obstacle_diag_m`: an obstruction beside the way."""
    return diagonal_range(ctx) < ctx.p["obstacle_diag_m"]


def side_echoes(ranges_m, index_of) -> tuple[float, float]:
    """(left, right) echoes of the sensor pair `index_of(side, n)` names (side, diagonal)."""
    n = len(ranges_m)
    return sensing.echo(ranges_m, index_of(LEFT, n)), sensing.echo(ranges_m, index_of(RIGHT, n))
