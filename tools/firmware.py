"""A simulated Crazyflie: what its firmware does with the CRTP packets cflib sends, flown on the project's drone
model (agent/dynamics.py). The rehearsal (`hunt crazyflies`, tools/rehearsal.py) serves it over cflib's stock
`udp://` driver; tests plug it under cflib's real `Crazyflie` in-process (tests/sim_link.py).

It answers what `Crazyflie.open_link` asks (link source, protocol version 12, an empty log table, no memories,
a parameter table with values) and models the firmware (crazyflie-firmware 2026.08; ../notes/crazyflie.md):
- setpoints (crtp_commander_generic.c): z-distance (type 9: roll, pitch, yaw rate, height), hover (type 10:
  body-frame velocities held by the firmware's velocity PID, height), stop (type 0: motors off); port 3 with
  thrust 0 (what `close_link` sends) stops the motors too. `send_notify_setpoint_stop` hands over to the idle
  high-level commander, which keeps the watchdog fed with motors off.
- the pitch is the firmware's legacy one: positive pitch lifts the nose and accelerates toward body -x;
  positive roll lowers the right side and accelerates toward body -y (position_controller_pid.c, kalman_core.c).
  Body accelerations turn into the world frame by the heading.
- the supervisor: motors only when armed (this model wants an arming request, like a CF2.1 Brushless; a CF2.1
  arms itself), disarmed again 30 s after arming without flying; the commander watchdog levels the drone when
  its setpoint is older than 0.5 s and stops the motors and locks it (reboot needed) after 2 s; an emergency
  stop (or `stabilizer.stop`) locks it. It counts as flying until 2 s after its motors stopped, so a stop
  setpoint not followed by `send_notify_setpoint_stop`, or any low-level setpoint within those 2 s (cflib's
  `close_link` sends one), locks it 2 s later.
- the estimator: its velocity is the true one while the Kalman filter (`stabilizer.estimator = 2`) gets
  extposes; without them the velocity estimate drifts (`KALMAN_DRIFT`; the complementary filter, which ignores
  mocap, `COMPLEMENTARY_DRIFT`), and the hover setpoint holds the estimate, not the truth.
- height: `dz/dt = clip(2 (z_sp - z), -1, 1)` (the z position PID and its 1 m/s cap); with motors off it falls.
"""

from __future__ import annotations

import math
import struct
import zlib

import numpy as np
from cflib.crtp.crtpstack import CRTPPacket

from agent.dynamics import ALPHA, G, WATCHDOG_LEVEL_S, WATCHDOG_STOP_S, hover_input, step

PROTOCOL_VERSION = 12  # src/modules/interface/crtp.h: the supervisor port (arming, emergency stop) exists
PHYSICS_DT = 0.01  # s, fixed integration step
Z_KP, Z_VMAX = 2.0, 1.0  # 1/s and m/s: the height loop (PID_POS_Z_KP, PID_POS_VEL_Z_MAX)
PREFLIGHT_TIMEOUT_S = 30.0  # armed without flying this long: disarmed (supervisor.prefltTimeout)
LANDED_RESET_S = 3.0  # landed this long: disarmed (LANDING_TIMEOUT_MS)
IS_FLYING_HYSTERESIS_S = 2.0  # the supervisor still counts it as flying this long after the motors stopped
EXTPOSE_FRESH_S = 0.25  # s: the Kalman filter's velocity is as good as the truth while extposes are this recent
KALMAN_DRIFT = 0.02  # m/s of velocity error per second on the IMU alone (a guess for a few seconds; not measured)
COMPLEMENTARY_DRIFT = 0.3  # m/s per second: the complementary filter has no horizontal position at all
AIRBORNE_Z = 0.05  # m: above this the drone is off the ground
FALL_Z = 0.15  # m: motors stopped higher than this is a fall, not a landing

# (group, name, type byte, value): 0x08 uint8, 0x06 float (param.h); never 0x10 (persistent), cflib would ask more.
PARAMS = (
    ("stabilizer", "estimator", 0x08, 0),  # 0 auto (complementary without a positioning deck), 1 complementary, 2 kalman
    ("stabilizer", "controller", 0x08, 0),  # 0 auto (PID), 1 PID, 2 Mellinger (ignores z-distance roll and pitch)
    ("stabilizer", "stop", 0x08, 0),  # nonzero: emergency stop
    ("posCtlPid", "rLimit", 0x06, 20.0),  # deg, the roll and pitch limits of its velocity (hover) control
    ("posCtlPid", "pLimit", 0x06, 20.0),
    ("locSrv", "extPosStdDev", 0x06, 0.01),
    ("locSrv", "extQuatStdDev", 0x06, 4.5e-3),
    ("kalman", "resetEstimation", 0x08, 0),
    ("supervisor", "tmblChckEn", 0x08, 1),
)
_PACK = {0x08: "<B", 0x06: "<f"}


def _packet(port: int, channel: int, data: bytes) -> CRTPPacket:
    pk = CRTPPacket()
    pk.set_header(port, channel)
    pk.data = bytes(data)
    return pk


def quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(qx, qy, qz, qw) of a level body at heading `yaw` (rad)."""
    return 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)


class SimCrazyflie:
    """One drone. `handle(pk, now)` takes a CRTP packet and gives the firmware's replies; `advance(now)`
    integrates up to `now` in `PHYSICS_DT` steps. Times are seconds on one clock (monotonic, or a test's)."""

    def __init__(self, name: str, position, yaw_deg: float = 0.0, drift_direction: float = 0.0,
                 needs_arming: bool = True, start: float = 0.0) -> None:
        self.name = name
        self.params = {f"{g}.{n}": [t, v] for g, n, t, v in PARAMS}
        self._toc = [f"{g}.{n}" for g, n, _, _ in PARAMS]
        self.crc = zlib.crc32(repr(PARAMS).encode())
        self.needs_arming = needs_arming
        self.xy = np.array([float(position[0]), float(position[1]), 0.0, 0.0, 0.0, 0.0])  # x, y, vx, vy, ax, ay
        self.z = 0.0
        self.vz = 0.0
        self.yaw = math.radians(yaw_deg)
        self.drift = np.zeros(2)
        self._drift_dir = np.array([math.cos(drift_direction), math.sin(drift_direction)])
        self.t = start
        self.state = "preflight"  # preflight, ready (armed), flying, warning (levelled), landed, locked
        self.armed = not needs_arming
        self.armed_at = start
        self.setpoint: tuple | None = None  # ("zdistance", roll, pitch, yaw_rate, z) | ("hover", vx, vy, yaw_rate, z) | ("stop",)
        self.setpoint_at = -math.inf
        self.relaxed = False  # send_notify_setpoint_stop: the idle high-level commander keeps it fed, motors off
        self.landed_at = None
        self.pose_at = -math.inf  # last extpose
        self.counts = {"zdistance": 0, "hover": 0, "stop": 0, "extpose": 0, "bad_extpose": 0, "ignored": 0}
        self.kalman_resets = 0
        self.max_tilt = 0.0  # deg, the largest roll-and-pitch tilt it was sent
        self.took_off = False
        self.motors = False
        self.motors_off_at = start
        self.end: tuple | None = None  # ("landed" | "fall", time, (x, y))
        self.events: list[tuple[float, str]] = []

    def _event(self, t: float, what: str) -> None:
        self.events.append((round(t, 3), what))

    # --- CRTP in, replies out ----------------------------------------------------------------------------------

    def handle(self, pk: CRTPPacket, now: float) -> list[CRTPPacket]:
        port, ch, d = pk.port, pk.channel, bytes(pk.data)
        if port == 15:  # link control: the link source string, latency echoes
            if ch == 1:
                return [_packet(15, 1, b"Bitcraze Crazyflie".ljust(30, b"\0"))]
            return [_packet(15, 0, d)] if ch == 0 else []
        if port == 13:  # platform
            if ch == 1 and d[:1] == b"\x00":
                return [_packet(13, 1, struct.pack("<Bi", 0, PROTOCOL_VERSION))]
            if ch == 1 and d[:1] == b"\x01":
                return [_packet(13, 1, b"\x01" + b"sim\0")]
            return []
        if port == 5:  # log: reset, an empty table of contents, errors for blocks
            if ch == 1 and d[:1] == b"\x05":
                return [_packet(5, 1, bytes([5, 0, 0]))]
            if ch == 0 and d[:1] == b"\x03":
                return [_packet(5, 0, struct.pack("<BHIBB", 3, 0, 0x5EED, 16, 128))]
            return [_packet(5, 1, bytes([d[0], d[1] if len(d) > 1 else 0, 2]))] if ch == 1 and d else []
        if port == 4:  # memory: none
            return [_packet(4, 0, bytes([1, 0]))] if ch == 0 and d[:1] == b"\x01" else []
        if port == 2:
            return self._param(ch, d, now)
        if port == 7 and ch == 0 and d:
            self._setpoint(d, now)
            return []
        if port == 7 and ch == 1:  # notify setpoint stop: commanderRelaxPriority()
            self.relaxed = True
            self.setpoint_at = now
            self._event(now, "notify setpoint stop")
            return []
        if port == 3 and len(d) == 14:  # legacy roll, pitch, yaw rate, thrust: only thrust 0 (close_link) is modelled
            if struct.unpack("<fffH", d)[3] == 0:
                self._accept(("stop",), now)
            else:
                self.counts["ignored"] += 1
            return []
        if port == 6:
            return self._localization(ch, d, now)
        if port == 9 and ch == 1 and d:  # supervisor commands
            if d[0] == 1 and len(d) > 1:
                self._arm(bool(d[1]), now)
                return [_packet(9, 1, bytes([0x81, 1, self.armed]))]
            if d[0] == 3:
                self._lock(now, "emergency stop")
            return []
        if port == 9 and ch == 0 and d[:1] == b"\x0c":
            bits = 0x1 | (0x2 if self.armed else 0) | (0x8 if self.armed else 0) | (0x10 if self.motors else 0)
            bits |= 0x40 if self.state == "locked" else 0
            return [_packet(9, 0, struct.pack("<BH", 0x8C, bits))]
        self.counts["ignored"] += 1  # the high-level commander and the rest: not modelled
        return []

    def _param(self, ch: int, d: bytes, now: float) -> list[CRTPPacket]:
        if ch == 0 and d[:1] == b"\x03":
            return [_packet(2, 0, struct.pack("<BHI", 3, len(self._toc), self.crc))]
        if ch == 0 and d[:1] == b"\x02" and len(d) >= 3:
            i = struct.unpack("<H", d[1:3])[0]
            if i >= len(self._toc):
                return [_packet(2, 0, b"\x02")]
            group, name = self._toc[i].split(".")
            return [_packet(2, 0, struct.pack("<BHB", 2, i, self.params[self._toc[i]][0]) + f"{group}\0{name}\0".encode())]
        if ch in (1, 2) and len(d) >= 2:
            i = struct.unpack("<H", d[:2])[0]
            if i >= len(self._toc):
                return []
            kind, value = self.params[self._toc[i]]
            if ch == 1:
                return [_packet(2, 1, struct.pack("<HB", i, 0) + struct.pack(_PACK[kind], value))]
            self.set_param(self._toc[i], struct.unpack(_PACK[kind], d[2:])[0], now)
            return [_packet(2, 2, d)]  # the firmware echoes a write
        return []

    def set_param(self, name: str, value, now: float) -> None:
        self.params[name][1] = value
        self._event(now, f"param {name}={value:.4g}")
        if name == "kalman.resetEstimation" and value:
            self.kalman_resets += 1
        if name == "stabilizer.stop" and value:
            self._lock(now, "emergency stop (stabilizer.stop)")

    def _setpoint(self, d: bytes, now: float) -> None:
        kind = d[0]
        if kind == 0:
            self._accept(("stop",), now)
        elif kind in (9, 10) and len(d) == 17:
            values = struct.unpack("<ffff", d[1:])
            self._accept(("zdistance" if kind == 9 else "hover", *values), now)
        else:
            self.counts["ignored"] += 1

    def _accept(self, sp: tuple, now: float) -> None:
        self.counts[sp[0]] += 1
        if sp[0] == "zdistance":
            self.max_tilt = max(self.max_tilt, math.hypot(sp[1], sp[2]))
        if self.state == "locked":
            return
        self.setpoint, self.setpoint_at, self.relaxed = sp, now, False
        if self.state == "warning":
            self.state = "flying"
            self._event(now, "flying again")

    def _localization(self, ch: int, d: bytes, now: float) -> list[CRTPPacket]:
        if ch == 1 and d[:1] == b"\x08" and len(d) == 29:
            values = struct.unpack("<fffffff", d[1:])
            if not all(math.isfinite(v) for v in values):
                self.counts["bad_extpose"] += 1
                return []
            if self.counts["extpose"] == 0:
                self._event(now, "extposes start")
            self.counts["extpose"] += 1
            self.pose_at = now
        elif ch == 1 and d[:1] == b"\x03":
            self._lock(now, "emergency stop")
        return []

    def _arm(self, on: bool, now: float) -> None:
        if self.state == "locked" or on == self.armed:
            return
        self.armed, self.armed_at = on, now
        self._event(now, "armed" if on else "disarmed")
        if on and self.state == "preflight":
            self.state = "ready"
        elif not on and self.state in ("ready", "landed"):
            self.state = "preflight"

    def _lock(self, now: float, why: str) -> None:
        if self.state != "locked":
            self.state = "locked"
            self._event(now, f"locked: {why}")

    # --- the flight ---------------------------------------------------------------------------------------------

    def advance(self, now: float) -> None:
        while self.t + PHYSICS_DT <= now + 1e-9:
            self.t += PHYSICS_DT
            self._supervise(self.t)
            self._fly(self.t, PHYSICS_DT)

    def _supervise(self, t: float) -> None:
        age = 0.0 if self.relaxed else t - self.setpoint_at  # relaxed: the idle high-level commander feeds it
        s = self.state
        flies = self.setpoint is not None and self.setpoint[0] != "stop" and not self.relaxed and age <= WATCHDOG_LEVEL_S
        if s == "preflight" and not self.needs_arming:
            self.armed, self.state = True, "ready"
        elif s in ("ready", "landed") and flies:
            self.state = "flying"
            self._event(t, "flying")
        elif s == "ready" and self.needs_arming and t - self.armed_at > PREFLIGHT_TIMEOUT_S:
            self._arm(False, t)
        elif s in ("flying", "warning"):
            if age > WATCHDOG_STOP_S:  # the order of the firmware's transitions out of Flying
                self._lock(t, f"no setpoint for {WATCHDOG_STOP_S:g} s")
            elif s == "flying" and age > WATCHDOG_LEVEL_S:
                self.state = "warning"
                self._event(t, f"levelled: no setpoint for {WATCHDOG_LEVEL_S:g} s")
            elif s == "flying" and not self.motors and t - self.motors_off_at > IS_FLYING_HYSTERESIS_S:
                self.state, self.landed_at = "landed", t
                self._event(t, "landed")
        elif s == "landed" and t - self.landed_at > LANDED_RESET_S:
            self.state = "ready" if not self.needs_arming else "preflight"
            self.armed = not self.needs_arming

    def _command(self):
        """(body-frame desired acceleration, height setpoint, yaw rate deg/s) with motors on, or None (off)."""
        sp = self.setpoint
        if self.state not in ("flying", "warning") or self.relaxed or sp is None or sp[0] == "stop":
            return None
        z_sp, yaw_rate = sp[4], sp[3]
        if self.state == "warning":  # supervisorOverrideSetpoint: level, no yaw rate, height as it was
            return np.zeros(2), z_sp, 0.0
        if sp[0] == "zdistance":
            roll, pitch = sp[1], sp[2]  # legacy pitch: nose up is positive and pushes toward body -x
            return np.array([-G * math.radians(pitch), -G * math.radians(roll)]), z_sp, yaw_rate
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        v = self.xy[2:4] + self.drift  # what the estimator believes
        v_body = np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1]])
        limit = (self.params["posCtlPid.pLimit"][1], self.params["posCtlPid.rLimit"][1])  # body x is pitch, y roll
        return hover_input(v_body, np.array(sp[1:3]), limit), z_sp, yaw_rate

    def _to_world(self, a_body: np.ndarray) -> np.ndarray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([c * a_body[0] - s * a_body[1], s * a_body[0] + c * a_body[1]])

    def commanded(self) -> tuple[float, float]:
        """The world-frame acceleration its z-distance setpoint asks for now, as its true heading turns it (nan
        under any other setpoint): what the trace checks against the agent's command."""
        command = self._command()
        if command is None or self.state != "flying" or self.setpoint[0] != "zdistance":
            return math.nan, math.nan
        u = self._to_world(command[0])
        return float(u[0]), float(u[1])

    def _fly(self, t: float, dt: float) -> None:
        kalman = self.params["stabilizer.estimator"][1] == 2
        if kalman and t - self.pose_at <= EXTPOSE_FRESH_S:
            self.drift[:] = 0.0
        else:
            self.drift += (KALMAN_DRIFT if kalman else COMPLEMENTARY_DRIFT) * dt * self._drift_dir
        command = self._command()
        on = command is not None
        if on != self.motors:
            self.motors = on
            self.motors_off_at = t
            if not on and self.took_off and self.end is None:
                self.end = ("fall" if self.z > FALL_Z else "landed", t, (float(self.xy[0]), float(self.xy[1])))
                self._event(t, f"motors off at {self.z:.2f} m: {self.end[0]}")
            elif on:
                self.end = None
        if on:
            a_body, z_sp, yaw_rate = command
            self.vz = float(np.clip(Z_KP * (z_sp - self.z), -Z_VMAX, Z_VMAX))
            self.z = max(0.0, self.z + self.vz * dt)
            if self.z > AIRBORNE_Z:
                self.took_off = True
                self.xy = step(self.xy, self._to_world(a_body), dt, ALPHA)
                self.yaw += math.radians(yaw_rate) * dt
            else:
                self.xy[2:] = 0.0
        elif self.z > 0.0:  # falling
            self.vz -= G * dt
            self.z = max(0.0, self.z + self.vz * dt)
            self.xy[0:2] += self.xy[2:4] * dt
            self.xy[4:] = 0.0
        if self.z <= 0.0:
            self.vz = 0.0
            self.xy[2:] = 0.0

    # --- what the world sees ------------------------------------------------------------------------------------

    def pose(self) -> list[float]:
        """[x, y, z, qx, qy, qz, qw] as a motion capture system reports it."""
        return [float(self.xy[0]), float(self.xy[1]), float(self.z), *quaternion(self.yaw)]

    def airborne(self) -> bool:
        return self.z > AIRBORNE_Z

    def flight(self) -> dict:
        """How its flight ended: landed (motors stopped near the ground), fall (stopped in the air), flying (still
        up); and what the firmware was told, for checking the set-up."""
        if self.end is not None:
            end, at, where = self.end
        elif self.took_off and self.motors:
            end, at, where = "flying", self.t, (float(self.xy[0]), float(self.xy[1]))
        else:
            end, at, where = "landed", None, (float(self.xy[0]), float(self.xy[1]))
        return {
            "name": self.name, "end": end, "time": at, "position": [round(where[0], 3), round(where[1], 3)],
            "locked": self.state == "locked", "took_off": self.took_off, "events": self.events,
            "setup": {"estimator": self.params["stabilizer.estimator"][1], "controller": self.params["stabilizer.controller"][1],
                      "hover_tilt": [round(self.params[f"posCtlPid.{k}Limit"][1], 3) for k in "rp"],
                      "ext_pos_std": round(self.params["locSrv.extPosStdDev"][1], 6),
                      "ext_quat_std": round(self.params["locSrv.extQuatStdDev"][1], 6), "kalman_resets": self.kalman_resets},
            "received": dict(self.counts), "max_tilt": round(self.max_tilt, 2),
        }
