"""Map safety: the body's disc swept by the next moments of the command, against the grid.

Nav2's collision_monitor "approach" polygon, for a disc: the disc of the body's radius is
carried along the arc that (v, w) drives in `horizon_s` seconds; a lethal cell of the mapper's
grid that this sweep enters and that the disc does not already cover stops the base. The cells
under the disc now are left out: the robot is already there, and counting them would freeze it
(it could never drive away from a mark under it). The swept disc is wider than the body by
`margin_m`: a cell's centre lies up to half its diagonal (3.5 cm at 5 cm) beyond the surface
that marked it, and odometry drifts the map a little from the world, so a body-sized sweep let
the robot arc into a mapped post it slid past (room hidden-start-9402-11: nearest lethal cell
2.8 cm beyond the body when it touched). A cell inside the margin stops only a command that
brings the body nearer to it: driving away from, or straight past, a wall within the margin
stays allowed. A turn in place sweeps nothing new, so it is
always allowed, as the ring's stop allows it. Unknown cells (255) do not stop: the ring's band
near the body is never seen whole by the depth camera, and the ring stop covers it.
"""

from __future__ import annotations

import math

import numpy as np

LETHAL = 254
UNKNOWN = 255
# m: nearer than this along the sweep counts as coming nearer (float noise on a pass)
APPROACH_M = 1e-4


def arc_poses(pose, v: float, w: float, horizon_s: float, step_m: float) -> np.ndarray:
    """Centres (N, 2) of the body along the arc of (v, w) over horizon_s, every step_m or
    less of travel, the start excluded; empty when it does not move."""
    travel = abs(v) * horizon_s
    if travel <= 0.0:
        return np.zeros((0, 2))
    n = max(1, int(math.ceil(travel / step_m)))
    t = np.arange(1, n + 1) * (horizon_s / n)
    x, y, yaw = pose
    if abs(w) < 1e-9:
        return np.stack([x + v * t * math.cos(yaw), y + v * t * math.sin(yaw)], axis=1)
    r = v / w
    heading = yaw + w * t
    return np.stack(
        [x + r * (np.sin(heading) - math.sin(yaw)), y - r * (np.cos(heading) - math.cos(yaw))],
        axis=1,
    )


def cell_centres(cells_ij: np.ndarray, origin, res: float) -> np.ndarray:
    """Odom centres (M, 2) of cells given as (i, j) pairs (M, 2)."""
    return np.asarray(origin, dtype=float) + (cells_ij + 0.5) * res


def lethal_cells(grid: dict, near=None) -> np.ndarray:
    """(i, j) of every lethal cell of a mapper/grid message (M, 2); with near = (x, y, d)
    only those of a window of whole cells that holds every cell whose centre lies within d
    of (x, y) (the state machine needs no more, and a whole 200 x 200 scan each tick cost it
    more than the rest of the sweep)."""
    cells = np.asarray(grid["cells"])
    i0 = j0 = 0
    if near is not None:
        x, y, d = near
        res, (ox, oy) = float(grid["resolution"]), grid["origin"]
        i0, i1 = window(x, d, ox, res, cells.shape[1])
        j0, j1 = window(y, d, oy, res, cells.shape[0])
        cells = cells[j0:j1, i0:i1]
    j, i = np.nonzero(cells == LETHAL)
    return np.stack([i + i0, j + j0], axis=1)


def window(c: float, d: float, origin: float, res: float, size: int) -> tuple[int, int]:
    """[first, last + 1) cell index along one axis of the cells whose centre may lie within d
    of c (a cell of margin each side), clipped to the grid."""
    lo = math.floor((c - d - origin) / res) - 1
    hi = math.ceil((c + d - origin) / res) + 1
    return min(max(lo, 0), size), min(max(hi, 0), size)


def swept_hits(
    grid: dict, pose, v: float, w: float, radius_m: float, horizon_s: float, margin_m: float = 0.0
):
    """Centres (K, 2) of the lethal cells the swept disc (radius_m + margin_m) enters and the
    body now does not cover; of those inside the margin now, only the ones it comes nearer to."""
    res = float(grid["resolution"])
    centres = arc_poses(pose, v, w, horizon_s, res / 2.0)
    if centres.size == 0:
        return np.zeros((0, 2))
    swept_r = radius_m + margin_m
    # only the cells near the sweep are measured against every centre
    reach = swept_r + abs(v) * horizon_s
    near = (pose[0], pose[1], reach + res)
    lethal = cell_centres(lethal_cells(grid, near), grid["origin"], res)
    if lethal.size == 0:
        return lethal
    now = np.hypot(lethal[:, 0] - pose[0], lethal[:, 1] - pose[1])
    kept = now <= reach + res
    lethal, now = lethal[kept], now[kept]
    d = np.hypot(lethal[:, None, 0] - centres[None, :, 0], lethal[:, None, 1] - centres[None, :, 1])
    nearest = d.min(axis=1, initial=np.inf)
    return lethal[(nearest <= swept_r) & (now > radius_m) & (nearest < now - APPROACH_M)]


def map_stop_reason(
    grid, pose, v: float, w: float, radius_m: float, horizon_s: float, margin_m: float = 0.0
):
    """A reason when the disc's sweep over horizon_s meets a lethal cell, else None (also
    without a grid or a pose: the ring's stop still holds then)."""
    if grid is None or pose is None or v == 0.0:
        return None
    hits = swept_hits(grid, pose, v, w, radius_m, horizon_s, margin_m)
    if hits.size == 0:
        return None
    nearest = float(np.hypot(hits[:, 0] - pose[0], hits[:, 1] - pose[1]).min()) - radius_m
    where = "ahead" if v > 0 else "behind"
    return f"map: occupied cell {nearest:.2f} m {where} within {horizon_s:.1f} s of motion"


def echo_points(
    pose, ranges_m, bearings, ring_radius_m: float, spread_rad: float = 0.0, within_m=np.inf
) -> np.ndarray:
    """Odom points (K, 2) of the ring's finite echoes nearer than within_m: each sensor's
    range from the ring along its bearing (body frame) and, with spread_rad, at that range
    spread_rad either side (the echo's surface may reach into the gap beside the cone); the
    axis points first, then the copies at -spread_rad, then those at +spread_rad."""
    r = np.asarray(ranges_m, dtype=float)
    b = np.asarray(bearings, dtype=float)
    keep = np.isfinite(r) & (r >= 0.0) & (r < within_m) & np.isfinite(b)
    offsets = (0.0, -spread_rad, spread_rad) if spread_rad > 0 else (0.0,)
    reach = np.tile(ring_radius_m + r[keep], len(offsets))
    heading = np.concatenate([pose[2] + b[keep] + o for o in offsets])
    return np.stack([pose[0] + reach * np.cos(heading), pose[1] + reach * np.sin(heading)], axis=1)


def on_axis(count: int, spread_rad: float) -> np.ndarray:
    """(count,) bool: which of `echo_points`' points (in its order) lie on their sensor's
    axis, not spread across the cone."""
    copies = 3 if spread_rad > 0 else 1
    return np.arange(count) < count // copies


def arc_meets_points(pose, v: float, w: float, radius_m, horizon_s: float, points) -> bool:
    """The body's disc carried along the arc of (v, w) for horizon_s comes within radius_m
    (one for all, or one per point) of a point it is not already within and comes nearer to
    (as swept_hits, for points)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    centres = arc_poses(pose, v, w, horizon_s, 0.025)
    if centres.size == 0 or pts.size == 0:
        return False
    now = np.hypot(pts[:, 0] - pose[0], pts[:, 1] - pose[1])
    d = np.hypot(pts[:, None, 0] - centres[None, :, 0], pts[:, None, 1] - centres[None, :, 1])
    nearest = d.min(axis=1)
    return bool(((nearest <= radius_m) & (nearest < now - APPROACH_M)).any())


def cell_floors(pts: np.ndarray, grid: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The grid's cells and the column and row of each point (K, 2), kept as floats: a
    hostile point's index (1e300 m) does not fit an int until it is known to be near."""
    cells = np.asarray(grid["cells"])
    res, (ox, oy) = float(grid["resolution"]), grid["origin"]
    return cells, np.floor((pts[:, 0] - ox) / res), np.floor((pts[:, 1] - oy) / res)


def known_cells(points, grid: dict | None) -> np.ndarray:
    """(K,) bool: the point's cell is on the grid and known (free or any cost, not unknown).
    Without a grid, none."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if grid is None or pts.size == 0:
        return np.zeros(len(pts), dtype=bool)
    cells, fi, fj = cell_floors(pts, grid)
    rows, cols = cells.shape
    on = (fi >= 0) & (fi < cols) & (fj >= 0) & (fj < rows)
    i, j = np.where(on, fi, 0).astype(int), np.where(on, fj, 0).astype(int)
    return on & (cells[j, i] != UNKNOWN)


def unmapped(points, grid: dict | None, near_m: float) -> np.ndarray:
    """The points (K, 2) with no lethal cell of the grid within near_m (by cell centres):
    echoes of what the mapper left out, people. Without a grid, all of them."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    return pts[unmapped_mask(pts, grid, near_m)]


def unmapped_mask(points, grid: dict | None, near_m: float) -> np.ndarray:
    """(K,) bool: the point has no lethal cell of the grid within near_m (as `unmapped`)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if grid is None or pts.size == 0:
        return np.ones(len(pts), dtype=bool)
    cells, fi, fj = cell_floors(pts, grid)
    reach = int(math.ceil(near_m / float(grid["resolution"])))
    rows, cols = cells.shape
    # off the grid by more than the reach: no cell can explain it (and its index may not fit)
    near = (fi >= -reach) & (fi < cols + reach) & (fj >= -reach) & (fj < rows + reach)
    i = np.where(near, fi, -reach - 1).astype(int)
    j = np.where(near, fj, -reach - 1).astype(int)
    offsets = np.arange(-reach, reach + 1)
    di, dj = (a.ravel() for a in np.meshgrid(offsets, offsets))
    ii, jj = i[:, None] + di[None, :], j[:, None] + dj[None, :]  # (K, window)
    ok = (ii >= 0) & (ii < cols) & (jj >= 0) & (jj < rows)
    hit = np.zeros(ii.shape, dtype=bool)
    hit[ok] = cells[jj[ok], ii[ok]] == LETHAL
    return ~hit.any(axis=1)
