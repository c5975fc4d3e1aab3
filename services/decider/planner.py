"""Map mode's planner: one plan round each side of the first obstruction, on the mapper's grid.

The grid is `mapper/grid` (Nav2 costs: 0 free, 1-253 a cost, 254 lethal, 255 unknown, not
inflated), in the odometry frame. The planner

1. coarsens it to `plan_resolution_m` (a block is an obstacle if any of its cells is lethal,
   unknown only if all of its cells are, else it holds its highest cost): planning at 10 cm
   instead of 5 cm is 4x fewer cells and keeps a 0.5 m gap three cells wide;
2. inflates the obstacles by the body (`inflate`, as Nav2's inflation layer: lethal where a
   cell's centre is nearer an obstacle's centre than the radius plus half a cell, since the
   obstacle may fill its cell up to its edge; beyond, a cost decaying as exp(-k d) over the
   inflation margin);
3. finds the goal: the cells of the follow zone round her (`zone_m` from her) from which the
   grid has a clear line of sight to her (`goal_cells`, `line_of_sight_on_grid`); the sight
   passes over an obstacle lower than the line from her chest to the camera at the zone's
   far edge (`sight_line`, on the grid's `top`: a sofa's seat, a low cabinet);
4. for each side, closes the other with a virtual wall from the first blocked cell of the
   straight line robot -> her, outward (`virtual_wall`), and runs A* on 8-connected cells
   (`plan_side`; costs per metre: 1 + inflation + unknown + the map's own cost);
5. simplifies each cell path by line of sight on the inflated grid (`simplify`), measures it
   (`path_length`) and resamples it for the path follower (`resample`).

The side of a plan (the contract in docs/decider-map.md): "left" passes the first obstruction
with it on its right. The virtual wall for the left plan runs from the first blocked cell to
the right (perpendicular to robot -> her) to the grid's edge, so a plan cannot pass that way.

Unknown cells (255) are optimistic: traversable at `unknown_cost` extra per metre, never
inflated, and see-through for the line of sight. The mapper leaves the band nearer than
1.42 m unknown until the ring clears it, and a room's far side unknown until the camera turns
there; treating unknown as lethal would leave no plan in most ticks.

All functions are pure: numpy arrays in, numbers and arrays out (OpenCV only for the distance
transform and the wall's dilation).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from services.common.gridsight import goal_cells

LETHAL, UNKNOWN = 254, 255
SQRT2 = math.sqrt(2.0)


@dataclass(frozen=True)
class PlanGrid:
    """The coarse planning grid: cell [j, i] covers origin + [i, i + 1) * res in x, rows in y."""

    origin: tuple[float, float]
    res: float
    occupied: np.ndarray  # bool (h, w): an obstacle cell (not inflated)
    unknown: np.ndarray  # bool (h, w): no evidence
    cost: np.ndarray  # float (h, w) in [0, 1]: the map's own cost of a known, free-ish cell
    top: np.ndarray  # float (h, w) m: the highest lethal cell of the block (inf unknown, 0 none)


@dataclass(frozen=True)
class Plan:
    length_m: float
    path: np.ndarray  # (k, 2) odom-frame waypoints, robot first, goal last (simplified)
    goal: tuple[float, float]


# ---------------------------------------------------------------- the grid


def coarsen(cells: np.ndarray, factor: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(occupied, unknown, cost) of `factor` x `factor` blocks of a Nav2 cost image (the
    rows and columns that do not fill a whole block are left out)."""
    cells = np.asarray(cells, dtype=np.uint8)
    h, w = (cells.shape[0] // factor) * factor, (cells.shape[1] // factor) * factor
    blocks = cells[:h, :w].reshape(h // factor, factor, w // factor, factor).swapaxes(1, 2)
    blocks = blocks.reshape(h // factor, w // factor, factor * factor)
    occupied = (blocks == LETHAL).any(axis=2)
    unknown = (blocks == UNKNOWN).all(axis=2)
    known = np.where(blocks < LETHAL, blocks, 0).max(axis=2)
    return occupied, unknown & ~occupied, known.astype(float) / 253.0


TOP_UNKNOWN = 255  # the grid's `top` of a lethal cell whose height is not known


def coarse_top(cells: np.ndarray, top, factor: int) -> np.ndarray:
    """Blocks of `factor` x `factor` cells: the highest of their lethal cells' heights (m;
    inf where one's height is not known, as every lethal cell's without a `top`; 0 without
    a lethal cell)."""
    cells = np.asarray(cells, dtype=np.uint8)
    lethal = cells == LETHAL
    if top is None:
        m = np.where(lethal, np.inf, 0.0)
    else:
        t = np.asarray(top)
        m = np.where(t >= TOP_UNKNOWN, np.inf, t / 100.0)
        m = np.where(lethal, m, 0.0)
    h, w = (cells.shape[0] // factor) * factor, (cells.shape[1] // factor) * factor
    return m[:h, :w].reshape(h // factor, factor, w // factor, factor).max(axis=(1, 3))


def sight_line(chest_m: float, eye_m: float, far_m: float, margin_m: float):
    """line(d): the height (m) of the sight line d from her chest toward a camera at the
    follow zone's far edge (`far_m`), less `margin_m`: the lowest the line runs there over
    every standpoint of the zone (a nearer camera sees over more)."""

    def line(d):
        return chest_m + (eye_m - chest_m) * np.minimum(np.asarray(d) / far_m, 1.0) - margin_m

    return line


def window(grid: dict, factor: int, corners, margin_m: float) -> tuple[slice, slice]:
    """Rows and columns of the grid's cells within `margin_m` of the box round `corners`
    (odom points), widened to whole blocks of `factor` cells."""
    res, (ox, oy) = float(grid["resolution"]), grid["origin"]
    h, w = np.asarray(grid["cells"]).shape
    pts = np.asarray(corners, dtype=float).reshape(-1, 2)
    lo, hi = pts.min(axis=0) - margin_m, pts.max(axis=0) + margin_m
    i0 = max(0, int(math.floor((lo[0] - ox) / res / factor)) * factor)
    j0 = max(0, int(math.floor((lo[1] - oy) / res / factor)) * factor)
    i1 = min(w, int(math.ceil((hi[0] - ox) / res / factor)) * factor)
    j1 = min(h, int(math.ceil((hi[1] - oy) / res / factor)) * factor)
    return slice(j0, max(j0, j1)), slice(i0, max(i0, i1))


def plan_grid(grid: dict, plan_res: float, corners=None, margin_m: float = 0.0) -> PlanGrid:
    """The planning grid of a `mapper/grid` message, coarsened to about `plan_res`; only the
    part within `margin_m` of the box round `corners` when they are given."""
    res = float(grid["resolution"])
    factor = max(1, int(round(plan_res / res)))
    cells = np.asarray(grid["cells"])
    rows, cols = slice(0, cells.shape[0]), slice(0, cells.shape[1])
    if corners is not None:
        rows, cols = window(grid, factor, corners, margin_m)
    occupied, unknown, cost = coarsen(cells[rows, cols], factor)
    top = grid.get("top")
    top = coarse_top(
        cells[rows, cols], None if top is None else np.asarray(top)[rows, cols], factor
    )
    origin = (
        float(grid["origin"][0]) + cols.start * res,
        float(grid["origin"][1]) + rows.start * res,
    )
    return PlanGrid(origin, res * factor, occupied, unknown, cost, top)


def cell_of(xy, origin, res: float) -> tuple[int, int]:
    """(i, j) of the cell holding point xy (column, row)."""
    return int(math.floor((xy[0] - origin[0]) / res)), int(math.floor((xy[1] - origin[1]) / res))


def centres(ij: np.ndarray, origin, res: float) -> np.ndarray:
    """(k, 2) odom-frame centres of cells (k, 2) given as (i, j)."""
    ij = np.asarray(ij, dtype=float).reshape(-1, 2)
    return np.asarray(origin, dtype=float) + (ij + 0.5) * res


def obstacle_distance(occupied: np.ndarray, res: float) -> np.ndarray:
    """Distance (m) from each cell's centre to the nearest obstacle cell's centre (inf
    without any obstacle)."""
    if not occupied.any():
        return np.full(occupied.shape, np.inf)
    free = (~occupied).astype(np.uint8)
    cells = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return exact_cell_distance(cells) * res


def exact_cell_distance(cells: np.ndarray) -> np.ndarray:
    """The exact distance (in cells, float64) from OpenCV's float32 one: with the precise
    mask it is the square root of a whole number of squared cells, so that number is
    recovered by rounding and its root taken again. OpenCV's own result is not the same in
    every call: the same grid gave 7.071068 and 7.0710683 in one cell (two paths of equal
    cost, one lock-step trial two trajectories), so nothing may rest on its last bit."""
    squared = np.rint(cells.astype(np.float64) ** 2)
    return np.sqrt(squared)


def inflate(
    occupied: np.ndarray, res: float, radius_m: float, margin_m: float, scaling: float
) -> np.ndarray:
    """Nav2's inflation: inf (lethal) where a cell's centre is nearer an obstacle cell's
    centre than radius + res / 2 (the obstacle may reach its cell's edge); beyond that, a cost
    exp(-scaling * (d - lethal)) in (0, 1] out to `margin_m` more; 0 farther."""
    d = obstacle_distance(occupied, res)
    lethal = radius_m + res / 2.0
    cost = np.where(d < lethal + margin_m, np.exp(-scaling * np.maximum(d - lethal, 0.0)), 0.0)
    return np.where(d < lethal, np.inf, cost)


def near_band(inflation: np.ndarray, scaling: float, clearance_m: float) -> np.ndarray | None:
    """The cells less than `clearance_m` beyond the lethal distance (read off `inflate`'s
    cost, exp(-scaling * d) there); None when clearance_m is 0."""
    if clearance_m <= 0.0:
        return None
    return np.isfinite(inflation) & (inflation > math.exp(-scaling * clearance_m))


# ---------------------------------------------------------------- her and the goal


def segment_samples(a, b, step: float) -> np.ndarray:
    """(k, 2) points from a to b, at most `step` apart, both ends included."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n = max(1, int(math.ceil(math.dist(a, b) / step)))
    return a + np.linspace(0.0, 1.0, n + 1)[:, None] * (b - a)


def line_of_sight_on_grid(
    blocked: np.ndarray, origin, res: float, points, target, skip_end_m: float = 0.0
) -> np.ndarray:
    """bool (k,): the segment from each of `points` (k, 2) to `target` crosses no blocked
    cell (sampled every res / 2; cells off the grid are clear), leaving out the last
    `skip_end_m` before the target (her own body may be on the map there)."""
    hits = segment_hits(blocked, origin, res, points, target, skip_end_m)
    return ~hits.any(axis=1)


def segment_hits(
    mask: np.ndarray, origin, res: float, points, target, skip_end_m: float = 0.0
) -> np.ndarray:
    """bool (k, s): whether each of the s samples (every res / 2 or less, from the point to
    `target`) of the segment from each of `points` (k, 2) lies in a cell of `mask` (off the
    grid, and within `skip_end_m` of the target: False)."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    target = np.asarray(target, dtype=float)
    if len(points) == 0:
        return np.zeros((0, 1), dtype=bool)
    span = target - points  # (k, 2)
    length = np.hypot(span[:, 0], span[:, 1])
    samples = int(math.ceil(float(length.max()) / (res / 2.0))) + 1
    frac = np.linspace(0.0, 1.0, samples)[None, :]  # (1, s)
    keep = frac * length[:, None] <= (length[:, None] - skip_end_m)  # (k, s)
    xs = points[:, 0:1] + frac * span[:, 0:1]
    ys = points[:, 1:2] + frac * span[:, 1:2]
    i = np.floor((xs - origin[0]) / res).astype(np.int64)
    j = np.floor((ys - origin[1]) / res).astype(np.int64)
    h, w = mask.shape
    inside = keep & (i >= 0) & (i < w) & (j >= 0) & (j < h)
    hit = np.zeros(i.shape, dtype=bool)
    hit[inside] = mask[j[inside], i[inside]]
    return hit


def roomy_sight(lethal: np.ndarray, band: np.ndarray, origin, res: float, points, target):
    """bool (k,): the segment from each of `points` to `target` crosses no lethal cell, and
    no cell of `band` (the lethal cells' near band) except in the runs it starts and ends in:
    a point already near an obstacle may leave it, or arrive at one, but the straight line
    between does not graze it."""
    if len(np.asarray(points).reshape(-1, 2)) == 0:
        return np.zeros(0, dtype=bool)
    in_band = segment_hits(band, origin, res, points, target)
    starts = np.logical_and.accumulate(in_band, axis=1)
    ends = np.logical_and.accumulate(in_band[:, ::-1], axis=1)[:, ::-1]
    grazes = (in_band & ~starts & ~ends).any(axis=1)
    return line_of_sight_on_grid(lethal, origin, res, points, target) & ~grazes


# ---------------------------------------------------------------- sides


def first_blocked(
    lethal: np.ndarray, occupied: np.ndarray, origin, res: float, a, b, body_m: float
) -> tuple[float, float] | None:
    """The first point of the straight line a -> b (sampled every res / 2) in a lethal cell,
    after the run of lethal cells a starts in (the robot may start inside the inflation),
    or in an occupied cell farther than body_m from a, wherever it lies: standing beside a
    low box, the robot's run of inflation took the box in, and the line to her over it
    counted as clear while it hid her chest (choice room hidden-start-9106-32); None when
    the line is clear."""
    h, w = lethal.shape
    started_free = False
    for x, y in segment_samples(a, b, res / 2.0):
        i, j = int(math.floor((x - origin[0]) / res)), int(math.floor((y - origin[1]) / res))
        if not (0 <= i < w and 0 <= j < h):
            continue
        if occupied[j, i] and math.dist(a, (x, y)) > body_m:
            return float(x), float(y)
        if not lethal[j, i]:
            started_free = True
        elif started_free:
            return float(x), float(y)
    return None


def region_at(labels: np.ndarray, origin, res: float, xy, reach: int) -> int:
    """The label of the lethal region at point xy, else of the nearest labelled cell within
    `reach` cells (the region's edge shifts a cell as the map is refined); 0 for none or off
    the grid."""
    i, j = cell_of(xy, origin, res)
    h, w = labels.shape
    rows = slice(max(j - reach, 0), min(j + reach + 1, h))
    cols = slice(max(i - reach, 0), min(i + reach + 1, w))
    near = labels[rows, cols]
    if near.size == 0 or not near.any():
        return 0
    jj, ii = np.nonzero(near)
    k = np.argmin((jj + rows.start - j) ** 2 + (ii + cols.start - i) ** 2)
    return int(near[jj[k], ii[k]])


def same_obstruction(lethal: np.ndarray, origin, res: float, a, b, reach: int = 2) -> bool:
    """Whether points a and b lie on one 8-connected lethal region: one obstruction to pass
    on one side (A* moves 8-connected and cuts no corner, so regions that touch at a corner
    are one; a gap the body fits through leaves two)."""
    _, labels = cv2.connectedComponents(lethal.astype(np.uint8), connectivity=8)
    here = region_at(labels, origin, res, a, reach)
    return here != 0 and here == region_at(labels, origin, res, b, reach)


def wall_direction(robot_xy, her_xy, side: str) -> np.ndarray:
    """Unit vector the virtual wall runs along: for the left plan, to the right of the line
    robot -> her (it shuts the right way round), for the right plan to its left."""
    u = np.asarray(her_xy, dtype=float) - np.asarray(robot_xy, dtype=float)
    u /= max(float(np.hypot(*u)), 1e-9)
    left_normal = np.array([-u[1], u[0]])
    return -left_normal if side == "left" else left_normal


def virtual_wall(shape, origin, res: float, start, direction) -> np.ndarray:
    """bool (h, w): the cells along the ray from `start` in `direction` to the grid's edge,
    dilated by one cell (a cross) so that no diagonal step slips through."""
    h, w = shape
    reach = math.hypot(h, w) * res
    pts = segment_samples(start, np.asarray(start) + reach * np.asarray(direction), res / 4.0)
    i = np.floor((pts[:, 0] - origin[0]) / res).astype(np.int64)
    j = np.floor((pts[:, 1] - origin[1]) / res).astype(np.int64)
    inside = (i >= 0) & (i < w) & (j >= 0) & (j < h)
    wall = np.zeros((h, w), dtype=np.uint8)
    wall[j[inside], i[inside]] = 1
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    return cv2.dilate(wall, cross).astype(bool)


# ---------------------------------------------------------------- search


def step_costs(
    inflation: np.ndarray,
    unknown: np.ndarray,
    map_cost: np.ndarray,
    w_inflation: float,
    unknown_cost: float,
    w_map: float,
) -> np.ndarray:
    """Cost per metre of entering each cell: 1 + w_inflation * inflation + unknown_cost on
    unknown cells + w_map * the map's own cost; inf where lethal."""
    return 1.0 + w_inflation * inflation + unknown_cost * unknown + w_map * map_cost


def heuristic(
    shape, origin, res: float, her_xy, zone_max_m: float, weight: float = 1.0
) -> np.ndarray:
    """Admissible A* heuristic (m), inflated by `weight`: no goal is nearer than (distance to
    her - zone_max), and no step costs less than its length. weight 1 keeps A* optimal; a
    little more (1.05) breaks the many near ties of open ground toward her, for far fewer
    cells expanded and a plan at most that fraction dearer."""
    h, w = shape
    jj, ii = np.mgrid[0:h, 0:w]
    d = np.hypot(origin[0] + (ii + 0.5) * res - her_xy[0], origin[1] + (jj + 0.5) * res - her_xy[1])
    return weight * np.maximum(d - zone_max_m, 0.0)


@dataclass(frozen=True)
class Search:
    """A grid made ready for A*: flat lists with a border of inf cells (no bounds checks)."""

    width: int  # padded row length
    cost: list  # per-metre cost of entering each cell, inf: never
    h: list  # heuristic (m), -1 on goal cells


def prepare_search(cost: np.ndarray, goals: np.ndarray, h_m: np.ndarray) -> Search:
    h, w = cost.shape
    c = np.full((h + 2, w + 2), np.inf)
    c[1:-1, 1:-1] = cost
    hh = np.full((h + 2, w + 2), 0.0)
    hh[1:-1, 1:-1] = np.where(goals, -1.0, h_m)
    return Search(w + 2, c.ravel().tolist(), hh.ravel().tolist())


def with_wall(search: Search, wall: np.ndarray) -> Search:
    """The same search with the cells of `wall` (bool (h, w)) never entered."""
    jj, ii = np.nonzero(wall)
    cost = list(search.cost)
    for k in ((jj + 1) * search.width + ii + 1).tolist():
        cost[k] = math.inf
    return Search(search.width, cost, search.h)


def astar(search: Search, start: tuple[int, int], res: float) -> list[tuple[int, int]] | None:
    """A* on a prepared grid (see plan_side)."""
    wp, cl, hl = search.width, search.cost, search.h
    inf = math.inf
    s = (start[1] + 1) * wp + start[0] + 1
    dia = res * SQRT2
    straight = ((1, res), (-1, res), (wp, res), (-wp, res))
    diagonal = tuple((dj * wp + di, di, dj * wp) for di in (1, -1) for dj in (1, -1))
    g = [inf] * len(cl)
    parent = {s: -1}
    done = bytearray(len(cl))
    g[s] = 0.0
    heap = [(max(hl[s], 0.0), s)]
    pop, push = heapq.heappop, heapq.heappush
    found = -1
    while heap:
        u = pop(heap)[1]
        if done[u]:
            continue
        if hl[u] < 0.0:
            found = u
            break
        done[u] = 1
        gu = g[u]
        for off, length in straight:
            v = u + off
            nv = gu + cl[v] * length
            if nv < g[v]:
                g[v] = nv
                parent[v] = u
                hv = hl[v]
                push(heap, (nv + hv if hv > 0.0 else nv, v))
        for off, di, dj in diagonal:
            v = u + off
            if cl[u + di] == inf or cl[u + dj] == inf:
                continue
            nv = gu + cl[v] * dia
            if nv < g[v]:
                g[v] = nv
                parent[v] = u
                hv = hl[v]
                push(heap, (nv + hv if hv > 0.0 else nv, v))
    if found < 0:
        return None
    path = []
    while found >= 0:
        path.append((found % wp - 1, found // wp - 1))
        found = parent[found]
    return path[::-1]


def plan_side(
    cost: np.ndarray, goals: np.ndarray, h_m: np.ndarray, start: tuple[int, int], res: float
) -> list[tuple[int, int]] | None:
    """A* on 8-connected cells from `start` (i, j) to any goal cell: the cheapest cell path
    [(i, j), ...] (start first) or None. Entering a cell costs its `cost` (per metre) times
    the step's length (res, or res * sqrt 2 diagonally); a diagonal step needs both cells
    beside it passable (no corner cutting). Cells of inf cost are never entered; `h_m` must
    not overestimate the cost to a goal (then the path is the cheapest)."""
    return astar(prepare_search(cost, goals, h_m), start, res)


def nearest_passable(cost: np.ndarray, start: tuple[int, int], reach: int):
    """The passable cell nearest `start` within `reach` cells (start itself if passable);
    None if there is none (or start is off the grid)."""
    h, w = cost.shape
    i0, j0 = start
    if not (0 <= i0 < w and 0 <= j0 < h):
        return None
    if np.isfinite(cost[j0, i0]):
        return start
    j_lo, j_hi, i_lo, i_hi = max(0, j0 - reach), min(h, j0 + reach + 1), max(0, i0 - reach), None
    i_hi = min(w, i0 + reach + 1)
    window = np.isfinite(cost[j_lo:j_hi, i_lo:i_hi])
    if not window.any():
        return None
    jj, ii = np.nonzero(window)
    d2 = (ii + i_lo - i0) ** 2 + (jj + j_lo - j0) ** 2
    k = int(np.argmin(d2))
    if d2[k] > reach * reach:
        return None
    return int(ii[k] + i_lo), int(jj[k] + j_lo)


# ---------------------------------------------------------------- the path


def path_length(points) -> float:
    """Length (m) of the polyline (k, 2)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(p) < 2:
        return 0.0
    return float(np.hypot(*np.diff(p, axis=0).T).sum())


def simplify(points, lethal: np.ndarray, origin, res: float, band=None) -> np.ndarray:
    """String pulling: from each kept point, the farthest later point in a straight clear
    line (no lethal cell on it; with `band`, none of its cells either but where the line
    starts or ends: roomy_sight) is the next one kept. Ends are kept."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(p) <= 2:
        return p
    kept, a = [0], 0
    while a < len(p) - 1:
        later = p[a + 1 :]
        if band is None:
            clear = line_of_sight_on_grid(lethal, origin, res, later, p[a])
        else:
            clear = roomy_sight(lethal, band, origin, res, later, p[a])
        # the first blocked one bounds the reach: the farthest clear point before it
        blocked = np.flatnonzero(~clear)
        last = (blocked[0] - 1) if len(blocked) else len(later) - 1
        nxt = a + 1 + max(int(last), 0)
        kept.append(nxt)
        a = nxt
    return p[kept]


def resample(points, spacing: float) -> np.ndarray:
    """(k, 2) points along the polyline, `spacing` apart from its start, its end included."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(p) < 2:
        return p.copy()
    seg = np.hypot(*np.diff(p, axis=0).T)
    along = np.concatenate([[0.0], np.cumsum(seg)])
    total = along[-1]
    s = np.arange(0.0, total, spacing)
    s = np.append(s, total) if total - s[-1] > 1e-9 else s
    return np.stack([np.interp(s, along, p[:, 0]), np.interp(s, along, p[:, 1])], axis=1)


# ---------------------------------------------------------------- both sides


@dataclass(frozen=True)
class PlanParams:
    plan_resolution_m: float
    radius_m: float
    inflation_margin_m: float
    cost_scaling: float
    w_inflation: float
    unknown_cost: float
    w_map: float
    zone_m: tuple[float, float]
    sight_skip_m: float
    start_escape_m: float
    detour_m: float
    heuristic_weight: float = 1.0
    clearance_m: float = 0.0
    blocked_view_m: float = 0.0
    chest_m: float = 0.0  # the sight line (sight_line); 0, 0, 0: every obstacle hides her
    eye_m: float = 0.0
    sight_margin_m: float = 0.0
    wide_detour_m: float = 0.0  # plan_sides' last try: the box this wide round the robot

    @classmethod
    def from_params(cls, p: dict) -> PlanParams:
        return cls(
            plan_resolution_m=p["plan_resolution_m"],
            radius_m=p["radius_m"],
            inflation_margin_m=p["inflation_margin_m"],
            cost_scaling=p["cost_scaling"],
            w_inflation=p["w_inflation"],
            unknown_cost=p["unknown_cost"],
            w_map=p["w_map"],
            zone_m=plan_zone(p),
            sight_skip_m=p["sight_skip_m"],
            start_escape_m=p["start_escape_m"],
            detour_m=p["detour_m"],
            heuristic_weight=p["heuristic_weight"],
            clearance_m=p["clearance_m"],
            blocked_view_m=p["blocked_view_m"],
            chest_m=p["sight_chest_m"],
            eye_m=p["sight_eye_m"],
            sight_margin_m=p["sight_margin_m"],
            wide_detour_m=p["wide_detour_m"],
        )


def plan_zone(p: dict) -> tuple[float, float]:
    """The goal ring: the follow zone shrunk by `zone_margin_m`, the state machine's inner
    zone, where its approach stops and idle begins. A plan that ended in the outer band
    (2.9-3.0 m) with something ahead was done at once while the approach wanted nearer:
    the robot went approach -> pathfinding -> follow_path -> approach every 0.3 s without
    moving until the timeout (room-7-0 of the seed-7 choice rooms)."""
    return p["zone_min_m"] + p["zone_margin_m"], p["zone_max_m"] - p["zone_margin_m"]


def cell_path_points(cells: list[tuple[int, int]], g: PlanGrid, robot_xy) -> np.ndarray:
    """The robot's own position, then the centres of the path's cells after the first."""
    pts = centres(np.asarray(cells[1:], dtype=float), g.origin, g.res) if len(cells) > 1 else None
    head = np.asarray(robot_xy, dtype=float)[None, :]
    return head if pts is None else np.vstack([head, pts])


def window_corners(robot_xy, her_xy, pp: PlanParams) -> np.ndarray:
    """Corners of the box planned in: round the robot by `detour_m`, round her by the follow
    zone's far edge and a cell (a plan that needs more room than that finds no path)."""
    r, s, d = np.asarray(robot_xy, float), np.asarray(her_xy, float), pp.detour_m
    z = pp.zone_m[1] + pp.plan_resolution_m
    return np.array([r - d, r + d, s - z, s + z])


def away_from(goals: np.ndarray, origin, res: float, spots, radius_m: float) -> np.ndarray:
    """`goals` less the cells whose centre lies within `radius_m` of any of `spots` (k, 2):
    standpoints from which the camera found her chest hidden, whatever the grid says (it
    leaves people out, and its line of sight passes a corner by a cell)."""
    if spots is None or radius_m <= 0.0:
        return goals
    spots = np.asarray(spots, dtype=float).reshape(-1, 2)
    if len(spots) == 0:
        return goals
    jj, ii = np.nonzero(goals)
    cx, cy = origin[0] + (ii + 0.5) * res, origin[1] + (jj + 0.5) * res
    d2 = (cx[:, None] - spots[None, :, 0]) ** 2 + (cy[:, None] - spots[None, :, 1]) ** 2
    near = (d2 <= radius_m * radius_m).any(axis=1)
    out = goals.copy()
    out[jj[near], ii[near]] = False
    return out


def plan_both_sides(
    grid: dict, robot_xy, her_xy, pp: PlanParams, track=None, blocked_views=None
) -> dict:
    """{"left": Plan | None, "right": Plan | None, "obstructed": bool, "reason": str | None,
    "blocked_at": (x, y) | None, "same": bool | None}: one plan per side of the first
    obstruction on robot -> her, first met at `blocked_at`. Without an obstruction both
    sides are the one free plan. `reason` says why no plan could be tried at all. `same`:
    whether the obstruction, or the lethal region the robot stands in (first_blocked skips
    that one), is the one at point `track` (None without `track` or an obstruction). No goal
    lies within `blocked_view_m` of `blocked_views` (`away_from`)."""
    g = plan_grid(grid, pp.plan_resolution_m, window_corners(robot_xy, her_xy, pp), 0.0)
    inflation = inflate(g.occupied, g.res, pp.radius_m, pp.inflation_margin_m, pp.cost_scaling)
    lethal = ~np.isfinite(inflation)
    band = near_band(inflation, pp.cost_scaling, pp.clearance_m)
    cost = step_costs(inflation, g.unknown, g.cost, pp.w_inflation, pp.unknown_cost, pp.w_map)
    start = nearest_passable(
        cost, cell_of(robot_xy, g.origin, g.res), int(math.ceil(pp.start_escape_m / g.res))
    )
    if start is None:
        return no_plan("robot boxed in")
    over = (g.top, sight_line(pp.chest_m, pp.eye_m, pp.zone_m[1], pp.sight_margin_m))
    goals = goal_cells(
        g.occupied, lethal, g.origin, g.res, her_xy, pp.zone_m, pp.sight_skip_m, over=over
    )
    goals = away_from(goals, g.origin, g.res, blocked_views, pp.blocked_view_m)
    if not goals.any():
        return no_plan("no goal cell")
    h_m = heuristic(cost.shape, g.origin, g.res, her_xy, pp.zone_m[1], pp.heuristic_weight)
    blocked_at = first_blocked(lethal, g.occupied, g.origin, g.res, robot_xy, her_xy, pp.radius_m)

    search = prepare_search(cost, goals, h_m)

    def one(extra_wall: np.ndarray | None) -> Plan | None:
        cells = astar(search if extra_wall is None else with_wall(search, extra_wall), start, g.res)
        if cells is None:
            return None
        pts = simplify(cell_path_points(cells, g, robot_xy), lethal, g.origin, g.res, band)
        goal = tuple(float(v) for v in pts[-1])
        return Plan(path_length(pts), pts, goal)

    if blocked_at is None:
        free = one(None)
        return {"left": free, "right": free, "obstructed": False, "reason": None,
                "blocked_at": None, "same": None}  # fmt: skip
    plans = {}
    for side in ("left", "right"):
        wall = virtual_wall(
            cost.shape, g.origin, g.res, blocked_at, wall_direction(robot_xy, her_xy, side)
        )
        plans[side] = one(wall)
    same = None
    if track is not None:  # a robot still inside its inflation has not passed it either
        same = same_obstruction(lethal, g.origin, g.res, track, blocked_at) or (
            same_obstruction(lethal, g.origin, g.res, track, robot_xy, reach=0)
        )
    return {**plans, "obstructed": True, "reason": None, "blocked_at": blocked_at, "same": same}


def plan_sides(
    grid: dict, robot_xy, her_xy, pp: PlanParams, track=None, blocked_views=None
) -> dict:
    """`plan_in_box`; when that finds no path on either side, again in a box `wide_detour_m`
    round the robot (taken if it finds a path; at the grid's own resolution only if the
    coarse plan finds none: a whole-grid plan at 5 cm is 16 times one in the box). The box
    of `detour_m` keeps the plans cheap, but a way round that leaves it is no way at all:
    in choice room passage-9528-2 the one passage, 0.82 m by a wall, lay 1.7 m beyond the
    box, the row's other end was shut, and the paper's maneuver wandered along the row for
    240 s."""
    plans = plan_in_box(grid, robot_xy, her_xy, pp, track, blocked_views)
    if plans["reason"] or plan_count(plans) or pp.wide_detour_m <= pp.detour_m:
        return plans
    wide_pp = replace(pp, detour_m=pp.wide_detour_m)
    wide = plan_both_sides(grid, robot_xy, her_xy, wide_pp, track, blocked_views)
    if not plan_count(wide) and float(grid["resolution"]) < pp.plan_resolution_m - 1e-9:
        fine_pp = replace(wide_pp, plan_resolution_m=float(grid["resolution"]))
        wide = plan_both_sides(grid, robot_xy, her_xy, fine_pp, track, blocked_views)
    return wide if plan_count(wide) else plans


def plan_in_box(
    grid: dict, robot_xy, her_xy, pp: PlanParams, track=None, blocked_views=None
) -> dict:
    """plan_both_sides at `plan_resolution_m`; when that finds no path on a side, both
    sides again at the grid's own resolution, taken if it finds more paths. A 10 cm block
    is lethal when any of its cells is, so a jamb's edge grows by up to a block: the 0.88 m
    passage of choice room passage-9602-4 (the body is 0.5 m wide) had no path on either
    side from t = 5 s, and the paper's maneuver wandered till the timeout. The finer plan
    costs about twice as much, and only on those ticks."""
    plans = plan_both_sides(grid, robot_xy, her_xy, pp, track, blocked_views)
    fine_m = float(grid["resolution"])
    if plans["reason"] or fine_m >= pp.plan_resolution_m - 1e-9:
        return plans
    if plans["left"] is not None and plans["right"] is not None:
        return plans
    fine_pp = replace(pp, plan_resolution_m=fine_m)
    fine = plan_both_sides(grid, robot_xy, her_xy, fine_pp, track, blocked_views)
    return fine if plan_count(fine) > plan_count(plans) else plans


def plan_count(plans: dict) -> int:
    """How many sides have a path."""
    return (plans["left"] is not None) + (plans["right"] is not None)


def no_plan(reason: str) -> dict:
    """plan_both_sides' answer when no plan could be tried."""
    return {"left": None, "right": None, "obstructed": True, "reason": reason,
            "blocked_at": None, "same": None}  # fmt: skip
