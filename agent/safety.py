"""The safety layer: the last word on every input an MPC agent sends, in every mode and every clock. What it
guarantees, and under which assumptions, is written in docs/safety.md; tests/test_safety.py pins each claim.

The backup is braking: u_b(x) = -k v (k = `brake_gain`), velocity damping through the attitude lag. It is
linear, it never asks for more than the attitude limit from any speed the layer allows (`SPEED_CAP`), and it
brings the drone to rest. An input u is admissible when, after flying u for one control period and braking with u_b
from then on, the drone stays `safety_gap` clear of
  - every wall and every static obstacle, until it is at rest (then forever),
  - every other agent that brakes the same way (each agent takes its `pair_share` of what a pair needs),
and (soft: when nothing admissible meets them, as little violation as possible) stays clear of every moving
obstacle, predicted at constant velocity bouncing off the walls, over `safety_horizon` seconds; where the QP's
one input cannot get out of a moving obstacle's way, longer escape maneuvers are searched (`escapes`), then a
planned sequence of inputs (`evasion`).

The drone model is linear and so is the backup, so the braking trajectory is affine in u: position at sample s
is B_s + m_s (u - u_b) with B_s the trajectory of braking from now (u = u_b). "Outside a circle" is replaced by
the tangent half-plane at B_s, which lies outside the circle, so every requirement becomes a linear constraint
on u and the nearest input to the nominal one is a small QP (`daqp`: `solve_qp`). Braking on (u = u_b) continues the
braking trajectory that was checked one tick earlier, so it meets every hard constraint again: the QP is never
infeasible while the assumptions hold, and where they do not (an agent already too close), a hard constraint
asks only that the gap not shrink below what braking gives. A QP the solver still refuses is answered by u_b.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import daqp

from agent.dynamics import Drone, discrete_model, obstacle_tracks
from agent.kernels import floats, inline, jit, matvec

POLYGON_SIDES = 16  # the attitude-limit disc as the inscribed polygon: every vertex on the circle
SPEED_CAP = 1.75  # m/s, kept by the layer whatever the nominal input: braking from it needs k v < the attitude limit
TOLERANCE = 1e-9
MET = 1e-3  # m: a moving obstacle's clearance missed by less than this counts as met
CROSS_AHEAD = 0.5  # m: an agent crosses an obstacle's way to its other side only with this much room ahead of it
SWITCH = 0.5  # a threatening obstacle is avoided another way when that at least halves the violation
SWEEP_SPEED = 0.05  # m/s: an obstacle closing in faster than this (and faster than the agent) is stepped aside from
ESCAPE_DIRECTIONS = 16
ESCAPE_TILTS = (0.95, 0.5)  # shares of the attitude limit an escape maneuver holds
ESCAPE_HOLDS = (2, 4, 7, 10, 15, 20)  # periods an escape maneuver holds its input before braking
ESCAPE_GAIN = 0.01  # m: an escape maneuver replaces the QP's answer only if it keeps this much more clearance
SOFT_CAP = 0.95  # a moving-obstacle row never asks for more than this share of the attitude limit along its normal
ESCAPING = "escaping"  # the key under which an agent's `modes` keeps the escape input it flew last tick
EVADING = "evading"  # the key under which it keeps the evasion plan it flew last tick
EVASION_SEGMENTS = 6  # an evasion plan: this many inputs, each held EVASION_HOLD periods, then braking
EVASION_HOLD = 3
EVASION_TARGET = 0.1  # m beyond `safety_gap`: the clearance an evasion plan asks of every sample
EVASION_ROUNDS = 3  # linearisations of one evasion plan (sequential convex programming)
EVASION_REACH = 1.0  # m: things farther than this beyond their clearance from a plan's trajectory are left out
EVASION_TILT = 0.9  # share of the attitude limit the full-tilt starting plans of an evasion hold
EVASION_WEIGHT = 1e-6  # cost of a unit input change (m/s^2)^2 against a metre of clearance short, squared


@dataclass(frozen=True)
class SafetyParams:
    safety_gap: float = 0.05  # m, surface gap kept at every sample of every braking trajectory
    brake_gain: float = 1.4  # 1/s: the backup u = -k v; about alpha / 4, critically damped with the lag
    safety_horizon: float = 3.0  # s: braking trajectories and moving obstacles are checked this far ahead
    pair_share: float = 0.5  # of a pair's requirement each agent takes on (the other takes the rest)
    moving_weight: float = 1e4  # cost of a unit violation of a moving-obstacle constraint, against 1 per (m/s^2)^2
    moving_horizon: float = 3.0  # s: how far ahead a moving obstacle's soft rows look (escapes and evasion: safety_horizon)
    evasion_starts: int = 8  # an evasion plan is also sought from full tilt in this many directions


@functools.lru_cache(maxsize=16)
def braking_rows(dt: float, alpha: float, gain: float, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """(R, m) for one axis: position at sample s of the braking trajectory is R[s] . [p, v, a] of now when
    braking starts now, and grows by m[s] per unit of input held for the first period instead of braking.
    Samples s = 0 .. steps - 1 are at t = (s + 1) dt; sample `steps` is the rest position."""
    fx, fu = discrete_model(dt, alpha)
    axis = [0, 2, 4]
    f, g = fx[np.ix_(axis, axis)], fu[axis, 0]
    a = f - np.outer(g, [0.0, gain, 0.0])
    rows, m = [], []
    power = np.eye(3)
    for _ in range(steps):
        rows.append(power[0] @ a)
        m.append(power[0] @ g)
        power = power @ a
    rest = np.linalg.matrix_power(a, 4000)[0]  # the position row of the limit (the braking converges)
    rows.append(rest @ a)
    m.append(rest @ g)
    r, w = np.array(rows), np.array(m)
    r.setflags(write=False)
    w.setflags(write=False)
    return r, w


@functools.lru_cache(maxsize=16)
def maneuver_rows(dt: float, alpha: float, gain: float, steps: int, holds: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(R, M) for one axis: holding input u for h = holds[i] periods from now and braking after, the position at
    sample s (t = (s + 1) dt) is R[i, s] . [p, v, a] + M[i, s] u."""
    fx, fu = discrete_model(dt, alpha)
    axis = [0, 2, 4]
    f, g = fx[np.ix_(axis, axis)], fu[axis, 0]
    brake = f - np.outer(g, [0.0, gain, 0.0])
    r = np.zeros((len(holds), steps, 3))
    m = np.zeros((len(holds), steps))
    for i, hold in enumerate(holds):
        x, xu = np.eye(3), np.zeros(3)  # state = x @ state0 + xu * u
        for s in range(steps):
            x, xu = (f @ x, f @ xu + g) if s < hold else (brake @ x, brake @ xu)
            r[i, s], m[i, s] = x[0], xu[0]
    r.setflags(write=False)
    m.setflags(write=False)
    return r, m


def solve_qp(g: np.ndarray, a: np.ndarray, c: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """argmin 1/2 x'Gx - a'x subject to C x >= b (rows of C), by DAQP's dual active set to its primal
    tolerance of 1e-12; None if the solver finds no optimum (infeasible rows, which happen only if the layer's
    assumptions are broken and rounding bites, or a cycling the solver gives up on) or answers anything not
    finite (DAQP can, with an exit flag of 1, when a warm start marks a row active at an infinite bound)."""
    x, _, flag, _ = daqp.solve(g, -a, c, np.full(len(b), np.inf), b, primal_tol=1e-12)
    return x if flag == 1 and np.isfinite(x).all() else None


@functools.lru_cache(maxsize=4)
def input_polygon(sides: int = POLYGON_SIDES) -> tuple[np.ndarray, float]:
    """Outward normals (sides, 2) of the polygon inscribed in the unit disc, and its inner radius."""
    ang = 2 * np.pi * (np.arange(sides) + 0.5) / sides
    return np.stack([np.cos(ang), np.sin(ang)], axis=1), math.cos(math.pi / sides)


class SafetyScene:
    """What every agent's safety layer needs from one world state, computed once per tick: each agent's braking
    trajectory, the static obstacles, the moving obstacles' predicted tracks."""

    def __init__(self, agent_states: np.ndarray, agent_radii: np.ndarray, obstacle_positions: np.ndarray,
                 obstacle_velocities: np.ndarray, obstacle_radii: np.ndarray, arena: tuple[float, float],
                 params: SafetyParams, drone: Drone, tracks: np.ndarray | None = None) -> None:
        """`tracks` (steps + 1, M, 2): every obstacle's predicted centres each period from now, if already known."""
        self.params, self.drone, self.arena = params, drone, arena
        steps = max(int(round(params.safety_horizon / drone.dt)), 1)
        rows, self.m = braking_rows(drone.dt, drone.alpha, params.brake_gain, steps)
        axes = agent_states.reshape(-1, 3, 2)  # (N, [p, v, a], [x, y])
        self.axes = axes
        self.base = _combined(rows, floats(axes))  # (N, steps + 1, 2)
        fx, fu = discrete_model(drone.dt, drone.alpha)
        self.v_next, self.g_v = _combined(fx[2:3, [0, 2, 4]], floats(axes))[:, 0], fu[2, 0]  # next velocity at u = 0, and per unit u
        self.u_brake = -params.brake_gain * agent_states[:, 2:4]
        self.radii = agent_radii
        moving = np.hypot(obstacle_velocities[:, 0], obstacle_velocities[:, 1]) > 0 if len(obstacle_radii) else np.zeros(0, bool)
        self.static_centers, self.static_radii = obstacle_positions[~moving], obstacle_radii[~moving]
        self.moving_radii = obstacle_radii[moving]
        self.moving_index = np.flatnonzero(moving)  # each moving obstacle's index in the world state
        if tracks is None:
            tracks = obstacle_tracks(obstacle_positions, obstacle_velocities, obstacle_radii, arena, steps, drone.dt)
        self.moving_tracks = np.ascontiguousarray(tracks[1 : steps + 1, moving])  # (steps, Mm, 2) at the samples' times


@jit
def _combined(rows, axes):
    """out[n, s] = rows[s] . axes[n] (rows (S, 3), axes (N, 3, 2)), summed in order as np.einsum does."""
    out = np.empty((axes.shape[0], rows.shape[0], 2))
    for n in range(axes.shape[0]):
        for s in range(rows.shape[0]):
            for d in range(2):
                out[n, s, d] = rows[s, 0] * axes[n, 0, d] + rows[s, 1] * axes[n, 1, d] + rows[s, 2] * axes[n, 2, d]
    return out


@dataclass
class Constraints:
    """a . u >= b, rows normalised (|a| = 1: b is in m/s^2). For moving obstacles `b` is what the row asks, capped
    at what an input can give (`SOFT_CAP`), and `scale` turns a row's shortfall into metres at its sample, so
    `miss` says how close the braking trajectory still comes."""

    a: np.ndarray
    b: np.ndarray
    scale: np.ndarray | None = None
    asked: np.ndarray | None = None  # b before the cap

    @staticmethod
    def empty() -> "Constraints":
        return Constraints(np.zeros((0, 2)), np.zeros(0))

    @staticmethod
    def joined(parts: list["Constraints"]) -> "Constraints":
        """All the rows of `parts`, in their order."""
        if not parts:
            return Constraints.empty()
        return Constraints(np.concatenate([c.a for c in parts]), np.concatenate([c.b for c in parts]))

    def miss(self, u: np.ndarray) -> float:
        """Metres by which input u leaves some sample short of the clearance asked (0 if none)."""
        return float(np.max(self.scale * (self.asked - self.a @ u), initial=0.0))


def hard_constraints(scene: SafetyScene, row: int) -> Constraints:
    """Walls, static obstacles and the other agents, for agent `row`: every sample of the braking trajectory
    outside each of them, by the tangent half-plane at it, n . u >= n . u_b + share (need - |B_s - other|) / m_s
    (this agent taking `pair_share` of what a pair of agents needs); then the speed envelope; then the walls,
    exactly linear. Only rows some admissible input could violate are kept; a row already violated when braking
    asks only to get no closer (its b is at most n . u_b)."""
    p, d = scene.params, scene.drone
    normals, inner = input_polygon()
    a, b = _hard_rows(scene.base, scene.m, scene.u_brake, scene.radii, row, scene.static_centers, scene.static_radii,
                      scene.v_next, float(scene.g_v), normals, inner, d.a_max, p.safety_gap, p.pair_share, SPEED_CAP,
                      float(scene.arena[0]), float(scene.arena[1]))
    return Constraints(a, b)


@jit
def _hard_rows(base, m, u_brake, radii, row, static_centers, static_radii, v_next, g_v, normals, inner, a_max, gap,
               share, cap, width, height):
    samples = m.shape[0]
    own, ub, r = base[row], u_brake[row], radii[row]
    reach = a_max + np.hypot(ub[0], ub[1])  # the most any admissible input differs from braking
    size = (static_radii.shape[0] + radii.shape[0] + 3) * samples + normals.shape[0]
    a, b = np.empty((size, 2)), np.empty(size)
    k = 0
    for j in range(static_radii.shape[0]):  # static obstacles, then the other agents: circles, sample by sample
        need = static_radii[j] + r + gap
        for s in range(samples):
            kept, a[k, 0], a[k, 1], b[k] = _outside(own[s, 0] - static_centers[j, 0], own[s, 1] - static_centers[j, 1], need, 1.0, m[s], reach)
            k += kept
    _toward(a, b, 0, k, ub)
    first = k
    for j in range(radii.shape[0]):
        if j != row:
            need = radii[j] + r + gap
            for s in range(samples):
                kept, a[k, 0], a[k, 1], b[k] = _outside(own[s, 0] - base[j, s, 0], own[s, 1] - base[j, s, 1], need, share, m[s], reach)
                k += kept
    _toward(a, b, first, k, ub)
    room = cap * inner - matvec(normals, v_next[row])  # the speed envelope: braking never needs more than a_max
    first = k
    for i in range(normals.shape[0]):
        if room[i] < g_v * a_max:  # -d . (v_next + g u) >= -cap: never faster than SPEED_CAP
            a[k, 0], a[k, 1], b[k] = -normals[i, 0], -normals[i, 1], -room[i] / g_v
            k += 1
    if k > first:
        toward = matvec(a[first:k], ub)
        for i in range(first, k):
            b[i] = min(b[i], toward[i - first])
    for axis in range(2):  # walls: x >= lo, x <= w - lo (and y)
        for sign in (1.0, -1.0):
            bound = r + gap if sign > 0 else (width if axis == 0 else height) - r - gap
            for s in range(samples):
                deficit = sign * (bound - own[s, axis])
                if deficit > -m[s] * reach:
                    a[k, axis], a[k, 1 - axis] = sign, 0.0
                    b[k] = min(sign * ub[axis] + deficit / m[s], sign * ub[axis])
                    k += 1
    return a[:k].copy(), b[:k].copy()


@inline
def _outside(dx, dy, need, share, m, reach):
    """One sample's row for one circle: (kept, the unit normal, the deficit per unit input, which `_toward`
    completes), kept if some input could violate it. Scalars only: an array passed per sample costs its
    reference counting."""
    if share > 0.0:  # far beyond reach (the test below, with a margin for its rounding): no hypot needed
        far = 1.001 * (need + m * reach / share) + 1e-9
        if dx * dx + dy * dy > far * far:
            return False, 0.0, 0.0, 0.0
    dist = max(np.hypot(dx, dy), 1e-9)
    deficit = share * (need - dist)  # > 0: braking alone would come closer than `need`
    return deficit > -m * reach, dx / dist, dy / dist, deficit / m


@inline
def _toward(a, b, first, k, ub):
    """b = min(n . u_b + b, n . u_b) for rows first..k-1 (n . u_b as numpy's matmul takes it, in one call)."""
    if k > first:
        toward = matvec(a[first:k], ub)
        for i in range(first, k):
            b[i] = min(toward[i - first] + b[i], toward[i - first])


def moving_constraints(scene: SafetyScene, row: int, modes: dict[int, tuple]) -> tuple[list[Constraints], dict]:
    """One family of rows per threatening moving obstacle (soft), and the way each is avoided, by obstacle index:
    ("facing",): like a static obstacle, every sample of the braking trajectory behind the tangent half-plane
    at it (an agent running into an obstacle brakes or turns away); ("aside", n): every sample at which the
    obstacle is alongside beyond the half-plane along the obstacle's way, on the agent's side of it, n its
    normal (an agent that an obstacle comes at steps aside instead of being pushed ahead of it). `modes` holds
    the way chosen before, kept while the threat lasts so the agent does not dither; a new threat is taken
    as `classify` says."""
    p, d = scene.params, scene.drone
    if not len(scene.moving_radii):
        return [], {}
    samples = min(max(int(round(p.moving_horizon / d.dt)), 1), len(scene.m) - 1)
    base = scene.base[row, :samples]  # (S, 2): the samples at t = dt .. S dt
    m = scene.m[:samples]
    ub = scene.u_brake[row]
    need = scene.moving_radii + scene.radii[row] + p.safety_gap
    out, chosen = [], {}
    for k in np.flatnonzero(_threats(base, scene.moving_tracks, need, m, d.a_max)):
        key = int(scene.moving_index[k])
        mode = modes.get(key) or classify(scene, row, k)
        chosen[key] = mode
        facing = mode[0] == "facing"
        normal = (0.0, 0.0) if facing else mode[1]
        a, b, scale, asked = _threat_rows(base, scene.moving_tracks, k, need[k], m, ub, d.a_max, SOFT_CAP, facing,
                                          float(normal[0]), float(normal[1]))
        if len(b):
            out.append(Constraints(a, b, scale, asked))
    return out, chosen


@jit
def _threat_rows(base, tracks, k, need, m, ub, a_max, cap, facing, nx, ny):
    """Moving obstacle k's rows (a, b, scale, asked) for the braking trajectory base (S, 2). Facing it: the
    tangent half-plane at every sample; aside along normal (nx, ny): every sample at which it is alongside
    (within `need` and what twice the attitude limit for a period changes), beyond the half-plane along its
    way. Only samples some input could violate; `asked` (n . u_b + shortfall / m) capped at cap * a_max in b,
    since what no input can give asks for the most any can: away at nearly full tilt."""
    samples = base.shape[0]
    rel = np.empty((samples, 2))
    for s in range(samples):
        rel[s, 0], rel[s, 1] = base[s, 0] - tracks[s, k, 0], base[s, 1] - tracks[s, k, 1]
    a, short, scale = np.empty((samples, 2)), np.empty(samples), np.empty(samples)
    kept = 0
    if facing:
        for s in range(samples):
            dist = max(np.hypot(rel[s, 0], rel[s, 1]), 1e-9)
            if need - dist > -m[s] * 2 * a_max:  # how much the braking trajectory falls short, in m
                a[kept, 0], a[kept, 1], short[kept], scale[kept] = rel[s, 0] / dist, rel[s, 1] / dist, need - dist, m[s]
                kept += 1
    else:
        along, offset = matvec(rel, np.array([ny, -nx])), matvec(rel, np.array([nx, ny]))
        for s in range(samples):
            if need - offset[s] > -m[s] * 2 * a_max and abs(along[s]) < need + m[s] * 2 * a_max:
                a[kept, 0], a[kept, 1], short[kept], scale[kept] = nx, ny, need - offset[s], m[s]
                kept += 1
    a, scale = a[:kept].copy(), scale[:kept].copy()
    asked = (matvec(a, ub) if kept else np.empty(0)) + short[:kept] / scale
    return a, np.minimum(asked, cap * a_max), scale, asked


@jit
def _threats(base, tracks, need, m, a_max):
    """Per moving obstacle: whether braking from now would come within `need` of it, less what twice the
    attitude limit for one period can change, at some sample (base (S, 2), tracks (>= S, Mm, 2))."""
    threat = np.zeros(need.shape[0], dtype=np.bool_)
    for k in range(need.shape[0]):
        for s in range(base.shape[0]):
            dx, dy = base[s, 0] - tracks[s, k, 0], base[s, 1] - tracks[s, k, 1]
            slack = -m[s] * 2 * a_max
            far = 1.001 * (need[k] - slack) + 1e-9  # far beyond (with a margin for rounding): no hypot needed
            if dx * dx + dy * dy > far * far:
                continue
            if need[k] - max(np.hypot(dx, dy), 1e-9) > slack:
                threat[k] = True
                break
    return threat


def classify(scene: SafetyScene, row: int, k: int) -> tuple:
    """How agent `row` avoids moving obstacle k when it first threatens: aside when it is the obstacle that
    closes in (faster than the agent and than `SWEEP_SPEED`), else facing it."""
    track = scene.moving_tracks[:, k]
    away = scene.base[row, 0] - track[0]
    away /= max(float(np.hypot(*away)), 1e-9)
    heading = (track[-1] - track[0]) / (len(track) - 1) / scene.drone.dt  # its mean velocity over the horizon
    obstacle_closing = -float(heading @ away)
    agent_closing = -float(-scene.u_brake[row] / scene.params.brake_gain @ away)
    if obstacle_closing <= max(agent_closing, SWEEP_SPEED):
        return ("facing",)
    return aside(scene, row, k, +1)


def aside(scene: SafetyScene, row: int, k: int, which: int) -> tuple:
    """Stepping aside from moving obstacle k: to the side of its way agent `row` is on now (which = +1), or,
    while the obstacle is still more than a clearance away along its way, to the other side (-1)."""
    track = scene.moving_tracks[:, k]
    heading = track[-1] - track[0]
    if float(np.hypot(*heading)) < 1e-9:
        return ("facing",)
    w = heading / float(np.hypot(*heading))
    left = np.array([-w[1], w[0]])
    offset = scene.base[row, 0] - track[0]
    need = scene.moving_radii[k] + scene.radii[row] + scene.params.safety_gap
    n = left if offset @ left >= 0 else -left
    if which < 0:
        if offset @ w < need + CROSS_AHEAD:
            return ("facing",)
        n = -n
    return ("aside", (float(n[0]), float(n[1])))


def solve(u_nominal: np.ndarray, hard: Constraints, soft: list[Constraints], u_brake: np.ndarray, a_max: float,
          weight: float) -> np.ndarray | None:
    """argmin |u - u_nominal|^2 + weight sum_f s_f^2 over u in the attitude-limit polygon meeting every hard row,
    and every row of soft family f up to its slack s_f >= 0; None if the solver refuses. The polygon is grown, if it must be, to hold the braking input (within the speed limit it does)."""
    normals, inner = input_polygon()
    radius = max(a_max, float(np.hypot(*u_brake)) / inner)
    nf = len(soft)
    nv = 2 + nf
    g = 2.0 * np.diag([1.0, 1.0] + [weight] * nf)
    a0 = np.zeros(nv)
    a0[:2] = 2.0 * u_nominal
    rows = len(hard.b) + len(normals) + sum(len(f.b) for f in soft) + nf
    c, b = np.zeros((rows, nv)), np.zeros(rows)  # rows: hard, the polygon, each soft family, slack >= 0
    k = len(hard.b)
    c[:k, :2], b[:k] = hard.a, hard.b - TOLERANCE
    c[k : k + len(normals), :2], b[k : k + len(normals)] = -normals, -radius * inner
    k += len(normals)
    for f, family in enumerate(soft):
        c[k : k + len(family.b), :2], c[k : k + len(family.b), 2 + f], b[k : k + len(family.b)] = family.a, 1.0, family.b
        k += len(family.b)
    c[k:, 2:] = np.eye(nf)
    x = solve_qp(g, a0, c, b)
    return None if x is None else x[:2]


def safe_input(u_nominal: np.ndarray, scene: SafetyScene, row: int, modes: dict | None = None) -> tuple[np.ndarray, str]:
    """The input agent `row` sends: u_nominal itself when it is admissible, else the nearest admissible input.
    `modes` (the agent's own, kept from tick to tick) holds how it avoids each moving obstacle in its way; it is
    updated. Returns (u, what happened): "free", "filtered", "yielding" (a moving obstacle's constraints could
    not all be met: the least violation), "escaping" (a maneuver longer than one period keeps more clearance: its
    first input), "evading" (an evasion plan keeps more: its first input) or "braking" (the solver refused: the
    backup itself)."""
    d = scene.drone
    ub = scene.u_brake[row]
    hard = hard_constraints(scene, row)
    kept = {} if modes is None else modes
    held, plan_held = kept.get(ESCAPING), kept.get(EVADING)
    families, chosen = moving_constraints(scene, row, kept)
    if not families and not len(hard.b) and np.hypot(*u_nominal) <= d.a_max:
        best, miss = u_nominal.copy(), 0.0
    else:
        best = solve(u_nominal, hard, families, ub, d.a_max, scene.params.moving_weight)
        miss = _miss(families, best)
        if best is not None and miss > MET:  # missed: another way round, if it meets all or halves the miss
            for alternative in _alternatives(chosen, scene, row):
                fam, trial = moving_constraints(scene, row, alternative)
                sol = solve(u_nominal, hard, fam, ub, d.a_max, scene.params.moving_weight)
                trial_miss = _miss(fam, sol)
                if sol is not None and (trial_miss <= MET or trial_miss < SWITCH * miss):
                    best, miss, chosen = sol, trial_miss, trial
                    if miss <= MET:
                        break
    if modes is not None:
        modes.clear()
        modes.update(chosen)
    if best is None:
        return ub * min(1.0, d.a_max / max(float(np.hypot(*ub)), 1e-12)), "braking"
    if miss > MET:  # the QP's answer leaves a moving obstacle too close: a longer maneuver may get out of its way
        inputs, margins = escapes(scene, row, hard)
        answer, status, margin = best, "yielding", -np.inf
        if len(margins):
            pick = _committed(inputs, margins, held)
            # an escape under way is kept unless the QP's answer is clearly better, so it is flown, not dithered
            gain = -ESCAPE_GAIN if held is not None else ESCAPE_GAIN
            if margins[pick] > escape_margin(scene, row, best) + gain:
                answer, status, margin = inputs[pick], "escaping", float(margins[pick])
        if not np.isfinite(margin):
            margin = braking_margin(scene, row, best)
        guesses = [np.tile(answer, (EVASION_SEGMENTS, 1))]
        if plan_held is not None:
            guesses.insert(0, np.asarray(plan_held))
        starts = tilt_guesses(scene.params.evasion_starts, d.a_max)
        plan, plan_margin = evasion(scene, row, hard, u_nominal, guesses, starts)
        gain = -ESCAPE_GAIN if plan_held is not None else ESCAPE_GAIN
        if plan is not None and plan_margin > margin + gain:
            if modes is not None:
                modes[EVADING] = tuple(tuple(float(c) for c in u) for u in plan)
            return plan[0].copy(), "evading"
        if status == "escaping" and modes is not None:
            modes[ESCAPING] = tuple(float(c) for c in answer)
        return answer, status
    return best, ("free" if _close(best, u_nominal) else "filtered")


@functools.lru_cache(maxsize=16)
def tilt_guesses(count: int, a_max: float) -> tuple[np.ndarray, ...]:
    """Starting plans for `evasion` besides the QP's answer: EVASION_TILT of the attitude limit held in `count`
    directions evenly spread. The clearance is not convex and one linearisation sees only the way it starts
    from: backed against a wall with an obstacle coming head-on, the plan from rest pushes into one or the
    other, the sideways start slips out. Made once (read-only)."""
    angles = 2 * math.pi * np.arange(count) / max(count, 1)
    plans = tuple(np.tile(EVASION_TILT * a_max * np.array([math.cos(a), math.sin(a)]), (EVASION_SEGMENTS, 1)) for a in angles)
    for plan in plans:
        plan.setflags(write=False)
    return plans


def _close(u: np.ndarray, v: np.ndarray) -> bool:
    """np.allclose(u, v, atol=1e-9) for two finite 2-vectors, without its ten numpy calls."""
    return all(abs(float(a) - float(b)) <= 1e-9 + 1e-5 * abs(float(b)) for a, b in zip(u, v))


def _committed(inputs: np.ndarray, margins: np.ndarray, held: tuple | None) -> int:
    """The escape to fly: the one keeping the most clearance, or the one under way if it keeps nearly as much."""
    pick = int(np.argmax(margins))
    if held is not None:
        same = np.flatnonzero(np.all(np.abs(inputs - np.asarray(held)) < 1e-9, axis=1))
        if len(same) and margins[same[0]] >= margins[pick] - ESCAPE_GAIN:
            return int(same[0])
    return pick


def _miss(families: list[Constraints], u: np.ndarray | None) -> float:
    return np.inf if u is None else max((f.miss(u) for f in families), default=0.0)


def escapes(scene: SafetyScene, row: int, hard: Constraints) -> tuple[np.ndarray, np.ndarray]:
    """Maneuvers that take longer than one period to get out of moving obstacles' way, which the QP (one input,
    then braking) cannot find: hold u for h periods, then brake, for u on a polar grid of the attitude limit and
    h up to the horizon. Returns (inputs (C, 2), margins (C,)): for each maneuver whose first input meets every
    hard row, the least surface clearance beyond `safety_gap` it keeps to every moving obstacle (as predicted),
    static obstacle, wall and other agent (braking) over the horizon."""
    p, d = scene.params, scene.drone
    steps = len(scene.m) - 1
    r, m = maneuver_rows(d.dt, d.alpha, p.brake_gain, steps, ESCAPE_HOLDS)
    u = escape_inputs(d.a_max)
    ok = np.all(u @ hard.a.T >= hard.b - TOLERANCE, axis=1) if len(hard.b) else np.ones(len(u), bool)
    u = u[ok]
    if not len(u):
        return np.zeros((0, 2)), np.zeros(0)
    x0 = scene.axes[row]  # (3, 2)
    free = np.einsum("hsj,jd->hsd", r, x0)  # (H, S, 2)
    pos = free[:, None] + m[:, None, :, None] * u[None, :, None, :]  # (H, U, S, 2)
    best = maneuver_margins(scene, row, pos).max(axis=0)  # for each input, its best hold
    return u, best


def maneuver_margins(scene: SafetyScene, row: int, pos: np.ndarray) -> np.ndarray:
    """(H, U): for agent `row`'s trajectories pos (H, U, S, 2) at the samples, the least surface clearance
    beyond `safety_gap` each keeps to the moving obstacles (as predicted), the static ones, the other agents
    (braking) and the walls."""
    return _escape_margins(floats(pos), scene.moving_tracks, scene.moving_radii, scene.static_centers,
                           scene.static_radii, scene.base, scene.radii, row, scene.radii[row] + scene.params.safety_gap,
                           float(scene.arena[0]), float(scene.arena[1]))


@functools.lru_cache(maxsize=4)
def escape_inputs(a_max: float) -> np.ndarray:
    """The constant inputs (U, 2) `escapes` tries: ESCAPE_DIRECTIONS directions at each of ESCAPE_TILTS of the
    attitude limit (read-only)."""
    ang = 2 * np.pi * np.arange(ESCAPE_DIRECTIONS) / ESCAPE_DIRECTIONS
    unit = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    u = np.vstack([f * a_max * unit for f in ESCAPE_TILTS])
    u.setflags(write=False)
    return u


@jit
def _escape_margins(pos, tracks, moving_radii, static_centers, static_radii, base, radii, row, radius, width, height):
    """For every maneuver's trajectory pos[h, u] (S, 2): its least surface clearance beyond `radius` to the
    moving obstacles (tracks (S, Mm, 2)), the static ones, the other agents braking (base (N, S + 1, 2)) and
    the walls. A minimum is exact in any order: the walls first, then every circle whose box (of its centres
    over the samples) comes near enough the trajectory's box to lower it, sample by sample; a sample too far
    to lower it is passed without its hypot, and so is every circle once the minimum is below minus its reach."""
    holds, inputs, samples = pos.shape[0], pos.shape[1], pos.shape[2]
    moving_box = np.empty((moving_radii.shape[0], 4))
    for k in range(moving_radii.shape[0]):
        moving_box[k] = _box_of(tracks[:samples, k])
    agent_box = np.empty((radii.shape[0], 4))
    for k in range(radii.shape[0]):
        agent_box[k] = _box_of(base[k, :samples])
    static_box = np.empty((static_radii.shape[0], 4))
    for k in range(static_radii.shape[0]):
        static_box[k] = static_centers[k, 0], static_centers[k, 0], static_centers[k, 1], static_centers[k, 1]
    margin = np.empty((holds, inputs))
    for h in range(holds):
        for u in range(inputs):
            least = np.inf
            for s in range(samples):
                x, y = pos[h, u, s, 0], pos[h, u, s, 1]
                least = min(least, x - radius, (width - x) - radius, y - radius, (height - y) - radius)
            x0, x1, y0, y1 = _box_of(pos[h, u])
            for k in range(moving_radii.shape[0]):
                if _near(x0, x1, y0, y1, moving_box[k], moving_radii[k] + radius + least):
                    for s in range(samples):
                        least = _gap(pos[h, u, s, 0] - tracks[s, k, 0], pos[h, u, s, 1] - tracks[s, k, 1], moving_radii[k], radius, least)
            for k in range(static_radii.shape[0]):
                cx, cy = static_centers[k, 0], static_centers[k, 1]
                if _near(x0, x1, y0, y1, static_box[k], static_radii[k] + radius + least):
                    for s in range(samples):
                        least = _gap(pos[h, u, s, 0] - cx, pos[h, u, s, 1] - cy, static_radii[k], radius, least)
            for k in range(radii.shape[0]):
                if k != row and _near(x0, x1, y0, y1, agent_box[k], radii[k] + radius + least):
                    for s in range(samples):
                        least = _gap(pos[h, u, s, 0] - base[k, s, 0], pos[h, u, s, 1] - base[k, s, 1], radii[k], radius, least)
            margin[h, u] = least
    return margin


@jit
def _box_of(points):
    """(x0, x1, y0, y1) of points (S, 2)."""
    x0, x1, y0, y1 = np.inf, -np.inf, np.inf, -np.inf
    for s in range(points.shape[0]):
        x0, x1 = min(x0, points[s, 0]), max(x1, points[s, 0])
        y0, y1 = min(y0, points[s, 1]), max(y1, points[s, 1])
    return np.array([x0, x1, y0, y1])


@inline
def _near(x0, x1, y0, y1, box, bound):
    """False only if every point of the first box is farther than `bound` from every point of `box` (with a
    margin for rounding), or `bound` is negative (no distance is): then no sample pair can lower the minimum."""
    if bound < -1e-6:
        return False
    if not (1e-6 < bound < np.inf):
        return True
    gx = max(0.0, box[0] - x1, x0 - box[1])
    gy = max(0.0, box[2] - y1, y0 - box[3])
    far = 1.001 * bound + 1e-9
    return gx * gx + gy * gy <= far * far


@inline
def _gap(dx, dy, other, radius, least):
    """min(least, |d| - other - radius), the hypot skipped where the squared distance shows it cannot lower
    `least` (with a margin for rounding), or where `least` is already below -(other + radius)."""
    bound = least + other + radius
    if bound < -1e-6:
        return least
    if bound > 1e-6 and bound < np.inf and _beyond(dx, dy, bound):
        return least
    return min(least, np.hypot(dx, dy) - other - radius)


@inline
def _beyond(dx, dy, bound):
    """|(dx, dy)| > bound (> 0) for sure, shown by the squared length with a margin for rounding: no hypot."""
    far = 1.001 * bound + 1e-9
    return dx * dx + dy * dy > far * far


def escape_margin(scene: SafetyScene, row: int, u: np.ndarray) -> float:
    """The margin (as in `escapes`) of flying u for one period and braking: what the QP's answer keeps."""
    p = scene.params
    pos = scene.base[row, :-1] + scene.m[:-1, None] * (u - scene.u_brake[row])
    radius = scene.radii[row] + p.safety_gap
    if not len(scene.moving_radii):
        return np.inf
    dd = pos[:, None, :] - scene.moving_tracks
    return float((np.hypot(dd[..., 0], dd[..., 1]) - scene.moving_radii - radius).min())


@functools.lru_cache(maxsize=16)
def evasion_rows(dt: float, alpha: float, gain: float, steps: int, segments: int, hold: int) -> tuple[np.ndarray, ...]:
    """(R, M, RV, MV) for one axis: holding inputs u_0 .. u_K-1 for `hold` periods each from now and braking after,
    the position at sample s (t = (s + 1) dt) is R[s] . [p, v, a] + M[s] . u and the velocity RV[s] . [p, v, a] +
    MV[s] . u, u the K inputs along that axis."""
    fx, fu = discrete_model(dt, alpha)
    axis = [0, 2, 4]
    f, g = fx[np.ix_(axis, axis)], fu[axis, 0]
    brake = f - np.outer(g, [0.0, gain, 0.0])
    x, xu = np.eye(3), np.zeros((3, segments))
    r, m, rv, mv = np.zeros((steps, 3)), np.zeros((steps, segments)), np.zeros((steps, 3)), np.zeros((steps, segments))
    for s in range(steps):
        k = s // hold
        if k < segments:
            x, xu = f @ x, f @ xu
            xu[:, k] += g
        else:
            x, xu = brake @ x, brake @ xu
        r[s], m[s], rv[s], mv[s] = x[0], xu[0], x[1], xu[1]
    for a in (r, m, rv, mv):
        a.setflags(write=False)
    return r, m, rv, mv


def surroundings(scene: SafetyScene, row: int) -> tuple[np.ndarray, np.ndarray]:
    """What agent `row` keeps clear of over the horizon: centres (S, T, 2) at the samples and the distance (T,)
    each needs: the moving obstacles as predicted, the static ones, the other agents braking."""
    steps = len(scene.m) - 1
    own = scene.radii[row] + scene.params.safety_gap
    others = np.arange(len(scene.radii)) != row
    centers = [scene.moving_tracks,
               np.broadcast_to(scene.static_centers[None], (steps,) + scene.static_centers.shape),
               scene.base[others, :-1].transpose(1, 0, 2)]
    need = [scene.moving_radii + own, scene.static_radii + own, scene.radii[others] + own]
    return np.concatenate(centers, axis=1), np.concatenate(need)


def braking_margin(scene: SafetyScene, row: int, u: np.ndarray) -> float:
    """`trajectory_margin` of flying u for one period, then braking: its least clearance from everything
    `surroundings` names and the walls."""
    centers, need = surroundings(scene, row)
    trajectory = scene.base[row, :-1] + scene.m[:-1, None] * (u - scene.u_brake[row])
    return trajectory_margin(trajectory, centers, need, scene.arena, scene.radii[row] + scene.params.safety_gap)


def trajectory_margin(points: np.ndarray, centers: np.ndarray, need: np.ndarray, arena: tuple[float, float],
                      own: float) -> float:
    """The least clearance (m) beyond what is needed of a trajectory `points` (S, 2) to `centers` (S, T, 2) and
    the walls: negative where it comes closer than `safety_gap`. A kernel (an evasion computes it once a
    linearisation), with the bits of the numpy formula in tests/numpy_reference.py."""
    return _trajectory_margin(floats(points), floats(centers), floats(need), float(arena[0]), float(arena[1]), float(own))


@jit
def _trajectory_margin(points, centers, need, width, height, own):
    gap = np.inf
    for s in range(centers.shape[0]):
        for t in range(centers.shape[1]):
            dx, dy = points[s, 0] - centers[s, t, 0], points[s, 1] - centers[s, t, 1]
            bound = gap + need[t]
            if 1e-6 < bound < np.inf and _beyond(dx, dy, bound):  # a pair this far cannot lower the gap
                continue
            gap = _least(gap, math.hypot(dx, dy) - need[t])
    walls = np.inf
    for s in range(points.shape[0]):
        for w in (points[s, 0] - own, (width - points[s, 0]) - own, points[s, 1] - own, (height - points[s, 1]) - own):
            walls = _least(walls, w)
    return walls if walls < gap else gap  # Python's min(gap, walls)


@inline
def _least(least, value):
    """One step of numpy's min: a NaN wins and stays."""
    return value if value < least or math.isnan(value) else least


def evasion(scene: SafetyScene, row: int, hard: Constraints, u_nominal: np.ndarray,
            guesses: list[np.ndarray], starts: list[np.ndarray] = ()) -> tuple[np.ndarray | None, float]:
    """An evasion plan: EVASION_SEGMENTS inputs held EVASION_HOLD periods each, then braking, that keeps the
    most clearance (up to EVASION_TARGET) from everything `surroundings` names and the walls, its first input
    meeting every hard row (so the guarantee stands: braking after it is safe). The clearance is not convex;
    from each guess (K, 2) it is linearised at the plan's trajectory (tangent half-planes, as in the QP) and the
    QP solved again, EVASION_ROUNDS times. When no guess keeps EVASION_TARGET, each of `starts` gets one round
    and the best of them the rest. Returns the best plan found and its margin (`trajectory_margin`)."""
    p, d = scene.params, scene.drone
    steps = len(scene.m) - 1
    k_seg = EVASION_SEGMENTS
    r, m, rv, mv = evasion_rows(d.dt, d.alpha, p.brake_gain, steps, k_seg, EVASION_HOLD)
    x0 = scene.axes[row]
    free, v_free = r @ x0, rv @ x0
    centers, need = surroundings(scene, row)
    own = scene.radii[row] + p.safety_gap
    best, best_margin = None, -np.inf
    kept = EVASION_TARGET - 1e-6  # a margin this large needs no more rounds

    step = _evasion_stepper(free, v_free, m, mv, centers, need, own, scene.arena, hard, u_nominal, d.a_max)

    def refine(plan, rounds):
        nonlocal best, best_margin
        last, last_margin = None, -np.inf
        for _ in range(rounds):
            plan = step(plan)
            if plan is None:
                break
            margin = trajectory_margin(free + m @ plan, centers, need, scene.arena, own)
            last, last_margin = plan, margin
            if margin > best_margin:
                best, best_margin = plan, margin
            if margin >= kept:
                break
        return last, last_margin

    for guess in guesses:
        refine(np.asarray(guess, dtype=float), EVASION_ROUNDS)
    if best_margin < kept and len(starts):
        screened = [refine(np.asarray(start, dtype=float), 1) for start in starts]
        plan, margin = max(screened, key=lambda pm: pm[1])
        if plan is not None and margin < kept:
            refine(plan, EVASION_ROUNDS - 1)
    return best, best_margin


def _evasion_stepper(free, v_free, m, mv, centers, need, own, arena, hard, u_nominal, a_max):
    """One linearisation of `evasion`, as a function of the plan it linearises at (one input per column of m),
    for one state: min |U - u_nominal|^2 EVASION_WEIGHT + s^2 over the plan's inputs U (K, 2) and a shortfall s >= 0, every
    sample of the trajectory within EVASION_REACH of something kept behind the tangent half-plane at it,
    EVASION_TARGET - s beyond its clearance; every input within the attitude limit, every segment's end within
    SPEED_CAP; the first input meeting every hard row; None if the solver refuses. What no linearisation
    changes is made once. The rows are built by a kernel (`_evasion_rows`), the products numpy would give to
    BLAS taken here."""
    k_seg = m.shape[1]
    normals, inner = input_polygon()
    ends = [min((k + 1) * EVASION_HOLD, len(m)) - 1 for k in range(k_seg)]
    speed_dots = np.stack([normals @ v_free[end] for end in ends])  # as numpy's @ sums them (gemv)
    fixed = (floats(free), floats(m), floats(mv[ends]), speed_dots, floats(centers), floats(need), float(own),
             float(arena[0]), float(arena[1]), floats(hard.a).reshape(-1, 2), floats(hard.b), normals, inner, float(a_max))
    g, a0 = np.diag([2.0 * EVASION_WEIGHT] * (2 * k_seg) + [2.0]), np.zeros(2 * k_seg + 1)
    a0[: 2 * k_seg] = 2.0 * EVASION_WEIGHT * np.tile(u_nominal, k_seg)

    def step(plan):
        a, b = _evasion_rows(floats(free + m @ plan), *fixed)
        x = solve_qp(g, a0, a, b)
        return None if x is None else x[: 2 * k_seg].reshape(k_seg, 2)
    return step


@jit
def _evasion_rows(traj, free, m, mv_ends, speed_dots, centers, need, own, width, height, hard_a, hard_b, normals,
                  inner, a_max):
    """The rows (R, 2K + 1) and right-hand sides of an evasion linearisation's constraints a . x >= b, in the order the
    numpy transcription stacked them (tests/numpy_reference.py): the tangent half-planes of every (sample,
    thing) pair within reach, the walls, per segment the attitude polygon and the speed polygon at its end, the
    hard rows, the shortfall's sign."""
    n_s, n_t, k_seg = centers.shape[0], centers.shape[1], m.shape[1]
    nv = 2 * k_seg + 1
    n_p = normals.shape[0]
    dist = np.empty((n_s, n_t))
    count = 0
    for s in range(n_s):
        for t in range(n_t):
            dx, dy = traj[s, 0] - centers[s, t, 0], traj[s, 1] - centers[s, t, 1]
            if _beyond(dx, dy, need[t] + EVASION_REACH):  # out of reach: no hypot
                dist[s, t] = np.inf
                continue
            dist[s, t] = max(math.hypot(dx, dy), 1e-9)
            if dist[s, t] - need[t] < EVASION_REACH:
                count += 1
    walls = ((0, 1.0, own), (0, -1.0, own - width), (1, 1.0, own), (1, -1.0, own - height))
    for axis, sign, bound in walls:
        for s in range(n_s):
            if sign * traj[s, axis] - bound < EVASION_REACH:
                count += 1
    total = count + 2 * k_seg * n_p + hard_b.shape[0] + 1
    a, b = np.zeros((total, nv)), np.empty(total)
    r = 0
    for s in range(n_s):
        for t in range(n_t):
            if dist[s, t] - need[t] < EVASION_REACH:
                n0 = (traj[s, 0] - centers[s, t, 0]) / dist[s, t]
                n1 = (traj[s, 1] - centers[s, t, 1]) / dist[s, t]
                for k in range(k_seg):
                    a[r, 2 * k] = m[s, k] * n0
                    a[r, 2 * k + 1] = m[s, k] * n1
                a[r, nv - 1] = 1.0
                b[r] = need[t] + EVASION_TARGET - (n0 * (free[s, 0] - centers[s, t, 0]) + n1 * (free[s, 1] - centers[s, t, 1]))
                r += 1
    for axis, sign, bound in walls:
        for s in range(n_s):
            if sign * traj[s, axis] - bound < EVASION_REACH:
                for k in range(k_seg):
                    a[r, 2 * k + axis] = sign * m[s, k]
                a[r, nv - 1] = 1.0
                b[r] = bound + EVASION_TARGET - sign * free[s, axis]
                r += 1
    for k in range(k_seg):
        for q in range(n_p):
            a[r, 2 * k] = -normals[q, 0]
            a[r, 2 * k + 1] = -normals[q, 1]
            b[r] = -a_max * inner
            r += 1
        for q in range(n_p):
            for j in range(k_seg):
                a[r, 2 * j] = -(mv_ends[k, j] * normals[q, 0])
                a[r, 2 * j + 1] = -(mv_ends[k, j] * normals[q, 1])
            b[r] = -SPEED_CAP * inner + speed_dots[k, q]
            r += 1
    for h in range(hard_b.shape[0]):
        a[r, 0], a[r, 1] = hard_a[h, 0], hard_a[h, 1]
        b[r] = hard_b[h] - TOLERANCE
        r += 1
    a[r, nv - 1] = 1.0
    b[r] = 0.0
    return a, b


def _alternatives(chosen: dict, scene: SafetyScene, row: int) -> list[dict]:
    """Other ways round every threatening obstacle at once: those that close in (`classify`) aside on the
    agent's side, or all of them on their other side; all faced. An obstacle the agent runs into is faced."""
    index = {int(key): k for k, key in enumerate(scene.moving_index)}
    sweeping = {key: classify(scene, row, index[key])[0] == "aside" for key in chosen}
    near = {key: aside(scene, row, index[key], +1) if sweeping[key] else ("facing",) for key in chosen}
    far = {key: aside(scene, row, index[key], -1) if sweeping[key] else ("facing",) for key in chosen}
    facing = {key: ("facing",) for key in chosen}
    out = []
    for alt in (near, far, facing):
        if alt != chosen and alt not in out:
            out.append(alt)
    return out
