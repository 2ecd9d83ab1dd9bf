"""`hunt agent --id I`: one agent as its own process. Thin: it keeps the newest world state of the episode of
the world it follows, runs the core (`Hunter.prepare` / `act`) on it, claims through the coordinator and
publishes its Crazyflie setpoint, stamped with the episode and its incarnation.

Safety rules: no world state for `stale_after` seconds (world dead or frozen), or a state marked stale: the
setpoint is a hover (zero roll and pitch), repeated at the control rate. No coordinator (its liveliness token
is gone, or it stops answering): no planning, encirclement with the beta term and the safety layer only, until
a coordinator is back. Not planning while a coordinator is there (backing off after a slow turn, or a member
of the hunt refused for its parameters): it says `done` at once, so nobody waits for it.

One of each: an agent that finds another incarnation of its id alive refuses itself (one line, exit 1) and the
first keeps flying. Its token carries its fingerprint (code version and parameters); the world, the coordinator
and the other agents refuse a member whose fingerprint is not the swarm's, and its hello says which parameter.
A new world (its token names its episode) starts a new episode: a fresh Hunter from its first state on.
"""

from __future__ import annotations

import hashlib
import logging
import pathlib
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from importlib import metadata

import numpy as np
import zenoh

from agent.dynamics import MAX_TILT_DEG
from agent.encircle import EncirclementLaw
from agent.hunter import Hunter
from agent.lqr import horizon_tracking_gain
from agent.messages import ClaimOp, Hello, Roster, Setpoint, Status, flat_fields
from agent.params import Params
from agent.planner import ENCIRCLE_CLASS, Turn
from agent.safety import SafetyScene, safe_input
from coordinator.messages import Grant
from tools.net import DropCounter, Keys, Shell, Stopper, incarnation, live_tokens, open_session
from world.messages import WorldState, read_summary
from world.wire import AGENT_IDS, WAIT, MessageError, Waiting

log = logging.getLogger("hunt")
SLOW_TURN = 0.05  # s: a planner's turn that took longer than this is a sign of a slow link or coordinator
PLANNING_BACKOFF = 1.0  # s of encircling (beta + the safety layer) after a failed or slow turn
UNROUTED_PAUSE = 0.01  # s between a lockstep agent's tries of a query that reached no queryable
COORDINATOR_WAIT = 30.0  # s a lockstep agent waits to see the coordinator before it announces itself
CODE = ("agent/*.py", "coordinator/table.py")  # the code whose copy every agent must share (derived claims)


class Duplicate(RuntimeError):
    """Another incarnation of this agent id is alive; one line for the user."""


def code_version() -> str:
    """The package version and a hash of the code every agent must share, e.g. `0.1.0+3f2a9c1d`."""
    try:
        version = metadata.version("hunt")
    except metadata.PackageNotFoundError:
        version = "unknown"
    root = pathlib.Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for pattern in CODE:
        for f in sorted(root.glob(pattern)):
            h.update(f.name.encode() + f.read_bytes())
    return f"{version}+{h.hexdigest()[:8]}"


class RemoteTable:
    """The `SlotTable` an agent process uses: the coordinator's table through queries and puts."""

    def __init__(self, session, keys: Keys, agent_id: int, timeout: float, confirm_claims: bool = True,
                 me: int = 0, cell: float = 0.25, drops: DropCounter | None = None) -> None:
        self.session, self.keys, self.agent_id, self.timeout = session, keys, agent_id, timeout
        # Lockstep asks for every claim's answer, as in-process; realtime sends it with its turn's end and
        # takes it as booked (it was planned around every better-ranked claim during the turn): one round
        # trip less for a planner.
        self.confirm_claims = confirm_claims
        self.me, self.cell = me, cell
        self.drops = drops if drops is not None else DropCounter(keys)
        self.coordinator: int | None = None  # the incarnation whose answers count (the first token seen)
        self.begin(0, 0)

    def begin(self, episode: int, round_id: int) -> None:
        self.episode, self.round = episode, round_id
        self.granted: Turn | None = None
        self.asked = False
        self.ended = False
        self.sent_done: bytes | None = None
        self.failed = False  # a query went unanswered this round: plan no more until the coordinator is back
        self.turn_wait = 0.0  # s the turn took to come

    def _op(self, op: str, priority: tuple, cells=()) -> ClaimOp:
        c = np.asarray(cells, dtype=np.int64).reshape(-1, 2) if len(cells) else ()
        return ClaimOp(op, self.round, self.agent_id, tuple(priority), tuple(map(tuple, c)), self.episode, self.me, self.cell)

    def _ask(self, key: str, op: ClaimOp) -> Grant | None:
        if self.failed:
            return None
        started = time.monotonic()
        deadline = started + self.timeout
        replies = 0
        try:
            while True:
                for reply in self.session.get(key, payload=op.pack(), timeout=max(deadline - time.monotonic(), 1e-3)):
                    replies += 1
                    if reply.ok is None:
                        continue
                    try:
                        grant = Grant.unpack(reply.ok.payload.to_bytes())
                    except MessageError as exc:
                        self.drops.drop(key, f"answer: {exc}")
                        continue
                    if (grant.episode, grant.round) != (self.episode, self.round) or grant.coordinator != self.coordinator:
                        self.drops.drop(key, f"an answer from coordinator {grant.coordinator} for round {grant.round}")
                        continue
                    return grant
                # No reply at all: the query reached no queryable. Lockstep asks again while the coordinator's
                # token is alive (its queryable may not be routed to us yet): a turn it skips, it plans never.
                if replies or not self.confirm_claims or self.coordinator is None or time.monotonic() + UNROUTED_PAUSE >= deadline:
                    break
                time.sleep(UNROUTED_PAUSE)
        except zenoh.ZError as exc:
            log.warning("coordinator query failed: %s", exc)
        self.failed = True
        if replies:
            log.warning("round %d: no valid answer from the coordinator; not planning", self.round)
        else:
            log.warning("round %d: no answer from the coordinator in %.0f ms; not planning", self.round,
                        1e3 * (time.monotonic() - started))
        return None

    def turn(self, round_id: int, agent_id: int, priority: tuple) -> Turn | None:
        if not self.asked:
            self.asked = True
            started = time.monotonic()
            grant = self._ask(self.keys.turn(self.agent_id), self._op("turn", priority))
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
        grant = self._ask(self.keys.claim(self.agent_id), self._op("claim", priority, cells))
        return bool(grant is not None and grant.ok)

    def done(self, round_id: int, agent_id: int, priority: tuple) -> None:
        if not self.ended:
            self.sent_done = self._op("done", priority).pack()
            self.session.put(self.keys.claim_op(self.agent_id), self.sent_done)
            self.ended = True


class LateSetpoint:
    """A setpoint that does not wait for the round past `at` (perf_counter): then `make()` is sent with
    `send` from a timer thread, unless `settle` came first. `settle` returns what was sent, or None if nothing
    was (the caller steers and sends itself); it waits for a setpoint being made, so exactly one goes out."""

    def __init__(self, at: float, make, send) -> None:
        self._make, self._send = make, send
        self._lock = threading.Lock()
        self._settled = False
        self.action = None
        self.cpu = 0.0  # s of CPU the late setpoint took
        self._timer = threading.Timer(max(at - time.perf_counter(), 0.0), self._fire)
        self._timer.daemon = True
        self._timer.start()

    def _fire(self) -> None:
        with self._lock:
            if self._settled:
                return
            self._settled = True
            cpu = time.thread_time()
            try:
                action = self._make()
                self._send(action)
                self.action = action
            except Exception as exc:  # the caller then steers and sends: the drone still gets its setpoint
                log.warning("a late setpoint failed (%s); it waits for the round", exc)
            self.cpu = time.thread_time() - cpu

    def settle(self):
        self._timer.cancel()
        with self._lock:
            self._settled = True
            return self.action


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
                 lockstep: bool = False, hello: Hello | None = None, stopper: Stopper | None = None) -> None:
        self.session, self.keys, self.agent_id = session, keys, agent_id
        self.params = params
        self.hello = hello if hello is not None else Hello(agent_id, incarnation(), code_version(), flat_fields(params))
        self.me = self.hello.incarnation
        self.stale_after = stale_after
        self.hunter = Hunter(agent_id, params)
        self.drops = DropCounter(keys)
        self.table = RemoteTable(session, keys, agent_id, query_timeout, confirm_claims=lockstep, me=self.me,
                                 cell=params.cell, drops=self.drops)
        self.lockstep = lockstep
        self.no_planning_until = 0.0  # realtime: the coordinator was too slow to wait for; encircle until then
        self.agents, self.worlds, self.coordinators = Roster(), Roster(), Roster()
        self._latest: WorldState | None = None
        self._latest_at = 0.0  # when the newest world state came (perf_counter)
        self._repeat = False  # the world published the state already answered again (lockstep: an answer was lost)
        self._new = threading.Condition()  # guards the rosters and the newest state
        self._coordinator_seen = threading.Event()
        self.waiting = Waiting()  # world states and hellos that came before their world's or agent's token
        self._say_hello = True
        self.duplicate_of: int | None = None
        self._logged: set = set()
        self._refused_since = 0.0  # when this agent was first not a member of a world state
        self.hovers = 0
        self.episode = 0  # the episode of the last state answered
        self.episode_over = False  # the world said the episode ended: hover quietly
        self.timing: list[tuple[float, float, float]] = []  # (wake-up delay, compute, own CPU) per answered tick, s
        self._answered: tuple | None = None  # ((episode, tick), setpoint bytes) of the last answer
        self.late_setpoints = 0  # real-time planning ticks whose setpoint went out before the round ended
        self.late_cpu = 0.0  # s of CPU those setpoints took (on the timer's thread)
        self._pub = session.declare_publisher(keys.setpoint(agent_id))
        self._status = session.declare_publisher(keys.status(agent_id))
        liveliness = session.liveliness()
        self._entities = [
            self._pub,
            self._status,
            liveliness.declare_subscriber(keys.alive_worlds, self._on_token, history=True),
            liveliness.declare_subscriber(keys.alive_coordinators, self._on_token, history=True),
            liveliness.declare_subscriber(keys.alive_agents, self._on_token, history=True),
            session.declare_subscriber(keys.world_state, self._on_world),
            session.declare_subscriber(keys.world_summary, self._on_summary),
            session.declare_subscriber(keys.hellos, self._on_hello),
        ]
        if lockstep:  # plan from the first tick, as in-process: announce only once the coordinator is seen
            deadline = time.monotonic() + COORDINATOR_WAIT  # SIGTERM meanwhile ends the wait, not 30 s later
            while not self._coordinator_seen.wait(0.1) and time.monotonic() < deadline and not (stopper and stopper.stopped):
                pass
        self._entities.append(session.liveliness().declare_token(keys.alive_agent(agent_id, self.me, self.hello.fingerprint)))

    def _on_token(self, sample) -> None:
        t = self.drops.read_token(sample)
        if t is None:
            return
        role, name, inc, fp, gone = t
        with self._new:
            roster = {"agent": self.agents, "world": self.worlds, "coordinator": self.coordinators}[role]
            before = roster.bound(name)
            if gone:
                roster.gone(name, inc)
            else:
                roster.appeared(name, inc, fp)
            bound = roster.bound(name)
            if role == "coordinator":
                self.table.coordinator = bound
                if bound is not None:
                    self._coordinator_seen.set()
            elif role == "agent" and name == self.agent_id:
                if inc == self.me and not gone:
                    self.agents.hello(self.hello)
                if self.agents.elder(name, self.me) is not None:  # two started at once: the younger stops
                    self.duplicate_of = self.agents.elder(name, self.me)
            if not gone and bound is not None and bound != before and (role, name) != ("agent", self.agent_id):
                self._say_hello = True  # a new world, coordinator or agent: it has not heard our hello
            for entry in self.waiting.retry(self._take, time.monotonic()):
                self.drops.drop(entry[1], f"a {entry[0]} nothing vouched for")

    @property
    def coordinator_alive(self) -> bool:
        return self.table.coordinator is not None

    def _on_world(self, sample) -> None:
        w = self.drops.read(sample, WorldState.unpack)
        if w is not None:
            self._offer(("world state", str(sample.key_expr), w))

    def _offer(self, entry) -> None:
        """Take a decoded message, or let it wait for the token that may vouch for it."""
        with self._new:
            if self._take(entry) == WAIT:
                for old in self.waiting.hold(entry, time.monotonic()):
                    self.drops.drop(old[1], f"a {old[0]} with no room to wait")

    def _take(self, entry):
        """(Under the lock.) The newest world state of the followed world's episode, or a hello; WAIT if the
        world's or the agent's token may still be on its way."""
        kind, key, msg = entry
        if kind == "hello":
            if (msg.agent_id, msg.incarnation) == (self.agent_id, self.me):
                return None
            why = self.agents.hello(msg)
            if why not in (None, WAIT):
                self.drops.drop(key, why)
            return why
        episode = self.worlds.bound("world")
        if msg.episode != episode:
            if msg.episode not in self.worlds.incarnations("world"):
                return WAIT  # its world's token may be on its way
            self.drops.drop(key, f"a world state of episode {msg.episode}, not {episode} (a second world)")
            return None
        latest = self._latest
        if latest is None or latest.episode != msg.episode or msg.tick > latest.tick:
            self._latest, self._latest_at = msg, time.perf_counter()
            self._new.notify()
        elif msg.tick == latest.tick:
            self._repeat = True
            self._new.notify()
        return None

    def _on_summary(self, sample) -> None:
        with self._new:
            ours = (self.episode, self.worlds.bound("world"))
        if self.drops.read(sample, read_summary, lambda d, key: None if d["episode"] in ours else f"the summary of episode {d['episode']}"):
            self.episode_over = True

    def _on_hello(self, sample) -> None:
        h = self.drops.read(sample, Hello.unpack, Keys.not_own)
        if h is not None:
            self._offer(("hello", str(sample.key_expr), h))

    def run(self, stopper: Stopper) -> None:
        done = None  # (episode, tick) answered last
        last_seen = time.monotonic()
        last_hover = 0.0
        while not stopper.stopped:
            if self.duplicate_of is not None:
                raise Duplicate(f"agent {self.agent_id} is already running (incarnation {self.duplicate_of}); this one stops")
            with self._new:
                for entry in self.waiting.expired(time.monotonic()):
                    self.drops.drop(entry[1], f"a {entry[0]} nothing vouched for in {self.waiting.patience:.0f} s")
            if self._say_hello:
                self._say_hello = False
                self.session.put(self.keys.hello(self.agent_id), replace(self.hello, episode=self.episode).pack())
            with self._new:
                self._new.wait_for(lambda: self._latest is not None and (self._latest.episode, self._latest.tick) != done
                                   or self._repeat or stopper.stopped, timeout=0.05)
                world, received, repeat = self._latest, self._latest_at, self._repeat
                self._repeat = False
            now = time.monotonic()
            if world is not None and (world.episode, world.tick) != done:
                last_seen = now
                done = (world.episode, world.tick)
                if world.episode != self.episode:  # a new episode: nothing of the last one carries over
                    self.episode, self.episode_over = world.episode, False
                    self.hunter = Hunter(self.agent_id, self.params)
                    self.no_planning_until = 0.0
                woke, cpu, late_cpu = time.perf_counter(), time.thread_time(), self.late_cpu
                self.answer(world, received)
                self.timing.append((woke - received, time.perf_counter() - woke,
                                    time.thread_time() - cpu + self.late_cpu - late_cpu))
            elif repeat and self._answered is not None and self._answered[0] == done:
                self._pub.put(self._answered[1])  # the world asked again: our answer (or our done) was lost
                if self.table.sent_done is not None:
                    self.session.put(self.keys.claim_op(self.agent_id), self.table.sent_done)
            elif world is not None and now - last_seen > self.stale_after and now - last_hover >= self.params.dt:
                if self.hovers == 0 and not self.episode_over:
                    log.warning("no world state for %.1f s: hovering", now - last_seen)
                self.hovers += 1
                last_hover = now
                self._pub.put(Setpoint(self.agent_id, world.tick, 0.0, 0.0, 0.0, self.params.height, "hover",
                                       world.episode, self.me).pack())
            if world is not None and now - last_seen <= self.stale_after:
                self.hovers = 0

    def _once(self, mark, message: str, *args) -> None:
        if mark not in self._logged:
            self._logged.add(mark)
            log.warning(message, *args)

    def answer(self, world: WorldState, received: float | None = None) -> None:
        """This agent's setpoint for `world` (which came at perf_counter `received`), and its part of the round."""
        started = time.perf_counter()
        with self._new:
            members = world.agent_ids.tolist()
            refused = [a for a in members if self.agents.bound(a) is not None and not self.agents.accepted(a)]
            mine = self.agents.accepted(self.agent_id, self.me)
            why = {a: self.agents.why_refused(a) for a in refused}
            own_why = self.agents.why_refused(self.agent_id, self.hello) if not mine else ""
            can_say = self.agent_id not in members and self.agents.can_say_why(self.agent_id, self.hello)
        if self.agent_id not in members:
            # refused: one line, once a peer's hello can say how we differ (the peers say it when we appear)
            since = self._refused_since = self._refused_since or time.monotonic()
            if not mine and (can_say or time.monotonic() - since > self.waiting.patience):
                self._once(("self", world.episode), "agent %d is refused by the swarm (%s); its drone does not hunt",
                           self.agent_id, own_why)
            return  # not hunting in this state (joining, refused, or the world took it for gone)
        for a in refused:  # the world should not have listed it: plan with nobody whose paths we cannot derive
            self._once(("peer", a, world.episode), "agent %d refused (%s): not planning while it hunts", a, why[a])
        planning = self.coordinator_alive and (self.lockstep or time.monotonic() >= self.no_planning_until) and not refused
        self.table.begin(world.episode, world.tick)
        if self.coordinator_alive and not planning:  # nobody waits for an agent that will not plan
            self.table.done(world.tick, self.agent_id, (ENCIRCLE_CLASS, self.agent_id))
        intent, table = self.hunter.prepare(world, planning=planning), self.table if planning else NoTable()
        # plan_ahead: the setpoint flies an earlier round's plan, so in real time it goes out before this round
        # (lockstep sends it after, as the world's next tick must not start before the round is over)
        early = self.params.plan_ahead and not self.lockstep
        if self.params.plan_ahead:
            action = self.hunter.fly(world, intent)
            if early:
                self._send(world, action)
            self.hunter.plan_round(world, intent, table)
        elif planning and not self.lockstep and self.hunter.takes_turn(world, intent):
            # real time: past setpoint_wait the setpoint flies the plan held when the round began, and the
            # plan this round books is flown from the next tick (no timer on a tick that waits for no turn)
            held = self.hunter.held
            late = LateSetpoint((received if received is not None else started) + self.params.setpoint_wait,
                                lambda: self.hunter.fly(world, intent, held), lambda a: self._send(world, a))
            try:
                self.hunter.plan_round(world, intent, table)
            finally:
                action = late.settle()  # nothing goes out after this: the round's end or its error
            early = action is not None
            self.late_cpu += late.cpu
            if early:
                self.late_setpoints += 1
            else:
                action = self.hunter.steer(world, intent)
        else:
            action = self.hunter.act(world, intent, table)
        if planning and not self.lockstep and (self.table.failed or self.table.turn_wait > SLOW_TURN):
            # The table came too late to be useful: no planning for a while (beta and the safety layer guard);
            # this tick's input is the encirclement law's, not a stop.
            self.no_planning_until = time.monotonic() + PLANNING_BACKOFF
            if self.table.failed and not early:
                action = self.hunter.act(world, self.hunter.prepare(world, planning=False), NoTable())
        if not early:
            self._send(world, action)
        self._status.put(Status(self.agent_id, world.tick, action.setpoint.mode, action.phi_d, tuple(map(tuple, action.path)),
                                round((time.perf_counter() - started) * 1e3, 3), world.episode, self.me,
                                self.drops.snapshot()).pack())

    def _send(self, world: WorldState, action) -> None:
        data = replace(action.setpoint, episode=world.episode, incarnation=self.me).pack()
        self._answered = ((world.episode, world.tick), data)
        self._pub.put(data)

    def report(self) -> None:
        if self.timing:
            t = np.asarray(self.timing) * 1e3
            log.info("agent %d answered %d ticks: wake-up p50 %.2f ms p99 %.2f ms, compute p50 %.2f ms p99 %.2f ms "
                     "(own CPU, without waiting for the turn or for a core: p50 %.2f ms p99 %.2f ms), %d messages dropped, "
                     "%d setpoints sent before the round ended (setpoint_wait)",
                     self.agent_id, len(t), *np.percentile(t[:, 0], [50, 99]), *np.percentile(t[:, 1], [50, 99]),
                     *np.percentile(t[:, 2], [50, 99]), self.drops.count, self.late_setpoints)

    def close(self) -> None:
        if self._entities:
            self.report()
        super().close()


def refuse_if_taken(session, keys: Keys, hello: Hello) -> None:
    """Before this agent announces itself: if another incarnation of this id is alive, show a token for a moment
    (so the world records the duplicate) and raise Duplicate; the first keeps flying. `run` warms up meanwhile
    (the first incarnation left the kernels cached: half a second)."""
    found = [keys.token(k) for k in live_tokens(session, keys.alive_agent_any(hello.agent_id))]
    others = [t[2] for t in found if t is not None and t[2] != hello.incarnation]
    if others:
        token = session.liveliness().declare_token(keys.alive_agent(hello.agent_id, hello.incarnation, hello.fingerprint))
        time.sleep(0.2)
        token.undeclare()
        raise Duplicate(f"agent {hello.agent_id} is already running (incarnation {min(others)}); this one does not start")


def warm_up(params: Params) -> None:
    """Run the core on a made-up arena (gains, imports, the compiled kernels: loaded from numba's cache, or
    compiled into it), so the first real tick is on time: every agent's part of two ticks in priority order,
    agents 0 and 2 with an obstacle between them and their slots, so they plan around each other and the
    others' paths, and on the second tick check the longer exit window."""
    from coordinator.table import ReservationTable
    from agent.hunter import ForecastCache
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
    cache, table = ForecastCache(), ReservationTable()
    hunters = [Hunter(i, params, cache) for i in range(n)]
    for tick in range(2):
        w = replace(world, tick=tick)
        for h, intent in sorted(((h, h.prepare(w)) for h in hunters), key=lambda hi: hi[1].priority):
            h.act(w, intent, table)
    for k in range(1, 13):
        for dt in (params.dt, params.dt_plan):
            EncirclementLaw.build(k, params.weights, replace(params.drone, dt=dt))
    for flown in range(params.plan_every):
        horizon_tracking_gain(params.layers, params.layer_steps, params.tracking, params.dt,
                              params.alpha, flown)
    # an obstacle rushing at an agent: the safety layer's moving rows, escape maneuvers and evasion plan
    scene = SafetyScene(states[:1], world.agent_radii[:1], np.array([[9.4, 5.1], [6.5, 5.0]]), np.array([[-2.0, 0.0], [0.0, 0.0]]),
                        np.array([0.4, 0.4]), world.arena, params.safety, params.drone)
    safe_input(np.zeros(2), scene, 0, {})


def run(args, params: Params) -> int:
    if not AGENT_IDS[0] <= args.id <= AGENT_IDS[1]:
        print(f"hunt agent: error: --id must be within {AGENT_IDS[0]}..{AGENT_IDS[1]}", file=sys.stderr, flush=True)
        return 2
    if params.max_tilt_deg > MAX_TILT_DEG:
        print(f"hunt agent: error: max_tilt_deg {params.max_tilt_deg} is beyond the protocol's {MAX_TILT_DEG} deg", file=sys.stderr, flush=True)
        return 2
    stopper = Stopper()
    keys = Keys(args.prefix)
    hello = Hello(args.id, incarnation(), code_version(), flat_fields(params))
    try:
        with open_session(args) as session:
            # The duplicate check mostly waits (live_tokens lets the session learn the others' tokens): warm up
            # meanwhile; both are done before this agent announces itself.
            with ThreadPoolExecutor(1) as pool:
                check = pool.submit(refuse_if_taken, session, keys, hello)
                warm_up(params)
                check.result()
            with AgentProcess(session, keys, args.id, params, args.stale_after, args.query_timeout / 1e3,
                              args.lockstep, hello, stopper) as proc:
                proc.run(stopper)
    except Duplicate as exc:
        print(f"hunt agent: error: {exc}", file=sys.stderr, flush=True)
        return 1
    return 0
