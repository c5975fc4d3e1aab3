"""Weight tuning and decider comparison, from decisions recorded in closed-loop runs.

Each room is driven twice from the same seed, its first path decision forced left, then
right, so both routes are measured. Until that first decision the two runs are the same
tick for tick, so the arrays the decider saw then (D', R', P') are recorded once, and any
decider (another mode, other weights) can be judged offline: which side would it have
chosen, and was that side's route the shorter? Tuning searches the weights on one set of
rooms and checks them on a disjoint set.
"""

import itertools
import json
import math
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from services.decider.logic import force_sum, side_tendencies, verdict
from services.referee import judge
from services.referee.engine import Engine
from services.referee.scenario import Scenario

SIDES = ("left", "right")


@dataclass
class Room:
    """One room's two routes and what the decider saw at the first decision."""

    name: str
    arrays: dict | None  # None: the robot never had to decide
    outcome: dict  # side -> outcome of the run forced to that side
    distance: dict  # side -> distance driven (m)

    def decided(self) -> bool:
        return self.arrays is not None and all(self.outcome[s] == "success" for s in SIDES)

    def shorter(self, side: str) -> bool:
        other = "right" if side == "left" else "left"
        return self.distance[side] <= self.distance[other]


def first_decision_arrays(records: list[dict]) -> dict | None:
    for r in records:
        if r.get("decision_arrays") is not None:
            return r["decision_arrays"]
    return None


def drive_room(engine: Engine, scenario: Scenario, seed: int) -> Room:
    runs = {
        side: engine.run_trial(scenario, seed, 0, {"statemachine": {"force_first_verdict": side}})
        for side in SIDES
    }
    return Room(
        name=scenario.name,
        arrays=first_decision_arrays(runs["left"].records),
        outcome={s: runs[s].outcome for s in SIDES},
        distance={s: judge.travelled(runs[s].records) for s in SIDES},
    )


def side_with(arrays: dict, weights: dict) -> str:
    """The verdict a paper-mode decider with these weights gives on recorded arrays."""
    total = force_sum(
        arrays["depth"],
        arrays["perimeter"],
        arrays["target"],
        weights["w_d"],
        weights["w_r"],
        weights["w_p"],
        weights.get("c_t", 1.0),
    )
    left, right = side_tendencies(total)
    return verdict(left, right, arrays["target_cell"], len(total))


def side_of_mode(arrays: dict, mode: str, weights: dict) -> str:
    if mode == "always-left":
        return "left"
    if mode == "always-right":
        return "right"
    if mode == "target-only":
        return side_with(arrays, {"w_d": 0.0, "w_r": 0.0, "w_p": 1.0})
    return side_with(arrays, weights)


def shorter_side_rate(rooms: list[Room], choose) -> float | None:
    judged = [r.shorter(choose(r.arrays)) for r in rooms if r.decided()]
    return sum(judged) / len(judged) if judged else None


def weight_grid() -> list[dict]:
    grid = itertools.product([1, 3, 10, 30], [0.1, 0.3, 1, 3], [0, 1, 5, 20])
    return [{"w_d": float(d), "w_r": float(r), "w_p": float(p), "c_t": 1.0} for d, r, p in grid]


def tune(train: list[Room], check: list[Room], current: dict) -> dict:
    """Best weights on `train`; reported with both sets' rates beside the current weights."""
    scored = [
        (shorter_side_rate(train, lambda a, w=w: side_with(a, w)) or 0.0, w) for w in weight_grid()
    ]
    best_rate = max(rate for rate, _ in scored)
    # among equals, the weights nearest the current ones (fewest surprises for a builder)
    ties = [w for rate, w in scored if rate == best_rate]
    best = min(
        ties,
        key=lambda w: sum(
            abs(np.log((w[k] + 1e-3) / (current[k] + 1e-3))) for k in ("w_d", "w_r", "w_p")
        ),
    )
    return {
        "current": {
            "weights": current,
            "train": shorter_side_rate(train, lambda a: side_with(a, current)),
            "check": shorter_side_rate(check, lambda a: side_with(a, current)),
        },
        "best": {
            "weights": best,
            "train": best_rate,
            "check": shorter_side_rate(check, lambda a: side_with(a, best)),
        },
        "rooms": {
            "train": sum(r.decided() for r in train),
            "check": sum(r.decided() for r in check),
        },
    }


def rooms_summary(rooms: list[Room], weights: dict) -> dict:
    """The paper decider beside always-left and target-only on the same rooms."""
    decided = [r for r in rooms if r.decided()]
    modes = ("paper", "always-left", "always-right", "target-only")
    return {
        "rooms": len(rooms),
        "decided": len(decided),
        "shorter_side_rate": {
            m: shorter_side_rate(rooms, lambda a, m=m: side_of_mode(a, m, weights)) for m in modes
        },
        "head_to_head": {
            m: head_to_head(rooms, weights, m) for m in ("always-left", "target-only")
        },
    }


def head_to_head(rooms: list[Room], weights: dict, other: str) -> dict:
    """The rooms where the paper decider and `other` choose different sides (and the two
    routes differ): how often each one's side was the shorter. A sign test: with no real
    difference each wins about half; `p_value` is the chance of the paper winning at least
    this many by luck."""
    wins = {"paper": 0, other: 0}
    for r in rooms:
        if not r.decided() or r.distance["left"] == r.distance["right"]:
            continue
        mine, theirs = (
            side_of_mode(r.arrays, "paper", weights),
            side_of_mode(r.arrays, other, weights),
        )
        if mine != theirs:
            wins["paper" if r.shorter(mine) else other] += 1
    n = sum(wins.values())
    return {"rooms": n, "wins": wins, "p_value": sign_test_p(wins["paper"], n)}


def sign_test_p(k: int, n: int) -> float | None:
    """P(X >= k) for X ~ Binomial(n, 1/2); None without rooms."""
    if n == 0:
        return None
    return sum(math.comb(n, i) for i in range(k, n + 1)) / 2**n


def current_weights() -> dict:
    from services.common.params import load_params

    p = load_params("decider")
    return {k: float(p[k]) for k in ("w_d", "w_r", "w_p", "c_t")}


def write_weights(path: Path, weights: dict, report: dict) -> None:
    lines = [
        "# decider weights found by `carmi tune` (check-set shorter-side rate improved)",
        "[params]",
    ]
    lines += [f"{k} = {v}" for k, v in weights.items()]
    lines.append(f"# {json.dumps(report)}")
    path.write_text("\n".join(lines) + "\n")
    tomllib.loads(path.read_text())  # what we wrote must load


def log(line: str) -> None:
    print(line, file=sys.stderr, flush=True)
