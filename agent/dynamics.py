"""The drone model of the paper (eqs. 1-5) and the one conversion between accelerations and setpoints.

State x = [x, y, vx, vy, ax, ay]; input u = [ux, uy], the desired accelerations. The attitude loop and the
radio delay are a first-order lag: d(a)/dt = alpha * (u - a), alpha = 5.5759 1/s for the Crazyflie 2.1.
Linearised at hover, u_x = g * pitch and u_y = -g * roll (eq. 1, angles in radians).

This module is the physics, not the hunting algorithm: the drone model and how the obstacles move (straight
lines bouncing off the walls). The simulator integrates with it and the agent predicts with it, so there is
exactly one copy of each model.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from agent.kernels import floats, jit, matmul

ALPHA = 5.5759  # 1/s, Crazyflie 2.1 attitude + actuation lag (paper, Sec. II-A)
G = 9.81  # m/s^2
DT = 0.1  # s, default control period: the rate agents publish setpoints at
MAX_TILT_DEG = 15.0  # attitude limit; g * 15 deg (linearised) = 2.57 m/s^2 of horizontal acceleration
HEIGHT = 1.0  # m, default flight height held by the onboard z-distance controller

# What the Crazyflie's firmware does on its own (crazyflie-firmware 2026.08; ../notes/crazyflie.md), shared by
# the simulator and the rehearsal's firmware model so both brake and time out like the real drone:
HOVER_VELOCITY_KP = 25.0  # deg per m/s: the velocity PID of its hover setpoint (platform_defaults_cf2.h PID_VEL_X_KP)
HOVER_TILT_LIMIT_DEG = 20.0  # its roll/pitch limit in velocity control (posCtlPid.rLimit, pLimit; the radio sets 15)
WATCHDOG_LEVEL_S = 0.5  # no setpoint for this long: the firmware levels (roll = pitch = 0, height held; supervisor.c)
WATCHDOG_STOP_S = 2.0  # no setpoint for this long: motors off and Locked (a fall from the air)
# How a drone is held (the radio bridge's hover setpoints, their tilt capped at MAX_TILT_DEG; the simulator
# models it): the hover's velocity ramps from the drone's own to zero (`hold_velocity`) at this deceleration:
# above the 70 % of the attitude limit (1.8 m/s^2) that the agents' brake filter keeps in reserve to stop short
# of things, below the limit itself (2.57 m/s^2) so that a drone stopping ahead of another never out-brakes
# what the other can follow (the firmware's plain zero-velocity hover brakes at up to 20 deg, 3.4 m/s^2, and
# followers rear-end it).
HOLD_DECELERATION = 2.0  # m/s^2
HOLD_TAIL_S = 0.35  # s: the last HOLD_DECELERATION * HOLD_TAIL_S m/s of a hold go exponentially (no swing back)


def continuous_model(alpha: float = ALPHA) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of eq. 3."""
    a = np.zeros((6, 6))
    a[0, 2] = a[1, 3] = 1.0
    a[2, 4] = a[3, 5] = 1.0
    a[4, 4] = a[5, 5] = -alpha
    b = np.zeros((6, 2))
    b[4, 0] = b[5, 1] = alpha
    return a, b


@functools.lru_cache(maxsize=32)
def discrete_model(dt: float = DT, alpha: float = ALPHA) -> tuple[np.ndarray, np.ndarray]:
    """(F_x, F_u) of eq. 5: exact zero-order-hold discretisation through the matrix exponential."""
    a, b = continuous_model(alpha)
    m = np.zeros((8, 8))
    m[:6, :6] = a
    m[:6, 6:] = b
    e = expm(m * dt)
    fx, fu = e[:6, :6].copy(), e[:6, 6:].copy()  # contiguous, so a kernel gets them without a copy
    fx.setflags(write=False)
    fu.setflags(write=False)
    return fx, fu


def step(states: np.ndarray, u: np.ndarray, dt: float = DT, alpha: float = ALPHA) -> np.ndarray:
    """Advance states (N, 6) or (6,) under inputs (N, 2) or (2,) held for dt."""
    fx, fu = discrete_model(dt, alpha)
    x, v = np.asarray(states, dtype=np.float64), np.asarray(u, dtype=np.float64)
    out = advance(np.ascontiguousarray(x.reshape(-1, 6)), np.ascontiguousarray(v.reshape(-1, 2)), fx.T, fu.T)
    return out.reshape(x.shape)


@jit
def advance(states, u, fx_t, fu_t):
    """eq. 5 with its matrices given (transposed): x' = F_x x + F_u u for every row of states (N, 6)."""
    return matmul(states, fx_t) + matmul(u, fu_t)


def bounce(positions: np.ndarray, velocities: np.ndarray, radii: np.ndarray, arena: tuple[float, float], dt: float = DT):
    """One step of the obstacles' motion: constant velocity, reflected elastically off the walls (a circle that
    would cross a wall is mirrored back in and its velocity component flips). (M, 2), (M, 2), (M,) -> the same."""
    p, v = np.empty((len(radii), 2)), np.empty((len(radii), 2))
    _bounce(floats(positions), floats(velocities), floats(radii), float(arena[0]), float(arena[1]), float(dt), p, v)
    return p, v


def obstacle_tracks(positions: np.ndarray, velocities: np.ndarray, radii: np.ndarray, arena: tuple[float, float],
                    steps: int, dt: float = DT) -> np.ndarray:
    """Positions (steps + 1, M, 2) at t = 0, dt, ..., steps dt, as `bounce` moves them."""
    out = np.empty((steps + 1, len(radii), 2))
    _tracks(floats(positions), floats(velocities), floats(radii), float(arena[0]), float(arena[1]), float(dt), out)
    return out


@jit
def _bounce(p0, v0, radii, width, height, dt, p, v):
    """`bounce` into p, v: per coordinate x = x0 + dt v0; inside out of the low wall, mirrored at r; out of the
    high one (tested before the first mirror), mirrored at size - r; the velocity flips if it points out."""
    for i in range(radii.shape[0]):
        r = radii[i]
        for d in range(2):
            size = width if d == 0 else height
            x = p0[i, d] + dt * v0[i, d]
            low, high = x - r < 0, x + r > size
            if low:
                x = 2 * r - x
            if high:
                x = 2 * (size - r) - x
            p[i, d] = x
            w = v0[i, d]
            v[i, d] = -w if (low and w < 0) or (high and w > 0) else w


@jit
def _tracks(p0, v0, radii, width, height, dt, out):
    out[0] = p0
    v, v_next = v0.copy(), np.empty_like(v0)
    for k in range(out.shape[0] - 1):
        _bounce(out[k], v, radii, width, height, dt, out[k + 1], v_next)
        v, v_next = v_next, v


def max_acceleration(max_tilt_deg: float = MAX_TILT_DEG, g: float = G) -> float:
    return g * math.radians(max_tilt_deg)


@dataclass(frozen=True)
class Drone:
    """What the controller assumes the drone can do: its lag, the control period, the attitude limit as an
    acceleration and the speed limit (`agent.params.Params.drone` builds it from the tunable numbers)."""

    alpha: float = ALPHA  # 1/s
    dt: float = DT  # s
    a_max: float = max_acceleration()  # m/s^2
    v_max: float = 1.5  # m/s


def hover_input(velocity: np.ndarray, setpoint: np.ndarray | float = 0.0, limit_deg=HOVER_TILT_LIMIT_DEG) -> np.ndarray:
    """The desired acceleration (..., 2) of the firmware's hover setpoint: per body axis, tilt =
    HOVER_VELOCITY_KP * (setpoint - velocity) capped at `limit_deg` (pitch limit for x, roll limit for y),
    through eq. 1. Velocities (..., 2) in the body frame (the world frame at yaw 0); the ki = 1 of the
    firmware's PID is left out."""
    error = np.asarray(setpoint, dtype=float) - np.asarray(velocity, dtype=float)
    limit = np.asarray(limit_deg, dtype=float)
    return G * np.radians(np.clip(HOVER_VELOCITY_KP * error, -limit, limit))


def hold_velocity(start: np.ndarray, t, deceleration: float = HOLD_DECELERATION, tail: float = HOLD_TAIL_S) -> np.ndarray:
    """The hover setpoint's velocity (..., 2) t s into a hold begun at velocity `start`: the drone is to slow at
    `deceleration`, its last `deceleration * tail` m/s going exponentially (time constant `tail`), so it comes
    to rest without swinging back. The firmware's velocity PID has no feedforward and lags a falling setpoint
    by (its rate of fall) / (g kp): the setpoint leads by that much."""
    start = np.asarray(start, dtype=float)
    t = np.asarray(t, dtype=float)[..., None]
    speed = np.linalg.norm(start, axis=-1, keepdims=True)
    knee = deceleration * tail
    t_knee = np.maximum(0.0, (speed - knee) / deceleration)
    tail_speed = np.minimum(speed, knee) * np.exp(-np.maximum(t - t_knee, 0.0) / tail)
    ramp = t < t_knee
    ref = np.where(ramp, speed - deceleration * t, tail_speed)
    fall = np.where(ramp, deceleration, tail_speed / tail)
    lead = np.maximum(0.0, ref - fall / (G * math.radians(HOVER_VELOCITY_KP)))
    return start * lead / np.maximum(speed, 1e-9)


def clamp_tilt(roll_deg: float, pitch_deg: float, max_tilt_deg: float = MAX_TILT_DEG) -> tuple[float, float, bool]:
    """(roll, pitch) scaled down, direction kept, so the drone's combined tilt hypot(roll, pitch) is at most
    max_tilt_deg; (roll, pitch, clamped). The attitude limit is a disc, as the controller's a_max is. An angle a
    rounding beyond the limit (a_max along an axis is 15.000000000000002 deg) is the limit."""
    roll = min(max(roll_deg, -max_tilt_deg), max_tilt_deg)
    pitch = min(max(pitch_deg, -max_tilt_deg), max_tilt_deg)
    tilt = math.hypot(roll_deg, pitch_deg)
    if tilt <= max_tilt_deg * (1.0 + 1e-12):
        return roll, pitch, (roll, pitch) != (roll_deg, pitch_deg)
    scale = max_tilt_deg / tilt
    return roll_deg * scale, pitch_deg * scale, True


def acceleration_to_setpoint(
    u: np.ndarray, yaw_deg: float = 0.0, max_tilt_deg: float = MAX_TILT_DEG, g: float = G
) -> tuple[float, float, bool]:
    """World-frame desired acceleration -> (roll_deg, pitch_deg, clamped).

    The acceleration is rotated into the body frame by the yaw (the paper's remark after eq. 5), then eq. 1
    is inverted: pitch = u_x / g, roll = -u_y / g. The combined tilt is clamped to max_tilt_deg (`clamp_tilt`).
    """
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    ux_body = c * float(u[0]) + s * float(u[1])
    uy_body = -s * float(u[0]) + c * float(u[1])
    roll, pitch, clamped = clamp_tilt(-math.degrees(uy_body / g), math.degrees(ux_body / g), max_tilt_deg)
    return roll + 0.0, pitch + 0.0, clamped


def setpoint_to_acceleration(roll_deg: float, pitch_deg: float, yaw_deg: float = 0.0, g: float = G) -> np.ndarray:
    """(roll_deg, pitch_deg) -> world-frame desired acceleration; the exact inverse of the above."""
    ux_body = g * math.radians(pitch_deg)
    uy_body = -g * math.radians(roll_deg)
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    return np.array([c * ux_body - s * uy_body, s * ux_body + c * uy_body])
