"""The compiled kernels of agent/ against the numpy/scipy transcription they replaced (tests/numpy_reference.py).

Equality is to the bit everywhere the kernel does the reference's operations in the reference's order: the
occupancy, both wavefronts (every correct Dijkstra sums the same steps), the backward pass (a min/plus DP: a
minimum then a sum is the sum then the minimum), the forward search, the footprints, the polar errors, the
limits, and the spline through four or more waypoints (scipy's banded solve is LAPACK's dgtsv, transcribed).
The small matrix products (joint gain, drone model) go to BLAS in both, by the same call, and agree to the bit
here too. One exception: the spline through exactly three waypoints, where scipy solves a 3 x 3 system by LU
and the kernel by its own elimination: there, 1e-9 relative.
"""

import numpy as np
import pytest

from agent import costgrid as cg
from agent import dynamics, encircle, formation, hunter, limits, planner, safety, tracking
from agent.avoidance import BetaParams, Surroundings, beta_input, comes_within
from agent.dynamics import Drone
from agent.hunter import ForecastCache, Hunter
from agent.lqr import EncirclementWeights
from agent.params import Params
from agent.planner import Claim
from coordinator.table import ReservationTable
from tests import numpy_reference as ref
from world import sim as world_sim
from world.generator import generate
from world.sim import Simulator


def same(a, b):
    """Equal to the bit, None for None, tuples item by item."""
    if a is None or b is None:
        return a is None and b is None
    if isinstance(a, tuple):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return np.asarray(a).shape == np.asarray(b).shape and np.array_equal(a, b)


def arena_layers(rng, m, layers=16):
    """Obstacles of a generated-looking arena over the planner's layers: about half of them moving."""
    p0 = rng.uniform(0, 15, (m, 2))
    v = rng.normal(size=(m, 2)) * 0.5 * (rng.random((m, 1)) < 0.5)
    return p0[None] + 0.2 * np.arange(layers)[:, None, None] * v[None], rng.uniform(0.2, 0.8, m)


def test_grid_kernels_equal_the_reference_to_the_bit():
    rng = np.random.default_rng(0)
    grid = cg.Grid(15.0, 15.0, 0.25)
    dearer = 0  # cells a toll makes dearer to reach
    for trial in range(40):
        centers, radii = arena_layers(rng, int(rng.integers(0, 60)))
        hard, soft = cg.occupancy(grid, centers, radii, 0.25), cg.occupancy(grid, centers, radii, 0.4)
        assert same(hard, ref.occupancy(grid, centers, radii, 0.25))
        assert same(soft, ref.occupancy(grid, centers, radii, 0.4))
        cost = cg.cell_costs(hard, soft, 2.0, cg.BLOCKED)
        assert same(cost, ref.cell_costs(hard, soft, 2.0, cg.BLOCKED))
        assert same(cg.obstacle_costs(grid, centers, radii, 0.25, 0.4, 2.0, cg.BLOCKED), cost)  # both in one pass
        assert same(cg.cell_costs(hard), ref.cell_costs(hard)) and same(cg.cell_costs(soft, None, 3.0, 7.0), ref.cell_costs(soft, None, 3.0, 7.0))
        free = cost[-1] < cg.BLOCKED
        seeds = np.zeros_like(free)
        seeds[tuple(rng.integers(0, 60, (2, 1 + trial % 3)))] = True  # one to three seeds
        assert same(cg.wavefront(free, seeds), ref.wavefront(free, seeds))
        full = ref.weighted_wavefront(free, seeds, 2.0, 1 + cg.SQRT2)
        assert same(cg.weighted_wavefront(free, seeds, 2.0, 1 + cg.SQRT2), full)
        x, y, r = (int(c) for c in rng.integers(0, 60, 3) // (1, 1, 3))  # stopped once the cells near (x, y) are settled
        part = cg.weighted_wavefront(free, seeds, 2.0, 1 + cg.SQRT2, (x, y, r))
        box = (slice(max(x - r, 0), x + r + 1), slice(max(y - r, 0), y + r + 1))
        assert same(part[box], full[box]) and np.all(part >= full)
        toll = np.where(free, cost[-1], 0.0)  # the margin band's cost, paid on each step into it
        tolled = ref.weighted_wavefront(free, seeds, 2.0, 1 + cg.SQRT2, toll)
        assert same(cg.weighted_wavefront(free, seeds, 2.0, 1 + cg.SQRT2, None, toll), tolled)
        assert np.all(tolled >= full)
        dearer += int(np.sum(tolled[np.isfinite(tolled)] > full[np.isfinite(tolled)]))
        part = cg.weighted_wavefront(free, seeds, 2.0, 1 + cg.SQRT2, (x, y, r), toll)
        assert same(part[box], tolled[box])
        four = ref.weighted_wavefront(free, seeds, 2.0, np.inf, toll)
        assert same(cg.final_layer(free, seeds, 1.0, 1.0, 4, None, None, toll), four)
        j_s, j_t = (1.0, 1.0) if trial % 2 else (0.7, 1.3)
        for conn in (4, 8):
            j_final = ref.final_layer(free, seeds, j_t, j_s, conn)
            j = cg.backward(j_final, cost, j_t, j_s, conn)
            assert same(j, ref.backward(j_final, cost, j_t, j_s, conn))
            start, goal = rng.integers(0, 60, 2), tuple(int(g) for g in rng.integers(0, 60, 2))
            cone = cg.backward(j_final, cost, j_t, j_s, conn, None, start)  # the cells the forward search reads
            reach = np.max(np.abs(np.indices((60, 60)) - start[:, None, None]), axis=0) <= np.arange(16)[:, None, None]
            assert same(cone[reach], j[reach]) and np.all(cone[~reach] == np.inf)
            assert same(planner.extract(cone, start, j_t, j_s, goal, conn), ref.extract(j, start, j_t, j_s, goal, conn))
            assert same(planner.extract(j, start, j_t, j_s, goal, conn), ref.extract(j, start, j_t, j_s, goal, conn))
            assert same(planner.extract(j, start, j_t, j_s, None, conn), ref.extract(j, start, j_t, j_s, None, conn))
    assert dearer > 10000


def test_plans_and_footprints_equal_the_reference_to_the_bit():
    rng = np.random.default_rng(1)
    grid = cg.Grid(15.0, 15.0, 0.25)
    for trial in range(30):
        centers, radii = arena_layers(rng, 50)
        cost = cg.cell_costs(cg.occupancy(grid, centers, radii, 0.25), cg.occupancy(grid, centers, radii, 0.4), 2.0, cg.BLOCKED)
        walks = np.cumsum(rng.integers(-1, 2, (5, 16, 2)), axis=1) + rng.integers(0, 60, (5, 1, 2)) // (1 + 10 * (trial % 2))
        claims = [Claim(i, (1, i), np.clip(w, -2, 61)) for i, w in enumerate(walks)]  # some cells off the grid
        for radius in (0, 1, 2):
            assert same(planner.footprint_mask(cost.shape, claims, 2, radius), ref.footprint_mask(cost.shape, claims, 2, radius))
        for a in claims:  # walks of 16 steps from nearby cells: some share a slot, some swap
            for b in claims:
                for k in (16, 9, 1):
                    assert planner.conflicts(a.cells[:k], b.cells) == ref.conflicts(a.cells[:k], b.cells)
        reserved = ref.footprint_mask(cost.shape, claims, 0, 1)
        start, goal = rng.integers(0, 60, 2), tuple(int(g) for g in rng.integers(0, 60, 2))
        for conn in (4, 8):
            free = cost[-1] < cg.BLOCKED
            graph = cg.GridGraph(free, 2.0, 1 + cg.SQRT2) if conn == 8 else None
            assert same(planner.plan(cost, reserved, start, goal, 1.0, 1.0, conn, graph), ref.plan(cost, reserved, start, goal, 1.0, 1.0, conn))
            graph = cg.GridGraph(free, 2.0, 1 + cg.SQRT2, np.where(free, cost[-1], 0.0)) if conn == 8 else None
            got = planner.plan(cost, reserved, start, goal, 1.0, 1.0, conn, graph, True)
            assert same(got, ref.plan(cost, reserved, start, goal, 1.0, 1.0, conn, None, True))


def test_encirclement_kernels_equal_the_reference_to_the_bit():
    rng = np.random.default_rng(2)
    for trial in range(60):
        n = int(rng.integers(1, 13))
        law = encircle.EncirclementLaw.build(n, EncirclementWeights(), Drone(dt=(0.1, 0.2)[trial % 2]))
        x = rng.normal(size=(n, 6)) * [4, 4, 1, 1, 1, 1] + [7, 7, 0, 0, 0, 0]
        target = np.concatenate([rng.uniform(3, 12, 2), rng.normal(size=2) * 0.5, np.zeros(2)])
        phi_d = encircle.slot_angles(n)[rng.permutation(n)]
        for arc_sat in (law.arc_sat, np.inf):
            assert same(encircle.polar_errors(x, target, phi_d, 1.0, arc_sat), ref.polar_errors(x, target, phi_d, 1.0, arc_sat))
        e, phi = ref.polar_errors(x, target, phi_d, 1.0, law.arc_sat)
        assert same(encircle.polar_inputs(e, phi, law.k_self, law.k_other), ref.polar_inputs(e, phi, law.k_self, law.k_other))
        assert same(encircle.encirclement_inputs(x, target, phi_d, 1.0, law), ref.encirclement_inputs(x, target, phi_d, 1.0, law))
        args = (x, target[0:2], target[2:4], phi_d, 1.0, law, 15)
        assert same(encircle.predict_encirclement(*args), ref.predict_encirclement(*args))
        held = rng.random(n) < 0.4
        assert same(encircle.predict_encirclement(*args, held), ref.predict_encirclement(*args, held))
        u = rng.normal(size=(n, 2)) * 3
        assert same(limits.limit_input(u, x, 1.5, 2.5), ref.limit_input(u, x, 1.5, 2.5))
        assert same(dynamics.step(x, u, 0.1), ref.step(x, u, 0.1))
        assert same(dynamics.step(x[0], u[0], 0.2), ref.step(x[0], u[0], 0.2))
        edges = [np.pi, -np.pi, 3 * np.pi, -3 * np.pi, 2 * np.pi, 0.0, -0.0, 1e-300, -1e-300, 1e10, -1e10]
        angles = np.r_[phi * 7, edges]
        assert same(np.array([encircle._wrap(a) for a in angles]), ref.wrap(angles))  # the kernels' copy
        assert same(encircle.wrap(angles), ref.wrap(angles))


def test_assignment_equals_scipys_ties_included():
    """Our Hungarian is scipy's linear_sum_assignment transcribed: the same assignment on every generated start
    (many exact ties: a sum of absolute angle differences) and on random matrices, tie-heavy ones too."""
    for kind in ("static", "moving"):
        for seed in range(150):
            for n in (3, 5, 8):
                sc = generate(kind, 10, n, seed)
                pos, target = np.array(sc.agents), np.array(sc.target.position)
                assert same(encircle.assign_slots(pos, target), ref.assign_slots(pos, target))
    rng = np.random.default_rng(5)
    for trial in range(1500):
        n = int(rng.integers(1, 21))
        if trial % 2:
            cost = rng.integers(0, 4, (n, n)) + rng.choice([0.0, 0.1, 0.3], (n, n))  # ties everywhere
        else:
            cost = np.abs(rng.normal(size=(n, n))) * rng.choice([1e-3, 1.0, 1e3])
        assert same(encircle._assignment(cost), ref.assignment(cost))
    assert same(encircle.assign_slots(np.zeros((0, 2)), np.zeros(2)), np.zeros(0, dtype=np.int64))
    with pytest.raises(ValueError, match="invalid numeric"):
        encircle.assign_slots(np.array([[np.nan, 0.0], [1.0, 1.0]]), np.zeros(2))


def test_obstacle_motion_equals_the_reference_to_the_bit():
    rng = np.random.default_rng(3)
    flips = 0
    for trial in range(30):
        m = int(rng.integers(0, 40))
        arena = (float(rng.uniform(5, 20)), float(rng.uniform(5, 20)))
        radii = rng.uniform(0.1, 1.0, m)
        positions = rng.uniform(0, 1, (m, 2)) * arena  # some start across a wall
        velocities = rng.normal(size=(m, 2)) * (rng.random((m, 1)) < 0.7) * (0.3, 3.0)[trial % 2]
        tracks = dynamics.obstacle_tracks(positions, velocities, radii, arena, 80, 0.1)
        assert same(tracks, ref.obstacle_tracks(positions, velocities, radii, arena, 80, 0.1))
        p, v = positions, velocities
        for _ in range(80):
            (p, v_new), (p_ref, v_ref) = dynamics.bounce(p, v, radii, arena), ref.bounce(p, v, radii, arena)
            assert same(p, p_ref) and same(v_new, v_ref)
            flips, v = flips + int(np.sum(v_new != v)), v_new
    assert flips > 100  # the walls were hit, from inside and from across them
    view = positions.T.copy().T  # a caller's F-ordered view gets the same bits
    assert same(dynamics.bounce(view, velocities, radii, arena)[0], ref.bounce(positions, velocities, radii, arena)[0])


def test_the_turning_rings_slot_test_equals_the_reference_to_the_bit():
    rng = np.random.default_rng(5)
    skipped = 0
    for trial in range(200):
        t, m, c, n = int(rng.integers(1, 8)), int(rng.integers(0, 30)), int(rng.integers(1, 40)), int(rng.integers(1, 21))
        centre = rng.uniform(3, 12, (1, 2)) + np.cumsum(rng.normal(0, 0.05, (t, 2)), axis=0)
        tracks = centre[:, None] + rng.normal(0, 2.5, (t, m, 2)) + np.cumsum(rng.normal(0, 0.1, (t, m, 2)), axis=0)
        radii, ang = rng.uniform(0.3, 1.0, m), rng.uniform(-7, 7, (c, n))
        args = (centre, tracks, radii, 1.0, np.cos(ang), np.sin(ang), float(rng.uniform(0.2, 0.5)))
        fast, slow = formation.slot_blocking(*args), ref.slot_blocking(*args) if m else np.zeros((c, n))
        assert same(fast, slow), trial
        skipped += int(m > 0 and not fast.any())
    assert 0 < skipped < 150  # slots were blocked in most trials, and in some no obstacle came near the ring


def test_the_spline_equals_scipys():
    rng = np.random.default_rng(3)
    for trial in range(300):
        n = int(rng.integers(2, 20))
        cells = np.cumsum(rng.integers(-1, 2, (n, 2)), axis=0) + 30
        pts = (cells + 0.5) * 0.25 if trial % 2 else rng.normal(size=(n, 2)) * 3
        dt = (0.2, 0.1, 0.25, 0.3)[trial % 4]
        v0 = None if trial % 3 == 0 else rng.normal(size=2) * (0.0 if trial % 3 == 1 else 1.5)
        for t in (0.0, 0.05, 1.5 * dt, dt * (n - 1), dt * n + 0.1, -0.1):
            got, want = tracking.spline_reference(pts, dt, t, v0), ref.spline_reference(pts, dt, t, v0)
            if n == 3 and v0 is None:  # scipy's LU against our elimination
                assert all(np.allclose(a, b, rtol=1e-9, atol=1e-9 * np.abs(b).max()) for a, b in zip(got, want))
            else:
                assert same(got, want), (n, dt, t)
    with pytest.raises(ValueError):
        tracking.spline_reference(np.zeros((1, 2)), 0.2, 0.0)


def random_scenes(rng, count):
    """Safety scenes of 1-7 agents among 0-40 obstacles (about half moving) in a 15 m arena, crowded enough that
    most rows of every kind are kept: agents near walls, obstacles and each other, some overlapping, at speed."""
    for trial in range(count):
        n, m = int(rng.integers(1, 8)), int(rng.integers(0, 41))
        states = np.zeros((n, 6))
        states[:, 0:2] = rng.uniform(-0.1, 15.1, (n, 2)) if trial % 3 else rng.uniform(6, 9, (n, 2))
        states[:, 2:4] = rng.normal(size=(n, 2)) * (0.3, 1.5)[trial % 2]
        states[:, 4:6] = rng.normal(size=(n, 2)) * 2
        centers = rng.uniform(0, 15, (m, 2)) if trial % 3 else rng.uniform(5, 10, (m, 2))
        velocities = rng.normal(size=(m, 2)) * 0.4 * (rng.random((m, 1)) < 0.5)
        yield safety.SafetyScene(states, rng.uniform(0.1, 0.3, n), centers, velocities, rng.uniform(0.2, 1.0, m),
                                 (15.0, 15.0), Params().safety, Params().drone)


def test_the_safety_layers_rows_equal_the_reference_to_the_bit():
    """The braking trajectories, the hard rows, every moving obstacle's rows (each way round it) and the escape maneuvers' margins."""
    rng = np.random.default_rng(7)
    kept = families = escapes = 0
    for scene in random_scenes(rng, 150):
        assert same((scene.base, scene.v_next), ref.braking_trajectories(scene))
        for row in range(len(scene.radii)):
            got, want = safety.hard_constraints(scene, row), ref.hard_constraints(scene, row)
            assert same(got.a, want.a) and same(got.b, want.b)
            kept += len(got.b)
            (fast, chosen), (slow, ways) = safety.moving_constraints(scene, row, {}), ref.moving_constraints(scene, row, {})
            assert chosen == ways and len(fast) == len(slow)
            for f, g in zip(fast, slow):
                assert same(f.a, g.a) and same(f.b, g.b) and same(f.scale, g.scale) and same(f.asked, g.asked)
            for modes in safety._alternatives(chosen, scene, row):  # the other ways round
                (fast, _), (slow, _) = safety.moving_constraints(scene, row, modes), ref.moving_constraints(scene, row, modes)
                assert all(same(f.a, g.a) and same(f.b, g.b) and same(f.asked, g.asked) for f, g in zip(fast, slow))
                families += len(fast)
            fast, slow = safety.escapes(scene, row, want), ref.escapes(scene, row, want)
            assert same(fast, slow)
            escapes += len(fast[1])
    assert kept > 5000 and families > 200 and escapes > 5000


def test_the_maneuver_margins_equal_the_reference_to_the_bit_deep_inside_obstacles_too():
    """Every maneuver's margin, not only each input's best: trajectories that wander about, and trajectories
    that pass within a few cm of the centres of the things they meet, where the kernel skips every circle that
    can no longer lower the minimum."""
    rng = np.random.default_rng(11)
    deep = 0
    for scene in random_scenes(rng, 60):
        samples = scene.moving_tracks.shape[0]
        for row in range(len(scene.radii)):
            centres = [scene.moving_tracks, scene.base[:, :samples].transpose(1, 0, 2)]
            if len(scene.static_radii):
                centres.append(np.broadcast_to(scene.static_centers, (samples,) + scene.static_centers.shape))
            things = np.concatenate(centres, axis=1)  # (S, T, 2)
            pos = scene.base[row, None, None, :samples] + rng.normal(size=(4, 8, samples, 2)) * 0.5
            pick = rng.integers(0, things.shape[1], (4, 8))
            near = things[:, pick].transpose(1, 2, 0, 3) + rng.normal(size=(4, 8, samples, 2)) * 0.02
            inside = rng.random((4, 8, samples, 1)) < 0.5
            for trajectories in (pos, np.where(inside, near, pos)):
                got, want = safety.maneuver_margins(scene, row, trajectories), ref.maneuver_margins(scene, row, trajectories)
                assert same(got, want)
                deep += int((want < -0.3).sum())
    assert deep > 1000


def test_the_evasion_plans_equal_the_reference_to_the_bit(monkeypatch):
    """Every linearisation of the evasion plan (its rows built by a kernel, the QP the same): the plan found
    from the QP's answer and all the full-tilt starts, for every agent of crowded random scenes."""
    rng = np.random.default_rng(11)
    p, steps, seen = Params(), [], []
    stepper = safety._evasion_stepper

    def counted(*args):
        step = stepper(*args)

        def counted_step(plan):
            out = step(plan)
            steps.append(out is not None)
            return out
        return counted_step

    def reference(*args):
        return lambda plan: ref.evasion_step(plan, *args)
    for scene in random_scenes(rng, 60):
        for row in range(len(scene.radii)):
            hard = safety.hard_constraints(scene, row)
            u = rng.normal(size=2) * 2
            starts = safety.tilt_guesses(8, p.a_max)
            with monkeypatch.context() as patch:
                patch.setattr(safety, "_evasion_stepper", counted)
                fast = safety.evasion(scene, row, hard, u, [np.tile(u, (safety.EVASION_SEGMENTS, 1))], starts)
                patch.setattr(safety, "_evasion_stepper", reference)
                slow = safety.evasion(scene, row, hard, u, [np.tile(u, (safety.EVASION_SEGMENTS, 1))], starts)
            assert fast[1] == slow[1] or (np.isnan(fast[1]) and np.isnan(slow[1]))
            assert (fast[0] is None) == (slow[0] is None) and (fast[0] is None or same(fast[0], slow[0]))
            seen.append(fast[1])
    assert len(steps) > 1000 and sum(steps) > 900  # the QP solved, from many starts
    assert sum(np.isfinite(seen)) > 100


def test_the_trajectory_margin_equals_the_reference_to_the_bit():
    """The least clearance of a trajectory to what it keeps clear of and to the walls (each linearisation of
    the evasion plan asks it): random trajectories inside and beyond the arena, nothing to keep clear of, and
    a NaN anywhere (numpy's min lets it win, Python's min(gap, walls) only from the left)."""
    rng = np.random.default_rng(12)
    walls_won = 0
    for trial in range(600):
        s_n, t_n = int(rng.integers(1, 31)), int(rng.integers(0, 60))
        points = rng.uniform(-1, 16, (s_n, 2))
        centers, need = rng.uniform(0, 15, (s_n, t_n, 2)), rng.uniform(0.2, 1.3, t_n)
        if trial % 50 == 7 and t_n:
            centers[rng.integers(s_n), rng.integers(t_n), 0] = np.nan
        if trial % 50 == 21:
            points[rng.integers(s_n), 1] = np.nan
        arena, own = (15.0, float(rng.uniform(10, 15))), float(rng.uniform(0.2, 0.3))
        got = safety.trajectory_margin(points, centers, need, arena, own)
        want = ref.trajectory_margin(points, centers, need, arena, own)
        assert got == want or (np.isnan(got) and np.isnan(want))
        walls_won += t_n > 0 and got == ref.trajectory_margin(points, centers[:, :0], need[:0], arena, own)
    assert walls_won > 50


def test_the_beta_term_and_the_look_ahead_equal_the_reference_to_the_bit():
    """The virtual agents, their ranges and the beta input of eq. 30, with and without the closing speed's
    stopping distance; and Forecast.interacts' test of a predicted path against obstacles, walls and agents."""
    rng = np.random.default_rng(8)
    active = near_walls = 0
    for trial in range(400):
        k = int(rng.integers(0, 12))
        centers = rng.uniform(0, 15, (k, 2)) if trial % 2 else rng.uniform(6, 9, (k, 2))
        near = Surroundings(float(rng.uniform(0.1, 0.3)), centers, rng.uniform(0.1, 1.0, k), rng.normal(size=(k, 2)) * 0.5,
                            (15.0, 15.0), np.arange(k) >= k // 2)
        q, p = rng.uniform(-0.2, 15.2, 2) if trial % 3 else rng.uniform(6, 9, 2), rng.normal(size=2) * 1.5
        for a_brake in (0.0, 5.0):
            got, want = beta_input(q, p, near, BetaParams(), a_brake, 5.5759), ref.beta_input(q, p, near, BetaParams(), a_brake, 5.5759)
            assert same(got[0], want[0]) and got[1] == want[1]
            active += got[1]
        points = np.cumsum(rng.normal(size=(16, 2)) * 0.3, axis=0) + q
        track = centers[None] + 0.2 * np.arange(16)[:, None, None] * near.velocities[None]
        which = rng.random(k) < 0.7
        for limit in (0.05, 0.3, 1.0):
            want = ref.comes_within(points, track, near.radii, limit, (15.0, 15.0))
            assert comes_within(points, track, near.radii, limit, (15.0, 15.0)) == want
            assert comes_within(points, track, near.radii, limit, None, which) == ref.comes_within(points, track, near.radii, limit, None, which)
            near_walls += want
    assert 100 < active < 700 and 200 < near_walls < 1100


REFERENCE = {  # where the hot path looks each function up, and the reference to swap in
    (cg, "occupancy"): ref.occupancy, (cg, "cell_costs"): ref.cell_costs, (cg, "obstacle_costs"): ref.obstacle_costs, (planner, "footprint_mask"): ref.footprint_mask, (planner, "plan"): ref.plan,
    (hunter, "spline_reference"): ref.spline_reference, (hunter, "encirclement_inputs"): ref.encirclement_inputs,
    (hunter, "predict_encirclement"): ref.predict_encirclement, (limits, "limit_input"): ref.limit_input,
    (world_sim, "step"): ref.step, (world_sim, "bounce"): ref.bounce, (hunter, "obstacle_tracks"): ref.obstacle_tracks,
    (hunter, "beta_input"): ref.beta_input, (hunter, "comes_within"): ref.comes_within,
    (formation, "slot_blocking"): ref.slot_blocking,
}


def record(kind, m, seed, ticks):
    """Per tick: every agent's setpoint (mode, roll, pitch) and path, and the forecast's cost grid."""
    sim = Simulator(generate(kind, m, 5, seed))
    cache, table = ForecastCache(), ReservationTable()
    world = sim.state()
    hunters = [Hunter(int(a), Params(), cache) for a in world.agent_ids]
    out = []
    for _ in range(ticks):
        intents = sorted(((h, h.prepare(world)) for h in hunters), key=lambda hi: hi[1].priority)
        actions = {h.agent_id: h.act(world, i, table) for h, i in intents}
        fc = cache._value
        out.append(([(a.setpoint.mode, a.setpoint.roll, a.setpoint.pitch, a.path) for _, a in sorted(actions.items())],
                    None if fc is None or fc._cost is None else fc._cost))
        world = sim.step({k: a.setpoint for k, a in actions.items()})
    return out


@pytest.mark.parametrize("kind, seed", [("static", 3), ("moving", 6)])
def test_episodes_equal_the_reference_tick_by_tick(kind, seed, monkeypatch):
    fast = record(kind, 50, seed, 70)
    for (module, name), function in REFERENCE.items():
        monkeypatch.setattr(module, name, function)
    slow = record(kind, 50, seed, 70)
    assert sum(mode == "plan" for tick, _ in fast for mode, *_ in tick) > 50  # the planner was exercised
    for k, ((agents_f, cost_f), (agents_s, cost_s)) in enumerate(zip(fast, slow)):
        assert same(cost_f, cost_s), k
        for a, b in zip(agents_f, agents_s):
            assert a[:3] == b[:3] and same(a[3], b[3]), (k, a[:3], b[:3])


@pytest.mark.parametrize("kind, seed", [("static", 3), ("moving", 6)])
def test_the_safety_layer_equals_its_reference_tick_by_tick(kind, seed, monkeypatch):
    """The rows joined once, the QP's matrix filled in place, the "free" test without np.allclose: every
    agent's safe input (to the bit) and what happened, on every tick."""
    def run():
        seen = []

        def recording(u, scene, row, modes=None):
            out = safety.safe_input(u, scene, row, modes)
            seen.append((out[0].tobytes(), out[1]))
            return out
        with monkeypatch.context() as patch:
            patch.setattr(hunter, "safe_input", recording)
            record(kind, 50, seed, 70)
        return seen
    fast = run()
    for name in ("hard_constraints", "solve", "_close"):
        monkeypatch.setattr(safety, name, getattr(ref, name))
    slow = run()
    assert len(fast) == 5 * 70 and fast == slow
    assert sum(status == "filtered" for _, status in fast) > 20  # the QP was exercised
