"""Grid planning for the search: the mapper's grid coarsened, inflated by the body, an A* on
it, and the viewpoints worth driving to (plain functions of arrays, no state, no I/O).

Cells are indexed (i, j) = (column along x, row along y), as the mapper's grid; arrays are
indexed [j, i]. A coarse grid is a `Coarse`: per cell `lethal` (something the body can hit
was seen there), `unknown` (nothing was ever seen there), `blocked` (within the body's
radius of a lethal cell: the body's centre may not go there) and `near` (not blocked, but
within a clearance band beyond it: a path there costs more, so paths keep off walls as
Nav2's inflation keeps them).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from services.common.gridsight import goal_cells, ray_reach, seen_cells

LETHAL, UNKNOWN = 254, 255
NEIGHBOURS = tuple((di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if (di, dj) != (0, 0))


@dataclass(frozen=True)
class Coarse:
    origin: tuple[float, float]  # odom frame, the corner of cell (0, 0)
    res: float  # m, a cell's side
    lethal: np.ndarray  # bool [rows, cols]
    unknown: np.ndarray  # bool [rows, cols]
    blocked: np.ndarray  # bool [rows, cols]
    near: np.ndarray | None = None  # bool [rows, cols], None: no clearance band

    @property
    def shape(self) -> tuple[int, int]:
        return self.lethal.shape

    def cell_of(self, xy) -> tuple[int, int]:
        return (
            int(math.floor((xy[0] - self.origin[0]) / self.res)),
            int(math.floor((xy[1] - self.origin[1]) / self.res)),
        )

    def centre(self, cell) -> tuple[float, float]:
        return (
            self.origin[0] + (cell[0] + 0.5) * self.res,
            self.origin[1] + (cell[1] + 0.5) * self.res,
        )

    def inside(self, cell) -> bool:
        rows, cols = self.shape
        return 0 <= cell[0] < cols and 0 <= cell[1] < rows


def coarsen(cells: np.ndarray, factor: int) -> tuple[np.ndarray, np.ndarray]:
    """(lethal, unknown) of blocks of factor x factor cells: a block is lethal when any of
    its cells is, unknown when all of them are (a partial last row or column is dropped)."""
    c = np.asarray(cells)
    rows, cols = c.shape[0] // factor, c.shape[1] // factor
    blocks = c[: rows * factor, : cols * factor].reshape(rows, factor, cols, factor)
    return (blocks == LETHAL).any(axis=(1, 3)), (blocks == UNKNOWN).all(axis=(1, 3))


def disc_offsets(radius_cells: float) -> list[tuple[int, int]]:
    """(di, dj) of every cell whose centre lies within radius_cells of the centre cell's."""
    r = int(math.ceil(radius_cells))
    return [
        (di, dj)
        for di in range(-r, r + 1)
        for dj in range(-r, r + 1)
        if di * di + dj * dj <= radius_cells * radius_cells
    ]


def inflate(mask: np.ndarray, radius_cells: float) -> np.ndarray:
    """Cells within radius_cells (centre to centre) of a True cell of mask."""
    out = np.zeros_like(mask, dtype=bool)
    rows, cols = mask.shape
    for di, dj in disc_offsets(radius_cells):
        src = mask[max(0, -dj) : rows - max(0, dj), max(0, -di) : cols - max(0, di)]
        out[max(0, dj) : rows - max(0, -dj), max(0, di) : cols - max(0, -di)] |= src
    return out


def coarse_grid(grid: dict, factor: int, radius_m: float, clear_m: float = 0.0) -> Coarse:
    """The mapper/grid message coarsened by `factor`; cells whose centre lies within
    radius_m of what a lethal block holds are blocked, and clear_m farther near. A block is
    lethal when any of its cells is, so what marked it lies up to half a block nearer the
    free side than its centre: the inflation is measured from there (radius_m less half a
    block). Measured from the centres, a 0.84 m door shut on the 10 cm grid (room
    hidden-start-9104-25: the robot looked round in place for the whole trial)."""
    lethal, unknown = coarsen(grid["cells"], factor)
    res = float(grid["resolution"]) * factor
    origin = (float(grid["origin"][0]), float(grid["origin"][1]))
    reach = max(0.0, radius_m / res - 0.5)
    blocked = inflate(lethal, reach)
    near = inflate(lethal, reach + clear_m / res) & ~blocked if clear_m > 0 else None
    return Coarse(origin, res, lethal, unknown, blocked, near)


def step_penalty(g: Coarse, unknown_cost: float, near_cost: float = 0.0) -> np.ndarray:
    """A* penalty per cell: unknown cells cost `unknown_cost` more per step, cells in the
    clearance band `near_cost` more (a path hugging a wall brings the body within the map
    stop's margin, and the stop then holds it there)."""
    penalty = np.where(g.unknown, unknown_cost, 0.0)
    if g.near is not None and near_cost > 0:
        penalty = penalty + np.where(g.near, near_cost, 0.0)
    return penalty


def with_obstacles(g: Coarse, points, radius_m: float) -> Coarse:
    """g with every cell within radius_m of one of the points (odom) blocked: what the ring
    met that the map does not hold (a person, whom the mapper leaves out)."""
    if not points:
        return g
    mask = np.zeros_like(g.blocked)
    for xy in points:
        cell = g.cell_of(xy)
        if g.inside(cell):
            mask[cell[1], cell[0]] = True
    return replace(g, blocked=g.blocked | inflate(mask, radius_m / g.res))


def astar(blocked: np.ndarray, start, goal, penalty: np.ndarray | None = None):
    """Shortest 8-connected path of cells (i, j) from start to goal over cells not blocked
    (the start itself may be), each step costing its length (1 or sqrt 2, in cells) times
    1 + penalty of the cell entered; None when the goal cannot be reached. Diagonal steps
    may not cut a blocked corner."""
    rows, cols = blocked.shape
    if not (0 <= goal[0] < cols and 0 <= goal[1] < rows) or blocked[goal[1], goal[0]]:
        return None
    start, goal = tuple(start), tuple(goal)
    best = {start: 0.0}
    came: dict = {}
    frontier = [(_octile(start, goal), 0.0, start)]
    while frontier:
        _, g, cell = heapq.heappop(frontier)
        if cell == goal:
            return _walk_back(came, cell)
        if g > best.get(cell, math.inf):
            continue
        for di, dj in NEIGHBOURS:
            nxt = (cell[0] + di, cell[1] + dj)
            if not (0 <= nxt[0] < cols and 0 <= nxt[1] < rows) or blocked[nxt[1], nxt[0]]:
                continue
            if di and dj and (blocked[cell[1], nxt[0]] or blocked[nxt[1], cell[0]]):
                continue
            step = math.sqrt(2.0) if di and dj else 1.0
            cost = g + step * (1.0 + (float(penalty[nxt[1], nxt[0]]) if penalty is not None else 0))
            if cost < best.get(nxt, math.inf):
                best[nxt], came[nxt] = cost, cell
                heapq.heappush(frontier, (cost + _octile(nxt, goal), cost, nxt))
    return None


def _octile(a, b) -> float:
    """The 8-connected distance on an empty grid: an admissible A* heuristic."""
    dx, dy = abs(a[0] - b[0]), abs(a[1] - b[1])
    return max(dx, dy) + (math.sqrt(2.0) - 1.0) * min(dx, dy)


def _walk_back(came: dict, cell) -> list:
    path = [cell]
    while cell in came:
        cell = came[cell]
        path.append(cell)
    return path[::-1]


def path_length(path) -> float:
    """Length of a path of cells (in cells) or of points (in m)."""
    return sum(math.dist(a, b) for a, b in zip(path, path[1:], strict=False))


def frontier_cells(g: Coarse) -> list[tuple[int, int]]:
    """Known cells the body may stand on with an unknown 4-neighbour: the edge of what was
    seen, from where more of the home shows."""
    free = ~g.unknown & ~g.blocked
    near_unknown = np.zeros_like(free)
    near_unknown[1:, :] |= g.unknown[:-1, :]
    near_unknown[:-1, :] |= g.unknown[1:, :]
    near_unknown[:, 1:] |= g.unknown[:, :-1]
    near_unknown[:, :-1] |= g.unknown[:, 1:]
    j, i = np.nonzero(free & near_unknown)
    return list(zip(i.tolist(), j.tolist(), strict=True))


def far_side_points(g: Coarse, robot_xy, beside_m: float, beyond_m: float) -> list:
    """Points (odom) beside and past each lethal cell that has an unknown 4-neighbour (the
    unseen far side of something that could hide her): `beside_m` across the line of
    sight from the robot to the cell, either way, and `beyond_m` along it."""
    unknown_next = np.zeros_like(g.lethal)
    unknown_next[1:, :] |= g.unknown[:-1, :]
    unknown_next[:-1, :] |= g.unknown[1:, :]
    unknown_next[:, 1:] |= g.unknown[:, :-1]
    unknown_next[:, :-1] |= g.unknown[:, 1:]
    j, i = np.nonzero(g.lethal & unknown_next)
    out = []
    for cell in zip(i.tolist(), j.tolist(), strict=True):
        cx, cy = g.centre(cell)
        d = math.hypot(cx - robot_xy[0], cy - robot_xy[1])
        if d < 1e-9:
            continue
        ux, uy = (cx - robot_xy[0]) / d, (cy - robot_xy[1]) / d
        for side in (1.0, -1.0):
            out.append(
                (
                    cx + beyond_m * ux - side * beside_m * uy,
                    cy + beyond_m * uy + side * beside_m * ux,
                )
            )
    return out


def visible_unknown(g: Coarse, cells, view_m: float, rays: int = 64) -> np.ndarray:
    """(K,) unknown area (m^2) each cell's eye would see within view_m: along each of `rays`
    rays, the unknown samples (every cell's side) before the first lethal one, each worth
    its ring's area r dr dtheta. Unknown behind a wall or a block is out of sight; the
    shadow behind a block is in sight from beside it, the next room through its door.
    Samples beyond the grid's edge are unknown too: the rolling map holds 5 m either side,
    and a frontier near its edge looked poorer than one the map held whole, so the robot
    drove to a corner it had nearly seen while she was in the unmapped half of the room
    (fresh room hidden-start-9117-46, found at 70.2 s)."""
    if len(cells) == 0:
        return np.zeros(0)
    eyes = np.array([g.centre(c) for c in cells])  # (K, 2)
    theta = np.arange(rays) * (2.0 * math.pi / rays)
    steps = np.arange(1, int(view_m / g.res) + 1) * g.res  # (S,)
    xs = eyes[:, 0, None, None] + np.cos(theta)[None, :, None] * steps[None, None, :]
    ys = eyes[:, 1, None, None] + np.sin(theta)[None, :, None] * steps[None, None, :]
    i = np.floor((xs - g.origin[0]) / g.res).astype(np.int64)
    j = np.floor((ys - g.origin[1]) / g.res).astype(np.int64)
    rows, cols = g.shape
    inside = (i >= 0) & (i < cols) & (j >= 0) & (j < rows)
    i, j = np.clip(i, 0, cols - 1), np.clip(j, 0, rows - 1)
    hit = g.lethal[j, i] & inside
    in_sight = np.cumsum(hit, axis=2) == 0
    unknown = (g.unknown[j, i] | ~inside) & in_sight
    area = steps * g.res * (2.0 * math.pi / rays)  # (S,): r dr dtheta
    return (unknown * area[None, None, :]).sum(axis=(1, 2))


def thin(cells, lattice: int) -> list[tuple[int, int]]:
    """One cell per lattice x lattice block (the first given), in order."""
    kept: dict = {}
    for cell in cells:
        kept.setdefault((cell[0] // lattice, cell[1] // lattice), tuple(cell))
    return list(kept.values())


def near_any(xy, points, radius_m: float) -> bool:
    return any(math.dist(xy, q) <= radius_m for q in points)


def score(info_m2: float, distance_m: float, kind: str, p: dict) -> float:
    """A viewpoint's worth (m): unknown area near it, less the way there, and a bonus for
    her own lead (her last place, where she was heading), a standpoint that sees a body
    whose chest is hidden (she may be behind the sofa) or the far side of something that
    could hide her."""
    bonus = {
        "lead": p["explore_lead_bonus_m"],
        "suspect": p["explore_suspect_bonus_m"],
        "far side": p["explore_far_bonus_m"],
    }
    return p["explore_info_weight"] * info_m2 - distance_m + bonus.get(kind, 0.0)


def standable(g: Coarse, xy) -> tuple[int, int] | None:
    """The coarse cell of xy when the body may stand there, else None."""
    cell = g.cell_of(xy)
    if not g.inside(cell) or g.blocked[cell[1], cell[0]]:
        return None
    return cell


def near_seen_floor(g: Coarse, cell, radius_m: float, rays: int = 32) -> bool:
    """A cell the body may stand on, seen, lies within radius_m of cell with nothing lethal
    on the straight line between: the far side of a block lies beside the floor seen round
    it; the far side of a room's wall (all unknown beyond, no way there) does not, though the
    floor on the wall's near side may lie within radius_m of it."""
    r = int(math.ceil(radius_m / g.res))
    rows, cols = g.shape
    i0, i1 = max(0, cell[0] - r), min(cols, cell[0] + r + 1)
    j0, j1 = max(0, cell[1] - r), min(rows, cell[1] + r + 1)
    floor = ~g.unknown[j0:j1, i0:i1] & ~g.blocked[j0:j1, i0:i1]
    j, i = np.nonzero(floor)
    if len(i) == 0:
        return False
    eye = g.centre(cell)
    pts = np.stack([g.origin[0] + (i + i0 + 0.5) * g.res, g.origin[1] + (j + j0 + 0.5) * g.res], 1)
    near = np.hypot(pts[:, 0] - eye[0], pts[:, 1] - eye[1]) <= radius_m
    first = ray_reach(g.lethal, g.origin, g.res, eye, radius_m, 0.0, rays)
    return bool((near & seen_cells(first, pts, eye, g.res)).any())


def reachable(g: Coarse, start) -> np.ndarray:
    """Cells the body's centre can reach from start (allowed even when blocked) over cells
    not blocked, 4-connected (A*'s diagonal steps never cut a blocked corner, so it reaches
    no more)."""
    free = ~g.blocked
    free[start[1], start[0]] = True
    _, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=4)
    return labels == labels[start[1], start[0]]


def suspect_cells(g: Coarse, suspect_xy, zone_m: tuple[float, float], skip_m: float, rays=90):
    """Cells the body may stand on, zone_m[0]..zone_m[1] from a body whose chest is hidden,
    with a straight line to it that crosses no lethal cell (unknown ones may be floor; its
    own body, within skip_m, is left out: the map holds no people): where its chest and
    vest would show, were it hers. The decider's goal cells, on the coarse grid."""
    ring = goal_cells(g.lethal, g.blocked, g.origin, g.res, suspect_xy, zone_m, skip_m, rays)
    j, i = np.nonzero(ring)
    return list(zip(i.tolist(), j.tolist(), strict=True))


def raw_candidates(g: Coarse, robot_xy, leads, suspects, p: dict) -> list:
    """[(cell, kind)]: frontier cells, far sides of what could hide her (within
    `explore_anchor_m` of seen floor), her leads, and standpoints that see a body whose chest
    is hidden (`suspect_cells`), one per lattice square of each kind."""
    lattice = max(1, int(round(p["explore_lattice_m"] / g.res)))
    raw = [(c, "frontier") for c in thin(frontier_cells(g), lattice)]
    beside = far_side_points(g, robot_xy, p["explore_beside_m"], p["explore_beyond_m"])
    far = thin([c for c in (standable(g, xy) for xy in beside) if c is not None], lattice)
    raw += [(c, "far side") for c in far if near_seen_floor(g, c, p["explore_anchor_m"])]
    raw += [(c, "lead") for c in (standable(g, xy) for xy in leads) if c is not None]
    zone = (p["explore_suspect_near_m"], p["explore_suspect_far_m"])
    for xy in suspects:
        cells = suspect_cells(g, xy, zone, p["explore_suspect_skip_m"])
        raw += [(c, "suspect") for c in thin(cells, lattice)]
    return raw


def candidates(g: Coarse, robot_xy, leads, visited, p: dict, suspects=()) -> list:
    """Viewpoints [(score, cell, kind)], best first (`raw_candidates`); none within
    `explore_visit_radius_m` of a visited viewpoint nor nearer the robot than that."""
    radius = p["explore_visit_radius_m"]
    kept = [
        (cell, kind)
        for cell, kind in raw_candidates(g, robot_xy, leads, suspects, p)
        if not near_any(g.centre(cell), visited, radius)
        and math.dist(g.centre(cell), robot_xy) > radius
    ]
    info = visible_unknown(g, [c for c, _ in kept], p["explore_view_m"]).tolist()
    out = [
        (score(a, math.dist(g.centre(cell), robot_xy), kind, p), cell, kind)
        for a, (cell, kind) in zip(info, kept, strict=True)
    ]
    out.sort(key=lambda c: -c[0])
    return out


def plan(g: Coarse, robot_xy, leads, visited, p: dict, suspects=()):
    """The best viewpoint reachable on the grid: (goal xy, path of odom points, kind,
    the viewpoints found unreachable on the way [xy]); goal None when none is."""
    start = g.cell_of(robot_xy)
    if not g.inside(start):
        return None, [], None, []
    blocked = g.blocked.copy()
    blocked[start[1], start[0]] = False
    penalty = step_penalty(g, p["explore_unknown_cost"], p["explore_near_cost"])
    unreachable = []
    region = reachable(g, start)
    found = candidates(g, robot_xy, leads, visited, p, suspects)
    for _, cell, kind in [c for c in found if region[c[1][1], c[1][0]]][: p["explore_tries"]]:
        path = astar(blocked, start, cell, penalty)
        if path is not None:
            return g.centre(cell), [g.centre(c) for c in path], kind, unreachable
        unreachable.append(g.centre(cell))
    return None, [], None, unreachable


def nearest_standable(g: Coarse, xy, radius_m: float) -> tuple[int, int] | None:
    """The cell nearest xy (centre to centre) within radius_m whose cell the body may stand
    on, or None: a point on a door's jamb or against a wall moved to the free cell beside."""
    centre = g.cell_of(xy)
    for di, dj in sorted(disc_offsets(radius_m / g.res), key=lambda o: o[0] ** 2 + o[1] ** 2):
        cell = (centre[0] + di, centre[1] + dj)
        if g.inside(cell) and not g.blocked[cell[1], cell[0]]:
            return cell
    return None


def ray_standpoint(g: Coarse, start_xy, angle: float, reach_m: float, snap_m: float):
    """A cell the body may stand on near the ray from start_xy at `angle` (odom), tried at
    reach_m and then every quarter metre nearer (down to half a metre): the farthest that
    has one within snap_m; None when none has."""
    d = reach_m
    while d >= 0.5 - 1e-9:
        xy = (start_xy[0] + d * math.cos(angle), start_xy[1] + d * math.sin(angle))
        cell = nearest_standable(g, xy, snap_m)
        if cell is not None:
            return cell
        d -= 0.25
    return None


def path_to(g: Coarse, robot_xy, cell, unknown_cost: float, near_cost: float = 0.0):
    """A* from the robot's cell (allowed even when blocked) to cell, unknown cells and the
    clearance band costing more; a list of odom points, or None."""
    start = g.cell_of(robot_xy)
    if not g.inside(start):
        return None
    blocked = g.blocked.copy()
    blocked[start[1], start[0]] = False
    path = astar(blocked, start, cell, step_penalty(g, unknown_cost, near_cost))
    return None if path is None else [g.centre(c) for c in path]


def path_blocked(g: Coarse, path) -> bool:
    """A point of the path (the first, where the robot stood, left out) now in a blocked
    cell: the map has seen something on the way."""
    for xy in path[1:]:
        cell = g.cell_of(xy)
        if g.inside(cell) and g.blocked[cell[1], cell[0]]:
            return True
    return False


def path_remaining(path, robot_xy) -> float:
    """Way left (m): from the robot to the path point nearest it, then along the path to
    its end. A path round a block first leads away from its goal, so the straight distance
    to the goal is no measure of progress on it."""
    nearest = nearest_index(path, robot_xy)
    return math.dist(robot_xy, path[nearest]) + path_length(path[nearest:])


def nearest_index(path, robot_xy) -> int:
    """Index of the path point nearest the robot."""
    return min(range(len(path)), key=lambda k: math.dist(path[k], robot_xy))


def carrot(path, robot_xy, lookahead_m: float):
    """The point to steer at: the first path point at least lookahead_m ahead of the path
    point nearest the robot (the last point when none is)."""
    for xy in path[nearest_index(path, robot_xy) :]:
        if math.dist(xy, robot_xy) >= lookahead_m:
            return xy
    return path[-1]
