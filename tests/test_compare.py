"""`carmi compare` over deciders (services/tools/compare.py): the scoring by hand, and the
JSON shape docs/compare.md documents."""

import re
from pathlib import Path

import pytest

from services.tools import compare as C
from services.tools import tune
from tests.test_tune import W, arrays

pytestmark = pytest.mark.unit

DOC = Path(__file__).resolve().parents[1] / "docs" / "compare.md"


def room(clutter, d_left, d_right, own_side, own_d, oracle=2.0, map_ok="success") -> C.CompareRoom:
    paper = tune.Room(
        "r", arrays(clutter), {"left": "success", "right": "success"},
        {"left": d_left, "right": d_right},
    )  # fmt: skip
    r = C.CompareRoom("r", oracle, paper)
    r.map_runs = {
        "left": C.Run("success", d_left, "left"),
        "right": C.Run("success", d_right, "right"),
        "own": C.Run(map_ok, own_d, own_side),
    }
    return r


def rooms():
    # clutter on the left: paper goes right. Room 1: right is shorter, map takes it too.
    # Room 2: left is shorter (paper wrong), map takes left. Room 3: map collides.
    return [
        room("left", 5.0, 3.0, "right", 3.0),
        room("left", 3.0, 5.0, "left", 3.0),
        room("left", 3.0, 5.0, "left", 2.0, map_ok="collision"),
    ]


def test_summary_by_hand():
    rs = rooms()
    paper = C.summary(rs, "paper", W)
    assert paper["successes"] == 3 and paper["collisions"] == 0
    assert paper["decided"] == 3 and paper["shorter_side_rate"] == pytest.approx(1 / 3)
    assert paper["median_distance_over_oracle"] == pytest.approx(2.5)  # 3/2, 5/2, 5/2
    left = C.summary(rs, "always-left", W)
    assert left["shorter_side_rate"] == pytest.approx(2 / 3)
    m = C.summary(rs, "map", W)
    assert m["runs"] == "map" and m["successes"] == 2 and m["collisions"] == 1
    assert m["shorter_side_rate"] == 1.0  # its side was the shorter of the forced map runs
    assert m["median_distance_over_oracle"] == pytest.approx(1.5)


def test_head_to_head_counts_failures_and_leaves_ties_out():
    rs = rooms()
    h = C.head_to_head(rs, "map", "paper", W)
    # room 1: both 3.0 (tie); room 2: map 3.0 vs paper 5.0; room 3: map collided
    assert h["wins"] == {"map": 1, "paper": 1} and h["rooms"] == 2
    assert h["p_value"] == pytest.approx(0.75)
    assert C.beats(C.Run("success", 3.0, None), C.Run("success", 3.04, None)) is None
    assert C.beats(C.Run("timeout", 1.0, None), C.Run("collision", 9.0, None)) is None


def test_parse_deciders_refuses_unknown_names():
    assert C.parse_deciders("paper,map,paper") == ["paper", "map"]
    with pytest.raises(ValueError, match="unknown"):
        C.parse_deciders("paper,oracle")


def documented_keys(section: str) -> set[str]:
    """The `key` names in the first column of the table under `section` in docs/compare.md."""
    text = DOC.read_text()
    part = text.split(f"### {section}", 1)[1].split("\n### ", 1)[0]
    rows = re.findall(r"^\| (`[a-z_]+`(?:, `[a-z_]+`)*) \|", part, flags=re.M)
    return {k for row in rows for k in re.findall(r"`([a-z_]+)`", row)}


def test_document_shape_is_the_documented_one():
    deciders = ["paper", "map", "target-only", "always-left"]
    doc = C.document(rooms(), deciders, W, {"seed": 9, "count": 3, "category": None})
    assert set(doc) == documented_keys("The document")
    assert set(doc["summary"]["map"]) == documented_keys("summary.<decider>")
    assert set(doc["head_to_head"][0]) == documented_keys("head_to_head[]")
    assert set(doc["per_room"][0]) == documented_keys("per_room[]")
    assert [(h["a"], h["b"]) for h in doc["head_to_head"]][:3] == [
        ("paper", "map"),
        ("paper", "target-only"),
        ("paper", "always-left"),
    ]
    assert doc["per_room"][0]["sides"] == {
        "paper": "right",
        "map": "right",
        "target-only": "right",
        "always-left": "left",
    }


def test_pool_of_documents_is_the_document_of_all_their_rooms():
    deciders = ["paper", "map", "target-only", "always-left"]
    rs = rooms()
    one = C.document(rs[:2], deciders, W, {"seed": 1, "count": 2, "category": "mixed"})
    two = C.document(rs[2:], deciders, W, {"seed": 2, "count": 1, "category": "mixed"})
    whole = C.document(rs, deciders, W, {"seed": 1, "count": 3, "category": "mixed"})
    pooled = C.pool([one, two])
    assert pooled["seed"] == [1, 2] and pooled["count"] == 3 and pooled["category"] == "mixed"
    for key in ("rooms", "summary", "head_to_head", "per_room"):
        assert pooled[key] == whole[key]
    assert C.pool([whole])["summary"] == whole["summary"]  # a document read back is itself
    with pytest.raises(ValueError, match="other deciders"):
        C.pool([one, C.document(rs[2:], ["paper", "map"], W, {"seed": 2, "count": 1,
                                                               "category": None})])  # fmt: skip
