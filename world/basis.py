"""The angle assignment's basis: the agent and target positions the world publishes so that every agent runs
the Hungarian algorithm on the same input and all agree. Taken when the set of hunting agents changes, and taken
again when the hunt is jammed on the ring: every agent near the ring radius and all but still (relative to the
target) for `JAM_S`, without a capture.

An assignment made at the start can leave an agent on the wrong side of its neighbours from its slot: the
paper's total absolute angle difference ties many assignments and the Hungarian's pick often has two agents
cross, or an obstacle squeezes an agent between two others on the way in. At 20 agents the ring is then full
and it has no way past them. From the positions of then, the assignment matches the ring as it stands; where
every agent is within half a slot spacing of its slot it is the old one.
"""

from __future__ import annotations

import numpy as np

from world.scoring import members

JAM_BAND = 0.75  # m: an agent this close to the ring radius is at the ring
JAM_SPEED = 0.25  # m/s: an agent slower than this relative to the target is stuck
JAM_S = 3.0  # s with every agent at the ring and stuck, not captured, before the basis is taken again


class Basis:
    def __init__(self) -> None:
        self.members: tuple | None = None
        self.tick = 0
        self.agent_positions = np.zeros((0, 2))
        self.target_position = np.zeros(2)
        self.jammed_since: float | None = None
        self.retaken = 0  # times it was taken again for a jam

    def update(self, members_now: tuple, tick: int, time: float, states: np.ndarray, target: np.ndarray,
               target_velocity: np.ndarray, ring) -> None:
        """The basis for this tick's state: agent ids hunting, their states (N, >= 4: x, y, vx, vy), the target's
        position and velocity (2,)."""
        positions = states[:, 0:2]
        if members_now != self.members:
            self._take(members_now, tick, time, positions, target)
            return
        d, dv = positions - target, states[:, 2:4] - target_velocity
        stuck = len(positions) > 0 and bool(np.all(np.abs(np.hypot(d[:, 0], d[:, 1]) - ring.radius) < JAM_BAND)
                                            and np.all(np.hypot(dv[:, 0], dv[:, 1]) < JAM_SPEED))
        if not stuck or members(positions, target, ring).all():
            self.jammed_since = None
        elif self.jammed_since is None:
            self.jammed_since = time
        elif time - self.jammed_since >= JAM_S - 1e-9:
            self._take(members_now, tick, time, positions, target)
            self.retaken += 1
            self.jammed_since = time

    def _take(self, members_now, tick, time, positions, target) -> None:
        self.members, self.tick = members_now, tick
        self.agent_positions = np.array(positions, dtype=float).reshape(-1, 2)
        self.target_position = np.array(target, dtype=float).reshape(2)
        self.jammed_since = None
