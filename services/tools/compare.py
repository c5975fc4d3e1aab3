"""`carmi compare --deciders ...`: deciders side by side on generated rooms (docs/compare.md).

Each room is driven in paper mode with its first decision forced left, then right (the paper,
target-only and always-left deciders are judged offline on the arrays recorded at that
decision, tune.py), and, when `map` is compared, in map mode three times: forced left, forced
right (the decider's plans and the state machine's first verdict), and on its own choice.
A decider's run in a room is the one it would have driven: a paper-family decider's forced
run on its side, the map decider's own run.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass, field

from services.referee import judge
from services.referee.runner import forced_side
from services.tools import tune

OFFLINE = ("paper", "always-left", "always-right", "target-only")
DECIDERS = (*OFFLINE, "map")
OUTCOMES = ("success", "collision", "timeout", "error")
TIE_M = 0.05  # routes this close are a tie in the head-to-head (left out of the sign test)


@dataclass
class Run:
    outcome: str
    distance_m: float
    first_side: str | None  # the side of the run's first path decision; None: no decision


@dataclass
class CompareRoom:
    name: str
    oracle_m: float
    paper: tune.Room  # the two forced paper-mode runs and the arrays of the first decision
    map_runs: dict = field(default_factory=dict)  # "left", "right", "own" -> Run
    sides: dict = field(default_factory=dict)  # decider -> side, read back from a document


def run_of(engine, scenario, seed: int, overrides: dict) -> Run:
    trial = engine.run_trial(scenario, seed, 0, overrides)
    first = judge.decisions(trial.records)
    return Run(
        trial.outcome, judge.travelled(trial.records), first[0]["verdict"] if first else None
    )


def drive_compare_room(engine, scenario, seed: int, with_map: bool) -> CompareRoom:
    from services.referee.oracle import oracle_length

    paper = tune.drive_room(engine, scenario, seed)
    room = CompareRoom(scenario.name, float(oracle_length(scenario)), paper)
    if with_map:
        mode = {"decider": {"mode": "map"}}
        for side in tune.SIDES:
            room.map_runs[side] = run_of(engine, scenario, seed, forced_side(dict(mode), side))
        room.map_runs["own"] = run_of(engine, scenario, seed, {"decider": {"mode": "map"}})
    return room


# ---------------------------------------------------------------- a decider's runs


def offline_side(room: CompareRoom, decider: str, weights: dict) -> str:
    """The side a paper-family decider takes (left when the robot never had to decide: both
    forced runs are then the same run)."""
    if decider in room.sides:  # a room read back from JSON: its arrays were not kept
        return room.sides[decider] or "left"
    arrays = room.paper.arrays
    return tune.side_of_mode(arrays, decider, weights) if arrays is not None else "left"


def run_for(room: CompareRoom, decider: str, weights: dict) -> Run:
    """The run this decider would have driven in this room."""
    if decider == "map":
        return room.map_runs["own"]
    side = offline_side(room, decider, weights)
    arrays = room.paper.arrays
    return Run(room.paper.outcome[side], room.paper.distance[side], side if arrays else None)


def side_runs(room: CompareRoom, decider: str) -> dict:
    """side -> (outcome, distance) of the two forced runs this decider is judged against."""
    if decider == "map":
        return {s: (room.map_runs[s].outcome, room.map_runs[s].distance_m) for s in tune.SIDES}
    return {s: (room.paper.outcome[s], room.paper.distance[s]) for s in tune.SIDES}


def decided_side(room: CompareRoom, decider: str, weights: dict) -> str | None:
    """The decider's side in a room where it decided and both forced runs succeeded; else
    None (the room says nothing about its choice)."""
    runs = side_runs(room, decider)
    if any(runs[s][0] != "success" for s in tune.SIDES):
        return None
    if decider == "map":
        return room.map_runs["own"].first_side
    return offline_side(room, decider, weights) if room.paper.arrays is not None else None


def was_shorter(room: CompareRoom, decider: str, side: str) -> bool:
    runs = side_runs(room, decider)
    other = "right" if side == "left" else "left"
    return runs[side][1] <= runs[other][1]


def summary(rooms: list[CompareRoom], decider: str, weights: dict) -> dict:
    runs = [run_for(r, decider, weights) for r in rooms]
    counts = {k: sum(run.outcome == k for run in runs) for k in OUTCOMES}
    sides = [(r, decided_side(r, decider, weights)) for r in rooms]
    judged = [was_shorter(r, decider, s) for r, s in sides if s is not None]
    ratios = [
        run.distance_m / r.oracle_m
        for r, run in zip(rooms, runs, strict=True)
        if run.outcome == "success" and math.isfinite(r.oracle_m) and r.oracle_m > 0
    ]
    return {
        "runs": "map" if decider == "map" else "paper",
        "rooms": len(rooms),
        "successes": counts["success"],
        "collisions": counts["collision"],
        "timeouts": counts["timeout"],
        "errors": counts["error"],
        "success_rate": counts["success"] / len(rooms) if rooms else None,
        "decided": len(judged),
        "shorter_side_rate": sum(judged) / len(judged) if judged else None,
        "median_distance_over_oracle": round(statistics.median(ratios), 4) if ratios else None,
    }


# ---------------------------------------------------------------- head to head


def beats(a: Run, b: Run, tie_m: float = TIE_M) -> bool | None:
    """True when run a is better than run b (it succeeded and b did not, or both succeeded
    and a's route is shorter by more than tie_m), False when b is, None for a tie (both
    failed, or routes within tie_m)."""
    ok_a, ok_b = a.outcome == "success", b.outcome == "success"
    if ok_a != ok_b:
        return ok_a
    if not ok_a or abs(a.distance_m - b.distance_m) <= tie_m:
        return None
    return a.distance_m < b.distance_m


def head_to_head(rooms: list[CompareRoom], a: str, b: str, weights: dict) -> dict:
    """Sign test of decider a against b over the rooms where one's run beat the other's
    (`beats`); `p_value` = P(X >= a's wins), X ~ Binomial(rooms, 1/2): the chance a would
    win this often if neither were better."""
    wins = {a: 0, b: 0}
    for r in rooms:
        better = beats(run_for(r, a, weights), run_for(r, b, weights))
        if better is not None:
            wins[a if better else b] += 1
    n = wins[a] + wins[b]
    return {"a": a, "b": b, "rooms": n, "wins": wins, "p_value": tune.sign_test_p(wins[a], n)}


def pairs(deciders: list[str]) -> list[tuple[str, str]]:
    """Each decider against every one listed after it."""
    return [(a, b) for k, a in enumerate(deciders) for b in deciders[k + 1 :]]


# ---------------------------------------------------------------- the document


def run_record(run: Run) -> dict:
    return {"outcome": run.outcome, "distance_m": round(run.distance_m, 3), "side": run.first_side}


def room_record(room: CompareRoom, deciders: list[str], weights: dict) -> dict:
    paper_runs = {
        s: {"outcome": room.paper.outcome[s], "distance_m": round(room.paper.distance[s], 3)}
        for s in tune.SIDES
    }
    return {
        "name": room.name,
        "oracle_m": round(room.oracle_m, 3),
        "paper_runs": paper_runs,
        "decided": room.paper.arrays is not None,
        "map_runs": {k: run_record(v) for k, v in room.map_runs.items()} or None,
        "sides": {d: run_for(room, d, weights).first_side for d in deciders},
    }


def document(rooms: list[CompareRoom], deciders: list[str], weights: dict, meta: dict) -> dict:
    """The compare JSON (docs/compare.md)."""
    return {
        **meta,
        "deciders": list(deciders),
        "weights": weights,
        "rooms": len(rooms),
        "summary": {d: summary(rooms, d, weights) for d in deciders},
        "head_to_head": [head_to_head(rooms, a, b, weights) for a, b in pairs(deciders)],
        "per_room": [room_record(r, deciders, weights) for r in rooms],
    }


RECORDED = {"recorded": True}  # the arrays of a read-back room's decision: it had one


def room_from_record(rec: dict) -> CompareRoom:
    """A room read back from a document's `per_room` entry: the runs, and the side each
    decider took there (the arrays it was judged on are not in the document)."""
    paper = tune.Room(
        rec["name"],
        RECORDED if rec["decided"] else None,
        {s: rec["paper_runs"][s]["outcome"] for s in tune.SIDES},
        {s: rec["paper_runs"][s]["distance_m"] for s in tune.SIDES},
    )
    map_runs = {
        k: Run(v["outcome"], v["distance_m"], v["side"]) for k, v in (rec["map_runs"] or {}).items()
    }
    return CompareRoom(rec["name"], rec["oracle_m"], paper, map_runs, dict(rec["sides"]))


def pool(docs: list[dict]) -> dict:
    """One document over the rooms of several (`carmi compare --pool`): the same deciders
    and weights in each; `seed` the list of their seeds, `count` the rooms asked for."""
    first = docs[0]
    for doc in docs[1:]:
        if doc["deciders"] != first["deciders"] or doc["weights"] != first["weights"]:
            raise ValueError("--pool: the documents compare other deciders or weights")
    rooms = [room_from_record(r) for doc in docs for r in doc["per_room"]]
    categories = {doc["category"] for doc in docs}
    meta = {
        "seed": [doc["seed"] for doc in docs],
        "count": sum(doc["count"] for doc in docs),
        "category": categories.pop() if len(categories) == 1 else None,
    }
    return document(rooms, first["deciders"], first["weights"], meta)


def parse_deciders(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in DECIDERS]
    if unknown or not names:
        raise ValueError(f"--deciders: unknown {unknown or text!r}; known: {', '.join(DECIDERS)}")
    return list(dict.fromkeys(names))
