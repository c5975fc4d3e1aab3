"""Subject locking: the IR marker mapped into the depth view, the nearest body (eq 4-8).

Beyond the paper (docs/model.md, section 1): a gate (no lock when the nearest body is farther
than `gate_px` from the mapped marker, or farther than `gate_m` metres across the line of
sight at that body's range: how = "gated"; pixels alone cannot separate a subject close by
from a decoy 0.7 m beside her far away), a hold (while the marker is hidden,
the same tracking id stays locked for up to `hold_s` after the last marker lock: how =
"hold"; a body with a new id needs the marker again), a range gate (a body's range must
match the vest's, from the pixel gap of its two LED rings, or with one ring in view from
that ring's row (a level camera at a known height): a decoy in front of her overlaps her
marker in the image; and with the vest's range known, the body that fits both the marker's
place and that range best is locked, vest_fit_costs, not the nearest in pixels: with two LEDs
of one azimuth in view the marker sits on her vest's edge) and the `angular` mapping mode.

Precedence: a visible marker always decides (marker, gated or none); the hold applies only
while the marker is hidden (or its message missing).

Angular mode: marker pixel -> IR bearing and elevation (pinhole) -> plus the IR camera's
mounting yaw and pitch -> depth pixel. It ignores the few cm of parallax between the two
cameras (about 1 deg at 2 m), so it is right at every distance up to that.
"""

from __future__ import annotations

import math

import numpy as np

from services.common.bodies import normalise_bodies
from services.common.optics import focal_px
from services.common.params import ParamLogic
from services.common.smallstats import median
from services.locker.calibration import calibration_offset, load_calibration


def marker_in_depth_view(m, m_0, s) -> np.ndarray:
    """Eq 6: m_k = s * (m - m_0), element-wise (IR midpoint frame -> depth midpoint frame)."""
    return np.asarray(s, dtype=float) * calibration_offset(m, m_0)


def marker_in_depth_view_angular(m, ir_size, ir_fov, depth_size, depth_fov, yaw, pitch):
    """Angular mapping of a midpoint-frame IR pixel into the depth view's midpoint frame."""
    m = np.asarray(m, dtype=float)
    ir_f = np.array([focal_px(ir_size[0], ir_fov[0]), focal_px(ir_size[1], ir_fov[1])])
    k_f = np.array([focal_px(depth_size[0], depth_fov[0]), focal_px(depth_size[1], depth_fov[1])])
    angles = np.arctan(-m / ir_f) + np.array([yaw, pitch])  # bearing (+ left), elevation (+ up)
    return -k_f * np.tan(angles)


def body_distances(body_offsets, m_k) -> np.ndarray:
    """Eq 7: d_j = ||b_j - m_k|| for each body's midpoint-frame pixel b_j."""
    offsets = np.asarray(body_offsets, dtype=float).reshape(-1, 2)
    return np.linalg.norm(offsets - np.asarray(m_k, dtype=float), axis=1)


def locked_subject(distances) -> int | None:
    """Eq 8: j* = argmin_j d_j (the first on a tie); None without bodies."""
    distances = np.asarray(distances, dtype=float)
    return None if distances.size == 0 else int(np.argmin(distances))


def gap_metres(distance_px: float, range_m: float, focal: float) -> float:
    """A pixel gap in the depth view as metres across the line of sight at range_m."""
    return float(distance_px) * float(range_m) / focal


def gated(distance_px: float, range_m: float, focal: float, gate_px: float, gate_m: float) -> bool:
    """No lock: the nearest body is too far from the marker, in pixels or in metres."""
    return distance_px > gate_px or gap_metres(distance_px, range_m, focal) > gate_m


def ring_gaps(blobs, max_slant: float, min_gap_px: float) -> np.ndarray:
    """Vertical gaps (px) between blob pairs stacked one above the other: the two LED rings
    of the vest at one azimuth. A pair counts when |dx| <= max_slant * |dy| and |dy| is at
    least min_gap_px; pairs from neighbouring azimuths lean much more (about 0.4 for the
    referee's vest at any range), and blobs of one ring lie level."""
    points = np.asarray(blobs, dtype=float).reshape(-1, 2)
    dx = np.abs(points[:, None, 0] - points[None, :, 0])
    dy = np.abs(points[:, None, 1] - points[None, :, 1])
    upper = np.triu(np.ones(dx.shape, dtype=bool), 1)
    stacked = upper & (dy >= min_gap_px) & (dx <= max_slant * dy)
    return dy[stacked]


def vest_depth(blobs, spacing_m: float, focal_y_px: float, max_slant: float, min_gap_px: float):
    """Depth (m, along the optical axis) of the vest from its rings' pixel gap (level
    pinhole): z = f_y * spacing / gap, with the median gap; None when no pair is stacked."""
    gaps = ring_gaps(blobs, max_slant, min_gap_px)
    if gaps.size == 0:
        return None
    return float(focal_y_px * spacing_m / median(gaps))


def ring_depths(blobs, drops_m, focal_y_px: float, centre_y_px: float, min_px: float) -> list:
    """Depths (m, along the optical axis) the vest may be at when one ring only is in view:
    a ring `drop` metres below the (level) camera shows `f_y * drop / z` px below the image
    centre, so each ring it may be gives one depth, from the blobs' median row."""
    rows = np.asarray(blobs, dtype=float).reshape(-1, 2)[:, 1]
    if rows.size == 0:
        return []
    below = median(rows) - centre_y_px
    if abs(below) < min_px:
        return []
    return [focal_y_px * d / below for d in drops_m if d * below > 0]


def depth_to_range(depth_m: float, u_px: float, centre_x_px: float, focal_x_px: float) -> float:
    """Range (m) of a point at this depth seen in column u: z * sqrt(1 + ((u - c_x) / f_x)^2).
    At 29 deg off the axis the depth is 13 % short of the range."""
    return depth_m * math.hypot(1.0, (u_px - centre_x_px) / focal_x_px)


def range_fits(body_range_m: float, led_ranges, gate_m: float, gate_frac: float) -> bool:
    """A body can wear the vest seen: its range within gate_m + gate_frac * r of one of the
    ranges r the vest may be at (always, when there is none)."""
    if not led_ranges:
        return True
    return any(abs(body_range_m - r) <= gate_m + gate_frac * r for r in led_ranges)


def range_miss(body_range_m: float, led_ranges) -> float:
    """How far (m) a body's range lies from the nearest range the vest may be at."""
    return min(abs(body_range_m - r) for r in led_ranges)


def vest_fit_costs(distances_px, ranges_m, led_ranges, focal: float, p: dict) -> np.ndarray:
    """Per body, how badly it fits the vest seen: (gap across the line of sight / gate_m)^2
    + (range miss / range tolerance)^2, the tolerance range_gate_m + range_gate_frac * r.
    With two LEDs of one azimuth in view the marker lies on her vest's edge, and a decoy
    half a metre behind her can be nearer it in pixels: her range tells the two apart."""
    costs = []
    for d, r in zip(distances_px, ranges_m, strict=True):
        across = gap_metres(d, r, focal) / p["gate_m"]
        miss = range_miss(r, led_ranges) / (p["range_gate_m"] + p["range_gate_frac"] * r)
        costs.append(across * across + miss * miss)
    return np.asarray(costs, dtype=float)


def target_cell(u: float, width: float, cells: int) -> float:
    """Decider target position p of continuous depth column u, in cells: u * n / W_k - 0.5.

    Cell i's centre is at p = i, so p is clipped to [0, n-1]. Kept continuous: rounding a
    subject dead ahead (u = W_k / 2, p = n/2 - 0.5) to a whole cell would put her in one
    half and tip every symmetric scene to that side by eq 19.
    """
    return float(min(max(u * cells / width - 0.5, 0.0), cells - 1.0))


def within(values, low: float, high: float) -> bool:
    """Every number of `values` (any nesting) lies in [low, high]."""
    array = np.asarray(values, dtype=float)
    return bool(np.all((array >= low) & (array <= high)))


def plausible_body(body: dict, width: int, height: int, max_m: float) -> bool:
    """A body the depth camera can have tracked: its chest pixel within one image size of
    the view (an inferred joint may lie a little outside), each coordinate of its position
    within max_m. The codec passes any finite number; a body at 1e300 m overflowed the
    range and distance norms (the fuzz's RuntimeWarnings)."""
    u, v = body["pixel"]
    return (
        -width <= u <= 2 * width
        and -height <= v <= 2 * height
        and within(body["position"], -max_m, max_m)
    )


def plausible_marker(marker: dict, width: int, height: int) -> bool:
    """A marker the IR camera can have seen: its blobs (raw px) within one image size of the
    frame, its centroid (midpoint frame) within 1.5 image sizes of the centre."""
    blobs = marker.get("blobs") or []
    return within(blobs, -max(width, height), 2 * max(width, height)) and within(
        marker["centroid"], -1.5 * max(width, height), 1.5 * max(width, height)
    )


def subject_body(body: dict | None, how: str, marker_visible: bool, distance, cells, width):
    """The `locker/subject` body for `body` (a normalised body) or no lock."""
    locked = body is not None
    return {
        "locked": locked,
        "id": body["id"] if locked else None,
        "pixel": list(body["pixel"]) if locked else None,
        "offset": list(body["offset"]) if locked else None,
        "bearing": float(body["bearing"]) if locked else None,
        "range_m": float(body["range_m"]) if locked else None,
        "distance_px": None if distance is None else float(distance),
        "how": how,
        "marker_visible": bool(marker_visible),
        "cell": target_cell(body["pixel"][0], width, cells) if locked else None,
        "chest_state": body["chest_state"] if locked else None,
        "suspects": [],
    }


def suspects(bodies: list[dict], locked_id) -> list[dict]:
    """Bodies other than the locked one whose chest the camera infers: a child behind a sofa
    (head and shoulders in sight, her vest hidden) shows as one, so the state machine can
    drive where her chest and vest would show. A body with its chest in sight and no vest
    on it is somebody else."""
    return [
        {"id": b["id"], "bearing": float(b["bearing"]), "range_m": float(b["range_m"])}
        for b in bodies
        if b["chest_state"] == "inferred" and b["id"] != locked_id
    ]


def default_scale(p: dict) -> list[float]:
    """s without a calibration or `scale`: the focal-length ratio f_k / f_a per axis.

    With two pinholes on one axis this is what eq 5 measures; it equals the size ratio
    W_k / W_a only when both fields of view are the same.
    """
    fov = {
        k: math.radians(p[k])
        for k in ("ir_hfov_deg", "ir_vfov_deg", "depth_hfov_deg", "depth_vfov_deg")
    }
    return [
        focal_px(p["depth_width"], fov["depth_hfov_deg"])
        / focal_px(p["ir_width"], fov["ir_hfov_deg"]),
        focal_px(p["depth_height"], fov["depth_vfov_deg"])
        / focal_px(p["ir_height"], fov["ir_vfov_deg"]),
    ]


class Logic(ParamLogic):
    """`airmt/marker` + `kinect/bodies` -> `locker/subject`."""

    name = "locker"

    def __init__(self, params: dict | None = None):
        # the service's life, not one trial's: bodies and markers no camera can have seen
        self.counters = {"implausible_body": 0, "implausible_marker": 0}
        super().__init__(params)

    def reset(self, seed: int = 0, overrides: dict | None = None) -> None:
        p = self.trial_params(overrides)
        if p["mapping"] not in ("linear", "angular"):
            raise ValueError(f"locker: mapping must be linear or angular, not {p['mapping']!r}")
        if p["calibration"]:
            p.update(load_calibration(p["calibration"]))
        self.m0 = np.asarray(p["m0"], dtype=float)
        self.scale = np.asarray(p["scale"] or default_scale(p), dtype=float)
        self.ir_size = (p["ir_width"], p["ir_height"])
        self.ir_fov = (math.radians(p["ir_hfov_deg"]), math.radians(p["ir_vfov_deg"]))
        self.depth_size = (p["depth_width"], p["depth_height"])
        self.depth_fov = (math.radians(p["depth_hfov_deg"]), math.radians(p["depth_vfov_deg"]))
        self.yaw, self.pitch = math.radians(p["ir_yaw_deg"]), math.radians(p["ir_pitch_deg"])
        self.held_id = None  # tracking id of the last marker lock
        self.held_t = -math.inf  # time of the last marker lock, s

    def map_marker(self, centroid) -> np.ndarray:
        """Marker centroid (IR midpoint frame) -> m_k (depth midpoint frame) by the mode."""
        if self.p["mapping"] == "linear":
            return marker_in_depth_view(centroid, self.m0, self.scale)
        geometry = (self.ir_size, self.ir_fov, self.depth_size, self.depth_fov)
        return marker_in_depth_view_angular(centroid, *geometry, self.yaw, self.pitch)

    def _out(self, body, how, visible, distance=None) -> dict:
        return subject_body(body, how, visible, distance, self.p["cells"], self.p["depth_width"])

    def led_ranges(self, blobs) -> list:
        """Ranges her body may be at, from her vest's LED rings: one from the gap of the two
        when both are in view, else one per ring from its row ([] when the gate is off);
        each depth turned into a range, plus the vest-to-body depth."""
        p = self.p
        heights = sorted(p["vest_ring_heights_m"])
        if len(heights) != 2 or not blobs:
            return []
        (width, height), (hfov, vfov) = self.ir_size, self.ir_fov
        focal_y = focal_px(height, vfov)
        gap = vest_depth(
            blobs, heights[1] - heights[0], focal_y, p["ring_slant"], p["ring_min_gap_px"]
        )
        if gap is not None:
            depths = [gap]
        else:
            drops = [p["ir_camera_height_m"] - h for h in heights]
            depths = ring_depths(blobs, drops, focal_y, height / 2.0, p["ring_min_gap_px"])
        u = median(np.asarray(blobs, dtype=float).reshape(-1, 2)[:, 0])
        focal_x = focal_px(width, hfov)
        return [depth_to_range(z, u, width / 2.0, focal_x) + p["vest_to_body_m"] for z in depths]

    def lock_by_marker(self, centroid, bodies: list[dict], t: float, blobs=()) -> dict:
        """Eq 6-8 among the bodies at the vest's range, with the gate; a marker lock restarts
        the hold. A decoy standing in front of her overlaps her marker in the image: only
        his range tells him apart. With the vest's range known, the body that fits both
        the marker's place and that range best is taken (vest_fit_costs), else eq 8."""
        self.held_id = None
        led = self.led_ranges(blobs)
        gate, frac = self.p["range_gate_m"], self.p["range_gate_frac"]
        bodies = [b for b in bodies if range_fits(b["range_m"], led, gate, frac)]
        distances = body_distances([b["offset"] for b in bodies], self.map_marker(centroid))
        focal = focal_px(self.depth_size[0], self.depth_fov[0])
        if led and len(bodies) > 1:
            ranges = [b["range_m"] for b in bodies]
            j = locked_subject(vest_fit_costs(distances, ranges, led, focal, self.p))
        else:
            j = locked_subject(distances)
        if j is None:
            return self._out(None, "none", True)
        distance = distances[j]
        if gated(distance, bodies[j]["range_m"], focal, self.p["gate_px"], self.p["gate_m"]):
            return self._out(None, "gated", True, distance)
        self.held_id, self.held_t = bodies[j]["id"], t
        return self._out(bodies[j], "marker", True, distance)

    def lock_by_hold(self, bodies: list[dict], t: float) -> dict:
        """Marker hidden: the same tracking id, for up to hold_s after the last marker lock."""
        same = [b for b in bodies if b["id"] == self.held_id]
        if self.held_id is None or not same or t - self.held_t > self.p["hold_s"]:
            self.held_id = None
            return self._out(None, "none", False)
        return self._out(same[0], "hold", False)

    def snapshot(self):
        """What a step may change, to put back when it raised (see ServiceShell)."""
        return self.held_id, self.held_t

    def restore(self, saved) -> None:
        self.held_id, self.held_t = saved

    def plausible_bodies(self, message: dict | None) -> list[dict]:
        """The message's bodies the camera can have tracked (the others counted, left out)."""
        p = self.p
        raw = [] if message is None else message["bodies"]
        size = (p["depth_width"], p["depth_height"], p["body_max_m"])
        kept = [b for b in raw if plausible_body(b, *size)]
        self.counters["implausible_body"] += len(raw) - len(kept)
        return kept

    def visible_marker(self, marker: dict | None) -> bool:
        """The marker is visible and could have been seen (an implausible one is counted and
        taken as hidden)."""
        if marker is None or not marker["visible"] or marker["centroid"] is None:
            return False
        if not plausible_marker(marker, self.p["ir_width"], self.p["ir_height"]):
            self.counters["implausible_marker"] += 1
            return False
        return True

    def step(self, inputs: dict, t: float) -> dict:
        p = self.p
        marker = inputs.get("airmt/marker")
        bodies = normalise_bodies(
            self.plausible_bodies(inputs.get("kinect/bodies")),
            p["depth_width"],
            p["depth_height"],
            self.depth_fov[0],
        )
        if self.visible_marker(marker):
            blobs = marker.get("blobs") or ()
            out = self.lock_by_marker(marker["centroid"], bodies, t, blobs)
        else:
            out = self.lock_by_hold(bodies, t)
        out["suspects"] = suspects(bodies, out["id"])
        return {"locker/subject": out}
