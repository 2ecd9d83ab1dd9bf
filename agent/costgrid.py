"""The space-time cost grid J(t, x, y) of Algorithm 1 (Sec. III-B).

The arena is cut into square cells of `cell` metres (default 0.25 m: 60 x 60 cells in the 15 m arena, fine
enough for the 0.6 m gaps the agents can physically pass, coarse enough for a millisecond DP); time into
T + 1 layers `dt` apart (default 0.2 s and T = 15: the paper's 3 s window). A cell is blocked in a layer when
its centre is within obstacle radius + agent radius + margin of an obstacle's centre predicted at constant
velocity, or within agent radius + margin of a wall.

J(t_f) is the wavefront from the goal (4-connected breadth-first distance through free cells, each step
costing j_s + j_t), and each earlier layer is eq. 28: J(t_n, c) = min_a J(t_{n+1}, c + a) + j_a, with
a in {stay, +-x, +-y}, j_stay = j_t and j_move = j_s + j_t; blocked cells are infinite. Blocked means the
agent's body would touch the obstacle (plus a hair); the safety margin beyond that is a band of finite cost
instead, so an agent that has strayed into it can always plan its way out, and a gap narrower than two
margins is dear but not closed.

Cell centres alone can get a narrow gap between obstacles that stay put wrong both ways: a diagonal step
between two free cells crosses a gap the agent does not fit through, and a gap it does fit through can hold
no free centre. `shape_necks` closes the first and, in the rescue grid, opens the second (`neck_masks`).

The loops are compiled kernels (numba, cached on disk: `agent.kernels`); tests/numpy_reference.py keeps the
whole-array numpy transcription they are pinned to, bit for bit (tests/test_kernels.py).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from agent.kernels import floats, inline, jit

INF = np.inf
BLOCKED = 1e4  # cost per layer in a cell an agent would touch an obstacle in: above any real path
# actions as (dx, dy) in cells; index 0 is "stay" (eq. 26); connectivity 8 adds the diagonals
ACTIONS = np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]], dtype=np.int64)
DIAGONALS = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=np.int64)
SQRT2 = float(np.sqrt(2.0))
NECK_OPEN = 1.5  # cells: gaps up to this much wider than an agent needs may hold no free cell centre: opened
NECK_LENGTH = 0.75  # m either side of a gap's middle its way through is opened


ACTIONS_8 = np.vstack([ACTIONS, DIAGONALS])


def actions(connectivity: int = 4) -> np.ndarray:
    return ACTIONS if connectivity == 4 else ACTIONS_8


@functools.lru_cache(maxsize=16)
def action_costs(connectivity: int, j_t: float, j_s: float) -> np.ndarray:
    """eq. 27, with a diagonal step costing sqrt(2) j_s + j_t."""
    c = [j_t] + [j_s + j_t] * 4
    if connectivity == 8:
        c += [SQRT2 * j_s + j_t] * 4
    return np.array(c)


@dataclass(frozen=True)
class Grid:
    width: float
    height: float
    cell: float

    @functools.cached_property
    def shape(self) -> tuple[int, int]:
        return (int(math.ceil(self.width / self.cell - 1e-9)), int(math.ceil(self.height / self.cell - 1e-9)))

    def cell_of(self, points: np.ndarray) -> np.ndarray:
        """Integer cell (ix, iy) of points (..., 2), clamped to the grid."""
        nx, ny = self.shape
        idx = np.floor(np.asarray(points) / self.cell).astype(np.int64)
        return np.minimum(np.maximum(idx, 0), np.array([nx - 1, ny - 1]))  # np.clip's overhead is 10x this

    def center(self, cells: np.ndarray) -> np.ndarray:
        return (np.asarray(cells, dtype=float) + 0.5) * self.cell

    def centers(self) -> tuple[np.ndarray, np.ndarray]:
        nx, ny = self.shape
        return (np.arange(nx) + 0.5) * self.cell, (np.arange(ny) + 0.5) * self.cell


def occupancy(grid: Grid, centers: np.ndarray, radii: np.ndarray, inflate: float) -> np.ndarray:
    """Blocked cells (L, nx, ny) for circles at `centers` (L, M, 2) (one row per layer) of `radii` (M,),
    each grown by `inflate`; plus a band of `inflate` along the walls.

    Only a square patch around each circle is tested, so the cost is L * M * patch, not L * M * cells, and a
    circle that stays put is tested in one layer only.
    """
    return _levels(floats(centers), floats(radii), np.array([float(inflate)]), float(grid.cell), float(grid.width),
                   float(grid.height), *grid.shape).view(np.bool_)


def obstacle_costs(grid: Grid, centers: np.ndarray, radii: np.ndarray, hard: float, soft: float, j_margin: float,
                   j_blocked: float = INF) -> np.ndarray:
    """cell_costs(occupancy(.., hard), occupancy(.., soft), j_margin, j_blocked), in one pass over the patches."""
    levels = _levels(floats(centers), floats(radii), np.array([float(soft), float(hard)]), float(grid.cell),
                     float(grid.width), float(grid.height), *grid.shape)
    return _level_costs(levels, _costs_by_level(j_margin, j_blocked))


def narrow_necks(centers: np.ndarray, radii: np.ndarray, width: float, height: float, narrower: float
                 ) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Every gap narrower than `narrower` between two circles (M, 2), or between a circle and a wall, as
    (p, q, gap): the segment across it, surface to surface (overlapping circles: the point midway), and its width."""
    out = []
    d = centers[None, :, :] - centers[:, None, :]
    dist = np.hypot(d[..., 0], d[..., 1])
    gap = dist - radii[:, None] - radii[None, :]
    for a, b in zip(*np.nonzero(np.triu(gap < narrower, 1))):
        u = d[a, b] / max(dist[a, b], 1e-9)
        p, q = centers[a] + radii[a] * u, centers[b] - radii[b] * u
        out.append((p, q, float(gap[a, b])) if gap[a, b] > 0 else ((p + q) / 2, (p + q) / 2, 0.0))
    for a in range(len(radii)):
        x, y = centers[a]
        for near, point in ((x - radii[a], (0.0, y)), (width - x - radii[a], (width, y)),
                            (y - radii[a], (x, 0.0)), (height - y - radii[a], (x, height))):
            if near < narrower:
                u = np.array(point) - centers[a]
                surface = centers[a] + radii[a] * u / max(np.hypot(*u), 1e-9)
                out.append((surface, np.array(point), float(max(near, 0.0))))
    return out


def _near_segment(grid: Grid, p: np.ndarray, q: np.ndarray, reach: float):
    """(ix, iy, px, py, mask): the patch of cells around segment p-q, their centres, and which lie within `reach`."""
    xs, ys = grid.centers()
    lo, hi = np.minimum(p, q) - reach, np.maximum(p, q) + reach
    ix = np.nonzero((xs >= lo[0]) & (xs <= hi[0]))[0]
    iy = np.nonzero((ys >= lo[1]) & (ys <= hi[1]))[0]
    px, py = np.meshgrid(xs[ix], ys[iy], indexing="ij")
    seg = q - p
    t = np.clip(((px - p[0]) * seg[0] + (py - p[1]) * seg[1]) / max(float(seg @ seg), 1e-12), 0.0, 1.0)
    return ix, iy, px, py, np.hypot(px - p[0] - t * seg[0], py - p[1] - t * seg[1]) <= reach


def neck_masks(grid: Grid, centers: np.ndarray, radii: np.ndarray, narrower: float, wider: float, length: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """(closed, opened) cells (nx, ny) for circles (M, 2), from the gaps an agent cannot pass and those it can.

    Cell centres decide the grid, so a step between two free cells can cross a gap narrower than `narrower`
    (diagonally), and a gap wider than it can hold no free centre. Closed: every cell whose centre is within
    half a cell diagonal of a gap narrower than `narrower`, so no step between free cells, straight or diagonal,
    crosses it. Opened: for each gap from `narrower` up to `wider`, the cells within half a cell diagonal of the
    perpendicular through its middle, `length` either side, that are no nearer to any circle or wall than the
    gap's middle less half a cell diagonal."""
    closed, opened = np.zeros(grid.shape, dtype=bool), np.zeros(grid.shape, dtype=bool)
    reach = grid.cell / SQRT2
    for p, q, gap in narrow_necks(centers, radii, grid.width, grid.height, wider):
        if gap < narrower:
            ix, iy, _, _, near = _near_segment(grid, p, q, reach)
            if near.any():
                closed[ix[0]:ix[-1] + 1, iy[0]:iy[-1] + 1] |= near
            continue
        mid, seg = (p + q) / 2, q - p
        normal = np.array([-seg[1], seg[0]]) / max(float(np.hypot(*seg)), 1e-12)
        ix, iy, px, py, near = _near_segment(grid, mid - length * normal, mid + length * normal, reach)
        if near.any():
            clear = np.min(np.hypot(px[..., None] - centers[:, 0], py[..., None] - centers[:, 1]) - radii, axis=-1)
            clear = np.minimum(clear, np.minimum(np.minimum(px, grid.width - px), np.minimum(py, grid.height - py)))
            opened[ix[0]:ix[-1] + 1, iy[0]:iy[-1] + 1] |= near & (clear >= gap / 2 - reach)
    return closed, opened & ~closed


@functools.lru_cache(maxsize=8)
def _still_neck_masks(grid: Grid, centers: bytes, radii: bytes, narrower: float, wider: float, length: float):
    masks = neck_masks(grid, np.frombuffer(centers).reshape(-1, 2), np.frombuffer(radii), narrower, wider, length)
    for m in masks:
        m.setflags(write=False)
    return masks


def shape_necks(cost: np.ndarray, grid: Grid, centers: np.ndarray, radii: np.ndarray, narrower: float,
                pad: float, j_blocked: float, opened_value: float | None, wider: float | None = None,
                length: float = NECK_LENGTH) -> None:
    """`neck_masks` of the circles that stay put (the same centre in every layer of `centers` (L, M, 2)) applied
    in place to every layer of `cost` (L, nx, ny): closed cells BLOCKED, and with `opened_value` the opened ones
    at most that, except where a moving circle, grown by `pad`, covers them in that layer. Remembered from one
    world state to the next. The gaps between moving circles open and close as they move: left to the cells.
    `wider` defaults to `narrower` + NECK_OPEN cells."""
    wider = narrower + NECK_OPEN * grid.cell if wider is None else wider
    still = np.all(centers == centers[:1], axis=(0, 2)) if len(radii) else np.zeros(0, dtype=bool)
    if not still.any():
        return
    key = [np.ascontiguousarray(a, dtype=float).tobytes() for a in (centers[0, still], radii[still])]
    closed, opened = _still_neck_masks(grid, *key, narrower, wider, length)
    if opened_value is not None and opened.any():
        if still.all():
            cost[:, opened] = np.minimum(cost[:, opened], opened_value)
        else:
            free = opened & ~occupancy(grid, centers[:, ~still], radii[~still], pad)
            cost[free] = np.minimum(cost[free], opened_value)
    if closed.any():
        cost[:, closed] = np.maximum(cost[:, closed], j_blocked)


@jit
def _levels(centers, radii, inflates, cell, width, height, nx, ny):
    """Per layer and cell, bit k set where `occupancy` with inflates[k] blocks it."""
    layers = centers.shape[0]
    fixed = np.zeros((nx, ny), dtype=np.uint8)  # what every layer has: the walls and the circles that stay put
    for k in range(inflates.shape[0]):
        inflate, bit = inflates[k], np.uint8(1 << k)
        for ix in range(nx):
            x = (ix + 0.5) * cell
            for iy in range(ny):
                y = (iy + 0.5) * cell
                if x < inflate or x > width - inflate or y < inflate or y > height - inflate:
                    fixed[ix, iy] |= bit
    still = np.ones(centers.shape[1], dtype=np.bool_)
    for m in range(centers.shape[1]):
        still[m] = layers > 1
        for n in range(1, layers):
            if centers[n, m, 0] != centers[0, m, 0] or centers[n, m, 1] != centers[0, m, 1]:
                still[m] = False
                break
        if still[m]:  # tested in one layer only
            _stamp(fixed, centers[0, m, 0], centers[0, m, 1], radii[m], inflates, cell, nx, ny)
    levels = np.empty((layers, nx, ny), dtype=np.uint8)
    for n in range(layers):
        levels[n] = fixed
        for m in range(centers.shape[1]):
            if not still[m]:
                _stamp(levels[n], centers[n, m, 0], centers[n, m, 1], radii[m], inflates, cell, nx, ny)
    return levels


@jit
def _stamp(out, cx, cy, radius, inflates, cell, nx, ny):
    """Set bit k of the cells of `out` (nx, ny) whose centres are within radius + inflates[k] of (cx, cy) (one or
    two inflates). Only a square patch around the circle is tested: beyond its own, a circle's test fails anyway."""
    r0 = (radius + inflates[0]) * (radius + inflates[0])
    r1 = (radius + inflates[-1]) * (radius + inflates[-1])
    half = int(math.ceil(max(radius + inflates[0], radius + inflates[-1]) / cell)) + 1
    bx, by = int(math.floor(cx / cell)), int(math.floor(cy / cell))
    bits = np.uint8(3 if inflates.shape[0] == 2 else 1)
    for ix in range(max(bx - half, 0), min(bx + half + 1, nx)):
        dx = (ix + 0.5) * cell - cx
        dx2, row = dx * dx, out[ix]
        for iy in range(max(by - half, 0), min(by + half + 1, ny)):  # no branch: the loop vectorises
            dy = (iy + 0.5) * cell - cy
            d2 = dx2 + dy * dy
            row[iy] |= (np.uint8(d2 < r0) | (np.uint8(d2 < r1) << 1)) & bits


@jit
def _level_costs(levels, value):
    out = np.empty(levels.shape)
    flat_l, flat_o = levels.ravel(), out.ravel()
    for k in range(flat_l.shape[0]):
        flat_o[k] = value[flat_l[k]]
    return out


def weighted_wavefront(free: np.ndarray, seeds: np.ndarray, w_axis: float, w_diag: float,
                       near: tuple[int, int, int] | None = None, toll: np.ndarray | None = None) -> np.ndarray:
    """Cost-to-seeds through free cells (seeds count as free) with 8-connected steps weighted w_axis and
    w_diag, and a step into a cell costing that cell's `toll` (nx, ny) more (the margin band's cost per layer;
    tolls take one value besides 0): Dijkstra on the grid, its priority queue four first-in-first-out queues
    (one per step weight, toll or none: cells leave in order of cost, so each queue is sorted by itself). Every
    correct Dijkstra gives the same floating-point sums (a cell's is its cheapest settled neighbour's plus one
    step, step weight and toll added first): scipy's on the grid graph too, to the bit. `near` (x, y, r): only
    the cells within r of cell (x, y) along each axis are needed; the search stops once they are all settled
    (their costs are final then), the others left too high."""
    passable = free | seeds
    return _wavefront(passable, seeds, w_axis, w_diag, near, *_split_tolls(toll, passable))


def margin_tolls(last: np.ndarray) -> np.ndarray:
    """The toll of a step into each cell at t_f, from that layer's cell costs `last`: the margin band's cost
    where the cell is free, 0 where it is blocked (no wavefront enters it)."""
    return np.where(last < BLOCKED, last, 0.0)


def _split_tolls(toll: np.ndarray | None, cells: np.ndarray) -> tuple[np.ndarray, float]:
    """(the tolled cells, their one toll) of `toll` over `cells`; no toll: none tolled."""
    if toll is None:
        return np.zeros(cells.shape, dtype=np.bool_), 0.0
    tolled = toll != 0
    levels = np.unique(toll[cells & tolled])
    if len(levels) > 1:
        raise ValueError(f"tolls take one value besides 0, got {levels.tolist()}")
    return tolled, float(levels[0]) if len(levels) else 0.0


def _wavefront(passable, seeds, w_axis, w_diag, near, tolled, toll_value):
    sx, sy, radius = (-1, -1, -1) if near is None else near
    return _dijkstra(passable, seeds, float(w_axis), float(w_diag), tolled, toll_value, int(sx), int(sy), int(radius))


@jit
def _padded(mask):
    """mask (nx, ny) flattened with a border of False cells around it: neighbours need no bounds checks."""
    nx, ny = mask.shape
    out = np.zeros((nx + 2, ny + 2), dtype=np.bool_)
    out[1:-1, 1:-1] = mask
    return out.ravel()


@jit
def _unpadded(flat, nx, ny):
    return flat.reshape((nx + 2, ny + 2))[1:-1, 1:-1].copy()


@jit
def _dijkstra(passable, seeds, w_axis, w_diag, tolled, toll_value, sx, sy, radius):
    nx, ny = passable.shape
    row = ny + 2
    x0, x1, y0, y1 = max(sx - radius, 0), min(sx + radius + 1, nx), max(sy - radius, 0), min(sy + radius + 1, ny)
    wanted = 0  # the passable cells near (sx, sy), if only they are needed
    if sx >= 0:
        for x in range(x0, x1):
            for y in range(y0, y1):
                wanted += passable[x, y]
    steps = np.array([row, -row, 1, -1, row + 1, row - 1, -row + 1, -row - 1])  # the axes, then the diagonals
    weights = np.array([w_axis, w_diag, w_axis + toll_value, w_diag + toll_value])  # queue q's step cost
    open_ = _padded(passable)
    toll_at = _padded(tolled)
    dist = np.full(open_.shape[0], np.inf)
    seed_cells = np.flatnonzero(_padded(seeds))
    size = open_.shape[0] * 4 + 1
    key, cell = np.empty((4, size)), np.empty((4, size), dtype=np.int64)
    head, tail = np.zeros(4, dtype=np.int64), np.zeros(4, dtype=np.int64)
    s_head = 0
    for c in seed_cells:
        dist[c] = 0.0
    while True:
        if s_head < seed_cells.shape[0]:  # the seeds first (cost 0), then the cheapest queue head
            c, d = seed_cells[s_head], 0.0
            s_head += 1
        else:
            q = -1
            for k in range(4):  # the first of equal heads, as the two queues of old (axis before diagonal)
                if head[k] < tail[k] and (q < 0 or key[k, head[k]] < key[q, head[q]]):
                    q = k
            if q < 0:
                break
            c, d = cell[q, head[q]], key[q, head[q]]
            head[q] += 1
        if d > dist[c] or not open_[c]:  # already settled at a lower cost (or a seed settled twice)
            continue
        open_[c] = False
        if sx >= 0:
            x, y = c // row - 1, c % row - 1
            if x0 <= x < x1 and y0 <= y < y1:
                wanted -= 1
                if wanted == 0:
                    break
        # offer the step's cost to the open neighbours; the improved ones join their step's queue (written out,
        # not a helper: arrays passed to a helper per cell cost their reference counting, a sixth of the search)
        q = 2 if toll_at[c] else 0
        cost = d + weights[q]
        for k in range(4):
            n = c + steps[k]
            if open_[n] and cost < dist[n]:
                dist[n] = cost
                key[q, tail[q]], cell[q, tail[q]] = cost, n
                tail[q] += 1
        q += 1
        cost = d + weights[q]
        for k in range(4, 8):
            n = c + steps[k]
            if open_[n] and cost < dist[n]:
                dist[n] = cost
                key[q, tail[q]], cell[q, tail[q]] = cost, n
                tail[q] += 1
    return _unpadded(dist, nx, ny)


class GridGraph:
    """The cells free at t_f, shared by every agent's wavefronts in a tick; `distances` is `weighted_wavefront`
    with some of them removed."""

    def __init__(self, free: np.ndarray, w_axis: float, w_diag: float, toll: np.ndarray | None = None) -> None:
        self.free, self.w_axis, self.w_diag = free, w_axis, w_diag
        self._tolls = _split_tolls(toll, np.ones(free.shape, dtype=np.bool_))  # once, not per query

    def distances(self, seeds: np.ndarray, removed: np.ndarray | None = None,
                  near: tuple[int, int, int] | None = None) -> np.ndarray:
        free = self.free if removed is None else self.free & ~removed
        return _wavefront(free | seeds, seeds, self.w_axis, self.w_diag, near, *self._tolls)


def wavefront(free: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """4-connected breadth-first distance (in steps) from `seeds` through `free` cells; inf if unreachable.
    Seeds count as free."""
    return _breadth_first(free | seeds, seeds)


@jit
def _breadth_first(passable, seeds):
    nx, ny = passable.shape
    row = ny + 2
    steps = np.array([row, -row, 1, -1])
    open_ = _padded(passable)
    dist = np.full(open_.shape[0], np.inf)
    queue = np.flatnonzero(_padded(seeds))
    tail = queue.shape[0]
    queue = np.concatenate((queue, np.empty(open_.shape[0], dtype=np.int64)))
    for c in queue[:tail]:
        dist[c] = 0.0
        open_[c] = False
    head = 0
    while head < tail:
        c = queue[head]
        head += 1
        for k in range(4):
            n = c + steps[k]
            if open_[n]:
                open_[n] = False
                dist[n] = dist[c] + 1.0
                queue[tail] = n
                tail += 1
    return _unpadded(dist, nx, ny)


def cell_costs(blocked: np.ndarray, margin: np.ndarray | None = None, j_margin: float = 0.0, j_blocked: float = INF) -> np.ndarray:
    """Per layer and cell: j_blocked where blocked, j_margin in the margin band around obstacles, 0 elsewhere.
    A finite j_blocked (larger than any real path's cost) lets an agent that is already too close plan its
    way out instead of finding no path at all."""
    return _cell_costs(blocked, blocked if margin is None else margin, _costs_by_level(j_margin if margin is not None else 0.0, j_blocked))


def _costs_by_level(j_margin: float, j_blocked: float) -> np.ndarray:
    """A cell's cost by 2 blocked + margin."""
    return np.array([0.0, float(j_margin), float(j_blocked), float(j_blocked)])


@jit
def _cell_costs(blocked, margin, value):
    out = np.empty(blocked.shape)
    flat_b, flat_m, flat_o = blocked.ravel().view(np.uint8), margin.ravel().view(np.uint8), out.ravel()
    for k in range(flat_b.shape[0]):  # a look-up, not a branch: 4x faster on real grids
        flat_o[k] = value[2 * flat_b[k] + flat_m[k]]
    return out


def backward(j_final: np.ndarray, cost: np.ndarray, j_t: float, j_s: float, connectivity: int = 4,
             reserved: np.ndarray | None = None, start: np.ndarray | None = None) -> np.ndarray:
    """Eq. 28 from the last layer back to the first, each visited (layer, cell) adding its cell cost:
    J(t_n, c) = cost(t_n, c) + min_a J(t_{n+1}, c + a) + j_a. Returns J (L, nx, ny).

    `reserved` (L, nx, ny), for one agent's plan: cells booked by better-ranked agents are infinite, and
    layer 0 costs nothing (the agent is where it is). `start` (a cell), for the forward search from it: only
    the cells it can reach by layer n (n cells along each axis) are computed, the same numbers, and the others
    are left infinite: a tenth of the work with the default 16 layers."""
    mine = reserved is not None
    sx, sy = (-1, -1) if start is None else (int(start[0]), int(start[1]))
    return _backward(floats(j_final), floats(cost), reserved if mine else np.zeros((0, 0, 0), dtype=bool), mine,
                     float(j_t), float(j_s + j_t), float(SQRT2 * j_s + j_t), connectivity == 8, sx, sy)


@jit
def _backward(j_final, cost, reserved, mine, j_stay, j_axis, j_diag, diagonal, sx, sy):
    layers, nx, ny = cost.shape
    cone = sx >= 0
    j = np.full(cost.shape, np.inf) if cone else np.empty(cost.shape)
    nxt = np.full((nx + 2, ny + 2), np.inf)  # layer n + 1 with a border of inf: off-grid moves cost inf
    own = np.empty((nx, ny))  # one agent's plan: layer n's costs with the reservations
    for n in range(layers - 1, -1, -1):
        x0, x1, y0, y1 = _box(cone, sx, sy, n, nx, ny)
        here = cost[n]
        if mine:
            for x in range(x0, x1):
                for y in range(y0, y1):
                    own[x, y] = 0.0 if n == 0 else (np.inf if reserved[n, x, y] else here[x, y])
            here = own
        if n == layers - 1:
            for x in range(x0, x1):
                for y in range(y0, y1):
                    j[n, x, y] = j_final[x, y] + here[x, y]
            continue
        b0, b1, c0, c1 = _box(cone, sx, sy, n + 1, nx, ny)  # every neighbour of layer n's cells
        nxt[b0 + 1 : b1 + 1, c0 + 1 : c1 + 1] = j[n + 1, b0:b1, c0:c1]
        # the cheapest neighbour, then its step cost: min(a + c, b + c) = min(a, b) + c in floating point too
        if diagonal:
            for x in range(x0 + 1, x1 + 1):
                for y in range(y0 + 1, y1 + 1):
                    axis = _min(_min(nxt[x - 1, y], nxt[x + 1, y]), _min(nxt[x, y - 1], nxt[x, y + 1]))
                    diag = _min(_min(nxt[x - 1, y - 1], nxt[x - 1, y + 1]), _min(nxt[x + 1, y - 1], nxt[x + 1, y + 1]))
                    best = _min(_min(nxt[x, y] + j_stay, axis + j_axis), diag + j_diag)
                    j[n, x - 1, y - 1] = best + here[x - 1, y - 1]
        else:
            for x in range(x0 + 1, x1 + 1):
                for y in range(y0 + 1, y1 + 1):
                    axis = _min(_min(nxt[x - 1, y], nxt[x + 1, y]), _min(nxt[x, y - 1], nxt[x, y + 1]))
                    j[n, x - 1, y - 1] = _min(nxt[x, y] + j_stay, axis + j_axis) + here[x - 1, y - 1]
    return j


@inline
def _box(cone, sx, sy, n, nx, ny):
    """The cells (x0..x1-1, y0..y1-1) computed in layer n: within n of the start, or all."""
    if cone:
        return max(sx - n, 0), min(sx + n + 1, nx), max(sy - n, 0), min(sy + n + 1, ny)
    return 0, nx, 0, ny


@inline
def _min(a, b):
    return a if a < b else b  # np.minimum without the NaN check (there are none): it vectorises


def final_layer(
    free: np.ndarray, goal: np.ndarray, j_t: float, j_s: float, connectivity: int = 4, graph: "GridGraph | None" = None,
    near: tuple[int, int, int] | None = None, toll: np.ndarray | None = None,
) -> np.ndarray:
    """J(t_f): the wavefront from the goal (Algorithm 1, step 3) in units of eq. 27's step costs, and with
    `toll` (the last layer's cell costs) the cost of each cell stepped into too. With connectivity 8 and a
    `graph` built on a larger free mask (and the same toll), the cells missing from `free` are removed.
    `near`: only the cells there are needed (`weighted_wavefront`)."""
    if graph is not None and connectivity == 8:
        return graph.distances(goal, graph.free & ~free, near)
    if connectivity == 4 and toll is None:
        return wavefront(free, goal) * (j_s + j_t)
    w_diag = SQRT2 * j_s + j_t if connectivity == 8 else INF
    return weighted_wavefront(free, goal, j_s + j_t, w_diag, near, toll)


def cost_grid(cost: np.ndarray, goal: np.ndarray, j_t: float = 1.0, j_s: float = 1.0, connectivity: int = 4) -> np.ndarray:
    """Algorithm 1: J (L, nx, ny) for per-layer cell costs (or a boolean `blocked` array: inf where True) and a
    boolean `goal` mask (the goal cell(s) at t_f, cost 0). If the goal is walled in at t_f (a moving obstacle
    on it), the wavefront ignores the obstacles of that layer rather than leave the whole grid infinite."""
    if cost.dtype == bool:
        cost = cell_costs(cost)
    free = cost[-1] < BLOCKED
    j_final = final_layer(free, goal, j_t, j_s, connectivity)
    if not np.isfinite(j_final[free]).any():
        j_final = final_layer(np.ones_like(goal), goal, j_t, j_s, connectivity)
    return backward(j_final, cost, j_t, j_s, connectivity)
