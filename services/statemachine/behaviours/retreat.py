"""Retreating sideways: she came nearer than the zone and something stands behind the robot,
so backing off cannot open the range; turn her off the body's axis and drive forward."""

import math
from dataclasses import dataclass

from .. import control, pursuit, sensing
from ..context import LEFT, RIGHT, SIDE_NAME, Ctx, front_range, side_echoes
from .approach import seen_by_marker
from .view import map_path, plan_round


@dataclass
class RetreatMemory:
    side: int | None = None  # the side the retreat turns her to, None when none is on
    angle: float = 0.0  # her bearing off the body's axis while retreating

    def stop(self) -> None:
        self.side = None


def back_blocked(ctx: Ctx) -> bool:
    """Something behind nearer than `retreat_clear_m`: backing off would stop at once."""
    back = sensing.back_indices(len(ctx.ranges))
    return sensing.nearest_in(ctx.ranges, back) < ctx.p["retreat_clear_m"]


def retreat_due(ctx: Ctx) -> bool:
    """She is seen nearer than the follow zone and the way back is blocked (or a retreat
    is on: until she is inside the inner zone, or inside the zone with the way ahead
    blocked, where in_zone_blocked takes over): backing off cannot open the range. In a
    generated room she walked up to the robot, whose back was to a wall; it stood there,
    stopped by the back echo, until the time limit."""
    p = ctx.p
    if p["retreat_v"] <= 0 or not seen_by_marker(ctx):
        return False
    if ctx.mem.retreat.side is None:
        return ctx.range_m < p["follow_min_m"] and back_blocked(ctx)
    near_edge = p["follow_min_m"] + p["zone_edge_tol_m"]  # where in_zone_blocked takes over
    stopped = front_range(ctx) < p["obstacle_m"] and ctx.range_m >= near_edge
    return ctx.range_m < control.inner_zone(p)[0] and not stopped


def crowded(ctx: Ctx) -> bool:
    """She is seen nearer than the follow zone, the body has neither moved nor turned for
    `crowded_s`, and map mode plans a way to the zone: backing off and the retreat are both
    held (a door's jamb behind, the wall beside it ahead). Choice room 9106-35 stood in a
    doorway 1.93 m from her for 180 s; the plan then leads out (pathfinding, follow_path)."""
    p, since = ctx.p, ctx.mem.still_t
    if not seen_by_marker(ctx) or ctx.range_m >= p["follow_min_m"] or since is None:
        return False
    return ctx.t - since >= p["crowded_s"] and len(map_path(ctx)) > 0


def near_round(ctx: Ctx) -> bool:
    """She is seen nearer than the follow zone, map mode's plan goes round something on the
    grid's line to her (`near_plan` on), and its goal lies more than `near_back_rad` off the
    way straight back from her: backing off is not the way to where the robot sees her.
    Found 1.15 m from her in a pocket between a full-height block and the wall, the robot
    backed off and her body dropped behind the block's edge, it turned back and found her,
    eight times, to the time limit (fresh room hidden-start-9116-14). Where the goal lies
    behind, backing off gets there sooner than turning round to drive the plan."""
    p, m = ctx.p, ctx.mem
    if not p["near_plan"] or not seen_by_marker(ctx) or ctx.range_m >= p["follow_min_m"]:
        return False
    path = map_path(ctx)
    if not plan_round(ctx) or ctx.pose is None or m.subject_xy is None:
        return False
    if pursuit.path_end_distance(ctx.pose, path) <= p["path_goal_tol_m"]:
        return False
    return off_the_way_back(ctx.pose[:2], m.subject_xy, path[-1]) > p["near_back_rad"]


def off_the_way_back(robot_xy, her_xy, goal_xy) -> float:
    """Angle (rad, 0..pi) between robot -> goal and the way straight back from her
    (her -> robot)."""
    back = math.atan2(robot_xy[1] - her_xy[1], robot_xy[0] - her_xy[0])
    to_goal = math.atan2(goal_xy[1] - robot_xy[1], goal_xy[0] - robot_xy[0])
    return abs(sensing.wrap(to_goal - back))


def roomier_side(ranges_m) -> int:
    """LEFT or RIGHT, whichever side sensor (+-90 deg, across the way a sideways retreat
    will drive) has the farther echo; a tie goes left. The back diagonals are left out:
    they see the same wall that blocks backing off."""
    left, right = side_echoes(ranges_m, sensing.side_index)
    return LEFT if left >= right else RIGHT


def retreat(ctx: Ctx) -> None:
    """Turn until she is `retreat_angle_rad` off the body's axis, behind on the other side
    from the roomier one, and drive forward: the range grows while the head stays on her
    (loop 1). Less than the 120 deg of a reset, so the body never counts as diverged. When
    the back diagonal on that side is nearer than `obstacle_m`, the wall behind runs that
    way too: drive along it, her 90 deg off the axis, not into it."""
    m, p = ctx.mem.retreat, ctx.p
    if m.side is None:
        m.side = roomier_side(ctx.ranges)
        m.angle = retreat_heading(ctx.ranges, m.side, p)
        ctx.note = f"retreat {SIDE_NAME[m.side]}"
    error = sensing.wrap(ctx.theta + m.side * m.angle)
    ctx.w = control.turn_rate(error, p)
    v = p["retreat_v"] * control.alignment_factor(error, p)
    ctx.v = min(v, control.obstacle_speed_cap(front_range(ctx), p))


def retreat_heading(ranges_m, side: int, p: dict) -> float:
    """Her bearing off the body's axis for a retreat on `side`: `retreat_angle_rad`, or 90 deg
    when the back diagonal on that side reads nearer than `obstacle_m`."""
    back_diagonal = sensing.echo(ranges_m, sensing.back_diagonal_index(side, len(ranges_m)))
    return math.pi / 2 if back_diagonal < p["obstacle_m"] else p["retreat_angle_rad"]
