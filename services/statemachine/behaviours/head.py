"""Loop 1, the head: track her, hold her dead-reckoned estimate while she is briefly unseen,
sweep (first toward where she was last seen), creep toward a marker seen without a body, and
when to give her up."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .. import control, sensing
from ..context import LEFT, RIGHT, Ctx, diagonal_near, front_range

if TYPE_CHECKING:
    from ..memory import Memory

GOING_ROUND = ("pathfinding", "maneuver", "follow_path", "reset")


@dataclass
class ScanMemory:
    direction: int = LEFT  # the way the sweep turns the head


def lost_too_long(ctx: Ctx) -> bool:
    """The subject has been unseen for longer than `occluded_lost_s` while the base goes
    round an obstruction or peeks past one: that is when she is expected to be hidden behind
    it (or beyond the head's reach on a way out of a trap), and dead reckoning still knows
    where. Otherwise longer than `lost_s`, counted from the end of the last encounter when
    that is later than her last sighting. A peek whose sidesteps are all made is over: kept
    to the longer limit, the robot stood 23 s at the third sidestep of a search, then scanned
    and searched again (choice room hidden-start-9129-76, found at 189.1 s; 104.2 s since)."""
    m = ctx.mem
    if m.last_seen_t is None:
        return True
    if going_round(ctx) or m.peek.on():
        return ctx.t - last_lead(m) > ctx.p["occluded_lost_s"]
    return ctx.t - hidden_since(m) > ctx.p["lost_s"]


def going_round(ctx: Ctx) -> bool:
    """The base is going round an obstruction as this tick begins."""
    return encounter_on(ctx.base, ctx.mem)


def encounter_on(base: str, m: Memory) -> bool:
    """In a going-round state, or a side still committed: an encounter not yet over."""
    return base in GOING_ROUND or m.side is not None


def last_lead(m: Memory) -> float:
    """Her last sighting, or the start of a search for her last place if later."""
    started = m.search.started_t
    return max(m.last_seen_t, started if started is not None else -math.inf)


def hidden_since(m: Memory) -> float:
    """Since when dead reckoning has had to hold her: her last sighting (or search), or the
    end of the last encounter if later (she is often still hidden just after going round)."""
    return max(last_lead(m), m.round_t if m.round_t is not None else -math.inf)


def track(ctx: Ctx) -> None:
    """Head rate proportional to the subject's bearing; the body's turn fed forward."""
    ctx.mem.search.found()
    bearing = float(ctx.subject["bearing"])
    ctx.head_target, ctx.head_rate = control.head_command(ctx.head, bearing, ctx.mem.last_w, ctx.p)


def hold_estimate(ctx: Ctx) -> None:
    """Subject briefly unseen: point the head where dead reckoning says she is."""
    if ctx.theta is None:
        ctx.head_target, ctx.head_rate = ctx.mem.head_target, ctx.p["head_rate_min"]
        return
    bearing = sensing.wrap(ctx.theta - ctx.head)
    ctx.head_target, ctx.head_rate = control.head_command(ctx.head, bearing, ctx.mem.last_w, ctx.p)


def sweep(ctx: Ctx) -> None:
    ctx.head_target, ctx.head_rate, ctx.scan_w = control.scan_command(
        ctx.head, ctx.mem.scan.direction, ctx.p
    )


def creep(ctx: Ctx) -> None:
    """Marker in view but no body locked yet (beyond the depth camera's body range): stop the
    sweep, turn the body under the head (the head counter-turns, so the view holds still)
    and creep ahead until the depth camera finds her body, or the front is too near."""
    p = ctx.p
    w = control.turn_rate(ctx.head, p)
    ctx.head_target, ctx.head_rate = 0.0, max(abs(w), p["head_rate_min"])
    if front_range(ctx) < p["obstacle_m"] or diagonal_near(ctx):
        sweep(ctx)  # no way ahead: scan on rather than stand before the obstruction for ever
        return
    cap = control.obstacle_speed_cap(front_range(ctx), p)
    ctx.scan_v = min(p["creep_v"] * control.alignment_factor(ctx.head, p), cap)
    ctx.scan_w = w


def start_scan(ctx: Ctx) -> None:
    """Sweep first toward the side the subject was last seen on; her last place is kept
    for a search."""
    m = ctx.mem
    if m.theta is not None:
        m.scan.direction = LEFT if m.theta >= 0 else RIGHT
    m.search.scan_began(m.subject_xy, ctx.t)
    m.subject_xy = None
    sweep(ctx)
