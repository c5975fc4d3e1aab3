"""Pathfinding: blocked ahead, stop and take a side to go round on (the decider's verdict, a
forced first one, or her side), committed for the whole encounter."""

from dataclasses import dataclass

from ..context import LEFT, RIGHT, SIDE_NAME, SIDE_OF, Ctx


@dataclass
class PathfindingMemory:
    decisions: int = 0  # sides taken this trial
    force_first: str | None = None  # "left" or "right": the trial's first decision, forced
    start_xy: tuple[float, float] | None = None  # odometry frame, where pathfinding last began


def side_chosen(ctx: Ctx) -> bool:
    return ctx.mem.side is not None


def record_decision(ctx: Ctx, taken: int, why: str) -> None:
    v = ctx.verdict or {}
    ctx.mem.pathfinding.decisions += 1
    ctx.decision = {
        "left": float(v.get("left") or 0.0),
        "right": float(v.get("right") or 0.0),
        "verdict": SIDE_NAME[taken],
        "decider": v.get("verdict"),
        "why": why,
    }


def decide(ctx: Ctx) -> None:
    """Pathfinding: stop, take this tick's verdict (or a forced first one), commit to it."""
    m, own = ctx.mem, ctx.mem.pathfinding
    ctx.v, ctx.w = 0.0, 0.0
    if ctx.pose is not None:
        own.start_xy = ctx.pose[:2]
    if m.side is not None:
        ctx.note = f"kept {SIDE_NAME[m.side]} (committed)"
        return
    if ctx.verdict is None:
        ctx.note = "waiting for a verdict"
        return
    said = ctx.verdict.get("verdict")
    if own.decisions == 0 and own.force_first in SIDE_OF:
        taken, why = SIDE_OF[own.force_first], "forced"
    elif said in SIDE_OF:
        taken, why = SIDE_OF[said], "decider"
    else:  # the decider had no subject: go round on the subject's side
        taken, why = (LEFT if (ctx.theta or 0.0) >= 0 else RIGHT), "subject side"
    m.side = taken
    record_decision(ctx, taken, why)
    ctx.note = f"took {SIDE_NAME[taken]} ({why})"
