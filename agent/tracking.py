"""Tracking a planned path (Sec. III-D): a cubic spline through the waypoints, tracked by LQR.

The spline starts at the agent's actual position with its actual velocity (a clamped end) and passes through
the centres of the planned cells at their layer times; its first three derivatives give the reference
position, velocity and acceleration, and the jerk feeds forward through the lag: u = a_ref + j_ref / alpha +
K (x - x_ref). The plan is redone every control tick, so only the start of the spline is ever flown.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline


def spline_reference(start_state: np.ndarray, waypoints: np.ndarray, dt_layer: float, t: float) -> np.ndarray:
    """Reference [x, y, vx, vy, ax, ay] and jerk (2,) at time t after the start. `waypoints` (L, 2) are the
    positions at layers 0..L-1; layer 0 is replaced by the agent's position."""
    pts = np.array(waypoints, dtype=float)
    pts[0] = start_state[0:2]
    times = dt_layer * np.arange(len(pts))
    spline = CubicSpline(times, pts, axis=0, bc_type=((1, start_state[2:4]), (2, np.zeros(2))))
    ref = np.concatenate([spline(t), spline(t, 1), spline(t, 2)])
    return ref, spline(t, 3)


def tracking_input(state: np.ndarray, ref: np.ndarray, jerk: np.ndarray, gain: np.ndarray, alpha: float) -> np.ndarray:
    return ref[4:6] + jerk / alpha + gain @ (state - ref)
