"""`carmi bench pipeline`: sensor frame published -> drive command received.

Every service runs as its own process (peers on loopback, the production shape); this
process plays the referee. Each sample renders a tick's sensors first (not timed), then
times from the first sensor put to the arrival of that tick's `cmd/drive`, which has gone
IR frame -> airmt -> locker -> decider -> statemachine. The raw Zenoh hop (put -> callback
between two sessions on loopback) is measured in the same run for the ratio.

`--sched POLICY` (default `units`: each service its systemd unit's tier from the topology,
this process, which stands in for the sensor drivers, fifo:10): one CPU scheduling for the
service processes and this one; `--sched other` measures them under the normal scheduler.
What each process got is printed to stderr (a refused policy falls back to the normal one,
and says so).

`--breakdown FILE` also writes when each service's output reached this process, from the
same first put, per key (p50, p99): where the time goes along the chain; and the CPU each
service process used per tick (/proc, Linux), which on a 2-core PC is what sets it.
"""

import json
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

import msgpack
import numpy as np

from services.common.bus import key
from services.common.sched import apply_sched, current_sched, parse_sched
from services.common.topology import SERVICE_ORDER
from services.ops.stack import unit_sched
from services.referee import sensors
from services.referee.engine import Engine
from services.referee.local import services_up
from services.referee.profile import load_profile
from services.referee.scenario import load_scenario
from services.referee.world import World
from services.tools.bench.bus import measure, percentiles

SCENARIO = Path(__file__).resolve().parents[2] / "referee" / "scenarios" / "uniform-clear.toml"
HOPS = 5  # referee -> airmt -> locker -> decider -> statemachine -> referee
# what the systemd units give the services: each its tier from the topology, this process
# (the sensors' drivers) the default one
SCHED = "units"


# On the robot the drive and turntable commands' only listeners are the motor drivers: the
# referee's judged keys (the state, the verdict, the lock) are not waited for here.
DRIVERS_LISTEN = ("cmd/drive", "cmd/turntable")
PUBLISHED = "referee/published"  # the breakdown's mark for the last sensor put returning


class ArrivalLog:
    """When each service output of each tick reached this process (perf_counter_ns)."""

    def __init__(self, engine: Engine):
        self.topics = [t for s in SERVICE_ORDER for t in engine.topology.services[s].outputs]
        self.marks: dict[int, dict[str, int]] = defaultdict(dict)
        self.breakdown: dict = {}  # stage_breakdown of the counted ticks, once the run is over
        self._subs = [
            engine.session.declare_subscriber(key(engine.robot, t), self._receiver(t))
            for t in self.topics
        ]

    def _receiver(self, topic: str):
        def on_sample(sample) -> None:
            arrived = time.perf_counter_ns()
            tick = msgpack.unpackb(sample.payload.to_bytes())["header"]["tick"]
            self.marks[tick][topic] = arrived

        return on_sample

    def settled(self, ticks, timeout_s: float = 2.0) -> dict[int, dict[str, int]]:
        """The marks of `ticks` once each has every key (or `timeout_s` passed): the keys the
        referee does not wait for, and this log's own callbacks, may land after the tick."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if all(len(self.marks.get(t, ())) > len(self.topics) for t in ticks):
                break  # every key of every tick, and the PUBLISHED mark
            time.sleep(0.01)
        return {t: dict(self.marks.get(t, {})) for t in ticks}

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


def stage_breakdown(sent: dict[int, int], marks: dict[int, dict[str, int]]) -> dict:
    """Per key, the time from a tick's first sensor put to its arrival, in arrival order."""
    by_topic = defaultdict(list)
    for tick, first_put in sent.items():
        for topic, arrived in marks.get(tick, {}).items():
            by_topic[topic].append(arrived - first_put)
    stages = {t: percentiles(v) for t, v in by_topic.items()}
    return dict(sorted(stages.items(), key=lambda kv: kv[1]["p50_us"]))


def service_children() -> dict[str, int]:
    """This process's service processes (`python -m services.NAME`), name -> pid."""
    found = {}
    for entry in os.listdir("/proc") if os.path.isdir("/proc") else []:
        try:
            ppid = int(proc_stat(int(entry))[1])
            with open(f"/proc/{entry}/cmdline") as f:
                argv = f.read().split("\0")
        except (OSError, ValueError, IndexError):
            continue  # not a process, or gone
        if ppid == os.getpid() and "-m" in argv and argv.index("-m") + 1 < len(argv):
            module = argv[argv.index("-m") + 1]
            if module.startswith("services."):
                found[module.removeprefix("services.")] = int(entry)
    return found


def proc_stat(pid: int) -> list[str]:
    """The fields of /proc/PID/stat after the command name (state, ppid, ...)."""
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (utime and stime)."""
    fields = proc_stat(pid)
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def cpu_per_tick(before: dict[str, float], after: dict[str, float], ticks: int) -> dict:
    """Milliseconds of CPU per tick, by process."""
    return {k: round((after[k] - before[k]) / ticks * 1e3, 3) for k in before if k in after}


def cpu_now(children: dict[str, int]) -> dict[str, float]:
    now = {}
    for name, pid in children.items():
        try:
            now[name] = cpu_seconds(pid)
        except OSError:
            continue  # it stopped: no figure rather than a wrong one
    mine = os.times()
    now["referee (this process; renders the sensors, untimed)"] = mine.user + mine.system
    return now


def pipeline_samples(engine: Engine, n: int, log: ArrivalLog | None = None) -> list[int]:
    scenario = load_scenario(SCENARIO)
    profile = load_profile(scenario.robot_profile)
    engine.wait_ready(scenario)
    engine.reset_services(0, 0, {})
    world, rng = World(scenario, profile, 0), np.random.default_rng(0)
    tracker = sensors.BodyTracker(profile)
    dt = profile["control"]["tick_s"]
    samples, sent_at = [], {}
    for i in range(n + 20):
        frames = engine.render_sensors(world, rng, tracker.frame(world), int(world.t * 1e9))
        sent = time.perf_counter_ns()
        tick = engine.publish_tick(frames, int(world.t * 1e9))
        if log is not None:
            log.marks[tick][PUBLISHED] = time.perf_counter_ns()
        answers = engine.wait_answers(tick)
        arrivals = engine.arrivals[tick]
        if i >= 20:  # warm-up ticks are not counted
            samples.append(arrivals["cmd/drive"] - sent)
            sent_at[tick] = sent
        drive, head = answers["cmd/drive"], answers["cmd/turntable"]
        world.step(drive["v"], drive["w"], head["angle"], head["rate"], dt)
    if log is not None:
        log.breakdown = stage_breakdown(sent_at, log.settled(sent_at))
    return samples


def schedules(children: dict[str, int]) -> str:
    """What each process runs under, as `name policy` pairs (for stderr)."""
    got = {"bench": current_sched(0)}
    for name, pid in children.items():
        try:
            got[name] = current_sched(pid)
        except OSError:
            continue  # it stopped
    return ", ".join(f"{name} {s}" for name, s in got.items())


def bench_pipeline(n: int = 1000, breakdown: str | None = None, sched: str = SCHED) -> dict:
    """The contract's figures; this process runs under `sched` while it measures (Zenoh's
    threads are per process: started now, they keep it, so an embedding process that
    must stay on the normal scheduler passes "other")."""
    wanted, previous = bench_sched(sched), current_sched()
    apply_sched(unit_sched() if isinstance(wanted, dict) else wanted)  # Zenoh's threads inherit it
    try:
        return pipeline_figures(n, breakdown, wanted)
    finally:
        apply_sched(previous)


def bench_sched(text: str):
    """One Sched for every process, or for "units" each service's unit's own (a dict)."""
    if text == "units":
        return {name: unit_sched(name) for name in SERVICE_ORDER}
    return parse_sched(text)


def pipeline_figures(n: int, breakdown: str | None, sched) -> dict:
    print(f"bench pipeline: starting the services as processes ({sched})", file=sys.stderr)
    with services_up(processes=True, sched=sched) as (session, _):
        engine = Engine(session, answers=DRIVERS_LISTEN)
        log = ArrivalLog(engine) if breakdown else None
        children = service_children()
        print(f"bench pipeline: scheduling {schedules(children)}", file=sys.stderr)
        before = cpu_now(children)
        samples = pipeline_samples(engine, n, log)
        if log is not None:
            log.close()
            cpu = cpu_per_tick(before, cpu_now(children), n + 20)
            report = {"stages": log.breakdown, "cpu_ms_per_tick": cpu}
            Path(breakdown).write_text(json.dumps(report, indent=1) + "\n")
        engine.close()
    print("bench pipeline: raw hop", file=sys.stderr)
    return {"pipeline": percentiles(samples), "raw_hop": measure(0, n), "hops": HOPS}
