"""`carmi chaos`: a fault injected into a running real-time trial, and what it cost.

    carmi chaos SCENARIO --fault kill|stop|router-restart --service NAME --at SECONDS
    carmi chaos --all SCENARIO            every service with every fault, and the router

The trial runs as `carmi referee run --realtime` does (the router and the services as the
systemd units start them, supervised: a failed process comes back with backoff). At world
time `--at` the fault goes in:

- kill: SIGKILL to the service's process (the supervisor restarts it);
- stop: SIGSTOP, then SIGCONT `--hold` seconds later (a process that hangs, then wakes);
- router-restart: SIGKILL to the router (the supervisor restarts it; clients reconnect).

Measured (docs/realtime.md gives the JSON): `rest_s`, from the fault to the base at rest
(both wheels slower than 0.01 m/s in the world); `back_s`, from the fault until the
service's liveliness token carmi/<robot>/<service>/alive is there again (stop: not before
the SIGCONT; router: every service's token); `resume_s`, until a drive command computed
from a sensor frame taken after the fault (after the SIGCONT, for stop) reaches the world;
and the trial's judged result.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from services.common.topology import load_topology

FAULTS = ("kill", "stop", "router-restart")
REST_MPS = 0.01
DEFAULT_AT_S = 4.0
DEFAULT_HOLD_S = 1.0
REST_LIMIT_S = 0.35  # --all's summary: a pair passes when the base rests this soon


@dataclass
class Fault:
    """One fault, fired from the world's step hook at world time `at_s`."""

    kind: str
    service: str  # "router" for router-restart
    at_s: float
    hold_s: float = DEFAULT_HOLD_S
    fired_mono: float | None = None
    fired_t: float | None = None
    cont_mono: float | None = None  # when the service could run again (stop: the SIGCONT)
    cont_t: float | None = None
    speed_mps: float | None = None
    rest_t: float | None = None
    pid: int | None = None
    notes: list[str] = field(default_factory=list)

    def __call__(self, engine, world) -> None:
        if self.fired_mono is None:
            if world.t >= self.at_s:
                self._fire(engine, world)
            return
        if self.kind == "stop" and self.cont_mono is None and world.t >= self.fired_t + self.hold_s:
            self._continue(world.t)
        if self.rest_t is None and wheel_speed(world) < REST_MPS:
            self.rest_t = world.t

    def _fire(self, engine, world) -> None:
        self.pid = self.stack.pid(self.service)
        self.fired_mono, self.fired_t = time.monotonic(), world.t
        self.speed_mps = wheel_speed(world)
        if self.pid is None:
            self.notes.append(f"{self.service} had no process at the fault")
            return
        if self.kind == "stop":
            os.kill(self.pid, signal.SIGSTOP)
            return
        os.kill(self.pid, signal.SIGKILL)
        self.cont_mono, self.cont_t = self.fired_mono, world.t

    def _continue(self, t: float) -> None:
        os.kill(self.pid, signal.SIGCONT)
        self.cont_mono, self.cont_t = time.monotonic(), t

    def finish(self) -> None:
        """A trial that ended while the service was stopped: let it run again."""
        if self.kind == "stop" and self.pid is not None and self.cont_mono is None:
            self._continue(self.fired_t + self.hold_s)


def wheel_speed(world) -> float:
    """The faster wheel's speed (m/s): the base is at rest when both are nearly still."""
    half = world.w * world.body_radius
    return max(abs(world.v - half), abs(world.v + half))


def back_s(events, names, fault: Fault) -> float | None:
    """Seconds from the fault until every token of `names` is alive again (None: not by
    the end), never before the service could run again."""
    if fault.fired_mono is None or fault.cont_mono is None:
        return None
    alive = dict.fromkeys(names, True)
    back = fault.cont_mono
    for t, name, up in events:
        if t < fault.fired_mono or name not in alive:
            continue
        alive[name] = up
        if up:
            back = max(back, t)
    if not all(alive.values()):
        return None
    return round(back - fault.fired_mono, 3)


def resume_s(fault: Fault, latencies_at: list[tuple[float, float]]) -> float | None:
    """Seconds from the fault to the first drive command whose frame was taken after it
    (stop: after the SIGCONT); latencies_at holds (frame world time, latency s)."""
    if fault.fired_t is None or fault.cont_t is None:
        return None
    later = [stamp + lat for stamp, lat in latencies_at if stamp >= fault.cont_t]
    return round(min(later) - fault.fired_t, 3) if later else None


def run_pair(crew, scenario, fault: Fault, seed: int) -> dict:
    from services.referee import judge
    from services.referee.oracle import oracle_length

    engine = crew.engine
    fault.stack = crew.stack
    restarts_before = {n: c.restarts for n, c in crew.stack.supervisor.children.items()}
    engine.hooks = [fault]
    try:
        run = engine.run_trial(scenario, seed, 0, {})
    finally:
        engine.hooks = []
        fault.finish()
    names = crew.stack.names if fault.kind == "router-restart" else [fault.service]
    result = judge.trial_result(
        run.records, 0, seed, run.outcome, None, oracle_length(scenario), run.wall_s, run.error
    )
    result.update(run.extra)
    restarts = {
        n: c.restarts - restarts_before.get(n, 0)
        for n, c in crew.stack.supervisor.children.items()
        if c.restarts != restarts_before.get(n, 0)
    }
    return {
        "scenario": scenario.name,
        "seed": seed,
        "fault": fault.kind,
        "service": fault.service,
        "at_s": fault.at_s,
        "hold_s": fault.hold_s if fault.kind == "stop" else None,
        "fired_t": None if fault.fired_t is None else round(fault.fired_t, 3),
        "speed_at_fault_mps": None if fault.speed_mps is None else round(fault.speed_mps, 3),
        "rest_s": None if fault.rest_t is None else round(fault.rest_t - fault.fired_t, 3),
        "back_s": back_s(engine.alive_events, names, fault),
        "resume_s": resume_s(fault, engine.latencies_at),
        "outcome": run.outcome,
        "collisions": result["collisions"],
        "restarts": restarts,
        "notes": fault.notes,
        "control_path": fault.kind == "router-restart" or fault.service in drive_upstream(),
        "result": result,
    }


def drive_upstream(topology=None) -> set[str]:
    """The services whose outputs reach `cmd/drive` (the state machine and every service it
    reads, transitively): a fault in one of them must stop the base. The others (the
    preview) are side channels: the robot rightly keeps going without them."""
    topology = topology or load_topology()
    wanted, found = {"cmd/drive"}, set()
    while True:
        more = {
            s.name
            for s in topology.services.values()
            if s.name not in found and s.name != "referee" and wanted & set(s.outputs)
        }
        if not more:
            return found
        found |= more
        for name in more:
            wanted |= set(topology.services[name].inputs)


def settle(crew, scenario, timeout_s: float = 30.0) -> None:
    """Every service alive, and a drive command back from the chain, before the next pair."""
    from services.referee.local import wait_alive

    missing = wait_alive(crew.session, crew.stack.robot, crew.stack.names, timeout_s)
    if missing:
        raise RuntimeError(f"services did not come back: {', '.join(missing)}")
    crew.engine.wait_ready(scenario)


def summarize(pairs: list[dict]) -> dict:
    faulted = [p for p in pairs if p["fired_t"] is not None]
    rests = [p["rest_s"] for p in faulted]
    router = [p for p in faulted if p["fault"] == "router-restart"]
    control = [p for p in faulted if p.get("control_path", True)]
    return {
        "pairs": len(pairs),
        "faults_fired": len(faulted),
        "rest_within_limit": sum(r is not None and r <= REST_LIMIT_S for r in rests),
        "control_pairs": len(control),
        "control_rest_within_limit": sum(
            p["rest_s"] is not None and p["rest_s"] <= REST_LIMIT_S for p in control
        ),
        "rest_limit_s": REST_LIMIT_S,
        "max_rest_s": max((r for r in rests if r is not None), default=None),
        "never_rested": sum(r is None for r in rests),
        "success": sum(p["outcome"] == "success" for p in pairs),
        "success_rate": round(sum(p["outcome"] == "success" for p in pairs) / len(pairs), 3)
        if pairs
        else None,
        "collisions": sum(p["collisions"] for p in pairs),
        "max_back_s": max((p["back_s"] for p in faulted if p["back_s"] is not None), default=None),
        "router_resume_s": [p["resume_s"] for p in router],
    }


def add_parser(sub) -> None:
    p = sub.add_parser("chaos", help="inject a fault into a real-time trial and measure it")
    p.add_argument("scenario", help="scenario file")
    p.add_argument("--all", action="store_true", help="every service with every fault")
    p.add_argument("--fault", choices=FAULTS)
    p.add_argument("--service", help="the service to hurt (not for router-restart)")
    p.add_argument("--at", type=float, default=DEFAULT_AT_S, help="world time of the fault, s")
    p.add_argument(
        "--hold", type=float, default=DEFAULT_HOLD_S, help="stop: seconds before SIGCONT"
    )
    p.add_argument("--seed", type=int, help="trial seed (default: the scenario's)")
    p.add_argument("--json", metavar="OUT", help="write the JSON here too")
    p.add_argument("--robot", default="carmi")
    p.add_argument("--sched", metavar="POLICY", help="as carmi referee --realtime's --sched")
    p.set_defaults(func=chaos_command)


def plan(args, names: list[str]) -> list[tuple[str, str]]:
    """(fault, service) pairs to run."""
    if args.all:
        pairs = [(f, n) for n in names for f in ("kill", "stop")]
        return [*pairs, ("router-restart", "router")]
    if args.fault is None:
        raise ValueError("--fault is needed (or --all)")
    if args.fault == "router-restart":
        return [("router-restart", "router")]
    if args.service not in names:
        raise ValueError(f"--service must be one of {', '.join(names)}, not {args.service!r}")
    return [(args.fault, args.service)]


def chaos_command(args) -> int:
    from services.common.launch import sched_arg
    from services.ops import systemd
    from services.ops.stack import stack_services
    from services.referee.realtime import RealtimeCrew
    from services.referee.scenario import ScenarioError, load_scenario

    try:
        scenario = load_scenario(Path(args.scenario))
        names = stack_services(systemd.load_topology(), sources=False)  # what the stack runs
        pairs = plan(args, names)
        sched = sched_arg(args.sched) if args.sched else None
    except (ScenarioError, OSError, ValueError) as e:
        print(f"carmi chaos: {e}", file=sys.stderr)
        return 2
    seed = args.seed if args.seed is not None else scenario.seed
    crew = RealtimeCrew(args.robot, sched=sched)
    results = []
    try:
        for kind, service in pairs:
            settle(crew, scenario)
            fault = Fault(kind, service, args.at, args.hold)
            pair = run_pair(crew, scenario, fault, seed)
            results.append(pair)
            print(pair_line(pair), file=sys.stderr, flush=True)
    finally:
        crew.close()
    doc = results[0] if not args.all else {"pairs": results, "summary": summarize(results)}
    text = json.dumps(doc, indent=1)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(text + "\n")
    print(json.dumps(doc["summary"]) if args.all else text)
    return 0


def pair_line(p: dict) -> str:
    return (
        f"chaos {p['fault']} {p['service']} at {p['fired_t']} s"
        f" (speed {p['speed_at_fault_mps']} m/s): rest {p['rest_s']} s, back {p['back_s']} s,"
        f" resume {p['resume_s']} s, {p['outcome']}, {p['collisions']} collisions"
    )
