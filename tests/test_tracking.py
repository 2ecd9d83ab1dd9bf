"""Tracking a planned path: the horizon tracker, the spline's start, and the direction each pushes the agent."""

import numpy as np
import pytest

from agent.lqr import horizon_tracking_gain, tracking_gain
from agent.params import Params
from agent.tracking import hold_at_first_reversal, horizon_input, spline_reference, tracking_input


@pytest.mark.parametrize("waits", [2, 3, 15])
def test_an_agent_at_rest_whose_path_steps_once_then_waits_is_pushed_along_the_step(waits):
    # one diagonal step, then the next cell held: a not-a-knot spline through those cell centres overshoots at
    # its start (reference velocity 1.9-2.4 m/s, and a deceleration to stop at the next cell), and the input it
    # gives an agent at rest points back, away from the path (static-50 seed 9083: an agent held against the
    # east wall for 20 s). Started at the agent's velocity, the spline pushes it along the step.
    p = Params()
    gain = tracking_gain(p.tracking, p.dt, p.alpha)
    here, step = np.array([14.625, 7.125]), np.array([-0.25, 0.25])
    path = np.array([here] + [here + step] * waits)
    state = np.array([here[0], here[1], 0.0, 0.0, 0.0, 0.0])
    ref, jerk = spline_reference(path, p.dt_plan, 0.0, state[2:4])
    assert np.allclose(ref[2:4], 0.0)
    assert tracking_input(state, ref, jerk, gain, p.alpha) @ step > 0
    ref, jerk = spline_reference(path, p.dt_plan, 0.0)  # not-a-knot: the defect
    assert tracking_input(state, ref, jerk, gain, p.alpha) @ step < 0


def test_a_clamped_spline_starts_at_the_given_velocity_and_passes_every_waypoint():
    rng = np.random.default_rng(4)
    pts = np.cumsum(rng.normal(size=(9, 2)) * 0.3, axis=0)
    v0 = np.array([0.4, -0.7])
    for k, point in enumerate(pts):
        ref, _ = spline_reference(pts, 0.2, 0.2 * k, v0)
        assert np.allclose(ref[0:2], point, atol=1e-12)
    assert np.allclose(spline_reference(pts, 0.2, 0.0, v0)[0][2:4], v0)


def test_the_horizon_tracker_holds_still_on_a_still_plan_and_adds_nothing_to_a_plan_it_already_flies():
    p = Params()
    here = np.array([5.125, 6.375])
    still = np.repeat(here[None], 16, axis=0)
    assert np.allclose(horizon_input(np.array([*here, 0, 0, 0, 0]), still, p.dt, p.dt_plan, p.alpha), 0.0, atol=1e-9)
    velocity = np.array([1.25, -1.25 * 0.5])  # the agent already moves as the cells do, layer by layer
    line = here + np.arange(16)[:, None] * velocity * p.dt_plan
    u = horizon_input(np.array([*here, *velocity, 0, 0]), line, p.dt, p.dt_plan, p.alpha)
    assert np.allclose(u, 0.0, atol=1e-9)
    off = horizon_input(np.array([here[0] + 0.1, here[1], 0, 0, 0, 0]), still, p.dt, p.dt_plan, p.alpha)
    assert off[0] < 0 and abs(off[1]) < 1e-9  # 0.1 m east of a still plan: pulled back west


def test_a_plan_flown_on_for_a_tick_is_tracked_from_where_it_is_now():
    # a plan made one tick ago, flown exactly so far: nothing to correct with the tick counted, a pull back
    # (the plan taken as made now, the agent a tick ahead of it) without
    p = Params()
    here, velocity = np.array([5.125, 6.375]), np.array([1.25, -0.625])
    line = here + np.arange(16)[:, None] * velocity * p.dt_plan
    now = np.array([*(here + velocity * p.dt), *velocity, 0, 0])
    assert np.allclose(horizon_input(now, line, p.dt, p.dt_plan, p.alpha, flown=1), 0.0, atol=1e-9)
    assert horizon_input(now, line, p.dt, p.dt_plan, p.alpha) @ velocity < -0.1
    with pytest.raises(ValueError):
        horizon_input(now, line, p.dt, p.dt_plan, p.alpha, flown=30)  # past the plan's end


@pytest.mark.parametrize("waits", [1, 2, 15])
def test_the_horizon_tracker_pushes_an_agent_at_rest_along_a_step_then_wait(waits):
    p = Params()
    here, step = np.array([14.625, 7.125]), np.array([-0.25, 0.25])
    path = np.array([here] + [here + step] * waits + [here + step] * (15 - waits))
    u = horizon_input(np.array([*here, 0, 0, 0, 0]), path, p.dt, p.dt_plan, p.alpha)
    assert u @ step > 0 and abs(u[0] + u[1]) < 1e-9


def test_the_horizon_gain_weighs_the_near_cells_most():
    # a plan shifted by a constant shifts the input's position term by k[0] times it: sum(h) == k[0]
    for layers in (2, 5, 16):
        h, k = horizon_tracking_gain(layers, 2)
        assert np.isclose(h.sum(), k[0]) and k[0] > 0 and 1 <= np.argmax(h) <= 4
    with pytest.raises(ValueError):
        horizon_input(np.zeros(6), np.zeros((1, 2)), 0.1, 0.2, 5.5759)


def test_a_plan_that_steps_aside_and_then_goes_on_is_flown_to_the_step_aside_first():
    # static-40 seed 14035: told to step back (-x, -y) and then follow a neighbour through a gap (+x, +y), an
    # agent fitted the whole plan, pressed forward into the neighbour, and both sat 20 s
    p = Params()
    cells = np.array([[35, 11], [34, 10], [34, 10], [34, 11], [35, 12], [36, 13]] + [[37, 14]] * 10)
    held = hold_at_first_reversal(cells)
    assert held[:2].tolist() == cells[:2].tolist() and np.all(held[2:] == [34, 10])
    centres = (cells + 0.5) * 0.25
    state = np.array([*centres[0], 0, 0, 0, 0])
    aside = centres[1] - centres[0]
    assert horizon_input(state, centres, p.dt, p.dt_plan, p.alpha) @ aside < 0  # the whole plan: on, into the neighbour
    assert horizon_input(state, (held + 0.5) * 0.25, p.dt, p.dt_plan, p.alpha) @ aside > 0
    on = np.array([[0, 0], [1, 1], [1, 1], [2, 1], [3, 2]])  # no move turns back: the plan as it is
    assert hold_at_first_reversal(on) is on
