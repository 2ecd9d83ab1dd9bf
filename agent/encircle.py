"""Target encirclement (Sec. III-A): polar error coordinates, the angle assignment, the joint LQR law.

All functions take every agent at once (arrays with a leading N axis): agent i's input needs everyone's radial
error through the simultaneity cost, and the prediction of Algorithm 3 steps all agents together.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agent.dynamics import Drone, advance, discrete_model
from agent.kernels import floats, inline, jit, matmul
from agent.limits import limit_input_kernel
from agent.lqr import EncirclementWeights, encirclement_gain, joint_encirclement_gain


@dataclass(frozen=True)
class EncirclementLaw:
    """Everything the law needs besides the state: the two joint-gain blocks and the limits, for one period."""

    k_self: np.ndarray
    k_other: np.ndarray
    arc_sat: float
    drone: Drone  # its dt is the law's period

    @staticmethod
    def build(n: int, weights: EncirclementWeights, drone: Drone) -> "EncirclementLaw":
        """The law for `n` agents at the drone's period `drone.dt` (the control period, or the planner's)."""
        k_self, k_other = joint_encirclement_gain(n, weights, drone.dt, drone.alpha)
        arc = arc_saturation(encirclement_gain(weights, drone.dt, drone.alpha), drone.v_max)
        return EncirclementLaw(k_self, k_other, arc, drone)


def wrap(angle):
    """Angles into [-pi, pi): an array or a float, by numpy's (Python's) remainder; a kernel calls its compiled
    copy `_wrap` (numba's remainder: the same bits, tests/test_kernels.py)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


_wrap = inline(wrap)


def slot_angles(n: int) -> np.ndarray:
    """The desired angles: multiples of 2 pi / N."""
    return 2 * np.pi * np.arange(n) / n


ASSIGNMENT_STEPS = 2**20  # whole units of angle per slot spacing in the assignment's cost (1.2e-6 rad at 5 agents)


def assign_slots(positions: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Slot index for each agent minimising the total absolute angle difference (Hungarian algorithm).

    Every agent process computes it from the same world state, and all must agree. The paper's cost ties
    exactly on most starts (agents on one side of the target: every order costs the same), so with float costs
    the pick hung on the last bit of each angle, and that bit is not the same on every machine (numpy's AVX-512
    arctan2 is not libm's). Here the angles are counted in whole units of 1 / ASSIGNMENT_STEPS of a slot spacing
    before the cost is taken: the costs are integers, every tie is exact and broken by the algorithm's order,
    the same everywhere; a one-ulp change of an angle moves it to another unit only within ~1e-9 units of a half unit.
    """
    n = len(positions)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    d = positions - target
    return slots_for_angles(np.arctan2(d[:, 1], d[:, 0]))


def slots_for_angles(phi: np.ndarray) -> np.ndarray:
    """`assign_slots` from each agent's angle about the target (rad)."""
    n = len(phi)
    if not np.isfinite(phi).all():
        raise ValueError("the assignment's cost matrix contains invalid numeric entries")
    turn = n * ASSIGNMENT_STEPS
    at = np.round(phi * (turn / (2 * np.pi)))
    apart = (at[:, None] - ASSIGNMENT_STEPS * np.arange(n)[None, :]) % turn
    return _assignment(np.minimum(apart, turn - apart))  # whole units: every sum the algorithm takes is exact


@jit
def _assignment(cost):
    """The column of each row minimising the total cost of a square matrix: scipy's linear_sum_assignment
    (Crouse's shortest augmenting path, scipy/optimize/rectangular_lsap/rectangular_lsap.cpp of scipy 1.17)
    transcribed: its operations in its order, so its assignment, ties included (tests/test_kernels.py). Our
    own copy because importing scipy.optimize cost an agent's start 0.23 s, and it keeps the choice among
    equally cheap assignments fixed across scipy versions (a later one subtracts the minimum cost first)."""
    n = cost.shape[0]
    u, v = np.zeros(n), np.zeros(n)  # the dual variables of rows and columns
    shortest = np.empty(n)
    path = np.full(n, -1)
    col4row, row4col = np.full(n, -1), np.full(n, -1)
    done_rows, done_cols = np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_)
    remaining = np.empty(n, dtype=np.int64)
    for row in range(n):
        # the shortest augmenting path from `row`
        for it in range(n):
            remaining[it] = n - it - 1  # in reverse: a constant matrix gives the identity
        done_rows[:] = False
        done_cols[:] = False
        shortest[:] = np.inf
        num_remaining, min_val, i, sink = n, 0.0, row, -1
        while sink == -1:
            index, lowest = -1, np.inf
            done_rows[i] = True
            for it in range(num_remaining):
                j = remaining[it]
                r = min_val + cost[i, j] - u[i] - v[j]
                if r < shortest[j]:
                    path[j] = i
                    shortest[j] = r
                if shortest[j] < lowest or (shortest[j] == lowest and row4col[j] == -1):  # ties: a new sink
                    lowest = shortest[j]
                    index = it
            min_val = lowest
            if min_val == np.inf:
                raise ValueError("the assignment's cost matrix is infeasible")
            j = remaining[index]
            if row4col[j] == -1:
                sink = j
            else:
                i = row4col[j]
            done_cols[j] = True
            num_remaining -= 1
            remaining[index] = remaining[num_remaining]
        # the dual update, then the augmentation along the path
        u[row] += min_val
        for i in range(n):
            if done_rows[i] and i != row:
                u[i] += min_val - shortest[col4row[i]]
        for j in range(n):
            if done_cols[j]:
                v[j] -= min_val - shortest[j]
        j = sink
        while True:
            i = path[j]
            row4col[j] = i
            col4row[i], j = j, col4row[i]
            if i == row:
                break
    return col4row


def polar_errors(states: np.ndarray, target: np.ndarray, phi_d: np.ndarray, r_d: float, arc_sat: float = math.inf
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(E, phi): the error vector of eq. 12 for each agent (N, 6) and its polar angle (N,). `target` is the
    target's state (6,) in the agents' layout: position, velocity, acceleration.

    Coordinates are relative to the target, so a moving target's ring moves with it; the desired radius and
    angles are constant (r_d' = phi_d' = 0).

    `arc_sat` clips the arc error e_phi = r (phi - phi_d) to +-arc_sat. Far from the target the arc error is
    huge (r pi for the opposite slot) and would make the agent circle at a large radius; clipped, it spirals
    in and goes round near the ring where the arc is short. The angle error is clipped before eq. 12 is formed
    and the same clipped angle error enters its velocity and acceleration rows; those rows are then not the
    derivatives of the clipped e_phi (which is constant while the clip holds) but eq. 12's rows with a smaller
    angle error: the tangential velocity and acceleration are still damped. The radial error is never
    clipped: it is what couples the agents through k_s. With arc_sat = inf this is eq. 12 verbatim.
    """
    return _polar_errors(floats(states), floats(target), floats(phi_d), float(r_d), float(arc_sat))


@jit
def _polar_errors(states, target, phi_d, r_d, arc_sat):
    n = states.shape[0]
    e, phi = np.empty((n, 6)), np.empty(n)
    for i in range(n):
        px, py = states[i, 0] - target[0], states[i, 1] - target[1]
        vx, vy = states[i, 2] - target[2], states[i, 3] - target[3]
        ax, ay = states[i, 4] - target[4], states[i, 5] - target[5]
        r = max(math.hypot(px, py), 1e-6)
        phi[i] = math.atan2(py, px)
        rdot = (px * vx + py * vy) / r
        r2 = r * r
        phidot = (px * vy - py * vx) / r2
        rddot = ((vx * vx + vy * vy) + (px * ax + py * ay)) / r - rdot * rdot / r
        phiddot = (px * ay - py * ax) / r2 - 2 * rdot * phidot / r
        dphi = _wrap(phi[i] - phi_d[i])
        if math.isfinite(arc_sat):
            dphi = min(max(r * dphi, -arc_sat), arc_sat) / r
        e[i, 0] = r - r_d
        e[i, 1] = r * dphi
        e[i, 2] = rdot
        e[i, 3] = rdot * dphi + r * phidot
        e[i, 4] = rddot
        e[i, 5] = rddot * dphi + 2 * rdot * phidot + r * phiddot
    return e, phi


def arc_saturation(k_single: np.ndarray, v_max: float) -> float:
    """arc_sat at which the clipped tangential pull balances the tangential damping at v_max."""
    return v_max * abs(k_single[1, 3] / k_single[1, 1])


def polar_inputs(e: np.ndarray, phi: np.ndarray, k_self: np.ndarray, k_other: np.ndarray) -> np.ndarray:
    """World-frame inputs for every agent from the joint gain (eqs. 19, 23), rotated back by eqs. 10-11:
    u'_i = K_self e_i + K_other sum_{j != i} e_j."""
    return _polar_inputs(floats(e), floats(phi), k_self.T, k_other.T)


@jit
def _polar_inputs(e, phi, k_self_t, k_other_t):
    total = np.zeros(e.shape[1])
    for i in range(e.shape[0]):
        total += e[i]
    u_polar = matmul(e, k_self_t) + matmul(total - e, k_other_t)  # (N, 2): [u_r, u_phi]
    u = np.empty_like(u_polar)
    for i in range(e.shape[0]):
        c, s = math.cos(phi[i]), math.sin(phi[i])
        u[i, 0] = c * u_polar[i, 0] - s * u_polar[i, 1]
        u[i, 1] = s * u_polar[i, 0] + c * u_polar[i, 1]
    return u


def encirclement_inputs(states: np.ndarray, target: np.ndarray, phi_d: np.ndarray, r_d: float, law: EncirclementLaw) -> np.ndarray:
    """The encirclement law for all agents: joint LQR on the polar errors, plus the target's acceleration as
    feedforward (the errors are relative, so an agent must also accelerate with the target), then the speed
    and attitude limits."""
    d = law.drone
    return _encirclement_inputs(floats(states), floats(target), floats(phi_d), float(r_d), law.k_self.T,
                                law.k_other.T, law.arc_sat, d.v_max, d.a_max)


@jit
def _encirclement_inputs(states, target, phi_d, r_d, k_self_t, k_other_t, arc_sat, v_max, a_max):
    e, phi = _polar_errors(states, target, phi_d, r_d, arc_sat)
    return limit_input_kernel(_polar_inputs(e, phi, k_self_t, k_other_t) + target[4:6], states, v_max, a_max)


def predict_encirclement(
    states: np.ndarray, target_p: np.ndarray, target_v: np.ndarray, phi_d: np.ndarray, r_d: float,
    law: EncirclementLaw, steps: int, held: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Algorithm 3, step 1: all agents following the encirclement law for `steps` steps of the law's period,
    the target at constant velocity from `target_p`. Returns positions (steps + 1, N, 2) and the final states
    (N, 6), from which a longer prediction continues.

    `held` (N bools): those agents stay where they are and keep the radial error they have now (its rates
    zero), so the others' simultaneity term sees them as not coming in: the prediction of the encircling
    agents' paths that the planners book around (`Forecast.claim_cells`)."""
    d = law.drone
    fx, fu = discrete_model(d.dt, d.alpha)
    held = np.zeros(len(states), dtype=np.bool_) if held is None else np.asarray(held, dtype=np.bool_)
    return _predict(floats(states), floats(target_p), floats(target_v), floats(phi_d), float(r_d), law.k_self.T,
                    law.k_other.T, law.arc_sat, d.v_max, d.a_max, fx.T, fu.T, d.dt, int(steps), held)


@jit
def _predict(states, target_p, target_v, phi_d, r_d, k_self_t, k_other_t, arc_sat, v_max, a_max, fx_t, fu_t, dt, steps,
             held):
    out = np.empty((steps + 1, states.shape[0], 2))
    x = states.copy()
    out[0] = x[:, 0:2]
    target = np.zeros(6)
    target[0:2] = target_p
    target[2:4] = target_v
    e_held = _polar_errors(x, target, phi_d, r_d, arc_sat)[0] if held.any() else np.zeros((0, 6))
    for k in range(steps):
        target[0:2] = target_p + target_v * (k * dt)
        target[2:4] = target_v
        e, phi = _polar_errors(x, target, phi_d, r_d, arc_sat)  # `_encirclement_inputs`, the held rows replaced
        for i in range(x.shape[0]):
            if held[i]:
                e[i, 0], e[i, 1] = e_held[i, 0], e_held[i, 1]
                e[i, 2:] = 0.0
        u = limit_input_kernel(_polar_inputs(e, phi, k_self_t, k_other_t) + target[4:6], x, v_max, a_max)
        moved = advance(x, u, fx_t, fu_t)
        for i in range(x.shape[0]):
            if held[i]:
                moved[i] = x[i]
        x = moved
        out[k + 1] = x[:, 0:2]
    return out, x
