"""The report: Markdown, figure and CSV logs from a small hand-made run."""

import copy
import csv
import json
import math
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from services.referee import judge, report
from services.referee.scenario import Obstacle, Person, Scenario

ROOM = ((0.0, 0.0), (9.0, 0.0), (9.0, 7.0), (0.0, 7.0))


def scene():
    people = (
        Person("child", "subject", (6.5, 3.5, math.pi), 0.15, 1.1, (), 0.4, 0.0),
        Person("decoy-1", "decoy", (6.5, 4.2, math.pi), 0.15, 1.1, (), 0.4, 0.0),
    )
    obstacles = (
        Obstacle("box", (3.3, 3.5), (1.0, 1.0), 0.0, None, (0.0, 0.6)),  # low block
        Obstacle("box", (4.5, 5.5), (0.6, 0.6), 0.0, None, (0.0, 1.2)),  # full height
        Obstacle("box", (5.0, 1.5), (1.0, 0.6), 0.0, None, (0.7, 0.75)),  # table top
    )
    return Scenario("demo", "", 60.0, 1, 4, "carmi", ROOM, 2.4, (1.5, 3.5, 0.0), 0.0,
                    people, obstacles, "right", "success", 0, "demo.toml")  # fmt: skip


def walk(points, verdict):
    """Records every 0.1 s along a polyline (one per vertex), a decision at the second."""
    recs = []
    for k, (x, y) in enumerate(points):
        recs.append({
            "t": 0.1 * k, "robot": [x, y, 0.0], "head": 0.0, "subject": [6.5, 3.5],
            "people": {}, "head_state": "locked", "base_state": "approach", "L": -120.0,
            "R": -110.0, "verdict": verdict,
            "decision": {"left": -126.9, "right": -110.4, "verdict": verdict} if k == 1 else None,
            "locked_is_subject": True, "subject_visible": True,
            "collision": ["wall"] if k == 2 else [], "clearance_m": 0.3,
            "range_m": 3.0, "line_of_sight": True,
        })  # fmt: skip
    return recs


def make_run():
    sc = scene()
    chosen = walk([(1.5, 3.5), (2.0, 2.8), (3.5, 2.6), (3.8, 2.7)], "right")
    alt = walk([(1.5, 3.5), (2.0, 4.2), (3.5, 4.4), (4.0, 4.4), (4.5, 4.4)], "left")
    alt_res = judge.trial_result(alt, 0, 4, "success", None, 2.3, 1.0)
    res = judge.trial_result(chosen, 0, 4, "success", alt_res, 2.3, 1.0)
    doc = judge.result_document([judge.scenario_result(sc, [res])])
    return doc, [{"scenario": sc, "records": [chosen], "alternates": [alt]}]


def test_canvas_maps_metres_to_pixels():
    cv = report.Canvas(ROOM)
    assert cv.img.shape == (7 * 80 + 100, 9 * 80 + 100 + 250, 3)
    assert cv.px((0.0, 0.0)) == (50, 610)  # y up: the origin is bottom left
    assert cv.px((9.0, 7.0)) == (770, 50)


def test_write_report_files(tmp_path):
    doc, runs = make_run()
    path = report.write_report(doc, runs, tmp_path / "out")
    text = path.read_text()
    assert "## demo" in text and "![demo](demo.png)" in text
    assert "| uniform-scatter-left |" not in text  # only this run's scenarios
    assert "expectation met" in text
    assert "Oracle by side: left" in text
    names = sorted(p.name for p in path.parent.iterdir())
    assert names == ["demo-trial0-alternate.csv", "demo-trial0.csv", "demo.png", "report.md"]


def test_figure_draws_each_obstacle_kind(tmp_path):
    doc, runs = make_run()
    report.write_report(doc, runs, tmp_path)
    img = cv2.imread(str(tmp_path / "demo.png"))
    cv = report.Canvas(ROOM)

    def at(x, y):
        u, v = cv.px((x, y))
        return tuple(int(c) for c in img[v, u])

    assert at(3.3, 3.8) == report.LOW_BLOCK
    assert at(4.5, 5.5) == report.FULL_BLOCK
    assert at(8.5, 6.5) == report.WHITE  # bare floor
    table = [at(5.0 + dx, 1.5) for dx in np.linspace(-0.4, 0.4, 33)]
    assert report.TABLE in table and report.WHITE in table  # hatched, not filled
    assert at(2.75, 2.7) == report.TRIAL_COLOURS[0]  # the chosen route, solid


def test_dashes_cover_about_half_of_a_line():
    solid = np.zeros((50, 300), np.uint8)
    dashed = np.zeros((50, 300), np.uint8)
    cv2.line(solid, (10, 25), (290, 25), 255, 2, cv2.LINE_AA)
    report.draw_dashed(dashed, [(10, 25), (290, 25)], 255, 2, 10.0)
    ratio = np.count_nonzero(dashed > 128) / np.count_nonzero(solid > 128)
    assert 0.4 < ratio < 0.65


def test_csv_has_the_paper_columns_and_every_tick(tmp_path):
    doc, runs = make_run()
    report.write_report(doc, runs, tmp_path)
    with (tmp_path / "demo-trial0.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4
    for col in ("t", "robot_x", "robot_y", "subject_x", "subject_y", "L", "R", "verdict"):
        assert col in rows[0]
    assert rows[1]["decision"] == "right" and rows[0]["decision"] == ""
    assert float(rows[2]["robot_x"]) == 3.5 and rows[2]["collision"] == "wall"


def test_comparison_sets_the_paper_beside_the_run():
    doc, _ = make_run()
    doc["scenarios"][0]["name"] = "uniform-scatter-left"
    row = report.comparison_rows(doc)[0]
    assert row[:4] == ["uniform-scatter-left", "right (5/5)", "right (1/1)", 3.234]
    # by hand: chosen 0.860 + 1.513 + 0.316 = 2.690 m, alternate 0.860 + 1.513 + 0.5 + 0.5
    assert row[4] == 2.69 and row[6] == 3.374
    assert row[9] == -22.724
    assert math.isclose(row[10], 100 * (2.69 - 3.374) / 3.374)


def test_side_tally_like_the_paper():
    trials = [{"first_verdict": v} for v in ("right", "right", "left", "right", None)]
    assert report.side_tally(trials) == "right (3/5)"
    assert report.side_tally([{"first_verdict": None}]) == "-"


def test_runs_may_be_objects_with_attributes(tmp_path):
    doc, runs = make_run()
    obj = SimpleNamespace(**runs[0])
    report.write_report(doc, [obj], tmp_path)
    assert (tmp_path / "demo.png").exists() and (tmp_path / "demo-trial0-alternate.csv").exists()


def test_side_note_names_the_shorter_side():
    assert report.side_note((4.259, 2.305)) == (
        "Oracle by side: left 4.259 m, right 2.305 m (right shorter)."
    )
    assert report.side_note((2.305, 2.31)).endswith("(about equal).")
    assert report.side_note(None) == ""


def test_beside_sets_another_run_beside_this_one(tmp_path):
    doc, runs = make_run()
    other = copy.deepcopy(doc)
    other["scenarios"][0]["trials"][0]["distance_m"] = 2.5
    other["scenarios"][0]["trials"][0]["alternate"]["outcome"] = "timeout"
    row = report.beside_rows(doc, other)[0]
    # this run: 2.69 m chosen, 3.374 m alternate (as above), oracle 2.3 m, one contact
    assert row[:2] == ["demo", None]
    assert row[2:9] == ["right (1/1)", 2.69, 3.374, 2.69 / 2.3, 3.374 / 2.3, 1, "0 / 0"]
    assert row[9:16] == ["right (1/1)", 2.5, 3.374, 2.5 / 2.3, 3.374 / 2.3, 1, "0 / 1"]
    assert row[16] == 2.3
    text = report.write_report(doc, runs, tmp_path, beside=("map", other)).read_text()
    assert "## This run beside `map`" in text and "| map: dist. (m) |" in text
    assert "beside" not in report.write_report(doc, runs, tmp_path / "plain").read_text()


def test_beside_option_reads_label_and_document(tmp_path):
    from services.referee.cli import beside_document

    doc, _ = make_run()
    path = tmp_path / "map.json"
    path.write_text(json.dumps(doc))
    assert beside_document(f"map={path}") == ("map", doc)
    assert beside_document(None) is None
    for bad in ("map", f"={path}", f"map={tmp_path / 'none.json'}"):
        with pytest.raises(ValueError):
            beside_document(bad)
    path.write_text("[]")
    with pytest.raises(ValueError, match="not a result document"):
        beside_document(f"map={path}")
