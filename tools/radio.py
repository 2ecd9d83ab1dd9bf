"""`hunt radio --robots robots.toml`: the one process that owns the Crazyradio (one process per dongle). It
connects every robot with cflib, takes off, forwards each agent's setpoint with `send_zdistance_setpoint` at
the control rate and each robot's mocap pose with `extpos`, and lands everyone on Ctrl-C.

Safety, per drone (`DroneLink`):
- setpoints older than `silence` (0.3 s): hover (zero roll and pitch at the hold height); silent for
  `land_after` more: land (height ramps down), then stop the motors;
- roll or pitch beyond the attitude limit: clamped, counted;
- a lost link is logged; the other drones fly on.
"""

from __future__ import annotations

import logging
import math
import sys
import threading
import time
from dataclasses import dataclass, field, replace

from agent.dynamics import MAX_TILT_DEG
from agent.messages import Setpoint
from world.messages import Poses
from world.wire import MessageError
from tools.net import DropCounter, Keys, Stopper, open_session
from world.robots import Robot, RobotConfig

log = logging.getLogger("hunt")
TAKEOFF_S = 2.0  # height ramp up
LAND_S = 2.0  # height ramp down
SILENCE_S = 0.3  # no setpoint for this long: hover
LAND_AFTER_S = 3.0  # hovering without setpoints for this long: land


@dataclass
class DroneLink:
    """One Crazyflie: what to send it at each tick. `cf` is a cflib `Crazyflie` (or anything with its
    `commander` and `extpos`)."""

    robot: Robot
    cf: object
    height: float
    max_tilt: float = MAX_TILT_DEG
    state: str = "takeoff"  # takeoff, flying, hover, landing, landed, lost
    since: float = 0.0
    last: Setpoint | None = None
    last_at: float = -math.inf
    clamped: int = 0
    sent: int = 0
    z: float = 0.0
    events: list = field(default_factory=list)

    def _set(self, state: str, now: float) -> None:
        if state != self.state:
            self.events.append((round(now, 3), state))
            log.info("%s: %s", self.robot.name, state)
        self.state, self.since = state, now

    def take(self, sp: Setpoint, now: float) -> None:
        roll = max(-self.max_tilt, min(self.max_tilt, sp.roll))
        pitch = max(-self.max_tilt, min(self.max_tilt, sp.pitch))
        if (roll, pitch) != (sp.roll, sp.pitch):
            self.clamped += 1
        self.last = replace(sp, roll=roll, pitch=pitch)
        self.last_at = now

    def land(self, now: float) -> None:
        if self.state not in ("landing", "landed", "lost"):
            self._set("landing", now)

    def tick(self, now: float) -> None:
        if self.state in ("landed", "lost"):
            return
        t = now - self.since
        try:
            if self.state == "takeoff":
                self.z = self.height * min(1.0, t / TAKEOFF_S)
                self._send(0.0, 0.0, 0.0, self.z)
                if t >= TAKEOFF_S:
                    self._set("flying" if now - self.last_at <= SILENCE_S else "hover", now)
            elif self.state in ("flying", "hover"):
                fresh = now - self.last_at <= SILENCE_S
                if fresh:
                    if self.state != "flying":
                        self._set("flying", now)
                    sp = self.last
                    self._send(sp.roll, sp.pitch, sp.yaw_rate, self.height)
                else:
                    if self.state != "hover":
                        self._set("hover", now)
                    self._send(0.0, 0.0, 0.0, self.height)
                    if now - self.since >= LAND_AFTER_S:
                        self._set("landing", now)
            elif self.state == "landing":
                self.z = self.height * max(0.0, 1.0 - t / LAND_S)
                if self.z > 0.0:
                    self._send(0.0, 0.0, 0.0, self.z)
                else:
                    self.cf.commander.send_stop_setpoint()
                    self._set("landed", now)
        except Exception as exc:  # the link went away under us
            self.lost(now, f"{type(exc).__name__}: {exc}")

    def _send(self, roll: float, pitch: float, yaw_rate: float, z: float) -> None:
        self.cf.commander.send_zdistance_setpoint(roll, pitch, yaw_rate, z)
        self.sent += 1

    def pose(self, x: float, y: float, z: float, q: tuple) -> None:
        if self.state in ("landed", "lost"):
            return
        try:
            self.cf.extpos.send_extpose(x, y, z, *q)
        except Exception as exc:
            self.lost(time.monotonic(), f"{type(exc).__name__}: {exc}")

    def lost(self, now: float, why: str) -> None:
        if self.state != "lost":
            log.warning("%s (%s): link lost (%s); the others fly on", self.robot.name, self.robot.uri, why)
            self._set("lost", now)


class Bridge:
    """Every drone of one radio: setpoints in from Zenoh, commands out at `rate` Hz."""

    def __init__(self, config: RobotConfig, links: dict[int, DroneLink], rate: float = 10.0) -> None:
        self.config, self.links, self.period = config, links, 1.0 / rate
        self.drops = DropCounter()
        self.unknown: set[int] = set()
        self.incarnation: dict[int, int] = {}  # agent -> the incarnation whose setpoints it flies
        self._lock = threading.Lock()

    def on_setpoint(self, data: bytes, key: str, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        try:
            sp = Setpoint.unpack(data)
            if Keys.last_int(key) != sp.agent_id:
                raise MessageError("setpoint on another agent's key")
        except MessageError as exc:
            self.drops.drop(key, str(exc))
            return
        link = self.links.get(sp.agent_id)
        if link is None:
            if sp.agent_id not in self.unknown:
                self.unknown.add(sp.agent_id)
                log.warning("setpoints for agent %d, which no robot in %s is: ignored", sp.agent_id, self.config.source)
            return
        with self._lock:
            bound = self.incarnation.get(sp.agent_id)
            if bound is not None and bound != sp.incarnation and now - link.last_at <= SILENCE_S:
                self.drops.drop(key, f"a second incarnation of agent {sp.agent_id} ({sp.incarnation}); {bound} flies")
                return
            self.incarnation[sp.agent_id] = sp.incarnation  # the first; or a new one after the old went silent
            link.take(sp, now)

    def on_poses(self, poses: dict) -> None:
        for link in self.links.values():
            p = poses.get(link.robot.body)
            if p is not None and len(p) == 7:
                link.pose(p[0], p[1], p[2], tuple(p[3:7]))

    def tick(self, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        with self._lock:
            for link in self.links.values():
                link.tick(now)

    def land_all(self, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        with self._lock:
            for link in self.links.values():
                link.land(now)

    def all_down(self) -> bool:
        return all(link.state in ("landed", "lost") for link in self.links.values())

    def run(self, stopper: Stopper, landing_timeout: float = LAND_S + 2.0) -> None:
        start = time.monotonic()
        for link in self.links.values():
            link.since = start
        k = 0
        while not stopper.stopped:
            self.tick()
            k += 1
            stopper.wait(max(0.0, start + k * self.period - time.monotonic()))
        self.land_all()
        deadline = time.monotonic() + landing_timeout
        while not self.all_down() and time.monotonic() < deadline:
            self.tick()
            time.sleep(self.period)

    def report(self) -> dict:
        return {link.robot.name: {"state": link.state, "sent": link.sent, "clamped": link.clamped, "events": link.events}
                for link in self.links.values()}


def connect_crazyflie(robot: Robot, timeout: float = 10.0):
    """A connected cflib Crazyflie, or None (logged) if it cannot be reached."""
    import cflib.crtp
    from cflib.crazyflie import Crazyflie

    if not log.isEnabledFor(logging.INFO):
        logging.getLogger("cflib").setLevel(logging.CRITICAL)  # it logs its own tracebacks; we say it in one line
    cflib.crtp.init_drivers()
    cf = Crazyflie(rw_cache=None)
    done = threading.Event()
    result = {}
    cf.connected.add_callback(lambda uri: (result.setdefault("ok", True), done.set()))
    cf.connection_failed.add_callback(lambda uri, msg: (result.setdefault("error", msg), done.set()))
    try:
        cf.open_link(robot.uri)
    except Exception as exc:
        log.warning("%s (%s): cannot open the link: %s", robot.name, robot.uri, exc)
        return None
    if not done.wait(timeout) or "ok" not in result:
        why = str(result.get("error", "timeout")).strip().splitlines()
        log.warning("%s (%s): not connected: %s", robot.name, robot.uri, why[0] if why else "no answer")
        cf.close_link()
        return None
    return cf


def run(args) -> int:
    from world import robots as rb

    config = rb.load(args.robots)
    stopper = Stopper()
    links: dict[int, DroneLink] = {}
    crazyflies = []
    chosen = [r for r in config.robots if not args.robot or r.name in args.robot]
    unknown = sorted(set(args.robot or ()) - {r.name for r in config.robots})
    if unknown:
        print(f"hunt radio: error: no robot named {unknown[0]!r} in {config.source}", file=sys.stderr, flush=True)
        return 2
    for robot in chosen:
        cf = connect_crazyflie(robot)
        if cf is None:
            continue
        crazyflies.append(cf)
        cf.connection_lost.add_callback(lambda uri, msg, r=robot: links[r.agent_id].lost(time.monotonic(), msg))
        links[robot.agent_id] = DroneLink(robot, cf, config.height)
    if not links:
        print("hunt radio: error: no robot could be reached", file=sys.stderr, flush=True)
        return 1
    bridge = Bridge(config, links, args.rate)
    keys = Keys(args.prefix)

    def poses(sample):
        try:
            bridge.on_poses(Poses.unpack(sample.payload.to_bytes()).bodies)
        except MessageError as exc:
            bridge.drops.drop(str(sample.key_expr), str(exc))

    try:
        with open_session(args) as session:
            subscribers = [  # held: a subscriber lives as long as its object
                session.declare_subscriber(keys.setpoints, lambda s: bridge.on_setpoint(s.payload.to_bytes(), str(s.key_expr))),
                session.declare_subscriber(keys.world_poses, poses),
            ]
            bridge.run(stopper)
            del subscribers
    finally:
        for cf in crazyflies:
            try:
                cf.close_link()
            except Exception:
                pass
    for name, r in bridge.report().items():
        print(f"{name}: {r['state']}, {r['sent']} setpoints sent, {r['clamped']} clamped", flush=True)
    return 0
