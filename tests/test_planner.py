import numpy as np

from agent import costgrid as cg
from agent import planner
from coordinator.table import ReservationTable


def test_table_refuses_double_booking_and_swaps():
    t = ReservationTable()
    a = np.array([[0, 0], [1, 0], [2, 0]])
    assert t.claim(5, 0, (1, 0), a)
    assert not t.claim(5, 1, (1, 1), np.array([[3, 0], [2, 1], [2, 0]]))  # same slot at layer 2
    assert not t.claim(5, 1, (1, 1), np.array([[5, 5], [1, 0], [4, 4]]))  # same slot at layer 1
    assert not t.claim(5, 1, (1, 1), np.array([[1, 0], [0, 0], [0, 1]]))  # swap between layers 0 and 1
    assert t.claim(5, 1, (1, 1), np.array([[1, 1], [2, 1], [3, 1]]))
    assert [c.agent_id for c in t.claims(5)] == [0, 1]
    assert [c.agent_id for c in t.claims(5, before=(1, 1))] == [0]
    assert t.claims(4) == []
    assert t.claim(6, 1, (1, 1), np.array([[1, 0], [0, 0], [0, 1]]))  # a new round starts empty
    assert not t.claim(5, 0, (1, 0), a)  # an old round is closed


def test_agents_planning_in_priority_order_never_conflict():
    rng = np.random.default_rng(7)
    grid = cg.Grid(10.0, 10.0, 0.25)
    for trial in range(5):
        layers = 16
        centers = np.repeat(rng.uniform(2, 8, size=(1, 6, 2)), layers, axis=0)
        blocked = cg.occupancy(grid, centers, rng.uniform(0.3, 0.8, 6), 0.35)
        table = ReservationTable()
        free = np.argwhere(~blocked[0])
        starts = free[rng.choice(len(free), 6, replace=False)]
        goal = (20, 20)
        paths = []
        for i, s in enumerate(starts):
            claims = table.claims(trial, before=(1, i))
            reserved = planner.footprint_mask(blocked.shape, claims, i, 1)
            path = planner.plan(blocked, reserved, s, goal)
            if path is None:
                continue
            assert table.claim(trial, i, (1, i), path)
            assert all(not blocked[n, x, y] for n, (x, y) in enumerate(path) if n > 0)
            paths.append(path)
        for a in range(len(paths)):
            for b in range(a + 1, len(paths)):
                assert not planner.conflicts(paths[a], paths[b])
                gap = np.abs(paths[a][1:] - paths[b][1:]).max(axis=1)
                assert np.all(gap >= 2)  # footprint: never in neighbouring cells either


def test_conflicts_detects_slots_and_swaps():
    a = np.array([[0, 0], [1, 0]])
    assert planner.conflicts(a, np.array([[5, 5], [1, 0]]))
    assert planner.conflicts(a, np.array([[1, 0], [0, 0]]))
    assert not planner.conflicts(a, np.array([[0, 1], [1, 1]]))


def test_a_path_past_cells_reserved_only_at_t_f_moves_now_instead_of_waiting():
    # a settled neighbour's cells at t_f lie across the straight way: going now and waiting at the goal costs
    # what waiting now and going later costs; the tie must go to progress, else the wait is redone every tick
    layers, shape = 8, (10, 10)
    cost = np.zeros((layers, *shape))
    reserved = np.zeros((layers, *shape), dtype=bool)
    reserved[-1, 3:6, 1:4] = True
    for conn in (4, 8):
        path = planner.plan(cost, reserved, np.array([2, 2]), (6, 2), connectivity=conn)
        assert path[1].tolist() == [3, 2], (conn, path.tolist())
        assert path[4].tolist() == [6, 2]


def test_a_path_whose_cheaper_way_round_the_wavefront_ranks_farther_moves_now():
    # a settled neighbour (reserved cells) between the agent and its goal: the short way below it runs through
    # an obstacle's margin band, so the cheaper way is above. The wavefront at t_f leaves the margin out and
    # ranks the agent's own cell nearer than the first cell of the way above; a tie between "up now" and "up
    # later" that it decides waits every tick (static-30 seed 30 waited 40 s so). The move, which pays its step
    # now, wins.
    layers = 16
    cost = np.zeros((layers, 12, 10))
    cost[:, 3:8, 0:2] = cg.BLOCKED
    cost[:, 3:8, 2] = 2.0
    reserved = np.zeros(cost.shape, dtype=bool)
    reserved[:, 4:7, 3:6] = True
    path = planner.plan(cost, reserved, np.array([3, 3]), (8, 4), connectivity=8)
    assert path[1].tolist() == [3, 4], path.tolist()
    assert path[-1].tolist() == [8, 4] and not cost[np.arange(layers), path[:, 0], path[:, 1]].any()


def test_an_agent_at_the_mouth_of_a_margin_corridor_longer_than_the_window_goes_in():
    # the only way to the goal is a corridor of margin cells (2 a layer) 20 cells long, longer than the 16-layer
    # window. A wavefront of steps alone ranks a cell in the corridor only 2 nearer per step, less than the step
    # and its margin cost (4): waiting at the mouth is the cheaper plan, every tick (static-50 seed 9083's agent
    # waited 20 s so). With the margin in the wavefront each step in pays for itself, and the agent goes in.
    layers = 16
    cost = np.full((layers, 30, 5), cg.BLOCKED)
    cost[:, 2:24, 2] = 2.0  # the corridor, x = 2..23
    cost[:, 0:2, 1:4] = 0.0  # the agent's room at the west end
    cost[:, 24:29, 0:5] = 0.0  # the goal's room at the east end
    reserved = np.zeros(cost.shape, dtype=bool)
    start, goal = np.array([1, 2]), (27, 2)
    waits = planner.plan(cost, reserved, start, goal, connectivity=8)
    assert np.all(waits == start), waits.tolist()  # steps alone: it waits out the whole window
    for conn in (8, 4):
        goes = planner.plan(cost, reserved, start, goal, connectivity=conn, margin_wavefront=True)
        assert goes[1].tolist() == [2, 2] and goes[-1, 0] == 2 + layers - 2, goes.tolist()


def test_a_path_through_an_obstacle_cell_is_flagged():
    cost = np.zeros((4, 5, 5))
    cost[2, 1, 1] = cg.BLOCKED
    assert planner.blocked_steps(cost, np.array([[1, 1], [1, 2], [1, 1], [1, 0]]))
    cost[0, 1, 1], cost[2, 1, 1] = cg.BLOCKED, 0.0  # the start cell never counts: the agent is there
    assert not planner.blocked_steps(cost, np.array([[1, 1], [1, 2], [1, 1], [1, 0]]))


def test_the_trailing_point_is_behind_the_moving_disc_on_the_line_through_the_covered_point():
    from agent.planner import trailing_point

    centre, radius, beyond = np.array([3.0, 4.0]), 1.0, 0.25
    for velocity in (np.array([0.4, 0.0]), np.array([-0.1, 0.3]), np.array([0.0, -0.05])):
        for point in (centre, centre + [0.2, 0.3], centre + [-0.6, 0.7]):
            wait = trailing_point(point, centre, velocity, radius, beyond)
            ahead = velocity / np.hypot(*velocity)
            back = point - wait
            assert np.hypot(*back) > beyond and abs(back[0] * ahead[1] - back[1] * ahead[0]) < 1e-12  # on the line, behind
            assert np.isclose(back @ ahead, np.hypot(*back))
            edge = wait + beyond * ahead
            assert np.isclose(np.hypot(*(edge - centre)), radius)  # `beyond` behind the edge
            assert np.hypot(*(wait - centre)) > radius


def _forecast_with_a_disc_on_slot_0(velocity, **params):
    import math

    from agent.hunter import Forecast
    from agent.params import Params
    from world.messages import Ring, WorldState

    target, n = np.array([7.5, 7.5]), 5
    p = Params(ring_turn=False).with_overrides(params)
    t_f = p.dt_plan * (p.layers - 1)
    slot_at_t_f = target + [1.0, 0.0]  # slot 0 (angle 0) at t_f; the disc sits on it then
    disc = slot_at_t_f - t_f * np.asarray(velocity)
    angles = np.arange(n) * 2 * math.pi / n + 0.3
    states = np.zeros((n, 6))
    states[:, 0:2] = target + 3.0 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    world = WorldState(0, 0.0, (15.0, 15.0), Ring(1.0, 0.1, math.radians(15)), target, np.zeros(2), np.zeros(2),
                       disc[None], np.array([velocity], dtype=float), np.array([0.6]), np.arange(n), states,
                       np.full(n, 0.2))
    return Forecast.build(world, np.arange(n) * 2 * math.pi / n, p), slot_at_t_f


def test_a_slot_a_moving_obstacle_covers_at_t_f_is_planned_for_behind_it_and_a_still_one_stays_the_goal():
    from agent import costgrid

    fc, slot = _forecast_with_a_disc_on_slot_0([0.0, 0.3])  # moving north
    cell = tuple(int(c) for c in fc.grid.cell_of(slot))
    goal = fc.goal_cell(0)
    last = fc.cell_costs()[-1]
    assert last[cell] >= costgrid.BLOCKED and last[goal] < costgrid.BLOCKED
    centre = fc.grid.center(np.array([goal]))[0]
    assert abs(centre[0] - slot[0]) <= fc.grid.cell and centre[1] < slot[1] - 0.6  # south of it: behind the disc
    assert fc.goal_cell(1) == tuple(int(c) for c in fc.grid.cell_of(fc.slot(1, 3.0)))  # a free slot stays
    off, _ = _forecast_with_a_disc_on_slot_0([0.0, 0.3], trailing_goal=False)
    assert off.goal_cell(0) == cell
    still, _ = _forecast_with_a_disc_on_slot_0([0.0, 0.0])
    assert still.goal_cell(0) == cell
