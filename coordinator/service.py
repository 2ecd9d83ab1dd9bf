"""`hunt coordinator`: the reservation table behind Zenoh. Thin: every callback only queues its event; one
thread feeds them to `Rounds` (the pure turn order) and sends the answers, so no callback ever blocks.

Answers `<prefix>/coordinator/turn` and `<prefix>/coordinator/claim` queries, takes `claim` / `done` puts on
`<prefix>/agent/*/claim`, frees a dead agent's claims when its liveliness token goes, and holds a token of its
own (`<prefix>/alive/coordinator`) so agents know planning is available.
"""

from __future__ import annotations

import logging
import queue
import time

import numpy as np

from agent.messages import ClaimOp
from agent.planner import conflicts
from world.wire import MessageError
from coordinator.turns import Rounds
from tools.net import DropCounter, Keys, Shell, Stopper, open_session

log = logging.getLogger("hunt")


class Coordinator(Shell):
    def __init__(self, session, keys: Keys, lockstep: bool, silent_after: float, turn_timeout: float, lease: float) -> None:
        self.session, self.keys = session, keys
        self.lockstep = lockstep
        self.silent_after, self.turn_timeout, self.lease = silent_after, turn_timeout, lease
        self.rounds = Rounds()
        self.events: queue.Queue = queue.Queue()
        self.drops = DropCounter()
        self.round_started = self.last_op = self.holder_since = time.monotonic()
        self._seen_holder: int | None = None  # the turn holder at the last check, and since when it holds it
        self._entities = [
            session.declare_queryable(keys.turn, lambda q: self.events.put(("query", q))),
            session.declare_queryable(keys.claim, lambda q: self.events.put(("query", q))),
            session.declare_subscriber(keys.claims_ops, lambda s: self.events.put(("put", s))),
            session.liveliness().declare_subscriber(keys.alive_agents, lambda s: self.events.put(("alive", s))),
            session.liveliness().declare_token(keys.alive_coordinator),
        ]

    def serve(self, stopper: Stopper) -> None:
        while not stopper.stopped:
            try:
                kind, item = self.events.get(timeout=0.005)
            except queue.Empty:
                self._deadlines()
                continue
            self._answer(self._event(kind, item))
            self._deadlines()

    def _event(self, kind: str, item) -> list:
        if kind == "alive":
            agent = Keys.last_int(item.key_expr)
            if agent is not None and str(item.kind).endswith("DELETE"):
                log.info("agent %d left; its claims are freed", agent)
                return self.rounds.drop(agent)
            return []
        data = item.payload.to_bytes() if item.payload is not None else b""
        try:
            op = ClaimOp.unpack(data)
        except MessageError as exc:
            self.drops.drop(str(item.key_expr), str(exc))
            return [(item, None)] if kind == "query" else []
        round_before = self.rounds.round
        self.last_op = time.monotonic()
        out = self.rounds.handle(op, item if kind == "query" else None)
        if self.rounds.round != round_before:
            self.round_started = self.last_op
        return out

    def _deadlines(self) -> None:
        now = time.monotonic()
        r = self.rounds
        if r.round is not None and now - self.last_op > self.lease:
            log.info("no claims for %.1f s: the table is cleared", self.lease)
            self._answer(r.reset())
            return
        if self.lockstep or r.round is None:
            return
        if now - self.round_started > self.silent_after:
            for agent in sorted(r.silent()):
                log.info("round %d: agent %d silent for %.0f ms, skipped", r.round, agent, 1e3 * self.silent_after)
                self._answer(r.drop(agent, release=False))
        holder = r.holder
        if holder is not None and holder == self._seen_holder and now - self.holder_since > self.turn_timeout:
            log.info("round %d: agent %d held its turn too long, skipped", r.round, holder)
            self._answer(r.drop(holder, release=False))
        if r.holder != self._seen_holder:
            self._seen_holder, self.holder_since = r.holder, now

    def _answer(self, answers: list) -> None:
        for query, grant in answers:
            if query is None:
                continue
            try:
                if grant is None:
                    query.reply_err(b"malformed claim message")
                else:
                    query.reply(query.key_expr, grant.pack())
            except Exception as exc:  # the asker gave up (timeout) or left
                log.info("could not answer a query: %s", exc)
            finally:
                query.drop()

def run(args) -> int:
    stopper = Stopper()
    keys = Keys(args.prefix)
    conflicts(np.zeros((1, 2), dtype=np.int64), np.zeros((1, 2), dtype=np.int64))  # the compiled check, loaded before announcing
    with open_session(args) as session, Coordinator(session, keys, args.lockstep, args.silent_after / 1e3,
                                                    args.turn_timeout / 1e3, args.lease) as coord:
        coord.serve(stopper)
    return 0
