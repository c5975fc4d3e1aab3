"""The two concurrent loops of the paper's Figure 6 as transition tables.

Loop 1 (head) gets one event per tick: `seen` when the locker holds the subject this
tick, `glimpsed` when only her marker is in view (no body locked), `unseen` otherwise.
Loop 2 (base) gets `lost` while loop 1 scans (it halts) and `sense` while loop 1 is
locked. Each row names a guard and an action from a behaviour module
(services/statemachine/behaviours/): guards are named functions of the tick's context;
actions write the tick's commands (`ctx.v`, `ctx.w`, `ctx.head_target`, `ctx.head_rate`)
and the memory that outlives a tick (`ctx.mem`). Exactly one row fires per loop per tick,
so every tick has commands.
"""

from .behaviours import (
    approach,
    escape,
    explore,
    follow_path,
    head,
    maneuver,
    pathfinding,
    peek,
    retreat,
    search,
    view,
)
from .tables import Transition

# ---------------------------------------------------------------- loop 1

HEAD_TABLE = (
    Transition("scan", "seen", "locked", None, head.track),
    Transition("scan", "glimpsed", "scan", None, head.creep),
    Transition("scan", "unseen", "locked", search.search_due, search.start_search),
    Transition("scan", "unseen", "explore", explore.explore_due, explore.start_explore),
    Transition("scan", "unseen", "scan", None, head.sweep),
    Transition("explore", "seen", "locked", None, explore.explore_found),
    Transition("explore", "glimpsed", "explore", None, explore.explore_glimpse),
    Transition("explore", "unseen", "explore", None, explore.explore_step),
    Transition("locked", "seen", "locked", None, head.track),
    Transition("locked", "glimpsed", "scan", head.lost_too_long, head.start_scan),
    Transition("locked", "glimpsed", "locked", None, head.hold_estimate),
    Transition("locked", "unseen", "scan", head.lost_too_long, head.start_scan),
    Transition("locked", "unseen", "locked", None, head.hold_estimate),
)


# ---------------------------------------------------------------- loop 2 table

BASE_STATES = ("halted", "idle", "approach", "pathfinding", "maneuver", "reset", "follow_path")

BASE_TABLE = tuple(Transition(s, "lost", "halted", None, approach.halt) for s in BASE_STATES) + (
    Transition("halted", "sense", "idle", approach.in_zone, approach.arrive),
    Transition("halted", "sense", "approach", None, approach.drive_approach),
    Transition("idle", "sense", "approach", approach.out_of_zone, approach.drive_approach),
    Transition("idle", "sense", "pathfinding", view.view_blocked, pathfinding.decide),
    Transition("idle", "sense", "idle", None, approach.hold_still),
    Transition("approach", "sense", "reset", approach.diverged, approach.realign),
    Transition("approach", "sense", "idle", approach.in_zone, approach.arrive),
    Transition("approach", "sense", "idle", approach.in_zone_held, approach.arrive),
    Transition("approach", "sense", "pathfinding", retreat.crowded, pathfinding.decide),
    Transition("approach", "sense", "pathfinding", retreat.near_round, pathfinding.decide),
    Transition("approach", "sense", "approach", retreat.retreat_due, retreat.retreat),
    Transition("approach", "sense", "idle", approach.in_zone_blocked, approach.arrive),
    Transition("approach", "sense", "approach", peek.peek_due, peek.peek),
    Transition("approach", "sense", "pathfinding", approach.blocked_ahead, pathfinding.decide),
    Transition("approach", "sense", "pathfinding", view.view_blocked, pathfinding.decide),
    Transition("approach", "sense", "approach", None, approach.drive_approach),
    Transition(
        "pathfinding", "sense", "follow_path", follow_path.path_ready, follow_path.start_path
    ),
    Transition(
        "pathfinding", "sense", "maneuver", pathfinding.side_chosen, maneuver.start_maneuver
    ),
    Transition("pathfinding", "sense", "pathfinding", None, pathfinding.decide),
    Transition(
        "maneuver", "sense", "follow_path", follow_path.plan_at_standpoint, follow_path.start_path
    ),
    Transition("maneuver", "sense", "reset", escape.escape_due, escape.start_return),
    Transition("maneuver", "sense", "reset", escape.abort_needed, escape.abort),
    Transition("maneuver", "sense", "reset", escape.extended_spent, escape.give_up),
    Transition("maneuver", "sense", "reset", escape.wall_gone, escape.give_up),
    Transition("maneuver", "sense", "reset", escape.wall_stalled, escape.give_up),
    Transition("maneuver", "sense", "approach", maneuver.way_clear, maneuver.end_maneuver),
    Transition("maneuver", "sense", "maneuver", None, maneuver.wander),
    Transition("follow_path", "sense", "idle", approach.in_zone, approach.arrive),
    Transition("follow_path", "sense", "maneuver", follow_path.path_gone, maneuver.start_maneuver),
    Transition("follow_path", "sense", "maneuver", follow_path.path_stuck, maneuver.start_maneuver),
    Transition("follow_path", "sense", "approach", follow_path.path_done, follow_path.end_path),
    Transition("follow_path", "sense", "follow_path", None, follow_path.drive_path),
    Transition("reset", "sense", "pathfinding", escape.back_at_waypoint, escape.decide_escape),
    Transition("reset", "sense", "reset", escape.returning, escape.drive_to_waypoint),
    Transition("reset", "sense", "approach", approach.aligned, approach.drive_approach),
    Transition("reset", "sense", "reset", None, approach.realign),
)
