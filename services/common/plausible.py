"""Inputs the codec lets through (finite, of their schema) that no sensor can have measured.

The codec refuses NaN and inf but passes every finite number. The state machine adds angles
(odometry yaw + head angle + subject bearing) and takes their cosine: a head angle of 1e308
and a bearing of 1e308 summed to inf and `math.cos` raised ValueError (the hostile-input
fuzz, seed 2212, found it), so no command left that tick. Such an input is now refused: it
is handed on as missing, so the base stops for it as for a stale input, and the safety
reason names the field and its value. The decider's map mode refuses the same inputs (a grid
origin near 1e308 overflowed its planner's window) and takes the paper's verdict. Each bound
is a named parameter of both services (config.toml), its number in the robot description
(robot.toml `[plausible]`): far beyond anything the robot can measure, and far below where
the sums could overflow.
"""

from __future__ import annotations

import math

import numpy as np

# topic -> field -> the parameter bounding |field|; "range_m" is also refused below 0
BOUNDS = {
    "state/turntable": {"angle": "input_head_max_rad"},
    "locker/subject": {"bearing": "input_bearing_max_rad", "range_m": "input_range_max_m"},
    "state/odometry": {
        "x": "input_pose_max_m",
        "y": "input_pose_max_m",
        "yaw": "input_yaw_max_rad",
    },
}
NON_NEGATIVE = {"range_m"}


def field_problem(name: str, value, limit: float) -> str | None:
    """Why a number cannot be a measurement, or None (None values are left to the caller)."""
    if value is None:
        return None
    x = float(value)
    low = 0.0 if name in NON_NEGATIVE else -limit
    if not (math.isfinite(x) and low <= x <= limit):
        return f"{name} {x:.6g} outside [{low:.6g}, {limit:.6g}]"
    return None


def grid_problem(grid: dict, p: dict) -> str | None:
    """Why a mapper/grid cannot be a map round the robot, or None."""
    pose_max, yaw_max = p["input_pose_max_m"], p["input_yaw_max_rad"]
    (ox, oy), (rx, ry, ryaw) = grid["origin"], grid["robot"]
    checks = [
        ("origin[0]", ox, pose_max),
        ("origin[1]", oy, pose_max),
        ("robot[0]", rx, pose_max),
        ("robot[1]", ry, pose_max),
        ("robot[2]", ryaw, yaw_max),
        ("resolution", grid["resolution"], p["input_grid_res_max_m"]),
    ]
    return next(filter(None, (field_problem(*c) for c in checks)), None)


def path_problem(verdict: dict, p: dict) -> str | None:
    """Why a verdict's planned path cannot lie round the robot (a waypoint beyond the poses
    odometry can report), or None; the path follower squares these coordinates."""
    path = verdict.get("path")
    if path is None or len(path) == 0:
        return None
    worst = float(np.max(np.abs(np.asarray(path, dtype=float))))
    return field_problem("path", worst, p["input_pose_max_m"])


def bounded_problem(topic: str, msg: dict, p: dict) -> str | None:
    """The first field of `msg` outside its bound in BOUNDS[topic], or None."""
    for name, param in BOUNDS.get(topic, {}).items():
        problem = field_problem(name, msg.get(name), p[param])
        if problem:
            return problem
    return None


def suspects_problem(subject: dict, p: dict) -> str | None:
    """Why a body of the locker's `suspects` cannot have been seen (its bearing or range
    outside the subject's bounds), or None; the search places them by the same sums."""
    for k, body in enumerate(subject.get("suspects") or []):
        problem = bounded_problem("locker/subject", body, p)
        if problem:
            return f"suspects[{k}].{problem}"
    return None


def message_problem(topic: str, msg: dict, p: dict) -> str | None:
    """The first field of `msg` (on `topic`) no sensor can have measured, or None."""
    if topic == "mapper/grid":
        return grid_problem(msg, p)
    if topic == "decider/verdict":
        return path_problem(msg, p)
    if topic == "locker/subject":
        return bounded_problem(topic, msg, p) or suspects_problem(msg, p)
    return bounded_problem(topic, msg, p)


def refuse_implausible(inputs: dict, p: dict) -> tuple[dict, dict[str, str]]:
    """(the inputs with each implausible message replaced by None, topic -> reason)."""
    refused = {}
    for topic, msg in inputs.items():
        if msg is not None:
            problem = message_problem(topic, msg, p)
            if problem:
                refused[topic] = problem
    if not refused:
        return inputs, refused
    return {t: (None if t in refused else m) for t, m in inputs.items()}, refused
