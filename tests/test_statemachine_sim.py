"""The state machine in a tiny kinematic world: a disc robot, box obstacles, one subject.

The world here is a test double, not the referee: ultrasonic ranges by ray casting
against boxes (three rays per 15 deg cone), the subject's bearing and range by plain
trigonometry, line of sight by segment-box tests, the head by a rate-limited servo, the
base by Euler steps of the unicycle. Odometry is exact. The decider is a stand-in that
says a fixed side, so these tests exercise the state machine alone.
"""

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from services.statemachine.logic import Logic
from tests.grids import UNKNOWN, uniform_grid

RADIUS = 0.25  # m, robot disc
SUBJECT_RADIUS = 0.15  # m
SONAR_MAX = 4.0  # m
CONE = math.radians(15.0)
HEAD_LIMIT = math.radians(170.0)
HEAD_RATE = math.radians(120.0)
CAMERA_HALF_FOV = math.radians(35.0)
DT = 0.1


UNKNOWN_GRID = uniform_grid(UNKNOWN, size_m=20.0)  # nothing mapped: the ring alone


def ray_box(ox, oy, dx, dy, box) -> float:
    """Distance along a unit ray to an axis-aligned box (cx, cy, hx, hy); inf if missed."""
    cx, cy, hx, hy = box
    t0, t1 = -math.inf, math.inf
    for o, d, lo, hi in ((ox, dx, cx - hx, cx + hx), (oy, dy, cy - hy, cy + hy)):
        if abs(d) < 1e-12:
            if not lo <= o <= hi:
                return math.inf
            continue
        a, b = (lo - o) / d, (hi - o) / d
        t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
    if t0 > t1 or t1 < 0:
        return math.inf
    return max(t0, 0.0)


def ray_circle(ox, oy, dx, dy, cx, cy, r) -> float:
    fx, fy = ox - cx, oy - cy
    b = fx * dx + fy * dy
    c = fx * fx + fy * fy - r * r
    disc = b * b - c
    if disc < 0:
        return math.inf
    t = -b - math.sqrt(disc)
    return t if t >= 0 else math.inf


def point_box_distance(px, py, box) -> float:
    cx, cy, hx, hy = box
    qx, qy = max(abs(px - cx) - hx, 0.0), max(abs(py - cy) - hy, 0.0)
    return math.hypot(qx, qy)


def room_walls(w, h, t=0.1):
    """A room [0, w] x [0, h] as four thin boxes."""
    return [
        (w / 2, -t, w / 2 + t, t),
        (w / 2, h + t, w / 2 + t, t),
        (-t, h / 2, t, h / 2 + t),
        (w + t, h / 2, t, h / 2 + t),
    ]


@dataclass
class World:
    boxes: list
    subject: list  # [x, y]
    pose: list = field(default_factory=lambda: [1.0, 3.0, 0.0])
    head: float = 0.0
    verdict: str = "left"
    subject_path: list = field(default_factory=list)  # waypoints she walks to
    subject_speed: float = 0.0
    low: list = field(default_factory=list)  # boxes below the camera: sonar only, no occlusion
    hide: tuple = (0.0, 0.0)  # s, [from, to): the locker reports nothing (she is hidden)
    t: float = 0.0

    def sonar(self):
        x, y, yaw = self.pose
        out = []
        for i in range(8):
            a = yaw + i * math.pi / 4
            ox, oy = x + RADIUS * math.cos(a), y + RADIUS * math.sin(a)
            best = math.inf
            for da in (-CONE / 2, 0.0, CONE / 2):
                dx, dy = math.cos(a + da), math.sin(a + da)
                hits = [ray_box(ox, oy, dx, dy, b) for b in self.boxes + self.low]
                hits.append(ray_circle(ox, oy, dx, dy, *self.subject, SUBJECT_RADIUS))
                best = min(best, *hits)
            out.append(best if best <= SONAR_MAX else math.nan)
        return np.array(out)

    def sight(self) -> bool:
        x, y, _ = self.pose
        dx, dy = self.subject[0] - x, self.subject[1] - y
        d = math.hypot(dx, dy)
        return all(ray_box(x, y, dx / d, dy / d, b) >= d for b in self.boxes)

    def inputs(self):
        x, y, yaw = self.pose
        dx, dy = self.subject[0] - x, self.subject[1] - y
        bearing = math.remainder(math.atan2(dy, dx) - yaw - self.head, math.tau)
        hidden = self.hide[0] <= self.t < self.hide[1]
        visible = self.sight() and abs(bearing) <= CAMERA_HALF_FOV and not hidden
        subject = {
            "locked": visible,
            "bearing": bearing if visible else None,
            "range_m": math.hypot(dx, dy) if visible else None,
        }
        left, right = (-100.0, -120.0) if self.verdict == "left" else (-120.0, -100.0)
        return {
            "locker/subject": subject,
            "decider/verdict": {"left": left, "right": right, "verdict": self.verdict},
            "ultrasonic/ranges": {
                "ranges_m": self.sonar(),
                "bearings": np.arange(8) * (np.pi / 4),
            },
            "state/turntable": {"angle": self.head, "rate": 0.0},
            "state/odometry": {"x": x, "y": y, "yaw": yaw, "v": 0.0, "w": 0.0},
            "mapper/grid": UNKNOWN_GRID,  # nothing mapped: the ring alone, as the paper's robot
        }

    def clearance(self) -> float:
        x, y, _ = self.pose
        d = [point_box_distance(x, y, b) for b in self.boxes + self.low]
        d.append(math.dist((x, y), self.subject) - SUBJECT_RADIUS)
        return min(d) - RADIUS

    def step(self, out):
        v, w = out["cmd/drive"]["v"], out["cmd/drive"]["w"]
        v, w = float(np.clip(v, -0.5, 0.5)), float(np.clip(w, -1.5, 1.5))
        x, y, yaw = self.pose
        self.pose = [x + v * DT * math.cos(yaw), y + v * DT * math.sin(yaw), yaw + w * DT]
        target = float(np.clip(out["cmd/turntable"]["angle"], -HEAD_LIMIT, HEAD_LIMIT))
        rate = min(out["cmd/turntable"]["rate"], HEAD_RATE)
        self.head += float(np.clip(target - self.head, -rate * DT, rate * DT))
        self.walk_subject()
        self.t += DT

    def walk_subject(self):
        if not self.subject_path:
            return
        goal = self.subject_path[0]
        d = math.dist(goal, self.subject)
        s = self.subject_speed * DT
        if d <= s:
            self.subject = list(goal)
            self.subject_path.pop(0)
        else:
            self.subject = [self.subject[i] + s * (goal[i] - self.subject[i]) / d for i in range(2)]


@dataclass
class Run:
    states: list = field(default_factory=list)  # base state per tick
    decisions: list = field(default_factory=list)
    track: list = field(default_factory=list)  # robot (x, y) per tick
    safety: list = field(default_factory=list)
    least: float = math.inf  # least clearance, m
    success: bool = False


def run(world: World, logic: Logic, ticks: int) -> Run:
    """Closed loop until success (idle, in the zone, line of sight) or `ticks` ticks."""
    r = Run()
    for k in range(ticks):
        out = logic.step(world.inputs(), k * DT)
        state = out["statemachine/state"]
        r.states.append(state["base"])
        r.safety.append(state["safety"])
        if state["decision"]:
            r.decisions.append(state["decision"])
        world.step(out)
        r.track.append(tuple(world.pose[:2]))
        r.least = min(r.least, world.clearance())
        arrived = state["base"] == "idle" and world.sight() and 2.0 <= subject_range(world) <= 3.0
        if arrived and not world.subject_path:  # success counts once she stands still
            r.success = True
            break
    return r


def subject_range(world: World) -> float:
    return math.dist(world.pose[:2], world.subject)


def collapse(seq):
    """Consecutive repeats removed: the path through the states."""
    return [s for i, s in enumerate(seq) if i == 0 or s != seq[i - 1]]


def test_empty_room_approach_then_idle():
    world = World(boxes=room_walls(9, 6), subject=[7.0, 3.0])
    r = run(world, Logic(), 400)
    assert r.success and collapse(r.states) == ["approach", "idle"]
    assert r.decisions == [] and r.least > 0.0
    # straight at her: 6 m start, stops inside the inner zone (2.2-2.8 m) on the line y = 3
    assert 2.2 <= subject_range(world) <= 2.8
    assert max(abs(y - 3.0) for _, y in r.track) < 1e-9


def test_subject_off_axis_is_aligned_first():
    world = World(boxes=room_walls(9, 6), subject=[5.5, 5.0], pose=[1.0, 1.0, -1.0])
    r = run(world, Logic(), 400)
    assert r.success and r.least > 0.0
    bearing = math.atan2(world.subject[1] - world.pose[1], world.subject[0] - world.pose[0])
    assert abs(math.remainder(bearing - world.pose[2], math.tau)) < math.radians(10)


@pytest.mark.parametrize("side", ["left", "right"])
def test_one_box_pathfinding_maneuver_then_idle(side):
    box = (3.5, 3.0, 0.4, 0.4)
    world = World(boxes=room_walls(9, 6), low=[box], subject=[7.5, 3.0], verdict=side)
    r = run(world, Logic(), 1500)
    path = collapse(r.states)
    assert path[:4] == ["approach", "pathfinding", "maneuver", "approach"]
    assert r.success and r.least > 0.0
    assert r.decisions[0]["verdict"] == side and r.decisions[0]["decider"] == side
    # passing the box (x within its extent) on the chosen side of its centre line y = 3
    beside = [y - 3.0 for x, y in r.track if abs(x - 3.5) <= 0.4]
    assert beside and all((d > 0.4) if side == "left" else (d < -0.4) for d in beside)


def test_subject_hidden_during_the_maneuver_is_kept_by_dead_reckoning():
    # the locker reports nothing from 5 s to 10 s: 5 s is under lost_s = 6 s, so the head
    # stays locked and the maneuver goes on by dead reckoning of where she was
    box = (3.5, 3.0, 0.4, 0.4)
    world = World(boxes=room_walls(9, 6), low=[box], subject=[7.5, 3.0], hide=(5.0, 10.0))
    logic = Logic()
    heads = []
    r = Run()
    for k in range(1500):
        out = logic.step(world.inputs(), k * DT)
        heads.append(out["statemachine/state"]["head"])
        r.states.append(out["statemachine/state"]["base"])
        world.step(out)
        r.least = min(r.least, world.clearance())
        if r.states[-1] == "idle" and 2.0 <= subject_range(world) <= 3.0:
            break
    assert r.states[-1] == "idle" and r.least > 0.0
    assert "maneuver" in r.states[50:100]  # it was going round the box while she was hidden
    assert set(heads) == {"locked"}


def test_subject_hidden_too_long_means_scan_and_halt():
    world = World(boxes=room_walls(9, 6), subject=[7.5, 3.0], hide=(2.0, 20.0))
    logic = Logic()
    seq, v = [], 0.0
    slowing = logic.p["limit_accel_mps2"] * DT  # a halt brakes at the base's own limit
    for k in range(120):
        out = logic.step(world.inputs(), k * DT)
        seq.append((out["statemachine/state"]["head"], out["statemachine/state"]["base"]))
        if seq[-1][1] == "halted":
            assert out["cmd/drive"]["v"] == pytest.approx(max(0.0, v - slowing), abs=1e-12)
        v = out["cmd/drive"]["v"]
        world.step(out)
    # hidden at t = 2.0 s (tick 20): still locked through 2.0 + lost_s = 8.0 s, then scan
    assert seq[79] == ("locked", "approach") and seq[81] == ("scan", "halted")


def test_walking_subject_is_followed():
    world = World(
        boxes=room_walls(10, 7),
        subject=[4.0, 3.5],
        pose=[1.0, 3.5, 0.0],
        subject_path=[[8.5, 3.5], [8.5, 6.0]],
        subject_speed=0.3,
    )
    r = run(world, Logic(), 1200)
    assert r.success and r.least > 0.0
    assert world.pose[0] > 5.0  # it moved on after her first 4 m


def test_u_trap_is_escaped_by_the_waypoint():
    # the referee's local-minimum scenario (paper Figure 17): a U opening toward the robot
    trap = [(3.0, 3.5, 0.1, 1.2), (2.3, 4.6, 0.8, 0.1), (2.3, 2.4, 0.8, 0.1)]
    world = World(boxes=room_walls(9, 7), low=trap, subject=[7.0, 3.5], pose=[1.0, 3.5, 0.0])
    logic = Logic()
    whys = []
    r = Run()
    for k in range(3000):
        out = logic.step(world.inputs(), k * DT)
        state = out["statemachine/state"]
        r.states.append(state["base"])
        whys += [tr["reason"].split(":")[0] for tr in state["transitions"] if tr["loop"] == "base"]
        if state["decision"]:
            r.decisions.append(state["decision"])
        world.step(out)
        r.least = min(r.least, world.clearance())
        if state["base"] == "idle" and 2.0 <= subject_range(world) <= 3.0:
            break
    assert r.states[-1] == "idle" and r.least > 0.0
    # first abort, second abort, back at the waypoint: in that order
    order = [whys.index(g) for g in ("abort_needed", "escape_due", "back_at_waypoint")]
    assert order == sorted(order)
    escape = [d for d in r.decisions if d["why"] == "escape"]
    assert len(escape) == 1 and escape[0]["verdict"] == "right"  # the other side from left
    assert world.pose[0] > 3.1  # past the U's back
