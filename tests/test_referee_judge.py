"""Judging: outcomes per tick, trial objects, the summary, numbers checkable by hand."""

import json
import math
from types import SimpleNamespace

import pytest

from services.referee import judge


def record(t, x=0.0, y=0.0, **kw):
    rec = {
        "t": t, "robot": [x, y, 0.0], "head": 0.0, "subject": [5.0, 0.0], "people": {},
        "head_state": "locked", "base_state": "approach", "L": None, "R": None,
        "verdict": None, "decision": None, "locked_is_subject": True,
        "subject_visible": True, "collision": [], "clearance_m": 1.0,
        "range_m": 5.0 - x, "line_of_sight": True,
    }  # fmt: skip
    rec.update(kw)
    return rec


def test_success_needs_idle_zone_and_sight():
    ok = record(10.0, base_state="idle", range_m=2.5)
    assert judge.trial_outcome(ok, 60.0) == "success"
    assert judge.trial_outcome({**ok, "base_state": "approach"}, 60.0) is None
    assert judge.trial_outcome({**ok, "range_m": 3.2}, 60.0) is None
    assert judge.trial_outcome({**ok, "range_m": 1.9}, 60.0) is None
    assert judge.trial_outcome({**ok, "line_of_sight": False}, 60.0) is None
    assert judge.trial_outcome({**ok, "subject_moving": True}, 60.0) is None
    assert judge.trial_outcome({**ok, "range_m": 3.2}, 60.0, follow_zone=(2.0, 3.5)) == "success"


def test_collision_beats_success_and_timeout_comes_last():
    hit = record(70.0, base_state="idle", range_m=2.5, collision=["decoy-1"])
    assert judge.trial_outcome(hit, 60.0) == "collision"
    assert judge.trial_outcome(record(60.0), 60.0) == "timeout"
    assert judge.trial_outcome(record(59.9), 60.0) is None


def make_trial():
    # robot goes 3 m along x then 4 m along y: 7 m travelled; two decisions; a 2-tick touch
    recs = [record(0.0, 0.0, 0.0, subject_visible=False, locked_is_subject=None)]
    recs.append(record(1.0, 3.0, 0.0, decision={"left": -126.8994, "right": -110.4344,
                                                 "verdict": "right"}))  # fmt: skip
    recs.append(record(2.0, 3.0, 2.0, collision=["box-0"], clearance_m=-0.01,
                       locked_is_subject=False))  # fmt: skip
    recs.append(record(3.0, 3.0, 4.0, collision=["box-0", "wall"], clearance_m=0.0,
                       locked_is_subject=None))  # fmt: skip
    recs.append(record(4.0, 3.0, 4.0, decision={"left": -1.0, "right": -2.0, "verdict": "left"},
                       range_m=2.4567, base_state="idle"))  # fmt: skip
    return recs


def test_trial_result_fields_by_hand():
    alt = {"outcome": "success", "distance_m": 9.12345, "elapsed_s": 51.0}
    res = judge.trial_result(make_trial(), 2, 13, "collision", alt, 3.04999, 2.1)
    assert res["trial"] == 2 and res["seed"] == 13 and res["outcome"] == "collision"
    assert res["first_verdict"] == "right"
    assert res["verdicts"] == [
        {"t": 1.0, "left": -126.899, "right": -110.434, "verdict": "right"},
        {"t": 4.0, "left": -1.0, "right": -2.0, "verdict": "left"},
    ]
    assert res["distance_m"] == 7.0
    assert res["elapsed_s"] == 4.0
    assert res["collisions"] == 2  # box-0 once (held two ticks), then the wall
    assert res["min_clearance_m"] == -0.01
    assert res["final_range_m"] == 2.457
    assert res["line_of_sight"] is True
    assert res["lock"] == {"frames": 4, "correct": 2, "wrong": 1, "none": 1}
    assert res["alternate"] == {"outcome": "success", "distance_m": 9.123, "elapsed_s": 51.0}
    assert res["oracle_m"] == 3.05 and res["wall_s"] == 2.1
    assert "message" not in res
    json.dumps(res, allow_nan=False)


def test_trial_result_without_decisions_or_oracle():
    res = judge.trial_result([record(0.0), record(0.1, 0.1)], 0, 0, "error", None, math.inf,
                             0.5, message="decider: no reply to reset")  # fmt: skip
    assert res["first_verdict"] is None and res["verdicts"] == []
    assert res["alternate"] is None and res["oracle_m"] is None
    assert res["message"] == "decider: no reply to reset"
    json.dumps(res, allow_nan=False)


def test_alternate_summary_keeps_three_fields():
    full = judge.trial_result(make_trial(), 0, 0, "success", None, 3.0, 1.0)
    assert judge.alternate_summary(full) == {"outcome": "success", "distance_m": 7.0,
                                             "elapsed_s": 4.0}  # fmt: skip
    assert judge.alternate_summary(None) is None


def test_alternate_summary_keeps_its_side_and_side_oracle():
    full = judge.trial_result(make_trial(), 0, 0, "success", None, 3.0, 1.0)
    full.update(side="left", side_oracle_m=4.68391)
    assert judge.alternate_summary(full) == {"outcome": "success", "distance_m": 7.0,
                                             "elapsed_s": 4.0, "side": "left",
                                             "oracle_m": 4.684}  # fmt: skip


def alt_trial(outcome: str, distance_m: float, oracle_m) -> dict:
    return {"alternate": {"outcome": outcome, "distance_m": distance_m, "elapsed_s": 9.0,
                          "side": "left", "oracle_m": oracle_m}}  # fmt: skip


def test_alternate_within_counts_failures_as_not_within_and_skips_no_oracle():
    trials = [
        alt_trial("success", 8.0, 4.0),  # 2.0x: within (the bound counts)
        alt_trial("success", 8.1, 4.0),  # 2.025x: not
        alt_trial("timeout", 3.0, 4.0),  # short, but never reached her: not
        alt_trial("success", 5.0, None),  # no side oracle: left out
        {"alternate": None},
    ]
    assert judge.alternate_within(trials) == 1 / 3
    assert judge.alternate_within(trials[3:]) is None
    assert judge.alternate_within(trials, factor=3.0) == 2 / 3


def trial(outcome, dist, alt_dist=None, alt_outcome="success", oracle_m=None, side="left"):
    alt = None if alt_dist is None else {"outcome": alt_outcome, "distance_m": alt_dist,
                                         "elapsed_s": 1.0}  # fmt: skip
    return {"outcome": outcome, "first_verdict": side, "distance_m": dist, "elapsed_s": 10.0,
            "alternate": alt, "oracle_m": oracle_m, "wall_s": 0.5}  # fmt: skip


def test_expect_met_checks_side_and_outcome():
    sc = SimpleNamespace(expect_first_verdict="left", expect_outcome="success")
    assert judge.expect_met(sc, [trial("success", 3.0), trial("success", 3.1)])
    assert not judge.expect_met(sc, [trial("success", 3.0), trial("success", 3.1, side="right")])
    assert not judge.expect_met(sc, [trial("timeout", 3.0)])
    free = SimpleNamespace(expect_first_verdict=None, expect_outcome=None)
    assert judge.expect_met(free, [trial("timeout", 3.0, side=None)])


def test_summary_matches_the_paper_table_2_arithmetic():
    # uniform-left and uniform-right rows of the paper's Table 2: -22.724 % and -33.389 %
    trials = [
        trial("success", 3.234, 4.185, oracle_m=3.0),
        trial("success", 2.815, 4.226, oracle_m=2.5),
        trial("success", 4.0, 3.0, oracle_m=4.0),  # went the longer way: +33.333 %
        trial("success", 9.0, 5.0, alt_outcome="timeout", oracle_m=3.0),  # not compared
        trial("collision", 1.0, 2.0),
        trial("timeout", 1.0),
    ]
    doc = judge.result_document([{"name": "a", "trials": trials[:3]},
                                 {"name": "b", "trials": trials[3:]}])  # fmt: skip
    s = doc["summary"]
    assert doc["version"] == 1 and len(doc["scenarios"]) == 2
    assert (s["trials"], s["success"], s["collision"], s["timeout"], s["error"]) == (6, 4, 1, 1, 0)
    expected = (-22.724 - 33.389 + 33.333) / 3
    assert s["mean_improvement_pct"] == pytest.approx(expected, abs=0.002)
    assert s["shorter_side_rate"] == pytest.approx(2 / 3, abs=0.001)
    ratio = (3.234 / 3.0 + 2.815 / 2.5 + 4.0 / 4.0 + 9.0 / 3.0) / 4
    assert s["mean_oracle_ratio"] == pytest.approx(ratio, abs=0.001)
    assert s["sim_s"] == 60.0 and s["wall_s"] == 3.0
    json.dumps(doc, allow_nan=False)


def test_summary_without_comparisons_gives_nulls():
    s = judge.summary([{"trials": [trial("timeout", 1.0)]}], sim_s=12.34567, wall_s=1.0)
    assert s["shorter_side_rate"] is None and s["mean_improvement_pct"] is None
    assert s["mean_oracle_ratio"] is None and s["sim_s"] == 12.346
    assert s["median_found_s"] is None and s["median_relock_s"] is None


def view_trial(pattern: str, locks: str, dt: float = 0.5) -> list[dict]:
    """Ticks every dt: pattern 'v' = her body tracked, '.' not; locks 'y' on her, 'n' on
    someone else, '.' nothing."""
    table = {"y": True, "n": False, ".": None}
    return [
        record(i * dt, subject_visible=v == "v", locked_is_subject=table[k])
        for i, (v, k) in enumerate(zip(pattern, locks, strict=True))
    ]


def test_found_s_is_the_first_tick_locked_on_her():
    assert judge.found_s(view_trial("..vvvv", "...nyy")) == 2.0
    assert judge.found_s(view_trial("..vvvv", "...nn.")) is None
    res = judge.trial_result(view_trial("..vvvv", "...nyy"), 0, 1, "timeout", None, None, 0.1)
    assert res["found_s"] == 2.0 and res["relock_s"] == []


def test_relock_s_after_each_absence_of_a_second_or_more():
    # ticks 0.5 s apart: in view 0-1.0, out 1.5-2.0 (gone 1.5, back 2.5: 1.0 s, counts),
    # locked again at 3.5 (1.0 s after); out 4.0 only (back 4.5: 0.5 s, not counted);
    # out 5.0-6.0 (back 6.5: 1.5 s), never locked again
    pattern = "vvv" + ".." + "vvv" + "." + "vv" + "..." + "vv"
    locks__ = "yyy" + ".." + "..y" + "." + "yy" + "..." + ".."
    recs = view_trial(pattern, locks__)
    assert judge.absences(recs) == [(3, 5), (8, 9), (11, 14)]
    assert judge.relock_s(recs) == [1.0, None]
    # locked the moment she is back (the hold kept the id): 0
    assert judge.relock_s(view_trial("v...v", "y...y")) == [0.0]
    # out of view from the start is not an absence (found_s says when she was found)
    assert judge.relock_s(view_trial("....vv", "....yy")) == []
    assert judge.relock_s(view_trial("vv....", "yy....")) == []  # never back
    # in view but not locked, out, back and locked: finding her (found_s), not a relock
    assert judge.relock_s(view_trial("vv...vv", ".....yy")) == []
    assert judge.found_s(view_trial("vv...vv", ".....yy")) == 2.5
    # locked, out 1.0-2.0, back at 2.5, locked again at 3.5: a relock of 1.0 s
    assert judge.relock_s(view_trial("vv...vvv", "y......y")) == [1.0]


def test_summary_medians_of_found_and_relock():
    trials = [trial("success", 3.0), trial("timeout", 3.0), trial("success", 3.0)]
    for t, found, relock in zip(
        trials, (4.0, None, 2.0), ([1.0, None], [], [3.0, 0.5]), strict=True
    ):
        t["found_s"], t["relock_s"] = found, relock
    s = judge.summary([{"trials": trials}], sim_s=1.0, wall_s=1.0)
    assert s["median_found_s"] == 3.0  # of 4 and 2
    assert s["median_relock_s"] == 1.0  # of 1, 3, 0.5
