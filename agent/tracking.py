"""Tracking a planned path: by default the finite-horizon LQR over the plan's cells (`horizon_input`), or the
paper's way (Sec. III-D, `tracker = "spline"`): a cubic spline through the waypoints, tracked by LQR.

The horizon tracker asks, of the lagged drone model, for the inputs that follow the cells (joined by straight
lines at their layer times) best over the whole window, and flies the first. The cells are 0.25 m a layer
(1.25 m/s): a drone at rest cannot follow them, and the spline's derivatives at t = 0, infeasible, are what the
LQR is fed; the horizon tracker's first input is the start of a feasible best fit instead. Held out, it
captures sooner and more often (docs/results.md, docs/gains.md).

The spline passes through the centres of the planned cells at their layer times, starting with the agent's
own cell; its derivatives give the reference position, velocity and acceleration, the jerk feeds forward
through the lag, and the LQR corrects the agent towards the path: u = a_ref + j_ref / alpha + K (x - x_ref).
The plan is redone every control tick, so only the start of the spline is ever flown; anchoring it to the
cell rather than to the agent keeps the position feedback alive, so tracking errors do not accumulate.

The spline starts at the agent's velocity (`spline_start`, docs/gains.md): through cells whose path steps
once and then waits, a not-a-knot start overshoots (reference velocity 2 m/s, then a hard stop), and its
feed-forward pushes an agent at rest away from its path.

The spline is scipy's `CubicSpline(times, waypoints, bc_type=((1, v0), "not-a-knot"))` (or "not-a-knot" at both
ends) evaluated by scipy's `PPoly`, done in a compiled kernel with scipy's operations in scipy's order (the
tridiagonal solve is LAPACK's dgtsv, transcribed), so it gives scipy's numbers to the bit, but for exactly three
waypoints not-a-knot at both ends (tests/test_kernels.py).
"""

from __future__ import annotations

import numpy as np

from agent.kernels import jit
from agent.lqr import TrackingWeights, horizon_tracking_gain


def spline_reference(waypoints: np.ndarray, dt_layer: float, t: float,
                     start_velocity: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Reference [x, y, vx, vy, ax, ay] and jerk (2,) at time t on the cubic spline through `waypoints` (L, 2),
    L >= 2, the planned cell centres at layers 0..L-1 (layer 0: the agent's own cell). Not-a-knot at both ends,
    or, given `start_velocity` (2,), clamped to it at the start (scipy's bc_type ((1, v0), "not-a-knot"))."""
    pts = np.ascontiguousarray(waypoints, dtype=np.float64)
    if pts.ndim != 2 or len(pts) < 2:
        raise ValueError(f"a spline needs at least two waypoints (L, 2), got shape {pts.shape}")
    clamped = start_velocity is not None
    v0 = np.ascontiguousarray(start_velocity if clamped else np.zeros(pts.shape[1]), dtype=np.float64)
    d = _spline_derivatives(pts, float(dt_layer), float(t), v0, clamped)
    return np.concatenate([d[0], d[1], d[2]]), d[3]


@jit
def _spline_derivatives(y, dt, t, v0, clamped):
    """Rows: the spline's value and its first three derivatives at t."""
    n = y.shape[0]
    x = np.empty(n)
    for i in range(n):
        x[i] = dt * i
    dx = x[1:] - x[:-1]
    slope = np.empty((n - 1, y.shape[1]))
    for i in range(n - 1):
        slope[i] = (y[i + 1] - y[i]) / dx[i]
    if n == 2:
        s = _line_slopes(slope, v0 if clamped else slope[0])
    elif n == 3 and not clamped:
        s = _parabola_slopes(dx, slope)
    else:
        s = _banded_slopes(x, dx, slope, v0, clamped)
    i = _interval(x, t)
    h = (s[i] + s[i + 1] - 2 * slope[i]) / dx[i]
    c = np.empty((4, y.shape[1]))  # PPoly's coefficients of segment i, highest power first
    c[0] = h / dx[i]
    c[1] = (slope[i] - s[i]) / dx[i] - h
    c[2] = s[i]
    c[3] = y[i]
    out = np.empty((4, y.shape[1]))
    for nu in range(4):
        for col in range(y.shape[1]):
            out[nu, col] = _poly_derivative(c[:, col], t - x[i], nu)
    return out


@jit
def _banded_slopes(x, dx, slope, v0, clamped):
    """The slopes at the knots: scipy's banded system for a not-a-knot end, the start not-a-knot too or clamped
    to v0, solved as LAPACK's dgtsv does."""
    n = x.shape[0]
    diag, upper, lower = np.empty(n), np.empty(n - 1), np.empty(n - 1)
    b = np.empty((n, slope.shape[1]))
    for i in range(1, n - 1):
        diag[i] = 2 * (dx[i - 1] + dx[i])
        upper[i] = dx[i - 1]
        lower[i - 1] = dx[i]
        b[i] = 3 * (dx[i] * slope[i - 1] + dx[i - 1] * slope[i])
    if clamped:
        diag[0], upper[0] = 1.0, 0.0
        b[0] = v0
    else:
        diag[0], upper[0] = dx[1], x[2] - x[0]
        d = x[2] - x[0]
        b[0] = ((dx[0] + 2 * d) * dx[1] * slope[0] + (dx[0] * dx[0]) * slope[1]) / d
    diag[n - 1], lower[n - 2] = dx[n - 3], x[n - 1] - x[n - 3]
    d = x[n - 1] - x[n - 3]
    b[n - 1] = ((dx[n - 2] * dx[n - 2]) * slope[n - 3] + (2 * d + dx[n - 2]) * dx[n - 3] * slope[n - 2]) / d
    _tridiagonal_solve(lower, diag, upper, b)
    return b


@jit
def _line_slopes(slope, start):
    """Two waypoints: scipy turns not-a-knot into a first-derivative condition at both ends (a straight line
    when the start slope is the chord's too)."""
    n = 2
    diag, upper, lower = np.ones(n), np.zeros(n - 1), np.zeros(n - 1)
    b = np.empty((n, slope.shape[1]))
    b[0], b[1] = start, slope[0]
    _tridiagonal_solve(lower, diag, upper, b)
    return b


@jit
def _parabola_slopes(dx, slope):
    """Three waypoints: the parabola through them (scipy solves this 3 x 3 system by LU; so do we, so here the
    bits may differ from scipy's in the last place)."""
    a = np.zeros((3, 3))
    a[0, 0] = a[0, 1] = 1.0
    a[1, 0], a[1, 1], a[1, 2] = dx[1], 2 * (dx[0] + dx[1]), dx[0]
    a[2, 1] = a[2, 2] = 1.0
    b = np.empty((3, slope.shape[1]))
    b[0] = 2 * slope[0]
    b[1] = 3 * (dx[0] * slope[1] + dx[1] * slope[0])
    b[2] = 2 * slope[1]
    for k in range(3):  # Gaussian elimination with partial pivoting
        p = k
        for r in range(k + 1, 3):
            if abs(a[r, k]) > abs(a[p, k]):
                p = r
        for col in range(3):
            a[k, col], a[p, col] = a[p, col], a[k, col]
        for col in range(b.shape[1]):
            b[k, col], b[p, col] = b[p, col], b[k, col]
        for r in range(k + 1, 3):
            f = a[r, k] / a[k, k]
            a[r, k:] -= f * a[k, k:]
            b[r] -= f * b[k]
    for k in range(2, -1, -1):
        for r in range(k + 1, 3):
            b[k] -= a[k, r] * b[r]
        b[k] /= a[k, k]
    return b


@jit
def _tridiagonal_solve(dl, d, du, b):
    """LAPACK's dgtsv (Gaussian elimination with partial pivoting), in place: b becomes the solution."""
    n, nrhs = b.shape
    for i in range(n - 1):
        if abs(d[i]) >= abs(dl[i]):  # no row interchange
            fact = dl[i] / d[i]
            d[i + 1] = d[i + 1] - fact * du[i]
            for j in range(nrhs):
                b[i + 1, j] = b[i + 1, j] - fact * b[i, j]
            dl[i] = 0.0
        else:  # interchange rows i and i + 1
            fact = d[i] / dl[i]
            d[i] = dl[i]
            temp = d[i + 1]
            d[i + 1] = du[i] - fact * temp
            if i < n - 2:
                dl[i] = du[i + 1]
                du[i + 1] = -fact * dl[i]
            du[i] = temp
            for j in range(nrhs):
                temp = b[i, j]
                b[i, j] = b[i + 1, j]
                b[i + 1, j] = temp - fact * b[i + 1, j]
    for j in range(nrhs):
        b[n - 1, j] = b[n - 1, j] / d[n - 1]
        if n > 1:
            b[n - 2, j] = (b[n - 2, j] - du[n - 2] * b[n - 1, j]) / d[n - 2]
        for i in range(n - 3, -1, -1):
            b[i, j] = (b[i, j] - du[i] * b[i + 1, j] - dl[i] * b[i + 2, j]) / d[i]


@jit
def _interval(x, t):
    """PPoly's segment for t: x[i] <= t < x[i + 1], the last one at the end, the end ones beyond."""
    n = x.shape[0]
    if t < x[0]:
        return 0
    if t >= x[n - 1]:
        return n - 2
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if t < x[mid]:
            hi = mid
        else:
            lo = mid
    return lo


@jit
def _poly_derivative(c, s, nu):
    """PPoly's evaluation of the nu-th derivative of sum_k c[3 - k] s^k (scipy's evaluate_poly1)."""
    res, z = 0.0, 1.0
    for kp in range(4):
        if kp < nu:
            continue
        prefactor = 1.0
        for k in range(kp, kp - nu, -1):
            prefactor *= k
        res = res + c[3 - kp] * z * prefactor
        if kp < 3:
            z *= s
    return res


def tracking_input(state: np.ndarray, ref: np.ndarray, jerk: np.ndarray, gain: np.ndarray, alpha: float) -> np.ndarray:
    return ref[4:6] + jerk / alpha + gain @ (state - ref)


def horizon_input(state: np.ndarray, cells: np.ndarray, dt: float, dt_layer: float, alpha: float,
                  weights: TrackingWeights = TrackingWeights(), flown: int = 0) -> np.ndarray:
    """The horizon tracker's input (2,) for `state` (6,) and the planned cell centres `cells` (L, 2), L >= 2,
    at layers 0..L-1 (layer 0: the agent's own cell when planned), `flown` control periods after the plan."""
    pts = np.asarray(cells, dtype=np.float64)
    if pts.ndim != 2 or len(pts) < 2:
        raise ValueError(f"a plan to track needs at least two cells (L, 2), got shape {pts.shape}")
    h, k = horizon_tracking_gain(len(pts), int(round(dt_layer / dt)), weights, dt, alpha, int(flown))
    return np.array([h @ pts[:, 0] - k @ state[0::2], h @ pts[:, 1] - k @ state[1::2]])


def hold_at_first_reversal(cells: np.ndarray) -> np.ndarray:
    """The plan up to its first move that turns back on the move before it (waits between them aside: a step
    aside to give way, then on), the cell there held to the end. That step is what the plan asks for now, and
    a fit of the whole plan, which soon goes the other way, does not take it."""
    last = None
    for k in range(1, len(cells)):
        step = cells[k] - cells[k - 1]
        if not step.any():
            continue
        if last is not None and step @ last < 0:
            out = np.array(cells, copy=True)
            out[k:] = cells[k - 1]
            return out
        last = step
    return cells
