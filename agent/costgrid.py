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
margins is dear but not closed. Everything is whole-array numpy: one layer of the DP is five shifted minima.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

INF = np.inf
BLOCKED = 1e4  # cost per layer in a cell an agent would touch an obstacle in: above any real path
# actions as (dx, dy) in cells; index 0 is "stay" (eq. 26); connectivity 8 adds the diagonals
ACTIONS = np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]], dtype=np.int64)
DIAGONALS = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=np.int64)
SQRT2 = float(np.sqrt(2.0))


def actions(connectivity: int = 4) -> np.ndarray:
    return ACTIONS if connectivity == 4 else np.vstack([ACTIONS, DIAGONALS])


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

    @property
    def shape(self) -> tuple[int, int]:
        return (int(math.ceil(self.width / self.cell - 1e-9)), int(math.ceil(self.height / self.cell - 1e-9)))

    def cell_of(self, points: np.ndarray) -> np.ndarray:
        """Integer cell (ix, iy) of points (..., 2), clamped to the grid."""
        nx, ny = self.shape
        idx = np.floor(np.asarray(points) / self.cell).astype(np.int64)
        idx[..., 0] = np.clip(idx[..., 0], 0, nx - 1)
        idx[..., 1] = np.clip(idx[..., 1], 0, ny - 1)
        return idx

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
    nx, ny = grid.shape
    layers = centers.shape[0]
    blocked = np.zeros((layers, nx, ny), dtype=bool)
    xs, ys = grid.centers()
    wall_x = (xs < inflate) | (xs > grid.width - inflate)
    wall_y = (ys < inflate) | (ys > grid.height - inflate)
    blocked |= wall_x[None, :, None] | wall_y[None, None, :]
    m = centers.shape[1]
    if m == 0:
        return blocked
    still = np.all(centers == centers[0:1], axis=(0, 2))
    if still.any() and layers > 1:  # circles that do not move are rasterised once, not once per layer
        blocked |= occupancy(grid, centers[0:1, still], radii[still], inflate)[0]
        if still.all():
            return blocked
        centers, radii = centers[:, ~still], radii[~still]
    reach = radii + inflate  # (M,)
    half = int(math.ceil(float(reach.max()) / grid.cell)) + 1
    offs = np.arange(-half, half + 1)
    base = np.floor(centers / grid.cell).astype(np.int64)  # (L, M, 2)
    ix = base[..., 0, None, None] + offs[None, None, :, None]  # (L, M, P, 1)
    iy = base[..., 1, None, None] + offs[None, None, None, :]  # (L, M, 1, P)
    dx = (ix + 0.5) * grid.cell - centers[..., 0, None, None]
    dy = (iy + 0.5) * grid.cell - centers[..., 1, None, None]
    inside = dx * dx + dy * dy < (reach * reach)[None, :, None, None]
    valid = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
    hit = inside & valid
    layer = np.broadcast_to(np.arange(layers)[:, None, None, None], hit.shape)
    ixb = np.broadcast_to(ix, hit.shape)
    iyb = np.broadcast_to(iy, hit.shape)
    blocked[layer[hit], ixb[hit], iyb[hit]] = True
    return blocked


def shifted_min(a: np.ndarray) -> np.ndarray:
    """min over the four 4-neighbours of each cell (inf beyond the border); works on (..., nx, ny)."""
    out = np.full_like(a, INF)
    np.minimum(out[..., 1:, :], a[..., :-1, :], out=out[..., 1:, :])
    np.minimum(out[..., :-1, :], a[..., 1:, :], out=out[..., :-1, :])
    np.minimum(out[..., :, 1:], a[..., :, :-1], out=out[..., :, 1:])
    np.minimum(out[..., :, :-1], a[..., :, 1:], out=out[..., :, :-1])
    return out


def shifted_min_diagonal(a: np.ndarray) -> np.ndarray:
    """min over the four diagonal neighbours of each cell (inf beyond the border)."""
    out = np.full_like(a, INF)
    np.minimum(out[..., 1:, 1:], a[..., :-1, :-1], out=out[..., 1:, 1:])
    np.minimum(out[..., :-1, :-1], a[..., 1:, 1:], out=out[..., :-1, :-1])
    np.minimum(out[..., 1:, :-1], a[..., :-1, 1:], out=out[..., 1:, :-1])
    np.minimum(out[..., :-1, 1:], a[..., 1:, :-1], out=out[..., :-1, 1:])
    return out


def _grid_edges(passable: np.ndarray, w_axis: float, w_diag: float) -> csr_matrix:
    """The 8-connected grid graph of passable cells, both directions, as a sparse matrix."""
    nx, ny = passable.shape
    idx = np.arange(nx * ny).reshape(nx, ny)
    rows, cols, wts = [], [], []
    for dx, dy, wt in ((1, 0, w_axis), (0, 1, w_axis), (1, 1, w_diag), (1, -1, w_diag)):
        a = passable[max(-dx, 0): nx - max(dx, 0), max(-dy, 0): ny - max(dy, 0)]
        b = passable[max(dx, 0): nx + min(dx, 0) or None, max(dy, 0): ny + min(dy, 0) or None]
        both = a & b
        src = idx[max(-dx, 0): nx - max(dx, 0), max(-dy, 0): ny - max(dy, 0)][both]
        dst = idx[max(dx, 0): nx + min(dx, 0) or None, max(dy, 0): ny + min(dy, 0) or None][both]
        rows += [src, dst]
        cols += [dst, src]
        wts += [np.full(len(src), wt)] * 2
    return csr_matrix((np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), shape=(nx * ny, nx * ny))


def weighted_wavefront(free: np.ndarray, seeds: np.ndarray, w_axis: float, w_diag: float) -> np.ndarray:
    """Cost-to-seeds through free cells with 8-connected steps weighted w_axis and w_diag: Dijkstra on the
    grid graph of passable cells (scipy's, in C); tests pin it to a plain Bellman-Ford relaxation."""
    passable = free | seeds
    sources = np.flatnonzero(seeds)
    if len(sources) == 0:
        return np.full(passable.shape, INF)
    dist = dijkstra(_grid_edges(passable, w_axis, w_diag), directed=False, indices=sources, min_only=True)
    return dist.reshape(passable.shape)


class GridGraph:
    """`weighted_wavefront` for many queries on one free mask: the graph is built once (per world state) and
    each query prices the edges of its extra removed cells out instead of rebuilding it. Same results."""

    def __init__(self, free: np.ndarray, w_axis: float, w_diag: float) -> None:
        self.free, self.w_axis, self.w_diag = free, w_axis, w_diag
        self.graph = _grid_edges(free, w_axis, w_diag)
        self._rows = np.repeat(np.arange(free.size), np.diff(self.graph.indptr))

    def distances(self, seeds: np.ndarray, removed: np.ndarray | None = None) -> np.ndarray:
        if np.any(seeds & ~self.free):  # a seed in a blocked cell counts as free: rebuild for that rare case
            free = self.free if removed is None else self.free & ~removed
            return weighted_wavefront(free, seeds, self.w_axis, self.w_diag)
        graph = self.graph
        if removed is not None and np.any(removed & self.free):
            cut = (removed & ~seeds).ravel()
            data = graph.data.copy()
            data[cut[self._rows] | cut[graph.indices]] = INF
            graph = csr_matrix((data, graph.indices, graph.indptr), shape=graph.shape)
        sources = np.flatnonzero(seeds)
        if len(sources) == 0:
            return np.full(self.free.shape, INF)
        dist = dijkstra(graph, directed=False, indices=sources, min_only=True).reshape(self.free.shape)
        if removed is not None:
            dist[removed & ~seeds] = INF
        return dist


def wavefront(free: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """4-connected breadth-first distance (in steps) from `seeds` through `free` cells; inf if unreachable.
    Seeds count as free. One numpy dilation per wavefront level."""
    dist = np.full(free.shape, INF)
    frontier = seeds.copy()
    passable = free | seeds
    visited = frontier.copy()
    level = 0
    while frontier.any():
        dist[frontier] = level
        grown = np.zeros_like(frontier)
        grown[1:, :] |= frontier[:-1, :]
        grown[:-1, :] |= frontier[1:, :]
        grown[:, 1:] |= frontier[:, :-1]
        grown[:, :-1] |= frontier[:, 1:]
        frontier = grown & passable & ~visited
        visited |= frontier
        level += 1
    return dist


def cell_costs(blocked: np.ndarray, margin: np.ndarray | None = None, j_margin: float = 0.0, j_blocked: float = INF) -> np.ndarray:
    """Per layer and cell: j_blocked where blocked, j_margin in the margin band around obstacles, 0 elsewhere.
    A finite j_blocked (larger than any real path's cost) lets an agent that is already too close plan its
    way out instead of finding no path at all."""
    cost = np.where(blocked, j_blocked, 0.0)
    if margin is not None:
        cost[margin & ~blocked] = j_margin
    return cost


def backward(j_final: np.ndarray, cost: np.ndarray, j_t: float, j_s: float, connectivity: int = 4) -> np.ndarray:
    """Eq. 28 from the last layer back to the first, each visited (layer, cell) adding its cell cost:
    J(t_n, c) = cost(t_n, c) + min_a J(t_{n+1}, c + a) + j_a. Returns J (L, nx, ny)."""
    layers = cost.shape[0]
    j = np.empty(cost.shape)
    j[-1] = j_final + cost[-1]
    for n in range(layers - 2, -1, -1):
        nxt = j[n + 1]
        layer = np.minimum(nxt + j_t, shifted_min(nxt) + (j_s + j_t))
        if connectivity == 8:
            np.minimum(layer, shifted_min_diagonal(nxt) + (SQRT2 * j_s + j_t), out=layer)
        j[n] = layer + cost[n]
    return j


def final_layer(
    free: np.ndarray, goal: np.ndarray, j_t: float, j_s: float, connectivity: int = 4, graph: "GridGraph | None" = None
) -> np.ndarray:
    """J(t_f): the wavefront from the goal (Algorithm 1, step 3) in units of eq. 27's step costs. With
    connectivity 8 and a `graph` built on a larger free mask, the cells missing from `free` are removed."""
    if connectivity == 4:
        return wavefront(free, goal) * (j_s + j_t)
    if graph is not None:
        return graph.distances(goal, graph.free & ~free)
    return weighted_wavefront(free, goal, j_s + j_t, SQRT2 * j_s + j_t)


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
