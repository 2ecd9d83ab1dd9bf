"""Tracking a planned path (Sec. III-D): a cubic spline through the waypoints, tracked by LQR.

The spline passes through the centres of the planned cells at their layer times, starting with the agent's
own cell; its derivatives give the reference position, velocity and acceleration, the jerk feeds forward
through the lag, and the LQR corrects the agent towards the path: u = a_ref + j_ref / alpha + K (x - x_ref).
The plan is redone every control tick, so only the start of the spline is ever flown; anchoring it to the
cell rather than to the agent keeps the position feedback alive, so tracking errors do not accumulate.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline


def spline_reference(waypoints: np.ndarray, dt_layer: float, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Reference [x, y, vx, vy, ax, ay] and jerk (2,) at time t on the (not-a-knot) cubic spline through
    `waypoints` (L, 2), the planned cell centres at layers 0..L-1 (layer 0: the agent's own cell)."""
    pts = np.asarray(waypoints, dtype=float)
    times = dt_layer * np.arange(len(pts))
    spline = CubicSpline(times, pts, axis=0, bc_type="not-a-knot")
    ref = np.concatenate([spline(t), spline(t, 1), spline(t, 2)])
    return ref, spline(t, 3)


def tracking_input(state: np.ndarray, ref: np.ndarray, jerk: np.ndarray, gain: np.ndarray, alpha: float) -> np.ndarray:
    return ref[4:6] + jerk / alpha + gain @ (state - ref)
