"""The simulated world: plane geometry, the robot's body and head, the people walking.

Frames: world x, y on the floor, z up, yaw counter-clockwise from +x (REP 103). The robot
body frame has x forward, y left; the head (turntable carrying both cameras) turns about
the body's vertical axis, + left. The odometry frame is the robot's start pose.

Geometry functions are numpy-vectorised: a ray function takes an origin ``o`` (2,) or one
per ray (M, 2), ray directions ``d`` (M, 2) (not necessarily unit: ``t`` is in units of
``|d|``) and K shapes, and returns (M, K) arrays with ``inf`` for a miss.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from services.common import optics

if TYPE_CHECKING:
    from services.referee.scenario import Person, Scenario

# ---------------------------------------------------------------- plane geometry


def polygon_signed_area(poly) -> float:
    """Shoelace area of a closed polygon (m^2): positive when counter-clockwise."""
    p = np.asarray(poly, dtype=float)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _orient(p, q, r) -> float:
    return float((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))


def _on_segment(p, q, r) -> bool:
    """r collinear with p-q lies within its bounding box."""
    return min(p[0], q[0]) <= r[0] <= max(p[0], q[0]) and min(p[1], q[1]) <= r[1] <= max(p[1], q[1])


def segments_intersect(p1, p2, q1, q2) -> bool:
    """Closed segments p1-p2 and q1-q2 share at least one point (touching counts)."""
    d1, d2 = _orient(q1, q2, p1), _orient(q1, q2, p2)
    d3, d4 = _orient(p1, p2, q1), _orient(p1, p2, q2)
    if ((d1 > 0 > d2) or (d1 < 0 < d2)) and ((d3 > 0 > d4) or (d3 < 0 < d4)):
        return True
    return (
        (d1 == 0 and _on_segment(q1, q2, p1))
        or (d2 == 0 and _on_segment(q1, q2, p2))
        or (d3 == 0 and _on_segment(p1, p2, q1))
        or (d4 == 0 and _on_segment(p1, p2, q2))
    )


def polygon_is_simple(poly) -> bool:
    """No edge meets another except neighbours at their shared corner; no repeated corner."""
    p = [tuple(map(float, v)) for v in poly]
    n = len(p)
    if n < 3 or len(set(p)) != n:
        return False
    for i in range(n):
        a, b, c = p[i - 1], p[i], p[(i + 1) % n]
        # neighbours folding back on each other overlap along a line
        folds = (
            _orient(a, b, c) == 0
            and (b[0] - a[0]) * (c[0] - b[0]) + (b[1] - a[1]) * (c[1] - b[1]) < 0
        )
        if folds:
            return False
    for i in range(n):
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue
            if segments_intersect(p[i], p[(i + 1) % n], p[j], p[(j + 1) % n]):
                return False
    return True


def point_in_polygon(points, poly) -> np.ndarray:
    """Crossing-number test: bool (N,) for points (N, 2) strictly or loosely inside."""
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    p = np.asarray(poly, dtype=float)
    a, b = p, np.roll(p, -1, axis=0)
    px, py = pts[:, None, 0], pts[:, None, 1]
    straddle = (a[None, :, 1] > py) != (b[None, :, 1] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = a[None, :, 0] + (py - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / (
            b[None, :, 1] - a[None, :, 1]
        )
    crossings = np.sum(straddle & (px < x_cross), axis=1)
    return crossings % 2 == 1


def point_segment_distance(points, a, b) -> np.ndarray:
    """Distance (N, E) from points (N, 2) to segments a-b, each (E, 2)."""
    pts = np.atleast_2d(np.asarray(points, dtype=float))[:, None, :]
    a = np.atleast_2d(np.asarray(a, dtype=float))[None, :, :]
    b = np.atleast_2d(np.asarray(b, dtype=float))[None, :, :]
    e = b - a
    ee = np.sum(e * e, axis=-1)
    s = np.clip(np.sum((pts - a) * e, axis=-1) / np.where(ee > 0, ee, 1.0), 0.0, 1.0)
    closest = a + s[..., None] * e
    return np.linalg.norm(pts - closest, axis=-1)


def polygon_edges(poly) -> tuple[np.ndarray, np.ndarray]:
    """Edge start and end points, each (E, 2), of a closed polygon."""
    p = np.asarray(poly, dtype=float)
    return p, np.roll(p, -1, axis=0)


def point_box_distance(points, center, size, yaw) -> np.ndarray:
    """Distance (N,) from points to an oriented box's footprint; 0 inside."""
    pts = np.atleast_2d(np.asarray(points, dtype=float)) - np.asarray(center, dtype=float)
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.stack([c * pts[:, 0] + s * pts[:, 1], -s * pts[:, 0] + c * pts[:, 1]], axis=1)
    outside = np.maximum(np.abs(local) - 0.5 * np.asarray(size, dtype=float), 0.0)
    return np.linalg.norm(outside, axis=1)


def _origins(o) -> np.ndarray:
    """One origin (2,) as is; one per ray (M, 2) as (M, 1, 2) to broadcast against shapes."""
    o = np.asarray(o, dtype=float)
    return o[:, None, :] if o.ndim == 2 else o


def ray_segment(o, d, a, b) -> np.ndarray:
    """Ray o + t d against segments a-b: t (M, E) of the hit, inf where none (t >= 0)."""
    o = _origins(o)
    d = np.atleast_2d(np.asarray(d, dtype=float))[:, None, :]
    a = np.atleast_2d(np.asarray(a, dtype=float))[None, :, :]
    e = np.atleast_2d(np.asarray(b, dtype=float))[None, :, :] - a
    denom = _cross(d, e)
    ao = a - o
    with np.errstate(divide="ignore", invalid="ignore"):
        t = _cross(ao, e) / denom
        s = _cross(ao, d) / denom
    hit = (denom != 0) & (t >= 0) & (s >= 0) & (s <= 1)
    return np.where(hit, t, np.inf)


def ray_circle(o, d, centers, radii) -> tuple[np.ndarray, np.ndarray]:
    """Ray o + t d against circles: (t_in, t_out) (M, K); t_in clipped at 0; inf on a miss."""
    o = _origins(o)
    d = np.atleast_2d(np.asarray(d, dtype=float))[:, None, :]
    c = np.atleast_2d(np.asarray(centers, dtype=float))[None, :, :]
    r = np.asarray(radii, dtype=float).reshape(1, -1)
    oc = c - o
    aa = np.sum(d * d, axis=-1)
    bb = np.sum(d * oc, axis=-1)
    cc = np.sum(oc * oc, axis=-1) - r * r
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = bb * bb - aa * cc
        root = np.sqrt(np.maximum(disc, 0.0))
        t_in = (bb - root) / aa
        t_out = (bb + root) / aa
    hit = (aa > 0) & (disc >= 0) & (t_out >= 0)
    return np.where(hit, np.maximum(t_in, 0.0), np.inf), np.where(hit, t_out, np.inf)


def _rotate_into(v, cs, sn):
    """Vectors v (..., 2) expressed in frames turned by yaw (cos cs, sin sn)."""
    return np.stack([cs * v[..., 0] + sn * v[..., 1], -sn * v[..., 0] + cs * v[..., 1]], -1)


def ray_box(o, d, centers, halves, yaws) -> tuple[np.ndarray, np.ndarray]:
    """Ray o + t d against oriented boxes (slab test): (t_in, t_out) (M, K); inf on a miss."""
    o = _origins(o)
    d = np.atleast_2d(np.asarray(d, dtype=float))[:, None, :]
    c = np.atleast_2d(np.asarray(centers, dtype=float))[None, :, :]
    h = np.atleast_2d(np.asarray(halves, dtype=float))[None, :, :]
    yaw = np.asarray(yaws, dtype=float).reshape(1, -1)
    cs, sn = np.cos(yaw), np.sin(yaw)
    rel = o - c
    o_loc = _rotate_into(rel, cs, sn)
    d_loc = _rotate_into(d, cs, sn)
    parallel = np.abs(d_loc) < 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-h - o_loc) / d_loc
        t2 = (h - o_loc) / d_loc
    inside_slab = np.abs(o_loc) <= h
    lo = np.where(parallel, np.where(inside_slab, -np.inf, np.inf), np.minimum(t1, t2))
    hi = np.where(parallel, np.where(inside_slab, np.inf, -np.inf), np.maximum(t1, t2))
    t_in = np.maximum(lo[..., 0], lo[..., 1])  # pairwise: a reduce over an axis of 2 is slow
    t_out = np.minimum(hi[..., 0], hi[..., 1])
    hit = (t_in <= t_out) & (t_out >= 0)
    return np.where(hit, np.maximum(t_in, 0.0), np.inf), np.where(hit, t_out, np.inf)


def z_ranges_meet(a: tuple[float, float], b: tuple[float, float]) -> bool:
    """Closed height intervals [a0, a1] and [b0, b1] overlap."""
    return a[0] <= b[1] and b[0] <= a[1]


def segment_meets_prism(interval_t, za, zb, z_range):
    """A 3-D segment whose plan crosses a prism for t in [t0, t1] meets its height range.

    Works on scalars or broadcastable arrays (segments x prisms): t0, t1 from the ray
    functions (segment parameter, inf on a miss), za, zb the segment's end heights.
    """
    t0 = np.maximum(interval_t[0], 0.0)
    t1 = np.minimum(interval_t[1], 1.0)
    with np.errstate(invalid="ignore"):
        h0, h1 = za + t0 * (zb - za), za + t1 * (zb - za)
        return (t0 <= t1) & (np.minimum(h0, h1) <= z_range[1]) & (np.maximum(h0, h1) >= z_range[0])


# ---------------------------------------------------------------- motion


def clamp(x: float, lo: float, hi: float) -> float:
    """x limited to [lo, hi]."""
    return min(max(x, lo), hi)


def limit_rate(current: float, target: float, max_step: float) -> float:
    """Move from current towards target by at most max_step."""
    return current + clamp(target - current, -max_step, max_step)


def wrap_angle(a: float) -> float:
    """Angle in [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def diff_drive_arc(x: float, y: float, yaw: float, v: float, w: float, dt: float):
    """Exact pose after driving at constant v (m/s), w (rad/s) for dt (s)."""
    if abs(w) < 1e-9:
        return x + v * dt * math.cos(yaw), y + v * dt * math.sin(yaw), yaw
    yaw2 = yaw + w * dt
    r = v / w
    return x + r * (math.sin(yaw2) - math.sin(yaw)), y - r * (math.cos(yaw2) - math.cos(yaw)), yaw2


def polyline_point(points, s: float):
    """Point at arc length s along a polyline and the heading of its segment (None if 0 long).

    Past the end: the last point, heading of the last segment of non-zero length.
    """
    pts = np.asarray(points, dtype=float)
    heading = None
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        seg = float(np.hypot(*(b - a)))
        if seg <= 0.0:
            continue
        heading = math.atan2(b[1] - a[1], b[0] - a[0])
        if s <= seg:
            p = a + (b - a) * (max(s, 0.0) / seg)
            return (float(p[0]), float(p[1])), heading
        s -= seg
    return (float(pts[-1][0]), float(pts[-1][1])), heading


def person_pose_at(person: Person, t: float) -> tuple[float, float, float]:
    """Where a person stands at time t and which way it faces (x, y, yaw)."""
    x0, y0, yaw0 = person.pose
    if not person.path or t <= person.start_s:
        return x0, y0, yaw0
    (x, y), heading = polyline_point([(x0, y0), *person.path], person.speed * (t - person.start_s))
    return x, y, yaw0 if heading is None else heading


# ---------------------------------------------------------------- the world


def _box_half(o) -> tuple[float, float]:
    return (0.5 * o.size[0], 0.5 * o.size[1])


class World:
    """The robot, the room, its obstacles and people, at sim time ``t``."""

    def __init__(self, scenario: Scenario, profile: dict, seed: int = 0):
        self.scenario = scenario
        self.profile = profile
        self.rng = np.random.default_rng(seed)
        self.t = 0.0
        self.x, self.y, self.yaw = scenario.robot_pose
        self.head = scenario.robot_head
        self.head_rate = 0.0  # rad/s over the last step (state/turntable's rate)
        self.v = 0.0
        self.w = 0.0
        self.body_radius = profile["body"]["radius_m"]
        self.body_height = profile["body"]["height_m"]
        self.wall_a, self.wall_b = polygon_edges(scenario.room)
        self._odo = [0.0, 0.0, 0.0, 0.0, 0.0]
        odo = profile["odometry"]
        self._odo_scale = 1.0 + self.rng.normal(0.0, odo["scale_noise"])
        self._odo_turn_scale = 1.0 + self.rng.normal(0.0, odo["turn_scale_noise"])
        self.strays = make_strays(scenario, profile)
        self._index_obstacles()

    def _index_obstacles(self):
        """Obstacles as arrays by kind (they never move), with their names."""
        obs = list(enumerate(self.scenario.obstacles))
        boxes = [(i, o) for i, o in obs if o.kind == "box"]
        cyls = [(i, o) for i, o in obs if o.kind == "cylinder"]
        self.box_names = [f"obstacle-{i}" for i, _ in boxes]
        self.box_c = np.array([o.center for _, o in boxes], dtype=float).reshape(-1, 2)
        self.box_h = np.array([_box_half(o) for _, o in boxes], dtype=float).reshape(-1, 2)
        self.box_yaw = np.array([o.yaw for _, o in boxes], dtype=float)
        self.box_z = np.array([o.z for _, o in boxes], dtype=float).reshape(-1, 2)
        self.cyl_names = [f"obstacle-{i}" for i, _ in cyls]
        self.cyl_c = np.array([o.center for _, o in cyls], dtype=float).reshape(-1, 2)
        self.cyl_r = np.array([o.radius for _, o in cyls], dtype=float)
        self.cyl_z = np.array([o.z for _, o in cyls], dtype=float).reshape(-1, 2)

    def person_prisms(self):
        """Names, centres (P, 2), radii (P,) and z ranges (P, 2) of the people now."""
        ps = self.scenario.persons
        c = np.array([person_pose_at(p, self.t)[:2] for p in ps], dtype=float).reshape(-1, 2)
        r = np.array([p.radius for p in ps], dtype=float)
        return [p.id for p in ps], c, r, np.array([(0.0, p.height) for p in ps]).reshape(-1, 2)

    # ---- motion
    def step(self, v_cmd: float, w_cmd: float, head_target: float, head_rate: float, dt: float):
        """Advance dt seconds under the commands, within every limit of the profile."""
        dr, hd = self.profile["drive"], self.profile["head"]
        v_max, w_max = dr["max_speed_mps"], dr["max_turn_radps"]
        v_goal = clamp(float(v_cmd), -v_max, v_max)
        w_goal = clamp(float(w_cmd), -w_max, w_max)
        self.v = limit_rate(self.v, v_goal, dr["max_accel_mps2"] * dt)
        self.w = limit_rate(self.w, w_goal, dr["max_turn_accel_radps2"] * dt)
        self.x, self.y, yaw = diff_drive_arc(self.x, self.y, self.yaw, self.v, self.w, dt)
        self.yaw = wrap_angle(yaw)
        limit = math.radians(hd["limit_deg"])
        rate = clamp(float(head_rate), 0.0, math.radians(hd["max_rate_dps"]))
        head = limit_rate(self.head, clamp(float(head_target), -limit, limit), rate * dt)
        self.head_rate = (head - self.head) / dt if dt > 0 else 0.0
        self.head = head
        self._step_odometry(dt)
        self.t += dt

    def _step_odometry(self, dt: float):
        noise = self.profile["odometry"]["step_noise"]
        v = self.v * self._odo_scale * (1.0 + self.rng.normal(0.0, noise))
        w = self.w * self._odo_turn_scale * (1.0 + self.rng.normal(0.0, noise))
        x, y, yaw = diff_drive_arc(self._odo[0], self._odo[1], self._odo[2], v, w, dt)
        self._odo = [x, y, wrap_angle(yaw), v, w]

    def odometry(self) -> tuple[float, float, float, float, float]:
        """Dead-reckoned (x, y, yaw, v, w) in the odometry frame (the start pose), with drift."""
        return tuple(self._odo)

    def persons_now(self) -> list[tuple[Person, float, float, float]]:
        """Each person with its (x, y, yaw) at the current time."""
        return [(p, *person_pose_at(p, self.t)) for p in self.scenario.persons]

    def truth(self) -> dict:
        """Ground truth at this instant (for referee/** topics and logs)."""
        return {
            "t": self.t,
            "robot": {
                "x": self.x,
                "y": self.y,
                "yaw": self.yaw,
                "head": self.head,
                "v": self.v,
                "w": self.w,
            },
            "persons": [
                {"id": p.id, "role": p.role, "x": x, "y": y, "yaw": yaw}
                for p, x, y, yaw in self.persons_now()
            ],
        }

    # ---- cameras
    def depth_camera_pose(self) -> tuple[float, float, float, float]:
        """Depth camera optical centre (x, y, z) and optical-axis yaw in the world."""
        d = self.profile["depth"]
        yaw = self.yaw + self.head
        f = d["mount_forward_m"]
        return self.x + f * math.cos(yaw), self.y + f * math.sin(yaw), d["mount_height_m"], yaw

    def ir_camera_pose(self) -> tuple[float, float, float, float]:
        """IR camera optical centre (x, y, z) and yaw: offset and turned from the depth camera."""
        ir = self.profile["ir"]
        x, y, z, yaw = self.depth_camera_pose()
        fwd, left = ir["offset_forward_m"], ir["offset_left_m"]
        x += fwd * math.cos(yaw) - left * math.sin(yaw)
        y += fwd * math.sin(yaw) + left * math.cos(yaw)
        return x, y, z + ir["offset_up_m"], yaw + math.radians(ir["yaw_deg"])

    def depth_frame_of(self, xyz) -> tuple[float, float, float]:
        """A world point in the depth camera frame [x_right, y_up, z_forward] (m)."""
        return camera_frame_of(self.depth_camera_pose(), xyz)

    def subject_chest(self) -> tuple[float, float, float]:
        """World position of the subject's spine-chest joint."""
        return self.chest_of(self.scenario.subject)

    def chest_of(self, person: Person) -> tuple[float, float, float]:
        """World position of a person's spine-chest joint."""
        x, y, _ = person_pose_at(person, self.t)
        return x, y, self.profile["depth"]["chest_height_ratio"] * person.height

    def in_depth_view(self, xyz, max_range_m: float | None = None) -> bool:
        """Inside the depth camera's frustum and range (occlusion not checked).

        `max_range_m` replaces the depth image's far limit (the body tracker has its own).
        """
        d = self.profile["depth"]
        far = d["max_range_m"] if max_range_m is None else max_range_m
        xr, yu, zf = self.depth_frame_of(xyz)
        if not d["min_range_m"] <= zf <= far:
            return False
        u, v = project_pinhole((xr, yu, zf), d)
        return 0.0 <= u <= d["width_px"] and 0.0 <= v <= d["height_px"]

    def sees(self, person: Person, max_range_m: float | None = None) -> bool:
        """The person's chest is in the depth view and not occluded."""
        chest = self.chest_of(person)
        cam = self.depth_camera_pose()[:3]
        return self.in_depth_view(chest, max_range_m) and self.line_of_sight(
            cam, chest, ignore=(person.id,)
        )

    def seen_persons(self, max_range_m: float | None = None) -> list[Person]:
        """Every person whose chest is in the depth view and not occluded (one batched test)."""
        ps = [p for p in self.scenario.persons if self.in_depth_view(self.chest_of(p), max_range_m)]
        if not ps:
            return []
        cam = self.depth_camera_pose()[:3]
        clear = self.sight_lines(cam, [self.chest_of(p) for p in ps], [(p.id,) for p in ps])
        return [p for p, ok in zip(ps, clear, strict=True) if ok]

    def subject_in_view(self) -> bool:
        """The subject's chest is in the depth view, within range and not occluded."""
        return self.sees(self.scenario.subject)

    # ---- contact and sight
    def obstacle_names(self) -> list[str]:
        """Names used in collisions(): obstacle-<index in the file>."""
        return [f"obstacle-{i}" for i in range(len(self.scenario.obstacles))]

    def _distances(self) -> list[tuple[str, float]]:
        """(name, distance from the robot's centre to the thing's footprint) for everything."""
        c = np.array([[self.x, self.y]])
        out = [("wall", float(np.min(point_segment_distance(c, self.wall_a, self.wall_b))))]
        if not point_in_polygon(c, self.scenario.room)[0]:
            out[0] = ("wall", 0.0)
        body_z = (0.0, self.body_height)
        for name, o in zip(self.obstacle_names(), self.scenario.obstacles, strict=True):
            if not z_ranges_meet(o.z, body_z):
                continue
            if o.kind == "box":
                dist = float(point_box_distance(c, o.center, o.size, o.yaw)[0])
            else:
                gap = math.hypot(self.x - o.center[0], self.y - o.center[1]) - o.radius
                dist = max(gap, 0.0)
            out.append((name, dist))
        for p, x, y, _ in self.persons_now():
            out.append((p.id, max(math.hypot(self.x - x, self.y - y) - p.radius, 0.0)))
        return out

    def collisions(self) -> list[str]:
        """Names of what the robot's disc touches: "wall", "obstacle-<i>", person ids."""
        return [name for name, dist in self._distances() if dist <= self.body_radius]

    def clearance(self) -> float:
        """Smallest gap (m) between the robot's disc edge and anything; <= 0 when touching."""
        return min(dist for _, dist in self._distances()) - self.body_radius

    def line_of_sight(self, a_xyz, b_xyz, ignore=()) -> bool:
        """Nothing (walls, obstacles by their z range, people) cuts the segment a-b.

        `ignore` holds person ids or obstacle names to leave out (e.g. the person looked at).
        """
        return bool(self.sight_lines(a_xyz, [b_xyz], [tuple(ignore)])[0])

    def sight_lines(self, a_xyz, b_xyz, ignore_each=None) -> np.ndarray:
        """line_of_sight from one point a to many points b (N, 3): bool (N,).

        `ignore_each`: None, or one collection of names per segment.
        """
        a = np.asarray(a_xyz, dtype=float)
        b = np.atleast_2d(np.asarray(b_xyz, dtype=float))
        d = b[:, :2] - a[:2]
        za, zb = a[2], b[:, 2:3]
        t = ray_segment(a[:2], d, self.wall_a, self.wall_b)
        with np.errstate(invalid="ignore"):
            blocked = ((t <= 1.0) & (za + t * (zb - za) <= self.scenario.wall_height)).any(axis=1)
        names, pc, pr, pz = self.person_prisms()
        groups = [
            (self.box_names, ray_box(a[:2], d, self.box_c, self.box_h, self.box_yaw), self.box_z),
            (self.cyl_names, ray_circle(a[:2], d, self.cyl_c, self.cyl_r), self.cyl_z),
            (names, ray_circle(a[:2], d, pc, pr), pz),
        ]
        for group_names, (t0, t1), z in groups:
            if not group_names:
                continue
            meets = segment_meets_prism((t0, t1), za, zb, (z[:, 0], z[:, 1]))
            if ignore_each is not None:
                skip = np.array([[n in ig for n in group_names] for ig in ignore_each])
                meets &= ~skip
            blocked |= meets.any(axis=1)
        return ~blocked


def project_pinhole(cam_xyz, cam: dict) -> tuple[float, float]:
    """Continuous pixel (u, v) of a camera-frame point [x_right, y_up, z_forward] (z > 0)."""
    xr, yu, zf = cam_xyz
    u = optics.bearing_to_pixel(math.atan2(-xr, zf), cam["width_px"], math.radians(cam["hfov_deg"]))
    v = optics.elevation_to_pixel(
        math.atan2(yu, zf), cam["height_px"], math.radians(cam["vfov_deg"])
    )
    return u, v


def camera_frame_of(cam_pose, xyz) -> tuple[float, float, float]:
    """A world point in a camera frame [x_right, y_up, z_forward] for pose (x, y, z, yaw)."""
    cx, cy, cz, yaw = cam_pose
    dx, dy = xyz[0] - cx, xyz[1] - cy
    fwd = dx * math.cos(yaw) + dy * math.sin(yaw)
    left = -dx * math.sin(yaw) + dy * math.cos(yaw)
    return -left, xyz[2] - cz, fwd


def make_strays(scenario: Scenario, profile: dict) -> list[tuple[tuple[float, ...], float]]:
    """Stray spots on the walls: ((x, y, z), yaw of the inward normal), from scenario.seed."""
    rng = np.random.default_rng([scenario.seed, 0x57A7])
    a, b = polygon_edges(scenario.room)
    lengths = np.hypot(*(b - a).T)
    z_lo, z_hi = profile["vest"]["stray_height_m"]
    z_hi = min(z_hi, scenario.wall_height)
    out = []
    for _ in range(scenario.ir_strays):
        i = int(rng.choice(len(a), p=lengths / lengths.sum()))
        s = float(rng.uniform(0.05, 0.95))
        p = a[i] + s * (b[i] - a[i])
        edge_yaw = math.atan2(b[i][1] - a[i][1], b[i][0] - a[i][0])
        # counter-clockwise room: the inside is on the left of each edge
        z = float(rng.uniform(z_lo, z_hi))
        out.append(((float(p[0]), float(p[1]), z), edge_yaw + math.pi / 2))
    return out
