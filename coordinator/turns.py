"""Turns in a planning round (pure: no clock, no I/O): the reservation table's claims are granted strictly in
priority order, which is what the in-process loop does by sorting, so every process layout plans the same.

A round is one world tick of one episode. Its members are the hunting agents of that tick's world state (the
shell feeds every world state in, `world`): an op for a round whose world state never came (a far-future
round), of another episode, or from an agent that is not a member is refused without touching anything
(`problem`), and so is a claim whose cells leave the grid. Each op of a member waits until it is that agent's
turn: the best-ranked member that is not done yet, known once every member has said something this round (its
priority comes with its first op). A dead or silent member is dropped from the round by the shell
(liveliness, or the realtime deadline); in realtime a member skipped for silence is skipped at once in the
rounds after (`quiet`) until it speaks again, so one silent agent does not cost every round the deadline; a
skipped member is listed to the planners as encircling (0, id), so its predicted path is still kept clear.

Every closed round leaves a `RoundRecord` in `records` (the shell publishes it): members, priorities, every
op taken and its answer, the skips, the claims booked.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from agent.messages import ClaimOp
from agent.planner import ENCIRCLE_CLASS, off_grid
from coordinator.messages import MAX_DECISIONS, Decision, Grant, RoundRecord
from coordinator.table import ReservationTable

KEEP_TICKS = 64  # world states remembered (their members and arena), for late ops in realtime
AHEAD = 2  # ticks: an op this far beyond the newest world state may have overtaken it (it waits); further: refused


class Rounds:
    def __init__(self, episode: int = 0, coordinator: int = 0, lockstep: bool = True) -> None:
        self.episode, self.coordinator, self.lockstep = episode, coordinator, lockstep
        self.table = ReservationTable()
        self.round: int | None = None
        self.members: set[int] = set()
        self.priority: dict[int, tuple] = {}
        self.finished: set[int] = set()
        self.queue: dict[int, list] = defaultdict(list)  # agent -> [(op, token, arrived)]
        self.holder: int | None = None
        self.refused = 0
        self.worlds: dict[int, tuple[set, tuple]] = {}  # tick -> (members, arena)
        self.quiet: set[int] = set()  # realtime: skipped for silence, not heard since
        self.records: list[RoundRecord] = []  # closed rounds, for the shell to publish (with its drop counts)
        self._started = 0.0
        self._round_members: tuple[int, ...] = ()
        self._decisions: list[Decision] = []
        self._skipped: list[tuple[int, str]] = []
        self._recorded = True

    def world(self, tick: int, members, arena: tuple[float, float]) -> None:
        """The world published `tick` with these hunting agents (those the shell also knows alive)."""
        self.worlds[tick] = (set(int(m) for m in members), tuple(arena))
        for old in [t for t in self.worlds if t <= tick - KEEP_TICKS]:
            del self.worlds[old]

    def problem(self, op: ClaimOp) -> str | None:
        """Why an op cannot be taken at all (counted as dropped by the shell), or None; "early round" for an op
        that may have overtaken the world state of its round (the shell lets it wait)."""
        if op.episode != self.episode:
            return "other episode"
        if self.round is not None and op.round < self.round:
            return None  # a late op: refused as an old round
        w = self.worlds.get(op.round)
        if w is None:
            # before the episode's first state, its tick 0 is the one that may be on its way
            latest = max(self.worlds, default=-1)
            return "early round" if latest < op.round <= latest + AHEAD else "unknown round"
        if op.agent_id not in w[0]:
            return "not a member"
        if op.op == "claim" and off_grid(np.asarray(op.cells), w[1], op.cell):
            return "bad cells"
        return None

    def refusal(self, op: ClaimOp, reason: str) -> Grant:
        return Grant(op.round, False, episode=self.episode, coordinator=self.coordinator, reason=reason)

    def handle(self, op: ClaimOp, token=None, now: float = 0.0) -> list[tuple[object, Grant]]:
        """Take one op without a `problem` (`token` names the query to answer, None for a put) at time `now`
        (s); returns the answers now due."""
        out: list[tuple[object, Grant]] = []
        self.quiet.discard(op.agent_id)
        if self.round is not None and op.round < self.round:
            return self._refuse(op, token, "old round", now, now)
        if self.round is None or op.round > self.round:
            out += self._new_round(op.round, now)
        if op.agent_id not in self.members or op.agent_id in self.finished:
            return out + self._refuse(op, token, "not in the round", now, now)
        self.priority[op.agent_id] = tuple(op.priority)
        self.queue[op.agent_id].append((op, token, now))
        return out + self._advance(now)

    def drop(self, agent_id: int, release: bool = True, why: str = "gone", now: float = 0.0) -> list[tuple[object, Grant]]:
        """An agent left (dead: its claims are freed, it is a member of no later round either) or is skipped
        this round (release=False; `why`: "silent" makes it quiet, "slow turn")."""
        out = []
        for op, token, arrived in self.queue.pop(agent_id, []):
            out += self._refuse(op, token, "not in the round", arrived, now)
        if agent_id in self.members and agent_id not in self.finished:
            self._skipped.append((agent_id, why))
        self.members.discard(agent_id)
        if release:
            self.table.release(agent_id)
            for members, _ in self.worlds.values():
                members.discard(agent_id)
        elif why == "silent" and not self.lockstep:
            self.quiet.add(agent_id)
        if self.holder == agent_id:
            self.holder = None
        return out + self._advance(now)

    def silent(self) -> set[int]:
        """Members that have not said anything this round."""
        return self.members - set(self.priority)

    def reset(self, now: float = 0.0) -> list[tuple[object, Grant]]:
        """Forget the rounds (the lease ran out with no new round); the world states stay."""
        out = self._flush("reset", now)
        self._close(complete=False)
        self.table = ReservationTable()
        self.round, self.members, self.priority, self.finished, self.holder = None, set(), {}, set(), None
        return out

    def _flush(self, reason: str, now: float) -> list:
        out = []
        for agent in list(self.queue):
            for op, token, arrived in self.queue.pop(agent):
                out += self._refuse(op, token, reason, arrived, now)
        return out

    def _new_round(self, round_id: int, now: float) -> list:
        out = self._flush("old round", now)
        self._close(complete=False)
        self.round = round_id
        self.members = set(self.worlds[round_id][0])
        self.priority, self.finished, self.holder = {}, set(), None
        self._started, self._round_members, self._decisions, self._skipped = now, tuple(sorted(self.members)), [], []
        self._recorded = False
        for agent in sorted(self.quiet & self.members):
            self.members.discard(agent)
            self._skipped.append((agent, "quiet"))
        return out

    def _advance(self, now: float) -> list:
        out = []
        while True:
            if self.holder is None:
                waiting = self.members - self.finished
                if not waiting:
                    self._close(complete=True)
                    return out
                if any(a not in self.priority for a in waiting):
                    return out
                self.holder = min(waiting, key=lambda a: self.priority[a])
            agent = self.holder
            pending = self.queue.get(agent)
            if not pending:
                return out
            op, token, arrived = pending.pop(0)
            if op.op == "turn":
                # a skipped member is taken to encircle: its predicted path is still kept clear
                prios = tuple(sorted([self.priority[a] for a in self.members if a in self.priority]
                                     + [(ENCIRCLE_CLASS, a) for a, _ in self._skipped]))
                grant = Grant(self.round, True, tuple(self.table.claims(self.round)), prios, self.episode, self.coordinator)
            elif op.op == "claim":
                booked = self.table.claim(self.round, agent, op.priority, np.asarray(op.cells, dtype=np.int64).reshape(-1, 2))
                grant = Grant(self.round, booked, episode=self.episode, coordinator=self.coordinator,
                              reason="" if booked else "refused claim")
                if not booked:
                    self.refused += 1  # a put's refusal is only counted: its sender took it as booked
            else:  # done
                self.finished.add(agent)
                self.holder = None
                grant = Grant(self.round, True, episode=self.episode, coordinator=self.coordinator)
            self._decide(op, arrived, now, grant.ok, grant.reason)
            if token is not None:
                out.append((token, grant))

    def _refuse(self, op: ClaimOp, token, reason: str, arrived: float, now: float) -> list:
        self.refused += 1
        self._decide(op, arrived, now, False, reason)
        return [] if token is None else [(token, self.refusal(op, reason))]

    def _decide(self, op: ClaimOp, arrived: float, now: float, ok: bool, reason: str) -> None:
        if len(self._decisions) < MAX_DECISIONS and not self._recorded:
            t0 = self._started
            self._decisions.append(Decision(op.agent_id, op.op, max(0.0, 1e3 * (arrived - t0)),
                                            max(0.0, 1e3 * (now - t0)), ok, reason))

    def _close(self, complete: bool) -> None:
        if self._recorded or self.round is None:
            return
        self._recorded = True
        self.records.append(RoundRecord(
            self.episode, self.round, self.coordinator, self._round_members, tuple(sorted(self.priority.values())),
            tuple(self._decisions), tuple(self._skipped), tuple(self.table.claims(self.round)), complete, self.refused,
        ))
