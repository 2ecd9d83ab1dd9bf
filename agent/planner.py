"""The multi-agent planner (Algorithm 2) as one agent's share of it: read the reservation table, plan through
the cost grid around what higher-priority agents claimed, claim the path.

Algorithm 2 sets the cells of each higher-priority path to infinity in J and searches forward by eq. 29.
Here the claimed cells (grown by the agent footprint, see `footprint`) are blocked in the agent's own copy of
the grid and the backward pass of eq. 28 is rerun over the window, so the forward search of eq. 29 never
walks into a dead end: it is the exact optimum given the reservations. The base grid is never modified
(Algorithm 2, step 6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol, Sequence

import numpy as np

from agent.costgrid import (BLOCKED, INF, Grid, GridGraph, action_costs, actions, backward, cell_costs, final_layer,
                            margin_tolls)
from agent.kernels import jit


DETOUR_PENALTY = 60  # steps: cost-to-go added where only a way through others' t_f cells reaches the goal
TRAIL_CELLS = 1.5  # cells: a goal a moving obstacle covers at t_f is moved this far behind its trailing edge
TRAIL_MIN_SPEED = 0.02  # m/s: an obstacle slower than this has no trailing side (the goal stays)
ENCIRCLE_CLASS, PLAN_CLASS = 0, 1  # priority (class, id): encircling and beta agents first, then the planners


@dataclass(frozen=True)
class Claim:
    """One agent's path for one planning round: cells (T + 1, 2) at layers 0..T."""

    agent_id: int
    priority: tuple
    cells: np.ndarray


class Turn(NamedTuple):
    """A planner's turn: every claim booked so far this round (all better-ranked planners') and every member's
    priority (so the non-planners' paths, which they do not send, can be derived: `coordinator.table`)."""

    claims: tuple[Claim, ...]
    priorities: tuple[tuple[int, int], ...]


class SlotTable(Protocol):
    """What an agent needs of the reservation table: the coordinator's behind Zenoh, or a local one in-process.
    Per round every agent says `done`; a planner first waits for its `turn`, then `claim`s its path."""

    def turn(self, round_id: int, agent_id: int, priority: tuple) -> Turn | None:
        """Wait until every better-ranked member is done; None: no table to plan with this round."""

    def claim(self, round_id: int, agent_id: int, priority: tuple, cells: np.ndarray) -> bool:
        """Book the path; False if it would double-book a (layer, cell) slot or swap cells with a claim."""

    def done(self, round_id: int, agent_id: int, priority: tuple) -> None:
        """This agent's part of the round is over."""


def footprint_mask(shape: tuple[int, int, int], claims: Sequence[Claim], exclude: int, radius: int) -> np.ndarray:
    """Layers x cells blocked by others' claims: each claimed cell grown by `radius` cells (Chebyshev), so two
    agents' planned cells are always at least radius + 1 cells apart. With 0.25 m cells and radius 1 that is
    0.5 m between centres, more than the 0.4 m of two 0.2 m agents."""
    mask = np.zeros(shape, dtype=bool)
    for c in claims:
        if c.agent_id != exclude:
            _stamp_squares(mask, np.ascontiguousarray(c.cells, dtype=np.int64), int(radius))
    return mask


@jit
def _stamp_squares(mask, cells, radius):
    layers, nx, ny = mask.shape
    for n in range(min(layers, cells.shape[0])):
        for ix in range(max(cells[n, 0] - radius, 0), min(cells[n, 0] + radius + 1, nx)):
            for iy in range(max(cells[n, 1] - radius, 0), min(cells[n, 1] + radius + 1, ny)):
                mask[n, ix, iy] = True


def plan(
    cost: np.ndarray,
    reserved: np.ndarray,
    start: np.ndarray,
    goal: tuple[int, int],
    j_t: float = 1.0,
    j_s: float = 1.0,
    connectivity: int = 4,
    graph: GridGraph | None = None,
    margin_wavefront: bool = False,
) -> np.ndarray | None:
    """Cells (L, 2) from `start` at layer 0 towards `goal`, through per-layer cell costs `cost` (BLOCKED where
    an obstacle is touched, or a boolean array) avoiding cells `reserved` by higher-priority agents; None if
    not even the first step is possible.

    The wavefront of J(t_f) treats the cells reserved at t_f as obstacles too, so an agent is led around one
    that sits on the ring rather than told to wait for it beyond the window; where those cells cut the agent
    off from the goal altogether, the wavefront through them, plus DETOUR_PENALTY steps, takes over for the
    cells they cut off. The start cell is never refused (the agent is there). `graph` (8-connectivity only):
    the grid graph of the cells free at t_f, built once per world state (`Forecast.grid_graph`), with the same
    tolls. `margin_wavefront`: J(t_f) counts the cell costs of t_f (the margin band) as well as the steps, so
    a way along a margin band longer than the window is not dearer than waiting at its mouth for ever.
    """
    if cost.dtype == bool:
        cost = cell_costs(cost)
    goal_mask = _mask(cost.shape[1:], goal)
    free = cost[-1] < BLOCKED
    near = (int(start[0]), int(start[1]), cost.shape[0] - 1)  # the last layer's cells the forward search reads
    toll = margin_tolls(cost[-1]) if margin_wavefront else None
    j_final = final_layer(free & ~reserved[-1], goal_mask, j_t, j_s, connectivity, graph, near, toll)
    if not np.isfinite(j_final[tuple(start)]):
        # the agent's own cell is cut off from the goal (by agents sitting at t_f, or by obstacles around it):
        # cells without a way around get a finite, dear cost-to-go through the others' cells
        through = final_layer(free, goal_mask, j_t, j_s, connectivity, graph, None, toll)
        if not np.isfinite(through[free]).any():
            through = final_layer(np.ones_like(goal_mask), goal_mask, j_t, j_s, connectivity)
        j_final = np.where(np.isfinite(j_final), j_final, through + DETOUR_PENALTY * (j_s + j_t))
    j = backward(j_final, cost, j_t, j_s, connectivity, reserved, start)  # only what the forward search reads
    return extract(j, start, j_t, j_s, goal, connectivity)


def trailing_point(point: np.ndarray, centre: np.ndarray, velocity: np.ndarray, radius: float, beyond: float) -> np.ndarray:
    """Where to wait for `point`, inside a disc (centre, radius) moving at `velocity`: on the line through
    `point` along the motion, `beyond` metres behind the disc's trailing edge. `point` comes free from that side
    first, so an agent there follows the disc onto it."""
    ahead = velocity / float(np.hypot(velocity[0], velocity[1]))
    d = point - centre
    along = float(d @ ahead)
    back = along + math.sqrt(max(along * along - float(d @ d) + radius * radius, 0.0))  # to the trailing edge
    return point - ahead * (back + beyond)


def _mask(shape: tuple[int, int], cell: tuple[int, int]) -> np.ndarray:
    m = np.zeros(shape, dtype=bool)
    m[cell] = True
    return m


def extract(
    j: np.ndarray, start: np.ndarray, j_t: float, j_s: float, goal: tuple[int, int] | None = None, connectivity: int = 4
) -> np.ndarray | None:
    """Forward search of eq. 29: at each layer the action attaining the minimum of eq. 28. Waiting now and
    moving later often cost the same; such ties go first to the action that leaves the least cost after it
    (the move, which pays its step now), so the agent makes progress now instead of putting it off beyond the
    receding window. The wavefront at t_f cannot decide that: it leaves out the margin costs, so it may rank
    the agent's own cell nearer than the first cell of the cheaper way round, and the agent waits every tick.
    Then to the cell nearer the goal by the wavefront (a cell it cannot rank, reserved or cut off at t_f,
    stays in the tie, else an agent whose way passes a settled neighbour's cells waits for ever); then to
    the cell nearer the goal in a straight line (of the many equal staircases, the one that hugs the straight
    line, the same one every tick); then by action order (stay, +x, -x, +y, -y). A path stops at a dead end
    by staying."""
    gx, gy = (-1, -1) if goal is None else (int(goal[0]), int(goal[1]))
    path = _extract(np.ascontiguousarray(j, dtype=np.float64), int(start[0]), int(start[1]), actions(connectivity),
                    action_costs(connectivity, j_t, j_s), gx, gy, goal is not None)
    return None if path.shape[0] == 0 else path


@jit
def _extract(j, sx, sy, moves, costs, gx, gy, has_goal):
    layers, nx, ny = j.shape
    path = np.empty((layers, 2), dtype=np.int64)
    path[0, 0], path[0, 1] = sx, sy
    vals = np.empty(len(moves))
    tied = np.empty(len(moves), dtype=np.int64)
    for n in range(1, layers):
        best = np.inf
        for a in range(len(moves)):
            cx, cy = path[n - 1, 0] + moves[a, 0], path[n - 1, 1] + moves[a, 1]
            vals[a] = (j[n, cx, cy] if 0 <= cx < nx and 0 <= cy < ny else np.inf) + costs[a]  # off-grid: inf
            best = min(best, vals[a])
        if not np.isfinite(best):
            if n == 1:
                return np.empty((0, 2), dtype=np.int64)
            for m in range(n, layers):
                path[m] = path[n - 1]
            break
        count, rest = 0, np.inf
        for a in range(len(moves)):
            if vals[a] <= best + 1e-9:
                tied[count] = a
                count += 1
                rest = min(rest, vals[a] - costs[a])
        if count > 1:  # the least cost left after this step: of equal paths, the one that moves now
            kept = 0
            for k in range(count):
                if vals[tied[k]] - costs[tied[k]] <= rest + 1e-9:
                    tied[kept] = tied[k]
                    kept += 1
            count = kept
        if count > 1:  # nearer the goal by J at t_f; a cell it cannot rank (cut off or reserved at t_f) stays tied
            near = np.inf
            for k in range(count):
                near = min(near, j[layers - 1, path[n - 1, 0] + moves[tied[k], 0], path[n - 1, 1] + moves[tied[k], 1]])
            kept = 0
            for k in range(count):
                togo = j[layers - 1, path[n - 1, 0] + moves[tied[k], 0], path[n - 1, 1] + moves[tied[k], 1]]
                if togo <= near + 1e-9 or not np.isfinite(togo):
                    tied[kept] = tied[k]
                    kept += 1
            count = kept
        if has_goal and count > 1:  # nearer the goal in a straight line, the first of equals
            first, line = tied[0], np.inf
            for k in range(count):
                d = math.hypot(path[n - 1, 0] + moves[tied[k], 0] - gx, path[n - 1, 1] + moves[tied[k], 1] - gy)
                if d < line:
                    first, line = tied[k], d
            tied[0] = first
        path[n, 0], path[n, 1] = path[n - 1, 0] + moves[tied[0], 0], path[n - 1, 1] + moves[tied[0], 1]
    return path


def blocked_steps(cost: np.ndarray, cells: np.ndarray) -> bool:
    """True if a path enters a BLOCKED cell after its start (it found no way around an obstacle's cells)."""
    layers = np.arange(1, len(cells))
    return bool(np.any(cost[layers, cells[1:, 0], cells[1:, 1]] >= BLOCKED))


def conflicts(cells: np.ndarray, other: np.ndarray) -> bool:
    """True if two paths share a (layer, cell) slot or swap cells between two consecutive layers."""
    return _conflicts(np.ascontiguousarray(cells, dtype=np.int64).reshape(-1, 2),
                      np.ascontiguousarray(other, dtype=np.int64).reshape(-1, 2))


@jit
def _conflicts(a, b):
    n = min(a.shape[0], b.shape[0])
    for k in range(n):
        if a[k, 0] == b[k, 0] and a[k, 1] == b[k, 1]:
            return True
    for k in range(n - 1):
        if a[k, 0] == b[k + 1, 0] and a[k, 1] == b[k + 1, 1] and a[k + 1, 0] == b[k, 0] and a[k + 1, 1] == b[k, 1]:
            return True
    return False


def off_grid(cells: np.ndarray, arena: tuple[float, float], cell: float) -> bool:
    """True if a path's cells leave the planner's grid of `cell` metres over the arena, or a step moves more
    than one cell along an axis (what no planner move does): the coordinator refuses such a claim."""
    nx, ny = Grid(arena[0], arena[1], cell).shape
    cells = np.asarray(cells).reshape(-1, 2)
    inside = np.all((cells >= 0) & (cells < (nx, ny)))
    return not inside or bool(len(cells) > 1 and np.abs(np.diff(cells, axis=0)).max() > 1)
