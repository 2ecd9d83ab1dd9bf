import numpy as np

from agent.avoidance import BetaParams, Surroundings, beta_input, bump, phi_beta, sigma_norm

ARENA = (15.0, 15.0)
NONE = np.zeros((0, 2))
EMPTY = Surroundings(0.2, NONE, np.zeros(0), NONE, ARENA)


def circle(center, radius):
    return Surroundings(0.2, np.array([center], dtype=float), np.array([radius]), np.zeros((1, 2)), ARENA)


def one_obstacle(q, p=(0.0, 0.0), a_brake=0.0):
    return beta_input(np.array(q), np.array(p), circle([5.0, 5.0], 1.0), BetaParams(), a_brake, 5.5759)


def test_beta_is_zero_outside_its_range():
    u, active = one_obstacle([5.0, 6.0 + 0.2 + BetaParams().gap + 0.01])
    assert not active and not np.any(u)
    u, active = beta_input(np.array([7.5, 7.5]), np.zeros(2), EMPTY)
    assert not active and not np.any(u)


def test_beta_pushes_away_inside_its_range():
    u, active = one_obstacle([5.0, 6.0 + 0.2 + BetaParams().gap / 2])
    assert active and u[1] > 0 and abs(u[0]) < 1e-9
    u, active = beta_input(np.array([0.2 + BetaParams().gap / 2, 7.0]), np.zeros(2), EMPTY)
    assert active and u[0] > 0  # the wall at x = 0 pushes inwards


def test_beta_damps_an_approach_and_its_range_grows_with_speed():
    q = [5.0, 6.0 + 0.2 + BetaParams().gap + 0.3]
    assert not one_obstacle(q, (0.0, -1.5))[1]
    u, active = one_obstacle(q, (0.0, -1.5), a_brake=2.5)
    assert active and u[1] > 0


def test_bump_and_potential_shapes():
    assert bump(np.array([0.0]), 0.9) == 1 and bump(np.array([1.01]), 0.9) == 0
    assert 0 < bump(np.array([0.95]), 0.9) < 1
    d = sigma_norm(np.array([0.35]), 0.1)
    z = np.linspace(0, d * 1.2, 50)
    v = phi_beta(z, d, 0.9)
    assert np.all(v <= 0) and np.all(v[z >= d] == 0)
