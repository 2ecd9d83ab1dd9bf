"""The paper's emergency collision avoidance (Sec. III-C, eq. 30, Olfati-Saber's beta term). The last word on
every input is the safety layer's (agent/safety.py).

Beta: every obstacle, every other agent and every arena wall near agent i is replaced by a virtual agent
(q_hat, p_hat) on its boundary (Olfati-Saber 2006, Sec. VII); the repulsive potential phi_beta pushes agent i
away from it and the b-weighted velocity term damps the approach. Only the beta term of the flocking algorithm
is used: alignment is unnecessary and target seeking is the encirclement's job.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np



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


def virtual_agents(
    q: np.ndarray,
    p: np.ndarray,
    centers: np.ndarray,
    radii: np.ndarray,
    velocities: np.ndarray,
    arena: tuple[float, float],
) -> tuple[np.ndarray, np.ndarray]:
    """(q_hat, p_hat) for one agent at (q, p): one per circle (obstacles and other agents, moving at
    `velocities`), then four for the walls x = 0, x = W, y = 0, y = H.

    Circle k: mu = R_k / |q - y_k|, a_k = (q - y_k) / |q - y_k|, P = I - a a^T;
    q_hat = mu q + (1 - mu) y_k, p_hat = v_k + mu P (p - v_k) (the obstacle's own motion added).
    Wall with normal a through y_k: q_hat = P q + (I - P) y_k, p_hat = P p.
    """
    d = q[None, :] - centers
    dist = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
    a = d / dist[:, None]
    mu = (radii / dist)[:, None]
    q_hat_c = centers + radii[:, None] * a
    rel = p[None, :] - velocities
    rel_tangent = rel - np.sum(rel * a, axis=1, keepdims=True) * a
    p_hat_c = velocities + mu * rel_tangent
    w, h = arena
    q_hat_w = np.array([[0.0, q[1]], [w, q[1]], [q[0], 0.0], [q[0], h]])
    p_hat_w = np.array([[0.0, p[1]], [0.0, p[1]], [p[0], 0.0], [p[0], 0.0]])
    return np.vstack([q_hat_c, q_hat_w]), np.vstack([p_hat_c, p_hat_w])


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
    q_hat, p_hat = virtual_agents(q, p, near.centers, near.radii, near.velocities, near.arena)
    z = q_hat - q[None, :]
    dist = np.hypot(z[:, 0], z[:, 1])
    d_prime = np.full(len(z), near.radius + params.gap)
    if a_brake > 0:
        closing = np.maximum(np.einsum("ij,ij->i", p[None, :] - p_hat, z) / np.maximum(dist, 1e-9), 0.0)
        d_prime = d_prime + closing / max(alpha, 1e-9) + closing**2 / (2 * a_brake)
    inside = dist < d_prime
    if not inside.any():
        return np.zeros(2), False
    z, p_hat = z[inside], p_hat[inside]
    d_beta = sigma_norm(d_prime[inside, None], params.eps)
    zs = sigma_norm(z, params.eps)
    force = params.c1 * phi_beta(zs, d_beta, params.h)[:, None] * sigma_grad(z, params.eps)
    b = bump(zs / d_beta, params.h)[:, None]
    damping = params.c2 * b * (p_hat - p[None, :])
    return np.sum(force + damping, axis=0), True


def surface_distances(q: np.ndarray, centers: np.ndarray, radii: np.ndarray, arena: tuple[float, float]) -> np.ndarray:
    """Distances from points q (S, 2) to the surface of each circle (centres (S, K, 2) or (K, 2)) and to each
    wall: (S, K + 4)."""
    d = np.linalg.norm(q[..., None, :] - centers, axis=-1) - radii
    w, h = arena
    walls = np.stack([q[..., 0], w - q[..., 0], q[..., 1], h - q[..., 1]], axis=-1)
    return np.concatenate([d, walls], axis=-1)
