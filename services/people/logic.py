"""People: a depth frame -> upright person-sized clusters -> tracked bodies (kinect/bodies).

For depth cameras without a body SDK. In the spirit of the ground-plane people detector
(Munaro et al., IROS 2012), written for this robot's level camera at a known height:

1. back-projection: every `stride`-th pixel with the pinhole intrinsics to the camera
   frame [x_right, y_up, z_forward], then to the floor frame (lateral, height, forward);
2. floor removal: points below `floor_cut_m` (or above `scan_top_m`) are dropped;
3. a height map on the floor plane: the highest point in each `cell_m` cell;
4. heads: cells that are the highest within `peak_window_m` and as high as a person;
   heads nearer than `merge_m` are one;
5. each head's cluster: the points within `gather_m` of it on the floor (then of the body
   axis estimated from them), checked: upright and person-high (top in [min, max]), a
   head-and-shoulders band (the top `head_band_m`) as wide as a person, not cut off by
   the image's upper edge (walls), seen down to the chest with no gap in height (a shelf
   over a box is two things), the chest not hidden; one cut
   by the image's side has its axis a torso radius beyond the seen part's inner edge;
6. the chest: `chest_ratio` of the head's height, on the body axis (the seen surface
   pushed back `surface_to_axis_m` along the line of sight); "tracked" when the lower body
   is seen, "inferred" when only head and shoulders are (a child behind a sofa);
7. a tracker on the floor plane (the odometry frame when the robot's pose and the head
   angle arrive, so a turning head does not move people): constant-velocity prediction,
   nearest-first association within `gate_m`, reported after `birth_hits` frames in a
   row, ended after `death_misses` frames unseen, ids never reused.

Everything here is plain numpy and OpenCV (the peak filter); no Zenoh.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from services.common import plausible
from services.common.frames import configured_depth_image
from services.common.optics import focal_px
from services.common.params import ParamLogic

# ---------------------------------------------------------------- the camera


@functools.lru_cache(maxsize=8)
def ray_slopes(width: int, height: int, hfov: float, vfov: float, stride: int):
    """x/z (+ right) of every stride-th column's centre (1, W') and y/z (+ up) of every
    stride-th row's centre (H', 1): the pinhole rays the depth pixels lie on."""
    fx, fy = focal_px(width, hfov), focal_px(height, vfov)
    cols = np.arange(0, width, stride) + 0.5
    rows = np.arange(0, height, stride) + 0.5
    a = ((cols - width / 2.0) / fx).astype(np.float32)
    b = ((height / 2.0 - rows) / fy).astype(np.float32)
    return a[None, :], b[:, None]


def back_project(depth_mm: np.ndarray, p: dict):
    """Camera-frame x_right, y_up, z_forward (m) of every sampled pixel, each (H', W').

    The depth value is the forward distance z (a Kinect's depth image), so a pixel on ray
    slopes (a, b) lies at (a z, b z, z); no return (0) gives the camera's origin.
    """
    s = int(p["stride"])
    a, b = ray_slopes(
        p["width"], p["height"], math.radians(p["hfov_deg"]), math.radians(p["vfov_deg"]), s
    )
    z = depth_mm[::s, ::s].astype(np.float32) * np.float32(0.001)
    return a * z, b * z, z


def to_floor(x, y, z, mount_height_m: float, tilt_rad: float):
    """Camera-frame coordinates -> (lateral + right, height above the floor, forward).

    A camera pitched up by `tilt` sees its y axis tipped back: up = y cos t + z sin t.
    """
    if tilt_rad == 0.0:
        return x, y + np.float32(mount_height_m), z
    c, s = np.float32(math.cos(tilt_rad)), np.float32(math.sin(tilt_rad))
    return x, y * c + z * s + np.float32(mount_height_m), z * c - y * s


def from_floor(lateral: float, height: float, forward: float, p: dict) -> list[float]:
    """A floor-frame point back in the camera frame [x_right, y_up, z_forward]."""
    up = height - p["mount_height_m"]
    t = math.radians(p["tilt_deg"])
    c, s = math.cos(t), math.sin(t)
    return [lateral, up * c - forward * s, up * s + forward * c]


def project(position, p: dict) -> list[float]:
    """Continuous depth-image pixel [u, v] of a camera-frame point (z > 0)."""
    x, y, z = position
    fx = focal_px(p["width"], math.radians(p["hfov_deg"]))
    fy = focal_px(p["height"], math.radians(p["vfov_deg"]))
    return [p["width"] / 2.0 + fx * x / z, p["height"] / 2.0 - fy * y / z]


# ---------------------------------------------------------------- points and the height map


def above_floor(height: np.ndarray, forward: np.ndarray, p: dict) -> np.ndarray:
    """Points that can be part of a person: above the floor, below the scan top, in range."""
    reach = p["max_range_m"] + p["gather_m"] + p["surface_to_axis_m"]
    return (
        (height >= p["floor_cut_m"])
        & (height <= p["scan_top_m"])
        & (forward >= p["min_range_m"] - p["gather_m"])
        & (forward <= reach)
    )


def map_shape(p: dict) -> tuple[int, int]:
    """(rows along forward, columns across) of the height map."""
    reach = p["max_range_m"] + p["gather_m"] + p["surface_to_axis_m"]
    return int(math.ceil(reach / p["cell_m"])), int(math.ceil(2 * p["half_width_m"] / p["cell_m"]))


def map_cells(lateral: np.ndarray, forward: np.ndarray, p: dict):
    """Row and column (int32) of each point's height-map cell, and which fall on the map."""
    rows_n, cols_n = map_shape(p)
    r = np.floor(forward / p["cell_m"]).astype(np.int32)
    c = np.floor((lateral + p["half_width_m"]) / p["cell_m"]).astype(np.int32)
    inside = (r >= 0) & (r < rows_n) & (c >= 0) & (c < cols_n)
    return r, c, inside


def height_map(rows: np.ndarray, cols: np.ndarray, height: np.ndarray, p: dict) -> np.ndarray:
    """The highest point (m) in each cell (float32 rows x cols); 0 where there is none."""
    shape = map_shape(p)
    flat = np.zeros(shape[0] * shape[1], dtype=np.float32)
    np.maximum.at(flat, rows * shape[1] + cols, height.astype(np.float32))
    return flat.reshape(shape)


def cell_centre(row: int, col: int, p: dict) -> tuple[float, float]:
    """(lateral, forward) of a cell's centre."""
    return (col + 0.5) * p["cell_m"] - p["half_width_m"], (row + 0.5) * p["cell_m"]


def head_cells(hmap: np.ndarray, p: dict) -> list[tuple[int, int]]:
    """Cells highest within the peak window and person-high, highest first, one per
    `merge_m` (greedy: a lower head near a higher one is the same person's shoulder)."""
    k = 2 * int(round(p["peak_window_m"] / p["cell_m"] / 2)) + 1
    peak = cv2.dilate(hmap, np.ones((k, k), np.uint8))
    top = (hmap == peak) & (hmap >= p["min_height_m"]) & (hmap <= p["max_height_m"])
    rows, cols = np.nonzero(top)
    order = np.argsort(-hmap[rows, cols], kind="stable")
    kept: list[tuple[int, int]] = []
    near = (p["merge_m"] / p["cell_m"]) ** 2
    for i in order:
        r, c = int(rows[i]), int(cols[i])
        if all((r - r2) ** 2 + (c - c2) ** 2 >= near for r2, c2 in kept):
            kept.append((r, c))
    return kept


def head_reach(p: dict) -> int:
    """Cells from its head a person's points can lie: the axis is found up to
    `surface_to_axis_m` behind the head, its points (and the isolation ring) around it."""
    reach_m = p["gather_m"] + p["surface_to_axis_m"] + max(p["gather_m"], p["isolation_m"])
    return int(math.ceil(reach_m / p["cell_m"]))


def near_heads(rows, cols, inside, heads, p: dict) -> np.ndarray:
    """Points in the cells a person at one of `heads` can reach (the axis is found up to
    `surface_to_axis_m` behind the head, its points within `gather_m` of that): the few
    points each person's checks then look at, instead of the whole frame's."""
    shape = map_shape(p)
    reach = head_reach(p)
    mask = np.zeros(shape, dtype=bool)
    for r, c in heads:
        mask[max(r - reach, 0) : r + reach + 1, max(c - reach, 0) : c + reach + 1] = True
    near = np.zeros(rows.shape, dtype=bool)
    near[inside] = mask[rows[inside], cols[inside]]
    return near


# ---------------------------------------------------------------- one person


def gather(lateral, forward, centre, radius: float, height=None, top=None) -> np.ndarray:
    """Indices of the points within `radius` of `centre` (lateral, forward) on the floor
    (and, given `height` and `top`, no higher than `top`)."""
    near = (np.abs(lateral - centre[0]) <= radius) & (np.abs(forward - centre[1]) <= radius)
    if height is not None:
        near &= height <= top
    idx = np.nonzero(near)[0]
    d2 = (lateral[idx] - centre[0]) ** 2 + (forward[idx] - centre[1]) ** 2
    return idx[d2 <= radius * radius]


def body_axis(lateral: np.ndarray, forward: np.ndarray, behind_m: float) -> tuple[float, float]:
    """The body's vertical axis: the seen surface's median pushed `behind_m` further along
    the line of sight (the camera sees the front of a round torso, its axis is behind)."""
    sx, sz = float(np.median(lateral)), float(np.median(forward))
    r = math.hypot(sx, sz)
    if r <= 0.0:
        return sx, sz
    return sx + behind_m * sx / r, sz + behind_m * sz / r


def beside_inner_edge(lateral, forward, side: float, p: dict) -> tuple[float, float]:
    """Axis of a body cut by the image's right (side +1) or left (-1) edge: a torso radius
    outwards from the seen part's inner edge (its 5th percentile across the line of
    sight), `surface_to_axis_m` behind the seen surface's median."""
    sx, sz = float(np.median(lateral)), float(np.median(forward))
    r = max(math.hypot(sx, sz), 1e-6)
    ux, uz = sx / r, sz / r  # along the line of sight; (uz, -ux) is across, + right
    across = lateral * uz - forward * ux
    inner = float(np.percentile(across, 95.0 if side < 0 else 5.0))
    a = inner + side * p["torso_radius_m"]
    along = float(np.median(lateral * ux + forward * uz)) + p["surface_to_axis_m"]
    return a * uz + along * ux, -a * ux + along * uz


def across_width(lateral: np.ndarray, forward: np.ndarray, centre) -> float:
    """Extent (m) across the line of sight to `centre`, 5th to 95th percentile."""
    r = math.hypot(*centre)
    across = (lateral * centre[1] - forward * centre[0]) / max(r, 1e-6)
    n = across.size
    k_lo, k_hi = int(0.05 * (n - 1)), int(math.ceil(0.95 * (n - 1)))
    part = np.partition(across, (k_lo, k_hi))
    return float(part[k_hi] - part[k_lo])


def top_width(lateral, height, forward, centre, top: float, p: dict) -> float:
    """Width (m) across the line of sight of everything as high as the head (within
    `top_slice_m` under it) within `isolation_m` of the axis: a head stands alone there,
    no wider than the body's own head-and-shoulders band."""
    idx = gather(lateral, forward, centre, p["isolation_m"], height, top)
    idx = idx[height[idx] >= top - p["top_slice_m"]]
    if idx.size < 2:
        return 0.0
    # the whole extent, not percentiles: a wide thing's corner shows as a one-sided tail
    r = max(math.hypot(*centre), 1e-6)
    across = (lateral[idx] * centre[1] - forward[idx] * centre[0]) / r
    return float(across.max() - across.min())


def largest_gap(heights: np.ndarray) -> float:
    """The tallest empty height interval (m) between the points' lowest and highest."""
    if heights.size < 2:
        return 0.0
    return float(np.diff(np.sort(heights)).max())


def person_at(lateral, height, forward, head, head_top: float, p: dict) -> dict | None:
    """The person whose head is at cell `head`, `head_top` high, or None when the
    cluster is not one. Points higher than the head are a taller thing beside it.

    Returns {"centre": (lateral, forward) of the body axis, "top_m", "low_m" (lowest point
    seen), "width_m" (head-and-shoulders band), "chest_state", "points" (indices of the
    head-and-shoulders band's points)}.
    """
    first = gather(lateral, forward, cell_centre(*head, p), p["gather_m"], height, head_top)
    if first.size < p["min_points"]:
        return None
    top = float(height[first].max())
    band = first[height[first] >= top - p["head_band_m"]]
    centre = body_axis(lateral[band], forward[band], p["surface_to_axis_m"])
    idx = gather(lateral, forward, centre, p["gather_m"], height, head_top)
    if idx.size < p["min_points"]:
        return None
    h = height[idx]
    top = float(h.max())
    band = idx[h >= top - p["head_band_m"]]
    centre = body_axis(lateral[band], forward[band], p["surface_to_axis_m"])
    width = across_width(lateral[band], forward[band], centre)
    low = float(h.min())
    chest = p["chest_ratio"] * top
    if not p["min_height_m"] <= top <= p["max_height_m"]:
        return None
    if not p["min_width_m"] <= width <= p["max_width_m"]:
        return None
    if top_width(lateral, height, forward, centre, top, p) > width + p["isolation_slack_m"]:
        return None  # its top goes on beyond the body: a wide thing (a table, a cupboard)
    inside = gather(lateral, forward, centre, p["torso_radius_m"])
    if np.count_nonzero(height[inside] > top + p["cell_m"]) >= p["min_points"]:
        return None  # something taller stands where the body would be: a part of it
    upper = h[h >= chest - p["chest_visible_m"]]  # the body from its chest up
    if upper.min() > chest + p["chest_visible_m"]:
        return None  # the chest is not seen
    if largest_gap(upper) > p["max_gap_m"]:
        return None  # not one upright body: e.g. a shelf hanging over a low box
    state = "tracked" if low <= p["lower_body_m"] else "inferred"
    return {
        "centre": centre,
        "top_m": top,
        "low_m": low,
        "width_m": width,
        "chest_state": state,
        "points": band,
    }


def chest_hidden(depth_mm: np.ndarray, pixel, chest_z: float, p: dict) -> bool:
    """Something stands in front of the chest: the depth around its pixel (median of a
    5 x 5 patch, no-returns left out) is nearer than the body axis by `occluder_gap_m`.
    A body SDK gives no spine-chest joint then, and the referee reports no body."""
    u, v = int(pixel[0]), int(pixel[1])
    patch = depth_mm[max(v - 2, 0) : v + 3, max(u - 2, 0) : u + 3]
    valid = patch[patch > 0]
    if valid.size == 0:
        return False
    return float(np.median(valid)) * 0.001 < chest_z - p["occluder_gap_m"]


def top_hidden(depth_mm: np.ndarray, person: dict, p: dict) -> bool:
    """Something nearer hides what lies just above the head (a shelf in front): the top
    seen is not the body's top, so its height, and its chest, are unknown."""
    lat, fwd = person["centre"]
    above = from_floor(lat, person["top_m"] + 2 * p["cell_m"], fwd, p)
    u, v = project(above, p)
    if not (0.0 <= u < p["width"] and 0.0 <= v < p["height"]):
        return False
    return chest_hidden(depth_mm, (u, v), above[2], p)


def chest_of(person: dict, p: dict) -> list[float]:
    """Camera-frame spine-chest position [x_right, y_up, z_forward] (m) of a person."""
    lat, fwd = person["centre"]
    return from_floor(lat, p["chest_ratio"] * person["top_m"], fwd, p)


# ---------------------------------------------------------------- the whole frame


def detect_people(depth_mm: np.ndarray, p: dict) -> list[dict]:
    """Every person in a depth frame (uint16 mm): {"position", "pixel", "chest_state",
    "top_m", "width_m"}, nearest first, at most `max_bodies`."""
    x, y, z = back_project(depth_mm, p)
    lateral, height, forward = to_floor(x, y, z, p["mount_height_m"], math.radians(p["tilt_deg"]))
    keep = np.flatnonzero(above_floor(height, forward, p) & (z > 0))
    lateral, height, forward = (v.reshape(-1)[keep] for v in (lateral, height, forward))
    row, column = np.divmod(keep, z.shape[1])
    rows, cols, inside = map_cells(lateral, forward, p)
    hmap = height_map(rows[inside], cols[inside], height[inside], p)
    heads = head_cells(hmap, p)
    near = near_heads(rows, cols, inside, heads, p)
    lateral, height, forward = lateral[near], height[near], forward[near]
    row, column, cell_r, cell_c = row[near], column[near], rows[near], cols[near]
    reach = head_reach(p)
    edge = z.shape[1] - 1
    found: list[dict] = []
    for head in heads:
        # this head's own neighbourhood: its checks look at a few hundred points, not all
        local = np.flatnonzero(
            (np.abs(cell_r - head[0]) <= reach) & (np.abs(cell_c - head[1]) <= reach)
        )
        person = person_at(
            lateral[local], height[local], forward[local], head, float(hmap[head]), p
        )
        if person is None or any(
            math.dist(person["centre"], f["centre"]) < p["merge_m"] for f in found
        ):
            continue
        band = local[person.pop("points")]
        if row[band].min() == 0:
            continue  # cut by the image's top: a wall, or a person too near to see whole
        image_cols = column[band]
        if image_cols.min() == 0 or image_cols.max() == edge:
            # cut by the image's side: the middle lies a torso radius out from the inner edge
            side = 1.0 if image_cols.max() == edge else -1.0
            person["centre"] = beside_inner_edge(lateral[band], forward[band], side, p)
        position = chest_of(person, p)
        if not p["min_range_m"] <= position[2] <= p["max_range_m"]:
            continue
        pixel = project(position, p)
        if not (0.0 <= pixel[0] <= p["width"] and 0.0 <= pixel[1] <= p["height"]):
            continue
        if chest_hidden(depth_mm, pixel, position[2], p):
            continue
        if top_hidden(depth_mm, person, p):
            continue
        found.append({**person, "position": position, "pixel": pixel})
    found.sort(key=lambda f: f["position"][2])
    return found[: int(p["max_bodies"])]


# ---------------------------------------------------------------- tracking


def camera_pose(odometry: dict | None, turntable: dict | None, mount_forward_m: float):
    """(x, y, yaw) of the depth camera in the odometry frame; the camera frame's own origin
    (0, 0, pi/2: forward = +y) when either is missing."""
    if odometry is None or turntable is None:
        return 0.0, 0.0, math.pi / 2
    yaw = float(odometry["yaw"]) + float(turntable["angle"])
    x = float(odometry["x"]) + mount_forward_m * math.cos(yaw)
    y = float(odometry["y"]) + mount_forward_m * math.sin(yaw)
    return x, y, yaw


def to_track_frame(centre, pose) -> tuple[float, float]:
    """A floor-frame (lateral + right, forward) point in the tracking frame of `pose`."""
    lat, fwd = centre
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    return x + fwd * c + lat * s, y + fwd * s - lat * c


class Track:
    """One person followed over frames on the floor plane (tracking frame)."""

    def __init__(self, xy, t: float):
        self.xy = np.asarray(xy, dtype=float)
        self.v = np.zeros(2)
        self.t = t
        self.hits, self.misses = 1, 0
        self.id: int | None = None  # given when confirmed

    def predict(self, t: float) -> np.ndarray:
        return self.xy + self.v * max(t - self.t, 0.0)

    def update(self, xy, t: float, gain: float, max_speed: float) -> None:
        xy = np.asarray(xy, dtype=float)
        dt = t - self.t
        if dt > 1e-6:
            step_v = (xy - self.xy) / dt
            self.v = (1.0 - gain) * self.v + gain * step_v
            speed = float(np.hypot(*self.v))
            if speed > max_speed:
                self.v *= max_speed / speed
        self.xy, self.t = xy, t
        self.hits += 1
        self.misses = 0


def associate(predicted: list[np.ndarray], measured: list, gate_m: float) -> list[tuple[int, int]]:
    """(track, detection) pairs, nearest pair first, each at most once, within the gate."""
    pairs = []
    for i, a in enumerate(predicted):
        for j, b in enumerate(measured):
            d = math.dist(a, b)
            if d <= gate_m:
                pairs.append((d, i, j))
    pairs.sort()
    used_t, used_d, out = set(), set(), []
    for _, i, j in pairs:
        if i not in used_t and j not in used_d:
            used_t.add(i)
            used_d.add(j)
            out.append((i, j))
    return out


class Tracker:
    """Stable ids: births after `birth_hits` frames in a row, deaths after `death_misses`."""

    def __init__(self, p: dict):
        self.p = p
        self.tracks: list[Track] = []
        self.next_id = 1

    def step(self, points: list, t: float) -> list[int | None]:
        """Feed one frame's detections (tracking-frame points); the reported id of each
        (None while its track is not yet confirmed)."""
        p = self.p
        pairs = associate([tr.predict(t) for tr in self.tracks], points, p["gate_m"])
        ids: list[int | None] = [None] * len(points)
        matched = set()
        for i, j in pairs:
            tr = self.tracks[i]
            tr.update(points[j], t, p["velocity_gain"], p["max_speed_mps"])
            matched.add(i)
            if tr.id is None and tr.hits >= p["birth_hits"]:
                tr.id, self.next_id = self.next_id, self.next_id + 1
            ids[j] = tr.id
        survivors = []
        for i, tr in enumerate(self.tracks):
            if i not in matched:
                tr.misses += 1
                # a track never confirmed dies at its first miss: births need hits in a row
                if tr.id is None or tr.misses > p["death_misses"]:
                    continue
            survivors.append(tr)
        taken = {j for _, j in pairs}
        for j, xy in enumerate(points):
            if j not in taken:
                tr = Track(xy, t)
                if p["birth_hits"] <= 1:
                    tr.id, self.next_id = self.next_id, self.next_id + 1
                    ids[j] = tr.id
                survivors.append(tr)
        self.tracks = survivors
        return ids


# ---------------------------------------------------------------- the service


def body_message(detections: list[dict], ids: list[int | None]) -> dict:
    """kinect/bodies: the confirmed bodies, left to right in the image (as the referee)."""
    bodies = [
        {
            "id": int(i),
            "pixel": [float(d["pixel"][0]), float(d["pixel"][1])],
            "position": [float(v) for v in d["position"]],
            "chest_state": d["chest_state"],
        }
        for d, i in zip(detections, ids, strict=True)
        if i is not None
    ]
    bodies.sort(key=lambda b: b["pixel"][0])
    return {"bodies": bodies}


class Logic(ParamLogic):
    """`kinect/depth` (+ `state/odometry`, `state/turntable` for the tracking frame) ->
    `kinect/bodies`."""

    name = "people"

    def __init__(self, params: dict | None = None):
        # the service's life, not one trial's: odometry or head angles refused
        self.counters = {"refused_input": 0}
        super().__init__(params)

    def reset(self, seed: int = 0, overrides: dict | None = None) -> None:
        self.trial_params(overrides)
        self.tracker = Tracker(self.p)

    def bodies(self, depth_mm: np.ndarray, odometry, turntable, t: float) -> dict:
        detections = detect_people(depth_mm, self.p)
        pose = camera_pose(odometry, turntable, self.p["mount_forward_m"])
        points = [to_track_frame(d["centre"], pose) for d in detections]
        return body_message(detections, self.tracker.step(points, t))

    def step(self, inputs: dict, t: float) -> dict:
        frame = inputs.get("kinect/depth")
        if frame is None:
            return {}
        image = configured_depth_image(frame, self.p)
        odo, head = self.plausible_pose(inputs.get("state/odometry"), inputs.get("state/turntable"))
        return {"kinect/bodies": self.bodies(image, odo, head, t)}

    def plausible_pose(self, odometry, turntable):
        """Odometry and head angle, each None when no sensor can have measured it (a yaw and
        a head angle of 1e308 summed to inf and math.cos raised: the hostile-input fuzz),
        counted."""
        inputs = {"state/odometry": odometry, "state/turntable": turntable}
        kept, refused = plausible.refuse_implausible(inputs, self.p)
        self.counters["refused_input"] += len(refused)
        return kept["state/odometry"], kept["state/turntable"]
