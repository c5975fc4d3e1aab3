"""Offline judging of deciders on recorded decisions, and the weight search."""

import numpy as np

from services.decider.logic import target_attraction
from services.tools import tune

N = 512


def arrays(clutter_side: str, target_cell: int = 256) -> dict:
    """A decision where the depth array is more repulsive on one side."""
    depth = np.full(N, -0.2)
    half = slice(0, N // 2) if clutter_side == "left" else slice(N // 2, N)
    depth[half] = -0.3
    return {
        "depth": depth,
        "perimeter": np.full(N, -0.05),
        "target": target_attraction(N, target_cell),
        "target_cell": target_cell,
    }


def room(clutter_side: str, d_left: float, d_right: float) -> tune.Room:
    return tune.Room(
        "r",
        arrays(clutter_side),
        {"left": "success", "right": "success"},
        {"left": d_left, "right": d_right},
    )


W = {"w_d": 10.0, "w_r": 1.0, "w_p": 5.0, "c_t": 1.0}


def test_paper_decider_avoids_the_cluttered_side():
    assert tune.side_with(arrays("left"), W) == "right"
    assert tune.side_with(arrays("right"), W) == "left"


def test_target_only_follows_the_target_cell():
    assert tune.side_of_mode(arrays("left", target_cell=10), "target-only", W) == "left"
    assert tune.side_of_mode(arrays("left", target_cell=500), "target-only", W) == "right"


def test_shorter_side_rate_counts_only_rooms_with_both_routes():
    rooms = [room("left", 5.0, 3.0), room("right", 3.0, 5.0), room("left", 3.0, 5.0)]
    failed = tune.Room(
        "f", arrays("left"), {"left": "timeout", "right": "success"}, {"left": 1, "right": 2}
    )
    undecided = tune.Room(
        "u", None, {"left": "success", "right": "success"}, {"left": 2, "right": 2}
    )
    rooms += [failed, undecided]
    assert tune.shorter_side_rate(rooms, lambda a: tune.side_with(a, W)) == 2 / 3
    assert tune.shorter_side_rate(rooms, lambda a: "left") == 2 / 3
    summary = tune.rooms_summary(rooms, W)
    assert summary["decided"] == 3 and summary["rooms"] == 5


def test_tune_prefers_weights_that_pick_the_shorter_side():
    # here the cluttered side is always the SHORTER route: weights that ignore depth and
    # follow the target (placed on the cluttered side) win
    train = [room("left", 3.0, 5.0) for _ in range(3)]
    for r in train:
        r.arrays = arrays("left", target_cell=20)
    check = [room("left", 3.0, 5.0)]
    check[0].arrays = arrays("left", target_cell=20)
    report = tune.tune(train, check, W)
    assert report["current"]["train"] == 0.0
    assert report["best"]["train"] == 1.0 and report["best"]["check"] == 1.0
    assert report["best"]["weights"]["w_p"] > 0


def test_write_weights_writes_a_loadable_params_file(tmp_path):
    path = tmp_path / "w.toml"
    tune.write_weights(path, W, {"x": 1})
    from services.common.params import load_params

    assert load_params("decider", path=path)["w_p"] == 5.0


def test_rooms_driven_on_two_workers_match_one_worker():
    from services.tools.decider_cli import drive_rooms

    one = drive_rooms(2, 2026, False, jobs=1)
    two = drive_rooms(2, 2026, False, jobs=2)
    assert [r.name for r in two] == ["room-2026-0", "room-2026-1"]
    assert [(r.name, r.outcome, r.distance) for r in one] == [
        (r.name, r.outcome, r.distance) for r in two
    ]


def test_head_to_head_counts_only_rooms_where_the_deciders_differ():
    # paper goes right (away from the left clutter) in each; always-left goes left
    rooms = [room("left", 5.0, 3.0), room("left", 5.0, 3.0), room("left", 3.0, 5.0)]
    rooms.append(room("left", 4.0, 4.0))  # equal routes: nobody wins
    h2h = tune.head_to_head(rooms, W, "always-left")
    assert h2h["rooms"] == 3 and h2h["wins"] == {"paper": 2, "always-left": 1}
    assert h2h["p_value"] == 0.5  # P(X >= 2), X ~ B(3, 1/2) = (3 + 1) / 8


def test_sign_test_by_hand():
    assert tune.sign_test_p(0, 4) == 1.0
    assert tune.sign_test_p(4, 4) == 1 / 16
    assert tune.sign_test_p(3, 4) == 5 / 16
    assert tune.sign_test_p(0, 0) is None
