"""The world from motion capture: a `world.source.WorldSource` like the simulator, so the world process, the
agents and everything downstream do not know which one runs.

A reader thread takes every frame (rigid bodies by name) of `motioncapture` (`MocapReader`) or of the
rehearsal's simulated drones (`RehearsalReader`, `hunt crazyflies`); `Tracker` turns positions into
velocities and accelerations (finite differences through a first-order low-pass, `SMOOTHING`) - the mocap
gives no velocities. A hunting robot's or the target's body that is missing or has not moved in the frames
for `STALE_S` is a warning and a stale world state (agents hover); it never stops the world. A robot whose
drone the radio bridge says is not flying under its agent (on the ground, taking off, landing) is not a
hunter but an obstacle to the others (`set_airborne`).
"""

from __future__ import annotations

import logging
import math
import socket
import threading
import time

import numpy as np

from world.basis import Basis
from world.messages import WorldState
from world.robots import RobotConfig

log = logging.getLogger("hunt")
MOCAP_TYPES = ("optitrack", "vicon", "qualisys", "vrpn", "mock")  # libmotioncapture's; "rehearsal" is RehearsalReader
STALE_S = 0.2  # s without a fresh frame of a needed body: stale
SMOOTHING = 0.3  # low-pass weight of each new finite difference


def heading(q) -> float:
    """Yaw (deg) of a rigid body's quaternion (qx, qy, qz, qw): where its x axis points in the mocap frame."""
    x, y, z, w = q
    return math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


class Tracker:
    """One rigid body: the latest position, and velocity and acceleration estimated from successive frames."""

    def __init__(self) -> None:
        self.p: np.ndarray | None = None
        self.q = np.array([0.0, 0.0, 0.0, 1.0])  # qx, qy, qz, qw
        self.v = np.zeros(3)
        self.a = np.zeros(3)
        self.t = -np.inf

    def update(self, p, q, t: float) -> None:
        p = np.asarray(p, dtype=float)
        if self.p is not None and t > self.t:
            dt = t - self.t
            v = (p - self.p) / dt
            v_new = self.v + SMOOTHING * (v - self.v)
            self.a = self.a + SMOOTHING * ((v_new - self.v) / dt - self.a)
            self.v = v_new
        self.p, self.q, self.t = p, np.asarray(q, dtype=float), t


def _read_frames(mocap_type: str, options: dict, conn) -> None:
    """In its own process (libmotioncapture holds the GIL while it connects and waits): frames to the pipe."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the world stops this process itself
    try:
        import motioncapture

        mc = motioncapture.connect(mocap_type, options)
    except Exception as exc:
        conn.send(("error", str(exc)))
        return
    conn.send(("connected", None))
    while True:
        try:
            mc.waitForNextFrame()
            at = time.monotonic()
            frame = {n: (tuple(map(float, b.position)), (b.rotation.x, b.rotation.y, b.rotation.z, b.rotation.w))
                     for n, b in mc.rigidBodies.items()}
            conn.send(("frame", (at, frame)))
        except (BrokenPipeError, EOFError):
            return
        except Exception as exc:
            conn.send(("warning", str(exc)))
            time.sleep(0.1)


class Frames:
    """The latest (position, quaternion, arrival time) per body and a frame counter, filled by a reader thread."""

    def __init__(self, clock=time.monotonic) -> None:
        self.clock = clock
        self.trackers: dict[str, Tracker] = {}
        self.frames = 0
        self._new = threading.Condition()

    def take(self, frame: dict, at: float | None = None) -> None:
        """One frame: {body: ((x, y, z), (qx, qy, qz, qw))}, taken at `at` (this clock; default: now). Stamped
        where it was made, not where it arrived: a late or batched arrival would garble the velocities."""
        now = self.clock() if at is None else at
        with self._new:
            self.frames += 1
            for name, (p, q) in frame.items():
                self.trackers.setdefault(name, Tracker()).update(p, q, now)
            self._new.notify_all()

    def snapshot(self) -> dict[str, tuple]:
        with self._new:
            return {n: (t.p.copy(), t.v.copy(), t.a.copy(), t.q.copy(), t.t) for n, t in self.trackers.items() if t.p is not None}

    def wait_frame(self, after: int, timeout: float) -> int:
        """Wait until a frame after number `after` came (or the timeout); the frame count."""
        with self._new:
            self._new.wait_for(lambda: self.frames > after, timeout)
            return self.frames


class MocapReader(Frames):
    """Frames from a `motioncapture` connection in a child process, stamped there as each comes (monotonic
    time); a thread here keeps the latest (position, quaternion, time) per body. Connecting is bounded by
    `connect_timeout`."""

    def __init__(self, mocap_type: str, options: dict[str, str], connect_timeout: float = 10.0) -> None:
        import multiprocessing as mp

        if mocap_type not in MOCAP_TYPES:
            raise ValueError(f"unknown motion capture type {mocap_type!r} (known: {', '.join(MOCAP_TYPES)})")
        super().__init__(time.monotonic)
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_read_frames, args=(mocap_type, dict(options), child), daemon=True)
        self._proc.start()
        child.close()
        if not self._conn.poll(connect_timeout):
            self.close()
            where = options.get("hostname", "")
            raise ValueError(f"no answer from the {mocap_type} motion capture{' at ' + where if where else ''} in {connect_timeout:.0f} s")
        try:
            kind, what = self._conn.recv()
        except (EOFError, OSError):
            self._proc.join(5.0)
            self.close()
            raise ValueError(f"the motion capture reader stopped before connecting (exit code {self._proc.exitcode}); "
                             "is the motioncapture package installed?") from None
        if kind == "error":
            self.close()
            raise ValueError(f"cannot connect to {mocap_type} motion capture: {what}")
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while True:
            try:
                kind, what = self._conn.recv()
            except (EOFError, OSError):
                return
            if kind == "warning":
                log.warning("motion capture: %s", what)
                continue
            self.take(what[1], what[0])

    def close(self) -> None:
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(2.0)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join()
        self._conn.close()


class RehearsalReader(Frames):
    """Frames from the rehearsal's simulated drones (`hunt crazyflies`, at `host:port`, on this machine): this
    reader asks for them with a `hello` datagram every `HELLO_EVERY` s; each frame is one msgpack datagram
    {"time": monotonic time it was taken, "bodies": {body: [x, y, z, qx, qy, qz, qw]}}."""

    HELLO_EVERY = 0.5

    def __init__(self, address: str, connect_timeout: float = 10.0) -> None:
        import msgpack

        super().__init__(time.monotonic)
        host, _, port = address.rpartition(":")
        try:
            self._server = (host or "127.0.0.1", int(port))
        except ValueError:
            raise ValueError(f"--mocap-host for the rehearsal is HOST:PORT, got {address!r}") from None
        self._unpack = msgpack.unpackb
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 0))
        self._sock.settimeout(0.1)
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()
        if self.wait_frame(0, connect_timeout) == 0:
            self.close()
            raise ValueError(f"no frames from the rehearsal's drones at {address} in {connect_timeout:.0f} s")

    def _read(self) -> None:
        hello = -1e9
        while not self._closed.is_set():
            if time.monotonic() - hello >= self.HELLO_EVERY:
                hello = time.monotonic()
                try:
                    self._sock.sendto(b"hello", self._server)
                except OSError:
                    pass
            try:
                data = self._sock.recv(65536)
            except (socket.timeout, OSError):
                continue
            try:
                d = self._unpack(data)
                frame = {str(n): (tuple(map(float, b[0:3])), tuple(map(float, b[3:7]))) for n, b in d["bodies"].items()}
                at = float(d["time"])
            except Exception:
                log.warning("motion capture: a frame that is not one (%d bytes): ignored", len(data))
                continue
            self.take(frame, at)

    def close(self) -> None:
        self._closed.set()
        self._sock.close()


def mock_bodies(config: RobotConfig) -> str:
    """`rigid_bodies` for the mock backend from the config: robots at their starts and the target in the
    middle, obstacles on a circle around it (x, y, z, qw, qx, qy, qz)."""
    w, h = config.arena
    ox, oy = config.origin  # the mock's frame is the mocap frame
    parts = [f"{r.body}({r.start[0] + ox},{r.start[1] + oy},{config.height},1,0,0,0)" for r in config.robots]
    parts.append(f"{config.target.body}({w / 2 + ox},{h / 2 + oy},{config.height},1,0,0,0)")
    for k, o in enumerate(config.obstacles):
        a = 2 * np.pi * (k + 0.5) / max(len(config.obstacles), 1)
        parts.append(f"{o.body}({w / 2 + ox + 0.3 * w * np.cos(a):.3f},{h / 2 + oy + 0.3 * h * np.sin(a):.3f},0,1,0,0,0)")
    return ";".join(parts)


class MocapSource:
    def __init__(self, config: RobotConfig, reader, dt: float = 0.1, clock=time.monotonic) -> None:
        self.config, self.reader, self.dt, self.clock = config, reader, dt, clock
        self.scenario = config.scenario()
        self.robots = sorted(config.robots, key=lambda r: r.agent_id)
        self.hunting = {r.agent_id: True for r in self.robots}
        self.airborne = {r.agent_id: True for r in self.robots}  # what the radio says; True until it speaks
        self.tick = 0
        self._posed: dict[str, float] = {}  # body: arrival time of its last pose out
        self._frame = 0
        self.basis = Basis()
        self._warned: set[str] = set()

    @property
    def time(self) -> float:
        return self.tick * self.dt

    def _body(self, snap: dict, name: str, now: float, needed: bool):
        b = snap.get(name)
        fresh = b is not None and now - b[4] <= STALE_S
        if needed and not fresh and name not in self._warned:
            self._warned.add(name)
            log.warning("rigid body %r %s: the world is stale, agents hover", name, "missing" if b is None else "not tracked")
        if fresh and name in self._warned:
            self._warned.discard(name)
            log.warning("rigid body %r tracked again", name)
        return b, fresh

    def state(self) -> WorldState:
        snap, now = self.reader.snapshot(), self.clock()
        if any(self.config.origin):  # mocap frame -> arena frame (the arena's lower-left corner at 0, 0)
            shift = np.array([*self.config.origin, 0.0])
            snap = {n: (b[0] - shift, *b[1:]) for n, b in snap.items()}
        stale = False
        t, ok = self._body(snap, self.config.target.body, now, True)
        stale |= not ok
        zeros = np.zeros(3)
        tp, tv, ta = (t[0], t[1], t[2]) if t is not None else (np.array([*np.divide(self.config.arena, 2), 0.0]), zeros, zeros)
        ids, states, idle = [], [], []
        for r in self.robots:
            hunter = self.hunting[r.agent_id] and self.airborne[r.agent_id]
            b, ok = self._body(snap, r.body, now, hunter)
            if b is None:
                stale |= hunter
                continue
            row = np.array([b[0][0], b[0][1], b[1][0], b[1][1], b[2][0], b[2][1]])
            if hunter:
                stale |= not ok
                ids.append(r.agent_id)
                states.append(row)
            else:
                idle.append(row)
        obs_p, obs_v, obs_r = [], [], []
        for o in self.config.obstacles:
            b, ok = self._body(snap, o.body, now, False)
            if b is not None:
                obs_p.append(b[0][0:2])
                obs_v.append(b[1][0:2])
                obs_r.append(o.radius)
        for row in idle:  # a robot without its agent is an obstacle to the others
            obs_p.append(row[0:2])
            obs_v.append(row[2:4])
            obs_r.append(self.config.agent_radius)
        states = np.array(states).reshape(-1, 6)
        members = tuple(ids)
        self.basis.update(members, self.tick, self.time, states, np.asarray(tp[0:2], dtype=float),
                          np.asarray(tv[0:2], dtype=float), self.scenario.ring)
        return WorldState(
            tick=self.tick, time=self.time, arena=tuple(self.config.arena), ring=self.scenario.ring,
            target_position=np.asarray(tp[0:2], dtype=float), target_velocity=np.asarray(tv[0:2], dtype=float),
            target_acceleration=np.asarray(ta[0:2], dtype=float),
            obstacle_positions=np.array(obs_p).reshape(-1, 2), obstacle_velocities=np.array(obs_v).reshape(-1, 2),
            obstacle_radii=np.array(obs_r, dtype=float), agent_ids=np.array(ids, dtype=np.int64), agent_states=states,
            agent_radii=np.full(len(ids), self.config.agent_radius), stale=stale,
            basis_tick=self.basis.tick, basis_agent_positions=self.basis.agent_positions,
            basis_target_position=self.basis.target_position,
        )

    def step(self, setpoints: dict, hover: frozenset = frozenset()) -> WorldState:
        """The drones are real: the setpoints went to them through the radio; here time moves on."""
        self.tick += 1
        return self.state()

    def poses(self, timeout: float = 0.0) -> dict[str, tuple[list, list]]:
        """Every body seen since the last call: its pose (x, y, z, qx, qy, qz, qw) for the radio bridge's extpos
        (a lost body's old pose is not sent again) and its motion (vx, vy, ax, ay: how a hold starts); waits up
        to `timeout` for a new frame. One caller."""
        self._frame = self.reader.wait_frame(self._frame, timeout)
        out = {}
        for n, b in self.reader.snapshot().items():
            if b[4] > self._posed.get(n, -np.inf):
                self._posed[n] = b[4]
                out[n] = ([*map(float, b[0]), *map(float, b[3])], [float(b[1][0]), float(b[1][1]), float(b[2][0]), float(b[2][1])])
        return out

    def has_agent(self, agent_id: int) -> bool:
        return agent_id in self.hunting

    def is_hunting(self, agent_id: int) -> bool:
        return self.hunting.get(agent_id, False)

    def set_hunting(self, agent_id: int, hunting: bool) -> None:
        if agent_id in self.hunting:
            self.hunting[agent_id] = hunting

    def set_airborne(self, agent_id: int, airborne: bool) -> bool:
        """The radio says whether this robot's drone flies under its agent; True if that changed."""
        if self.airborne.get(agent_id, airborne) == airborne:
            return False
        self.airborne[agent_id] = airborne
        return True

    def add_agent(self, agent_id: int, position) -> None:
        if agent_id not in self.hunting:
            log.warning("agent %d has no robot in %s: ignored", agent_id, self.config.source)
            self.hunting[agent_id] = False  # remembered, so the warning comes once
            return
        self.hunting[agent_id] = True

    def close(self) -> None:
        self.reader.close()
