import itertools
from collections import deque

import numpy as np

from agent import costgrid as cg
from agent.planner import extract
from tests import numpy_reference as ref


def brute_force(blocked, j_final, j_t, j_s, connectivity=4):
    """J(n, c) by enumerating every action sequence from (n, c) to the last layer."""
    moves, costs = cg.actions(connectivity), cg.action_costs(connectivity, j_t, j_s)
    layers, nx, ny = blocked.shape
    j = np.full(blocked.shape, np.inf)
    for n in range(layers):
        for x, y in itertools.product(range(nx), range(ny)):
            if blocked[n, x, y]:
                continue
            best = np.inf
            for seq in itertools.product(range(len(moves)), repeat=layers - 1 - n):
                cx, cy, cost, ok = x, y, 0.0, True
                for m, a in enumerate(seq, start=n + 1):
                    cx, cy = cx + moves[a][0], cy + moves[a][1]
                    if not (0 <= cx < nx and 0 <= cy < ny) or blocked[m, cx, cy]:
                        ok = False
                        break
                    cost += costs[a]
                if ok:
                    best = min(best, cost + j_final[cx, cy])
            j[n, x, y] = best
    return j


def bfs(free, seeds):
    dist = np.full(free.shape, np.inf)
    queue = deque()
    for s in zip(*np.nonzero(seeds)):
        dist[s] = 0
        queue.append(s)
    while queue:
        x, y = queue.popleft()
        for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            n = (x + dx, y + dy)
            if 0 <= n[0] < free.shape[0] and 0 <= n[1] < free.shape[1] and free[n] and dist[n] == np.inf:
                dist[n] = dist[x, y] + 1
                queue.append(n)
    return dist


def test_wavefront_is_breadth_first_search():
    rng = np.random.default_rng(0)
    for _ in range(10):
        free = rng.random((12, 9)) > 0.3
        seeds = np.zeros_like(free)
        seeds[3, 4] = True
        free[3, 4] = True
        assert np.array_equal(cg.wavefront(free, seeds), bfs(free, seeds))


def test_cost_grid_equals_brute_force_on_a_small_grid():
    rng = np.random.default_rng(0)
    for j_t, j_s in ((1.0, 1.0), (0.5, 2.0)):
        blocked = rng.random((4, 4, 3)) > 0.75
        goal = np.zeros((4, 3), dtype=bool)
        goal[0, 0] = True
        blocked[-1, 0, 0] = False
        j = cg.cost_grid(blocked, goal, j_t, j_s)
        j_final = cg.wavefront(~blocked[-1], goal) * (j_s + j_t)
        assert np.array_equal(j[-1], np.where(blocked[-1], np.inf, j_final))
        assert np.allclose(j, brute_force(blocked, j_final, j_t, j_s))


def test_extracted_path_attains_the_cost():
    blocked = np.zeros((6, 8, 8), dtype=bool)
    blocked[:, 3, 1:8] = True  # a wall with a gap at y = 0
    goal = np.zeros((8, 8), dtype=bool)
    goal[6, 6] = True
    j = cg.cost_grid(blocked, goal)
    path = extract(j, np.array([1, 6]), 1.0, 1.0)
    cost = sum(1.0 + (not np.array_equal(a, b)) for a, b in zip(path[:-1], path[1:])) + j[-1][tuple(path[-1])]
    assert np.isclose(cost, j[0, 1, 6])
    assert all(not blocked[n, x, y] for n, (x, y) in enumerate(path))
    assert all(abs(a - b).sum() <= 1 for a, b in zip(path[:-1], path[1:]))
    assert path[1].tolist() != [1, 6]  # progress now, not later


def plain_occupancy(grid, centers, radii, inflate):
    xs, ys = grid.centers()
    x, y = np.meshgrid(xs, ys, indexing="ij")
    out = []
    for layer in centers:
        expect = (x < inflate) | (x > grid.width - inflate) | (y < inflate) | (y > grid.height - inflate)
        for c, r in zip(layer, radii):
            expect |= np.hypot(x - c[0], y - c[1]) < r + inflate
        out.append(expect)
    return np.array(out)


def test_occupancy_inflates_every_circle():
    grid = cg.Grid(6.0, 5.0, 0.25)
    centers = np.array([[[2.0, 2.2], [4.1, 3.3]], [[2.5, 2.2], [4.1, 3.0]]])
    radii = np.array([0.5, 0.8])
    assert np.array_equal(cg.occupancy(grid, centers, radii, 0.3), plain_occupancy(grid, centers, radii, 0.3))


def bellman_ford(free, seeds, w_axis, w_diag):
    """The plain transcription the fast 8-connected wavefront is pinned to: relax every cell until stable."""
    dist = np.where(seeds, 0.0, np.inf)
    passable = free | seeds
    while True:
        new = np.minimum(dist, np.minimum(ref.shifted_min(dist) + w_axis, ref.shifted_min_diagonal(dist) + w_diag))
        new[~passable] = np.inf
        if np.array_equal(new, dist):
            return dist
        dist = new


def test_weighted_wavefront_equals_bellman_ford():
    rng = np.random.default_rng(5)
    for _ in range(6):
        free = rng.random((30, 22)) > 0.3
        seeds = np.zeros_like(free)
        seeds[rng.integers(30), rng.integers(22)] = True
        fast = cg.weighted_wavefront(free, seeds, 2.0, 1.0 + 2**0.5)
        assert np.allclose(fast, bellman_ford(free, seeds, 2.0, 1.0 + 2**0.5))


def test_eight_connected_grid_equals_brute_force():
    rng = np.random.default_rng(4)
    blocked = rng.random((3, 4, 3)) > 0.8
    goal = np.zeros((4, 3), dtype=bool)
    goal[3, 2] = True
    blocked[-1, 3, 2] = False
    j = cg.cost_grid(blocked, goal, 1.0, 1.0, connectivity=8)
    j_final = cg.final_layer(~blocked[-1], goal, 1.0, 1.0, 8)
    assert np.allclose(j, brute_force(blocked, j_final, 1.0, 1.0, connectivity=8))


def test_occupancy_of_still_and_moving_circles_matches_a_plain_loop():
    grid = cg.Grid(15.0, 15.0, 0.25)
    rng = np.random.default_rng(1)
    centers = np.repeat(rng.uniform(0, 15, (1, 12, 2)), 6, axis=0)
    centers[:, 4:8] += np.arange(6)[:, None, None] * 0.3  # four of them move
    radii = rng.uniform(0.3, 1.0, 12)
    assert np.array_equal(cg.occupancy(grid, centers, radii, 0.3), plain_occupancy(grid, centers, radii, 0.3))


def test_grid_graph_queries_equal_fresh_wavefronts():
    rng = np.random.default_rng(9)
    free = rng.random((25, 20)) > 0.25
    graph = cg.GridGraph(free, 2.0, 1.0 + 2**0.5)
    for _ in range(8):
        seeds = np.zeros_like(free)
        seeds[rng.integers(25), rng.integers(20)] = True
        removed = rng.random(free.shape) > 0.9
        expect = cg.weighted_wavefront(free & ~removed, seeds, 2.0, 1.0 + 2**0.5)
        got = cg.final_layer(free & ~removed, seeds, 1.0, 1.0, 8, graph)
        assert np.allclose(np.where(np.isinf(expect), -1, expect), np.where(np.isinf(got), -1, got))


def _neck_is_a_way(gap, pad, angle, offset, necks):
    """Two circles that reach past the walls of a 6 m arena leave one neck `gap` wide, turned by `angle` and moved
    by `offset`: is there a way of free cells (8-connected) from one side of it to the other?"""
    from scipy import ndimage

    grid, r = cg.Grid(6.0, 6.0, 0.25), 3.0
    u = np.array([np.cos(angle), np.sin(angle)])
    mid = np.array([3.0, 3.0]) + offset
    centers, radii = np.array([[mid - (r + gap / 2) * u, mid + (r + gap / 2) * u]]), np.array([r, r])
    cost = cg.obstacle_costs(grid, centers, radii, pad, pad + 0.2, 2.0, cg.BLOCKED)
    if necks:  # as the forecast does it: closed below 0.5 m (the agent and its safety gap), opened above
        cg.shape_necks(cost, grid, centers, radii, 0.5, 0.2, cg.BLOCKED, 2.0, 0.9, 0.75)
    labels, _ = ndimage.label(cost[0] < cg.BLOCKED, structure=np.ones((3, 3)))
    side = np.array([-u[1], u[0]]) * 1.5
    a, b = grid.cell_of(mid + side), grid.cell_of(mid - side)
    return bool(labels[tuple(a)] > 0 and labels[tuple(a)] == labels[tuple(b)])


def test_a_gap_is_a_way_in_the_grid_exactly_when_an_agent_fits_through_it():
    # cell centres decide, so a diagonal 0.45 m gap (an agent needs 0.5 m with its safety gap) can be stepped
    # across, and a 0.55 m one can be closed; the necks close the first and open the second, in every pose
    rng = np.random.default_rng(0)
    poses = list(zip(rng.uniform(0, np.pi, 40), rng.uniform(-0.125, 0.125, (40, 2))))
    narrow = [_neck_is_a_way(0.45, 0.2, a, o, False) for a, o in poses]
    wide = [_neck_is_a_way(0.55, 0.2, a, o, False) for a, o in poses]
    assert any(narrow) and not all(wide)  # the cells alone get both wrong somewhere
    assert not any(_neck_is_a_way(0.45, 0.2, a, o, True) for a, o in poses)
    assert all(_neck_is_a_way(0.55, 0.2, a, o, True) for a, o in poses)


def test_necks_between_circles_and_walls_are_found_with_their_width():
    centers = np.array([[1.0, 1.0], [2.3, 1.0], [5.0, 5.0]])
    radii = np.array([0.5, 0.6, 0.5])
    found = {(round(g, 6), tuple(np.round(p, 6)), tuple(np.round(q, 6)))
             for p, q, g in cg.narrow_necks(centers, radii, 6.0, 6.0, 0.6)}
    assert found == {(0.2, (1.5, 1.0), (1.7, 1.0)),  # between the first two
                     (0.5, (0.5, 1.0), (0.0, 1.0)), (0.5, (1.0, 0.5), (1.0, 0.0)),  # the first and two walls
                     (0.4, (2.3, 0.4), (2.3, 0.0)), (0.5, (5.5, 5.0), (6.0, 5.0)), (0.5, (5.0, 5.5), (5.0, 6.0))}


def test_necks_are_shaped_in_every_layer_between_circles_that_stay_put_and_left_to_the_cells_between_moving_ones():
    grid = cg.Grid(6.0, 6.0, 0.25)
    radii = np.array([0.5, 0.5, 0.5, 0.5])
    closing = np.array([[2.0, 2.0], [3.45, 2.0]])  # a 0.45 m gap
    opening = np.array([[2.0, 4.5], [3.55, 4.5]])  # 0.55 m
    for moving in (False, True):
        centers = np.repeat(np.concatenate([closing, opening])[None], 3, axis=0)
        if moving:  # the first circle of each pair drifts off by a tenth of a metre a layer
            centers[:, [0, 2], 0] -= np.array([0.0, 0.1, 0.2])[:, None]
        cost = cg.obstacle_costs(grid, centers, radii, 0.2, 0.4, 2.0, cg.BLOCKED)
        before = cost.copy()
        cg.shape_necks(cost, grid, centers, radii, 0.5, 0.2, cg.BLOCKED, 2.0, 0.9, 0.75)
        if moving:
            assert np.array_equal(cost, before)
            continue
        closed, opened = cg.neck_masks(grid, centers[0], radii, 0.5, 0.9, 0.75)
        assert closed.any() and opened.any() and not (closed & opened).any()
        assert closed[:, :14].any() and not closed[:, 14:].any() and opened[:, 14:].any() and not opened[:, :14].any()
        assert (cost[:, closed] == cg.BLOCKED).all() and (cost[:, opened] <= 2.0).all()
        assert np.array_equal(cost[:, ~(closed | opened)], before[:, ~(closed | opened)])
