"""`hunt crazyflies --scenario-file S.toml --out robots.toml`: simulated Crazyflies for a flight rehearsal, in
place of the radios and the motion capture. One `tools.firmware.SimCrazyflie` per agent of the scenario, each
on a UDP port of its own that cflib's stock `udp://` driver talks to, so `hunt radio` runs unchanged; the
target and the obstacles move as in the scenario; every body's pose goes out at the capture rate to the
`hunt world --source mocap --mocap-type rehearsal` readers that said hello (world/mocap.py RehearsalReader).

It writes the robot config of the rehearsal (`--out`: the scenario's arena, ring, bodies, and the drones' udp://
URIs) and prints one JSON line {"ready": {"robots", "mocap"}}. Its standard input takes the conductor's lines
(tools/rehearsal.py): `time T` (the episode time now: the target and the obstacles follow it), `occlude NAME S`
(the motion capture loses a body for S seconds), `report`; at the end (SIGTERM, SIGINT, end of input) it
prints {"flights": [...]}: how each drone's flight ended, in episode time, with the collisions it had.
"""

from __future__ import annotations

import bisect
import json
import math
import selectors
import socket
import sys
import threading
import time

import msgpack
import numpy as np
from cflib.crtp.crtpstack import CRTPPacket

from agent.dynamics import bounce
from tools.firmware import PHYSICS_DT, SimCrazyflie, quaternion
from tools.net import Stopper
from world import scenario_file
from world.scenario import Scenario, target_state
from world.sim import target_keep_out

TARGET_HEIGHT = 0.3  # m, where the target's markers are
TRACE_EVERY = 0.05  # s between trace rows
HEIGHT = 1.0  # m, the rehearsal's hold height


def robot_name(agent_id: int) -> str:
    return f"cf{agent_id}"


class Fleet:
    """The drones, the target and the obstacles of one rehearsal, on one clock (time.monotonic)."""

    def __init__(self, scenario: Scenario, headings: dict[str, float], now: float, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.scenario = scenario
        self.drones = {robot_name(i): SimCrazyflie(robot_name(i), p, headings.get(robot_name(i), 0.0),
                                                   float(rng.uniform(0, 2 * math.pi)), start=now)
                       for i, p in enumerate(scenario.agents)}
        self.obstacles_p = np.array([o.position for o in scenario.obstacles], dtype=float).reshape(-1, 2)
        self.obstacles_v = np.array([o.velocity for o in scenario.obstacles], dtype=float).reshape(-1, 2)
        self.obstacles_r = np.array([o.radius for o in scenario.obstacles], dtype=float)
        self.keep_out = target_keep_out(scenario)
        self.start = now
        self.clock: list[tuple[float, float]] = []  # (monotonic, episode time) at each of the conductor's words
        self.episode = 0.0  # episode time the bodies have been moved to
        self.occluded: dict[str, float] = {}  # body: monotonic time it is seen again
        self.collisions = {name: 0 for name in self.drones}
        self._touching: set = set()
        self.samples: list[tuple] = []
        self.lock = threading.Lock()

    def episode_time(self, now: float) -> float:
        """Episode time at monotonic time `now`: 0 until the episode starts, then on from the last word."""
        if not self.clock:
            return 0.0
        mono, t = self.clock[-1]
        return t + max(0.0, now - mono)

    def when(self, mono: float) -> float:
        """The episode time a past moment had (before the episode: negative)."""
        if not self.clock:
            return mono - self.start
        i = max(0, bisect.bisect_right(self.clock, (mono, math.inf)) - 1)
        return self.clock[i][1] + mono - self.clock[i][0]

    def set_time(self, t: float, now: float) -> None:
        with self.lock:
            self.clock.append((now, t))

    def occlude(self, body: str, seconds: float, now: float) -> None:
        with self.lock:
            self.occluded[body] = now + seconds

    def handle(self, name: str, pk: CRTPPacket, now: float) -> list[CRTPPacket]:
        with self.lock:
            return self.drones[name].handle(pk, now)

    def advance(self, now: float) -> None:
        with self.lock:
            for d in self.drones.values():
                d.advance(now)
            t = self.episode_time(now)
            if t > self.episode and len(self.obstacles_r):
                self.obstacles_p, self.obstacles_v = bounce(self.obstacles_p, self.obstacles_v, self.obstacles_r,
                                                            self.scenario.arena, t - self.episode)
            self.episode = max(self.episode, t)
            self._count_collisions()

    def _count_collisions(self) -> None:
        r = self.scenario.agent_radius
        up = [(n, d.xy[0:2]) for n, d in self.drones.items() if d.airborne()]
        touching = set()
        for i, (a, pa) in enumerate(up):
            for b, pb in up[i + 1:]:
                if np.hypot(*(pa - pb)) < 2 * r:
                    touching.add((a, b))
            for k, (po, ro) in enumerate(zip(self.obstacles_p, self.obstacles_r)):
                if np.hypot(*(pa - po)) < r + ro:
                    touching.add((a, f"obstacle {k}"))
            w, h = self.scenario.arena
            if min(pa[0], w - pa[0], pa[1], h - pa[1]) < r:
                touching.add((a, "wall"))
        for pair in touching - self._touching:
            for name in pair:
                if name in self.collisions:
                    self.collisions[name] += 1
        self._touching = touching

    def frame(self, now: float) -> dict:
        """What the motion capture sees: every body not occluded, [x, y, z, qx, qy, qz, qw]."""
        with self.lock:
            t = self.episode
            tp, _, _ = target_state(self.scenario.target, t, self.scenario.arena, self.keep_out)
            bodies = {n: d.pose() for n, d in self.drones.items()}
            bodies["target"] = [float(tp[0]), float(tp[1]), TARGET_HEIGHT, *quaternion(0.0)]
            for k, p in enumerate(self.obstacles_p):
                bodies[f"obstacle{k}"] = [float(p[0]), float(p[1]), 0.0, *quaternion(0.0)]
            return {n: b for n, b in bodies.items() if self.occluded.get(n, -math.inf) <= now}

    def sample(self, now: float) -> None:
        """One row per drone for the trace (written at the end, when episode times are known)."""
        with self.lock:
            self.samples += [(now, n, d.xy.copy(), d.z, d.yaw, d.state, d.commanded()) for n, d in self.drones.items()]

    def write_trace(self, path: str) -> None:
        """One row per drone and sample; ux, uy: the world-frame acceleration its z-distance setpoint asks for."""
        with open(path, "w") as f:
            f.write("time,name,x,y,z,vx,vy,yaw_deg,state,ux,uy\n")
            for now, n, xy, z, yaw, state, u in self.samples:
                f.write(f"{self.when(now):.3f},{n},{xy[0]:.4f},{xy[1]:.4f},{z:.4f},{xy[2]:.4f},{xy[3]:.4f},{math.degrees(yaw):.2f},{state},"
                        f"{u[0]:.4f},{u[1]:.4f}\n")

    def flights(self, now: float) -> list[dict]:
        """Each drone's flight, its times in episode time."""
        with self.lock:
            out = []
            for name, d in self.drones.items():
                f = d.flight()
                if f["time"] is not None:
                    f["time"] = round(self.when(f["time"]), 3)
                f["events"] = [[round(self.when(t), 3), what] for t, what in sorted(f["events"])]
                f["collisions"] = self.collisions[name]
                out.append(f)
            return out


def robots_toml(scenario: Scenario, ports: dict[str, int]) -> str:
    """The rehearsal's robot config (world/robots.py reads it): bodies named as `Fleet.frame` names them."""
    w, h = scenario.arena
    ring = scenario.ring
    lines = ["# written by hunt crazyflies for a rehearsal", "[arena]", f"size = [{w!r}, {h!r}]", "[swarm]",
             f"height = {HEIGHT!r}", f"agent_radius = {scenario.agent_radius!r}", "[capture]",
             f"radius = {ring.radius!r}", f"eps_r = {ring.eps_r!r}", f"eps_phi = {ring.eps_phi!r}", "[target]", 'body = "target"']
    for k, o in enumerate(scenario.obstacles):
        lines += ["[[obstacles]]", f'body = "obstacle{k}"', f"radius = {o.radius!r}"]
    for i, p in enumerate(scenario.agents):
        name = robot_name(i)
        lines += ["[[robots]]", f'name = "{name}"', f'uri = "udp://127.0.0.1:{ports[name]}"', f"id = {i}",
                  f"start = [{p[0]!r}, {p[1]!r}]"]
    return "\n".join(lines) + "\n"


class Server:
    """The UDP side: one socket per drone (CRTP, one packet a datagram: header byte, data), one for the mocap."""

    def __init__(self, fleet: Fleet) -> None:
        self.fleet = fleet
        self.selector = selectors.DefaultSelector()
        self.ports: dict[str, int] = {}
        self.sockets = []
        for name in fleet.drones:
            s = self._bind()
            self.ports[name] = s.getsockname()[1]
            self.selector.register(s, selectors.EVENT_READ, name)
        self.mocap = self._bind()
        self.selector.register(self.mocap, selectors.EVENT_READ, None)
        self.clients: set = set()

    def _bind(self) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        self.sockets.append(s)
        return s

    def serve(self, stopper: Stopper) -> None:
        while not stopper.stopped:
            for key, _ in self.selector.select(timeout=0.1):
                try:
                    raw, addr = key.fileobj.recvfrom(64)
                except OSError:
                    continue
                if key.data is None:  # a mocap reader's hello
                    self.clients.add(addr)
                elif raw == b"\xff":  # cflib's scan probe
                    key.fileobj.sendto(raw, addr)
                elif raw:
                    for r in self.fleet.handle(key.data, CRTPPacket(header=raw[0], data=raw[1:]), time.monotonic()):
                        key.fileobj.sendto(bytes([r.header]) + bytes(r.data), addr)

    def send_frame(self, frame: dict, at: float) -> None:
        data = msgpack.packb({"time": at, "bodies": frame}, use_bin_type=True)
        for addr in list(self.clients):
            try:
                self.mocap.sendto(data, addr)
            except OSError:
                self.clients.discard(addr)

    def close(self) -> None:
        for s in self.sockets:
            s.close()


def _commands(fleet: Fleet, stopper: Stopper, out) -> None:
    for line in sys.stdin:
        words = line.split()
        now = time.monotonic()
        try:
            if words[:1] == ["time"]:
                fleet.set_time(float(words[1]), now)
            elif words[:1] == ["occlude"]:
                fleet.occlude(words[1], float(words[2]), now)
            elif words[:1] == ["report"]:
                out({"flights": fleet.flights(now)})
        except (IndexError, ValueError):
            print(f"hunt crazyflies: ignored {line.strip()!r}", file=sys.stderr, flush=True)
    stopper.event.set()  # the conductor is gone


def run(args) -> int:
    stopper = Stopper()
    scenario = scenario_file.load(args.scenario_file)
    headings = {}
    for name, value in args.heading:
        headings[name] = float(value)
    now = time.monotonic()
    fleet = Fleet(scenario, headings, now, scenario.seed or 0)
    server = Server(fleet)
    with open(args.out, "w") as f:
        f.write(robots_toml(scenario, server.ports))
    lock = threading.Lock()

    def out(message: dict) -> None:
        with lock:
            print(json.dumps(message, separators=(",", ":")), flush=True)

    out({"ready": {"robots": args.out, "mocap": f"127.0.0.1:{server.mocap.getsockname()[1]}"}})
    threading.Thread(target=server.serve, args=(stopper,), daemon=True).start()
    threading.Thread(target=_commands, args=(fleet, stopper, out), daemon=True).start()
    frame_every, next_frame, next_row = 1.0 / args.mocap_rate, now, now
    try:
        while not stopper.stopped:
            now = time.monotonic()
            fleet.advance(now)
            if now >= next_frame:
                server.send_frame(fleet.frame(now), now)
                next_frame += frame_every * max(1, math.floor((now - next_frame) / frame_every) + 1)
            if args.trace and now >= next_row:
                fleet.sample(now)
                next_row = now + TRACE_EVERY
            stopper.wait(max(0.0, min(next_frame, now + PHYSICS_DT) - time.monotonic()))
    finally:
        server.close()
        if args.trace:
            fleet.write_trace(args.trace)
    out({"flights": fleet.flights(time.monotonic())})
    return 0
