"""`hunt agent --id I`: one agent as its own process. Thin: it keeps the newest world state, runs the core
(`Hunter.prepare` / `act`) on it, claims through the coordinator and publishes its Crazyflie setpoint.

Safety rules: no world state for `stale_after` seconds (world dead or frozen), or a state marked stale: the
setpoint is a hover (zero roll and pitch), repeated at the control rate. No coordinator (its liveliness token
is gone, or it stops answering): no planning, encirclement with the beta term and the brake filter only, until
a coordinator is back.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from agent.hunter import Hunter
from agent.messages import ClaimOp, Setpoint
from agent.params import Params
from coordinator.messages import Grant, MessageError as GrantError
from tools.net import DropCounter, Keys, Stopper, open_session
from world.messages import MessageError, WorldState

log = logging.getLogger("hunt")


class RemoteTable:
    """The `SlotTable` an agent process uses: the coordinator's table through queries and puts."""

    def __init__(self, session, keys: Keys, agent_id: int, timeout: float) -> None:
        self.session, self.keys, self.agent_id, self.timeout = session, keys, agent_id, timeout
        self.failed = False  # a query went unanswered this round: plan no more until the coordinator is back

    def begin(self, round_id: int, priority: tuple, members: tuple[int, ...]) -> None:
        self.round, self.priority, self.members = round_id, tuple(priority), members
        self.granted: tuple | None = None
        self.ended = False
        self.failed = False

    def _op(self, op: str, cells=()) -> ClaimOp:
        c = np.asarray(cells, dtype=np.int64).reshape(-1, 2) if len(cells) else ()
        return ClaimOp(op, self.round, self.agent_id, self.priority, self.members, tuple(map(tuple, c)))

    def _ask(self, key: str, op: ClaimOp) -> Grant | None:
        if self.failed:
            return None
        try:
            for reply in self.session.get(key, payload=op.pack(), timeout=self.timeout):
                if reply.ok is not None:
                    return Grant.unpack(reply.ok.payload.to_bytes())
        except (GrantError, Exception) as exc:
            log.warning("coordinator answer unusable: %s", exc)
        self.failed = True
        log.warning("round %d: no answer from the coordinator in %.0f ms; not planning", self.round, 1e3 * self.timeout)
        return None

    def claims(self, round_id: int, before: tuple | None = None):
        if self.granted is None:
            grant = self._ask(self.keys.turn, self._op("turn"))
            self.granted = grant.claims if grant is not None and grant.ok else ()
            if grant is None or not grant.ok:
                self.failed = True
        return [c for c in self.granted if before is None or c.priority < before]

    def claim(self, round_id: int, agent_id: int, priority: tuple, cells) -> bool:
        if self.granted is None:
            self.claims(round_id)
        if self.failed:
            return False
        grant = self._ask(self.keys.claim, self._op("claim", cells))
        return bool(grant is not None and grant.ok)

    def claim_prefix(self, round_id: int, agent_id: int, priority: tuple, cells) -> int:
        self.session.put(self.keys.claim_op(self.agent_id), self._op("prefix", cells).pack())
        self.ended = True
        return 0

    def finish(self) -> None:
        if not self.ended:
            self.session.put(self.keys.claim_op(self.agent_id), self._op("done").pack())
            self.ended = True


class NoTable:
    """No coordinator: nothing is claimed, nothing is reserved."""

    def claims(self, round_id, before=None):
        return []

    def claim(self, round_id, agent_id, priority, cells) -> bool:
        return False

    def claim_prefix(self, round_id, agent_id, priority, cells) -> int:
        return 0


class AgentProcess:
    def __init__(self, session, keys: Keys, agent_id: int, params: Params, stale_after: float, query_timeout: float) -> None:
        self.session, self.keys, self.agent_id = session, keys, agent_id
        self.params = params
        self.stale_after = stale_after
        self.hunter = Hunter(agent_id, params)
        self.table = RemoteTable(session, keys, agent_id, query_timeout)
        self.drops = DropCounter()
        self._latest: WorldState | None = None
        self._new = threading.Condition()
        self.coordinator_alive = False
        self.hovers = 0
        self._pub = session.declare_publisher(keys.setpoint(agent_id))
        self._entities = [
            self._pub,
            session.declare_subscriber(keys.world_state, self._on_world),
            session.liveliness().declare_subscriber(keys.alive_coordinator, self._on_coordinator, history=True),
            session.liveliness().declare_token(keys.alive_agent(agent_id)),
        ]

    def _on_world(self, sample) -> None:
        try:
            w = WorldState.unpack(sample.payload.to_bytes())
        except MessageError as exc:
            self.drops.drop(str(sample.key_expr), str(exc))
            return
        with self._new:
            if self._latest is None or w.tick > self._latest.tick or w.tick == 0:
                self._latest = w
                self._new.notify()

    def _on_coordinator(self, sample) -> None:
        self.coordinator_alive = not str(sample.kind).endswith("DELETE")

    def run(self, stopper: Stopper) -> None:
        done_tick = None
        last_seen = time.monotonic()
        last_hover = 0.0
        while not stopper.stopped:
            with self._new:
                self._new.wait_for(lambda: self._latest is not None and self._latest.tick != done_tick or stopper.stopped, timeout=0.05)
                world = self._latest
            now = time.monotonic()
            if world is not None and world.tick != done_tick:
                last_seen = now
                done_tick = world.tick
                if world.tick == 0:
                    self.hunter = Hunter(self.agent_id, self.params)  # a new episode
                self.answer(world)
            elif world is not None and now - last_seen > self.stale_after and now - last_hover >= self.params.dt:
                if self.hovers == 0:
                    log.warning("no world state for %.1f s: hovering", now - last_seen)
                self.hovers += 1
                last_hover = now
                self._pub.put(Setpoint(self.agent_id, world.tick, 0.0, 0.0, 0.0, self.params.height, "hover").pack())
            if world is not None and now - last_seen <= self.stale_after:
                self.hovers = 0

    def answer(self, world: WorldState) -> None:
        try:
            row_ok = self.agent_id in set(world.agent_ids.tolist())
        except Exception:
            row_ok = False
        if not row_ok:
            return  # not hunting in this state (joining, or the world took it for gone)
        planning = self.coordinator_alive
        intent = self.hunter.prepare(world, planning=planning)
        if planning:
            members = tuple(int(a) for a in world.agent_ids)
            self.table.begin(world.tick, intent.priority, members)
            sp = self.hunter.act(world, intent, self.table)
            self._pub.put(sp.pack())
            self.table.finish()
        else:
            sp = self.hunter.act(world, intent, NoTable())
            self._pub.put(sp.pack())

    def close(self) -> None:
        for e in self._entities:
            try:
                e.undeclare()
            except Exception:
                pass


def run(args, params: Params) -> int:
    stopper = Stopper()
    session = open_session(args)
    try:
        proc = AgentProcess(session, Keys(args.prefix), args.id, params, args.stale_after, args.query_timeout / 1e3)
        try:
            proc.run(stopper)
        finally:
            proc.close()
    finally:
        session.close()
    return 0
