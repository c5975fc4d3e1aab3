"""A clear view of her: the camera tracks her body but reports her chest joint as inferred
(hidden: her lower body behind a sofa or a low cabinet). Standing there, the robot follows a
head over furniture; a parent wants it where it sees her. In decider mode `map` the verdict
carries a plan to a standpoint in the follow zone from which the map has a clear line to her
(services/decider/planner.py), and it is planned round what hides her chest whenever that is
on the line between. So in map mode a hidden chest keeps the robot out of `idle`, and after
`view_after_s` loop 2 takes that plan (docs/search.md). In every other mode (no plan) nothing
changes: the paper's robot stops in the zone as before."""

from __future__ import annotations

from .. import pursuit
from ..context import Ctx, held_since


def map_path(ctx: Ctx):
    """This tick's planned path, (k, 2) odometry frame; (0, 2) outside map mode or without one."""
    v = ctx.verdict
    if not v or v.get("mode") != "map":
        return pursuit.as_path(None)
    return pursuit.as_path(v.get("path"))


def chest_hidden(ctx: Ctx) -> bool:
    """She is seen, and the camera reports the locked body's chest joint as inferred."""
    return ctx.seen and (ctx.subject or {}).get("chest_state") == "inferred"


def plan_round(ctx: Ctx) -> bool:
    """Map mode's verdict holds a path round something on the line to her."""
    plan = (ctx.verdict or {}).get("plan") or {}
    reason = str(plan.get("reason") or "")
    return len(map_path(ctx)) > 0 and not reason.startswith("no obstruction")


def view_hidden(ctx: Ctx) -> bool:
    """Her chest hidden, and a plan to where the map sees her: the zone is not reached yet."""
    return chest_hidden(ctx) and plan_round(ctx)


def view_blocked(ctx: Ctx) -> bool:
    """Her chest hidden for `view_after_s` within the follow zone's far edge, a plan round
    what hides it: go round along that plan."""
    since, p = ctx.mem.chest_hidden_t, ctx.p
    if since is None or ctx.t - since < p["view_after_s"] or not view_hidden(ctx):
        return False
    return ctx.range_m is not None and ctx.range_m <= p["follow_max_m"]


def chest_hidden_since(since: float | None, ctx: Ctx) -> float | None:
    """Since when her chest has been hidden (kept while it is), None when it is not."""
    return held_since(since, chest_hidden(ctx), ctx.t)
