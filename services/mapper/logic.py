"""Mapper: depth image, ultrasonic ring, head angle and odometry -> a rolling occupancy grid.

The grid is square, `size_m` on a side in `resolution_m` cells, in the odometry frame, and
follows the robot: when the robot is more than `recentre_m` from its centre it shifts by whole
cells, so what stays inside is kept. Cell [j, i] (row j, column i) covers
x in origin_x + [i, i + 1) * res and y in origin_y + [j, j + 1) * res (Nav2's row-major order:
index = j * width + i).

Two log-odds layers, one per sensor, because each sees only part of the body's band (the
heights from `floor_margin_m` to `body_height_m`): the ring at its beam height (0.2 m), the
depth camera over heights that grow with distance. A sensor clears only what it saw: the ring
clears the ring layer (its beam passes under a table top, which must stay marked); the depth
camera clears both, but only where it sees the whole band (see `full_band_m`). A cell's cost is
the larger layer's: an obstacle either sensor saw wins.

Heights: `top` holds the highest band point the depth camera put in each cell since the cell
was last seen free (or cleared for a person). The message's `top` gives it, in cm, for the
cells the depth camera holds lethal, and 255 for a lethal cell whose height is not known (the
ring alone marked it): the camera, 0.9 m up, sees over a sofa's seat or a low cabinet to a
chest behind, and the decider's line of sight passes over what is lower than it (docs/mapper.md).

Depth. The head only yaws and the camera is level, so each image column is a vertical plane
through the camera at the column's bearing. A pixel at forward depth z lies at horizontal range
z * sqrt(1 + a^2) (a = the column's x/z slope) and height mount + z * s (s = the row's y/z slope).
Points in the band mark their cells. Free space, per column: the nearest band point of the
column (or, without one, the farthest return) bounds what the column saw through. Beyond
`full_band_m` the view spans the whole band, so cells of the column's plane nearer than that
bound were seen empty at every height; nearer cells are seen only partly and are not cleared.
(A 2-D grid cannot clear a cell along a ray passing over a table top: the ray says nothing of
the table's height. Clearing by the whole band keeps the table.) A column with zero pixels where
the floor or an obstacle must return (something nearer than the camera's minimum range, or
dropouts) clears nothing.

People (kinect/bodies) move: cells within `body_clear_m` of a tracked body are not marked and
are cleared (log-odds held at or below 0). Everything a sensor could observe now fades toward
unknown with the time constant `decay_s`; what no sensor can observe now keeps its evidence (the
blind-disc hold): Nav2's obstacle layer clears only by observation, and a robot that came too
near an obstacle for its sensors must not forget it for that alone. Unobservable: the depth
layer's cells within `depth_min_m` of the camera (it reads nothing nearer), and the ring layer's
cells there that no ring cone reaches this tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from services.common.bodies import bodies_xy, camera_xy
from services.common.optics import focal_px
from services.common.params import ParamLogic
from services.mapper.align import (
    IDENTITY,
    budget_after_turn,
    drift_of,
    keyframe,
    nearest_per_column,
    odom_view,
    profile_costs,
    search_angles,
    to_map,
    turned_about,
    within,
)

FREE, LETHAL, UNKNOWN = 0, 254, 255


# ---------------------------------------------------------------- the grid's place


def grid_cells(size_m: float, resolution_m: float) -> int:
    """Cells on a side of the square grid."""
    return int(round(size_m / resolution_m))


def centred_origin(x: float, y: float, n: int, res: float) -> tuple[float, float]:
    """Origin (m) of cell (0, 0) that puts the robot at (x, y) in cell (n // 2, n // 2)."""
    return (math.floor(x / res) - n // 2) * res, (math.floor(y / res) - n // 2) * res


def cell_of(x, y, origin, res: float):
    """(i, j) integer cell indices (column, row) of odom points (x, y); may be off the grid."""
    i = np.floor((np.asarray(x) - origin[0]) / res).astype(np.int64)
    j = np.floor((np.asarray(y) - origin[1]) / res).astype(np.int64)
    return i, j


def needs_recentre(x: float, y: float, origin, n: int, res: float, recentre_m: float) -> bool:
    """The robot is more than recentre_m (in x or y) from the grid's centre."""
    cx, cy = origin[0] + n * res / 2.0, origin[1] + n * res / 2.0
    return abs(x - cx) > recentre_m or abs(y - cy) > recentre_m


def shift_layer(layer: np.ndarray, di: int, dj: int) -> np.ndarray:
    """The layer seen from an origin moved by (di, dj) cells: new[j, i] = old[j + dj, i + di];
    cells that come in are unknown (0)."""
    n_rows, n_cols = layer.shape
    out = np.zeros_like(layer)
    src_j = slice(max(dj, 0), min(n_rows + dj, n_rows))
    dst_j = slice(max(-dj, 0), min(n_rows - dj, n_rows))
    src_i = slice(max(di, 0), min(n_cols + di, n_cols))
    dst_i = slice(max(-di, 0), min(n_cols - di, n_cols))
    if src_j.start < src_j.stop and src_i.start < src_i.stop:
        out[dst_j, dst_i] = layer[src_j, src_i]
    return out


def flat_index(i, j, n: int) -> np.ndarray:
    """Flat cell index j * n + i of the points (i, j) that are on the n x n grid."""
    inside = (i >= 0) & (i < n) & (j >= 0) & (j < n)
    return (j * n + i)[inside]


def points_index(x: np.ndarray, y: np.ndarray, origin, res: float, n: int) -> np.ndarray:
    """flat_index(cell_of(x, y)) of odom points, with the floors kept in floating point
    (whole numbers: the same cells) so that no integer copies are made."""
    i = np.floor((x - origin[0]) / res)
    j = np.floor((y - origin[1]) / res)
    inside = (i >= 0) & (i < n) & (j >= 0) & (j < n)
    j *= n
    j += i
    return j[inside].astype(np.intp)


def free_not_hit(n: int, free_idx: np.ndarray, hit_idx: np.ndarray) -> np.ndarray:
    """The free cells of one frame that no hit of the frame fell in (a hit wins in its cell);
    repeats kept: evidence is added once per cell per frame all the same."""
    hit = np.zeros(n * n, dtype=bool)
    hit[hit_idx] = True
    return free_idx[~hit[free_idx]]


def add_once(layer: np.ndarray, cells: np.ndarray, change) -> None:
    """Add change to each listed cell of the layer once, however often it is listed (a
    fancy-indexed += reads every listed cell before it writes: a repeat gets no second add)."""
    layer.reshape(-1)[cells] += change


def prefix_samples(samples: np.ndarray, reach: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ray, k) of every sample k (ascending `samples`) short of each ray's reach: the same
    pairs, in the same order, as np.nonzero(samples[None, :] < reach[:, None])."""
    count = np.searchsorted(samples, reach, side="left")
    ray = np.repeat(np.arange(reach.size), count)
    first = np.cumsum(count) - count
    return ray, np.arange(ray.size) - np.repeat(first, count)


def evidence_table(l_hit: float, l_free: float) -> np.ndarray:
    """Log-odds change per frame mark (untouched, free, hit)."""
    return np.array([0.0, -l_free, l_hit], dtype=np.float32)


# ---------------------------------------------------------------- depth camera tables


@dataclass(frozen=True)
class DepthTables:
    """What is fixed for a camera: the sampled pixels' slopes and the free-space samples."""

    rows: np.ndarray  # (R,) image rows sampled
    cols: np.ndarray  # (C,) image columns sampled
    slope_up: np.ndarray  # (R, 1) y/z slope of each sampled row (+ up)
    bearing: np.ndarray  # (C,) head-frame bearing of each sampled column (+ left)
    range_per_z: np.ndarray  # (C,) horizontal range per metre of forward depth: sqrt(1 + a^2)
    must_return: np.ndarray  # (R,) rows whose ray meets the floor within clear_max
    free_d: np.ndarray  # (K,) horizontal distances sampled along a column's plane for clearing
    band_lo: np.ndarray  # (R, C) uint16 mm: a sampled pixel is in the band when its raw depth
    band_hi: np.ndarray  # (R, C) uint16 mm: lies in [band_lo, band_hi] (see band_bounds)
    stop_lo: np.ndarray  # (R, C) uint16 mm: ... and stops its column's clearing when it lies
    stop_hi: np.ndarray  # (R, C) uint16 mm: in [stop_lo, stop_hi] (the band to clear_max_m)
    col_of: np.ndarray  # (R * C,) the column of each sampled pixel in flat (row-major) order


def full_band_m(mount_m: float, floor_m: float, top_m: float, vfov: float, min_m: float) -> float:
    """Horizontal distance from which the view spans the whole band [floor_m, top_m] (and the
    camera's minimum range is passed)."""
    half = math.tan(vfov / 2.0)
    return max(min_m, (mount_m - floor_m) / half, (top_m - mount_m) / half)


def depth_tables(p: dict, min_range_m: float = 0.5) -> DepthTables:
    w, h, s = p["width_px"], p["height_px"], p["stride_px"]
    hfov, vfov = math.radians(p["hfov_deg"]), math.radians(p["vfov_deg"])
    rows, cols = np.arange(s // 2, h, s), np.arange(s // 2, w, s)
    slope_up = (h / 2.0 - (rows + 0.5)) / focal_px(h, vfov)
    a = (w / 2.0 - (cols + 0.5)) / focal_px(w, hfov)
    # a row returns for sure when it meets the floor within clear_max (a row above may
    # legitimately read nothing: a wall beyond the camera's 8 m)
    must = slope_up <= -p["mount_height_m"] / p["clear_max_m"]
    near = full_band_m(
        p["mount_height_m"], p["floor_margin_m"], p["body_height_m"], vfov, min_range_m
    )
    step = p["resolution_m"] / 2.0
    free_d = np.arange(near, p["clear_max_m"], step)
    t = DepthTables(
        rows=rows,
        cols=cols,
        slope_up=slope_up[:, None],
        bearing=np.arctan(a),
        range_per_z=np.sqrt(1.0 + a * a),
        must_return=must,
        free_d=free_d,
        band_lo=np.zeros((0, 0), dtype=np.uint16),
        band_hi=np.zeros((0, 0), dtype=np.uint16),
        stop_lo=np.zeros((0, 0), dtype=np.uint16),
        stop_hi=np.zeros((0, 0), dtype=np.uint16),
        col_of=np.tile(np.arange(cols.size), rows.size),
    )
    lo, hi = band_bounds(t, p, p["mark_max_m"])
    stop_lo, stop_hi = band_bounds(t, p, p["clear_max_m"]) if clears_past_marking(p) else (lo, hi)
    return replace(t, band_lo=lo, band_hi=hi, stop_lo=stop_lo, stop_hi=stop_hi)


def face_scan(cols: np.ndarray, rows: np.ndarray, ranges: np.ndarray, t: DepthTables):
    """(C,) each column's nearest band point (m), where it is a face of something: inf for a
    column without one, or whose nearest lies on the lowest sampled row, where the view's lower
    edge cuts a table top seen from above (the point slides over the top as the robot moves)."""
    scan = nearest_per_column(cols, ranges, t.cols.size)
    nearest = ranges == scan[cols]
    cut = np.zeros(t.cols.size, dtype=bool)
    cut[cols[nearest & (rows == t.rows.size - 1)]] = True
    return np.where(cut, np.inf, scan)


def clears_past_marking(p: dict) -> bool:
    """Depth clears farther than it marks: band points between end a clearing unmarked."""
    return p["clear_max_m"] > p["mark_max_m"]


def mm_to_m(depth_mm) -> np.ndarray:
    """Forward depth (m, float32) of raw depth values (mm); 0 stays 0 (no return)."""
    return np.asarray(depth_mm).astype(np.float32) * np.float32(0.001)


def band_bounds(t: DepthTables, p: dict, reach_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Per sampled pixel, the raw depths (mm, uint16) [lo, hi] that `in_band` calls band
    points within reach_m (mark_max_m: the obstacles; clear_max_m: what stops a clearing).

    in_band is a return (z > 0), a height in the band (a condition on the row) and a range
    within reach_m (one on the column). Height and range are monotonic in depth along a
    ray, and so are their floating-point roundings, so each condition holds on one interval of
    raw depths; evaluating in_band's own arithmetic at every depth up to the farthest that can
    mark finds the intervals, and comparing the raw image with their intersection is in_band,
    bit for bit. lo > hi: the pixel never marks."""
    top_mm = int(math.ceil(reach_m * 1000.0)) + 2  # range >= z: nothing farther is in reach
    z = mm_to_m(np.arange(top_mm + 1, dtype=np.uint16))[None, :]
    heights = point_heights(z, t, p["mount_height_m"])  # (R, Z): every row at every depth
    row_lo, row_hi = true_interval(in_band(z, heights, 0.0, p, reach_m))
    ranges = z * t.range_per_z[:, None]  # (C, Z): every column at every depth
    col_lo, col_hi = true_interval(in_band(z, p["floor_margin_m"], ranges, p, reach_m))
    if col_hi.max() >= top_mm:
        raise ValueError("mapper: the band bounds need depths beyond reach_m")
    lo = np.maximum(row_lo[:, None], col_lo[None, :])
    hi = np.minimum(row_hi[:, None], col_hi[None, :])
    return lo.astype(np.uint16), hi.astype(np.uint16)


def true_interval(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row of a boolean (R, Z), the first and last index where it holds (1, 0 if never);
    ValueError if it holds on more than one interval (the monotonicity band_bounds rests on)."""
    has = mask.any(axis=1)
    first = np.argmax(mask, axis=1)
    last = mask.shape[1] - 1 - np.argmax(mask[:, ::-1], axis=1)
    if not (mask.sum(axis=1) == np.where(has, last - first + 1, 0)).all():
        raise ValueError("mapper: the band is not one interval of depths")
    return np.where(has, first, 1), np.where(has, last, 0)


def sample_mm(depth_mm: np.ndarray, t: DepthTables) -> np.ndarray:
    """Raw depth (mm, uint16) of the sampled pixels (R, C); 0 where nothing returned."""
    r0, c0 = t.rows[0], t.cols[0]
    rs, cs = t.rows[1] - r0, t.cols[1] - c0
    return np.ascontiguousarray(depth_mm[r0::rs, c0::cs], dtype=np.uint16)


def band_of(zmm: np.ndarray, t: DepthTables) -> np.ndarray:
    """in_band of the sampled raw depths (R, C), through the precomputed bounds."""
    return (zmm >= t.band_lo) & (zmm <= t.band_hi)


def stop_of(zmm: np.ndarray, t: DepthTables) -> np.ndarray:
    """in_band within clear_max_m of the sampled raw depths (R, C): the band points that end
    their column's clearing."""
    return (zmm >= t.stop_lo) & (zmm <= t.stop_hi)


def point_heights(z: np.ndarray, t: DepthTables, mount_m: float) -> np.ndarray:
    """Height above the floor (m) of each sampled pixel at forward depth z (R, C)."""
    return mount_m + z * t.slope_up


def point_ranges(z: np.ndarray, t: DepthTables) -> np.ndarray:
    """Horizontal range (m) from the camera of each sampled pixel at forward depth z (R, C)."""
    return z * t.range_per_z[None, :]


def in_band(z, height, ranges, p: dict, reach_m: float | None = None) -> np.ndarray:
    """Pixels that are obstacles: a return, in the body's band, within reach_m (by default
    mark_max_m)."""
    reach = p["mark_max_m"] if reach_m is None else reach_m
    return (
        (z > 0)
        & (height >= p["floor_margin_m"])
        & (height <= p["body_height_m"])
        & (ranges <= reach)
    )


NO_BAND_MM = np.iinfo(np.uint16).max  # above every band bound (clear_max_m < 65 m)


def column_free_range(zmm, band, t: DepthTables, p: dict) -> np.ndarray:
    """Per column, the horizontal range (m) up to which it saw through the band: the nearest
    band point within clear_max_m (`stop_of`) less one cell, or without one the farthest
    return (at most clear_max_m); 0 for a column with a zero pixel on a row that must
    return. The range grows with the raw depth along a column, so the nearest and farthest
    are those of the least and greatest raw depth (the same numbers as taking the ranges of
    every pixel)."""
    nearest_mm = np.where(band, zmm, NO_BAND_MM).min(axis=0)
    nearest = (
        np.where(nearest_mm == NO_BAND_MM, np.inf, mm_to_m(nearest_mm) * t.range_per_z)
        - p["resolution_m"]
    )
    farthest = mm_to_m(zmm.max(axis=0)) * t.range_per_z
    free = np.minimum(np.minimum(nearest, farthest), p["clear_max_m"])
    dropout = (zmm[t.must_return] == 0).any(axis=0)
    return np.where(dropout, 0.0, free)


def along(x0, y0, dist, cos_a, sin_a):
    """Odom (x, y) of the points dist from (x0, y0) along bearings of the given cos and sin."""
    return x0 + dist * cos_a, y0 + dist * sin_a


# ---------------------------------------------------------------- ultrasonic tables


def ring_samples(p: dict) -> tuple[np.ndarray, np.ndarray]:
    """Spread angles (S,) across a cone and distances (K,) sampled along each of its rays."""
    half = math.radians(p["cone_deg"]) / 2.0
    spread = np.linspace(-half, half, p["cone_rays"])
    return spread, np.arange(0.0, p["ring_max_m"], p["resolution_m"] / 2.0)


def ring_rays(pose, bearings, ring_radius_m: float, spread):
    """Origins x, y (N * S,) and odom angles (N * S,) of every ray of every sensor's cone, the
    rays of a sensor next to each other."""
    yaw = pose[2] + np.asarray(bearings, dtype=float)
    ox = pose[0] + ring_radius_m * np.cos(yaw)
    oy = pose[1] + ring_radius_m * np.sin(yaw)
    rays = spread.size
    return np.repeat(ox, rays), np.repeat(oy, rays), (yaw[:, None] + spread[None, :]).ravel()


def echo_ranges(ranges_m, ring_max_m: float) -> np.ndarray:
    """Each sensor's echo (m), inf for none (nan, or at or beyond ring_max_m), nan for a
    negative reading (no sensor gives one: it says nothing, neither free nor occupied)."""
    r = np.asarray(ranges_m, dtype=float)
    return np.where(r < 0, np.nan, np.where(np.isfinite(r) & (r < ring_max_m), r, np.inf))


# ---------------------------------------------------------------- people


def near_bodies(x, y, people: np.ndarray, radius: float) -> np.ndarray:
    """Points (x, y) within radius of any body (people (M, 2))."""
    dx = x[None, :] - people[:, :1]  # (M, N): every body against every point
    dy = y[None, :] - people[:, 1:2]
    return (dx**2 + dy**2 <= radius * radius).any(axis=0)


def disc_offsets(radius: float, res: float) -> tuple[np.ndarray, np.ndarray]:
    """(di, dj) cell offsets (flat) of a square that holds every cell a disc of radius about
    its centre's cell can reach."""
    k = int(math.ceil(radius / res)) + 1
    di, dj = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1))
    return di.ravel(), dj.ravel()


def body_cells(people: np.ndarray, origin, res: float, n: int, radius: float, offsets=None):
    """Flat indices of the cells whose centre lies within radius of any body (a cell may
    repeat when bodies are close)."""
    di, dj = disc_offsets(radius, res) if offsets is None else offsets
    bx, by = people[:, :1], people[:, 1:2]  # (M, 1): every body against its square's cells
    ci, cj = cell_of(bx, by, origin, res)
    i, j = ci + di, cj + dj
    xc = origin[0] + (i + 0.5) * res
    yc = origin[1] + (j + 0.5) * res
    inside = (xc - bx) ** 2 + (yc - by) ** 2 <= radius * radius
    return flat_index(i[inside], j[inside], n)


# ---------------------------------------------------------------- evidence


def wrap_angle(a):
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


def cone_reach(ranges_m, ring_max_m: float) -> np.ndarray:
    """How far each sensor observes along its cone this tick (m): to its echo, to ring_max_m
    without one, nowhere for a negative reading (it says nothing)."""
    echo = echo_ranges(ranges_m, ring_max_m)
    return np.where(np.isnan(echo), 0.0, np.minimum(echo, ring_max_m))


def in_cones(x, y, pose, bearings, reach, ring_radius_m: float, cone_deg: float) -> np.ndarray:
    """Points (x, y) inside any sensor's cone (from the sensor on the body edge, within half
    the cone's width of its axis) no farther than that sensor's reach."""
    yaw = pose[2] + np.asarray(bearings, dtype=float)[:, None]  # (N, 1): every sensor
    dx = x[None, :] - (pose[0] + ring_radius_m * np.cos(yaw))  # against every point
    dy = y[None, :] - (pose[1] + ring_radius_m * np.sin(yaw))
    inside = np.abs(wrap_angle(np.arctan2(dy, dx) - yaw)) <= math.radians(cone_deg) / 2.0
    return (inside & (np.hypot(dx, dy) <= np.asarray(reach)[:, None])).any(axis=0)


def decay_factor(dt: float, decay_s: float) -> float:
    """Share of its log-odds a cell keeps over dt s (fading toward unknown, 0)."""
    return math.exp(-max(dt, 0.0) / decay_s) if decay_s > 0 else 1.0


def combined(depth: np.ndarray, ring: np.ndarray, out=None, scratch=None) -> np.ndarray:
    """One log-odds per cell: the occupied evidence of either layer wins, else the surer free.
    `out` and `scratch` (float32 like the layers) spare the allocations each tick."""
    hi = np.maximum(depth, ring, out=scratch)
    lo = np.minimum(depth, ring, out=out)
    np.copyto(lo, hi, where=hi > 0)
    return lo


def cost_of(logodds, p: dict):
    """Nav2 cost (uint8) of log-odds: 255 unknown (|l| < unknown_l), 254 lethal
    (l >= lethal_l), 0 free (l <= free_l), and between them 1..253 rising with the
    probability of occupancy."""
    logodds = np.asarray(logodds, dtype=float)
    prob = 1.0 / (1.0 + np.exp(-logodds))
    p_free, p_lethal = (1.0 / (1.0 + math.exp(-p[k])) for k in ("free_l", "lethal_l"))
    scaled = np.clip(np.rint(253.0 * (prob - p_free) / (p_lethal - p_free)), 1, 253)
    out = np.where(logodds >= p["lethal_l"], LETHAL, scaled)
    out = np.where(logodds <= p["free_l"], FREE, out)
    out = np.where(np.abs(logodds) < p["unknown_l"], UNKNOWN, out)
    return out.astype(np.uint8)


COST_STEPS_PER_UNIT = 1000  # log-odds quantised to 0.001 for the cost table (a cell's worth)


def cost_table(p: dict) -> np.ndarray:
    """cost_of at every log-odds step from l_min to l_max (one table, looked up per cell)."""
    steps = int(round((p["l_max"] - p["l_min"]) * COST_STEPS_PER_UNIT)) + 1
    return cost_of(p["l_min"] + np.arange(steps) / COST_STEPS_PER_UNIT, p)


def costs(logodds: np.ndarray, table: np.ndarray, l_min: float, in_place=False) -> np.ndarray:
    """Cost of every cell (log-odds clamped to [l_min, l_max]) through the table; with
    in_place the float32 logodds is used as scratch (it is overwritten)."""
    k = np.subtract(logodds, np.float32(l_min), out=logodds if in_place else None)
    np.multiply(k, np.float32(COST_STEPS_PER_UNIT), out=k)
    np.rint(k, out=k)
    return np.take(table, k.astype(np.int32), mode="clip")


# ---------------------------------------------------------------- the map


class Grid:
    """The two log-odds layers and where they lie."""

    def __init__(self, p: dict):
        self.p = p
        self.n = grid_cells(p["size_m"], p["resolution_m"])
        self.res = p["resolution_m"]
        self.origin: tuple[float, float] | None = None
        self.depth = np.zeros((self.n, self.n), dtype=np.float32)
        self.ring = np.zeros((self.n, self.n), dtype=np.float32)
        self.top = np.zeros((self.n, self.n), dtype=np.float32)
        self.tables = depth_tables(p, p["depth_min_m"])
        self.spread, self.ring_d = ring_samples(p)
        self.align_angles = search_angles(p["align_max_rad"], p["align_step_rad"])
        self.frame = IDENTITY  # where the map frame lies against the odometry's (align)
        self.key = None  # the keyframe scans are laid against (align)
        self.turn_yaw: float | None = None  # the odometry's yaw at the last frame matched
        self.drift_budget = 0.0  # rad, how much more drift the turning so far can explain
        self.disc = disc_offsets(p["body_clear_m"], self.res)
        self.blind_disc = disc_offsets(p["depth_min_m"], self.res)
        self.cost_lut = cost_table(p)
        self.ring_change = evidence_table(p["l_hit_ring"], p["l_free_ring"])
        self.depth_change = evidence_table(p["l_hit_depth"], p["l_free_depth"])
        # what the depth camera's frame does to the ring layer: it saw the beam height too
        self.depth_on_ring = np.array([0.0, -p["l_free_depth"], 0.0], dtype=np.float32)
        # the cost image's scratch, kept so that a tick allocates no full-grid floats
        self.scratch = (np.empty_like(self.depth), np.empty_like(self.depth))

    def follow(self, x: float, y: float) -> None:
        """Place the grid round the robot at first, and recentre it when it has gone far."""
        if self.origin is None:
            self.origin = centred_origin(x, y, self.n, self.res)
            return
        if not needs_recentre(x, y, self.origin, self.n, self.res, self.p["recentre_m"]):
            return
        new = centred_origin(x, y, self.n, self.res)
        di = int(round((new[0] - self.origin[0]) / self.res))
        dj = int(round((new[1] - self.origin[1]) / self.res))
        self.depth = shift_layer(self.depth, di, dj)
        self.ring = shift_layer(self.ring, di, dj)
        self.top = shift_layer(self.top, di, dj)
        self.origin = (self.origin[0] + di * self.res, self.origin[1] + dj * self.res)

    def blind_cells(self, pose, head: float | None) -> np.ndarray:
        """Flat indices of the cells whose centre lies within depth_min_m of the camera: the
        depth camera observes none of them (without a head angle it is placed at head 0; the
        frame is skipped then and observes nothing anyway)."""
        cx, cy, _ = camera_xy(pose, head or 0.0, self.p["mount_forward_m"])
        camera = np.array([[cx, cy]])
        return body_cells(
            camera, self.origin, self.res, self.n, self.p["depth_min_m"], self.blind_disc
        )

    def ring_unseen(self, cells: np.ndarray, pose, ranges: dict | None) -> np.ndarray:
        """Those of the cells (flat indices) that no ring cone reaches this tick (all of them
        without a ring message)."""
        if ranges is None or cells.size == 0:
            return cells
        p = self.p
        x = self.origin[0] + (cells % self.n + 0.5) * self.res
        y = self.origin[1] + (cells // self.n + 0.5) * self.res
        reach = cone_reach(ranges["ranges_m"], p["ring_max_m"])
        seen = in_cones(x, y, pose, ranges["bearings"], reach, p["ring_radius_m"], p["cone_deg"])
        return cells[~seen]

    def fade(self, dt: float, hold_depth=None, hold_ring=None) -> None:
        """Every cell's evidence fades, but for the listed ones (flat indices) of each layer,
        which keep theirs (no sensor can observe them now: the blind-disc hold)."""
        k = np.float32(decay_factor(dt, self.p["decay_s"]))
        for layer, hold in ((self.depth, hold_depth), (self.ring, hold_ring)):
            kept = None if hold is None else layer.reshape(-1)[hold]
            layer *= k
            if kept is not None:
                layer.reshape(-1)[hold] = kept

    def index(self, x, y) -> np.ndarray:
        """Flat indices of the cells that odom points (x, y) fall in (off-grid points dropped)."""
        return points_index(x, y, self.origin, self.res, self.n)

    def hit_index(self, x, y, people, heights=None):
        """index() of the hits that are not a person's; with `heights` (m per hit) also
        those hits' heights, in the same order."""
        keep = ~near_bodies(x, y, people, self.p["body_clear_m"])
        if heights is None:
            return self.index(x[keep], y[keep])
        return self.index_with(x[keep], y[keep], heights[keep])

    def index_with(self, x, y, values):
        """(index(), the values of the points that are on the grid)."""
        i = np.floor((x - self.origin[0]) / self.res)
        j = np.floor((y - self.origin[1]) / self.res)
        inside = (i >= 0) & (i < self.n) & (j >= 0) & (j < self.n)
        return (j[inside] * self.n + i[inside]).astype(np.intp), values[inside]

    def add_ring(self, pose, ranges_m, bearings, people) -> None:
        """Free up to each echo across its cone (to ring_max_m without one), occupied at it
        when the echo is nearer than `ring_mark_max_m`. A far echo says only that something
        lies on an arc as wide as a door (1 m at 3.8 m), which the depth camera sees whole at
        that range: marked, the arc of a jamb's echo shut a 0.8 m doorway for good while the
        robot looked round in front of it (choice room hidden-start-9106-19)."""
        p = self.p
        ox, oy, angle = ring_rays(pose, bearings, p["ring_radius_m"], self.spread)
        echo = np.repeat(echo_ranges(ranges_m, p["ring_max_m"]), self.spread.size)  # per ray
        used = ~np.isnan(echo)  # a reading no sensor gives (negative) says nothing at all
        ox, oy, angle, echo = ox[used], oy[used], angle[used], echo[used]
        cos_a, sin_a = np.cos(angle), np.sin(angle)
        ray, k = prefix_samples(self.ring_d, np.minimum(echo, p["ring_max_m"]) - self.res / 2)
        free = along(ox[ray], oy[ray], self.ring_d[k], cos_a[ray], sin_a[ray])
        s = np.isfinite(echo) & (echo < p["ring_mark_max_m"])
        hits = self.hit_index(*along(ox[s], oy[s], echo[s], cos_a[s], sin_a[s]), people)
        add_once(self.ring, free_not_hit(self.n, self.index(*free), hits), self.ring_change[1])
        add_once(self.ring, hits, self.ring_change[2])

    def sampled(self, depth_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The frame's sampled raw depths (R, C) and its band points among them, which both
        `frame_scan` and `add_depth` read."""
        zmm = sample_mm(depth_mm, self.tables)
        return zmm, band_of(zmm, self.tables)

    def add_depth(self, pose, head: float, zmm: np.ndarray, band: np.ndarray, people) -> None:
        """Band points (`sampled`) mark their cells and raise their `top`; each column clears
        its plane where it saw the band (and forgets those cells' heights)."""
        p, t = self.p, self.tables
        cx, cy, yaw = camera_xy(pose, head, p["mount_forward_m"])
        angle = yaw + t.bearing
        cos_a, sin_a = np.cos(angle), np.sin(angle)
        pixels = np.flatnonzero(band)
        cols = t.col_of[pixels]
        z = mm_to_m(zmm.reshape(-1)[pixels])
        heights = p["mount_height_m"] + z * t.slope_up[pixels // t.cols.size, 0]
        xy = along(cx, cy, z * t.range_per_z[cols], cos_a[cols], sin_a[cols])
        hits, hit_heights = self.hit_index(*xy, people, heights)
        stop = stop_of(zmm, t) if clears_past_marking(p) else band
        c, k = prefix_samples(t.free_d, column_free_range(zmm, stop, t, p))
        free = along(cx, cy, t.free_d[k], cos_a[c], sin_a[c])
        free = free_not_hit(self.n, self.index(*free), hits)
        add_once(self.depth, free, self.depth_change[1])
        add_once(self.depth, hits, self.depth_change[2])
        add_once(self.ring, free, self.depth_on_ring[1])
        top = self.top.reshape(-1)
        top[free] = 0.0
        np.maximum.at(top, hits, hit_heights)

    def frame_scan(self, pose, head: float, zmm: np.ndarray, band: np.ndarray, people):
        """(C,) the frame's scan (`sampled`): each column's nearest band point that is a face
        (`face_scan`), but for people's; inf where there is none."""
        p, t = self.p, self.tables
        pixels = np.flatnonzero(band)
        cols = t.col_of[pixels]
        cx, cy, yaw = camera_xy(pose, head, p["mount_forward_m"])
        angle = yaw + t.bearing
        ranges = mm_to_m(zmm.reshape(-1)[pixels]) * t.range_per_z[cols]
        x, y = along(cx, cy, ranges, np.cos(angle)[cols], np.sin(angle)[cols])
        keep = ~near_bodies(x, y, people, p["body_clear_m"])
        return face_scan(cols[keep], pixels[keep] // t.cols.size, ranges[keep], t)

    def align(self, pose, head: float, scan: np.ndarray) -> None:
        """Correct the map frame by the yaw the odometry drifted since the keyframe, when the
        scan (taken at the map pose `pose`) lays on it clearly (services/mapper/align.py)."""
        p, t, key = self.p, self.tables, self.key
        self.drift_budget = budget_after_turn(self.drift_budget, self.turn_yaw, pose[2], p)
        self.turn_yaw = pose[2]
        moved = key is None or math.hypot(pose[0] - key.x, pose[1] - key.y) > p["align_key_move_m"]
        if moved or self.drift_budget <= 0.0:  # nothing to match, or nothing it could correct
            self.key = keyframe(pose, head, t.bearing, scan)
            return
        rel = math.remainder(pose[2] - key.yaw, 2.0 * math.pi) + head
        bearing, ranges = (rel + t.bearing)[::-1], scan[::-1]
        angles = self.align_angles
        costs, counts = profile_costs(key, bearing, ranges, angles, p["align_clip_m"])
        angle = within(drift_of(costs, counts, angles, p), self.drift_budget)
        if angle != 0.0:
            self.drift_budget -= abs(angle)
            self.frame = turned_about(self.frame, pose[:2], angle)
        if counts[angles.size // 2] < p["align_key_overlap"]:  # turned far from the keyframe
            self.key = keyframe((pose[0], pose[1], pose[2] + angle), head, t.bearing, scan)

    def clear_people(self, people) -> None:
        if len(people) == 0:
            return
        cells = body_cells(people, self.origin, self.res, self.n, self.p["body_clear_m"], self.disc)
        for layer in (self.depth, self.ring):
            flat = layer.reshape(-1)
            flat[cells] = np.minimum(flat[cells], 0.0)
        self.top.reshape(-1)[cells] = 0.0

    def clamp(self) -> None:
        for layer in (self.depth, self.ring):
            np.clip(layer, self.p["l_min"], self.p["l_max"], out=layer)

    def cost_image(self) -> np.ndarray:
        logodds = combined(self.depth, self.ring, *self.scratch)
        return costs(logodds, self.cost_lut, self.p["l_min"], in_place=True)

    def top_cm(self, cells: np.ndarray) -> np.ndarray:
        """`lethal_tops` of this grid's costs and layers."""
        return lethal_tops(cells, self.depth, self.top, self.p["lethal_l"])


TOP_UNKNOWN = 255  # the message's `top` of a lethal cell whose height is not known


def lethal_tops(cells: np.ndarray, depth: np.ndarray, top: np.ndarray, lethal_l: float):
    """uint8 (n, n), cm: of each lethal cell the highest point the depth camera saw in it
    (rounded up, at least 1) where the depth layer alone holds it lethal; TOP_UNKNOWN for a
    lethal cell that does not (the ring marked it: its height is not known); 0 elsewhere."""
    cm = np.clip(np.ceil(top * np.float32(100.0)), 1, TOP_UNKNOWN - 1)
    known = (depth >= lethal_l) & (top > 0)
    out = np.where(known, cm, TOP_UNKNOWN)
    return np.where(cells == LETHAL, out, 0).astype(np.uint8)


def plausible_pose(odom: dict | None, max_abs: float):
    """(x, y, yaw) of an odometry message, or None when missing, not finite, or beyond
    max_abs (m, rad): at 1e300 m the grid's origin overflowed to inf."""
    if odom is None:
        return None
    pose = (float(odom["x"]), float(odom["y"]), float(odom["yaw"]))
    return pose if all(math.isfinite(v) and abs(v) <= max_abs for v in pose) else None


def head_angle(turntable: dict | None, max_abs: float):
    """The measured head angle, or None when missing or beyond max_abs (rad)."""
    if turntable is None:
        return None
    angle = float(turntable["angle"])
    return angle if math.isfinite(angle) and abs(angle) <= max_abs else None


def depth_size_problem(image: np.ndarray, p: dict) -> str | None:
    """Why a depth image cannot be used (its sampled pixels are made for one size), or None."""
    if image.shape != (p["height_px"], p["width_px"]):
        return f"depth image {image.shape} where {p['height_px']} x {p['width_px']}"
    return None


class Logic(ParamLogic):
    """kinect/depth, ultrasonic/ranges, state/turntable, state/odometry, kinect/bodies ->
    mapper/grid."""

    name = "mapper"

    def __init__(self, params: dict | None = None):
        # the service's life, not one trial's: inputs refused (nothing of them used)
        self.counters = {"refused_pose": 0, "refused_head": 0, "refused_depth": 0}
        super().__init__(params)

    def reset(self, seed: int = 0, overrides: dict | None = None) -> None:
        self.trial_params(overrides)
        self.grid = Grid(self.p)
        self.last_t: float | None = None

    def snapshot(self):
        """What a step may change, to put back when it raised (see ServiceShell)."""
        g = self.grid
        drift = g.frame, g.key, g.turn_yaw, g.drift_budget
        return g.depth.copy(), g.ring.copy(), g.top.copy(), g.origin, self.last_t, drift

    def restore(self, saved) -> None:
        g = self.grid
        g.depth, g.ring, g.top, g.origin, self.last_t, drift = saved
        g.frame, g.key, g.turn_yaw, g.drift_budget = drift

    def refused(self, kind: str, message: dict | None, value) -> bool:
        """Count a message that was there but gave no usable value."""
        bad = message is not None and value is None
        self.counters[kind] += bad
        return bad

    def usable_depth(self, message: dict | None) -> np.ndarray | None:
        if message is None:
            return None
        image = np.asarray(message["image"])
        if depth_size_problem(image, self.p):
            self.counters["refused_depth"] += 1
            return None
        return image

    def step(self, inputs: dict, t: float) -> dict:
        p = self.p
        odom = inputs.get("state/odometry")
        pose = plausible_pose(odom, p["pose_max_m"])
        self.refused("refused_pose", odom, pose)
        if pose is None:
            return {}  # nowhere to put what is seen
        odom_pose, g = pose, self.grid
        pose = to_map(g.frame, pose)  # the map frame: the odometry's until a drift is matched
        g.follow(pose[0], pose[1])
        turntable = inputs.get("state/turntable")
        head = head_angle(turntable, p["head_max_rad"])
        self.refused("refused_head", turntable, head)
        ranges = inputs.get("ultrasonic/ranges")
        bodies = (inputs.get("kinect/bodies") or {}).get("bodies") or []
        depth = self.usable_depth(inputs.get("kinect/depth"))
        framed = depth is not None and head is not None
        zmm, band = g.sampled(depth) if framed else (None, None)
        if framed and p["align"]:  # before this tick's evidence, which is placed as it is
            scan = g.frame_scan(pose, head, zmm, band, self.people(bodies, pose, head))
            g.align(pose, head, scan)
            pose = to_map(g.frame, odom_pose)
        blind = g.blind_cells(pose, head)
        dt = 0.0 if self.last_t is None else min(t - self.last_t, 1.0)
        g.fade(dt, hold_depth=blind, hold_ring=g.ring_unseen(blind, pose, ranges))
        self.last_t = t
        people = self.people(bodies, pose, head)
        if ranges is not None:
            g.add_ring(pose, ranges["ranges_m"], ranges["bearings"], people)
        if framed:
            g.add_depth(pose, head, zmm, band, people)
        g.clear_people(people)
        g.clamp()
        return {"mapper/grid": self.message(odom_pose)}

    def people(self, bodies, pose, head: float | None) -> np.ndarray:
        """(M, 2) the bodies' chests in the map (none without the head angle: they cannot be
        placed, nor the depth image)."""
        if head is None:
            return np.zeros((0, 2))
        return bodies_xy(bodies, pose, head, self.p["mount_forward_m"], self.p["size_m"])

    def message(self, pose) -> dict:
        """The grid in the odometry frame, robot at its odometry pose."""
        g = self.grid
        cells = g.cost_image()
        top = g.top_cm(cells)
        if g.frame != IDENTITY:
            cells, top = odom_view([cells, top], g.frame, g.origin, g.res)
        return {
            "origin": [float(g.origin[0]), float(g.origin[1])],
            "resolution": float(g.res),
            "frame": "odom",
            "width": g.n,
            "height": g.n,
            "robot": [float(v) for v in pose],
            "cells": cells,
            "top": top,
        }
