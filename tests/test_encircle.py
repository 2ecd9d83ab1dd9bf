import itertools
import math

import numpy as np

from agent import encircle as en
from agent.dynamics import Drone, step
from agent.lqr import EncirclementWeights
from world.messages import Ring, WorldState
from world.scoring import ring_membership


def test_assignment_is_the_minimal_one():
    rng = np.random.default_rng(1)
    target = np.array([7.0, 7.0])
    for _ in range(20):
        pos = target + rng.normal(size=(5, 2)) * 4
        slots = en.assign_slots(pos, target)
        phi = np.arctan2(pos[:, 1] - 7, pos[:, 0] - 7)
        angles = en.slot_angles(5)
        cost = lambda perm: sum(abs(en.wrap(phi[i] - angles[perm[i]])) for i in range(5))
        best = min(cost(p) for p in itertools.permutations(range(5)))
        assert sorted(slots) == list(range(5))
        assert math.isclose(cost(slots), best, abs_tol=1e-12)


def test_every_machine_picks_the_same_assignment_though_an_angle_differs_in_its_last_bit():
    """Each agent process assigns the slots itself, and numpy's arctan2 differs between machines in the last bit
    (AVX-512's is not libm's). The paper's cost ties exactly on most starts (agents on one side of the target),
    so with the old float cost such bits picked another assignment on 802 of these 1200 trials."""
    from world.generator import generate

    rng = np.random.default_rng(0)
    trials = 0
    for kind in ("static", "moving"):
        for seed in range(300):
            for n in (5, 20):
                sc = generate(kind, 10, n, seed)
                d = np.array(sc.agents) - np.array(sc.target.position)
                phi = np.arctan2(d[:, 1], d[:, 0])
                slots = en.slots_for_angles(phi)
                assert sorted(slots) == list(range(n))
                other = phi.copy()
                moved = rng.random(n) < 0.5
                other[moved] = np.nextafter(phi[moved], np.where(rng.random(n) < 0.5, np.inf, -np.inf)[moved])
                assert (other != phi).any() or not moved.any()
                assert np.array_equal(en.slots_for_angles(other), slots), (kind, seed, n)
                trials += 1
    assert trials == 1200


def test_polar_errors_follow_eq_12():
    # an agent 2 m east of the target, moving north at 1 m/s, desired angle 0 and radius 1
    x = np.array([[2.0, 0.0, 0.0, 1.0, 0.0, 0.0]])
    e, phi = en.polar_errors(x, np.zeros(6), np.array([0.0]), 1.0)
    assert np.allclose(e[0, :4], [1.0, 0.0, 0.0, 1.0])
    assert np.isclose(phi[0], 0.0)
    # the radial acceleration of uniform motion past the target: v^2 / r
    assert np.isclose(e[0, 4], 0.5)


def test_encirclement_converges_and_follows_a_moving_target():
    law = en.EncirclementLaw.build(3, EncirclementWeights(), Drone())
    x = np.zeros((3, 6))
    x[:, 0:2] = [[2.0, 2.0], [9.0, 3.0], [4.0, 9.0]]
    tv = np.array([0.3, 0.1])
    phi_d = en.slot_angles(3)[en.assign_slots(x[:, 0:2], np.array([5.0, 5.0]))]
    for k in range(400):
        tp = np.array([5.0, 5.0]) + tv * k * 0.1
        x = step(x, en.encirclement_inputs(x, np.concatenate([tp, tv, np.zeros(2)]), phi_d, 1.0, law))
        assert np.all(np.hypot(x[:, 2], x[:, 3]) <= 1.5 + 0.1)
    world = WorldState(0, 0.0, (15.0, 15.0), Ring(1.0, 0.05, math.radians(5)), tp, tv, np.zeros(2), np.zeros((0, 2)),
                       np.zeros((0, 2)), np.zeros(0), np.arange(3), x, np.full(3, 0.2))
    assert ring_membership(world).all()  # every agent within 5 cm and 5 deg of a distinct slot
    d = x[:, 0:2] - tp
    assert np.allclose(en.wrap(np.arctan2(d[:, 1], d[:, 0]) - phi_d), 0.0, atol=math.radians(5))  # its own slot
    assert np.allclose(x[:, 2:4], tv, atol=0.02)
