"""Sensor rendering: each sensor as the hardware gives it, from the World at its time.

All randomness comes from the ``numpy.random.Generator`` passed in, so one seed is one run.
Noise is drawn from banks generated once with a fixed seed and indexed by that generator
(a frame of 217k normals per tick would dominate the render time).

Depth: the head only yaws, so each image column is a vertical plane through the camera.
One 2-D ray per column meets every wall, box, cylinder and person (vectorised, columns x
objects); each object nearer than the wall is z-buffered over the rows and columns it covers.
A hit paints its side face (forward depth at the entry point) and, when it lies wholly below
(above) the camera, its top (bottom) face, whose depth along the row is where that row's ray
meets the face's plane, clipped to the entry and exit points.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from services.common import optics
from services.referee.world import (
    World,
    camera_frame_of,
    person_pose_at,
    project_pinhole,
    ray_box,
    ray_circle,
    ray_segment,
)

_NOISE_BANK_SIZE = 1 << 20
_NOISE_SEED = 0x5EED


@functools.lru_cache(maxsize=4)
def _normal_bank(size: int = _NOISE_BANK_SIZE) -> np.ndarray:
    return np.random.default_rng(_NOISE_SEED).standard_normal(size).astype(np.float32)


@functools.lru_cache(maxsize=8)
def _dark_bank(level: int, amplitude: int, size: int) -> np.ndarray:
    rng = np.random.default_rng(_NOISE_SEED + 1)
    return (level + rng.integers(0, amplitude + 1, size)).clip(0, 255).astype(np.uint8)


def bank_slice(bank: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """n consecutive values of a noise bank from a random start."""
    start = int(rng.integers(0, bank.size - n + 1))
    return bank[start : start + n]


@functools.lru_cache(maxsize=8)
def column_bearings(width: int, hfov: float) -> np.ndarray:
    """Bearing (rad, + left) of each column's centre."""
    f = optics.focal_px(width, hfov)
    return np.arctan((width / 2.0 - (np.arange(width) + 0.5)) / f)


@functools.lru_cache(maxsize=8)
def row_slopes(height: int, vfov: float) -> np.ndarray:
    """tan(elevation) of each row's centre (+ up), float32."""
    f = optics.focal_px(height, vfov)
    return ((height / 2.0 - (np.arange(height) + 0.5)) / f).astype(np.float32)


def depth_pixel_of(world: World, xyz) -> tuple[float, float]:
    """Continuous depth-image pixel (u, v) of a world point in front of the camera."""
    return project_pinhole(camera_frame_of(world.depth_camera_pose(), xyz), world.profile["depth"])


def ir_pixel_of(world: World, xyz) -> tuple[float, float]:
    """Continuous IR-image pixel (u, v) of a world point in front of the camera."""
    return project_pinhole(camera_frame_of(world.ir_camera_pose(), xyz), world.profile["ir"])


# ---------------------------------------------------------------- the scene as prisms


def prism_hits(world: World, o, d):
    """Entry and exit t (M, K) of rays against every obstacle and person, and their z (K, 2)."""
    _, pc, pr, pz = world.person_prisms()
    bi, bo = ray_box(o, d, world.box_c, world.box_h, world.box_yaw)
    ci, co = ray_circle(o, d, np.vstack([world.cyl_c, pc]), np.concatenate([world.cyl_r, pr]))
    z = np.vstack([world.box_z, world.cyl_z, pz])
    return np.hstack([bi, ci]), np.hstack([bo, co]), z


# ---------------------------------------------------------------- depth


def band_slopes(z_in, z_out, lo, hi):
    """Row-slope band [s_lo, s_hi] a hit covers (heights lo, hi relative to the camera).

    Side face: heights lo..hi at z_in. A hit wholly below the camera (hi < 0) also shows its
    top face out to z_out; wholly above (lo > 0), its bottom face. inf z_in: an empty band.
    """
    below, above = hi < 0, lo > 0
    with np.errstate(invalid="ignore", divide="ignore"):  # z_out = 0: a face at the camera
        s_hi = np.where(below, hi / z_out, hi / z_in)
        s_lo = np.where(above, lo / z_out, lo / z_in)
    hit = np.isfinite(z_in)
    return np.where(hit, s_lo, np.inf), np.where(hit, s_hi, -np.inf)


def face_depth(k, z_in, z_out, lo, hi):
    """Forward depth (m) where rows of slope k (R, 1) meet a hit in each column (C,).

    The side face is at z_in; a top (bottom) face at height hi (lo) is met at hi / k (lo / k),
    between the entry and exit depths. A hit spanning the camera height shows only its side.
    """
    below, above = hi < 0, lo > 0
    if not (below | above).any():
        return np.broadcast_to(z_in, (k.shape[0], z_in.shape[0]))
    cap = np.where(below, hi, np.where(above, lo, -1.0))
    with np.errstate(divide="ignore"):
        plane = cap / k
    return np.clip(plane, z_in, np.where(below | above, z_out, z_in))


def paint_hit(img, slopes, z_in, z_out, lo, hi, c0: int) -> None:
    """Z-buffer one prism's hit columns c0.. into img (H, W) in place: nearer wins."""
    s_lo, s_hi = band_slopes(z_in, z_out, lo, hi)
    rows = np.nonzero((slopes >= s_lo.min()) & (slopes <= s_hi.max()))[0]
    if rows.size == 0:
        return
    r0, r1 = rows[0], rows[-1] + 1
    k = slopes[r0:r1, None]
    mask = (k >= s_lo) & (k <= s_hi)
    depth = np.where(mask, face_depth(k, z_in, z_out, lo, hi), np.inf)
    view = img[r0:r1, c0 : c0 + z_in.shape[0]]
    np.minimum(view, depth, out=view)


def paint_prisms(img, slopes, h_cam: float, zf_in, zf_out, zr, r_wall_fwd) -> None:
    """Z-buffer every prism (columns x prisms forward depths) nearer than the wall."""
    visible = zf_in < r_wall_fwd[:, None]
    for j in np.nonzero(visible.any(axis=0))[0]:
        cols = np.nonzero(visible[:, j])[0]
        c0, c1 = cols[0], cols[-1] + 1
        zi = np.where(visible[c0:c1, j], zf_in[c0:c1, j], np.inf).astype(np.float32)
        zo = zf_out[c0:c1, j].astype(np.float32)
        lo = np.float32(zr[j, 0] - h_cam)
        hi = np.float32(zr[j, 1] - h_cam)
        paint_hit(img, slopes, zi, zo, np.full_like(zi, lo), np.full_like(zi, hi), c0)


def floor_depths(slopes, h_cam: float) -> np.ndarray:
    """Forward depth (m) at which each row's ray meets the floor; 0 at or above the horizon."""
    with np.errstate(divide="ignore"):
        return np.where(slopes < 0, h_cam / -slopes, 0.0).astype(np.float32)


def depth_noise_sigma(z, base: float, quad: float):
    """Depth noise standard deviation (m), growing with the square of the distance z (m)."""
    return base + quad * z * z


def render_depth_m(world: World) -> np.ndarray:
    """Noise-free forward depth (m) float32 (H, W), 0 where nothing returns."""
    d = world.profile["depth"]
    w, h = d["width_px"], d["height_px"]
    bearings = column_bearings(w, math.radians(d["hfov_deg"]))
    slopes = row_slopes(h, math.radians(d["vfov_deg"]))
    cx, cy, cz, yaw = world.depth_camera_pose()
    o = np.array([cx, cy])
    dirs = np.stack([np.cos(yaw + bearings), np.sin(yaw + bearings)], axis=1)
    cosb = np.cos(bearings)
    floor = floor_depths(slopes, cz)
    img = np.repeat(np.where(floor > 0, floor, np.inf).astype(np.float32)[:, None], w, axis=1)
    wall = (ray_segment(o, dirs, world.wall_a, world.wall_b).min(axis=1) * cosb).astype(np.float32)
    # walls stand on the floor, so they are painted over it (floor beyond them is hidden)
    top = np.float32(world.scenario.wall_height - cz)
    s_lo, s_hi = band_slopes(wall, wall, np.float32(-cz), top)
    on_wall = (slopes[:, None] >= s_lo) & (slopes[:, None] <= s_hi)
    np.copyto(img, np.broadcast_to(wall, img.shape), where=on_wall)
    t_in, t_out, zr = prism_hits(world, o, dirs)
    paint_prisms(img, slopes, cz, t_in * cosb[:, None], t_out * cosb[:, None], zr, wall)
    img[np.isinf(img)] = 0.0
    return img


def render_depth(world: World, rng: np.random.Generator) -> np.ndarray:
    """Depth image uint16 (H, W) in mm as the Kinect gives it: noise, invalid pixels, range."""
    d = world.profile["depth"]
    z = render_depth_m(world)
    n = z.size
    noise = bank_slice(_normal_bank(), n, rng).reshape(z.shape)
    z = z + depth_noise_sigma(z, d["noise_base_m"], d["noise_quad_per_m"]) * noise
    z[(z < d["min_range_m"]) | (z > d["max_range_m"])] = 0.0
    dead = rng.integers(0, n, int(round(d["invalid_fraction"] * n)))
    z.reshape(-1)[dead] = 0.0
    return np.rint(z * 1000.0).astype(np.uint16)


# ---------------------------------------------------------------- bodies


# Upper-body joints the tracker looks for, as the Kinect v2 names them: (name, height as a
# share of the person's height, offset across the line of sight as a share of the radius,
# + to the camera's left). Child proportions: head centre 0.93, shoulders 0.82, hips 0.52.
# The spine-chest joint's height is the profile's chest_height_ratio.
BODY_JOINTS = (
    ("head", 0.93, 0.0),
    ("neck", 0.86, 0.0),
    ("shoulder_left", 0.82, 0.8),
    ("shoulder_right", 0.82, -0.8),
    ("spine_chest", None, 0.0),
    ("spine_mid", 0.62, 0.0),
    ("hip_left", 0.52, 0.6),
    ("hip_right", 0.52, -0.6),
    ("spine_base", 0.50, 0.0),
)
HEAD_AND_SHOULDERS = ("head", "shoulder_left", "shoulder_right")
CHEST = "spine_chest"


def joint_points(world: World, person) -> np.ndarray:
    """World positions (9, 3) of a person's BODY_JOINTS, seen from the depth camera now."""
    x, y, _ = person_pose_at(person, world.t)
    cx, cy, _, _ = world.depth_camera_pose()
    dx, dy = x - cx, y - cy
    norm = math.hypot(dx, dy) or 1.0
    left = np.array([-dy / norm, dx / norm])  # across the line of sight, to the camera's left
    chest_ratio = world.profile["depth"]["chest_height_ratio"]
    out = np.empty((len(BODY_JOINTS), 3))
    for i, (_, ratio, side) in enumerate(BODY_JOINTS):
        xy = np.array([x, y]) + side * person.radius * left
        out[i] = (xy[0], xy[1], (chest_ratio if ratio is None else ratio) * person.height)
    return out


def joints_in_sight(world: World, persons, max_range_m: float):
    """Per person, its joint points (9, 3) and which are in sight (bool (9,)): in the depth
    view, within the body range and not occluded by walls, obstacles or other people (one
    batched test for all)."""
    points = [joint_points(world, p) for p in persons]
    masks = [np.array([world.in_depth_view(q, max_range_m) for q in pts]) for pts in points]
    ends, ignores, where = [], [], []
    for k, (p, pts, m) in enumerate(zip(persons, points, masks, strict=True)):
        for i in np.nonzero(m)[0]:
            ends.append(pts[i])
            ignores.append((p.id,))
            where.append((k, i))
    if ends:
        clear = world.sight_lines(world.depth_camera_pose()[:3], ends, ignores)
        for (k, i), ok in zip(where, clear, strict=True):
            masks[k][i] = bool(ok)
    return points, masks


def body_tracked(visible: np.ndarray, min_share: float) -> bool:
    """The rule: head and both shoulders in sight, or at least min_share of the joints."""
    names = [j[0] for j in BODY_JOINTS]
    if all(visible[names.index(n)] for n in HEAD_AND_SHOULDERS):
        return True
    return float(np.mean(visible)) >= min_share - 1e-9


def chest_estimate(points: np.ndarray, visible: np.ndarray):
    """(chest xyz, state): the joint itself when in sight ("tracked"); else ("inferred")
    at the chest's height above the mean floor position of the joints in sight."""
    i = [j[0] for j in BODY_JOINTS].index(CHEST)
    if visible[i]:
        return tuple(float(c) for c in points[i]), "tracked"
    xy = points[visible, :2].mean(axis=0)
    return (float(xy[0]), float(xy[1]), float(points[i, 2])), "inferred"


class BodyTracker:
    """Kinect-like body tracking: ids that survive short occlusions, new ids after long ones.

    A person is tracked by body_tracked's rule over BODY_JOINTS; the spine-chest joint
    (the reported pixel and position) is "tracked" when in sight, else "inferred".
    """

    def __init__(self, profile: dict):
        self.lost_s = profile["depth"]["lost_s"]
        self.max_bodies = profile["depth"]["max_bodies"]
        self.max_range_m = profile["depth"]["body_max_range_m"]
        self.min_share = profile["depth"]["body_min_joint_share"]
        self._next_id = 1
        self._tracks: dict[str, tuple[int, float]] = {}  # person id -> (tracking id, last seen)

    def _track_id(self, person_id: str, t: float) -> int:
        known = self._tracks.get(person_id)
        if known is not None and t - known[1] <= self.lost_s + 1e-9:
            return known[0]
        self._next_id += 1
        return self._next_id - 1

    def person_of(self, tracking_id: int) -> str | None:
        """Which person a tracking id was given to (truth: for the referee's judging only)."""
        for person_id, (tid, _) in self._tracks.items():
            if tid == tracking_id:
                return person_id
        return None

    def seen(self, world: World) -> list[tuple]:
        """(person, chest xyz, chest state) of every person tracked now, in file order."""
        persons = world.scenario.persons
        points, masks = joints_in_sight(world, persons, self.max_range_m)
        out = []
        for p, pts, visible in zip(persons, points, masks, strict=True):
            if visible.any() and body_tracked(visible, self.min_share):
                out.append((p, *chest_estimate(pts, visible)))
        return out

    def frame(self, world: World) -> list[dict]:
        """The bodies in view now, ordered left to right in the image (never by role)."""
        seen = [
            (world.depth_frame_of(chest)[2], p, chest, state)
            for p, chest, state in self.seen(world)
        ]
        seen.sort(key=lambda s: s[0])
        bodies = []
        for _, p, chest, state in seen[: self.max_bodies]:
            tid = self._track_id(p.id, world.t)
            self._tracks[p.id] = (tid, world.t)
            u, v = depth_pixel_of(world, chest)
            xr, yu, zf = world.depth_frame_of(chest)
            bodies.append(
                {"id": tid, "pixel": [u, v], "position": [xr, yu, zf], "chest_state": state}
            )
        bodies.sort(key=lambda b: b["pixel"][0])
        return bodies


# ---------------------------------------------------------------- IR


def vest_leds(world: World) -> list[tuple[tuple[float, float, float], float]]:
    """The subject's vest LEDs now: ((x, y, z), yaw of the outward normal)."""
    p = world.scenario.subject
    x, y, yaw = person_pose_at(p, world.t)
    vest = world.profile["vest"]
    out = []
    for az in vest["led_azimuths_deg"]:
        a = yaw + math.radians(az)
        for hgt in vest["led_heights_m"]:
            out.append(((x + p.radius * math.cos(a), y + p.radius * math.sin(a), hgt), a))
    return out


def faces_camera(xyz, normal_yaw: float, cam_xyz, limit: float) -> bool:
    """The camera lies within `limit` (rad) of a horizontal surface normal at xyz."""
    to = np.asarray(cam_xyz, dtype=float) - np.asarray(xyz, dtype=float)
    n = np.array([math.cos(normal_yaw), math.sin(normal_yaw), 0.0])
    return float(to @ n) >= math.cos(limit) * float(np.linalg.norm(to))


def ir_spots(world: World, strays: bool = True) -> list[tuple[float, float, float]]:
    """Visible bright spots (u, v, radius_px): vest LEDs and (unless `strays` is False) stray
    spots facing the IR camera."""
    ir = world.profile["ir"]
    cam = world.ir_camera_pose()
    limit = math.radians(ir["facing_limit_deg"])
    subject = world.scenario.subject.id
    sources = [(xyz, n, ir["blob_radius_px_at_1m"], (subject,)) for xyz, n in vest_leds(world)]
    if strays:
        sources += [(xyz, n, ir["stray_radius_px_at_1m"], ()) for xyz, n in world.strays]
    spots, ends, ignores = [], [], []
    for xyz, normal, r1, ignore in sources:
        xr, yu, zf = camera_frame_of(cam, xyz)
        dist = math.sqrt(xr * xr + yu * yu + zf * zf)
        if zf <= 0.05 or dist > ir["max_range_m"] or not faces_camera(xyz, normal, cam[:3], limit):
            continue
        u, v = project_pinhole((xr, yu, zf), ir)
        if not (0 <= u < ir["width_px"] and 0 <= v < ir["height_px"]):
            continue
        # stop 1 cm short: the spot sits on the surface that carries it
        ends.append(np.asarray(xyz) + 0.01 * (np.asarray(cam[:3]) - np.asarray(xyz)) / dist)
        ignores.append(ignore)
        spots.append((u, v, max(1.0, r1 / dist)))
    if not spots:
        return []
    clear = world.sight_lines(cam[:3], ends, ignores)
    return [s for s, ok in zip(spots, clear, strict=True) if ok]


def draw_blob(img: np.ndarray, u: float, v: float, radius: float, peak: int) -> None:
    """Add a Gaussian blob (sigma = radius / 2) centred at continuous pixel (u, v), in place."""
    half = int(math.ceil(2.0 * radius)) + 1
    c0, r0 = int(math.floor(u)) - half, int(math.floor(v)) - half
    c1, r1 = c0 + 2 * half + 1, r0 + 2 * half + 1
    cc0, rr0 = max(c0, 0), max(r0, 0)
    cc1, rr1 = min(c1, img.shape[1]), min(r1, img.shape[0])
    if cc0 >= cc1 or rr0 >= rr1:
        return
    xs = np.arange(cc0, cc1) + 0.5 - u
    ys = np.arange(rr0, rr1) + 0.5 - v
    sigma2 = 2.0 * (radius / 2.0) ** 2
    blob = peak * np.exp(-(ys[:, None] ** 2 + xs[None, :] ** 2) / sigma2)
    patch = img[rr0:rr1, cc0:cc1]
    np.maximum(patch, blob.astype(np.uint8), out=patch)


def render_ir(world: World, rng: np.random.Generator) -> np.ndarray:
    """IR image uint8 (H, W): dark noisy background, blurred LED blobs and stray spots."""
    ir = world.profile["ir"]
    w, h = ir["width_px"], ir["height_px"]
    bank = _dark_bank(ir["background_level"], ir["background_noise"], w * h + (1 << 16))
    img = bank_slice(bank, w * h, rng).reshape(h, w).copy()
    for u, v, radius in ir_spots(world):
        draw_blob(img, u, v, radius, ir["blob_peak"])
    return img


# ---------------------------------------------------------------- ultrasonic


def ultrasonic_rays(world: World):
    """Origins (8R, 2) and unit directions (8R, 2) of every ray of every sensor's cone."""
    us = world.profile["ultrasonic"]
    n, rays = us["count"], us["rays_per_cone"]
    half = math.radians(us["cone_deg"]) / 2.0
    centre = world.yaw + np.radians(np.arange(n) * us["spacing_deg"])
    origins = np.stack(
        [
            world.x + us["mount_radius_m"] * np.cos(centre),
            world.y + us["mount_radius_m"] * np.sin(centre),
        ],
        axis=1,
    )
    spread = np.linspace(-half, half, rays)
    ang = (centre[:, None] + spread[None, :]).reshape(-1)
    dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    return np.repeat(origins, rays, axis=0), dirs


def ultrasonic_true_ranges(world: World) -> np.ndarray:
    """Nearest return (m) per sensor (8,), inf for none: walls, and prisms at beam height."""
    us = world.profile["ultrasonic"]
    o, d = ultrasonic_rays(world)
    t = ray_segment(o, d, world.wall_a, world.wall_b).min(axis=1)
    t_in, _, z = prism_hits(world, o, d)
    at_beam = (z[:, 0] <= us["mount_height_m"]) & (z[:, 1] >= us["mount_height_m"])
    if at_beam.any():
        t = np.minimum(t, t_in[:, at_beam].min(axis=1))
    return t.reshape(us["count"], us["rays_per_cone"]).min(axis=1)


def render_ultrasonic(world: World, rng: np.random.Generator) -> list[int]:
    """Eight ranges in mm as the board gives them: 0 = no echo; too near reads the minimum."""
    us = world.profile["ultrasonic"]
    r = ultrasonic_true_ranges(world)
    r = r + rng.normal(0.0, us["noise_sigma_m"], r.shape)
    r = np.where(r > us["max_range_m"], 0.0, np.maximum(r, us["min_range_m"]))
    return [int(round(x * 1000.0)) for x in r]
