"""`hunt coordinator`: the reservation table behind Zenoh. Thin: every callback only queues its event; one
thread feeds them to `Rounds` (the pure turn order) and sends the answers, so no callback ever blocks.

Answers `<prefix>/coordinator/turn/<id>` and `<prefix>/coordinator/claim/<id>` queries, takes `claim` / `done`
puts on `<prefix>/agent/*/claim`, reads every world state (a round's members, the arena) of the episode of the
world it follows, frees a dead agent's claims when its liveliness token goes, publishes a record of every round
on `<prefix>/coordinator/round`, and holds a token of its own (`<prefix>/alive/coordinator/<incarnation>`) so
agents know planning is available. An op is taken only from the agent its key names, in the incarnation whose
token came first, with the swarm's fingerprint; a second coordinator refuses itself. A message that may become
valid once a token or a world state arrives waits for it (world.wire.Waiting), a second at most.
"""

from __future__ import annotations

import logging
import queue
import sys
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from agent.messages import ClaimOp, Hello, Roster
from agent.planner import conflicts
from coordinator.messages import REASONS
from coordinator.turns import Rounds
from tools.net import DropCounter, Keys, Shell, Stopper, incarnation, live_tokens, open_session
from world.messages import WorldState
from world.wire import WAIT, MessageError, Waiting

log = logging.getLogger("hunt")
IDLE = 0.05  # s: the longest the serving loop waits for an event with no deadline due


class Duplicate(RuntimeError):
    """Another process already holds this role; one line for the user."""


class Coordinator(Shell):
    def __init__(self, session, keys: Keys, lockstep: bool, silent_after: float, turn_timeout: float, lease: float,
                 me: int | None = None) -> None:
        self.session, self.keys = session, keys
        self.lockstep = lockstep
        self.silent_after, self.turn_timeout, self.lease = silent_after, turn_timeout, lease
        self.me = incarnation() if me is None else me
        self.agents, self.worlds, self.coordinators = Roster(), Roster(), Roster()
        self.rounds = Rounds(0, self.me, lockstep)
        self.events: queue.Queue = queue.Queue()
        self.waiting = Waiting()
        self.drops = DropCounter(keys)
        self.round_started = self.last_op = self.holder_since = time.monotonic()
        self._seen_holder: int | None = None  # the turn holder at the last check, and since when it holds it
        self._refused_logged: set = set()
        self._agents_seen: set[int] = set()  # every agent whose token ever came: one listed but unseen is on its way
        put = lambda kind: lambda item: self.events.put((kind, item))
        liveliness = session.liveliness()
        # listening and answering before anyone can see the token (the agents say their hellos and ask for
        # turns when they see it); the answers begin once no other coordinator is found (`serve`)
        self._round_pub = session.declare_publisher(keys.coordinator_round)
        self._entities = [
            liveliness.declare_subscriber(keys.alive_coordinators, put("alive"), history=True),
            liveliness.declare_subscriber(keys.alive_agents, put("alive"), history=True),
            liveliness.declare_subscriber(keys.alive_worlds, put("alive"), history=True),
            session.declare_subscriber(keys.world_state, put("world")),
            session.declare_subscriber(keys.hellos, put("hello")),
            self._round_pub,
            session.declare_subscriber(keys.claims_ops, put("put")),
            session.declare_queryable(keys.turns, put("query")),
            session.declare_queryable(keys.claims, put("query")),
            liveliness.declare_token(keys.alive_coordinator(self.me)),
        ]
        try:
            others = [t for t in self._tokens(keys.alive_coordinators) if t != self.me]
            if others:
                raise Duplicate(f"a coordinator is already running (incarnation {min(others)}); this one does not start")
        except BaseException:
            self.close()
            self.events = queue.Queue()  # the queries that came meanwhile are dropped: they end unanswered now
            raise

    def _tokens(self, key: str) -> list[int]:
        return [t[2] for t in map(self.keys.token, live_tokens(self.session, key)) if t is not None]

    def serve(self, stopper: Stopper) -> None:
        while not stopper.stopped:
            try:
                kind, item = self.events.get(timeout=self._idle(time.monotonic()))
            except queue.Empty:
                self._deadlines()
                continue
            self._answer(self._event(kind, item))
            self._deadlines()
            self._publish()

    def _event(self, kind: str, item) -> list:
        """Decode one event and take it; a world state or a token may let waiting messages in."""
        now = time.monotonic()
        key = str(item.key_expr)
        if kind == "alive":
            t = self.drops.read_token(item)
            return [] if t is None else self._alive(*t, now) + self._retry(now)
        data = item.payload.to_bytes() if item.payload is not None else b""
        token = item if kind == "query" else None
        decoder = {"world": WorldState.unpack, "hello": Hello.unpack}.get(kind, ClaimOp.unpack)
        try:
            msg = decoder(data)
        except MessageError as exc:
            self.drops.drop(key, str(exc))
            return [(token, None)] if token is not None else []
        entry = (kind, key, msg, token, now)
        out: list = []
        if self._take(entry, out) == WAIT:
            for old in self.waiting.hold(entry, now):
                out += self._refuse(old, "no room to wait")
        elif kind == "world":
            out += self._retry(now)
        return out

    def _take(self, entry, out: list):
        """Act on one decoded message (answers go to `out`); WAIT if it may be valid later."""
        kind, key, msg, token, arrived = entry
        if kind == "world":
            return self._world(key, msg)
        if kind == "hello":
            why = self.agents.hello(msg)
            if why not in (None, WAIT):
                self.drops.drop(key, why)
            self._log_refusals()
            return why
        sender = self.keys.query_id(key) if token is not None else Keys.last_int(key)
        reason = self._identity(msg, sender) or self.rounds.problem(msg)
        if reason in (WAIT, "early round"):
            return WAIT
        if reason is not None:
            out += self._refuse(entry, reason)
            return None
        round_before = self.rounds.round
        now = time.monotonic()
        self.last_op = now
        out += self.rounds.handle(msg, token, now)
        if self.rounds.round != round_before:
            self.round_started = now
        return None

    def _retry(self, now: float) -> list:
        """Give every waiting message another try, again while some are taken: a world state taken late in one
        pass (its token came after it) lets in the ops of its round that waited ahead of it."""
        out: list = []
        while True:
            before = len(self.waiting)
            for entry in self.waiting.retry(lambda e: self._take(e, out), now):
                out += self._refuse(entry, "waited in vain")
            if len(self.waiting) in (0, before):
                return out

    def _refuse(self, entry, reason: str) -> list:
        kind, key, msg, token, _ = entry
        what = f"{msg.op} of agent {msg.agent_id} round {msg.round}" if kind in ("put", "query") else kind
        self.drops.drop(key, f"{reason}: {what}")
        if token is None:
            return []
        return [(token, self.rounds.refusal(msg, reason if reason in REASONS else "unknown round"))]

    def _identity(self, op: ClaimOp, sender: int | None) -> str | None:
        """An op speaks for the agent its key names, in that agent's incarnation, with the swarm's fingerprint."""
        if sender != op.agent_id:
            return "not its key"  # agent 0 cannot speak for agent 3
        bound = self.agents.bound(op.agent_id)
        if bound is None or op.incarnation not in self.agents.incarnations(op.agent_id):
            return WAIT if bound is None else "other incarnation"  # (its token may be on its way)
        if bound != op.incarnation:
            return "other incarnation"
        if not self.agents.accepted(op.agent_id):
            return "refused member"
        if op.episode != self.rounds.episode:
            return WAIT  # the next episode's world token may be on its way (the last one's ops wait in vain)
        return None

    def _alive(self, role: str, name, inc: int, fp: str, gone: bool, now: float) -> list:
        roster = {"agent": self.agents, "world": self.worlds, "coordinator": self.coordinators}[role]
        before = roster.accepted_names() if role == "agent" else roster.bound(name)
        if role == "agent" and not gone:
            self._agents_seen.add(name)
        if gone:
            roster.gone(name, inc)
        elif roster.appeared(name, inc, fp) and role == "agent":
            log.warning("agent %d: a second incarnation (%d) appeared; the first (%d) keeps its place", name, inc, roster.bound(name))
        if role == "coordinator":
            elder = self.coordinators.elder(name, self.me)
            if elder is not None:  # two started at once: the younger stops
                raise Duplicate(f"a coordinator is already running (incarnation {elder}); this one stops")
            return []
        if role == "world":
            episode = self.worlds.bound(name)
            if episode is None or episode == before:
                return []
            log.info("episode %d begins: the rounds start afresh", episode)  # a new world: nothing carries over
            out = self.rounds.reset(now)
            self._publish()
            self.rounds = Rounds(episode, self.me, self.lockstep)
            return out
        out = []
        for agent in sorted(before - self.agents.accepted_names()):
            if self.agents.bound(agent) is None:
                log.info("agent %d left; its claims are freed", agent)
            out += self.rounds.drop(agent, now=now)
        self._log_refusals()
        return out

    def _log_refusals(self) -> None:
        """One line per refused member (once its hello can say how it differs)."""
        a = self.agents
        for agent in a.names():
            mark = (agent, a.bound(agent), a.reference())
            if not a.accepted(agent) and mark not in self._refused_logged and a.can_say_why(agent):
                self._refused_logged.add(mark)
                log.warning("agent %d refused: %s", agent, a.why_refused(agent))

    def _world(self, key: str, w: WorldState):
        episode = self.rounds.episode
        if w.episode != episode:
            # another episode: the next world's token may be on its way; a world that is alive but not followed
            # (a second world) is not ours
            if w.episode in self.worlds.incarnations("world"):
                self.drops.drop(key, f"a world state of episode {w.episode}, not {episode}")
                return None
            return WAIT
        listed = w.agent_ids.tolist()
        if any(a not in self._agents_seen for a in listed):
            # the world saw an agent's token that has not reached us yet (tokens to two subscribers are not
            # ordered): taken without it, the round would refuse that agent's turn and it would not plan
            return WAIT
        accepted = self.agents.accepted_names()
        self.rounds.world(w.tick, [a for a in listed if a in accepted], w.arena)
        return None

    def _idle(self, now: float) -> float:
        """How long to wait for the next event: until the soonest of `_timers` (a millisecond after it, as its
        tests are strict), at most `IDLE` (then the stopper is looked at)."""
        soonest = min((due for due, _ in self._timers()), default=now + IDLE)
        return min(IDLE, max(0.0, soonest - now) + 1e-3)

    def _timers(self) -> list[tuple[float, Callable[[float], bool]]]:
        """Every deadline the serving loop keeps, as (when it falls due, what to do then), in the order
        `_deadlines` acts on them. One list for both: `_idle` sleeps until the soonest, so a deadline added here
        is never acted on late. An action that returns True has reset the round and ends the pass."""
        timers = []
        expiry = self.waiting.next_expiry()
        if expiry is not None:
            timers.append((expiry, self._expire_waiting))
        r = self.rounds
        if r.round is not None:
            timers.append((self.last_op + self.lease, self._clear_table))
            if not self.lockstep and r.silent():
                timers.append((self.round_started + self.silent_after, self._skip_silent))
            if not self.lockstep and r.holder is not None and r.holder == self._seen_holder:
                timers.append((self.holder_since + self.turn_timeout, self._skip_slow_turn))
        return timers

    def _deadlines(self) -> None:
        now = time.monotonic()
        for due, act in self._timers():
            if now > due and act(now):
                return
        r = self.rounds
        if not self.lockstep and r.round is not None and r.holder != self._seen_holder:
            self._seen_holder, self.holder_since = r.holder, now

    def _expire_waiting(self, now: float) -> bool:
        for entry in self.waiting.expired(now):
            self._answer(self._refuse(entry, "waited in vain"))
        return False

    def _clear_table(self, now: float) -> bool:
        log.info("no claims for %.1f s: the table is cleared", self.lease)
        self._answer(self.rounds.reset(now))
        return True

    def _skip_silent(self, now: float) -> bool:
        r = self.rounds
        for agent in sorted(r.silent()):
            log.info("round %d: agent %d silent for %.0f ms, skipped", r.round, agent, 1e3 * self.silent_after)
            self._answer(r.drop(agent, release=False, why="silent", now=now))
        return False

    def _skip_slow_turn(self, now: float) -> bool:
        r = self.rounds
        if r.holder is not None and r.holder == self._seen_holder:  # the holder the timer was set for
            log.info("round %d: agent %d held its turn too long, skipped", r.round, r.holder)
            self._answer(r.drop(r.holder, release=False, why="slow turn", now=now))
        return False

    def _publish(self) -> None:
        """Put the records of the rounds that closed (the recorder sees puts only), with the drop counts."""
        records = self.rounds.records
        if records:
            dropped = self.drops.snapshot()
            while records:
                self._round_pub.put(replace(records.pop(0), dropped=dropped).pack())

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
    try:
        with open_session(args) as session, Coordinator(session, keys, args.lockstep, args.silent_after / 1e3,
                                                        args.turn_timeout / 1e3, args.lease) as coord:
            coord.serve(stopper)
    except Duplicate as exc:
        print(f"hunt coordinator: error: {exc}", file=sys.stderr, flush=True)
        return 1
    return 0
