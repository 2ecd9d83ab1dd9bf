"""Tracking a planned path: the spline's start and the direction it pushes the agent."""

import numpy as np
import pytest

from agent.lqr import tracking_gain
from agent.params import Params
from agent.tracking import spline_reference, tracking_input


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
