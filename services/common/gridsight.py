"""Sight on an occupancy grid: how far each ray from an eye runs before a blocked cell, and
which points it sees (plain numpy, no state). The decider's map mode finds the follow zone's
cells she sees with it (`goal_cells`); the state machine's search finds standpoints that would
see a body whose chest is hidden, and far-side points anchored by floor in sight."""

from __future__ import annotations

import math

import numpy as np


def ray_reach(
    blocked: np.ndarray,
    origin,
    res: float,
    eye_xy,
    max_m: float,
    skip_m: float,
    rays: int,
    over=None,
) -> np.ndarray:
    """(rays,) distance (m) from `eye_xy` to the first blocked cell along each of `rays`
    rays (ray k at angle 2 pi k / rays; sampled every res / 2 from `skip_m` out to `max_m`;
    inf when the ray meets none). A point is seen when it is nearer than its ray's reach.
    With `over` = (heights (h, w) m, line): a blocked cell stops a ray only where its height
    exceeds line(d) (m, of the distances d along the ray): the sight passes over it."""
    h, w = blocked.shape
    angles = np.arange(rays) * (2.0 * math.pi / rays)
    steps = np.arange(skip_m, max_m + res, res / 2.0)
    xs = eye_xy[0] + np.cos(angles)[:, None] * steps[None, :]
    ys = eye_xy[1] + np.sin(angles)[:, None] * steps[None, :]
    i = np.floor((xs - origin[0]) / res).astype(np.int64)
    j = np.floor((ys - origin[1]) / res).astype(np.int64)
    inside = (i >= 0) & (i < w) & (j >= 0) & (j < h)
    hit = np.zeros(i.shape, dtype=bool)
    hit[inside] = blocked[j[inside], i[inside]]
    if over is not None:
        heights, line = over
        high = np.zeros(i.shape, dtype=bool)
        high[inside] = heights[j[inside], i[inside]] > np.broadcast_to(line(steps), i.shape)[inside]
        hit &= high
    first = np.where(hit.any(axis=1), steps[np.argmax(hit, axis=1)], np.inf)  # (rays,)
    return first


def seen_cells(first: np.ndarray, cells_xy: np.ndarray, eye_xy, res: float) -> np.ndarray:
    """bool (k,): of points (k, 2), those nearer the eye than the first block of their ray
    (`first`, from `ray_reach`), up to (not past) the blocked sample."""
    rays = len(first)
    dx, dy = cells_xy[:, 0] - eye_xy[0], cells_xy[:, 1] - eye_xy[1]
    ray = np.round(np.arctan2(dy, dx) / (2.0 * math.pi / rays)).astype(np.int64) % rays
    return np.hypot(dx, dy) < first[ray] - res / 2.0 + 1e-9


def goal_cells(
    occupied: np.ndarray,
    lethal: np.ndarray,
    origin,
    res: float,
    her_xy,
    zone_m: tuple[float, float],
    skip_end_m: float,
    rays: int = 180,
    over=None,
) -> np.ndarray:
    """bool (h, w): cells whose centre is zone_m[0]..zone_m[1] from her, not lethal (the body
    fits there), that she sees past the obstacles on the grid (`ray_reach`; her own body,
    within skip_end_m, left out). The decider's goal for a plan; the search's standpoints
    round a body whose chest is hidden. `over`: as ray_reach's, her sight passing over
    what is lower than its line."""
    h, w = occupied.shape
    jj, ii = np.mgrid[0:h, 0:w]
    cx, cy = origin[0] + (ii + 0.5) * res, origin[1] + (jj + 0.5) * res
    d = np.hypot(cx - her_xy[0], cy - her_xy[1])
    ring = (d >= zone_m[0]) & (d <= zone_m[1]) & ~lethal
    where = np.flatnonzero(ring)
    if len(where):
        first = ray_reach(occupied, origin, res, her_xy, zone_m[1], skip_end_m, rays, over)
        pts = np.stack([cx.ravel()[where], cy.ravel()[where]], axis=1)
        ring.ravel()[where[~seen_cells(first, pts, her_xy, res)]] = False
    return ring
