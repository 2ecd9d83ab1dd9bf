"""`hunt world --source sim`: the world as a process. It owns the clock, publishes the world state on
`<prefix>/world/state`, integrates the setpoints it receives on `<prefix>/agent/*/setpoint`, follows who is
alive on `<prefix>/alive/agent/*`, scores the episode and at its end publishes and prints the summary.

Clocks: lockstep (the next tick only when every hunting agent answered this one; the result equals the
in-process loop) or realtime (ticks on the wall clock; a missing setpoint is a deadline miss and the agent's
last one is held, for at most `hold_silent` s, after which its drone brakes to a hover).
Membership: an agent whose liveliness token goes stops hunting (its drone hovers, is an obstacle to the others
and lands after a while); when it comes back it hunts again; an unknown agent id that appears gets a drone at
`spawn_point`. With radio bridges (`<prefix>/radio/status`), a robot hunts only while its drone flies.
Motion capture: every new frame's poses go out on `<prefix>/world/poses` as they come (the radio's extpos).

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

import numpy as np

from agent.dynamics import bounce, step
from agent.messages import Setpoint
from tools.net import DropCounter, Keys, Shell, Stopper, open_session
from world.referee import Referee
from world.scenario import Scenario
from world.sim import Simulator, spawn_point
from world.source import WorldSource
from world.wire import MessageError, pack

log = logging.getLogger("hunt")
SUMMARY_SCHEMA = "hunt.summary/1"
GIVE_UP_AFTER = 3  # lockstep: ticks without an answer from a live agent before the episode is abandoned
POSES_SCHEMA = "hunt.poses/1"  # {tick, bodies: {name: [x, y, z, qx, qy, qz, qw]}, motion: {name: [vx, vy, ax, ay]}}: for the radio


class WorldProcess(Shell):
    def __init__(self, session, keys: Keys, source: WorldSource, lockstep: bool, hold: float,
                 time_limit: float | None, hold_silent: float = 0.3, answer_timeout: float = 10.0) -> None:
        self.session, self.keys, self.source = session, keys, source
        self.scenario = scenario = source.scenario
        self.lockstep, self.hold_silent, self.answer_timeout = lockstep, hold_silent, answer_timeout
        self.dt = source.dt
        self.referee = Referee(scenario, "mpc", hold, time_limit)
        self.drops = DropCounter()
        self.events: queue.Queue = queue.Queue()
        self.alive: set[int] = set()
        self._lock = threading.Condition()
        self._tick = -1
        self._published_at = 0.0
        self._answers: dict[int, Setpoint] = {}
        self._latency: list[float] = []
        self.last_answer: dict[int, float] = {}
        self.deadline_misses = 0
        self.late = 0
        self.membership: list[dict] = []
        self.aborted: str | None = None
        self._pub = session.declare_publisher(keys.world_state)
        self._entities = [
            self._pub,
            session.declare_subscriber(keys.setpoints, self._on_setpoint),
            session.liveliness().declare_subscriber(keys.alive_agents, self._on_alive, history=True),
            session.liveliness().declare_token(keys.alive_world),
        ]
        self._airborne: dict[int, bool] = {}  # the radio bridges' latest word, applied at the next tick
        self._entities.append(session.declare_subscriber(keys.radio_status, self._on_radio))

    def _on_alive(self, sample) -> None:
        agent = Keys.last_int(sample.key_expr)
        if agent is None:
            self.drops.drop(str(sample.key_expr), "not an agent id")
            return
        gone = str(sample.kind).endswith("DELETE")
        with self._lock:
            (self.alive.discard if gone else self.alive.add)(agent)
            self._lock.notify_all()
        self.events.put((agent, not gone))

    def _on_setpoint(self, sample) -> None:
        now = time.monotonic()
        key = str(sample.key_expr)
        try:
            sp = Setpoint.unpack(sample.payload.to_bytes())
            if Keys.last_int(key) != sp.agent_id:
                raise MessageError(f"setpoint of agent {sp.agent_id} on another agent's key")
        except MessageError as exc:
            self.drops.drop(key, str(exc))
            return
        with self._lock:
            if sp.tick == self._tick and sp.agent_id not in self._answers:
                self._answers[sp.agent_id] = sp
                self._latency.append(now - self._published_at)
                self.last_answer[sp.agent_id] = now
                self._lock.notify_all()
            elif sp.tick < self._tick:
                self.late += 1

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
                self.session.put(self.keys.world_poses, pack({"schema": POSES_SCHEMA, "tick": self._tick,
                                                             "bodies": {n: p for n, (p, _) in poses.items()},
                                                             "motion": {n: m for n, (_, m) in poses.items()}}))

    def wait_for_agents(self, ids, stopper: Stopper, timeout: float, extra_tokens=()) -> bool:
        deadline = time.monotonic() + timeout
        for key in extra_tokens:
            while not stopper.stopped and time.monotonic() < deadline:
                if any(True for _ in self.session.liveliness().get(key, timeout=0.5)):
                    break
            else:
                return False
        with self._lock:
            return self._lock.wait_for(lambda: stopper.stopped or set(ids) <= self.alive, timeout=max(0.0, deadline - time.monotonic())) and not stopper.stopped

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
        world = src.state()
        self.referee.start(world)
        started = time.monotonic()
        t0 = started
        timeouts = 0
        while not self.referee.over and not stopper.stopped:
            if self._membership(world.time):
                world = src.state()
            hunting = set(int(a) for a in world.agent_ids)
            with self._lock:
                self._tick, self._answers = world.tick, {}
                self._published_at = time.monotonic()
            self._pub.put(world.pack())
            if self.lockstep:
                with self._lock:
                    ok = self._lock.wait_for(
                        lambda: stopper.stopped or hunting & self.alive <= set(self._answers), timeout=self.answer_timeout
                    )
                    answers = dict(self._answers)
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
            world = src.step(answers, silent)
            self.referee.update(world)
        summary = self.referee.summary(time.monotonic() - started)
        lat = np.asarray(self._latency) * 1e3
        summary.update(
            clock="lockstep" if self.lockstep else "realtime",
            latency_ms={"p50": _pct(lat, 50), "p99": _pct(lat, 99), "max": _pct(lat, 100), "n": int(len(lat))},
            deadline_misses=self.deadline_misses,
            late_setpoints=self.late,
            dropped_messages=self.drops.count,
            membership=self.membership,
            interrupted=bool(stopper.stopped),
            aborted=self.aborted,
        )
        self.session.put(self.keys.world_summary, pack({"schema": SUMMARY_SCHEMA, **summary}))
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
        with open_session(args) as session, WorldProcess(session, keys, source, args.lockstep, args.hold, time_limit) as proc:
            extra = [keys.alive_coordinator] if args.wait_coordinator else []
            if not proc.wait_for_agents(ids, stopper, args.start_timeout, extra):
                if stopper.stopped:
                    return 130
                print(f"hunt world: error: agents {sorted(set(ids) - proc.alive)} (or the coordinator) did not show up in {args.start_timeout:.0f} s", file=sys.stderr, flush=True)
                return 1
            summary = proc.run(stopper)
            print(json.dumps(summary, separators=(",", ":")), flush=True)
    return 0
