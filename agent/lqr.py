"""Every LQR gain of the project, from the discrete algebraic Riccati equation (eqs. 14-18, 20-23).

- `encirclement_gain`: one agent's polar-error LQR (eqs. 14-19), a 2x6 gain on e_i.
- `joint_encirclement_gain`: the joint LQR over N agents with the simultaneity cost k_s (eqs. 20, 22-23; see
  `simultaneity_matrix` for how eq. 22 relates to eq. 21); by
  symmetry it is fully described by two 2x6 blocks, the agent's own (K_self) and the one applied to each other
  agent's error (K_other): u'_i = K_self e_i + K_other sum_{j != i} e_j.
- `tracking_gain`: the Cartesian LQR that tracks the planner's spline (Sec. III-D).
- `horizon_tracking_gain`: the finite-horizon LQR that tracks the planned cells themselves (our default).

Gains (all in docs/gains.md with the reasons):
  k_r = 2, k_phi = 1      the paper's ratio k_r / k_phi in [1, 2] (worst-case arc pi r versus radial r)
  k_rdot = k_phidot = 0.5 damp the approach without slowing it much
  k_rddot = k_phiddot = 0.01  acceleration is nearly free; the lag already smooths it
  k_u = 0.5               sets the bandwidth: 2.7 s to within 2 cm from 1 m of error, peak 1.8 of the 2.57 m/s^2 limit
  k_s = 4                 strong enough that the agents reach the ring together (Fig. 1 test); eq. 22's k_s, i.e.
                          k_s = 2 in eq. 21's double sum (`simultaneity_matrix`)
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_are

from agent.dynamics import ALPHA, DT, discrete_model


@dataclass(frozen=True)
class EncirclementWeights:
    k_r: float = 2.0
    k_phi: float = 1.0
    k_rdot: float = 0.5
    k_phidot: float = 0.5
    k_rddot: float = 0.01
    k_phiddot: float = 0.01
    k_u: float = 0.5
    k_s: float = 4.0

    def c_e(self) -> np.ndarray:
        """eq. 14; the error ordering is eq. 12's: [e_r, e_phi, de_r, de_phi, dde_r, dde_phi]."""
        return np.diag([self.k_r, self.k_phi, self.k_rdot, self.k_phidot, self.k_rddot, self.k_phiddot])

    def c_u(self) -> np.ndarray:
        """eq. 15"""
        return self.k_u * np.eye(2)


@dataclass(frozen=True)
class TrackingWeights:
    track_p: float = 10.0
    track_v: float = 1.0
    track_a: float = 0.01
    track_u: float = 0.5
    horizon_p: float = 1.0  # the horizon tracker: weight of each step's position error (m^-2)
    horizon_u: float = 0.05  # and of each step's input ((m/s^2)^-2)


def dlqr(fx: np.ndarray, fu: np.ndarray, q: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, P) with P the DARE solution (eq. 17) and K = -(R + Fu' P Fu)^-1 Fu' P Fx (eq. 18), so u = K e."""
    p = solve_discrete_are(fx, fu, q, r)
    k = -np.linalg.solve(r + fu.T @ p @ fu, fu.T @ p @ fx)
    return k, p


def simultaneity_matrix(n: int, k_s: float) -> np.ndarray:
    """C_s of eqs. 22-23: (k_s / N) (N I - 1 1^T), acting on the stacked radial errors e_r.

    e_r' (N I - 1 1^T) e_r is the sum over unordered pairs, sum_{i<j} (r_i - r_j)^2: half of eq. 21's double sum
    over ordered pairs, which counts every pair twice. We implement eq. 22, so our k_s is twice eq. 21's for the
    same cost: the default k_s = 4 here is k_s = 2 under eq. 21."""
    return (k_s / n) * (n * np.eye(n) - np.ones((n, n)))


@functools.lru_cache(maxsize=64)
def encirclement_gain(weights: EncirclementWeights = EncirclementWeights(), dt: float = DT, alpha: float = ALPHA) -> np.ndarray:
    fx, fu = discrete_model(dt, alpha)
    k, _ = dlqr(fx, fu, weights.c_e(), weights.c_u())
    k.setflags(write=False)
    return k


def joint_system(n: int, weights: EncirclementWeights, dt: float = DT, alpha: float = ALPHA):
    """(F, G, Q, R) of the joint problem: N copies of eq. 13 plus the simultaneity cost on the e_r's."""
    fx, fu = discrete_model(dt, alpha)
    f = np.kron(np.eye(n), fx)
    g = np.kron(np.eye(n), fu)
    select_r = np.zeros((n, 6 * n))
    select_r[np.arange(n), 6 * np.arange(n)] = 1.0
    q = np.kron(np.eye(n), weights.c_e()) + select_r.T @ simultaneity_matrix(n, weights.k_s) @ select_r
    r = np.kron(np.eye(n), weights.c_u())
    return f, g, q, r


@functools.lru_cache(maxsize=64)
def joint_encirclement_gain(
    n: int, weights: EncirclementWeights = EncirclementWeights(), dt: float = DT, alpha: float = ALPHA
) -> tuple[np.ndarray, np.ndarray]:
    """(K_self, K_other), each 2x6. With k_s = 0 K_other is zero and K_self the single-agent gain.

    The joint problem is the same for every permutation of the agents, so it splits exactly into two 6-state
    problems: the swarm's mean error (C_s is 0 on it) and the N - 1 differences (C_s is k_s there). Then
    K = K_mean (1 1^T / N) + K_diff (I - 1 1^T / N), block by block; `joint_system` + `dlqr` is the full
    6N-state transcription a test pins this to (it takes seconds at N = 20, this takes a millisecond)."""
    if n == 1 or weights.k_s == 0.0:
        return encirclement_gain(weights, dt, alpha), np.zeros((2, 6))
    fx, fu = discrete_model(dt, alpha)
    k_mean, _ = dlqr(fx, fu, weights.c_e(), weights.c_u())
    q_diff = weights.c_e().copy()
    q_diff[0, 0] += weights.k_s
    k_diff, _ = dlqr(fx, fu, q_diff, weights.c_u())
    k_self, k_other = k_mean / n + k_diff * (1 - 1 / n), (k_mean - k_diff) / n
    k_self.setflags(write=False)
    k_other.setflags(write=False)
    return k_self, k_other


@functools.lru_cache(maxsize=16)
def tracking_gain(weights: TrackingWeights = TrackingWeights(), dt: float = DT, alpha: float = ALPHA) -> np.ndarray:
    """2x6 gain on the Cartesian error [x - x_ref, y - y_ref, vx - vx_ref, ..., ay - ay_ref]."""
    fx, fu = discrete_model(dt, alpha)
    w = weights
    q = np.diag([w.track_p, w.track_p, w.track_v, w.track_v, w.track_a, w.track_a])
    k, _ = dlqr(fx, fu, q, w.track_u * np.eye(2))
    k.setflags(write=False)
    return k


@functools.lru_cache(maxsize=16)
def horizon_tracking_gain(layers: int, per_layer: int, weights: TrackingWeights = TrackingWeights(), dt: float = DT,
                          alpha: float = ALPHA, flown: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(h, k) for one axis: the first input of the finite-horizon LQR over the plan's (layers - 1) * per_layer
    control steps is u_0 = h . w - k . [p, v, a], for w (layers,) the planned cells' coordinates on that axis.
    `flown`: control steps of the plan already flown (a plan made that many ticks ago); the horizon is the rest.

    It minimises sum_k horizon_p (p_k - r_k)^2 + horizon_u u_k^2, k = 1..N (inputs from 0), under the lagged
    model, r_k the cells joined by straight lines at their layer times: a least-squares problem in the
    stacked inputs, p = A s_0 + B U, whose solution's first row is taken (the plan is redone every planning tick)."""
    fx, fu = discrete_model(dt, alpha)
    axis = [0, 2, 4]
    f, g = fx[np.ix_(axis, axis)], fu[axis, 0]
    n = (layers - 1) * per_layer - flown
    if not 0 <= flown < (layers - 1) * per_layer:
        raise ValueError(f"a plan of {layers} layers has {(layers - 1) * per_layer} steps, {flown} flown")
    a, b = np.empty((n, 3)), np.zeros((n, n))
    power, response = np.eye(3), [g]  # response[m]: the state m steps after a unit input
    for k in range(n):
        power = f @ power
        a[k] = power[0]
        response.append(f @ response[-1])
    for k in range(n):
        for j in range(k + 1):
            b[k, j] = response[k - j][0]
    times, knots = (np.arange(1, n + 1) + flown) / per_layer, np.arange(layers)
    lines = np.maximum(0.0, 1.0 - np.abs(times[:, None] - knots[None, :]))  # r = lines @ w: the straight joins
    w = weights
    first = np.linalg.solve(w.horizon_p * b.T @ b + w.horizon_u * np.eye(n), w.horizon_p * b.T)[0]
    h, k = first @ lines, first @ a
    h.setflags(write=False)
    k.setflags(write=False)
    return h, k
