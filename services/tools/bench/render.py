"""`carmi bench render`: time each sensor renderer on a generated room (docs/benchmarks.md).

Prints {"obstacles": 50, "depth": {"median_ms", "p99_ms", "n"}, "ir": {...},
"ultrasonic": {...}, "bodies": {...}} as one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from services.referee import sensors
from services.referee.profile import load_profile
from services.referee.scenario import Obstacle, Person, Scenario
from services.referee.world import World

ROOM = ((0.0, 0.0), (10.0, 0.0), (10.0, 8.0), (0.0, 8.0))
ROBOT = (1.0, 4.0, 0.0)
PEOPLE = ((4.5, 4.0), (4.5, 3.4), (4.5, 4.6))


def _clear_of(center, radius: float, discs) -> bool:
    return all(math.hypot(center[0] - x, center[1] - y) > radius + r for x, y, r in discs)


def _random_obstacle(rng: np.random.Generator) -> Obstacle:
    center = (float(rng.uniform(1.0, 9.5)), float(rng.uniform(0.5, 7.5)))
    z = [(0.0, 1.0), (0.0, 0.5), (0.7, 0.75), (1.4, 1.8)][int(rng.integers(4))]
    if rng.random() < 0.6:
        size = (float(rng.uniform(0.2, 0.8)), float(rng.uniform(0.2, 0.8)))
        return Obstacle("box", center, size, float(rng.uniform(-math.pi, math.pi)), None, z)
    return Obstacle("cylinder", center, None, 0.0, float(rng.uniform(0.1, 0.3)), z)


def _footprint_radius(o: Obstacle) -> float:
    return o.radius if o.kind == "cylinder" else 0.5 * math.hypot(*o.size)


def bench_scenario(obstacles: int = 50, seed: int = 0) -> Scenario:
    """A 10 x 8 m room, the robot at one end, 3 people 3.5 m ahead, `obstacles` random ones."""
    rng = np.random.default_rng(seed)
    keep_out = [(ROBOT[0], ROBOT[1], 0.6)] + [(x, y, 0.4) for x, y in PEOPLE]
    obs: list[Obstacle] = []
    while len(obs) < obstacles:
        o = _random_obstacle(rng)
        if _clear_of(o.center, _footprint_radius(o), keep_out):
            obs.append(o)
    persons = tuple(
        Person(pid, role, (x, y, math.pi), 0.15, 1.1, (), 0.4, 0.0)
        for pid, role, (x, y) in zip(
            ("child", "decoy-1", "decoy-2"), ("subject", "decoy", "decoy"), PEOPLE, strict=True
        )
    )
    return Scenario(
        name="bench",
        description="generated for carmi bench render",
        time_limit_s=60.0,
        trials=1,
        seed=seed,
        robot_profile="carmi",
        room=ROOM,
        wall_height=2.4,
        robot_pose=ROBOT,
        robot_head=0.0,
        persons=persons,
        obstacles=tuple(obs),
        expect_first_verdict=None,
        expect_outcome=None,
        ir_strays=4,
        file="<bench>",
    )


def timing(samples_s) -> dict:
    """Median and 99th percentile (ms) of durations in seconds."""
    a = np.asarray(samples_s) * 1e3
    return {
        "median_ms": round(float(np.median(a)), 4),
        "p99_ms": round(float(np.percentile(a, 99)), 4),
        "n": int(a.size),
    }


def _time(fn, world: World, n: int) -> dict:
    samples = []
    for i in range(n):
        world.head = math.radians(30.0) * math.sin(i * 0.1)  # vary the view
        world.t = i * 0.1
        t0 = time.perf_counter()
        fn(world)
        samples.append(time.perf_counter() - t0)
    return timing(samples)


def bench_render(n: int = 1000, obstacles: int = 50, seed: int = 0) -> dict:
    """Time every renderer `n` times on the generated room."""
    profile = load_profile()
    world = World(bench_scenario(obstacles, seed), profile, seed)
    rng = np.random.default_rng(seed)
    tracker = sensors.BodyTracker(profile)
    return {
        "obstacles": obstacles,
        "depth": _time(lambda w: sensors.render_depth(w, rng), world, n),
        "ir": _time(lambda w: sensors.render_ir(w, rng), world, n),
        "ultrasonic": _time(lambda w: sensors.render_ultrasonic(w, rng), world, n),
        "bodies": _time(tracker.frame, world, n),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="carmi bench render", description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=1000, help="samples per renderer (default 1000)")
    ap.add_argument("--obstacles", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    print(json.dumps(bench_render(args.n, args.obstacles, args.seed)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
