"""Path decider: depth, perimeter and target force arrays -> left or right (eq 18-22).

Cells: n across the depth camera's view, cell 0 at the left. Inputs are the repulsion
arrays D' (`kinect/depth_array`) and R' (`ultrasonic/ranges`) and the subject's target
cell p (`locker/subject`). A missing input (free-running mode, stale) counts as a zero
array; without a locked subject P' = 0 and the verdict is null (the arrays, T, L and R
are still published, as the paper's logs keep them).

Modes (per trial, `reset(overrides={"mode": ...})`): `paper` (eq 20-22), `always-left`,
`always-right` (the sums as in `paper`, the verdict forced), `target-only` (D' and R'
weighted 0: only P' decides).

Recorded contradiction (docs/model.md, section 2): two of the paper's logs disagree with its own
eq 22 (non-uniform clear, L = -109.1 vs R = -109.4 reported as "right"; non-uniform right,
-155.8 vs -108.2 reported as "left"). Eq 22 is the rule here: those sums give "left" and
"right" (tests/test_model_decider.py::test_verdict_eq22_with_the_papers_logged_sums).
"""

from __future__ import annotations

import numpy as np

from services.common.forces import ATTRACTIVE, inverse_square_force
from services.common.params import ParamLogic

MODES = ("paper", "always-left", "always-right", "target-only")


def target_distance(cells: int, p: float) -> np.ndarray:
    """Eq 18: r_i = |i - p| + 1 (the +1 keeps the target cell off a division by zero).

    p is the target's continuous position in cells (cell i's centre at i), not rounded.
    """
    return np.abs(np.arange(cells) - p) + 1.0


def target_attraction(cells: int, p: float | None, c_p: float = 1.0) -> np.ndarray:
    """Eq 19: P'_i = c_P / r_i^2, so a cell at the target holds c_P; all 0 without a target."""
    if p is None:
        return np.zeros(cells)
    return inverse_square_force(target_distance(cells, p), c_p, ATTRACTIVE)


def force_sum(depth, perimeter, target, w_d: float, w_r: float, w_p: float, c_t: float):
    """Eq 20: T_i = c_T * (w_D * D'_i + w_R * R'_i + w_P * P'_i).

    This is eq 10's one-dimensional field, T_i = F_att,i + F_rep,i, with each force weighted.
    """
    return c_t * (w_d * np.asarray(depth) + w_r * np.asarray(perimeter) + w_p * np.asarray(target))


def half_split(cells: int) -> int:
    """First cell of the right half: cells i < n/2 are the left half."""
    return (cells + 1) // 2


def side_tendencies(total) -> tuple[float, float]:
    """Eq 21: L = sum(T_i, i < n/2), R = sum(T_i, i >= n/2)."""
    total = np.asarray(total, dtype=float)
    split = half_split(len(total))
    return float(total[:split].sum()), float(total[split:].sum())


def side_of_cell(p: float | None, cells: int) -> str | None:
    """The half holding position p (the halves meet at n/2 - 0.5); None without p or on
    that boundary."""
    boundary = half_split(cells) - 0.5
    if p is None or p == boundary:
        return None
    return "left" if p < boundary else "right"


def verdict(left: float, right: float, p: float | None, cells: int) -> str:
    """Eq 22: the more positive side; a tie goes to the side holding p, then left (choice)."""
    if left > right:
        return "left"
    if right > left:
        return "right"
    return side_of_cell(p, cells) or "left"


def force_array(body: dict | None, field: str, cells: int) -> np.ndarray:
    """Array `field` of an input body, zeros when the input is missing."""
    if body is None:
        return np.zeros(cells)
    array = np.asarray(body[field], dtype=float)
    if array.shape != (cells,):
        raise ValueError(f"decider: {field} has shape {array.shape}, expected ({cells},)")
    return array


def subject_cell(subject: dict | None, cells: int) -> float | None:
    """The locked subject's target position p, clipped to the array; None when not locked."""
    if subject is None or not subject.get("locked") or subject.get("cell") is None:
        return None
    return float(min(max(float(subject["cell"]), 0.0), cells - 1.0))


class Logic(ParamLogic):
    """`kinect/depth_array` + `ultrasonic/ranges` + `locker/subject` -> `decider/verdict`."""

    name = "decider"

    def reset(self, seed: int = 0, overrides: dict | None = None) -> None:
        self.trial_params(overrides)
        if self.p["mode"] not in MODES:
            raise ValueError(f"decider: mode must be one of {MODES}, not {self.p['mode']!r}")

    def weights(self) -> tuple[float, float, float, float]:
        """(w_D, w_R, w_P, c_T) for the current mode."""
        p = self.p
        if p["mode"] == "target-only":
            return 0.0, 0.0, p["w_p"], p["c_t"]
        return p["w_d"], p["w_r"], p["w_p"], p["c_t"]

    def decide(self, depth, perimeter, p_cell: float | None) -> dict:
        cells, mode = self.p["cells"], self.p["mode"]
        target = target_attraction(cells, p_cell, self.p["c_p"])
        total = force_sum(depth, perimeter, target, *self.weights())
        left, right = side_tendencies(total)
        chosen = None
        if p_cell is not None:
            forced = {"always-left": "left", "always-right": "right"}
            chosen = forced.get(mode) or verdict(left, right, p_cell, cells)
        return {
            "depth": np.asarray(depth, dtype=float),
            "perimeter": np.asarray(perimeter, dtype=float),
            "target": target,
            "total": total,
            "left": left,
            "right": right,
            "verdict": chosen,
            "target_cell": p_cell,
            "mode": mode,
        }

    def step(self, inputs: dict, t: float) -> dict:
        cells = self.p["cells"]
        depth = force_array(inputs.get("kinect/depth_array"), "repulsion", cells)
        perimeter = force_array(inputs.get("ultrasonic/ranges"), "repulsion", cells)
        p_cell = subject_cell(inputs.get("locker/subject"), cells)
        return {"decider/verdict": self.decide(depth, perimeter, p_cell)}
