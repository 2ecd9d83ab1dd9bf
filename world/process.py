"""`hunt world --source sim`: the world as a process. It owns the clock and the episode, publishes the world
state on `<prefix>/world/state`, integrates the setpoints it receives on `<prefix>/agent/*/setpoint`, follows
who is alive on `<prefix>/alive/agent/**`, scores the episode and at its end publishes and prints the summary.

Episodes: every world process is one episode, named by its incarnation (`episode`, in its token
`<prefix>/alive/world/<episode>` and in every message); a setpoint of another episode, of an agent's second
incarnation, of a refused member, or for a tick not yet published is dropped and counted. A second world
refuses itself.
Clocks: lockstep (the next tick only when every hunting agent answered this one; the result equals the
in-process loop; a state whose answers do not come in `resend_after` is published again, so one lost message
costs that long, not the episode) or realtime (ticks on the wall clock; a missing setpoint is a deadline miss
and the agent's last one is held, for at most `hold_silent` s, after which its drone brakes to a hover).
Membership: an agent whose liveliness token goes stops hunting (its drone hovers, is an obstacle to the others
and lands after a while); when it comes back it hunts again; an unknown agent id that appears gets a drone at
`spawn_point`. A second incarnation of an id, and a member whose fingerprint (version, parameters) is not the
swarm's, never hunt; the summary's `refused` says who and why. With radio bridges (`<prefix>/radio/status`), a
robot hunts only while its drone flies. Motion capture: every new frame's poses go out on `<prefix>/world/poses`
as they come (the radio's extpos), with the episode.

The source is any `world.source.WorldSource`: the simulator or motion capture.
"""

from __future__ import annotations

import contextlib
import json
import logging
import queue
import sys
import threading
import time
from dataclasses import replace

import numpy as np

from agent.dynamics import bounce, step
from agent.messages import Hello, Roster, Setpoint, Status
from coordinator.messages import RoundRecord
from tools.net import DropCounter, Keys, Shell, Stopper, incarnation, live_tokens, open_session
from world.messages import Poses, summary_message
from world.referee import Referee
from world.scenario import Scenario
from world.sim import Simulator, spawn_point
from world.source import WorldSource
from world.wire import WAIT, MessageError, Waiting

log = logging.getLogger("hunt")
HELLO_WAIT = 5.0  # s after the agents' tokens a world with `--capture auto` waits for their hellos
CAPTURE = {"auto": None, "turned": True, "fixed": False}  # --capture: None reads it from the agents' hellos
GIVE_UP_AFTER = 3  # lockstep: ticks without an answer from a live agent before the episode is abandoned
RESEND_AFTER = 0.5  # s: lockstep, a state still unanswered is published again (an answer or an op was lost)


class Duplicate(RuntimeError):
    """Another world is running under this prefix; one line for the user."""


def not_member(sp: Setpoint) -> str:
    return f"agent {sp.agent_id} incarnation {sp.incarnation} is not a member"


class WorldProcess(Shell):
    def __init__(self, session, keys: Keys, source: WorldSource, lockstep: bool, hold: float,
                 time_limit: float | None, hold_silent: float = 0.3, answer_timeout: float = 10.0,
                 episode: int | None = None, resend_after: float = RESEND_AFTER, turning: bool | None = False) -> None:
        self.session, self.keys, self.source = session, keys, source
        self.scenario = scenario = source.scenario
        self.lockstep, self.hold_silent, self.answer_timeout, self.resend_after = lockstep, hold_silent, answer_timeout, resend_after
        self.episode = incarnation() if episode is None else episode
        self.dt = source.dt
        self.referee = Referee(scenario, "mpc", hold, time_limit, bool(turning))
        self.criterion_from_hellos = turning is None  # the ring the agents fly (their ring_turn) ends the episode
        self.drops = DropCounter(keys)
        self.events: queue.Queue = queue.Queue()
        self.agents, self.coordinators, self.worlds = Roster(), Roster(), Roster()
        self.alive: set[int] = set()  # accepted agents: bound incarnation, the swarm's fingerprint
        self._lock = threading.Condition()
        self._tick = -1
        self._time = 0.0
        self._published_at = 0.0
        self._answers: dict[int, Setpoint] = {}
        self._latency: list[float] = []
        self.last_answer: dict[int, float] = {}
        self.deadline_misses = 0
        self.late = 0
        self.resent = 0
        self.membership: list[dict] = []
        self.refused: list[dict] = []
        self._refused_noted: set = set()
        self._refused_since: dict = {}  # (agent, incarnation) -> when it was first seen refused
        self.counts: dict[str, dict] = {}  # "agent <id>" / "coordinator" -> its drop counts (from its messages)
        self.waiting = Waiting()  # hellos, statuses, round records, old setpoints that came before their sender's token
        self.aborted: str | None = None
        liveliness = session.liveliness()
        self._pub = session.declare_publisher(keys.world_state)
        # subscribed before the token appears: the agents say their hellos when they see it
        self._entities = [
            self._pub,
            session.declare_subscriber(keys.setpoints, self._on_setpoint),
            session.declare_subscriber(keys.statuses, self._on_status),
            session.declare_subscriber(keys.hellos, self._on_hello),
            session.declare_subscriber(keys.coordinator_round, self._on_round),
            liveliness.declare_subscriber(keys.alive_agents, self._on_alive, history=True),
            liveliness.declare_subscriber(keys.alive_coordinators, self._on_alive, history=True),
            liveliness.declare_subscriber(keys.alive_worlds, self._on_alive, history=True),
            liveliness.declare_token(keys.alive_world(self.episode)),
        ]
        self._airborne: dict[int, bool] = {}  # the radio bridges' latest word, applied at the next tick
        self._entities.append(session.declare_subscriber(keys.radio_status, self._on_radio))
        try:
            others = [t[2] for t in self._tokens(keys.alive_worlds) if t[2] != self.episode]
            if others:
                raise Duplicate(f"a world is already running (episode {min(others)}); this one does not start")
        except BaseException:
            self.close()
            raise

    def _tokens(self, key: str) -> list[tuple]:
        return [t for t in map(self.keys.token, live_tokens(self.session, key)) if t is not None]

    def _note(self, who: str, inc: int, reason: str, kind: str) -> None:
        """One line and one `refused` entry per (who, incarnation, kind of refusal)."""
        if (who, inc, kind) in self._refused_noted:
            return
        self._refused_noted.add((who, inc, kind))
        self.refused.append({"time": round(self._time, 3), "who": who, "incarnation": inc, "reason": reason})
        log.warning("%s (incarnation %d) refused: %s", who, inc, reason)

    def _on_alive(self, sample) -> None:
        t = self.drops.read_token(sample)
        if t is None:
            return
        role, name, inc, fp, gone = t
        with self._lock:
            if role == "world":
                if not gone and inc != self.episode:
                    self._note("world", inc, f"a second world (this episode is {self.episode})", "duplicate")
                return
            roster = self.agents if role == "agent" else self.coordinators
            if gone:
                roster.gone(name, inc)
            elif roster.appeared(name, inc, fp):
                who = f"agent {name}" if role == "agent" else "coordinator"
                self._note(who, inc, f"a second incarnation; {roster.bound(name)} keeps its place", "duplicate")
            for entry in self.waiting.retry(self._take, time.monotonic()):
                self.drops.drop(entry[1], f"a {entry[0]} nothing vouched for")
            if role == "coordinator":
                return
            accepted = self.agents.accepted_names()
            changed = accepted ^ self.alive
            self.alive = accepted
            self._lock.notify_all()
        for agent in sorted(changed):
            self.events.put((agent, agent in accepted))

    def _on_hello(self, sample) -> None:
        h = self.drops.read(sample, Hello.unpack, Keys.not_own)
        if h is not None:
            self._offer(("hello", str(sample.key_expr), h))

    def _ours(self, msg, key: str) -> str | None:
        """Why a setpoint or status is not of this episode on its own agent's key, or None."""
        return Keys.not_own(msg, key) or (None if msg.episode == self.episode else f"a message of episode {msg.episode}")

    def _offer(self, entry) -> None:
        """Take a decoded hello, status or round record, or let it wait for its sender's token."""
        with self._lock:
            if self._take(entry) == WAIT:
                for old in self.waiting.hold(entry, time.monotonic()):
                    self.drops.drop(old[1], f"a {old[0]} with no room to wait")

    def _take(self, entry):
        """(Under the lock.) A hello for the refusal lines; an agent's status or the coordinator's round record
        for the drop counts they carry (nothing else is read from them); a member's setpoint of an earlier
        episode counted late; WAIT while the sender's token may still be on its way."""
        kind, key, msg = entry
        if kind == "hello":
            why = self.agents.hello(msg)
            if why not in (None, WAIT):
                self.drops.drop(key, why)
            self._lock.notify_all()
            return why
        if kind == "setpoint":
            if self.agents.accepted(msg.agent_id, msg.incarnation):
                self.late += 1
                return None
            if self.agents.incarnations(msg.agent_id):
                self.drops.drop(key, not_member(msg))
                return None
            return WAIT
        if kind == "status":
            live = self.agents.incarnations(msg.agent_id)
            if self.agents.bound(msg.agent_id) == msg.incarnation:
                self.counts[f"agent {msg.agent_id}"] = msg.dropped
                return None
        else:
            live = self.coordinators.incarnations("coordinator")
            if msg.coordinator in live:
                self.counts["coordinator"] = msg.dropped
                return None
        if live:
            self.drops.drop(key, f"a {kind} of another incarnation")
            return None
        return WAIT

    def _on_setpoint(self, sample) -> None:
        now = time.monotonic()
        sp = self.drops.read(sample, Setpoint.unpack, Keys.not_own)
        if sp is None:
            return
        if sp.episode < self.episode:  # an answer to (or hover after) an earlier episode: it may beat its token
            self._offer(("setpoint", str(sample.key_expr), sp))
            return
        with self._lock:
            why = None
            if not self.agents.accepted(sp.agent_id, sp.incarnation):
                why = not_member(sp)
            elif sp.episode > self.episode:
                why = f"a setpoint of episode {sp.episode}"
            elif sp.tick > self._tick:
                why = f"a setpoint for tick {sp.tick}, not yet published"
            elif sp.tick == self._tick and sp.agent_id not in self._answers:
                self._answers[sp.agent_id] = sp
                self._latency.append(now - self._published_at)
                self.last_answer[sp.agent_id] = now
                self._lock.notify_all()
            elif sp.tick < self._tick:
                self.late += 1
        if why is not None:
            self.drops.drop(str(sample.key_expr), why)

    def _on_status(self, sample) -> None:
        st = self.drops.read(sample, Status.unpack, self._ours)
        if st is not None:
            self._offer(("status", str(sample.key_expr), st))

    def _on_round(self, sample) -> None:
        rec = self.drops.read(sample, RoundRecord.unpack,
                              lambda r, key: None if r.episode == self.episode else f"a round record of episode {r.episode}")
        if rec is not None:
            self._offer(("round record", str(sample.key_expr), rec))

    def _on_radio(self, sample) -> None:
        from tools.radio import RadioStatus  # (tools.radio imports this module)

        try:
            status = RadioStatus.unpack(sample.payload.to_bytes())
        except MessageError as exc:
            self.drops.drop(str(sample.key_expr), str(exc))
            return
        with self._lock:
            self._airborne.update({agent: hunting for _, agent, _, hunting in status.drones})

    def _forward_poses(self, done: threading.Event) -> None:
        """Every new motion-capture frame's poses to the radio bridges, at the capture rate."""
        while not done.is_set():
            poses = self.source.poses(timeout=0.1)
            if poses and not done.is_set():
                self.session.put(self.keys.world_poses, Poses.of(self._tick, poses, self.episode).pack())

    def wait_for_agents(self, ids, stopper: Stopper, timeout: float, extra_tokens=()) -> bool:
        """Until every agent in `ids` has a token (refused or not: it is there) and each of `extra_tokens`."""
        deadline = time.monotonic() + timeout
        for key in extra_tokens:
            while not stopper.stopped and time.monotonic() < deadline:
                if any(True for _ in self.session.liveliness().get(key, timeout=0.5)):
                    break
            else:
                return False
        with self._lock:
            there = self._lock.wait_for(lambda: stopper.stopped or set(ids) <= set(self.agents.names()),
                                        timeout=max(0.0, deadline - time.monotonic())) and not stopper.stopped
            if there and self.criterion_from_hellos:
                self._lock.wait_for(lambda: stopper.stopped or self._swarm_ring_turn() is not None,
                                    timeout=max(0.0, min(HELLO_WAIT, deadline - time.monotonic())))
                turning = self._swarm_ring_turn()
                if turning is None:
                    log.warning("no agent's hello in %.0f s: the episode ends on the turned ring (agents with "
                                "ring_turn=false need --capture fixed)", HELLO_WAIT)
                self.referee.judge_on(turning is not False)
            return there and not stopper.stopped

    def _swarm_ring_turn(self) -> bool | None:
        """(Under the lock.) The `ring_turn` the swarm's hellos say (the accepted agents share every parameter)."""
        for name in sorted(self.agents.accepted_names(), key=str):
            h = self.agents.hello_of(name)
            if h is not None:
                return bool(h.params.get("ring_turn", True))
        return None

    def _membership(self, world_time: float) -> bool:
        """Apply the liveliness and radio changes that came; True if the set of drones or hunters changed."""
        return self._liveliness(world_time) | self._radio(world_time)

    def _radio(self, world_time: float) -> bool:
        with self._lock:
            airborne, self._airborne = self._airborne, {}
        changed = False
        for agent, up in sorted(airborne.items()):
            if self.source.set_airborne(agent, up):
                self.membership.append({"time": round(world_time, 3), "agent": agent, "event": "airborne" if up else "down"})
                log.info("agent %d's drone %s", agent, "flies: it hunts" if up else "does not fly: it is an obstacle")
                changed = True
        return changed

    def _liveliness(self, world_time: float) -> bool:
        src = self.source
        changed = False
        with self._lock:
            self._time = world_time
            for entry in self.waiting.expired(time.monotonic()):
                self.drops.drop(entry[1], f"a {entry[0]} nothing vouched for in {self.waiting.patience:.0f} s")
            for agent in self.agents.names():
                if not self.agents.accepted(agent):
                    # one line once its hello can say how it differs (it comes after its token), or after a second
                    since = self._refused_since.setdefault((agent, self.agents.bound(agent)), time.monotonic())
                    if self.agents.can_say_why(agent) or time.monotonic() - since > self.waiting.patience:
                        self._note(f"agent {agent}", self.agents.bound(agent), self.agents.why_refused(agent), "fingerprint")
        while True:
            try:
                agent, up = self.events.get_nowait()
            except queue.Empty:
                return changed
            if up and not src.has_agent(agent):
                p = spawn_point(self.scenario, src.state())
                src.add_agent(agent, p)
                self.membership.append({"time": round(world_time, 3), "agent": agent, "event": "joined", "at": [round(float(x), 3) for x in p]})
                log.info("agent %d joined at (%.2f, %.2f)", agent, *p)
                changed = True
            elif src.has_agent(agent) and src.is_hunting(agent) != up:
                src.set_hunting(agent, up)
                self.membership.append({"time": round(world_time, 3), "agent": agent, "event": "back" if up else "left"})
                log.info("agent %d %s", agent, "is back" if up else "left: its drone hovers")
                changed = True

    def _state(self):
        return replace(self.source.state(), episode=self.episode)

    def _publish(self, world) -> None:
        with self._lock:
            self._tick, self._answers = world.tick, {}
            self._published_at = time.monotonic()
        self._pub.put(world.pack())

    def _wait_answers(self, world, hunting: set, stopper: Stopper) -> tuple[bool, dict]:
        """Lockstep: every live hunter's setpoint for this tick; the state is published again every
        `resend_after` s until then (each agent answers a repeat with what it sent), for `answer_timeout` s."""
        deadline = time.monotonic() + self.answer_timeout
        packed = None
        while True:
            with self._lock:
                ok = self._lock.wait_for(lambda: stopper.stopped or hunting & self.alive <= set(self._answers),
                                         timeout=max(0.0, min(self.resend_after, deadline - time.monotonic())))
                answers = dict(self._answers)
            if ok or time.monotonic() >= deadline:
                return ok, answers
            packed = packed or world.pack()
            self.resent += 1
            self._pub.put(packed)

    def run(self, stopper: Stopper) -> dict:
        src = self.source
        poses_done = threading.Event()
        forward = threading.Thread(target=self._forward_poses, args=(poses_done,), daemon=True)
        if src.poses() is not None:
            forward.start()
        try:
            return self._run(stopper)
        finally:
            poses_done.set()
            if forward.is_alive():
                forward.join()

    def _run(self, stopper: Stopper) -> dict:
        src = self.source
        with self._lock:
            absent = [int(a) for a in src.state().agent_ids if int(a) not in self.alive]
        for agent in absent:  # here but refused (or gone already): its drone never hunts
            self.events.put((agent, False))
        self._membership(0.0)
        world = self._state()
        self.referee.start(world)
        started = time.monotonic()
        t0 = started
        timeouts = 0
        while not self.referee.over and not stopper.stopped:
            if self._membership(world.time):
                world = self._state()
            hunting = set(int(a) for a in world.agent_ids)
            self._publish(world)
            if self.lockstep:
                ok, answers = self._wait_answers(world, hunting, stopper)
                if not ok:
                    log.warning("tick %d: no setpoint from agents %s in %.0f s", world.tick, sorted(hunting - set(answers)), self.answer_timeout)
                    timeouts += 1
                    if timeouts >= GIVE_UP_AFTER:
                        self.aborted = (f"agents {sorted(hunting - set(answers))} are alive but sent no setpoint for {GIVE_UP_AFTER} ticks "
                                        "(access control, or a one-way network?)")
                        log.error("%s: the episode ends", self.aborted)
                        break
                else:
                    timeouts = 0
            else:
                due = t0 + (world.tick + 1) * self.dt
                stopper.wait(max(0.0, due - time.monotonic()))
                with self._lock:
                    answers = dict(self._answers)
            missing = hunting - set(answers)
            self.deadline_misses += len(missing)
            now = time.monotonic()
            silent = frozenset(a for a in missing if now - self.last_answer.get(a, started) > self.hold_silent)
            self.referee.answered(answers)
            world = replace(src.step(answers, silent), episode=self.episode)
            self.referee.update(world)
        summary = self.referee.summary(time.monotonic() - started)
        lat = np.asarray(self._latency) * 1e3
        with self._lock:
            counts = {"world": self.drops.snapshot(), **{k: dict(v) for k, v in sorted(self.counts.items())}}
        summary.update(
            clock="lockstep" if self.lockstep else "realtime",
            latency_ms={"p50": _pct(lat, 50), "p99": _pct(lat, 99), "max": _pct(lat, 100), "n": int(len(lat))},
            deadline_misses=self.deadline_misses,
            late_setpoints=self.late,
            resent_states=self.resent,
            dropped_messages=self.drops.count,
            drops=counts,
            membership=self.membership,
            refused=self.refused,
            interrupted=bool(stopper.stopped),
            aborted=self.aborted,
            episode=self.episode,
        )
        self.session.put(self.keys.world_summary, summary_message(summary, self.episode))
        return summary

def _pct(values: np.ndarray, q: float) -> float | None:
    return round(float(np.percentile(values, q)), 3) if len(values) else None


def make_source(args, scenario: Scenario | None) -> tuple[WorldSource, list[int]]:
    """(source, agent ids to wait for) for `--source`."""
    if args.source == "sim":
        ids = range(len(scenario.agents)) if args.wait_agents is None else range(args.wait_agents)
        return Simulator(scenario, dt=args.dt, alpha=args.alpha), list(ids)
    from world import robots
    from world.mocap import MocapReader, MocapSource, RehearsalReader, mock_bodies

    config = robots.load(args.robots)
    options = dict(args.mocap_option)
    if args.mocap_host:
        options.setdefault("hostname", args.mocap_host)
    if args.mocap_type == "mock":
        options.setdefault("rigid_bodies", mock_bodies(config))
    if args.mocap_type == "rehearsal":
        reader = RehearsalReader(args.mocap_host or "", connect_timeout=args.mocap_timeout)
    else:
        reader = MocapReader(args.mocap_type, options, connect_timeout=args.mocap_timeout)
    source = MocapSource(config, reader, dt=args.dt)
    ids = [r.agent_id for r in config.robots] if args.wait_agents is None else list(range(args.wait_agents))
    return source, ids


def check(source) -> int:
    """`--check`: which configured bodies the motion capture sees."""
    time.sleep(0.5)
    seen = source.reader.snapshot()
    cfg = source.config
    names = [r.body for r in cfg.robots] + [cfg.target.body] + [o.body for o in cfg.obstacles]
    from world.mocap import heading

    for n in names:
        print(f"{n}: " + (f"at ({seen[n][0][0]:.3f}, {seen[n][0][1]:.3f}, {seen[n][0][2]:.3f}), heading {heading(seen[n][3]):.1f} deg"
                          if n in seen else "MISSING"))
    return 0 if all(n in seen for n in names) else 1


def run(args, scenario: Scenario | None) -> int:
    stopper = Stopper()
    try:
        source, ids = make_source(args, scenario)
    except ValueError as exc:
        print(f"hunt world: error: {exc}", file=sys.stderr, flush=True)
        return 2
    keys = Keys(args.prefix)
    with contextlib.closing(source):
        if getattr(args, "check", False):
            return check(source)
        if args.source == "sim":  # the compiled drone model and obstacle motion, loaded before the world announces itself
            step(np.zeros((2, 6)), np.zeros((2, 2)), args.dt, args.alpha)
            bounce(np.zeros((1, 2)), np.zeros((1, 2)), np.ones(1), (10.0, 10.0), args.dt)
        time_limit = args.time_limit if args.time_limit is not None else (None if args.source == "sim" else 600.0)
        try:
            with open_session(args) as session, WorldProcess(session, keys, source, args.lockstep, args.hold, time_limit,
                                                                        turning=CAPTURE[args.capture]) as proc:
                extra = [keys.alive_coordinators] if args.wait_coordinator else []
                if not proc.wait_for_agents(ids, stopper, args.start_timeout, extra):
                    if stopper.stopped:
                        return 130
                    print(f"hunt world: error: agents {sorted(set(ids) - set(proc.agents.names()))} (or the coordinator) did not show up in {args.start_timeout:.0f} s", file=sys.stderr, flush=True)
                    return 1
                summary = proc.run(stopper)
                print(json.dumps(summary, separators=(",", ":")), flush=True)
        except Duplicate as exc:
            print(f"hunt world: error: {exc}", file=sys.stderr, flush=True)
            return 1
    return 0
