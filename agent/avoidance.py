"""The paper's emergency collision avoidance (Sec. III-C, eq. 30, Olfati-Saber's beta term). The last word on
every input is the safety layer's (agent/safety.py).

Beta: every obstacle, every other agent and every arena wall near agent i is replaced by a virtual agent
(q_hat, p_hat) on its boundary (Olfati-Saber 2006, Sec. VII); the repulsive potential phi_beta pushes agent i
away from it and the b-weighted velocity term damps the approach. Only the beta term of the flocking algorithm
is used: alignment is unnecessary and target seeking is the encirclement's job.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agent.kernels import floats, jit



@dataclass(frozen=True)
class BetaParams:
    gap: float = 0.05  # m, surface-to-surface distance below which beta acts (d' = own radius + gap)
    c1: float = 40.0  # position gain; ~a_max at a few cm from contact
    c2: float = 4.0  # velocity (damping) gain
    eps: float = 0.1  # sigma-norm parameter
    h: float = 0.9  # bump function plateau


@dataclass(frozen=True)
class Surroundings:
    """What one agent must not touch, as the beta term sees it: the obstacles and the other agents as circles
    (`agents` marks the other agents), and the arena's walls."""

    radius: float  # the agent's own
    centers: np.ndarray  # (K, 2)
    radii: np.ndarray  # (K,)
    velocities: np.ndarray  # (K, 2)
    arena: tuple[float, float]
    agents: np.ndarray | None = None  # (K,) bool; None: none are agents


def sigma_norm(z: np.ndarray, eps: float) -> np.ndarray:
    """||z||_sigma = (sqrt(1 + eps ||z||^2) - 1) / eps, along the last axis."""
    return (np.sqrt(1.0 + eps * np.sum(z * z, axis=-1)) - 1.0) / eps


def sigma_grad(z: np.ndarray, eps: float) -> np.ndarray:
    """n = z / sqrt(1 + eps ||z||^2): the gradient of the sigma-norm, the direction of eq. 30."""
    return z / np.sqrt(1.0 + eps * np.sum(z * z, axis=-1, keepdims=True))


def bump(z: np.ndarray, h: float) -> np.ndarray:
    """rho_h: 1 on [0, h), a cosine fade on [h, 1], 0 beyond."""
    z = np.asarray(z, dtype=float)
    fade = 0.5 * (1.0 + np.cos(np.pi * (z - h) / (1.0 - h)))
    return np.where(z < h, 1.0, np.where(z <= 1.0, fade, 0.0)) * (z >= 0)


def phi_beta(z: np.ndarray, d_beta: float, h: float) -> np.ndarray:
    """phi_beta(z) = rho_h(z / d_beta) (sigma_1(z - d_beta) - 1), sigma_1(x) = x / sqrt(1 + x^2); <= 0."""
    x = z - d_beta
    return bump(z / d_beta, h) * (x / np.sqrt(1.0 + x * x) - 1.0)


def beta_input(
    q: np.ndarray, p: np.ndarray, near: Surroundings, params: BetaParams = BetaParams(), a_brake: float = 0.0, alpha: float = 0.0,
) -> tuple[np.ndarray, bool]:
    """(u_beta, active) for one agent (eq. 30). Active means some virtual agent is within its range d', i.e.
    phi_beta is nonzero; outside every range u_beta is exactly zero.

    d' = own radius + gap, as in the paper, plus (when a_brake > 0) the distance needed to stop the closing
    speed v_c towards that virtual agent: v_c / alpha (the attitude lag) + v_c^2 / (2 a_brake). A fixed range
    small enough not to disturb planned paths that pass obstacles is too small to stop a head-on approach at
    full speed; this one is both.
    """
    z, p_hat, d_prime, inside = _virtual_agents(floats(q), floats(p), floats(near.centers), floats(near.radii),
                                                floats(near.velocities), float(near.arena[0]), float(near.arena[1]),
                                                float(near.radius + params.gap), float(a_brake), float(alpha))
    if not inside.any():
        return np.zeros(2), False
    z, p_hat = z[inside], p_hat[inside]
    d_beta = sigma_norm(d_prime[inside, None], params.eps)
    zs = sigma_norm(z, params.eps)
    force = params.c1 * phi_beta(zs, d_beta, params.h)[:, None] * sigma_grad(z, params.eps)
    b = bump(zs / d_beta, params.h)[:, None]
    damping = params.c2 * b * (p_hat - p[None, :])
    return np.sum(force + damping, axis=0), True


@jit
def _virtual_agents(q, p, centers, radii, velocities, width, height, reach, a_brake, alpha):
    """For one agent at (q, p): z = q_hat - q and p_hat of every virtual agent, one per circle (obstacles and
    other agents, moving at `velocities`), then four for the walls x = 0, x = W, y = 0, y = H; the range d'
    of each (`reach` = own radius + gap, plus the closing speed's stopping distance when a_brake > 0); and
    whether it is within its range.

    Circle k: mu = R_k / |q - y_k|, a_k = (q - y_k) / |q - y_k|, P = I - a a^T;
    q_hat = mu q + (1 - mu) y_k, p_hat = v_k + mu P (p - v_k) (the obstacle's own motion added).
    Wall with normal a through y_k: q_hat = P q + (I - P) y_k, p_hat = P p.
    """
    k = radii.shape[0]
    z, p_hat = np.empty((k + 4, 2)), np.empty((k + 4, 2))
    for i in range(k):
        dx, dy = q[0] - centers[i, 0], q[1] - centers[i, 1]
        dist = max(np.hypot(dx, dy), 1e-9)
        ax, ay = dx / dist, dy / dist
        mu = radii[i] / dist
        rx, ry = p[0] - velocities[i, 0], p[1] - velocities[i, 1]
        along = rx * ax + ry * ay
        z[i, 0], z[i, 1] = (centers[i, 0] + radii[i] * ax) - q[0], (centers[i, 1] + radii[i] * ay) - q[1]
        p_hat[i, 0], p_hat[i, 1] = velocities[i, 0] + mu * (rx - along * ax), velocities[i, 1] + mu * (ry - along * ay)
    z[k, 0], z[k, 1], p_hat[k, 0], p_hat[k, 1] = 0.0 - q[0], q[1] - q[1], 0.0, p[1]
    z[k + 1, 0], z[k + 1, 1], p_hat[k + 1, 0], p_hat[k + 1, 1] = width - q[0], q[1] - q[1], 0.0, p[1]
    z[k + 2, 0], z[k + 2, 1], p_hat[k + 2, 0], p_hat[k + 2, 1] = q[0] - q[0], 0.0 - q[1], p[0], 0.0
    z[k + 3, 0], z[k + 3, 1], p_hat[k + 3, 0], p_hat[k + 3, 1] = q[0] - q[0], height - q[1], p[0], 0.0
    d_prime, inside = np.full(k + 4, reach), np.empty(k + 4, dtype=np.bool_)
    for i in range(k + 4):
        dist = np.hypot(z[i, 0], z[i, 1])
        if a_brake > 0:
            closing = max(((p[0] - p_hat[i, 0]) * z[i, 0] + (p[1] - p_hat[i, 1]) * z[i, 1]) / max(dist, 1e-9), 0.0)
            d_prime[i] = d_prime[i] + closing / max(alpha, 1e-9) + closing * closing / (2 * a_brake)
        inside[i] = dist < d_prime[i]
    return z, p_hat, d_prime, inside


def comes_within(points: np.ndarray, centers: np.ndarray, radii: np.ndarray, limit: float,
                 arena: tuple[float, float] | None = None, which: np.ndarray | None = None) -> bool:
    """Whether points (S, 2) come closer than `limit` to the surface of a circle (centres (S, K, 2), one row per
    point; only the circles `which` marks, if given) or, given the arena, to a wall."""
    walls = arena is not None
    w, h = (float(arena[0]), float(arena[1])) if walls else (0.0, 0.0)
    mask = np.ones(len(radii), dtype=bool) if which is None else which
    return bool(_comes_within(floats(points), floats(centers), floats(radii), mask, float(limit), walls, w, h))


@jit
def _comes_within(points, centers, radii, which, limit, walls, width, height):
    for s in range(points.shape[0]):
        x, y = points[s, 0], points[s, 1]
        for k in range(radii.shape[0]):
            if which[k]:
                dx, dy = x - centers[s, k, 0], y - centers[s, k, 1]
                if math.sqrt(dx * dx + dy * dy) - radii[k] < limit:  # np.linalg.norm's sum of squares
                    return True
        if walls and (x < limit or width - x < limit or y < limit or height - y < limit):
            return True
    return False

