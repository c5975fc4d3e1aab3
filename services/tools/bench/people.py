"""`carmi bench people`: the depth-only people detector and tracker against the referee's truth.

Rooms are drawn fresh with the referee's generator (`carmi referee generate`'s code, its
`--seed`), each run for `seconds` of sim time at the control tick with a scripted robot:
its head follows the subject with a slow sweep of +-`SWEEP_RAD` (so people leave and enter
the view), its base drives towards her until 2.5 m, stopping short of anything. Each
tick's depth image goes through services/people (the node's own Logic, odometry and head
angle included); the truth is what the referee's body tracker (services/referee/sensors.py)
reports that tick: its tracking ids are the truth's identities (the referee, as a Kinect,
gives a body a new id after it was unseen for `lost_s`); switches are also counted by
person (`person_id_switches`: a new id after any gap counts, even one the truth re-ids).

CLEAR-MOT (Bernardin and Stiefelhagen 2008) with a 0.5 m match threshold on the 3-D chest
position: a truth body keeps last frame's partner while that is still within the threshold,
the rest are paired nearest first. Printed as one JSON object: MOTA = 1 - (misses + false
positives + identity switches) / truth bodies, MOTP as the median chest error (m) of the
matches, switches per 1,000 frames, and the counts.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
from pathlib import Path

import numpy as np

from services.people.logic import Logic as People
from services.referee import sensors
from services.referee.generate import generate_rooms
from services.referee.profile import load_profile
from services.referee.scenario import load_scenario
from services.referee.world import World, person_pose_at, wrap_angle

MATCH_M = 0.5  # a detection farther than this from a truth body is not it
SWEEP_RAD = 0.7  # the scripted head's sweep about the subject's bearing
SWEEP_S = 9.0  # its period
STAND_OFF_M = 2.5  # the scripted base stops this far from her
CLEAR_M = 0.35  # ... or when anything is nearer than this to its disc


# ---------------------------------------------------------------- CLEAR-MOT


def match_frame(truth: dict, hyps: dict, previous: dict, threshold: float = MATCH_M):
    """Pairs {truth id: (hyp id, distance)} of one frame.

    `truth`, `hyps`: id -> position (3,); `previous`: truth id -> hyp id of the last frame.
    A pair from the last frame still within the threshold is kept; the rest nearest first.
    """
    pairs, used = {}, set()
    for gid, hid in previous.items():
        if gid in truth and hid in hyps:
            d = math.dist(truth[gid], hyps[hid])
            if d <= threshold and hid not in used:
                pairs[gid] = (hid, d)
                used.add(hid)
    candidates = sorted(
        (math.dist(g, h), gid, hid)
        for gid, g in truth.items()
        if gid not in pairs
        for hid, h in hyps.items()
        if hid not in used
    )
    for d, gid, hid in candidates:
        if d <= threshold and gid not in pairs and hid not in used:
            pairs[gid] = (hid, d)
            used.add(hid)
    return pairs


class ClearMot:
    """Accumulates CLEAR-MOT over frames."""

    def __init__(self, threshold: float = MATCH_M):
        self.threshold = threshold
        self.frames = self.truth = self.misses = self.false_positives = self.switches = 0
        self.errors: list[float] = []
        self.last: dict = {}  # truth id -> hyp id it was last matched to (ever)
        self.previous: dict = {}  # truth id -> hyp id of the last frame
        self.last_by_person: dict = {}  # person id -> hyp id it was last matched to
        self.person_switches = 0

    def add(self, truth: dict, hyps: dict, persons: dict | None = None) -> None:
        """One frame: truth id -> position, hyp id -> position; `persons` names each truth
        id's person (for the switches counted by person, across the truth's own re-ids)."""
        pairs = match_frame(truth, hyps, self.previous, self.threshold)
        self.frames += 1
        self.truth += len(truth)
        self.misses += len(truth) - len(pairs)
        self.false_positives += len(hyps) - len(pairs)
        for gid, (hid, d) in pairs.items():
            if gid in self.last and self.last[gid] != hid:
                self.switches += 1
            self.last[gid] = hid
            person = (persons or {}).get(gid, gid)
            if person in self.last_by_person and self.last_by_person[person] != hid:
                self.person_switches += 1
            self.last_by_person[person] = hid
            self.errors.append(d)
        self.previous = {gid: hid for gid, (hid, _) in pairs.items()}

    def summary(self) -> dict:
        errors = np.asarray(self.errors)
        wrong = self.misses + self.false_positives + self.switches
        return {
            "frames": self.frames,
            "truth_bodies": self.truth,
            "matches": len(self.errors),
            "misses": self.misses,
            "false_positives": self.false_positives,
            "id_switches": self.switches,
            "mota": 1.0 - wrong / self.truth if self.truth else None,
            "motp_median_m": float(np.median(errors)) if errors.size else None,
            "chest_error_p90_m": float(np.percentile(errors, 90)) if errors.size else None,
            "id_switches_per_1000_frames": 1000.0 * self.switches / max(self.frames, 1),
            "person_id_switches": self.person_switches,
        }


# ---------------------------------------------------------------- the scripted robot


def bearing_to(world: World, xy) -> float:
    """Bearing (rad, + left) of a floor point from the robot's body."""
    return wrap_angle(math.atan2(xy[1] - world.y, xy[0] - world.x) - world.yaw)


def scripted_step(world: World, dt: float) -> None:
    """Head on the subject with a sweep; base towards her, stopping short of anything."""
    sx, sy, _ = person_pose_at(world.scenario.subject, world.t)
    bearing = bearing_to(world, (sx, sy))
    head = bearing + SWEEP_RAD * math.sin(2 * math.pi * world.t / SWEEP_S)
    far = math.hypot(sx - world.x, sy - world.y) > STAND_OFF_M
    v = 0.3 if far and abs(bearing) < 0.5 and world.clearance() > CLEAR_M else 0.0
    world.step(v, 1.5 * bearing, head, math.radians(90.0), dt)


def frame_truth(world: World, tracker: sensors.BodyTracker) -> tuple[dict, dict]:
    """The bodies the referee reports now: tracking id -> chest position (camera frame),
    and tracking id -> person id."""
    bodies = tracker.frame(world)
    return (
        {b["id"]: b["position"] for b in bodies},
        {b["id"]: tracker.person_of(b["id"]) for b in bodies},
    )


def run_room(path: Path, seconds: float, people: People, score: ClearMot, seed: int) -> None:
    """One room: every tick rendered, detected and scored."""
    scenario = load_scenario(path)
    room = scenario.name
    profile = load_profile(scenario.robot_profile)
    world = World(scenario, profile, seed)
    rng = np.random.default_rng(seed)
    tracker = sensors.BodyTracker(profile)
    people.reset(seed)
    dt = profile["control"]["tick_s"]
    for _ in range(int(round(seconds / dt))):
        truth, persons = frame_truth(world, tracker)
        x, y, yaw, v, w = world.odometry()
        inputs = {
            "kinect/depth": {"image": sensors.render_depth(world, rng)},
            "state/odometry": {"x": x, "y": y, "yaw": yaw, "v": v, "w": w},
            "state/turntable": {"angle": world.head, "rate": world.head_rate},
        }
        bodies = people.step(inputs, world.t)["kinect/bodies"]["bodies"]
        # ids restart in every room: named by the room too, so no match runs across rooms
        score.add(
            {(room, i): v for i, v in truth.items()},
            {(room, b["id"]): b["position"] for b in bodies},
            {(room, i): (room, v) for i, v in persons.items()},
        )
        scripted_step(world, dt)


def bench_people(rooms: int = 20, seconds: float = 30.0, seed: int = 2000, params=None) -> dict:
    """CLEAR-MOT over `rooms` generated rooms (generator seed `seed`) of `seconds` each."""
    score = ClearMot()
    people = People(params)
    with tempfile.TemporaryDirectory() as tmp:
        for k, path in enumerate(generate_rooms(Path(tmp), rooms, seed)):
            run_room(path, seconds, people, score, seed * 1000 + k)
    return {"generator_seed": seed, "rooms": rooms, "seconds_per_room": seconds,
            **score.summary()}  # fmt: skip


def parse_sets(items: list[str]) -> dict:
    """["gate_m=0.4", ...] -> {"gate_m": 0.4} (values are JSON)."""
    return {k: json.loads(v) for k, _, v in (s.partition("=") for s in items)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="carmi bench people")
    parser.add_argument("--rooms", type=int, default=20)
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--seed", type=int, default=2000, help="the room generator's seed")
    parser.add_argument(
        "--set", action="append", default=[], metavar="PARAM=JSON", help="a people parameter"
    )
    args = parser.parse_args(argv)
    params = parse_sets(args.set)
    print(json.dumps(bench_people(args.rooms, args.seconds, args.seed, params)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
