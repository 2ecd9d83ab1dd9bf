"""The plain numpy/scipy transcription of the planner's and the prediction's hot path, as it was before the
compiled kernels (main at e4fa00d), and of the obstacles' motion and the safety layer's rows and QP as issue 11
left them (main at 0f5b416), and the turning ring's slot test as it was added (main at 9d8eede): the reference
the fast paths in agent/ are pinned to (tests/test_kernels.py).

Each function has the signature of the agent/ function of the same name, so a test can swap it in. The QPs are
solved by the layer's own `solve_qp`, as the layer does (tests/test_safety.py pins that solver to quadprog).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from agent.avoidance import BetaParams, Surroundings, bump, phi_beta, sigma_grad, sigma_norm
from agent.costgrid import BLOCKED, INF, SQRT2, action_costs, actions
from agent.dynamics import discrete_model
from agent.limits import SPEED_GAIN
from agent.safety import (ESCAPE_DIRECTIONS, ESCAPE_HOLDS, ESCAPE_TILTS, EVASION_HOLD, EVASION_REACH, EVASION_TARGET, EVASION_WEIGHT, SOFT_CAP,
                          SPEED_CAP, TOLERANCE, Constraints, SafetyScene,
                          braking_rows, classify, input_polygon, maneuver_rows, solve_qp)


def arctan2(y, x):
    """The C library's atan2, element by element, which the compiled kernels call (numpy's own vectorised
    arctan2 may differ from it in the last bit, as numpy 2.4's does)."""
    return np.vectorize(math.atan2, otypes=[float])(y, x)


# --- agent/costgrid.py -------------------------------------------------------------------------------------

def occupancy(grid, centers, radii, inflate):
    nx, ny = grid.shape
    layers = centers.shape[0]
    blocked = np.zeros((layers, nx, ny), dtype=bool)
    xs, ys = grid.centers()
    wall_x = (xs < inflate) | (xs > grid.width - inflate)
    wall_y = (ys < inflate) | (ys > grid.height - inflate)
    blocked |= wall_x[None, :, None] | wall_y[None, None, :]
    m = centers.shape[1]
    if m == 0:
        return blocked
    still = np.all(centers == centers[0:1], axis=(0, 2))
    if still.any() and layers > 1:
        blocked |= occupancy(grid, centers[0:1, still], radii[still], inflate)[0]
        if still.all():
            return blocked
        centers, radii = centers[:, ~still], radii[~still]
    reach = radii + inflate
    half = int(math.ceil(float(reach.max()) / grid.cell)) + 1
    offs = np.arange(-half, half + 1)
    base = np.floor(centers / grid.cell).astype(np.int64)
    ix = base[..., 0, None, None] + offs[None, None, :, None]
    iy = base[..., 1, None, None] + offs[None, None, None, :]
    dx = (ix + 0.5) * grid.cell - centers[..., 0, None, None]
    dy = (iy + 0.5) * grid.cell - centers[..., 1, None, None]
    inside = dx * dx + dy * dy < (reach * reach)[None, :, None, None]
    valid = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
    hit = inside & valid
    layer = np.broadcast_to(np.arange(layers)[:, None, None, None], hit.shape)
    ixb = np.broadcast_to(ix, hit.shape)
    iyb = np.broadcast_to(iy, hit.shape)
    blocked[layer[hit], ixb[hit], iyb[hit]] = True
    return blocked


def obstacle_costs(grid, centers, radii, hard, soft, j_margin, j_blocked=INF):
    return cell_costs(occupancy(grid, centers, radii, hard), occupancy(grid, centers, radii, soft), j_margin, j_blocked)


def shifted_min(a):
    out = np.full_like(a, INF)
    np.minimum(out[..., 1:, :], a[..., :-1, :], out=out[..., 1:, :])
    np.minimum(out[..., :-1, :], a[..., 1:, :], out=out[..., :-1, :])
    np.minimum(out[..., :, 1:], a[..., :, :-1], out=out[..., :, 1:])
    np.minimum(out[..., :, :-1], a[..., :, 1:], out=out[..., :, :-1])
    return out


def shifted_min_diagonal(a):
    out = np.full_like(a, INF)
    np.minimum(out[..., 1:, 1:], a[..., :-1, :-1], out=out[..., 1:, 1:])
    np.minimum(out[..., :-1, :-1], a[..., 1:, 1:], out=out[..., :-1, :-1])
    np.minimum(out[..., 1:, :-1], a[..., :-1, 1:], out=out[..., 1:, :-1])
    np.minimum(out[..., :-1, 1:], a[..., 1:, :-1], out=out[..., :-1, 1:])
    return out


def _grid_edges(passable, w_axis, w_diag):
    nx, ny = passable.shape
    idx = np.arange(nx * ny).reshape(nx, ny)
    rows, cols, wts = [], [], []
    for dx, dy, wt in ((1, 0, w_axis), (0, 1, w_axis), (1, 1, w_diag), (1, -1, w_diag)):
        a = passable[max(-dx, 0): nx - max(dx, 0), max(-dy, 0): ny - max(dy, 0)]
        b = passable[max(dx, 0): nx + min(dx, 0) or None, max(dy, 0): ny + min(dy, 0) or None]
        both = a & b
        src = idx[max(-dx, 0): nx - max(dx, 0), max(-dy, 0): ny - max(dy, 0)][both]
        dst = idx[max(dx, 0): nx + min(dx, 0) or None, max(dy, 0): ny + min(dy, 0) or None][both]
        rows += [src, dst]
        cols += [dst, src]
        wts += [np.full(len(src), wt)] * 2
    return csr_matrix((np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), shape=(nx * ny, nx * ny))


def weighted_wavefront(free, seeds, w_axis, w_diag, toll=None):
    passable = free | seeds
    sources = np.flatnonzero(seeds)
    if len(sources) == 0:
        return np.full(passable.shape, INF)
    graph = _grid_edges(passable, w_axis, w_diag)
    if toll is not None:  # searched from the seeds out: the edge from u costs u's toll more (the step into u)
        graph = graph.tocoo()
        graph = csr_matrix((graph.data + toll.ravel()[graph.row], (graph.row, graph.col)), shape=graph.shape)
    dist = dijkstra(graph, directed=toll is not None, indices=sources, min_only=True)
    return dist.reshape(passable.shape)


def wavefront(free, seeds):
    dist = np.full(free.shape, INF)
    frontier = seeds.copy()
    passable = free | seeds
    visited = frontier.copy()
    level = 0
    while frontier.any():
        dist[frontier] = level
        grown = np.zeros_like(frontier)
        grown[1:, :] |= frontier[:-1, :]
        grown[:-1, :] |= frontier[1:, :]
        grown[:, 1:] |= frontier[:, :-1]
        grown[:, :-1] |= frontier[:, 1:]
        frontier = grown & passable & ~visited
        visited |= frontier
        level += 1
    return dist


def cell_costs(blocked, margin=None, j_margin=0.0, j_blocked=INF):
    cost = np.where(blocked, j_blocked, 0.0)
    if margin is not None:
        cost[margin & ~blocked] = j_margin
    return cost


def backward(j_final, cost, j_t, j_s, connectivity=4):
    layers = cost.shape[0]
    j = np.empty(cost.shape)
    j[-1] = j_final + cost[-1]
    for n in range(layers - 2, -1, -1):
        nxt = j[n + 1]
        layer = np.minimum(nxt + j_t, shifted_min(nxt) + (j_s + j_t))
        if connectivity == 8:
            np.minimum(layer, shifted_min_diagonal(nxt) + (SQRT2 * j_s + j_t), out=layer)
        j[n] = layer + cost[n]
    return j


def final_layer(free, goal, j_t, j_s, connectivity=4, toll=None):
    if connectivity == 4 and toll is None:
        return wavefront(free, goal) * (j_s + j_t)
    return weighted_wavefront(free, goal, j_s + j_t, SQRT2 * j_s + j_t if connectivity == 8 else INF, toll)


# --- agent/planner.py --------------------------------------------------------------------------------------

def footprint_mask(shape, claims, exclude, radius):
    layers, nx, ny = shape
    mask = np.zeros(shape, dtype=bool)
    offs = np.arange(-radius, radius + 1)
    for c in claims:
        if c.agent_id == exclude:
            continue
        cells = c.cells[:layers]
        n = np.arange(len(cells))
        ix = cells[:, 0, None, None] + offs[None, :, None]
        iy = cells[:, 1, None, None] + offs[None, None, :]
        ix, iy = np.broadcast_arrays(ix, iy)
        nn = np.broadcast_to(n[:, None, None], ix.shape)
        ok = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        mask[nn[ok], ix[ok], iy[ok]] = True
    return mask


def plan(cost, reserved, start, goal, j_t=1.0, j_s=1.0, connectivity=4, graph=None, margin_wavefront=False):
    # graph: the shared scipy grid graph of the agent's plan, which gave the same distances as a fresh one
    from agent.planner import DETOUR_PENALTY

    if cost.dtype == bool:
        cost = cell_costs(cost)
    occupied = np.where(reserved, INF, cost)
    occupied[0] = 0.0
    goal_mask = np.zeros(cost.shape[1:], dtype=bool)
    goal_mask[goal] = True
    free = cost[-1] < BLOCKED
    toll = np.where(free, cost[-1], 0.0) if margin_wavefront else None
    j_final = final_layer(free & ~reserved[-1], goal_mask, j_t, j_s, connectivity, toll)
    if not np.isfinite(j_final[tuple(start)]):
        through = final_layer(free, goal_mask, j_t, j_s, connectivity, toll)
        if not np.isfinite(through[free]).any():
            through = final_layer(np.ones_like(goal_mask), goal_mask, j_t, j_s, connectivity)
        j_final = np.where(np.isfinite(j_final), j_final, through + DETOUR_PENALTY * (j_s + j_t))
    j = backward(j_final, occupied, j_t, j_s, connectivity)
    return extract(j, start, j_t, j_s, goal, connectivity)


def extract(j, start, j_t, j_s, goal=None, connectivity=4):
    layers = j.shape[0]
    padded = np.pad(j, ((0, 0), (1, 1), (1, 1)), constant_values=INF)
    path = np.empty((layers, 2), dtype=np.int64)
    path[0] = start
    moves = actions(connectivity)
    cost = action_costs(connectivity, j_t, j_s)
    for n in range(1, layers):
        cand = path[n - 1] + moves
        vals = padded[n, cand[:, 0] + 1, cand[:, 1] + 1] + cost
        best_val = vals.min()
        if not np.isfinite(best_val):
            if n == 1:
                return None
            path[n:] = path[n - 1]
            break
        tied = np.flatnonzero(vals <= best_val + 1e-9)
        if len(tied) > 1:
            rest = vals[tied] - cost[tied]
            tied = tied[rest <= rest.min() + 1e-9]
        if len(tied) > 1:
            togo = padded[-1, cand[tied, 0] + 1, cand[tied, 1] + 1]
            tied = tied[(togo <= togo.min() + 1e-9) | ~np.isfinite(togo)]
        if goal is not None and len(tied) > 1:
            line = np.hypot(cand[tied, 0] - goal[0], cand[tied, 1] - goal[1])
            tied = tied[[int(np.argmin(line))]]
        path[n] = cand[tied[0]]
    return path


def conflicts(cells, other):
    n = min(len(cells), len(other))
    a, b = cells[:n], other[:n]
    if np.any(np.all(a == b, axis=1)):
        return True
    return bool(np.any(np.all(a[:-1] == b[1:], axis=1) & np.all(a[1:] == b[:-1], axis=1)))


# --- agent/tracking.py -------------------------------------------------------------------------------------

def spline_reference(waypoints, dt_layer, t, start_velocity=None):
    pts = np.asarray(waypoints, dtype=float)
    times = dt_layer * np.arange(len(pts))
    start = "not-a-knot" if start_velocity is None else (1, np.asarray(start_velocity, dtype=float))
    spline = CubicSpline(times, pts, axis=0, bc_type=(start, "not-a-knot"))
    ref = np.concatenate([spline(t), spline(t, 1), spline(t, 2)])
    return ref, spline(t, 3)


# --- agent/limits.py, agent/dynamics.py, agent/encircle.py --------------------------------------------------

def limit_input(u, states, v_max, a_max):
    v = states[:, 2:4]
    speed = np.hypot(v[:, 0], v[:, 1])
    vhat = v / np.maximum(speed, 1e-9)[:, None]
    along = u[:, 0] * vhat[:, 0] + u[:, 1] * vhat[:, 1]
    cap = SPEED_GAIN * (v_max - speed)
    excess = np.where(speed > 1e-9, np.maximum(along - cap, 0.0), 0.0)
    out = u - excess[:, None] * vhat
    norm = np.hypot(out[:, 0], out[:, 1])[:, None]
    return out * np.minimum(1.0, a_max / np.maximum(norm, 1e-12))


def step(states, u, dt=0.1, alpha=5.5759):
    fx, fu = discrete_model(dt, alpha)
    return states @ fx.T + u @ fu.T


def bounce(positions, velocities, radii, arena, dt=0.1):  # main at 0f5b416 (issue 11's obstacle motion)
    p = positions + dt * velocities
    v = velocities
    r = radii[:, None]
    size = np.asarray(arena, dtype=float)[None, :]
    low = p - r < 0
    high = p + r > size
    p = np.where(low, 2 * r - p, p)
    p = np.where(high, 2 * (size - r) - p, p)
    v = np.where(low & (v < 0) | high & (v > 0), -v, v)
    return p, v


def obstacle_tracks(positions, velocities, radii, arena, steps, dt=0.1):
    out = np.empty((steps + 1, len(radii), 2))
    out[0] = positions
    p, v = positions, velocities
    for k in range(steps):
        p, v = bounce(p, v, radii, arena, dt)
        out[k + 1] = p
    return out


def wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def assignment(cost):
    rows, cols = linear_sum_assignment(cost)
    out = np.empty(len(rows), dtype=np.int64)
    out[rows] = cols
    return out


def assign_slots(positions, target):
    n = len(positions)
    d = positions - target
    turn = n * 2**20
    at = np.round(np.arctan2(d[:, 1], d[:, 0]) * (turn / (2 * np.pi)))
    apart = (at[:, None] - 2**20 * np.arange(n)[None, :]) % turn
    return assignment(np.minimum(apart, turn - apart))


def polar_errors(states, target, phi_d, r_d, arc_sat=math.inf):
    rel = states - target
    px, py, vx, vy, ax, ay = rel.T
    r = np.maximum(np.hypot(px, py), 1e-6)
    phi = arctan2(py, px)
    rdot = (px * vx + py * vy) / r
    r2 = r**2
    phidot = (px * vy - py * vx) / r2
    rddot = ((vx * vx + vy * vy) + (px * ax + py * ay)) / r - rdot**2 / r
    phiddot = (px * ay - py * ax) / r2 - 2 * rdot * phidot / r
    dphi = wrap(phi - phi_d)
    if math.isfinite(arc_sat):
        dphi = np.clip(r * dphi, -arc_sat, arc_sat) / r
    e = np.empty((len(r), 6))
    e[:, 0] = r - r_d
    e[:, 1] = r * dphi
    e[:, 2] = rdot
    e[:, 3] = rdot * dphi + r * phidot
    e[:, 4] = rddot
    e[:, 5] = rddot * dphi + 2 * rdot * phidot + r * phiddot
    return e, phi


def polar_inputs(e, phi, k_self, k_other):
    total = e.sum(axis=0)
    u_polar = e @ k_self.T + (total[None, :] - e) @ k_other.T
    c, s = np.cos(phi), np.sin(phi)
    u = np.empty_like(u_polar)
    u[:, 0] = c * u_polar[:, 0] - s * u_polar[:, 1]
    u[:, 1] = s * u_polar[:, 0] + c * u_polar[:, 1]
    return u


def encirclement_inputs(states, target, phi_d, r_d, law):
    e, phi = polar_errors(states, target, phi_d, r_d, law.arc_sat)
    u = polar_inputs(e, phi, law.k_self, law.k_other) + target[4:6]
    return limit_input(u, states, law.drone.v_max, law.drone.a_max)


def predict_encirclement(states, target_p, target_v, phi_d, r_d, law, steps, held=None):
    dt, alpha = law.drone.dt, law.drone.alpha
    held = np.zeros(len(states), dtype=bool) if held is None else np.asarray(held, dtype=bool)
    out = np.empty((steps + 1, len(states), 2))
    x = states.copy()
    out[0] = x[:, 0:2]
    zero = np.zeros(2)
    e_held = polar_errors(x, np.concatenate([target_p, target_v, zero]), phi_d, r_d, law.arc_sat)[0].copy()
    e_held[:, 2:] = 0.0
    for k in range(steps):
        target = np.concatenate([target_p + target_v * (k * dt), target_v, zero])
        e, phi = polar_errors(x, target, phi_d, r_d, law.arc_sat)
        e[held] = e_held[held]
        u = limit_input(polar_inputs(e, phi, law.k_self, law.k_other) + target[4:6], x, law.drone.v_max,
                        law.drone.a_max)
        x = np.where(held[:, None], x, step(x, u, dt, alpha))
        out[k + 1] = x[:, 0:2]
    return out, x


# --- agent/safety.py, main at 0f5b416: how the constraint rows and the QP were built, one np.vstack per part ---

def _joined(x, y):
    return Constraints(np.vstack([x.a, y.a]), np.concatenate([x.b, y.b]))


def _outside(points, others, need, m, u_brake, share, reach):
    d = points - others
    dist = np.maximum(np.hypot(d[..., 0], d[..., 1]), 1e-9)
    deficit = share * (need - dist)  # > 0: braking alone would come closer than `need`
    keep = deficit > -m[None, :] * reach
    if not keep.any():
        return Constraints.empty()
    n = d[keep] / dist[keep][:, None]
    rhs = n @ u_brake + deficit[keep] / np.broadcast_to(m, keep.shape)[keep]
    return Constraints(n, np.minimum(rhs, n @ u_brake))


def braking_trajectories(scene):  # SafetyScene's base and v_next
    steps = len(scene.m) - 1
    rows, _ = braking_rows(scene.drone.dt, scene.drone.alpha, scene.params.brake_gain, steps)
    fx, _ = discrete_model(scene.drone.dt, scene.drone.alpha)
    return np.einsum("sj,njd->nsd", rows, scene.axes), np.einsum("j,njd->nd", fx[2, [0, 2, 4]], scene.axes)


def hard_constraints(scene: SafetyScene, row: int) -> Constraints:
    p, d = scene.params, scene.drone
    base, m, ub, r = scene.base[row], scene.m, scene.u_brake[row], scene.radii[row]
    reach = d.a_max + float(np.hypot(*ub))  # the most any admissible input differs from braking
    out = Constraints.empty()
    if len(scene.static_radii):
        centers = np.broadcast_to(scene.static_centers[:, None, :], (len(scene.static_radii),) + base.shape)
        need = (scene.static_radii + r + p.safety_gap)[:, None]
        out = _joined(out, _outside(np.broadcast_to(base, centers.shape), centers, need, m, ub, 1.0, reach))
    others = np.arange(len(scene.radii)) != row
    if others.any():
        theirs = scene.base[others]
        need = (scene.radii[others] + r + p.safety_gap)[:, None]
        out = _joined(out, _outside(np.broadcast_to(base, theirs.shape), theirs, need, m, ub, p.pair_share, reach))
    normals, inner = input_polygon()  # the speed envelope: braking never needs more than the attitude limit
    speed_room = SPEED_CAP * inner - normals @ scene.v_next[row]
    binds = speed_room < scene.g_v * d.a_max
    if binds.any():  # -d . (v_next + g u) >= -cap: never faster than SPEED_CAP (and never asking more than braking)
        rows = -normals[binds]
        rhs = -speed_room[binds] / scene.g_v
        out = _joined(out, Constraints(rows, np.minimum(rhs, rows @ ub)))
    w, h = scene.arena
    lo, hi = r + p.safety_gap, np.array([w, h]) - r - p.safety_gap
    for axis in (0, 1):  # walls: x >= lo, x <= w - lo (and y), exactly linear
        for sign, bound in ((1.0, lo), (-1.0, hi[axis])):
            deficit = sign * (bound - base[:, axis])
            keep = deficit > -m * reach
            if keep.any():
                n = np.zeros((int(keep.sum()), 2))
                n[:, axis] = sign
                rhs = sign * ub[axis] + deficit[keep] / m[keep]
                out = _joined(out, Constraints(n, np.minimum(rhs, sign * ub[axis])))
    return out


def moving_constraints(scene: SafetyScene, row: int, modes: dict[int, tuple]) -> tuple[list[Constraints], dict]:
    p, d = scene.params, scene.drone
    if not len(scene.moving_radii):
        return [], {}
    samples = min(max(int(round(p.moving_horizon / d.dt)), 1), len(scene.m) - 1)
    base = scene.base[row, :samples]  # (S, 2): the samples at t = dt .. S dt
    m = scene.m[:samples]
    ub = scene.u_brake[row]
    rel = base[:, None, :] - scene.moving_tracks[:samples]  # (S, Mm, 2)
    dist = np.maximum(np.hypot(rel[..., 0], rel[..., 1]), 1e-9)
    need = scene.moving_radii + scene.radii[row] + p.safety_gap
    threat = ((need[None, :] - dist) > -m[:, None] * 2 * d.a_max).any(axis=0)
    out, chosen = [], {}
    for k in np.flatnonzero(threat):
        key = int(scene.moving_index[k])
        mode = modes.get(key) or classify(scene, row, k)
        chosen[key] = mode
        if mode[0] == "facing":
            n = rel[:, k] / dist[:, k, None]
            short = need[k] - dist[:, k]  # m, how much the braking trajectory falls short at each sample
            keep = short > -m * 2 * d.a_max
        else:  # only the samples at which the obstacle is alongside need the offset
            normal = np.array(mode[1])
            along = rel[:, k] @ np.array([normal[1], -normal[0]])
            n = np.broadcast_to(normal, (len(m), 2))
            short = need[k] - rel[:, k] @ normal
            keep = (short > -m * 2 * d.a_max) & (np.abs(along) < need[k] + m * 2 * d.a_max)
        if keep.any():
            asked = n[keep] @ ub + short[keep] / m[keep]
            # what no input can give asks for the most any can: away at nearly full tilt
            out.append(Constraints(n[keep].copy(), np.minimum(asked, SOFT_CAP * d.a_max), m[keep], asked))
    return out, chosen


def escapes(scene: SafetyScene, row: int, hard: Constraints) -> tuple[np.ndarray, np.ndarray]:
    p, d = scene.params, scene.drone
    steps = len(scene.m) - 1
    r, m = maneuver_rows(d.dt, d.alpha, p.brake_gain, steps, ESCAPE_HOLDS)
    ang = 2 * np.pi * np.arange(ESCAPE_DIRECTIONS) / ESCAPE_DIRECTIONS
    unit = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    u = np.vstack([f * d.a_max * unit for f in ESCAPE_TILTS])  # (U, 2)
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
    radius = scene.radii[row] + scene.params.safety_gap
    margin = np.full(pos.shape[:2], np.inf)
    if len(scene.moving_radii):
        dd = pos[:, :, :, None, :] - scene.moving_tracks[None, None]
        gap = np.hypot(dd[..., 0], dd[..., 1]) - scene.moving_radii - radius
        margin = np.minimum(margin, gap.min(axis=(2, 3)))
    if len(scene.static_radii):
        dd = pos[:, :, :, None, :] - scene.static_centers
        margin = np.minimum(margin, (np.hypot(dd[..., 0], dd[..., 1]) - scene.static_radii - radius).min(axis=(2, 3)))
    others = np.arange(len(scene.radii)) != row
    if others.any():
        dd = pos[:, :, :, None, :] - scene.base[others, :-1].transpose(1, 0, 2)[None, None]
        margin = np.minimum(margin, (np.hypot(dd[..., 0], dd[..., 1]) - scene.radii[others] - radius).min(axis=(2, 3)))
    w, h = scene.arena
    walls = np.stack([pos[..., 0], w - pos[..., 0], pos[..., 1], h - pos[..., 1]], axis=-1) - radius
    margin = np.minimum(margin, walls.min(axis=(2, 3)))
    return margin


def solve(u_nominal: np.ndarray, hard: Constraints, soft: list[Constraints], u_brake: np.ndarray, a_max: float,
          weight: float) -> np.ndarray | None:
    normals, inner = input_polygon()
    radius = max(a_max, float(np.hypot(*u_brake)) / inner)
    nf = len(soft)
    nv = 2 + nf
    g = 2.0 * np.diag([1.0, 1.0] + [weight] * nf)
    a0 = np.zeros(nv)
    a0[:2] = 2.0 * u_nominal
    c = [np.hstack([hard.a, np.zeros((len(hard.b), nf))]), np.hstack([-normals, np.zeros((len(normals), nf))])]
    b = [hard.b - TOLERANCE, np.full(len(normals), -radius * inner)]
    for f, family in enumerate(soft):
        slack = np.zeros((len(family.b), nf))
        slack[:, f] = 1.0
        c.append(np.hstack([family.a, slack]))
        b.append(family.b)
    if nf:
        c.append(np.hstack([np.zeros((nf, 2)), np.eye(nf)]))
        b.append(np.zeros(nf))
    x = solve_qp(g, a0, np.vstack(c), np.concatenate(b))
    return None if x is None else x[:2]


def _close(u, v):
    return np.allclose(u, v, atol=1e-9)


# --- agent/avoidance.py and Forecast.interacts, main at 7bee8d2: the beta term and the look-ahead test in numpy ---

def virtual_agents(
    q: np.ndarray,
    p: np.ndarray,
    centers: np.ndarray,
    radii: np.ndarray,
    velocities: np.ndarray,
    arena: tuple[float, float],
) -> tuple[np.ndarray, np.ndarray]:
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
    d = np.linalg.norm(q[..., None, :] - centers, axis=-1) - radii
    w, h = arena
    walls = np.stack([q[..., 0], w - q[..., 0], q[..., 1], h - q[..., 1]], axis=-1)
    return np.concatenate([d, walls], axis=-1)


def comes_within(points, centers, radii, limit, arena=None, which=None):
    if arena is not None:
        return bool(np.any(surface_distances(points, centers, radii, arena) < limit))
    which = np.ones(len(radii), dtype=bool) if which is None else which
    d = np.linalg.norm(centers[:, which] - points[:, None], axis=-1) - radii[which]
    return bool(np.any(d < limit))


def evasion_step(plan, free, v_free, m, mv, centers, need, own, arena, hard, u_nominal, a_max):  # main at e231943: the rows in numpy
    """One linearisation of `evasion`: min |U - u_nominal|^2 EVASION_WEIGHT + s^2 over the plan's inputs U (K, 2)
    and a shortfall s >= 0, every sample of the trajectory within EVASION_REACH of something kept behind the
    tangent half-plane at it, EVASION_TARGET - s beyond its clearance. None if the solver refuses."""
    k_seg = len(plan)
    nv = 2 * k_seg + 1
    traj = free + m @ plan
    rows, rhs = [], []
    d = traj[:, None, :] - centers
    dist = np.maximum(np.hypot(d[..., 0], d[..., 1]), 1e-9)
    s_idx, t_idx = np.nonzero(dist - need < EVASION_REACH)
    if len(s_idx):
        n = d[s_idx, t_idx] / dist[s_idx, t_idx, None]
        a = np.zeros((len(s_idx), nv))
        a[:, : 2 * k_seg] = (m[s_idx][:, :, None] * n[:, None, :]).reshape(len(s_idx), -1)
        a[:, -1] = 1.0
        rows.append(a)
        rhs.append(need[t_idx] + EVASION_TARGET - np.einsum("ij,ij->i", n, free[s_idx] - centers[s_idx, t_idx]))
    w, h = arena
    for axis, size in ((0, w), (1, h)):
        for sign, bound in ((1.0, own), (-1.0, own - size)):  # sign * x >= bound
            near = np.flatnonzero(sign * traj[:, axis] - bound < EVASION_REACH)
            if len(near):
                a = np.zeros((len(near), nv))
                a[:, axis : 2 * k_seg : 2] = sign * m[near]
                a[:, -1] = 1.0
                rows.append(a)
                rhs.append(bound + EVASION_TARGET - sign * free[near, axis])
    normals, inner = input_polygon()
    for k in range(k_seg):  # every input within the attitude limit, every segment's end within SPEED_CAP
        a = np.zeros((len(normals), nv))
        a[:, 2 * k : 2 * k + 2] = -normals
        rows.append(a)
        rhs.append(np.full(len(normals), -a_max * inner))
        end = min((k + 1) * EVASION_HOLD, len(m)) - 1
        a = np.zeros((len(normals), nv))
        a[:, : 2 * k_seg] = -(mv[end][None, :, None] * normals[:, None, :]).reshape(len(normals), -1)
        rows.append(a)
        rhs.append(-SPEED_CAP * inner + normals @ v_free[end])
    if len(hard.b):  # the first input meets every hard row
        a = np.zeros((len(hard.b), nv))
        a[:, :2] = hard.a
        rows.append(a)
        rhs.append(hard.b - TOLERANCE)
    slack = np.zeros((1, nv))
    slack[0, -1] = 1.0
    rows.append(slack)
    rhs.append(np.zeros(1))
    g = np.diag([2.0 * EVASION_WEIGHT] * (2 * k_seg) + [2.0])
    a0 = np.zeros(nv)
    a0[: 2 * k_seg] = 2.0 * EVASION_WEIGHT * np.tile(u_nominal, k_seg)
    x = solve_qp(g, a0, np.vstack(rows), np.concatenate(rhs))
    return None if x is None else x[: 2 * k_seg].reshape(k_seg, 2)


def trajectory_margin(points, centers, need, arena, own):  # main at 6825b3b: numpy
    d = points[:, None, :] - centers
    gap = np.hypot(d[..., 0], d[..., 1]) - need
    w, h = arena
    walls = np.stack([points[:, 0], w - points[:, 0], points[:, 1], h - points[:, 1]], axis=-1) - own
    return float(min(gap.min(initial=np.inf), walls.min()))


def slot_blocking(centre, tracks, radii, radius, cos_ang, sin_ang, clearance):
    """agent/formation.py's rotation, every slot of every turn against every obstacle at every instant."""
    ang_xy = np.stack([cos_ang, sin_ang], -1)  # (C, N, 2)
    slots = centre[None, None] + radius * ang_xy[:, :, None]  # (C, N, T, 2)
    gap = np.hypot(*np.moveaxis(slots[:, :, :, None] - tracks[None, None], -1, 0)) - radii
    return np.maximum(clearance - gap.min(axis=(2, 3)), 0.0)
