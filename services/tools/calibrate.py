"""`carmi calibrate`: the locker's calibration (paper eq 4-5) from the calibration scenario.

The referee holds the robot still with its head straight while the subject stands at the
depth view's centre, then steps to near its edge (services/referee/scenarios/extra/
calibration.toml). The airmt service finds her marker at each pose as it would on the robot;
the depth camera's body gives where she is in its view. Eq 4-5 turn the two poses into the
offset and scaling factor, written to the file the locker loads (`calibration` param).
"""

import json
import math
import sys
import threading
from pathlib import Path

import numpy as np

from services.common import bus, codec
from services.common.params import load_params

SCENARIO = (
    Path(__file__).resolve().parents[1] / "referee" / "scenarios" / "extra" / "calibration.toml"
)
SETTLE_S = 1.0  # after the start and after her step, before frames count


def add_parser(sub) -> None:
    c = sub.add_parser("calibrate", help="calibrate the IR marker -> depth view mapping (eq 4-5)")
    c.add_argument("--scenario", default=str(SCENARIO), help="the calibration scenario")
    c.add_argument("--out", default="calibration.json", help="calibration file to write")
    c.add_argument("--processes", action="store_true", help="every service its own process")
    c.add_argument(
        "--check", action="store_true", help="run again with the new file and count locks"
    )
    c.set_defaults(func=calibrate_command)


class MarkerTap:
    """Keeps airmt/marker by tick (the referee's engine does not listen to it)."""

    def __init__(self, session, robot: str = "carmi"):
        self.by_tick: dict[int, dict] = {}
        self._lock = threading.Lock()
        self.sub = session.declare_subscriber(bus.key(robot, "airmt/marker"), self._on)

    def _on(self, sample) -> None:
        msg = codec.decode(sample.payload.to_bytes(), "airmt.marker")
        with self._lock:
            self.by_tick[msg["header"]["tick"]] = msg

    def take(self, tick: int) -> dict | None:
        with self._lock:
            return self.by_tick.pop(tick, None)


def pose_at(scenario, t: float) -> str | None:
    """'centre' before her step, 'edge' once it is done; None while settling or walking."""
    from services.referee.engine import still_walking

    subject = scenario.subject
    if SETTLE_S <= t < subject.start_s:
        return "centre"
    if t >= subject.start_s and not still_walking(subject, t - SETTLE_S):
        return "edge"
    return None


def sample_poses(engine, tap: MarkerTap, scenario, sampler, overrides=None) -> dict:
    """Drive the scenario with the robot still; feed the sampler; count the locker's locks."""
    from services.common.bodies import normalise_bodies
    from services.referee import sensors
    from services.referee.profile import load_profile
    from services.referee.world import World

    profile = load_profile(scenario.robot_profile)
    depth = profile["depth"]
    world, rng = World(scenario, profile, scenario.seed), np.random.default_rng(scenario.seed)
    tracker = sensors.BodyTracker(profile)
    engine.reset_services(scenario.seed, 0, overrides or {})
    locks = {"frames": 0, "correct": 0, "wrong": 0, "none": 0, "distances_px": []}
    dt = profile["control"]["tick_s"]
    for _ in range(int(scenario.time_limit_s / dt)):
        bodies = tracker.frame(world)
        stamp_ns = int(round(world.t * 1e9))
        tick = engine.publish_tick(engine.render_sensors(world, rng, bodies, stamp_ns), stamp_ns)
        answers = engine.wait_answers(tick)
        pose = pose_at(scenario, world.t)
        if pose:
            count_lock(locks, answers["locker/subject"], tracker, scenario.subject.id)
            hfov = math.radians(depth["hfov_deg"])
            sampler.add(
                pose,
                tap.take(tick),
                normalise_bodies(bodies, depth["width_px"], depth["height_px"], hfov),
            )
        world.step(0.0, 0.0, 0.0, 0.0, dt)  # the robot and its head hold still
    distances = locks.pop("distances_px")
    locks["median_distance_px"] = float(np.median(distances)) if distances else None
    return locks


def count_lock(locks: dict, subject_msg: dict, tracker, subject_id: str) -> None:
    locks["frames"] += 1
    if subject_msg["distance_px"] is not None:
        locks["distances_px"].append(subject_msg["distance_px"])
    if not subject_msg["locked"]:
        locks["none"] += 1
    elif tracker.person_of(subject_msg["id"]) == subject_id:
        locks["correct"] += 1
    else:
        locks["wrong"] += 1


def geometry() -> dict:
    p = load_params("locker")
    return {
        "ir_size": (p["ir_width"], p["ir_height"]),
        "ir_fov": (math.radians(p["ir_hfov_deg"]), math.radians(p["ir_vfov_deg"])),
        "depth_size": (p["depth_width"], p["depth_height"]),
        "depth_fov": (math.radians(p["depth_hfov_deg"]), math.radians(p["depth_vfov_deg"])),
    }


def calibrate_command(args) -> int:
    from services.locker.calibration import CalibrationSampler, save_calibration
    from services.referee.engine import Engine
    from services.referee.local import services_up
    from services.referee.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    sampler = CalibrationSampler()
    with services_up(args.processes) as (session, _):
        engine = Engine(session)
        tap = MarkerTap(session)
        engine.wait_ready(scenario)
        before = sample_poses(engine, tap, scenario, sampler)
        result = sampler.result(geometry())
        save_calibration(args.out, **result)
        path = str(Path(args.out).resolve())
        after = None
        if args.check:
            overrides = {"locker": {"calibration": path}}
            after = sample_poses(engine, tap, scenario, CalibrationSampler(), overrides)
        tap.sub.undeclare()
        engine.close()
    report = {
        **result,
        "frames": {pose: len(s) for pose, s in sampler.samples.items()},
        "skipped": sampler.skipped,
        "file": path,
        "locks_default": before,
        "locks_calibrated": after,
    }
    print(json.dumps(report))
    print(f"calibration written to {args.out}", file=sys.stderr)
    return 0
