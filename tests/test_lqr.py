import numpy as np
import pytest

from agent import lqr
from agent.dynamics import discrete_model


def test_gain_solves_the_riccati_equation():
    w = lqr.EncirclementWeights()
    fx, fu = discrete_model()
    k, p = lqr.dlqr(fx, fu, w.c_e(), w.c_u())
    # eq. 17
    rhs = fx.T @ p @ fx - (fx.T @ p @ fu) @ np.linalg.solve(w.c_u() + fu.T @ p @ fu, fu.T @ p @ fx) + w.c_e()
    assert np.allclose(p, rhs, atol=1e-8)
    # eq. 18
    assert np.allclose(k, -np.linalg.solve(w.c_u() + fu.T @ p @ fu, fu.T @ p @ fx))
    assert np.allclose(lqr.encirclement_gain(w), k)
    assert max(abs(np.linalg.eigvals(fx + fu @ k))) < 1


@pytest.mark.parametrize("n", [2, 5, 8])
def test_joint_gain_is_the_joint_riccati_solution_and_symmetric(n):
    w = lqr.EncirclementWeights(k_s=4.0)
    f, g, q, r = lqr.joint_system(n, w)
    k_full, _ = lqr.dlqr(f, g, q, r)
    k_self, k_other = lqr.joint_encirclement_gain(n, w)
    for i in range(n):
        for j in range(n):
            block = k_full[2 * i : 2 * i + 2, 6 * j : 6 * j + 6]
            assert np.allclose(block, k_self if i == j else k_other, atol=1e-9)
    assert max(abs(np.linalg.eigvals(f + g @ k_full))) < 1
    assert np.any(np.abs(k_other) > 1e-3)  # the simultaneity cost really couples the agents


def test_simultaneity_matrix_is_eq_22():
    c = lqr.simultaneity_matrix(4, 2.0)
    e = np.array([0.3, -1.0, 2.0, 0.5])
    pairs = sum((e[i] - e[j]) ** 2 for i in range(4) for j in range(i + 1, 4))
    assert np.isclose(e @ c @ e, 2.0 / 4 * pairs)


def test_without_simultaneity_the_joint_gain_is_the_single_one():
    w = lqr.EncirclementWeights(k_s=0.0)
    k_self, k_other = lqr.joint_encirclement_gain(5, w)
    assert np.allclose(k_self, lqr.encirclement_gain(w))
    assert not np.any(k_other)
