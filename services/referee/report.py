"""The run report: a Markdown page, one PNG per scenario, per-tick CSV logs per trial.

``write_report(doc, runs, out_dir)``:
- ``doc`` is the result document (``judge.result_document``);
- ``runs`` holds, for each scenario of ``doc`` (a list in the same order, or a dict by
  name), a dict or an object (``runner.ScenarioRun``) with ``scenario`` (Scenario),
  ``records`` ([trial records...]) and ``alternates`` (alternate records or None, one per
  trial; optional);
  the records are the per-tick dicts described in ``judge``.

Figures are drawn with OpenCV like the paper's Figures 10-16: the room from above on a
metric grid, walls, obstacles (tables hatched, blocks the camera sees over in light grey,
full-height blocks dark), the people (the subject ringed in blue), each trial's path, the
alternate's path dashed, a marker where each verdict was taken, a legend.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import cv2
import numpy as np

from services.referee import judge
from services.referee.oracle import (
    EYE_Z_M,
    ROBOT_RADIUS_M,
    box_corners,
    final_position,
    oracle_path,
    side_oracle_length,
)

# The paper's Tables 1 and 2 (docs/model.md): side, distance, alternate, time, improvement
PAPER = {
    "empty": ("-", 2.29, None, 22, None),
    "uniform-clear": ("left (5/5)", 3.029, 3.005, 35, 0.799),
    "uniform-scatter-left": ("right (5/5)", 3.234, 4.185, 39, -22.724),
    "uniform-scatter-right": ("left (5/5)", 2.815, 4.226, 42, -33.389),
    "nonuniform-clear": ("right (4/5)", 3.063, 5.5, 46, -44.3),
    "nonuniform-scatter-left": ("right", 2.876, 5.829, 50, -50.66),
    "nonuniform-scatter-right": ("left (4/4)", 6.068, 6.756, 163, -10.184),
    "local-minimum": ("stuck", None, None, None, None),
}
PAPER_MEAN_IMPROVEMENT_PCT = -26.743
NOTE_IMPROVEMENT = (
    "Means over this run's trials; improvement = 100 (chosen - alternate) / alternate over"
    " trials where both routes succeeded (negative = shorter)."
)

PX_PER_M = 80
MARGIN_PX = 50
LEGEND_PX = 250
TABLE_BOTTOM_M = 0.3  # an obstacle floating higher than this is drawn as a table top

# BGR colours
WHITE, BLACK, GRID = (255, 255, 255), (30, 30, 30), (225, 225, 225)
OUTSIDE = (200, 200, 200)
FULL_BLOCK, LOW_BLOCK, TABLE = (90, 90, 90), (170, 170, 170), (60, 110, 160)
SUBJECT, DECOY, ROBOT, ORACLE = (200, 90, 20), (40, 140, 240), (60, 60, 60), (40, 160, 40)
TRIAL_COLOURS = [(40, 40, 220), (200, 60, 160), (20, 150, 200), (150, 100, 20), (80, 160, 60),
                 (120, 40, 120), (0, 100, 255), (160, 160, 0)]  # fmt: skip

CSV_COLUMNS = [
    "t", "robot_x", "robot_y", "robot_yaw", "head", "subject_x", "subject_y", "L", "R",
    "verdict", "head_state", "base_state", "decision", "locked_is_subject",
    "subject_visible", "range_m", "line_of_sight", "clearance_m", "collision",
]  # fmt: skip


# ---------------------------------------------------------------- CSV


def csv_row(rec: dict) -> list:
    """One per-tick record flattened to the CSV columns."""
    dec = rec.get("decision")
    return [
        rec["t"], rec["robot"][0], rec["robot"][1], rec["robot"][2], rec.get("head"),
        rec["subject"][0], rec["subject"][1], rec.get("L"), rec.get("R"), rec.get("verdict"),
        rec.get("head_state"), rec.get("base_state"), dec["verdict"] if dec else "",
        rec.get("locked_is_subject"), rec.get("subject_visible"), rec.get("range_m"),
        rec.get("line_of_sight"), rec.get("clearance_m"), ";".join(rec.get("collision") or []),
    ]  # fmt: skip


def write_csv(path: Path, records: list[dict]) -> None:
    """The per-tick log of one trial; empty cells for None."""
    with path.open("w", newline="") as f:
        out = csv.writer(f)
        out.writerow(CSV_COLUMNS)
        for rec in records:
            out.writerow(["" if v is None else v for v in csv_row(rec)])


# ---------------------------------------------------------------- figure


class Canvas:
    """World metres to image pixels: x right, y up, a margin round the room."""

    def __init__(self, room, px_per_m: int = PX_PER_M):
        pts = np.asarray(room, dtype=float)
        self.lo = pts.min(axis=0)
        self.hi = pts.max(axis=0)
        self.s = px_per_m
        w = int(math.ceil((self.hi[0] - self.lo[0]) * px_per_m)) + 2 * MARGIN_PX + LEGEND_PX
        h = int(math.ceil((self.hi[1] - self.lo[1]) * px_per_m)) + 2 * MARGIN_PX
        self.img = np.full((h, w, 3), OUTSIDE, dtype=np.uint8)
        self.legend_x = w - LEGEND_PX + 10

    def px(self, xy) -> tuple[int, int]:
        """Pixel of a world point."""
        u = MARGIN_PX + (xy[0] - self.lo[0]) * self.s
        v = MARGIN_PX + (self.hi[1] - xy[1]) * self.s
        return int(round(u)), int(round(v))

    def poly(self, pts) -> np.ndarray:
        """Pixel polygon for cv2."""
        return np.array([self.px(p) for p in pts], dtype=np.int32)


def draw_dashed(img, pts: np.ndarray, colour, thickness: int = 2, dash_px: float = 10.0):
    """A polyline drawn as dashes of ``dash_px`` with equal gaps."""
    pts = np.asarray(pts, dtype=float)
    if len(pts) < 2:
        return
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    along = np.concatenate([[0.0], np.cumsum(seg)])
    for start in np.arange(0.0, along[-1], 2 * dash_px):
        stops = np.linspace(start, min(start + dash_px, along[-1]), 4)
        xs = np.interp(stops, along, pts[:, 0])
        ys = np.interp(stops, along, pts[:, 1])
        piece = np.stack([xs, ys], 1).round().astype(np.int32)
        cv2.polylines(img, [piece], False, colour, thickness, cv2.LINE_AA)


def draw_grid(cv: Canvas, room) -> None:
    """Room floor, a 1 m grid with labels in metres, the walls."""
    cv2.fillPoly(cv.img, [cv.poly(room)], WHITE)
    for x in range(int(math.floor(cv.lo[0])), int(math.ceil(cv.hi[0])) + 1):
        cv2.line(cv.img, cv.px((x, cv.lo[1])), cv.px((x, cv.hi[1])), GRID, 1)
        u, v = cv.px((x, cv.lo[1]))
        cv2.putText(cv.img, f"{x}", (u - 5, v + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45, BLACK, 1)
    for y in range(int(math.floor(cv.lo[1])), int(math.ceil(cv.hi[1])) + 1):
        cv2.line(cv.img, cv.px((cv.lo[0], y)), cv.px((cv.hi[0], y)), GRID, 1)
        u, v = cv.px((cv.lo[0], y))
        cv2.putText(cv.img, f"{y}", (u - 30, v + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.45, BLACK, 1)
    u, v = cv.px((cv.hi[0], cv.lo[1]))
    cv2.putText(cv.img, "x (m)", (u - 40, v + 38), cv2.FONT_HERSHEY_SIMPLEX, 0.45, BLACK, 1)
    u, v = cv.px((cv.lo[0], cv.hi[1]))
    cv2.putText(cv.img, "y (m)", (u - 45, v - 22), cv2.FONT_HERSHEY_SIMPLEX, 0.45, BLACK, 1)
    cv2.polylines(cv.img, [cv.poly(room)], True, BLACK, 3, cv2.LINE_AA)


def obstacle_style(ob) -> str:
    """ "table" (a top only), "full" (hides what is behind it from the camera) or "low"."""
    if ob.z[0] > TABLE_BOTTOM_M:
        return "table"
    return "full" if ob.z[1] > EYE_Z_M else "low"


def obstacle_outline(ob) -> np.ndarray:
    """Footprint polygon (N, 2) of a box or a cylinder."""
    if ob.kind == "box":
        return box_corners(ob.center, ob.size, ob.yaw)
    ang = np.linspace(0, 2 * math.pi, 40, endpoint=False)
    return np.asarray(ob.center) + ob.radius * np.stack([np.cos(ang), np.sin(ang)], 1)


def draw_obstacle(cv: Canvas, ob) -> None:
    """Blocks filled (dark when full height), tables outlined and hatched."""
    poly = cv.poly(obstacle_outline(ob))
    style = obstacle_style(ob)
    if style == "table":
        mask = np.zeros(cv.img.shape[:2], dtype=np.uint8)
        cv2.fillPoly(mask, [poly], 255)
        hatch = np.zeros_like(mask)
        for k in range(-cv.img.shape[0], cv.img.shape[1], 9):
            cv2.line(hatch, (k, cv.img.shape[0]), (k + cv.img.shape[0], 0), 255, 1)
        cv.img[(mask > 0) & (hatch > 0)] = TABLE
        cv2.polylines(cv.img, [poly], True, TABLE, 2, cv2.LINE_AA)
        return
    cv2.fillPoly(cv.img, [poly], FULL_BLOCK if style == "full" else LOW_BLOCK)
    cv2.polylines(cv.img, [poly], True, BLACK, 1, cv2.LINE_AA)


def draw_person(cv: Canvas, person) -> None:
    """A disc at the start pose; her path dotted, a hollow disc where she ends."""
    colour = SUBJECT if person.role == "subject" else DECOY
    r = max(3, int(round(person.radius * cv.s)))
    if person.path:
        draw_dashed(cv.img, [cv.px(p) for p in person.path], colour, 1, 4.0)
        cv2.circle(cv.img, cv.px(final_position(person)), r, colour, 2, cv2.LINE_AA)
    c = cv.px(person.pose[:2])
    cv2.circle(cv.img, c, r, colour, -1, cv2.LINE_AA)
    if person.role == "subject":
        cv2.circle(cv.img, c, r + 5, SUBJECT, 2, cv2.LINE_AA)  # the paper's blue ball
    tip = (person.pose[0] + 0.3 * math.cos(person.pose[2]),
           person.pose[1] + 0.3 * math.sin(person.pose[2]))  # fmt: skip
    cv2.line(cv.img, c, cv.px(tip), colour, 1, cv2.LINE_AA)
    cv2.putText(cv.img, person.id, (c[0] + r + 4, c[1] - r - 2), cv2.FONT_HERSHEY_SIMPLEX,
                0.4, colour, 1, cv2.LINE_AA)  # fmt: skip


def draw_robot(cv: Canvas, pose, radius: float = ROBOT_RADIUS_M) -> None:
    """The robot's start: its body disc and heading."""
    c = cv.px(pose[:2])
    cv2.circle(cv.img, c, int(round(radius * cv.s)), ROBOT, 2, cv2.LINE_AA)
    tip = (pose[0] + 0.45 * math.cos(pose[2]), pose[1] + 0.45 * math.sin(pose[2]))
    cv2.arrowedLine(cv.img, c, cv.px(tip), ROBOT, 2, cv2.LINE_AA, tipLength=0.3)


def draw_trial(cv: Canvas, records: list[dict], colour, dashed: bool = False) -> None:
    """A trial's path; a triangle with L or R where each verdict was taken."""
    pts = [cv.px(r["robot"][:2]) for r in records]
    if len(pts) >= 2:
        if dashed:
            draw_dashed(cv.img, pts, colour, 2)
        else:
            cv2.polylines(cv.img, [np.array(pts, np.int32)], False, colour, 2, cv2.LINE_AA)
    for rec, p in zip(records, pts, strict=True):
        dec = rec.get("decision")
        if not dec:
            continue
        tri = np.array([[p[0], p[1] - 9], [p[0] - 8, p[1] + 6], [p[0] + 8, p[1] + 6]], np.int32)
        cv2.fillPoly(cv.img, [tri], colour)
        letter = "L" if dec.get("verdict") == "left" else "R"
        cv2.putText(cv.img, letter, (p[0] + 9, p[1] + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    colour, 2, cv2.LINE_AA)  # fmt: skip


def draw_legend(cv: Canvas, title: str, entries: list[tuple[str, str, tuple]]) -> None:
    """Title, then one line per (kind, label, colour); kind in line/dash/disc/fill/hatch."""
    x, y = cv.legend_x, 30
    cv2.putText(cv.img, title, (x, y), cv2.FONT_HERSHEY_SIMPLEX, 0.5, BLACK, 1, cv2.LINE_AA)
    for kind, label, colour in entries:
        y += 22
        a, b = (x, y - 4), (x + 30, y - 4)
        if kind == "line":
            cv2.line(cv.img, a, b, colour, 2, cv2.LINE_AA)
        elif kind == "dash":
            draw_dashed(cv.img, [a, b], colour, 2, 6.0)
        elif kind == "disc":
            cv2.circle(cv.img, (x + 15, y - 4), 6, colour, -1, cv2.LINE_AA)
        elif kind == "marker":
            tri = np.array([[x + 15, y - 12], [x + 8, y + 2], [x + 22, y + 2]], np.int32)
            cv2.fillPoly(cv.img, [tri], colour)
        else:
            cv2.rectangle(cv.img, (x + 5, y - 10), (x + 25, y + 2), colour, -1)
        cv2.putText(cv.img, label, (x + 38, y), cv2.FONT_HERSHEY_SIMPLEX, 0.42, BLACK, 1,
                    cv2.LINE_AA)  # fmt: skip


def scenario_figure(scenario, records: list, alternates: list, oracle_pts=None) -> np.ndarray:
    """The BGR image of one scenario with every trial drawn on it."""
    cv = Canvas(scenario.room)
    draw_grid(cv, scenario.room)
    for ob in scenario.obstacles:
        draw_obstacle(cv, ob)
    if oracle_pts:
        draw_dashed(cv.img, [cv.px(p) for p in oracle_pts], ORACLE, 1, 5.0)
    for k, recs in enumerate(records):
        colour = TRIAL_COLOURS[k % len(TRIAL_COLOURS)]
        if k < len(alternates) and alternates[k]:
            draw_trial(cv, alternates[k], colour, dashed=True)
        draw_trial(cv, recs, colour)
    for person in scenario.persons:
        draw_person(cv, person)
    draw_robot(cv, scenario.robot_pose)
    entries = [("line", f"trial {k}", TRIAL_COLOURS[k % len(TRIAL_COLOURS)])
               for k in range(len(records))]  # fmt: skip
    entries += [
        ("dash", "alternate side", BLACK),
        ("marker", "verdict taken (L/R)", BLACK),
        ("dash", "oracle route", ORACLE),
        ("disc", "subject (ringed)", SUBJECT),
        ("disc", "decoy", DECOY),
        ("fill", "full-height block", FULL_BLOCK),
        ("fill", "low block (seen over)", LOW_BLOCK),
        ("fill", "table top", TABLE),
    ]
    draw_legend(cv, scenario.name, entries)
    return cv.img


# ---------------------------------------------------------------- Markdown


def fmt(v, digits: int = 3) -> str:
    """A table cell: '-' for None."""
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}f}".rstrip("0").rstrip(".") if digits else f"{v:.0f}"
    return str(v)


def md_table(header: list[str], rows: list[list]) -> list[str]:
    """A Markdown table's lines."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(c) for c in row) + " |" for row in rows]
    return lines


def trial_rows(sc_res: dict) -> list[list]:
    """One row per trial of a scenario."""
    rows = []
    for t in sc_res["trials"]:
        alt = t.get("alternate") or {}
        imp = None
        if alt.get("distance_m") and t["distance_m"] is not None:
            imp = judge.improvement_pct(t["distance_m"], alt["distance_m"])
        ratio = t["distance_m"] / t["oracle_m"] if t.get("oracle_m") else None
        lock = t["lock"]
        rows.append([
            t["trial"], t["seed"], t["outcome"], t["first_verdict"], t["distance_m"],
            alt.get("outcome"), alt.get("distance_m"), imp, t["oracle_m"], ratio,
            t["elapsed_s"], t["collisions"], t["min_clearance_m"], t["final_range_m"],
            f"{lock['correct']}/{lock['frames']}",
        ])  # fmt: skip
    return rows


TRIAL_HEADER = [
    "trial", "seed", "outcome", "first verdict", "distance (m)", "alternate", "alt. (m)",
    "improvement (%)", "oracle (m)", "dist/oracle", "time (s)", "collisions",
    "min clearance (m)", "final range (m)", "lock correct/frames",
]  # fmt: skip


def side_tally(trials: list[dict]) -> str:
    """The most frequent first verdict and its count, like the paper's 'right (4/5)'."""
    sides = [t["first_verdict"] for t in trials if t["first_verdict"]]
    if not sides:
        return "-"
    top = max(("left", "right"), key=sides.count)
    return f"{top} ({sides.count(top)}/{len(trials)})"


def mean_of(trials: list[dict], key) -> float | None:
    """Mean of a field over trials where it is set."""
    vals = [key(t) for t in trials]
    return judge.mean([v for v in vals if v is not None])


def comparison_rows(doc: dict) -> list[list]:
    """The paper's Tables 1 and 2 beside this run's means."""
    rows = []
    for sc in doc["scenarios"]:
        trials = sc["trials"]
        paper = PAPER.get(sc["name"], ("", None, None, None, None))
        pairs = judge.compared(trials)
        imp = judge.mean([judge.improvement_pct(c, a) for c, a in pairs])
        alt = mean_of(trials, lambda t: (t.get("alternate") or {}).get("distance_m"))
        rows.append([
            sc["name"], paper[0], side_tally(trials), paper[1],
            mean_of(trials, lambda t: t["distance_m"]), paper[2], alt, paper[3],
            mean_of(trials, lambda t: t["elapsed_s"]), paper[4], imp,
            mean_of(trials, lambda t: t["oracle_m"]),
        ])  # fmt: skip
    return rows


COMPARISON_HEADER = [
    "scenario", "paper side", "side", "paper dist. (m)", "dist. (m)", "paper alt. (m)",
    "alt. (m)", "paper time (s)", "time (s)", "paper impr. (%)", "impr. (%)", "oracle (m)",
]  # fmt: skip


def ratio(distance, oracle) -> float | None:
    """distance / oracle, None when either is missing."""
    return distance / oracle if distance is not None and oracle else None


def method_cells(sc: dict | None) -> list:
    """One method's cells for a scenario: side, distance, alternate, each over the oracle,
    collisions and the trials that were not a success."""
    if sc is None:
        return ["-"] * 7
    trials = sc["trials"]
    dist = mean_of(trials, lambda t: t["distance_m"])
    alt = mean_of(trials, lambda t: (t.get("alternate") or {}).get("distance_m"))
    oracle = mean_of(trials, lambda t: t["oracle_m"])
    collisions = sum(t["collisions"] for t in trials) + sum(
        (t.get("alternate") or {}).get("outcome") == "collision" for t in trials
    )
    failed = sum(t["outcome"] != "success" for t in trials)
    failed_alt = sum(
        (t.get("alternate") or {}).get("outcome") not in (None, "success") for t in trials
    )
    return [side_tally(trials), dist, alt, ratio(dist, oracle), ratio(alt, oracle), collisions,
            f"{failed} / {failed_alt}"]  # fmt: skip


def beside_rows(doc: dict, other: dict) -> list[list]:
    """Per scenario of this run: the paper's distance (its Table 1), then this run's method
    and the other run's (matched by scenario name), the oracle."""
    others = {sc["name"]: sc for sc in other["scenarios"]}
    rows = []
    for sc in doc["scenarios"]:
        paper = PAPER.get(sc["name"], ("", None, None, None, None))
        oracle = mean_of(sc["trials"], lambda t: t["oracle_m"])
        rows.append([sc["name"], paper[1], *method_cells(sc), *method_cells(others.get(sc["name"])),
                     oracle])  # fmt: skip
    return rows


def beside_header(label: str) -> list[str]:
    cells = ["side", "dist. (m)", "alt. (m)", "dist/oracle", "alt./oracle", "collisions",
             "failed / alt. failed"]  # fmt: skip
    return ["scenario", "paper dist. (m)", *(f"this: {c}" for c in cells),
            *(f"{label}: {c}" for c in cells), "oracle (m)"]  # fmt: skip


def beside_section(doc: dict, label: str, other: dict) -> list[str]:
    """The report's section setting another run (e.g. decider mode map) beside this one."""
    lines = [f"## This run beside `{label}`", ""]
    keys = list(doc["summary"])
    rows = [["this", *doc["summary"].values()], [label, *(other["summary"].get(k) for k in keys)]]
    lines += md_table(["run", *keys], rows)
    lines += ["", *md_table(beside_header(label), beside_rows(doc, other))]
    lines += ["", NOTE_BESIDE, ""]
    return lines


NOTE_BESIDE = (
    "Means over each run's trials. The alternate is the same trial with its first decision"
    " forced to the other side; collisions count the trials' contacts and alternates that"
    " ended in one; failed: trials and alternates that did not end in success."
)


def side_note(lengths: tuple[float, float] | None) -> str:
    """One line on the two sides' shortest routes past the first blocking obstacle."""
    if lengths is None:
        return ""
    left, right = lengths
    if abs(left - right) <= 0.02 * min(left, right):
        better = "about equal"
    else:
        better = "left shorter" if left < right else "right shorter"
    return f"Oracle by side: left {fmt(left)} m, right {fmt(right)} m ({better})."


def markdown(
    doc: dict,
    images: dict[str, str],
    logs: dict[str, list[str]],
    sides: dict | None = None,
    beside: tuple[str, dict] | None = None,
) -> str:
    """The report page; ``sides`` maps a scenario to its (left, right) one-side oracles;
    ``beside`` is (label, result document) of another run to set beside this one."""
    sides = sides or {}
    s = doc["summary"]
    lines = ["# carmi referee report", "", "## Summary", ""]
    lines += md_table(list(s), [list(s.values())])
    lines += ["", f"Paper: mean improvement {PAPER_MEAN_IMPROVEMENT_PCT} %, robot 0.07 m/s.", ""]
    lines += ["## Against the paper (its Tables 1 and 2)", ""]
    lines += md_table(COMPARISON_HEADER, comparison_rows(doc))
    lines += ["", NOTE_IMPROVEMENT, ""]
    if beside is not None:
        lines += beside_section(doc, *beside)
    for sc in doc["scenarios"]:
        met = "met" if sc["expect_met"] else "NOT met"
        lines += [f"## {sc['name']}", "", f"File `{sc['file']}`; expectation {met}.", ""]
        if sides.get(sc["name"]):
            lines += [side_note(sides[sc["name"]]), ""]
        lines += md_table(TRIAL_HEADER, trial_rows(sc))
        if sc["name"] in images:
            lines += ["", f"![{sc['name']}]({images[sc['name']]})"]
        if logs.get(sc["name"]):
            lines += ["", "Logs: " + ", ".join(f"[{n}]({n})" for n in logs[sc["name"]])]
        lines.append("")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- the whole report


def runs_by_name(doc: dict, runs) -> dict:
    """``runs`` as a dict by scenario name (a list is taken in the document's order)."""
    if isinstance(runs, dict):
        return runs
    return {sc["name"]: run for sc, run in zip(doc["scenarios"], runs, strict=True)}


def part(run, name: str):
    """A run's field, whether the run is a dict or an object with attributes."""
    return run.get(name) if isinstance(run, dict) else getattr(run, name, None)


def write_report(doc: dict, runs, out_dir, beside: tuple[str, dict] | None = None) -> Path:
    """Write report.md, one PNG per scenario and the CSV logs into ``out_dir``; its path.
    ``beside``: (label, result document) of another run of the same scenarios, tabled
    beside this one (`carmi referee suite --beside`)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    by_name = runs_by_name(doc, runs)
    images, logs, sides = {}, {}, {}
    for sc in doc["scenarios"]:
        run = by_name.get(sc["name"])
        if run is None:
            continue
        records = part(run, "records") or []
        alternates = part(run, "alternates") or [None] * len(records)
        logs[sc["name"]] = write_logs(out, sc["name"], records, alternates)
        scenario = part(run, "scenario")
        if scenario is not None:
            _, route = oracle_path(scenario)
            png = f"{sc['name']}.png"
            cv2.imwrite(str(out / png), scenario_figure(scenario, records, alternates, route))
            images[sc["name"]] = png
            sides[sc["name"]] = tuple(side_oracle_length(scenario, k) for k in ("left", "right"))
    path = out / "report.md"
    path.write_text(markdown(doc, images, logs, sides, beside))
    return path


def write_logs(out: Path, name: str, records: list, alternates: list) -> list[str]:
    """CSV per trial (and per alternate); the file names."""
    names = []
    for k, recs in enumerate(records):
        names.append(f"{name}-trial{k}.csv")
        write_csv(out / names[-1], recs)
        if k < len(alternates) and alternates[k]:
            names.append(f"{name}-trial{k}-alternate.csv")
            write_csv(out / names[-1], alternates[k])
    return names
