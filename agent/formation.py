"""A ring that may turn (our extension, `Params.ring_turn`; the paper's slots are fixed multiples of 2 pi / N).

Moving obstacles cross the capture ring: with the slots fixed, all N are free at once only in short windows
(docs/results.md). Turning the whole formation, the slots keep their spacing and their assignment but move
together to where the obstacles predicted over the planner window leave them free. Every agent computes the
rotation from the world state alone, so all agree without a message: the rotation the agents near the ring
already hold (`held_rotation`), turned by at most half a slot spacing towards the clearest one, with a small
price on turning so a free formation stays where it is.
"""

from __future__ import annotations

import math

import numpy as np

from agent.dynamics import obstacle_tracks
from agent.encircle import wrap
from agent.kernels import floats, jit

CANDIDATES = 37  # rotations tried, evenly over +-half a slot spacing around the held one
LOOK_AHEAD = 3.0  # s over which a slot must stay free (the planner window t_w)
LOOK_STEP = 0.5  # s between the instants checked
NEAR_RING = 0.5  # m: agents within about this of the ring radius say where the formation is
TURN_PRICE = 0.02  # m/rad: turning by one radian costs as much as a slot 2 cm too close to an obstacle


def held_rotation(positions: np.ndarray, target: np.ndarray, phi_base: np.ndarray, r_d: float) -> float:
    """The rotation of the formation the agents hold now: the circular mean of each agent's angle from its
    unturned slot, weighted by how near the ring it is (0 while no agent is near it)."""
    d = positions - target
    r = np.hypot(d[:, 0], d[:, 1])
    offset = wrap(np.arctan2(d[:, 1], d[:, 0]) - phi_base)
    w = np.exp(-(((r - r_d) / NEAR_RING) ** 2))
    if w.sum() < 0.5:
        return 0.0
    return float(math.atan2(float(w @ np.sin(offset)), float(w @ np.cos(offset))))


def rotation(world, phi_base: np.ndarray, clearance: float, dt: float, tracks: np.ndarray | None = None) -> float:
    """The formation's rotation for this world state: `phi_base` + rotation are the desired angles. `clearance`
    is the surface gap a slot needs from every obstacle (the agent radius and a margin); `tracks` the obstacles'
    predicted centres each period over the look-ahead, if already known."""
    n = len(phi_base)
    if n == 0:
        return 0.0
    held = held_rotation(world.agent_states[:, 0:2], world.target_position, phi_base, world.ring.radius)
    if not len(world.obstacle_radii):
        return held
    spacing = 2 * math.pi / n
    delta = np.linspace(-spacing / 2, spacing / 2, CANDIDATES)
    per = max(int(round(LOOK_STEP / dt)), 1)
    steps = int(round(LOOK_AHEAD / dt))
    if tracks is None:
        tracks = obstacle_tracks(world.obstacle_positions, world.obstacle_velocities, world.obstacle_radii, world.arena, steps, dt)
    tracks = tracks[: steps + 1 : per]  # (T, M, 2)
    times = np.arange(len(tracks)) * per * dt
    centre = world.target_position[None] + times[:, None] * world.target_velocity[None]  # (T, 2)
    ang = held + delta[:, None] + phi_base[None]  # (C, N)
    blocked = slot_blocking(centre, floats(tracks), floats(world.obstacle_radii), float(world.ring.radius),
                            np.cos(ang), np.sin(ang), float(clearance))
    cost = blocked.sum(axis=1) + TURN_PRICE * np.abs(delta)
    return float(wrap(held + delta[int(np.argmin(cost))]))


@jit
def slot_blocking(centre, tracks, radii, radius, cos_ang, sin_ang, clearance):
    """(C, N) m by which slot n of turn c comes closer than `clearance` to an obstacle's surface at any of the
    instants: the slot at centre[t] + radius (cos_ang, sin_ang)[c, n], obstacle m at tracks[t, m] with radius
    radii[m]. An obstacle whose surface is `clearance` off the whole ring at an instant blocks no slot of any
    turn then (triangle inequality), so that instant of it is skipped, and so is a slot farther from it than the
    clearance (by the squared distance, before the square root); both with a margin, so rounding never skips
    one that counts, and a skipped one could only have left the slot unblocked."""
    n_t, n_m = tracks.shape[0], tracks.shape[1]
    pairs = np.empty((n_t * n_m, 2), dtype=np.int64)  # (instant, obstacle) near the ring then
    n_pairs = 0
    for t in range(n_t):
        for m in range(n_m):
            off = abs(np.hypot(tracks[t, m, 0] - centre[t, 0], tracks[t, m, 1] - centre[t, 1]) - radius) - radii[m]
            if off < clearance + 1e-9:
                pairs[n_pairs, 0], pairs[n_pairs, 1] = t, m
                n_pairs += 1
    reach2 = (radii + clearance + 1e-6) ** 2  # a slot farther than this (squared) from a centre is clear of it
    blocked = np.zeros(cos_ang.shape)
    for c in range(cos_ang.shape[0]):
        for k in range(cos_ang.shape[1]):
            least = np.inf
            for p in range(n_pairs):
                t, m = pairs[p, 0], pairs[p, 1]
                dx = centre[t, 0] + radius * cos_ang[c, k] - tracks[t, m, 0]
                dy = centre[t, 1] + radius * sin_ang[c, k] - tracks[t, m, 1]
                if dx * dx + dy * dy < reach2[m]:
                    least = min(least, np.hypot(dx, dy) - radii[m])
            blocked[c, k] = max(clearance - least, 0.0)
    return blocked
