"""Searching: a scan that found no one goes back to where she was last held, approaching
that place as if she stood there, a few times at most until she is seen again."""

from dataclasses import dataclass

from .. import sensing
from ..context import Ctx
from .head import hold_estimate


@dataclass
class SearchMemory:
    last_place: tuple[float, float] | None = None  # odometry frame, kept when a scan begins
    scan_t0: float | None = None  # when the last scan began
    count: int = 0  # searches since she was last seen
    started_t: float | None = None  # when the current search began

    def scan_began(self, subject_xy, t: float) -> None:
        """A scan begins: keep her last place (unless none is known now) and the time."""
        self.last_place = subject_xy or self.last_place
        self.scan_t0 = t

    def found(self) -> None:
        """She is seen: no search is on, and the count starts again."""
        self.count, self.started_t = 0, None


def search_due(ctx: Ctx) -> bool:
    """A scan of `search_after_s` found no one, her last place is known, and fewer than
    `search_max` searches were made since she was last seen. Standing and scanning shows
    nothing new while furniture or another child stands between: in the alternates of
    nonuniform-scatter-right the robot scanned in place from 67 s to the time limit."""
    m, p = ctx.mem.search, ctx.p
    if m.last_place is None or m.scan_t0 is None or ctx.pose is None:
        return False
    return m.count < p["search_max"] and ctx.t - m.scan_t0 >= p["search_after_s"]


def start_search(ctx: Ctx) -> None:
    """Hold her last place again: the base approaches it as if she stood there (going
    round what is in the way), and peeks once she should be in the zone."""
    m, searching = ctx.mem, ctx.mem.search
    m.subject_xy = searching.last_place
    searching.count, searching.started_t = searching.count + 1, ctx.t
    ctx.range_m, ctx.theta = sensing.polar_from(ctx.pose, m.subject_xy)
    m.theta = ctx.theta
    ctx.note = f"search {searching.count}: her last place"
    hold_estimate(ctx)
