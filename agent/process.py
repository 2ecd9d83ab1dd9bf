"""`hunt agent --id I`: one agent as its own process. Thin: it keeps the newest world state, runs the core
(`Hunter.prepare` / `act`) on it, claims through the coordinator and publishes its Crazyflie setpoint.

Safety rules: no world state for `stale_after` seconds (world dead or frozen), or a state marked stale: the
setpoint is a hover (zero roll and pitch), repeated at the control rate. No coordinator (its liveliness token
is gone, or it stops answering): no planning, encirclement with the beta term and the safety layer only, until
a coordinator is back.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import replace

import numpy as np
import zenoh

from agent.encircle import EncirclementLaw
from agent.hunter import Hunter
from agent.messages import ClaimOp, Setpoint, Status
from agent.params import Params
from agent.planner import Turn
from coordinator.messages import Grant
from tools.net import DropCounter, Keys, Shell, Stopper, open_session
from world.messages import WorldState
from world.wire import MessageError

log = logging.getLogger("hunt")
SLOW_TURN = 0.05  # s: a planner's turn that took longer than this is a sign of a slow link or coordinator
PLANNING_BACKOFF = 1.0  # s of encircling (beta + the safety layer) after a failed or slow turn
COORDINATOR_WAIT = 30.0  # s a lockstep agent waits to see the coordinator before it announces itself


class RemoteTable:
    """The `SlotTable` an agent process uses: the coordinator's table through queries and puts."""

    def __init__(self, session, keys: Keys, agent_id: int, timeout: float, confirm_claims: bool = True) -> None:
        self.session, self.keys, self.agent_id, self.timeout = session, keys, agent_id, timeout
        # Lockstep asks for every claim's answer, as in-process; realtime sends it with its turn's end and
        # takes it as booked (it was planned around every better-ranked claim during the turn): one round
        # trip less for a planner.
        self.confirm_claims = confirm_claims
        self.begin(-1, ())

    def begin(self, round_id: int, members: tuple[int, ...]) -> None:
        self.round, self.members = round_id, members
        self.granted: Turn | None = None
        self.asked = False
        self.ended = False
        self.failed = False  # a query went unanswered this round: plan no more until the coordinator is back
        self.turn_wait = 0.0  # s the turn took to come

    def _op(self, op: str, priority: tuple, cells=()) -> ClaimOp:
        c = np.asarray(cells, dtype=np.int64).reshape(-1, 2) if len(cells) else ()
        return ClaimOp(op, self.round, self.agent_id, tuple(priority), self.members, tuple(map(tuple, c)))

    def _ask(self, key: str, op: ClaimOp) -> Grant | None:
        if self.failed:
            return None
        try:
            for reply in self.session.get(key, payload=op.pack(), timeout=self.timeout):
                if reply.ok is not None:
                    return Grant.unpack(reply.ok.payload.to_bytes())
        except MessageError as exc:
            log.warning("coordinator answer unusable: %s", exc)
        except zenoh.ZError as exc:
            log.warning("coordinator query failed: %s", exc)
        self.failed = True
        log.warning("round %d: no answer from the coordinator in %.0f ms; not planning", self.round, 1e3 * self.timeout)
        return None

    def turn(self, round_id: int, agent_id: int, priority: tuple) -> Turn | None:
        if not self.asked:
            self.asked = True
            started = time.monotonic()
            grant = self._ask(self.keys.turn, self._op("turn", priority))
            self.turn_wait = time.monotonic() - started
            if grant is None or not grant.ok:
                self.failed = True
            else:
                self.granted = Turn(tuple(grant.claims), tuple(grant.priorities))
        return self.granted

    def claim(self, round_id: int, agent_id: int, priority: tuple, cells) -> bool:
        if self.failed:
            return False
        if not self.confirm_claims:
            self.session.put(self.keys.claim_op(self.agent_id), self._op("claim", priority, cells).pack())
            return True
        grant = self._ask(self.keys.claim, self._op("claim", priority, cells))
        return bool(grant is not None and grant.ok)

    def done(self, round_id: int, agent_id: int, priority: tuple) -> None:
        if not self.ended:
            self.session.put(self.keys.claim_op(self.agent_id), self._op("done", priority).pack())
            self.ended = True


class NoTable:
    """No coordinator: nothing is claimed, nothing is reserved, no planning."""

    def turn(self, round_id, agent_id, priority):
        return None

    def claim(self, round_id, agent_id, priority, cells) -> bool:
        return False

    def done(self, round_id, agent_id, priority) -> None:
        pass


class AgentProcess(Shell):
    def __init__(self, session, keys: Keys, agent_id: int, params: Params, stale_after: float, query_timeout: float,
                 lockstep: bool = False) -> None:
        self.session, self.keys, self.agent_id = session, keys, agent_id
        self.params = params
        self.stale_after = stale_after
        self.hunter = Hunter(agent_id, params)
        self.table = RemoteTable(session, keys, agent_id, query_timeout, confirm_claims=lockstep)
        self.lockstep = lockstep
        self.no_planning_until = 0.0  # realtime: the coordinator was too slow to wait for; encircle until then
        self.drops = DropCounter()
        self._latest: WorldState | None = None
        self._latest_at = 0.0  # when the newest world state came (perf_counter)
        self._new = threading.Condition()
        self.coordinator_alive = False
        self._coordinator_seen = threading.Event()
        self.hovers = 0
        self.episode_over = False  # the world said the episode ended: hover quietly
        self.timing: list[tuple[float, float]] = []  # (wake-up delay, compute) per answered tick, s
        self._pub = session.declare_publisher(keys.setpoint(agent_id))
        self._status = session.declare_publisher(keys.status(agent_id))
        self._entities = [
            self._pub,
            self._status,
            session.declare_subscriber(keys.world_state, self._on_world),
            session.declare_subscriber(keys.world_summary, self._on_summary),
            session.liveliness().declare_subscriber(keys.alive_coordinator, self._on_coordinator, history=True),
        ]
        if lockstep:  # plan from the first tick, as in-process: announce only once the coordinator is seen
            self._coordinator_seen.wait(COORDINATOR_WAIT)
        self._entities.append(session.liveliness().declare_token(keys.alive_agent(agent_id)))

    def _on_world(self, sample) -> None:
        try:
            w = WorldState.unpack(sample.payload.to_bytes())
        except MessageError as exc:
            self.drops.drop(str(sample.key_expr), str(exc))
            return
        with self._new:
            if self._latest is None or w.tick > self._latest.tick or w.tick == 0:
                self._latest, self._latest_at = w, time.perf_counter()
                self._new.notify()

    def _on_summary(self, sample) -> None:
        self.episode_over = True

    def _on_coordinator(self, sample) -> None:
        self.coordinator_alive = not str(sample.kind).endswith("DELETE")
        if self.coordinator_alive:
            self._coordinator_seen.set()

    def run(self, stopper: Stopper) -> None:
        done_tick = None
        last_seen = time.monotonic()
        last_hover = 0.0
        while not stopper.stopped:
            with self._new:
                self._new.wait_for(lambda: self._latest is not None and self._latest.tick != done_tick or stopper.stopped, timeout=0.05)
                world, received = self._latest, self._latest_at
            now = time.monotonic()
            if world is not None and world.tick != done_tick:
                last_seen = now
                done_tick = world.tick
                if world.tick == 0:
                    self.episode_over = False
                    self.hunter = Hunter(self.agent_id, self.params)  # a new episode
                woke = time.perf_counter()
                self.answer(world)
                self.timing.append((woke - received, time.perf_counter() - woke))
            elif world is not None and now - last_seen > self.stale_after and now - last_hover >= self.params.dt:
                if self.hovers == 0 and not self.episode_over:
                    log.warning("no world state for %.1f s: hovering", now - last_seen)
                self.hovers += 1
                last_hover = now
                self._pub.put(Setpoint(self.agent_id, world.tick, 0.0, 0.0, 0.0, self.params.height, "hover").pack())
            if world is not None and now - last_seen <= self.stale_after:
                self.hovers = 0

    def answer(self, world: WorldState) -> None:
        started = time.perf_counter()
        if self.agent_id not in set(world.agent_ids.tolist()):
            return  # not hunting in this state (joining, or the world took it for gone)
        planning = self.coordinator_alive and (self.lockstep or time.monotonic() >= self.no_planning_until)
        self.table.begin(world.tick, tuple(int(a) for a in world.agent_ids))
        action = self.hunter.act(world, self.hunter.prepare(world, planning=planning), self.table if planning else NoTable())
        if planning and not self.lockstep and (self.table.failed or self.table.turn_wait > SLOW_TURN):
            # The table came too late to be useful: no planning for a while (beta and the safety layer guard);
            # this tick's input is the encirclement law's, not a stop.
            self.no_planning_until = time.monotonic() + PLANNING_BACKOFF
            if self.table.failed:
                action = self.hunter.act(world, self.hunter.prepare(world, planning=False), NoTable())
        sp = action.setpoint
        self._pub.put(sp.pack())
        self._status.put(Status(self.agent_id, world.tick, sp.mode, action.phi_d, tuple(map(tuple, action.path)),
                                round((time.perf_counter() - started) * 1e3, 3)).pack())

    def report(self) -> None:
        if self.timing:
            t = np.asarray(self.timing) * 1e3
            log.info("agent %d answered %d ticks: wake-up p50 %.2f ms p99 %.2f ms, compute p50 %.2f ms p99 %.2f ms, %d messages dropped",
                     self.agent_id, len(t), *np.percentile(t[:, 0], [50, 99]), *np.percentile(t[:, 1], [50, 99]), self.drops.count)

    def close(self) -> None:
        if self._entities:
            self.report()
        super().close()


def warm_up(params: Params) -> None:
    """Run the core on a made-up arena (gains, imports, caches), so the first real tick is on time: agent 0
    has an obstacle between it and its slot, so it plans, and on the second tick checks the longer exit window."""
    from coordinator.table import ReservationTable
    from world.messages import Ring

    n = 5
    angles = 2 * np.pi * np.arange(n) / n
    states = np.zeros((n, 6))
    states[:, 0:2] = np.c_[5 + 3 * np.cos(angles), 5 + 3 * np.sin(angles)]
    world = WorldState(
        tick=0, time=0.0, arena=(10.0, 10.0), ring=Ring(), target_position=np.array([5.0, 5.0]),
        target_velocity=np.zeros(2), target_acceleration=np.zeros(2),
        obstacle_positions=np.array([[6.5, 5.0], [3.5, 5.2]]), obstacle_velocities=np.zeros((2, 2)),
        obstacle_radii=np.array([0.4, 0.4]), agent_ids=np.arange(n), agent_states=states, agent_radii=np.full(n, 0.2),
    )
    hunter = Hunter(0, params)
    for _ in range(2):
        hunter.act(world, hunter.prepare(world), ReservationTable())
    for k in range(1, 13):
        for dt in (params.dt, params.dt_plan):
            EncirclementLaw.build(k, params.weights, replace(params.drone, dt=dt))


def run(args, params: Params) -> int:
    stopper = Stopper()
    warm_up(params)
    with open_session(args) as session, AgentProcess(session, Keys(args.prefix), args.id, params, args.stale_after,
                                                     args.query_timeout / 1e3, args.lockstep) as proc:
        proc.run(stopper)
    return 0
