"""Scoring an episode from the world states alone: capture (eqs. 8-9), collisions, separations, path length.

Capture needs no knowledge of the agents' angle assignment: an agent is "in the ring" when its radius is within
eps_r of r_d and its angle within eps_phi of one of the N slots k 2 pi / N; the swarm has captured when every
agent is in the ring and no two share a slot (eps_phi < pi / N makes the slot unambiguous). Two capture times:
`capture_time`, ours, the first instant every agent is in the ring at once, and `capture_time_first_entry`, the
paper's (Sec. II-B: T_i,c is "when agent i satisfies both bounds"), the largest over the agents of the first
time each one was in the ring.
A formation that may turn (our extension, `ring_turn`, the default) is scored both ways: `*_fixed` with the
slots at k 2 pi / N as eq. 9 has them, `*_turning` with the slots at theta + k 2 pi / N for any one theta
(`turned_ring_membership`); the turned ring's first entry is the earliest time by which every agent has been in
its slot of one and the same turned ring (theta on a grid of `THETA_STEPS` per eps_phi, and at most the turned
capture). Each has its clean flag, captured with no collision up to then (and through `hold` seconds
after, as the episode runs on after capture), so a formation that may turn is not charged for time spent
waiting for slots it does not aim at; `clean_first_entry` is the same on the paper's metric (every agent has
been in the ring, with no collision up to the last one's entry and through `hold`). The headline `captured`,
`capture_time`, `capture_time_first_entry`, `clean` and `clean_first_entry` are the criterion the episode is
judged on, as is `agent_capture_times`: the turned ring's with `Scorer(turning=True)`, else the fixed slots'.
A collision is an event: a pair (agent-agent, agent-obstacle, agent-wall) that goes from apart to overlapping
(distance below the sum of radii, or the agent's disc crossing the arena boundary).
"""

from __future__ import annotations

import math

import numpy as np

from world.messages import WorldState

THETA_STEPS = 8  # turns of the ring tried per eps_phi for the turned ring's first entries


class Scorer:
    def __init__(self, hold: float = 0.0, turning: bool = False) -> None:
        self.hold = hold  # s after a capture whose collisions still make it unclean
        self.turning = turning  # the episode is judged on the turned ring: its membership every tick
        self.in_turned_ring_now = False  # current every tick with `turning`; else only until the turned capture
        self.capture_time: float | None = None
        self.capture_time_turning: float | None = None
        self.collisions_by_turning: int | None = None  # collisions up to the turned ring's capture + hold
        self.agent_capture_times: dict[int, float] = {}
        self.collisions = 0
        self.collision_log: list[tuple[float, str, int, int]] = []
        self.min_agent_separation = math.inf  # centre to centre
        self.min_agent_clearance = math.inf  # surface to surface
        self.min_obstacle_clearance = math.inf  # surface to surface
        self.min_wall_clearance = math.inf
        self.path_length: dict[int, float] = {}
        self._last_pos: dict[int, np.ndarray] = {}
        self._touching: set[tuple[str, int, int]] = set()
        self._members: tuple[int, ...] = ()
        self.in_ring_now = False
        self._turned_entry: dict[int, np.ndarray] = {}  # by agent id: first time in each turned ring's slot
        self._turned_n = 0  # the agent count the turns above are for

    def update(self, w: WorldState) -> None:
        pos = w.agent_states[:, 0:2]
        ids = [int(a) for a in w.agent_ids]
        self._members = tuple(ids)
        for i, a in enumerate(ids):
            if a in self._last_pos:
                self.path_length[a] = self.path_length.get(a, 0.0) + float(np.linalg.norm(pos[i] - self._last_pos[a]))
            else:
                self.path_length.setdefault(a, 0.0)
            self._last_pos[a] = pos[i].copy()
        touching: set[tuple[str, int, int]] = set()
        n = len(ids)
        if n > 1:
            d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
            iu = np.triu_indices(n, 1)
            sep = d[iu]
            clear = sep - (w.agent_radii[:, None] + w.agent_radii[None])[iu]
            self.min_agent_separation = min(self.min_agent_separation, float(sep.min()))
            self.min_agent_clearance = min(self.min_agent_clearance, float(clear.min()))
            for k in np.flatnonzero(clear < 0):
                touching.add(("agent", ids[iu[0][k]], ids[iu[1][k]]))
        if len(w.obstacle_radii) and n:
            gap = np.linalg.norm(pos[:, None] - w.obstacle_positions[None], axis=-1) - w.agent_radii[:, None] - w.obstacle_radii[None]
            self.min_obstacle_clearance = min(self.min_obstacle_clearance, float(gap.min()))
            for i, k in zip(*np.nonzero(gap < 0)):
                touching.add(("obstacle", ids[i], int(k)))
        if n:
            width, height = w.arena
            walls = np.stack([pos[:, 0], width - pos[:, 0], pos[:, 1], height - pos[:, 1]], axis=1) - w.agent_radii[:, None]
            self.min_wall_clearance = min(self.min_wall_clearance, float(walls.min()))
            for i, k in zip(*np.nonzero(walls < 0)):
                touching.add(("wall", ids[i], int(k)))
        for event in sorted(touching - self._touching):
            self.collisions += 1
            self.collision_log.append((w.time, *event))
        self._touching = touching
        per_turn = slot_members(pos, w.target_position, w.ring, self._thetas(w, n))  # turn 0: eq. 9's slots
        ok = per_turn[:, 0]
        for i, a in enumerate(ids):
            if ok[i] and a not in self.agent_capture_times:
                self.agent_capture_times[a] = w.time
        self.in_ring_now = bool(n) and bool(ok.all())
        if self.in_ring_now and self.capture_time is None:
            self.capture_time = w.time
        if self.turning or self.capture_time_turning is None:
            self.in_turned_ring_now = self.in_ring_now or turned_ring_membership(w)
        if self.capture_time_turning is None and self.in_turned_ring_now:
            self.capture_time_turning = w.time
        self._turned_entries(per_turn, ids, w.time)
        if (self.collisions_by_turning is None and self.capture_time_turning is not None
                and w.time - self.capture_time_turning >= self.hold - 1e-9):
            self.collisions_by_turning = self.collisions

    def _turned_entries(self, per_turn: np.ndarray, ids: list[int], time: float) -> None:
        if len(ids) != self._turned_n:  # a new ring spacing: the old turns mean nothing for it
            self._turned_entry, self._turned_n = {}, len(ids)
        for i, a in enumerate(ids):
            first = self._turned_entry.setdefault(a, np.full(per_turn.shape[1], math.inf))
            first[per_turn[i] & ~np.isfinite(first)] = time

    @staticmethod
    def _thetas(w: WorldState, n: int) -> np.ndarray:
        """The turns tried, from 0 (eq. 9's slots) to a slot spacing."""
        return np.arange(0.0, 2 * math.pi / max(n, 1), w.ring.eps_phi / THETA_STEPS)

    def turned_entries(self) -> dict[int, float]:
        """Each hunting agent's first time in its slot of the best turn of the ring: the turn most agents have
        been in, of those the one whose last agent came first (the paper's T_i,c for a ring that may turn).
        Never later than the turned capture, at which every agent was in its slot of the exact turn (which the
        grid of turns may miss by a fraction of eps_phi)."""
        members = [a for a in self._members if a in self._turned_entry] if len(self._members) == self._turned_n else []
        if not members:
            return {}
        first = np.array([self._turned_entry[a] for a in members])  # (agents, turns)
        entered = np.isfinite(first).sum(axis=0)
        latest = np.where(np.isfinite(first), first, -np.inf).max(axis=0)
        column = first[:, int(np.lexsort((latest, -entered))[0])]
        if self.capture_time_turning is not None:
            column = np.minimum(column, self.capture_time_turning)
        return {a: float(t) for a, t in zip(members, column) if math.isfinite(t)}

    def first_entry_turning(self, entries: dict[int, float]) -> float | None:
        if not self._members or set(self._members) - set(entries):
            return None
        return round(max(entries.values()), 6)

    def _collisions_by(self, time: float) -> int:
        return sum(1 for c in self.collision_log if c[0] <= time + self.hold + 1e-9)

    def summary(self) -> dict:
        def num(x: float) -> float | None:
            return None if not math.isfinite(x) else round(float(x), 6)

        first_entry = None  # over the agents hunting at the end (one that left never holds it back)
        if self._members and set(self._members) <= set(self.agent_capture_times):
            first_entry = round(max(self.agent_capture_times[a] for a in self._members), 6)
        fixed = (self.capture_time, first_entry, self.collisions)
        turned_entries = self.turned_entries()
        turned = (self.capture_time_turning, self.first_entry_turning(turned_entries),
                  self.collisions if self.collisions_by_turning is None else self.collisions_by_turning)
        both = {}
        for suffix, (at, first, collisions) in (("_fixed", fixed), ("_turning", turned)):
            both.update({
                "captured" + suffix: at is not None,
                "capture_time" + suffix: None if at is None else round(at, 6),
                "capture_time_first_entry" + suffix: first,
                "clean" + suffix: at is not None and collisions == 0,
                "clean_first_entry" + suffix: first is not None and self._collisions_by(first) == 0,
            })
        own = "_turning" if self.turning else "_fixed"  # the headline: the capture the episode is judged on
        times = {suffix: {str(a): round(t, 6) for a, t in sorted(entries.items())}
                 for suffix, entries in (("_fixed", self.agent_capture_times), ("_turning", turned_entries))}
        return {
            **{key: both[key + own] for key in ("captured", "capture_time", "capture_time_first_entry", "clean",
                                                "clean_first_entry")},
            **both,
            "agent_capture_times": times[own],
            "agent_capture_times_fixed": times["_fixed"],
            "agent_capture_times_turning": times["_turning"],
            "path_length": round(sum(self.path_length.values()), 6),
            "agent_path_lengths": {str(a): round(v, 6) for a, v in sorted(self.path_length.items())},
            "min_agent_separation": num(self.min_agent_separation),
            "min_agent_clearance": num(self.min_agent_clearance),
            "min_obstacle_clearance": num(self.min_obstacle_clearance),
            "min_wall_clearance": num(self.min_wall_clearance),
            "collisions": self.collisions,
            "collision_kinds": {k: sum(1 for c in self.collision_log if c[1] == k) for k in ("agent", "obstacle", "wall")},
        }


def ring_membership(w: WorldState) -> np.ndarray:
    """Per agent: within the ring tolerances of some slot, and that slot not shared with another agent."""
    return members(w.agent_states[:, 0:2], w.target_position, w.ring)


def members(positions: np.ndarray, target: np.ndarray, ring) -> np.ndarray:
    """`ring_membership` for agent positions (N, 2) about a target (2,) and a Ring."""
    return slot_members(positions, target, ring, np.zeros(1))[:, 0]


def slot_members(positions: np.ndarray, target: np.ndarray, ring, thetas: np.ndarray) -> np.ndarray:
    """(N, len(thetas)): agent i within the ring tolerances of a slot theta + k 2 pi / N that no other agent
    shares, for each turn theta of the ring (theta 0: eq. 9's slots)."""
    n = len(positions)
    if n == 0:
        return np.zeros((0, len(thetas)), dtype=bool)
    d = positions - target
    near = np.abs(np.hypot(d[:, 0], d[:, 1]) - ring.radius) <= ring.eps_r  # (N,)
    rel = np.arctan2(d[:, 1], d[:, 0])[:, None] - thetas[None]  # (N, T)
    spacing = 2 * math.pi / n
    slot = np.round(rel / spacing)
    ok = near[:, None] & (np.abs(rel - slot * spacing) <= ring.eps_phi)
    slot = (slot.astype(np.int64) % n) + n * np.arange(len(thetas))[None]  # one slot number per (turn, slot)
    counts = np.bincount(slot[ok], minlength=n * len(thetas))
    return ok & (counts[slot] == 1)


def turned_ring_membership(w: WorldState) -> bool:
    """Every agent within eps_r of the ring and within eps_phi of a distinct slot theta + k 2 pi / N, for one
    theta: the capture criterion of a formation that may turn."""
    n = len(w.agent_ids)
    if n == 0:
        return False
    d = w.agent_states[:, 0:2] - w.target_position
    if np.any(np.abs(np.hypot(d[:, 0], d[:, 1]) - w.ring.radius) > w.ring.eps_r):
        return False
    phi = np.arctan2(d[:, 1], d[:, 0])
    spacing = 2 * math.pi / n
    for theta in phi + w.ring.eps_phi * (1 - 1e-9):  # if the arcs of allowed theta meet, one's right end is in all
        k = np.round((phi - theta) / spacing)
        if np.all(np.abs(phi - theta - k * spacing) <= w.ring.eps_phi) and len(set((k % n).astype(int))) == n:
            return True
    return False
