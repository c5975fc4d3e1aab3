"""The last stage before a command leaves the state machine: finite, within the robot's limits.

Like Nav2's velocity smoother followed by its collision monitor: whatever the loops asked
for, the published drive command is finite, |v| <= limit_v_mps, |w| <= limit_w_radps, and
moves from the previous published command by at most one acceleration step. A non-finite
value is never smoothed: it becomes a stop at once (and the caller counts it), as does a
stop for stale inputs (the base's state is then unknown, nothing to ramp from).

The acceleration step mirrors the base's own limit (the referee profile's `[drive]`): the
commands then are exactly the speeds the base reaches, so a run in the simulator is the
same with or without this stage. The time between two commands is taken to the
millisecond and at most `limit_dt_max_s` (one control tick): a late tick does not buy a
larger jump.
"""

import math
from dataclasses import dataclass


@dataclass
class Sent:
    """The previous published drive command and its time (None before the first)."""

    v: float = 0.0
    w: float = 0.0
    t: float | None = None


def clamp(x: float, lo: float, hi: float) -> float:
    """x limited to [lo, hi]."""
    return min(max(x, lo), hi)


def rate_limit(current: float, goal: float, max_step: float) -> float:
    """From current towards goal by at most max_step (the base's own arithmetic)."""
    return current + clamp(goal - current, -max_step, max_step)


def step_dt(t: float, last_t: float | None, dt_max: float) -> float:
    """Seconds granted to this acceleration step: the gap to the previous command, to the
    millisecond, within [0, dt_max]; dt_max for the first command (the base at rest)."""
    if last_t is None or not math.isfinite(t) or not math.isfinite(last_t):
        return dt_max
    return clamp(round(t - last_t, 3), 0.0, dt_max)


def non_finite(**values: float) -> list[str]:
    """Names of the values that are NaN or infinite (or not numbers at all)."""
    bad = []
    for name, x in values.items():
        try:
            ok = math.isfinite(x)
        except TypeError:
            ok = False
        if not ok:
            bad.append(name)
    return bad


def limit_drive(v: float, w: float, sent: Sent, dt: float, p: dict) -> tuple[float, float]:
    """(v, w) within the speed limits and one acceleration step from the previous command."""
    v = clamp(v, -p["limit_v_mps"], p["limit_v_mps"])
    w = clamp(w, -p["limit_w_radps"], p["limit_w_radps"])
    v = rate_limit(sent.v, v, p["limit_accel_mps2"] * dt)
    w = rate_limit(sent.w, w, p["limit_turn_accel_radps2"] * dt)
    return v, w


def limit_head(angle: float, rate: float, p: dict) -> tuple[float, float]:
    """Head target within the turntable's travel, rate within [0, head_rate_max]."""
    limit = p["head_limit_rad"]
    return clamp(angle, -limit, limit), clamp(rate, 0.0, p["head_rate_max"])


def drive_command(v, w, sent: Sent, t: float, stop_now: bool, p: dict):
    """The drive command to publish and what was wrong: (v, w, names of non-finite values).

    `stop_now` (stale inputs) gives 0, 0 at once; so does any non-finite value.
    """
    bad = non_finite(v=v, w=w)
    if bad or stop_now:
        return 0.0, 0.0, bad
    v, w = limit_drive(float(v), float(w), sent, step_dt(t, sent.t, p["limit_dt_max_s"]), p)
    return v, w, []


def head_command(angle, rate, measured, p: dict):
    """The turntable command to publish and the names of non-finite values.

    A non-finite target holds the head where it is (the measured angle, else straight
    ahead) with rate 0; a non-finite rate alone gives rate 0.
    """
    bad = non_finite(angle=angle, rate=rate)
    if "angle" in bad:
        hold = measured if not non_finite(measured=measured) else 0.0
        return *limit_head(float(hold), 0.0, p), bad
    return *limit_head(float(angle), 0.0 if bad else float(rate), p), bad
