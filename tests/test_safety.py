"""The safety layer's claims (docs/safety.md), each pinned by driving agents with hostile nominal inputs through
the real layer on the real drone model and checking the clearance in continuous time (ten sub-steps a tick)."""

import math

import numpy as np
import pytest

from agent import safety
from agent.dynamics import DT, Drone, bounce, discrete_model, max_acceleration, step
from agent.safety import SafetyParams, SafetyScene, braking_rows, safe_input

A_MAX = max_acceleration()
DRONE = Drone(a_max=A_MAX)
PARAMS = SafetyParams()
ARENA = (15.0, 15.0)
R = 0.2


def fly(states, nominal, obstacles=np.zeros((0, 2)), radii=np.zeros(0), velocities=None, ticks=200, arena=ARENA):
    """Every agent through the layer each tick, on the same world state; returns (least agent-agent, agent-static,
    agent-moving, agent-wall surface clearance over the run, sampled at DT/10, and the statuses)."""
    velocities = np.zeros_like(obstacles) if velocities is None else velocities
    fx, fu = discrete_model(DT / 10)
    modes = [dict() for _ in states]
    worst = {"agent": math.inf, "static": math.inf, "moving": math.inf, "wall": math.inf}
    statuses = []
    x, pos, vel = states.copy(), obstacles.copy(), velocities.copy()
    moving = np.hypot(*vel.T) > 0 if len(radii) else np.zeros(0, bool)
    for tick in range(ticks):
        scene = SafetyScene(x, np.full(len(x), R), pos, vel, radii, arena, PARAMS, DRONE)
        u = np.empty((len(x), 2))
        for i in range(len(x)):
            u[i], status = safe_input(nominal(tick, i, x), scene, i, modes[i])
            statuses.append(status)
            assert np.hypot(*u[i]) <= A_MAX / math.cos(math.pi / safety.POLYGON_SIDES) + 1e-9
        after, vel_after = bounce(pos, vel, radii, arena, DT) if len(radii) else (pos, vel)
        for sub in range(10):
            x = x @ fx.T + u @ fu.T
            p = x[:, 0:2]
            if len(x) > 1:
                d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(len(x)) * 1e9
                worst["agent"] = min(worst["agent"], float(d.min()) - 2 * R)
            if len(radii):
                at = pos + (sub + 1) / 10 * (after - pos)  # the simulator moves them a tick at a time
                g = np.linalg.norm(p[:, None] - at[None], axis=-1) - radii - R
                if (~moving).any():
                    worst["static"] = min(worst["static"], float(g[:, ~moving].min()))
                if moving.any():
                    worst["moving"] = min(worst["moving"], float(g[:, moving].min()))
            w, h = arena
            worst["wall"] = min(worst["wall"], float(np.min([p[:, 0], w - p[:, 0], p[:, 1], h - p[:, 1]])) - R)
        pos, vel = after, vel_after
    return worst, statuses


def state(p, v=(0.0, 0.0), a=(0.0, 0.0)):
    return np.array([*p, *v, *a], dtype=float)


def toward(point):
    """A nominal input: full tilt at a point."""
    def f(tick, i, x):
        d = np.asarray(point) - x[i, 0:2]
        return A_MAX * d / max(np.hypot(*d), 1e-9)
    return f


def test_the_braking_backup_never_needs_more_than_the_attitude_limit():
    # |u_b| = k |v| with the velocity along the braking, from any acceleration: the peak is at the start
    rows, m = braking_rows(DT, DRONE.alpha, PARAMS.brake_gain, 60)
    fx, fu = discrete_model(DT)
    ax = [0, 2, 4]
    f, g = fx[np.ix_(ax, ax)], fu[ax, 0]
    brake = f - np.outer(g, [0.0, PARAMS.brake_gain, 0.0])
    for ang in np.linspace(0, 2 * np.pi, 25):
        x = np.array([[0.0, 0.0], [1.6, 0.0], [A_MAX * math.cos(ang), A_MAX * math.sin(ang)]])
        for _ in range(80):
            assert np.hypot(*(PARAMS.brake_gain * x[1])) <= A_MAX * math.cos(math.pi / safety.POLYGON_SIDES)
            x = brake @ x
        assert np.hypot(*x[1]) < 1e-3  # and it stops


@pytest.mark.parametrize("start, wall", [((2.0, 7.5), (0.0, 7.5)), ((13.0, 7.5), (15.0, 7.5)), ((7.5, 2.0), (7.5, 0.0)),
                                         ((7.5, 13.0), (7.5, 15.0)), ((1.5, 1.5), (0.0, 0.0))])
def test_never_a_wall(start, wall):
    x = state(start, v=1.5 * (np.subtract(wall, start) / np.hypot(*np.subtract(wall, start))))[None]
    worst, statuses = fly(x, toward(wall), ticks=80)
    assert worst["wall"] > 0 and "braking" not in statuses


def test_never_a_static_obstacle_whatever_the_nominal_input():
    rng = np.random.default_rng(3)
    centers = rng.uniform(2, 13, (25, 2))
    radii = rng.uniform(0.3, 1.0, 25)
    starts = []
    while len(starts) < 4:
        p = rng.uniform(1, 14, 2)
        if np.all(np.linalg.norm(centers - p, axis=1) - radii > 0.6) and all(np.hypot(*(p - q)) > 1.0 for q in starts):
            starts.append(p)
    x = np.array([state(p) for p in starts])

    def hostile(tick, i, xs):  # full tilt at the nearest obstacle, switching every 2 s to a random one
        k = int(np.argmin(np.linalg.norm(centers - xs[i, 0:2], axis=1))) if tick % 40 < 20 else (tick // 40 + i) % len(centers)
        return toward(centers[k])(tick, i, xs)

    worst, statuses = fly(x, hostile, centers, radii, ticks=300)
    assert worst["static"] > 0 and worst["wall"] > 0 and worst["agent"] > 0
    assert "braking" not in statuses and "filtered" in statuses


def test_never_another_agent_running_the_same_layer():
    # five agents on a circle, all aimed at its centre at full speed: each takes its share, none touches
    angles = 2 * np.pi * np.arange(5) / 5
    x = np.array([state((7.5 + 3 * math.cos(a), 7.5 + 3 * math.sin(a)), v=(-1.5 * math.cos(a), -1.5 * math.sin(a))) for a in angles])
    worst, statuses = fly(x, toward((7.5, 7.5)), ticks=120)
    assert worst["agent"] > 0 and "braking" not in statuses
    # and two agents swapping places head-on, each aimed at the other's start
    x = np.array([state((5.0, 7.5), v=(1.5, 0.0)), state((10.0, 7.5), v=(-1.5, 0.0))])
    worst, statuses = fly(x, lambda t, i, xs: toward((10.0, 7.5) if i == 0 else (5.0, 7.5))(t, i, xs), ticks=120)
    assert worst["agent"] > 0 and "braking" not in statuses


def test_a_moving_obstacle_coming_at_a_resting_agent_is_stepped_aside_from():
    x = state((7.5, 7.5))[None]
    obstacle, velocity = np.array([[4.0, 7.5]]), np.array([[0.5, 0.0]])  # radius 0.8, straight at it
    hold = lambda t, i, xs: -2.0 * (xs[i, 0:2] - (7.5, 7.5)) - 2.0 * xs[i, 2:4]  # it wants to stay put
    worst, statuses = fly(x, hold, obstacle, np.array([0.8]), velocity, ticks=150)
    assert worst["moving"] > 0 and any(s in ("filtered", "escaping", "evading", "yielding") for s in statuses)


def test_an_agent_pinned_in_a_corner_by_a_moving_obstacle_gets_a_defined_answer():
    x = state((0.3, 0.3))[None]
    obstacle, velocity = np.array([[3.0, 3.0]]), np.array([[-0.5, -0.5]])  # a big one sweeps the corner
    worst, statuses = fly(x, lambda t, i, xs: np.zeros(2), obstacle, np.array([1.2]), velocity, ticks=60)
    assert worst["wall"] > 0  # walls hold even then
    assert set(statuses) <= {"free", "filtered", "yielding", "escaping", "evading"}


# agent 0 of moving-50 seed 7010 at 21.5 s and the ten moving obstacles within 2.5 m of it (a pocket closing in)
POCKET_AGENT = state((11.426, 9.395), v=(-0.03, 0.122), a=(0.141, -0.232))
POCKET = np.array([[11.866, 6.691], [9.166, 8.85], [11.527, 6.427], [12.944, 11.115], [10.506, 9.136], [8.921, 9.188],
                   [10.648, 12.078], [11.457, 10.576], [12.249, 11.309], [12.897, 9.406]])
POCKET_RADII = np.array([0.473, 0.588, 0.877, 0.506, 0.539, 0.502, 0.513, 0.906, 0.338, 0.671])
POCKET_VELOCITIES = np.array([[-0.1588, 0.1317], [-0.2633, -0.2938], [0.2015, -0.0553], [0.0047, -0.0869],
                              [0.1158, -0.0628], [-0.0475, -0.3811], [0.3455, -0.272], [0.0069, -0.0058],
                              [-0.0644, 0.0983], [-0.3529, -0.2523]])


@pytest.mark.parametrize("evade", [True, False])
def test_an_agent_in_a_closing_pocket_of_moving_obstacles_gets_out_by_an_evasion_plan(evade, monkeypatch):
    # one input then braking, and the escapes' constant inputs, do not get it out (it touched one in the bench);
    # a planned sequence of inputs does, and keeps the gap
    if not evade:
        monkeypatch.setattr(safety, "evasion", lambda *args: (None, -math.inf))
    hold = lambda t, i, xs: -2.0 * (xs[i, 0:2] - POCKET_AGENT[0:2]) - 2.0 * xs[i, 2:4]  # it wants to stay put
    worst, statuses = fly(POCKET_AGENT[None].copy(), hold, POCKET, POCKET_RADII, POCKET_VELOCITIES, ticks=40)
    if evade:
        assert worst["moving"] >= PARAMS.safety_gap - 1e-3 and "evading" in statuses
    else:
        assert worst["moving"] < 0


def test_an_evasion_plan_flown_on_the_drone_model_keeps_the_margin_it_claims():
    scene = SafetyScene(POCKET_AGENT[None], np.array([R]), POCKET, POCKET_VELOCITIES, POCKET_RADII, ARENA, PARAMS, DRONE)
    hard = safety.hard_constraints(scene, 0)
    plan, margin = safety.evasion(scene, 0, hard, np.zeros(2), [np.zeros((safety.EVASION_SEGMENTS, 2))])
    assert plan is not None
    assert np.all(hard.a @ plan[0] >= hard.b - 1e-6) and np.all(np.hypot(*plan.T) <= A_MAX + 1e-9)
    x, points = POCKET_AGENT.copy(), []
    for s in range(len(scene.m) - 1):  # each input held EVASION_HOLD periods, then braking
        k = s // safety.EVASION_HOLD
        x = step(x, plan[k] if k < len(plan) else -PARAMS.brake_gain * x[2:4])
        points.append(x[0:2])
        assert np.hypot(*x[2:4]) <= safety.SPEED_CAP + 1e-9
    centers, need = safety.surroundings(scene, 0)
    assert safety.trajectory_margin(np.array(points), centers, need, ARENA, R + PARAMS.safety_gap) == pytest.approx(margin, abs=1e-9)


def test_an_evasion_plan_is_sought_from_more_starts_than_the_one_it_linearises_from():
    # backed against the west wall, an obstacle coming head-on: linearised at rest, the wall and the obstacle
    # push only along x and the plan finds no way; from a full-tilt start it slips out sideways
    x = state((R + 0.1, 7.5))[None]
    obstacle, velocity, radius = np.array([[R + 0.1 + R + 1.0 + 0.5, 7.5]]), np.array([[-0.5, 0.0]]), np.array([0.5])
    scene = SafetyScene(x, np.array([R]), obstacle, velocity, radius, ARENA, PARAMS, DRONE)
    hard = safety.hard_constraints(scene, 0)
    still = [np.zeros((safety.EVASION_SEGMENTS, 2))]
    _, alone = safety.evasion(scene, 0, hard, np.zeros(2), still)
    plan, margin = safety.evasion(scene, 0, hard, np.zeros(2), still, safety.tilt_guesses(PARAMS.evasion_starts, A_MAX))
    assert alone < 0 <= margin
    assert np.all(hard.a @ plan[0] >= hard.b - 1e-6) and np.all(np.hypot(*plan.T) <= A_MAX + 1e-9)
    assert len(safety.tilt_guesses(0, A_MAX)) == 0  # evasion_starts=0: the plan from the QP's answer alone


def test_moving_horizon_bounds_how_far_ahead_a_moving_obstacle_counts():
    # an obstacle 1.25 m of surface gap away coming at 0.5 m/s reaches a resting agent in 2.5 s
    x = state((7.5, 7.5))[None]
    obstacle, velocity, radius = np.array([[5.05, 7.5]]), np.array([[0.5, 0.0]]), np.array([1.0])
    for horizon, threatened in ((3.0, True), (1.0, False)):
        params = SafetyParams(moving_horizon=horizon)
        scene = SafetyScene(x, np.array([R]), obstacle, velocity, radius, ARENA, params, DRONE)
        families, _ = safety.moving_constraints(scene, 0, {})
        assert bool(families) == threatened


def test_broken_assumptions_still_get_an_answer_no_closer_than_braking():
    # an agent already overlapping an obstacle at speed: the hard rows ask only to get no closer than braking
    x = state((5.0, 5.0), v=(1.4, 0.0))[None]
    scene = SafetyScene(x, np.array([R]), np.array([[5.9, 5.0]]), np.zeros((1, 2)), np.array([0.8]), ARENA, PARAMS, DRONE)
    u, status = safe_input(np.array([A_MAX, 0.0]), scene, 0, {})
    assert status in ("filtered", "braking") and u[0] <= scene.u_brake[0, 0] + 1e-6


def test_the_chosen_input_keeps_its_braking_trajectory_clear():
    # exactness: fly the answer one period, then brake, and every sample keeps the gap (tangent half-planes are inside)
    rng = np.random.default_rng(8)
    centers, radii = rng.uniform(3, 12, (15, 2)), rng.uniform(0.3, 1.0, 15)
    fx, fu = discrete_model(DT)
    for trial in range(40):
        p = rng.uniform(2, 13, 2)
        if np.any(np.linalg.norm(centers - p, axis=1) - radii - R < 1.5):
            continue
        x = state(p, v=rng.uniform(-1, 1, 2))
        scene = SafetyScene(x[None], np.array([R]), centers, np.zeros_like(centers), radii, ARENA, PARAMS, DRONE)
        u, _ = safe_input(A_MAX * rng.uniform(-1, 1, 2) / math.sqrt(2), scene, 0, {})
        y = step(x, u)
        for _ in range(40):
            gap = np.linalg.norm(centers - y[0:2], axis=1) - radii - R
            assert gap.min() >= PARAMS.safety_gap - 1e-6
            y = step(y, -PARAMS.brake_gain * y[2:4])


def test_the_prediction_moves_obstacles_as_the_simulator_does_whatever_is_asked_first():
    from agent.hunter import Forecast
    from agent.params import Params
    from world.generator import generate
    from world.sim import Simulator

    sim = Simulator(generate("moving", 30, 5, 1))
    world = sim.state()
    for first in (16, 41, 3):  # the planner's layers, the exit window's, a short one: each asked first once
        fc = Forecast.build(world, np.zeros(5), Params())
        assert fc.obstacle_track(first).shape[0] == first
        assert fc.obstacle_track(16).shape == (16, 30, 2) and fc.obstacle_steps(30).shape == (31, 30, 2)
    actual = []
    for _ in range(80):  # 8 s: several obstacles bounce off a wall
        actual.append(sim.obstacle_positions.copy())
        sim.step({})
    np.testing.assert_array_equal(fc.obstacle_steps(79), np.array(actual))


def test_an_escape_under_way_is_flown_on_unless_another_keeps_clearly_more():
    from agent.safety import ESCAPE_GAIN, _committed

    inputs = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    margins = np.array([0.10, 0.10 + 0.5 * ESCAPE_GAIN, 0.0])
    assert _committed(inputs, margins, None) == 1
    assert _committed(inputs, margins, (1.0, 0.0)) == 0  # nearly as good and under way: kept
    assert _committed(inputs, margins, (-1.0, 0.0)) == 1  # under way but clearly worse: dropped
    assert _committed(inputs, margins, (0.5, 0.5)) == 1  # no longer among the admissible ones


def test_the_solver_answers_the_layers_qps_as_quadprog_does(monkeypatch):
    # DAQP (agent.safety.solve_qp) against Goldfarb-Idnani (quadprog, the solver it replaced) on every QP of a
    # moving-50 episode's first 6 s (evasions from 4.5 s on): no row broken beyond rounding, a cost never above
    # quadprog's (on a few QPs with heavy slack weights it is below, by up to 7e-4), the same evasion plans to 1e-8
    quadprog = pytest.importorskip("quadprog")
    from tools.episode import run_mpc
    from world.generator import generate

    asked = []
    solve = safety.solve_qp

    def recorded(g, a, c, b):
        asked.append((g.copy(), a.copy(), c.copy(), b.copy()))
        return solve(g, a, c, b)
    monkeypatch.setattr(safety, "solve_qp", recorded)
    run_mpc(generate("moving", 50, 5, 2), time_limit=6.0)
    sizes = {len(a) for _, a, _, _ in asked}
    assert len(asked) > 100 and 13 in sizes and min(sizes) <= 4, (len(asked), sizes)  # evasions and the layer's own QP
    for g, a, c, b in asked:
        x = solve(g, a, c, b)
        reference = quadprog.solve_qp(g.copy(), a.copy(), c.T.copy(), b.copy(), 0)[0]
        cost, reference_cost = 0.5 * x @ g @ x - a @ x, 0.5 * reference @ g @ reference - a @ reference
        assert np.max(b - c @ x) < 1e-12
        assert cost <= reference_cost + 1e-12 * max(1.0, abs(reference_cost)), (cost, reference_cost)
        if len(a) == 13:
            assert np.max(np.abs(x - reference)) < 1e-8


def test_rows_no_input_meets_are_refused_and_the_layer_then_brakes(monkeypatch):
    assert safety.solve_qp(np.eye(2) * 2, np.zeros(2), np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([1.0, 0.0])) is None
    x = state((5.0, 5.0), v=(1.0, 0.0))[None]
    scene = SafetyScene(x, np.array([R]), np.array([[6.5, 5.0]]), np.zeros((1, 2)), np.array([0.5]), ARENA, PARAMS, DRONE)
    monkeypatch.setattr(safety, "solve_qp", lambda *qp: None)
    u, status = safe_input(np.array([A_MAX, 0.0]), scene, 0, {})
    assert status == "braking" and np.allclose(u, scene.u_brake[0])
    monkeypatch.undo()
    # an answer that is not a number, which DAQP gives with exit flag 1 when started from a row active at an
    # infinite bound, is refused too: the layer brakes instead of sending it
    monkeypatch.setattr(safety.daqp, "solve", lambda *qp, **settings: (np.full(len(qp[1]), np.nan), 0.0, 1, {}))
    u, status = safe_input(np.array([A_MAX, 0.0]), scene, 0, {})
    assert status == "braking" and np.allclose(u, scene.u_brake[0])
