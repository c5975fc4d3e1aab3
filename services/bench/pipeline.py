"""`carmi bench pipeline`: sensor frame published -> drive command received.

Every service runs as its own process (peers on loopback, the production shape); this
process plays the referee. Each sample renders a tick's sensors first (not timed), then
times from the first sensor put to the arrival of that tick's `cmd/drive`, which has gone
IR frame -> airmt -> locker -> decider -> statemachine. The raw Zenoh hop (put -> callback
between two sessions on loopback) is measured in the same run for the ratio.
"""

import sys
import time
from pathlib import Path

import numpy as np

from services.bench.bus import measure, percentiles
from services.referee import sensors
from services.referee.engine import Engine
from services.referee.local import services_up
from services.referee.profile import load_profile
from services.referee.scenario import load_scenario
from services.referee.world import World

SCENARIO = Path(__file__).resolve().parents[1] / "referee" / "scenarios" / "uniform-clear.toml"
HOPS = 5  # referee -> airmt -> locker -> decider -> statemachine -> referee


def pipeline_samples(engine: Engine, n: int) -> list[int]:
    scenario = load_scenario(SCENARIO)
    profile = load_profile(scenario.robot_profile)
    engine.wait_ready(scenario)
    engine.reset_services(0, 0, {})
    world, rng = World(scenario, profile, 0), np.random.default_rng(0)
    tracker = sensors.BodyTracker(profile)
    dt = profile["control"]["tick_s"]
    samples = []
    for i in range(n + 20):
        frames = engine.render_sensors(world, rng, tracker.frame(world), int(world.t * 1e9))
        tick = engine.tick
        engine.tick += 1
        sent = time.perf_counter_ns()
        engine.publish_frames(frames, tick, int(world.t * 1e9))
        answers = engine.wait_answers(tick)
        arrivals = engine.arrivals[tick]
        if i >= 20:  # warm-up ticks are not counted
            samples.append(arrivals["cmd/drive"] - sent)
        drive, head = answers["cmd/drive"], answers["cmd/turntable"]
        world.step(drive["v"], drive["w"], head["angle"], head["rate"], dt)
    return samples


def bench_pipeline(n: int = 1000) -> dict:
    print("bench pipeline: starting the services as processes", file=sys.stderr)
    with services_up(processes=True) as (session, _):
        engine = Engine(session)
        samples = pipeline_samples(engine, n)
        engine.close()
    print("bench pipeline: raw hop", file=sys.stderr)
    return {"pipeline": percentiles(samples), "raw_hop": measure(0, n), "hops": HOPS}
