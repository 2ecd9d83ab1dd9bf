"""Input limits shared by every mode of Algorithm 3: the speed limit and the attitude limit."""

from __future__ import annotations

import math

import numpy as np

from agent.dynamics import Drone
from agent.kernels import floats, jit

SPEED_GAIN = 2.0  # 1/s: how hard the speed limit pulls back; with the lag alpha it is well damped (zeta ~ 0.8)


def clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    """Scale rows of v (..., 2) down to at most `limit` in norm."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v * np.minimum(1.0, limit / np.maximum(n, 1e-12))


def limit_input(u: np.ndarray, states: np.ndarray, v_max: float, a_max: float) -> np.ndarray:
    """Cap the component of u (N, 2) along each agent's velocity at SPEED_GAIN (v_max - |v|), so no agent
    speeds up past v_max (braking is never cut), then cap |u| at a_max (the attitude limit)."""
    return limit_input_kernel(floats(u), floats(states), float(v_max), float(a_max))


@jit
def limit_input_kernel(u, states, v_max, a_max):
    """`limit_input` inside other kernels."""
    out = np.empty((u.shape[0], 2))
    for i in range(u.shape[0]):
        vx, vy = states[i, 2], states[i, 3]
        speed = math.hypot(vx, vy)
        hx, hy = vx / max(speed, 1e-9), vy / max(speed, 1e-9)
        along = u[i, 0] * hx + u[i, 1] * hy
        cap = SPEED_GAIN * (v_max - speed)
        excess = max(along - cap, 0.0) if speed > 1e-9 else 0.0
        ox, oy = u[i, 0] - excess * hx, u[i, 1] - excess * hy
        scale = min(1.0, a_max / max(math.hypot(ox, oy), 1e-12))
        out[i, 0], out[i, 1] = ox * scale, oy * scale
    return out


def limit_one(u: np.ndarray, state: np.ndarray, drone: Drone) -> np.ndarray:
    """`limit_input` for one agent: u (2,), state (6,)."""
    return limit_input(u[None], state[None], drone.v_max, drone.a_max)[0]
