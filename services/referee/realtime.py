"""The referee's real-time loop: the world runs on the wall clock, the services free-running.

Lock-step (engine.py) waits for every answer of a tick before the world moves: a run is
the same whatever the machine does, and it goes as fast as the services can. Here, as on
the robot, nothing waits: each sensor is published at its own rate from the robot profile
(depth and bodies at [depth] rate_hz, IR at [ir] rate_hz, the ring every [ultrasonic]
cycle_ms, head and odometry every [board] state_ms), stamped with the world time of the
instant it shows; the world moves under the newest drive and head commands it received,
and stops the base as the board does when no drive came for [board] deadman_ms (the
wheels at duty 0 brake at [drive] stop_decel_mps2, as they do for a DRIVE of 0, 0).

The judge's records are taken at each depth frame, with the newest state, verdict and
lock; a path decision is kept until the next record, so none is lost or counted twice.
Each trial also gets:
- `latency_ms` {"p50", "p99"}: from an IR frame's stamp to the arrival of the drive command
  computed from it (real-time outputs carry their triggering input's stamp, and the
  state machine's chain starts at the IR frame: airmt, locker, statemachine);
- `stale_stops`: times the deadman stopped the base (a drive command, then none for
  deadman_ms);
- `late_frames`: sensor frames published more than one period after they were due.
"""

from __future__ import annotations

import logging
import math
import sys
import threading
import time
from dataclasses import dataclass

import msgpack
import numpy as np
import zenoh

from services.common import codec
from services.common.bus import key
from services.common.heap import settle_heap
from services.referee import judge, sensors
from services.referee.engine import (
    BODY_FIELDS,
    Engine,
    TrialError,
    TrialRun,
    decision_arrays,
)
from services.referee.profile import load_profile
from services.referee.world import World, limit_rate

log = logging.getLogger("carmi.referee")
REST_MPS = 0.01  # the base is at rest below this speed (chaos)
MAX_STEP_S = 0.01  # the world never moves more than this in one step
SWITCH_INTERVAL_S = 0.001  # the GIL handed over this often: a sample's callback waits less


@dataclass
class SensorClock:
    """One sensor's schedule: due times every period, counted late when a period behind."""

    name: str
    period_s: float
    due_s: float = 0.0
    late: int = 0

    def fired(self, published_s: float) -> None:
        """The frame due at due_s went out at published_s: count it, schedule the next."""
        if published_s - self.due_s > self.period_s:
            self.late += 1
        self.due_s += self.period_s
        if self.due_s < published_s - self.period_s:  # far behind: the missed slots are gone
            missed = math.ceil((published_s - self.period_s - self.due_s) / self.period_s)
            self.late += missed
            self.due_s += missed * self.period_s


def sensor_clocks(profile: dict) -> list[SensorClock]:
    """The real-time sensors in the order a simultaneous set goes out (IR first: its chain
    to the drive command is the longest, as in lock-step)."""
    return [
        SensorClock("ir", 1.0 / profile["ir"]["rate_hz"]),
        SensorClock("depth", 1.0 / profile["depth"]["rate_hz"]),
        SensorClock("ring", profile["ultrasonic"]["cycle_ms"] / 1000.0),
        SensorClock("board", profile["board"]["state_ms"] / 1000.0),
    ]


def percentile_ms(values_s: list[float], q: float) -> float | None:
    return judge.rounded(float(np.percentile(values_s, q)) * 1000.0) if values_s else None


def brake(world: World, dt: float) -> None:
    """Both wheels at duty 0: the base slows at the braking rates (then world.step's ramp
    adds its own max_accel, so the braking share here is the difference)."""
    dr = world.profile["drive"]
    extra_v = max(dr["stop_decel_mps2"] - dr["max_accel_mps2"], 0.0)
    extra_w = max(dr["stop_turn_decel_radps2"] - dr["max_turn_accel_radps2"], 0.0)
    world.v = limit_rate(world.v, 0.0, extra_v * dt)
    world.w = limit_rate(world.w, 0.0, extra_w * dt)


class Command:
    """The newest drive or head command and when it arrived (monotonic s)."""

    def __init__(self, body: dict | None = None, arrived: float = -math.inf):
        self.body, self.arrived = body, arrived


class RealtimeEngine(Engine):
    """Drives trials on the wall clock against free-running services (module doc)."""

    def __init__(self, session, robot: str = "carmi", service_timeout_s: float = 10.0):
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        self._open = False
        self._t0 = 0.0
        self._newest: dict[str, dict] = {}
        self._drive, self._head = Command(), Command()
        self._decisions: list[dict] = []
        self._frame_stamps: set[int] = set()
        self._latencies: list[float] = []
        self.latencies_at: list[tuple[float, float]] = []  # (frame world time, latency s)
        self._command_arrivals: list[float] = []  # monotonic s of each cmd/drive of the trial
        self.alive_events: list[tuple[float, str, bool]] = []  # (monotonic, service, alive)
        self.hooks: list = []  # f(engine, world) after each world step (chaos)
        self._cond = threading.Condition()
        super().__init__(session, robot, service_timeout_s)
        # the newest of each answer, not a tick's set: its own subscribers, not the lock-step
        # engine's per-tick board
        self._board.close()
        self._answer_subs = [
            session.declare_subscriber(key(robot, t), self._receiver(t)) for t in self.answer_topics
        ]
        self._alive_sub = session.liveliness().declare_subscriber(
            key(robot, "*/alive"), self._on_alive, history=True
        )

    # ------------------------------------------------------------ receiving

    def _receiver(self, topic: str):
        schema = self.topology.schema_of(topic)

        def on_sample(sample):
            arrived = time.monotonic()
            try:
                msg = codec.decode(sample.payload.to_bytes(), schema)
            except codec.MessageError as e:
                log.warning("referee: dropped %s: field %s: %s", topic, e.field, e.reason)
                return
            with self._cond:
                if self._open:
                    self._take(topic, msg, arrived)
                    self._cond.notify_all()

        return on_sample

    def _take(self, topic: str, msg: dict, arrived: float) -> None:
        self._newest[topic] = msg
        if msg["header"]["stamp_ns"] > (arrived - self._t0) * 1e9:
            return  # stamped after now: an answer to the trial before this one
        if topic == "cmd/drive":
            self._drive = Command(msg, arrived)
            self._command_arrivals.append(arrived)
            stamp = msg["header"]["stamp_ns"]
            if stamp in self._frame_stamps:  # the first command of that frame only
                self._frame_stamps.discard(stamp)
                latency = arrived - self._t0 - stamp / 1e9
                self._latencies.append(latency)
                self.latencies_at.append((stamp / 1e9, latency))
        elif topic == "cmd/turntable":
            self._head = Command(msg, arrived)
        elif topic == "statemachine/state" and msg.get("decision"):
            self._decisions.append(msg["decision"])

    def _on_alive(self, sample) -> None:
        name = str(sample.key_expr).split("/")[-2]
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._cond:
            self.alive_events.append((time.monotonic(), name, alive))

    # ------------------------------------------------------------ trials

    def wait_ready(self, scenario, attempts: int = 30, probe_timeout_s: float = 2.0) -> None:
        """Frames of the scenario's start until a drive command computed from one comes back:
        every link of the chain is up (liveliness alone comes before the routes)."""
        profile = load_profile(scenario.robot_profile)
        for _ in range(attempts):
            self.reset_services(0, -1, {})
            run = TrialRun()
            self._loop(scenario, profile, 0, run, until=lambda: self._latencies, max_s=2.0)
            if self._latencies:
                return
        raise TrialError("no drive command came back from the services' chain")

    def trial_figures(self, run: TrialRun) -> dict:
        return {
            "latency_ms": {
                "p50": percentile_ms(self._latencies, 50),
                "p99": percentile_ms(self._latencies, 99),
            },
            "stale_stops": self.stale_stops,
            "late_frames": sum(c.late for c in self.clocks),
        }

    def _begin(self, profile: dict) -> None:
        settle_heap()
        with self._cond:
            self._newest.clear()
            self._decisions.clear()
            self._frame_stamps.clear()
            self._latencies.clear()
            self.latencies_at = []
            self._command_arrivals.clear()
            self._drive, self._head = Command(), Command()
            self._t0 = time.monotonic()
            self._open = True
        self.clocks = sensor_clocks(profile)
        self.stale_stops = 0
        self.deadman_s = profile["board"]["deadman_ms"] / 1000.0

    def _end(self) -> None:
        with self._cond:
            self._open = False

    def now(self) -> float:
        """World time: wall seconds since the trial began."""
        return time.monotonic() - self._t0

    def _loop(self, scenario, profile, seed, run, until=None, max_s=None) -> None:
        world = World(scenario, profile, seed)
        rng = np.random.default_rng(seed)
        tracker = sensors.BodyTracker(profile)
        limit_s = scenario.time_limit_s if max_s is None else max_s
        self.world = world
        self._begin(profile)
        in_force = (Command(), Command())
        stale = True  # the board holds the motors off until the first DRIVE
        try:
            while True:
                stale = self._advance(world, in_force, stale)
                with self._cond:
                    in_force = (self._drive, self._head)
                for clock in self.clocks:
                    if clock.due_s <= world.t:
                        outcome = self._fire(clock, world, rng, tracker, run, limit_s)
                        if outcome:
                            run.outcome = outcome
                            return
                if until is not None and until():
                    return
                self._check_alive(world.t)
                self._wait_next(in_force[0])
        finally:
            self._end()

    def _advance(self, world: World, in_force: tuple, stale: bool) -> bool:
        """Move the world to now under the commands in force; the deadman splits the step."""
        drive, head = in_force
        target = self.now()
        while world.t < target - 1e-9:
            deadline = drive.arrived - self._t0 + self.deadman_s
            end = min(target, world.t + MAX_STEP_S)
            if world.t < deadline < end:
                end = deadline
            now_stale = drive.body is None or world.t >= deadline - 1e-9
            if now_stale and not stale and drive.body is not None:
                self.stale_stops += 1
            stale = now_stale
            self._step(world, None if stale else drive.body, head.body, end - world.t)
            for hook in self.hooks:
                hook(self, world)
        return stale

    @staticmethod
    def _step(world: World, drive: dict | None, head: dict | None, dt: float) -> None:
        v, w = (drive["v"], drive["w"]) if drive is not None else (0.0, 0.0)
        if v == 0.0 and w == 0.0:
            brake(world, dt)
        angle, rate = (head["angle"], head["rate"]) if head is not None else (world.head, 0.0)
        world.step(v, w, angle, rate, dt)

    def _wait_next(self, drive: Command) -> None:
        """Sleep until a sensor is due, the deadman trips, or a command arrives."""
        wake = min(c.due_s for c in self.clocks)
        deadline = drive.arrived - self._t0 + self.deadman_s
        if deadline > self.now():
            wake = min(wake, deadline)
        with self._cond:
            left = wake - self.now()
            if left > 0 and self._drive is drive:
                self._cond.wait(left)

    def _check_alive(self, t: float) -> None:
        """A trial whose state machine has said nothing for the service timeout has failed."""
        last = self._command_arrivals[-1] - self._t0 if self._command_arrivals else 0.0
        if t - last > self.timeout:
            raise TrialError(f"no drive command for {self.timeout:g} s (statemachine's chain)")

    # ------------------------------------------------------------ sensors and records

    def _fire(self, clock, world, rng, tracker, run, limit_s) -> str | None:
        stamp_ns = int(round(world.t * 1e9))
        outcome = None
        if clock.name == "ir":
            with self._cond:
                self._frame_stamps.add(stamp_ns)
            self._put("airmt/frame", {"image": sensors.render_ir(world, rng)}, -1, stamp_ns)
        elif clock.name == "depth":
            bodies = tracker.frame(world)
            bodies_msg = {"bodies": [{k: b[k] for k in BODY_FIELDS} for b in bodies]}
            self._put("kinect/bodies", bodies_msg, -1, stamp_ns)
            self._put("kinect/depth", {"image": sensors.render_depth(world, rng)}, -1, stamp_ns)
            record = self._record(world, tracker, bodies)
            run.records.append(record)
            truth = world.truth()
            truth["tick"] = len(run.records)
            self._truth.put(msgpack.packb(truth))
            outcome = judge.trial_outcome(record, limit_s)
        elif clock.name == "ring":
            ranges = sensors.render_ultrasonic(world, rng)
            body = {"ranges_mm": [int(r) for r in ranges], "board_ms": int(stamp_ns // 1_000_000)}
            self._put("ultrasonic/raw", body, -1, stamp_ns)
        else:
            turntable = {"angle": float(world.head), "rate": float(world.head_rate)}
            self._put("state/turntable", turntable, -1, stamp_ns)
            x, y, yaw, v, w = world.odometry()
            self._put("state/odometry", {"x": x, "y": y, "yaw": yaw, "v": v, "w": w}, -1, stamp_ns)
        clock.fired(self.now())
        return outcome

    def _record(self, world, tracker, bodies) -> dict:
        record = self._world_record(world, tracker, bodies)
        with self._cond:
            answers = dict(self._newest)
            decision = self._decisions.pop(0) if self._decisions else None
        record.update(self._rt_answers(answers, decision, tracker, world.scenario.subject.id))
        return record

    def _rt_answers(self, answers: dict, decision, tracker, subject_id: str) -> dict:
        """The services' half of a record from the newest messages (None where none came)."""
        state = answers.get("statemachine/state") or {}
        verdict = answers.get("decider/verdict")
        lock = answers.get("locker/subject")
        drive = answers.get("cmd/drive")
        locked = lock["id"] if lock and lock["locked"] else None
        return {
            "head_state": state.get("head"),
            "base_state": state.get("base"),
            "L": verdict["left"] if verdict else None,
            "R": verdict["right"] if verdict else None,
            "verdict": verdict["verdict"] if verdict else None,
            "decision": decision,
            "decision_arrays": decision_arrays(verdict) if decision and verdict else None,
            "locked_is_subject": None
            if locked is None
            else tracker.person_of(locked) == subject_id,
            "cmd": [drive["v"], drive["w"]] if drive else [0.0, 0.0],
        }

    def close(self) -> None:
        self._alive_sub.undeclare()
        for sub in self._answer_subs:
            sub.undeclare()
        self._answer_subs = []
        super().close()


# ---------------------------------------------------------------- the stack around it


class RealtimeCrew:
    """The robot's stack (router and services, supervised) and an engine on it."""

    def __init__(self, robot: str = "carmi", timeout_s: float = 10.0, log_level=None, sched=None):
        from services.common import bus
        from services.common.sched import apply_sched
        from services.ops.stack import RobotStack, unit_sched
        from services.referee.local import wait_alive

        # The world plays the robot's hardware: it runs under the services' default tier
        # (fifo:10, the depth camera's), so the machine's other load does not slow its clock
        # more than theirs. An explicit `sched` is for the world and every process alike;
        # None leaves each service its unit's tier.
        apply_sched(unit_sched() if sched is None else sched)
        self.stack = RobotStack(robot, log_level=log_level, sched=sched)
        self.codes: dict[str, int] = {}
        try:
            self.session = bus.open_session(self.stack.session_config("services"))
            missing = wait_alive(self.session, robot, self.stack.names)
            if missing:
                raise TrialError(f"services did not come up: {', '.join(missing)}")
            self.engine = RealtimeEngine(self.session, robot, timeout_s)
        except Exception:
            self.codes = self.stack.close()
            raise

    def close(self) -> dict[str, int]:
        self.engine.close()
        self.session.close()
        self.codes = self.stack.close()
        return self.codes
