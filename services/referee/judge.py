"""Judging: each tick's outcome, each trial's result, the run's summary (pure, no I/O).

The result document is exactly the JSON of docs/result-json.md.

A per-tick record (built by the referee's engine) is a dict with:
``t`` (s), ``robot`` [x, y, yaw], ``head`` (rad), ``subject`` [x, y], ``people`` {id: [x, y]},
``head_state``, ``base_state``, ``L``, ``R``, ``verdict`` (decider's current, may be None),
``decision`` (None or {"left", "right", "verdict"} when the state machine took a path
decision this tick), ``locked_is_subject`` (True / False / None = nothing locked),
``subject_visible`` (bool), ``collision`` (list of names touched), ``clearance_m``,
``range_m`` (camera to subject), ``line_of_sight`` (bool), and optionally
``subject_moving`` (bool, default False: while she still walks a trial cannot succeed).
"""

from __future__ import annotations

import math

from services.common.robot import robot

FOLLOW_ZONE_M = robot().follow_zone_m
DIGITS = 3  # rounding of every float in the result
OUTCOMES = ("success", "collision", "timeout", "error")
ALTERNATE_FACTOR = 2.0  # an alternate this many times its side's oracle or less is "within"


def rounded(value: float | None, digits: int = DIGITS) -> float | None:
    """A float fit for JSON: rounded, None for None, NaN or infinity."""
    if value is None:
        return None
    value = float(value)
    if not math.isfinite(value):
        return None
    return round(value, digits)


# ---------------------------------------------------------------- per tick


def in_follow_zone(range_m: float | None, zone: tuple[float, float] = FOLLOW_ZONE_M) -> bool:
    """True when the camera-to-subject range lies in the follow zone (ends included)."""
    return range_m is not None and zone[0] <= range_m <= zone[1]


def trial_outcome(
    record: dict, time_limit_s: float, follow_zone: tuple[float, float] = FOLLOW_ZONE_M
) -> str | None:
    """The outcome this tick settles, or None while the trial goes on.

    A touch wins over everything (a robot idling in the zone after bumping a decoy failed).
    """
    if record.get("collision"):
        return "collision"
    settled = (
        record.get("base_state") == "idle"
        and in_follow_zone(record.get("range_m"), follow_zone)
        and bool(record.get("line_of_sight"))
        and not record.get("subject_moving", False)
    )
    if settled:
        return "success"
    if record["t"] >= time_limit_s:
        return "timeout"
    return None


# ---------------------------------------------------------------- per trial


def travelled(records: list[dict]) -> float:
    """Path length (m) of the robot's body centre over the records."""
    total = 0.0
    for a, b in zip(records, records[1:], strict=False):
        total += math.hypot(b["robot"][0] - a["robot"][0], b["robot"][1] - a["robot"][1])
    return total


def decisions(records: list[dict]) -> list[dict]:
    """Every path decision taken, with its time and both tendencies."""
    out = []
    for rec in records:
        dec = rec.get("decision")
        if dec:
            out.append(
                {
                    "t": rounded(rec["t"]),
                    "left": rounded(dec.get("left")),
                    "right": rounded(dec.get("right")),
                    "verdict": dec.get("verdict"),
                }
            )
    return out


def collision_events(records: list[dict]) -> int:
    """Touches counted once each: a name counts when it starts being touched."""
    count, before = 0, set()
    for rec in records:
        now = set(rec.get("collision") or ())
        count += len(now - before)
        before = now
    return count


def lock_counts(records: list[dict]) -> dict:
    """Depth frames with the subject visible: locked on her, on someone else, on nobody."""
    counts = {"frames": 0, "correct": 0, "wrong": 0, "none": 0}
    for rec in records:
        if not rec.get("subject_visible"):
            continue
        counts["frames"] += 1
        locked = rec.get("locked_is_subject")
        key = "none" if locked is None else ("correct" if locked else "wrong")
        counts[key] += 1
    return counts


RELOCK_GAP_S = 1.0  # an absence from view this long or longer makes her return a relock


def found_s(records: list[dict]) -> float | None:
    """Sim time (s) of the first tick locked on the subject; None if never."""
    return next((rec["t"] for rec in records if rec.get("locked_is_subject")), None)


def absences(records: list[dict]) -> list[tuple[int, int]]:
    """(first tick out of view, first tick back) index pairs of each absence from view
    after the robot had first locked on her, ``in view`` being ``subject_visible``; an
    absence still open at the end is left out (she never came back). Before her first
    lock a return is part of finding her (`found_s`), not a relock: counted from her first
    tick in view, the searches of hidden-start rooms filled the list (room 9103-0 held 22
    returns, 129.5 s down to 0.1 s, before she was ever locked)."""
    out, gone, found = [], None, False
    for i, rec in enumerate(records):
        visible = bool(rec.get("subject_visible"))
        if visible and gone is not None:
            out.append((gone, i))
            gone = None
        elif not visible and found and gone is None:
            gone = i
        found = found or bool(rec.get("locked_is_subject"))
    return out


def relock_s(records: list[dict], gap_s: float = RELOCK_GAP_S) -> list[float | None]:
    """For each return into view after an absence of >= gap_s (from the first tick out to
    the first tick back), the seconds from that tick until the first tick at or after it
    locked on her; None when no such tick followed before the trial ended."""
    out = []
    for gone, back in absences(records):
        t_back = records[back]["t"]
        if t_back - records[gone]["t"] < gap_s - 1e-9:
            continue
        t_lock = found_s(records[back:])
        out.append(None if t_lock is None else rounded(t_lock - t_back))
    return out


def min_clearance(records: list[dict]) -> float | None:
    """Smallest clearance (m) between the robot's body and anything, over the trial."""
    values = [r["clearance_m"] for r in records if r.get("clearance_m") is not None]
    return min(values) if values else None


def alternate_summary(result: dict | None) -> dict | None:
    """The fields of a trial's ``alternate`` object, from the alternate's own result, with
    its ``side`` and that side's oracle (``side_oracle_m``, the shortest route round that
    side) when the result has them."""
    if result is None:
        return None
    summary = {
        "outcome": result["outcome"],
        "distance_m": rounded(result["distance_m"]),
        "elapsed_s": rounded(result["elapsed_s"]),
    }
    if "side" in result:
        summary.update(side=result["side"], oracle_m=rounded(result.get("side_oracle_m")))
    return summary


def trial_result(
    records: list[dict],
    trial: int,
    seed: int,
    outcome: str,
    alternate: dict | None,
    oracle_m: float | None,
    wall_s: float,
    message: str | None = None,
) -> dict:
    """One trial object of the result document.

    ``alternate`` is None, or the alternate run's trial result (or its summary).
    ``message`` (only for an ``error`` outcome) says what broke; it is left out otherwise.
    """
    verdicts = decisions(records)
    last = records[-1] if records else {}
    result = {
        "trial": trial,
        "seed": seed,
        "outcome": outcome,
        "first_verdict": verdicts[0]["verdict"] if verdicts else None,
        "verdicts": verdicts,
        "distance_m": rounded(travelled(records)),
        "elapsed_s": rounded(last.get("t", 0.0)),
        "collisions": collision_events(records),
        "min_clearance_m": rounded(min_clearance(records)),
        "final_range_m": rounded(last.get("range_m")),
        "line_of_sight": bool(last.get("line_of_sight", False)),
        "lock": lock_counts(records),
        "found_s": rounded(found_s(records)),
        "relock_s": relock_s(records),
        "alternate": alternate_summary(alternate),
        "oracle_m": rounded(oracle_m),
        "wall_s": rounded(wall_s),
    }
    if message is not None:
        result["message"] = message
    return result


# ---------------------------------------------------------------- per scenario and run


def expect_met(scenario, trial_results: list[dict]) -> bool:
    """True when every trial shows the expected first verdict and outcome (where set)."""
    for res in trial_results:
        want_side = scenario.expect_first_verdict
        if want_side is not None and res["first_verdict"] != want_side:
            return False
        if scenario.expect_outcome is not None and res["outcome"] != scenario.expect_outcome:
            return False
    return True


def scenario_result(scenario, trial_results: list[dict]) -> dict:
    """One scenario object of the result document."""
    return {
        "name": scenario.name,
        "file": str(scenario.file),
        "expect_met": expect_met(scenario, trial_results),
        "trials": trial_results,
    }


def improvement_pct(distance_m: float, alternate_m: float) -> float:
    """Table 2 of the paper: 100 * (chosen - alternate) / alternate (negative = shorter)."""
    return 100.0 * (distance_m - alternate_m) / alternate_m


def compared(trials: list[dict]) -> list[tuple[float, float]]:
    """(chosen, alternate) distances of trials where both routes reached the subject."""
    pairs = []
    for res in trials:
        alt = res.get("alternate")
        if alt is None or res["outcome"] != "success" or alt["outcome"] != "success":
            continue
        if res["distance_m"] is None or not alt["distance_m"]:
            continue
        pairs.append((res["distance_m"], alt["distance_m"]))
    return pairs


def mean(values: list[float]) -> float | None:
    """Arithmetic mean, None for no values."""
    return sum(values) / len(values) if values else None


def oracle_ratios(trials: list[dict]) -> list[float]:
    """distance / oracle over successful trials with a positive, finite oracle."""
    return [
        res["distance_m"] / res["oracle_m"]
        for res in trials
        if res["outcome"] == "success" and res.get("oracle_m") and res["distance_m"] is not None
    ]


def alternate_within(trials: list[dict], factor: float = ALTERNATE_FACTOR) -> float | None:
    """Share of the alternates with a side oracle that reached her within ``factor`` times it
    (a failed alternate counts as not within); None when no alternate has one."""
    alts = [t["alternate"] for t in trials if t.get("alternate") and t["alternate"].get("oracle_m")]
    within = [a["outcome"] == "success" and a["distance_m"] <= factor * a["oracle_m"] for a in alts]
    return mean([float(w) for w in within])


def median(values: list[float]) -> float | None:
    """The middle value (the mean of the middle two), None for no values."""
    v = sorted(values)
    if not v:
        return None
    mid = len(v) // 2
    return v[mid] if len(v) % 2 else 0.5 * (v[mid - 1] + v[mid])


def found_medians(trials: list[dict]) -> dict:
    """median_found_s over the trials that found her; median_relock_s over every relock
    of every trial (those never locked again left out); None when there is none."""
    found = [t["found_s"] for t in trials if t.get("found_s") is not None]
    relocks = [r for t in trials for r in t.get("relock_s") or () if r is not None]
    return {
        "median_found_s": rounded(median(found)),
        "median_relock_s": rounded(median(relocks)),
    }


def summary(scenario_results: list[dict], sim_s: float, wall_s: float) -> dict:
    """The summary object: outcome counts, route choice figures, times."""
    trials = [t for sc in scenario_results for t in sc["trials"]]
    counts = {k: sum(t["outcome"] == k for t in trials) for k in OUTCOMES}
    pairs = compared(trials)
    shorter = [chosen <= alt for chosen, alt in pairs]
    return {
        "trials": len(trials),
        **counts,
        "shorter_side_rate": rounded(mean([float(s) for s in shorter])),
        "mean_improvement_pct": rounded(mean([improvement_pct(c, a) for c, a in pairs])),
        "mean_oracle_ratio": rounded(mean(oracle_ratios(trials))),
        "alternate_within_2x_rate": rounded(alternate_within(trials)),
        **found_medians(trials),
        "sim_s": rounded(sim_s),
        "wall_s": rounded(wall_s),
    }


def result_document(
    scenarios: list[dict], sim_s: float | None = None, wall_s: float | None = None
) -> dict:
    """The whole JSON result; times default to the sums over the trials."""
    trials = [t for sc in scenarios for t in sc["trials"]]
    if sim_s is None:
        sim_s = sum(t["elapsed_s"] or 0.0 for t in trials)
    if wall_s is None:
        wall_s = sum(t["wall_s"] or 0.0 for t in trials)
    return {"version": 1, "scenarios": scenarios, "summary": summary(scenarios, sim_s, wall_s)}
