"""The reservation table (pure: no clock, no I/O): who holds which (layer, cell) slots in a planning round.

A round is one control tick's planning (Algorithm 2 is run afresh each tick and "reset" after it, step 6), so
claims of an older round are dropped as soon as a newer round is claimed. A claim that would double-book a slot
or swap cells with an existing claim of the round is refused. The coordinator puts this object behind a Zenoh
queryable; in-process the loop uses it directly.
"""

from __future__ import annotations

import numpy as np

from agent.planner import Claim, conflicts


class ReservationTable:
    def __init__(self) -> None:
        self._round: int | None = None
        self._claims: dict[int, Claim] = {}

    @property
    def round_id(self) -> int | None:
        return self._round

    def claims(self, round_id: int, before: tuple | None = None) -> list[Claim]:
        if round_id != self._round:
            return []
        out = sorted(self._claims.values(), key=lambda c: c.priority)
        if before is not None:
            out = [c for c in out if c.priority < before]
        return out

    def claim(self, round_id: int, agent_id: int, priority: tuple, cells: np.ndarray) -> bool:
        if self._round is not None and round_id < self._round:
            return False
        if round_id != self._round:
            self._round = round_id
            self._claims = {}
        cells = np.asarray(cells, dtype=np.int64)
        for other in self._claims.values():
            if other.agent_id != agent_id and conflicts(cells, other.cells):
                return False
        self._claims[agent_id] = Claim(int(agent_id), tuple(priority), cells)
        return True

    def claim_prefix(self, round_id: int, agent_id: int, priority: tuple, cells: np.ndarray) -> int:
        """Claim a predicted path, or if part of it is taken, its longest free prefix; returns the layers booked."""
        cells = np.asarray(cells, dtype=np.int64)
        if self.claim(round_id, agent_id, priority, cells):
            return len(cells)
        taken = [c for c in self.claims(round_id) if c.agent_id != agent_id]
        for n in range(len(cells) - 1, 0, -1):
            if not any(conflicts(cells[:n], c.cells) for c in taken):
                return n if self.claim(round_id, agent_id, priority, cells[:n]) else 0
        return 0

    def release(self, agent_id: int) -> None:
        self._claims.pop(int(agent_id), None)
