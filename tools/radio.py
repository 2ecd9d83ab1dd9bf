"""`hunt radio --robots robots.toml`: the one process that owns the Crazyradio (one per dongle). It connects
every robot with cflib, sets its firmware up, waits on the ground until the drone's pose and world states flow,
takes off, forwards each agent's setpoint, streams each drone's mocap pose as extpose at the capture rate, and
brakes and lands every drone where it is on Ctrl-C, SIGTERM or `hunt stop`. It exits once every drone is down.

Per drone (`DroneLink`), in order: `waiting` on the ground (extposes stream; after `POSES_BEFORE_RESET_S` of
them the Kalman filter is reset) -> `arming` -> `takeoff` (the firmware's hover setpoint, velocity held at
zero, height ramped up) -> `flying` (the agent's roll and pitch with `send_zdistance_setpoint`) <-> `holding`
(the firmware's hover setpoint, its velocity ramped from the drone's own to zero at HOLD_DECELERATION: it
brakes to a stop and holds there; agent/dynamics.py) -> `landing` (the same, height ramped down: it descends
braked, where it is) -> `landed`; `lost` when cflib reports the link gone. Landed and lost
are final: a drone a failsafe put down stays down until the bridge is restarted.

Safety rules, per drone:
- no setpoint from its agent for `SILENCE_S` (or its agent's liveliness token gone: at once), no pose of its
  body for `POSE_SILENCE_S`, or no world state for `WORLD_SILENCE_S`: it holds; its agent silent `LAND_AFTER_S`
  more, its pose missing `POSE_LAND_S`, the world silent `WORLD_LAND_S` or flagged stale `WORLD_STALE_LAND_S`:
  it lands. An agent's "hover" setpoint holds it.
- roll or pitch beyond the attitude limit, or a yaw rate beyond `MAX_YAW_RATE`: clamped; beyond `OUT_OF_RANGE`
  times the limit, or not a number: the setpoint is refused (the last good one stands). Both are counted; a
  bad message never drops a connected drone, and a send that fails is counted, not fatal.
- the agents' roll and pitch are in the world frame (they assume heading 0): the bridge turns them into the
  drone's body frame by the heading of its mocap quaternion, and negates the pitch for the firmware, whose
  legacy pitch is positive nose up (accelerating toward -x; crazyflie-firmware position_controller_pid.c).
"""

from __future__ import annotations

import contextlib
import getpass
import json
import logging
import math
import socket
import sys
import threading
import time
from dataclasses import dataclass, field, replace

import numpy as np

from agent.dynamics import MAX_TILT_DEG, acceleration_to_setpoint, clamp_tilt, hold_velocity, max_acceleration, setpoint_to_acceleration
from agent.messages import Setpoint
from tools.net import DropCounter, Keys, Stopper, incarnation, live_tokens, open_session
from world.messages import Poses, WorldState
from world.mocap import heading
from world.robots import Robot, RobotConfig
from world.wire import AGENT_IDS, MessageError, array, choice, decode, flag, int_in, integer, items, obj, pack, text

log = logging.getLogger("hunt")
SILENCE_S = 0.3  # agent's setpoints older than this: hold
LAND_AFTER_S = 3.0  # holding for a silent agent this long: land
FIRST_SETPOINT_S = 1.0  # just airborne: its agent (which hunts once the world counts the drone in) has this long
POSE_SILENCE_S = 0.2  # its rigid body unseen this long (20 frames at 100 Hz): hold
POSE_LAND_S = 2.0  # unseen this long: land
WORLD_SILENCE_S = 0.3  # no world state this long: hold
WORLD_LAND_S = 1.0  # no world state this long: land
WORLD_STALE_LAND_S = 5.0  # the world flagged stale (a needed body or the target lost) this long: land
POSES_BEFORE_RESET_S = 1.0  # extposes streaming this long on the ground: reset the Kalman filter
RESET_SETTLE_S = 1.0  # then this long for it to settle before arming
ARM_S = 1.0  # from the arming request to the take-off
TAKEOFF_S = 2.0  # height ramp up
MIN_TAKEOFF = 0.5  # part of the hold height the mocap must show after the take-off, or it lands again
LAND_SPEED = 0.5  # m/s, the height ramp down
LAND_SETTLE_S = 1.5  # at height 0, at most this long before the motors stop
CUT_Z = 0.08  # m (mocap): low enough to stop the motors
MAX_YAW_RATE = 90.0  # deg/s
OUT_OF_RANGE = 2.0  # beyond this many times a limit a setpoint is refused, not clamped
MAX_MOTION_AGE_S = 0.5  # s: an older estimate of a drone's velocity is not used to start a hold
MAX_HOLDS_KEPT = 20  # hold starts a drone's report lists
MAX_POSITION = 1000.0  # m: a pose farther out is garbage
STATUS_EVERY = 0.5  # s between status messages (and at every change)
STOP_TIMEOUT = 15.0  # s the bridge waits for its drones to land before it lets go
LANDED_LINGER_S = 2.5  # s after the last landing before the links close: the firmware counts a drone as flying
# for 2 s after its motors stop, and the zero setpoint cflib's close_link sends would then lock it
# The firmware set-up before anything flies (each write confirmed): the Kalman filter (the only estimator
# that takes motion capture), the PID controller (Mellinger ignores z-distance roll and pitch), the tilt of its
# hover (velocity) control capped at the attitude limit (it is 20 deg), and Crazyswarm2's standard deviations
# for mocap poses (crazyflie/config/crazyflies.yaml).
FIRMWARE_PARAMS = {"stabilizer.estimator": 2, "stabilizer.controller": 1, "posCtlPid.rLimit": MAX_TILT_DEG,
                   "posCtlPid.pLimit": MAX_TILT_DEG, "locSrv.extPosStdDev": 1e-3, "locSrv.extQuatStdDev": 0.05}
FINAL = ("landed", "lost")
STATES = ("waiting", "arming", "takeoff", "flying", "holding", "landing") + FINAL
MAX_DRONES = 64  # drones of one bridge in a radio status
MAX_NAME = 64  # characters of a robot name, of who asked for a stop
AIRBORNE = ("takeoff", "flying", "holding", "landing")
STATUS_SCHEMA = "hunt.radio_status/1"
STOP_SCHEMA = "hunt.stop/1"
STOP_ACK_SCHEMA = "hunt.stop_ack/1"


def bounded(value: float, limit: float) -> tuple[float | None, bool]:
    """(value within +-limit, clamped?); None: beyond OUT_OF_RANGE * limit, refused."""
    if abs(value) <= limit:
        return value, False
    if abs(value) <= OUT_OF_RANGE * limit:
        return math.copysign(limit, value), True
    return None, False


@dataclass
class WorldView:
    """What the bridge knows of the world: when the last world state came, and since when it says stale."""

    at: float = -math.inf
    stale_since: float | None = None

    def silent_for(self, now: float) -> float:
        return now - self.at


@dataclass
class DroneLink:
    """One Crazyflie: what to send it, tick by tick. `cf` is a cflib `Crazyflie` (or anything with its
    `commander`, `extpos`, `param` and `supervisor`)."""

    robot: Robot
    cf: object
    height: float
    max_tilt: float = MAX_TILT_DEG
    state: str = "waiting"
    since: float = 0.0
    setpoint: Setpoint | None = None  # the last accepted one (clamped), in the agents' world frame
    setpoint_at: float = -math.inf
    grace_until: float = -math.inf
    ticked_at: float = -math.inf
    agent_gone: bool = False  # its agent's liveliness token went (a killed process: milliseconds)
    motion: tuple | None = None  # (vx, vy, ax, ay, when): the world's estimate from the mocap (world/poses)
    hold_since: float | None = None
    hold_start: tuple = (0.0, 0.0)  # m/s, world frame: its velocity when the hold began
    pose_at: float = -math.inf
    streaming_since: float | None = None
    z: float | None = None  # m, the mocap height
    yaw: float = 0.0  # deg, the mocap heading
    reset_at: float | None = None
    reset_echoes: int = 0
    z_cmd: float = 0.0
    land_from: float = 0.0
    reason: str = ""
    sent: int = 0
    clamped: int = 0
    refused: int = 0
    bad_poses: int = 0
    send_errors: int = 0
    events: list = field(default_factory=list)
    holds: list = field(default_factory=list)  # (time, vx, vy, age of the motion it came from) of each hold's start

    def _set(self, state: str, now: float, why: str = "") -> None:
        if state != self.state:
            self.events.append((round(now, 3), state, why))
            log.info("%s: %s%s", self.robot.name, state, f" ({why})" if why else "")
        self.state, self.since = state, now

    @property
    def hunting(self) -> bool:
        """In the air under its agent's control (or briefly holding): the world counts it as a hunter."""
        return self.state in ("flying", "holding")

    # --- in -----------------------------------------------------------------------------------------------------

    def take(self, sp: Setpoint, now: float) -> bool:
        """An agent's setpoint: clamped (the combined tilt to the link's limit, direction kept), or refused if
        absurd; forwarded at once while flying (not while its agent's token is gone: a setpoint still in flight
        from a dead agent)."""
        tilt = math.hypot(sp.roll, sp.pitch)
        yaw_rate, c1 = bounded(sp.yaw_rate, MAX_YAW_RATE)
        if not tilt <= OUT_OF_RANGE * self.max_tilt or yaw_rate is None:
            self.refuse(f"roll {sp.roll:g}, pitch {sp.pitch:g}, yaw rate {sp.yaw_rate:g}")
            return False
        roll, pitch, c2 = clamp_tilt(sp.roll, sp.pitch, self.max_tilt)
        self.clamped += c1 or c2
        self.setpoint = replace(sp, roll=roll, pitch=pitch, yaw_rate=yaw_rate, height=self.height)
        self.setpoint_at = now
        if self.state == "flying" and not self.agent_gone and sp.mode != "hover":
            self._forward()
        return True

    def refuse(self, why: str) -> None:
        self.refused += 1
        if self.refused <= 5 or self.refused % 100 == 0:
            log.warning("%s: refused a setpoint (%s); %d refused so far", self.robot.name, why, self.refused)

    def pose(self, p, now: float) -> None:
        """Its rigid body's pose [x, y, z, qx, qy, qz, qw] from the mocap: to the drone's estimator."""
        try:
            x, y, z, *q = (float(v) for v in p)
            n = math.sqrt(sum(v * v for v in q))
            ok = len(q) == 4 and all(math.isfinite(v) for v in (x, y, z, n)) and max(abs(x), abs(y), abs(z)) < MAX_POSITION and 0.5 < n < 1.5
        except (TypeError, ValueError):
            ok = False
        if not ok:
            self.bad_poses += 1
            if self.bad_poses <= 5:
                log.warning("%s: a pose that is not one (%s): not sent", self.robot.name, str(p)[:60])
            return
        if self.state in FINAL:
            return
        q = [v / n for v in q]
        self._call(self.cf.extpos.send_extpose, x, y, z, *q)
        if now - self.pose_at > POSE_SILENCE_S:
            self.streaming_since = now
        self.pose_at, self.z, self.yaw = now, z, heading(q)

    def take_motion(self, m, now: float) -> None:
        """The world's estimate of its velocity and acceleration [vx, vy, ax, ay]; nonsense is ignored."""
        try:
            vx, vy, ax, ay = (float(v) for v in m)
        except (TypeError, ValueError):
            return
        if all(math.isfinite(v) for v in (vx, vy, ax, ay)) and math.hypot(vx, vy) < 10.0 and math.hypot(ax, ay) < 50.0:
            self.motion = (vx, vy, ax, ay, now)

    # --- out ----------------------------------------------------------------------------------------------------

    def _call(self, fn, *values) -> bool:
        try:
            fn(*values)
            return True
        except Exception as exc:  # one bad send is counted; only cflib's connection_lost ends a link
            self.send_errors += 1
            if self.send_errors <= 5:
                log.warning("%s: %s failed: %s: %s", self.robot.name, fn.__name__, type(exc).__name__, exc)
            return False

    def _send(self, fn, *values) -> None:
        """A command to the drone (counted)."""
        self.sent += self._call(fn, *values)

    def _hover(self, z: float, vx: float = 0.0, vy: float = 0.0) -> None:
        """The firmware's hover setpoint: its velocity PID holds (vx, vy) (world frame, m/s) with its own
        estimate, its height loop z."""
        c, s = math.cos(math.radians(self.yaw)), math.sin(math.radians(self.yaw))
        self.z_cmd = z
        self._send(self.cf.commander.send_hover_setpoint, c * vx + s * vy, -s * vx + c * vy, 0.0, z)  # body frame

    def velocity_now(self, now: float) -> tuple[float, float]:
        """The drone's velocity now, from the world's latest estimate (moved on by its acceleration, at most
        the attitude limit's); (0, 0), a plain stop, with none from the last MAX_MOTION_AGE_S."""
        if self.motion is None or now - self.motion[4] > MAX_MOTION_AGE_S:
            return 0.0, 0.0
        vx, vy, ax, ay, at = self.motion
        # no tilt within the limit accelerates it faster than the attitude limit's acceleration
        scale = min(1.0, max_acceleration(self.max_tilt) / max(math.hypot(ax, ay), 1e-9))
        return vx + scale * ax * (now - at), vy + scale * ay * (now - at)

    def _hold(self, now: float, z: float) -> None:
        """Brake to a stop (the hover's velocity ramped down from the drone's at the hold's start) and stay."""
        if self.hold_since is None:
            self.hold_since, self.hold_start = now, self.velocity_now(now)
            if len(self.holds) < MAX_HOLDS_KEPT:
                age = None if self.motion is None else round(now - self.motion[4], 3)
                self.holds.append((round(now, 3), *(round(v, 3) for v in self.hold_start), age))
        vx, vy = hold_velocity(self.hold_start, now - self.hold_since)
        self._hover(z, float(vx), float(vy))

    def _forward(self) -> None:
        sp = self.setpoint
        self.hold_since = None
        if sp is None:
            self._hover(self.height)
            return
        u = setpoint_to_acceleration(sp.roll, sp.pitch)  # the agents' world frame
        roll, pitch, _ = acceleration_to_setpoint(u, self.yaw, self.max_tilt)  # the drone's body frame
        self.z_cmd = self.height
        self._send(self.cf.commander.send_zdistance_setpoint, roll, -pitch, sp.yaw_rate, self.height)  # legacy pitch

    # --- the state machine --------------------------------------------------------------------------------------

    def _not_ready(self, now: float, world: WorldView) -> str:
        """Why it must not take off: its pose or the world is not flowing, or the world is stale."""
        if now - self.pose_at > POSE_SILENCE_S:
            return f"no pose of {self.robot.body} for {now - self.pose_at:.1f} s"
        if world.silent_for(now) > WORLD_SILENCE_S:
            return f"no world state for {world.silent_for(now):.1f} s"
        return "the world is stale" if world.stale_since is not None else ""

    def _hold_reason(self, now: float, world: WorldView, flying: bool = True) -> tuple[str, bool]:
        """(why it should hold, whether it should land) now; ("", False) when all is well. Its agent (silent,
        gone or hovering) counts only once it flies."""
        pose, silent = now - self.pose_at, world.silent_for(now)
        agent = now - self.setpoint_at if flying and now > self.grace_until else 0.0
        stale = now - world.stale_since if world.stale_since is not None else 0.0
        reasons = [(f"no pose of {self.robot.body} for {pose:.1f} s", pose > POSE_SILENCE_S, pose > POSE_LAND_S),
                   (f"no world state for {silent:.1f} s", silent > WORLD_SILENCE_S, silent > WORLD_LAND_S),
                   (f"the world stale for {stale:.1f} s", stale > WORLD_STALE_LAND_S, stale > WORLD_STALE_LAND_S),
                   (f"no setpoint from agent {self.robot.agent_id} for {agent:.1f} s", agent > SILENCE_S, agent > SILENCE_S + LAND_AFTER_S),
                   (f"agent {self.robot.agent_id} is gone", self.agent_gone and flying, False)]
        for why, _, land in reasons:
            if land:
                return why, True
        for why, hold, _ in reasons:
            if hold:
                return why, False
        if flying and self.setpoint is not None and self.setpoint.mode == "hover":
            return f"agent {self.robot.agent_id} hovers", False
        return "", False

    def tick(self, now: float, world: WorldView) -> None:
        s, t = self.state, now - self.since
        step, self.ticked_at = min(max(now - self.ticked_at, 0.0), 0.2), now
        if s in FINAL:
            return
        if s == "waiting":
            self._wait(now, world)
        elif s == "arming":  # a hiccup in the poses or the world only delays it; a lasting one stops it
            why, lasting = self._hold_reason(now, world, flying=False)
            if lasting:
                self._set("waiting", now, why)
            elif not why and world.stale_since is None and t >= ARM_S:
                self._set("takeoff", now, f"heading {self.yaw:.1f} deg")
                self._hover(0.0)
        elif s == "takeoff":  # the height ramp pauses on a hiccup; a lasting one lands it
            why, lasting = self._hold_reason(now, world, flying=False)
            if lasting:
                self.land(now, why)
            elif why or self.z_cmd < self.height:
                self._hover(self.z_cmd if why else min(self.height, self.z_cmd + self.height * step / TAKEOFF_S))
            elif self.z is not None and self.z < MIN_TAKEOFF * self.height:
                log.warning("%s: still at %.2f m after the take-off (not armed? battery?): it stays down", self.robot.name, self.z)
                self.land(now, "did not take off")
            else:
                self.grace_until = now + FIRST_SETPOINT_S
                self._set("flying", now)
                self._hover(self.height)
        elif s in ("flying", "holding"):
            why, land = self._hold_reason(now, world)
            if land:
                self.land(now, why)
            elif why:
                if s != "holding":
                    self._set("holding", now, why)
                self._hold(now, self.height)
            else:
                if s != "flying":
                    self._set("flying", now)
                self._forward()
        if self.state == "landing":
            self._descend(now)

    def _wait(self, now: float, world: WorldView) -> None:
        streaming = now - self.pose_at <= POSE_SILENCE_S and self.streaming_since is not None
        if not streaming:
            return
        if self.reset_at is None and now - self.streaming_since >= POSES_BEFORE_RESET_S:
            self.reset_at, self.reset_echoes = now, 0
            try:  # the filter restarts at the next estimator loop and clears the flag itself; 0 is cflib's habit
                self.cf.param.set_value("kalman.resetEstimation", 1)
                self.cf.param.set_value("kalman.resetEstimation", 0)
            except Exception as exc:
                self.reset_at = None
                log.warning("%s: cannot reset the Kalman filter: %s", self.robot.name, exc)
            return
        settled = self.reset_at is not None and self.reset_echoes >= 2 and now - self.reset_at >= RESET_SETTLE_S
        if settled and not self._not_ready(now, world):
            self._send(self.cf.supervisor.send_arming_request, True)
            self._set("arming", now)

    def land(self, now: float, why: str) -> None:
        """Brake and descend where it is (in the air), or stay down for good (on the ground)."""
        if self.state in ("waiting", "arming"):
            self._set("landed", now, f"{why}; it never took off")
        elif self.state in ("takeoff", "flying", "holding"):
            self.land_from = self.z_cmd
            self._set("landing", now, why)
            self._hold(now, self.z_cmd)

    def _descend(self, now: float) -> None:
        t = now - self.since
        ramp = self.land_from / LAND_SPEED
        z = max(0.0, self.land_from - LAND_SPEED * t)
        low = self.z is not None and now - self.pose_at <= POSE_SILENCE_S and self.z <= CUT_Z
        if t >= ramp and (low or t >= ramp + LAND_SETTLE_S):
            self._send(self.cf.commander.send_stop_setpoint)
            self._send(self.cf.commander.send_notify_setpoint_stop)  # to the idle high-level commander: no watchdog lock
            self._set("landed", now)
        else:
            self._hold(now, z)

    def lost(self, now: float, why: str) -> None:
        if self.state != "lost":
            log.warning("%s (%s): link lost (%s); the others fly on", self.robot.name, self.robot.uri, why)
            self._set("lost", now, why)

    def report(self) -> dict:
        return {"state": self.state, "sent": self.sent, "clamped": self.clamped, "refused": self.refused,
                "bad_poses": self.bad_poses, "send_errors": self.send_errors, "events": self.events,
                "holds": self.holds}


@dataclass(frozen=True)
class RadioStatus:
    """What a bridge says of its drones (`<p>/radio/status`): the world counts a robot as hunting only while
    its drone is `hunting` (flying under its agent)."""

    drones: tuple  # ((name, agent id, state, hunting), ...)

    def pack(self) -> bytes:
        return pack({"schema": STATUS_SCHEMA, "drones": [{"name": n, "id": i, "state": s, "hunting": h} for n, i, s, h in self.drones]})

    @staticmethod
    def json_schema() -> dict:
        drone = obj({"name": {"type": "string", "maxLength": MAX_NAME}, "id": int_in(AGENT_IDS), "state": {"enum": list(STATES)},
                     "hunting": {"type": "boolean"}}, "one drone")
        return obj({"schema": {"const": STATUS_SCHEMA}, "drones": array(drone, max_items=MAX_DRONES)},
                   "A radio bridge's drones and their flight state", STATUS_SCHEMA)

    @staticmethod
    def _read(d: dict) -> "RadioStatus":
        drones = []
        for x in items(d, "drones", MAX_DRONES):
            if not isinstance(x, dict):
                raise MessageError("a drone that is not a map")
            drones.append((text(x, "name", MAX_NAME), integer(x, "id", AGENT_IDS), choice(x, "state", STATES), flag(x, "hunting")))
        return RadioStatus(tuple(drones))

    @staticmethod
    def unpack(data: bytes) -> "RadioStatus":
        return decode(data, STATUS_SCHEMA, RadioStatus._read, "radio status")


class Bridge:
    """Every drone of one radio: setpoints, poses and world states in from Zenoh, commands out."""

    def __init__(self, config: RobotConfig, links: dict[int, DroneLink], rate: float = 20.0) -> None:
        self.config, self.links, self.period = config, links, 1.0 / rate
        self.by_body = {link.robot.body: link for link in links.values()}
        self.world = WorldView()
        self.drops = DropCounter()
        self.unknown: set[int] = set()
        self.incarnation: dict[int, int] = {}  # agent -> the incarnation whose setpoints it flies
        self.tokens: dict[int, set[str]] = {}  # agent -> its live liveliness tokens (a duplicate shows one briefly)
        self.stop_requested: str | None = None
        self.stopping_since: float | None = None
        self._lock = threading.RLock()

    def on_setpoint(self, data: bytes, key: str, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        owner = self.links.get(Keys.last_int(key))
        try:
            sp = Setpoint.unpack(data)
            if Keys.last_int(key) != sp.agent_id:
                raise MessageError("setpoint on another agent's key")
        except MessageError as exc:
            if owner is not None and "another agent" not in str(exc):
                with self._lock:
                    owner.refuse(str(exc))
            else:
                self.drops.drop(key, str(exc))
            return
        if owner is None:
            if sp.agent_id not in self.unknown:
                self.unknown.add(sp.agent_id)
                log.warning("setpoints for agent %d, which no robot in %s is: ignored", sp.agent_id, self.config.source)
            return
        with self._lock:
            bound = self.incarnation.get(sp.agent_id)
            if bound is not None and bound != sp.incarnation and now - owner.setpoint_at <= SILENCE_S:
                self.drops.drop(key, f"a second incarnation of agent {sp.agent_id} ({sp.incarnation}); {bound} flies")
                return
            self.incarnation[sp.agent_id] = sp.incarnation  # the first; or a new one after the old went silent
            owner.take(sp, now)

    def on_poses(self, data: bytes, key: str, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        try:
            poses = Poses.unpack(data)
            bodies, motion = poses.bodies, poses.motion
        except MessageError as exc:
            self.drops.drop(key, str(exc))
            return
        with self._lock:
            for name, p in bodies.items():
                link = self.by_body.get(name)
                if link is not None:
                    link.pose(p, now)
                    link.take_motion(motion.get(name), now)

    def on_world(self, data: bytes, key: str, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        try:
            stale = WorldState.unpack(data).stale
        except MessageError as exc:
            self.drops.drop(key, str(exc))
            return
        with self._lock:
            self.world.at = now
            self.world.stale_since = (self.world.stale_since or now) if stale else None

    def on_alive(self, key: str, alive: bool, now: float | None = None) -> None:
        """An agent's liveliness token came or went: a drone whose agent is gone (no live token of any of its
        incarnations: a duplicate that shows its token a moment and leaves is not its going) holds at once."""
        agent = Keys.last_int(key)
        link = self.links.get(agent)
        if link is not None:
            with self._lock:
                live = self.tokens.setdefault(agent, set())
                (live.add if alive else live.discard)(str(key))
                alive = bool(live)
                link.agent_gone = not alive
                if not alive and link.state == "flying":
                    link.tick(time.monotonic() if now is None else now, self.world)

    def attach(self, link: DroneLink) -> None:
        """Follow what cflib says of this drone: the echoes of its Kalman reset, the loss of its link."""
        self.links[link.robot.agent_id] = link
        self.by_body[link.robot.body] = link
        link.cf.param.add_update_callback(group="kalman", name="resetEstimation", cb=lambda name, value: self._echo(link))
        link.cf.connection_lost.add_callback(lambda uri, why: self._lost(link, why))

    def _echo(self, link: DroneLink) -> None:
        with self._lock:
            link.reset_echoes += 1

    def _lost(self, link: DroneLink, why: str) -> None:
        with self._lock:
            link.lost(time.monotonic(), why.strip().splitlines()[0] if why.strip() else "no reason given")

    def tick(self, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        with self._lock:
            for link in self.links.values():
                link.tick(now, self.world)

    def land_all(self, why: str, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        with self._lock:
            if self.stopping_since is None:
                self.stopping_since = now
                log.warning("%s: every drone lands", why)
            for link in self.links.values():
                link.land(now, why)

    def all_down(self) -> bool:
        return all(link.state in FINAL for link in self.links.values())

    def status(self) -> RadioStatus:
        with self._lock:
            return RadioStatus(tuple((link.robot.name, link.robot.agent_id, link.state, link.hunting) for link in self.links.values()))

    def stop(self, by: str) -> list[str]:
        """`hunt stop`: every drone of this bridge lands (done by the main loop, which sends the commands)."""
        self.stop_requested = by
        return [link.robot.name for link in self.links.values()]

    def run(self, stopper: Stopper, publish=lambda status: None) -> None:
        start = time.monotonic()
        for link in self.links.values():
            link.since = start
        k, last, told = 0, None, -math.inf
        while True:
            now = time.monotonic()
            if self.stopping_since is None and (stopper.stopped or self.stop_requested):
                self.land_all("hunt stop from " + self.stop_requested if self.stop_requested else "stopped (signal)", now)
            self.tick(now)
            status = self.status()
            if status != last or now - told >= STATUS_EVERY:
                publish(status)
                last, told = status, now
            if self.all_down():
                log.info("every drone is down")
                landed = [link.since for link in self.links.values() if link.state == "landed"]
                time.sleep(max(0.0, max(landed, default=now) + LANDED_LINGER_S - now))
                return
            if self.stopping_since is not None and now - self.stopping_since > STOP_TIMEOUT:
                log.warning("drones not down after %.0f s: %s", STOP_TIMEOUT,
                            ", ".join(f"{l.robot.name} {l.state}" for l in self.links.values() if l.state not in FINAL))
                return
            k += 1
            time.sleep(max(0.0, start + k * self.period - time.monotonic()))

    def report(self) -> dict:
        with self._lock:
            return {link.robot.name: link.report() for link in self.links.values()}


def connect_crazyflie(robot: Robot, timeout: float = 20.0):
    """A fully connected cflib Crazyflie (its parameters read), or None (logged) if it cannot be reached."""
    import cflib.crtp
    from cflib.crazyflie import Crazyflie

    if not log.isEnabledFor(logging.INFO):
        logging.getLogger("cflib").setLevel(logging.CRITICAL)  # it logs its own tracebacks; we say it in one line
    cflib.crtp.init_drivers()
    cf = Crazyflie(rw_cache=None)
    done = threading.Event()
    result = {}
    cf.fully_connected.add_callback(lambda uri: (result.setdefault("ok", True), done.set()))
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


def configure(cf, robot: Robot, timeout: float = 5.0) -> str | None:
    """Write FIRMWARE_PARAMS and wait until the drone echoes each; None, or what went wrong."""
    try:
        for name, value in FIRMWARE_PARAMS.items():
            cf.param.set_value(name, value)
    except Exception as exc:
        return f"cannot set {name}: {exc}"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        missing = [n for n, v in FIRMWARE_PARAMS.items() if not _echoed(cf, n, v)]
        if not missing:
            return None
        time.sleep(0.05)
    return f"no confirmation of {', '.join(missing)} in {timeout:.0f} s"


def _echoed(cf, name: str, value: float) -> bool:
    group, param = name.split(".")
    try:
        return math.isclose(float(cf.param.values[group][param]), value, rel_tol=1e-5)
    except (KeyError, ValueError):
        return False


def run(args) -> int:
    from world import robots as rb

    config = rb.load(args.robots)
    stopper = Stopper()
    chosen = [r for r in config.robots if not args.robot or r.name in args.robot]
    unknown = sorted(set(args.robot or ()) - {r.name for r in config.robots})
    if unknown:
        print(f"hunt radio: error: no robot named {unknown[0]!r} in {config.source}", file=sys.stderr, flush=True)
        return 2
    keys = Keys(args.prefix)
    crazyflies = []
    bridge = Bridge(config, {}, args.rate)

    def on_stop(query) -> None:
        try:
            by = decode(query.payload.to_bytes(), STOP_SCHEMA, lambda d: text(d, "by", MAX_NAME), "stop request") if query.payload else "?"
        except MessageError:
            by = "?"
        names = bridge.stop(by)
        query.reply(query.key_expr, pack({"schema": STOP_ACK_SCHEMA, "drones": names, "host": socket.gethostname()}))

    with contextlib.ExitStack() as held:  # undone in reverse: entities, tokens, the session, then the links
        held.callback(_close, crazyflies)
        session = held.enter_context(open_session(args))
        tokens: list = []
        held.callback(lambda: [t.undeclare() for t in tokens])
        chosen = claim_drones(session, keys, chosen, incarnation(), tokens)
        if not chosen:
            print("hunt radio: error: every chosen drone is flown by another bridge; this one connects none",
                  file=sys.stderr, flush=True)
            return 1
        for robot in chosen:
            cf = connect_crazyflie(robot)
            if cf is None:
                continue
            crazyflies.append(cf)
            problem = configure(cf, robot)
            if problem:
                log.warning("%s: firmware set-up failed (%s): it stays on the ground", robot.name, problem)
                continue
            bridge.attach(DroneLink(robot, cf, config.height))
        if not bridge.links:
            print("hunt radio: error: no robot could be reached", file=sys.stderr, flush=True)
            return 1
        status = session.declare_publisher(keys.radio_status)
        entities = [  # held: each lives as long as its object
            status,
            session.declare_subscriber(keys.setpoints, lambda s: bridge.on_setpoint(s.payload.to_bytes(), str(s.key_expr))),
            session.declare_subscriber(keys.world_poses, lambda s: bridge.on_poses(s.payload.to_bytes(), str(s.key_expr))),
            session.declare_subscriber(keys.world_state, lambda s: bridge.on_world(s.payload.to_bytes(), str(s.key_expr))),
            session.declare_queryable(keys.radio_stop, on_stop),
            session.liveliness().declare_subscriber(
                keys.alive_agents, lambda s: bridge.on_alive(str(s.key_expr), not str(s.kind).endswith("DELETE")), history=True),
        ]
        held.callback(lambda: [e.undeclare() for e in entities])
        bridge.run(stopper, lambda st: status.put(st.pack()))
    report = bridge.report()
    if args.json:
        print(json.dumps({"radio": report, "dropped_messages": bridge.drops.count}, separators=(",", ":")), flush=True)
    else:
        for name, r in report.items():
            print(f"{name}: {r['state']}, {r['sent']} commands sent, {r['clamped']} setpoints clamped, {r['refused']} refused", flush=True)
    return 0


def claim_drones(session, keys: Keys, robots, me: int, tokens: list) -> list:
    """The robots this bridge may fly: those whose agent's drone no other live bridge holds (one liveliness token
    `<p>/alive/radio/<agent>/<incarnation>` per drone, declared here and appended to `tokens`). Before any radio
    link is opened: a second `hunt radio` for the same drones leaves them alone, with one line each; two started
    at once: the younger gives way."""
    def holders() -> dict[int, set[int]]:
        out: dict[int, set[int]] = {}
        for key in live_tokens(session, keys.alive_radios):
            t = keys.radio_token(key)
            if t is not None:
                out.setdefault(t[0], set()).add(t[1])
        return out

    def leave(robot, other: int) -> None:
        print(f"hunt radio: {robot.name} (agent {robot.agent_id}) is flown by another bridge (incarnation {other}); "
              "this one leaves it alone", file=sys.stderr, flush=True)

    taken = holders()
    mine = []
    for robot in robots:
        if taken.get(robot.agent_id):
            leave(robot, min(taken[robot.agent_id]))
        else:
            tokens.append(session.liveliness().declare_token(keys.alive_radio(robot.agent_id, me)))
            mine.append((robot, tokens[-1]))
    if not mine:
        return []
    taken = holders()  # another bridge that asked at the same moment: the elder keeps the drone
    kept = []
    for robot, token in mine:
        elder = min((i for i in taken.get(robot.agent_id, ()) if i < me), default=None)
        if elder is None:
            kept.append(robot)
        else:
            token.undeclare()
            tokens.remove(token)
            leave(robot, elder)
    return kept


def _close(crazyflies) -> None:
    """Close the links (cflib sends a zero-thrust setpoint first: only ever on the ground)."""
    for cf in crazyflies:
        try:
            cf.close_link()
        except Exception:
            pass


def stop(args) -> int:
    """`hunt stop`: every radio bridge of the swarm brakes and lands its drones where they are."""
    import zenoh

    who = f"{getpass.getuser()}@{socket.gethostname()}"
    acks = []
    if args.connect_timeout is None and not args.config:
        args.connect_timeout = args.timeout  # a stop waits for a router as long as for the bridges, not 30 s
    with open_session(args) as session:
        replies = session.get(Keys(args.prefix).radio_stop, payload=pack({"schema": STOP_SCHEMA, "by": who}),
                              target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE, timeout=args.timeout)
        for reply in replies:
            if reply.ok is not None:
                try:
                    acks.append(decode(reply.ok.payload.to_bytes(), STOP_ACK_SCHEMA, dict, "stop answer"))
                except MessageError as exc:
                    log.warning("an answer that is not a bridge's: %s", exc)
    for a in acks:
        print(f"landing: {', '.join(a['drones'])} (hunt radio on {a.get('host', '?')})", flush=True)
    if not acks:
        print(f"hunt stop: error: no radio bridge answered in {args.timeout:g} s (is hunt radio running on prefix {args.prefix!r}, "
              "and does your --config allow it? hunt acl writes pilot.json5)", file=sys.stderr, flush=True)
        return 1
    return 0
