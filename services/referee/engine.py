"""The referee's lock-step driver: it plays the simulator's part for the services on the bus.

For each tick k it renders every sensor of the world, publishes them stamped k, waits until
the services' answers for k are back (drive and turntable commands, the state machine's
state, the verdict and the lock), records the tick for the judge, and only then steps the
world. Ticks count up over the whole run (never reused), so a late message of one trial can
never be mistaken for one of the next. Truth goes out under `referee/**` only.
"""

import logging
import math
import time
from dataclasses import dataclass, field

import msgpack
import numpy as np
import zenoh

from services.common.bus import key
from services.common.lockstep import TickAnswers, reset_services
from services.common.runtime import Outbox
from services.common.topology import SERVICE_ORDER, load_topology
from services.referee import judge, sensors
from services.referee.profile import load_profile
from services.referee.world import World

log = logging.getLogger("carmi.referee")
BODY_FIELDS = ("id", "pixel", "position", "chest_state")  # what the camera reports of a body
SENSOR_TOPICS = (
    "airmt/frame",
    "kinect/depth",
    "kinect/bodies",
    "ultrasonic/raw",
    "state/turntable",
    "state/odometry",
)


def still_walking(person, t: float) -> bool:
    """True while a person has not yet reached the end of its path (truth, for the judge)."""
    if not person.path:
        return False
    points = np.array([person.pose[:2], *person.path], dtype=float)
    length = float(np.hypot(*np.diff(points, axis=0).T).sum())
    return t < person.start_s + length / person.speed


def decision_arrays(verdict: dict) -> dict:
    """What the decider saw when a path decision was taken (for offline weight tuning)."""
    keep = ("depth", "perimeter", "target", "target_cell", "left", "right", "verdict")
    return {k: verdict[k] for k in keep}


BODY_SOURCES = ("referee", "depth")  # who publishes kinect/bodies (--bodies)
MATCH_M = 0.5  # a detected body names the person whose chest is nearest, within this


def services_for(bodies: str) -> tuple[str, ...]:
    """The services a run needs: the pipeline, and the people service with --bodies depth."""
    return SERVICE_ORDER if bodies == "referee" else ("people", *SERVICE_ORDER)


def person_near(position, chests: dict, limit_m: float = MATCH_M) -> str | None:
    """The person whose chest (camera frame) is nearest `position`, within `limit_m`."""
    best, best_d = None, limit_m
    for pid, chest in chests.items():
        d = math.dist(position, chest)
        if d <= best_d:
            best, best_d = pid, d
    return best


def sensor_stream(world, rng, bodies, stamp_ns: int, with_bodies: bool = True):
    """(topic, body) of every sensor at this instant, as the hardware would give them.

    The IR frame comes first: its chain (airmt, locker, decider, state machine) is the
    longest, so it runs on the services' cores while the depth image renders here.
    """
    yield "airmt/frame", {"image": sensors.render_ir(world, rng)}
    if with_bodies:  # else the people service finds them in the depth image (--bodies depth)
        yield (
            "kinect/bodies",
            {"bodies": [{k: b[k] for k in BODY_FIELDS} for b in bodies]},
        )
    ranges = sensors.render_ultrasonic(world, rng)
    yield (
        "ultrasonic/raw",
        {"ranges_mm": [int(r) for r in ranges], "board_ms": int(stamp_ns // 1_000_000)},
    )
    yield "state/turntable", {"angle": float(world.head), "rate": float(world.head_rate)}
    x, y, yaw, v, w = world.odometry()
    yield "state/odometry", {"x": x, "y": y, "yaw": yaw, "v": v, "w": w}
    yield "kinect/depth", {"image": sensors.render_depth(world, rng)}


class TrialError(RuntimeError):
    """A trial that could not run: the message names the service and why."""


@dataclass
class TrialRun:
    records: list[dict] = field(default_factory=list)
    outcome: str = "error"
    error: str | None = None
    wall_s: float = 0.0
    extra: dict = field(default_factory=dict)  # added to the trial's result (real time)


SERVICE_TIMEOUT_S = 10.0  # a service silent this long fails the trial


class Engine:
    """Drives trials against the services on `session` (in this process or others)."""

    def __init__(
        self,
        session: zenoh.Session,
        robot: str = "carmi",
        service_timeout_s: float = SERVICE_TIMEOUT_S,
        answers: tuple[str, ...] | None = None,
        bodies: str = "referee",
    ):
        self.session, self.robot = session, robot
        self.topology = load_topology()
        self.spec = self.topology.services["referee"]
        if bodies not in BODY_SOURCES:
            raise ValueError(f"bodies: {bodies!r}: expected one of {', '.join(BODY_SOURCES)}")
        # "depth": the people service detects the bodies from the depth image; the referee
        # publishes none, and names the locked body by the detector's bodies of the tick
        self.bodies = bodies
        judged = self.spec.inputs + (("kinect/bodies",) if bodies == "depth" else ())
        # a tick is answered when every one of these arrived: the judged keys by default
        self.answer_topics = tuple(answers or judged)
        self.services = services_for(bodies)
        self.timeout = service_timeout_s
        self.tick = 0
        outputs = [t for t in self.spec.outputs if t != "kinect/bodies" or bodies == "referee"]
        self._outbox = Outbox(session, robot, outputs, self.topology, "referee")
        self._truth = session.declare_publisher(key(robot, "referee/truth"))
        self._event = session.declare_publisher(key(robot, "referee/event"))
        # Only the judged keys are subscribed: who is late is asked of the services' status
        # when a tick is late, not watched on every tick (three deliveries per tick less).
        self._board = TickAnswers(
            session, robot, self.answer_topics, self.topology.schema_of, "referee"
        )

    @property
    def arrivals(self) -> dict[int, dict[str, int]]:
        """tick -> topic -> perf_counter_ns of each answer's arrival (the pipeline bench)."""
        return self._board.arrivals

    def wait_ready(self, scenario, attempts: int = 30, probe_timeout_s: float = 1.0) -> None:
        """Run probe ticks until one goes round the whole graph.

        Liveliness says a service is up, but in a mesh of processes the links between
        services come a moment later, and a tick published before them is lost. A tick
        only completes when every service got every input, so one completed probe tick
        proves every wire of the topology. Each failed probe is cleared by a reset.
        """
        profile = load_profile(scenario.robot_profile)
        for _ in range(attempts):
            self.reset_services(0, -1, {})
            world = World(scenario, profile, 0)
            tick = self.tick
            self.tick += 1
            tracker = sensors.BodyTracker(profile)
            self._publish_sensors(world, np.random.default_rng(0), tracker.frame(world), tick, 0)
            try:
                self.wait_answers(tick, probe_timeout_s)
                return
            except TrialError:
                continue
        raise TrialError(self._who_is_late(self.tick - 1))

    # ------------------------------------------------------------ receiving

    def wait_answers(self, tick: int, timeout: float | None = None) -> dict:
        answers = self._board.wait(tick, timeout or self.timeout)
        if answers is not None:
            return answers
        # asked outside the lock: the status replies may come on the threads that deliver
        # samples, which wait for it
        raise TrialError(self._who_is_late(tick))

    def _who_is_late(self, tick: int) -> str:
        """Name the first service, in pipeline order, whose output for `tick` never came:
        from each service's status (a service that does not answer it is the one)."""
        published = self._published_ticks()
        for name in self.services:
            if name not in published:
                return f"service {name} did not answer tick {tick} (nor its status)"
            for topic in self.topology.services[name].outputs:
                if max(published[name].get(topic, -1), self._board.seen.get(topic, -1)) < tick:
                    return (
                        f"service {name} did not answer tick {tick} ({topic})"
                        f" within {self.timeout:g} s"
                    )
        return f"the referee's inputs for tick {tick} did not all arrive within {self.timeout:g} s"

    def _published_ticks(self) -> dict[str, dict[str, int]]:
        """Service -> output topic -> newest tick it published, from the status queryables."""
        found = {}
        for reply in self.session.get(key(self.robot, "*/status"), timeout=2.0):
            if reply.ok is None:
                continue
            status = msgpack.unpackb(reply.ok.payload.to_bytes())
            found[status.get("service")] = status.get("published") or {}
        return found

    # ------------------------------------------------------------ trials

    def reset_services(self, seed: int, trial: int, overrides: dict) -> None:
        answered = reset_services(self.session, self.robot, seed, trial, overrides, self.timeout)
        missing = [n for n in self.services if n not in answered]
        if missing:
            raise TrialError(f"service {missing[0]} is not running (no reply to its reset)")

    def run_trial(
        self,
        scenario,
        seed: int,
        trial: int = 0,
        overrides: dict | None = None,
        profile: dict | None = None,
    ) -> TrialRun:
        """One trial to its outcome; a broken run ends as 'error' with the reason."""
        run, started = TrialRun(), time.perf_counter()
        try:
            self.reset_services(seed, trial, overrides or {})
            self._loop(scenario, profile or load_profile(scenario.robot_profile), seed, run)
        except TrialError as e:
            run.outcome, run.error = "error", str(e)
            log.error("referee: %s: trial %d: %s", scenario.name, trial, e)
        run.wall_s = time.perf_counter() - started
        run.extra = self.trial_figures(run)
        ended = {"scenario": scenario.name, "trial": trial, "seed": seed, "outcome": run.outcome}
        self.event({**ended, "error": run.error, "ticks": len(run.records)})
        return run

    def trial_figures(self, run: TrialRun) -> dict:
        """Figures an engine adds to each trial's result beyond the judge's (none in lock-step;
        the real-time engine adds its latency and frame counts)."""
        return {}

    def _loop(self, scenario, profile: dict, seed: int, run: TrialRun) -> None:
        world = World(scenario, profile, seed)
        rng = np.random.default_rng(seed)
        tracker = sensors.BodyTracker(profile)
        dt = profile["control"]["tick_s"]
        steps = int(round(scenario.time_limit_s / dt)) + 1
        for _ in range(steps):
            tick, stamp_ns = self.tick, int(round(world.t * 1e9))
            self.tick += 1
            bodies = tracker.frame(world)
            self._publish_sensors(world, rng, bodies, tick, stamp_ns)
            record = self._world_record(world, tracker, bodies)  # while the services work
            answers = self.wait_answers(tick)
            record.update(self._answers_record(answers, self._person_of(world, tracker, answers)))
            run.records.append(record)
            outcome = judge.trial_outcome(record, scenario.time_limit_s)
            if outcome:
                run.outcome = outcome
                return
            self.actuate(world, answers, dt)
        run.outcome = "timeout"

    def actuate(self, world, answers: dict, dt: float) -> None:
        """Step the world under this tick's commands (a board in the loop overrides this)."""
        drive, head = answers["cmd/drive"], answers["cmd/turntable"]
        world.step(drive["v"], drive["w"], head["angle"], head["rate"], dt)

    def sensor_stream(self, world, rng, bodies, stamp_ns: int):
        """(topic, body) of every sensor at this instant (see `sensor_stream`)."""
        return sensor_stream(world, rng, bodies, stamp_ns, with_bodies=self.bodies == "referee")

    def render_sensors(self, world, rng, bodies, stamp_ns: int) -> dict:
        """Every sensor message of this instant, by topic."""
        return dict(self.sensor_stream(world, rng, bodies, stamp_ns))

    def publish_frames(self, frames: dict, tick: int, stamp_ns: int) -> None:
        for topic in SENSOR_TOPICS:
            if topic in frames:  # kinect/bodies is not the referee's with --bodies depth
                self._put(topic, frames[topic], tick, stamp_ns)

    def publish_tick(self, frames: dict, stamp_ns: int) -> int:
        """Publish one instant's sensor frames under the next tick and return that tick.

        For tools that step a world of their own (calibration runs, the pipeline bench):
        with `wait_answers(tick)` it is one lock-step exchange, and the tick count stays the
        engine's, so a late answer of one run is never taken for the next.
        """
        tick = self.tick
        self.tick += 1
        self.publish_frames(frames, tick, stamp_ns)
        return tick

    def _publish_sensors(self, world, rng, bodies, tick: int, stamp_ns: int) -> None:
        for topic, body in self.sensor_stream(world, rng, bodies, stamp_ns):
            self._put(topic, body, tick, stamp_ns)
        truth = world.truth()
        truth["tick"] = tick
        self._truth.put(msgpack.packb(truth))

    def _put(self, topic: str, body: dict, tick: int, stamp_ns: int) -> None:
        self._outbox.put(topic, body, stamp_ns=stamp_ns, tick=tick)

    def _world_record(self, world, tracker, bodies) -> dict:
        """The truth half of a tick's record (judge.py documents every field)."""
        subject = world.scenario.subject
        people = {p.id: [x, y] for p, x, y, _ in world.persons_now()}
        eye = world.depth_camera_pose()[:3]
        chest = world.subject_chest()
        return {
            "t": round(world.t, 6),
            "robot": [world.x, world.y, world.yaw],
            "head": world.head,
            "subject": people[subject.id],
            "people": people,
            "subject_visible": any(tracker.person_of(b["id"]) == subject.id for b in bodies),
            "collision": world.collisions(),
            "clearance_m": world.clearance(),
            "range_m": float(np.hypot(chest[0] - eye[0], chest[1] - eye[1])),
            "line_of_sight": world.line_of_sight(eye, chest, ignore=(subject.id,)),
            "subject_moving": still_walking(subject, world.t),
        }

    def _person_of(self, world, tracker, answers: dict):
        """Who a body id of this tick's kinect/bodies is: the referee's tracker's truth, or
        with --bodies depth the person nearest the detector's body (within MATCH_M)."""
        subject = world.scenario.subject.id
        if self.bodies == "referee":
            return lambda body_id: tracker.person_of(body_id) == subject
        chests = {p.id: world.depth_frame_of(world.chest_of(p)) for p in world.scenario.persons}
        found = {b["id"]: b["position"] for b in answers["kinect/bodies"]["bodies"]}
        return lambda body_id: body_id in found and person_near(found[body_id], chests) == subject

    def _answers_record(self, answers: dict, is_subject) -> dict:
        """The services' half of a tick's record (`is_subject`: body id -> is she)."""
        state, verdict, lock = (
            answers["statemachine/state"],
            answers["decider/verdict"],
            answers["locker/subject"],
        )
        locked = lock["id"] if lock["locked"] else None
        return {
            "head_state": state["head"],
            "base_state": state["base"],
            "L": verdict["left"],
            "R": verdict["right"],
            "verdict": verdict["verdict"],
            "decision": state["decision"],
            "decision_arrays": decision_arrays(verdict) if state["decision"] else None,
            "locked_is_subject": None if locked is None else is_subject(locked),
            "cmd": [answers["cmd/drive"]["v"], answers["cmd/drive"]["w"]],
        }

    def event(self, body: dict) -> None:
        """A trial event on `referee/event` (MessagePack), for monitors and tests."""
        self._event.put(msgpack.packb(body))

    def close(self) -> None:
        self._board.close()
        for entity in (self._truth, self._event):
            entity.undeclare()
        self._outbox.close()
