"""What an agent publishes: its Crazyflie setpoint each tick (the agent owns this schema).

A setpoint is exactly what `cflib`'s `send_zdistance_setpoint(roll, pitch, yawrate, zdistance)` takes:
roll and pitch in degrees, yaw rate in deg/s, height in metres. `mode` says which part of Algorithm 3
produced it ("encircle", "plan", "beta", "hover") and is for logs and plots only.
"""

from __future__ import annotations

from dataclasses import dataclass

import msgpack

SCHEMA = "hunt.setpoint/1"
MODES = ("encircle", "plan", "beta", "hover", "orca")  # "orca": the baseline (agent/orca.py)


class MessageError(ValueError):
    pass


@dataclass(frozen=True)
class Setpoint:
    agent_id: int
    tick: int  # the world-state tick this setpoint answers
    roll: float  # deg
    pitch: float  # deg
    yaw_rate: float  # deg/s
    height: float  # m
    mode: str = "encircle"

    def to_dict(self) -> dict:
        return {
            "schema": SCHEMA,
            "id": self.agent_id,
            "tick": self.tick,
            "roll": self.roll,
            "pitch": self.pitch,
            "yaw_rate": self.yaw_rate,
            "height": self.height,
            "mode": self.mode,
        }

    def pack(self) -> bytes:
        return msgpack.packb(self.to_dict(), use_bin_type=True)

    @staticmethod
    def unpack(data: bytes) -> "Setpoint":
        try:
            d = msgpack.unpackb(data, raw=False)
            if not isinstance(d, dict) or d.get("schema") != SCHEMA:
                raise MessageError("not a setpoint")
            sp = Setpoint(
                agent_id=int(d["id"]),
                tick=int(d["tick"]),
                roll=float(d["roll"]),
                pitch=float(d["pitch"]),
                yaw_rate=float(d["yaw_rate"]),
                height=float(d["height"]),
                mode=str(d.get("mode", "encircle")),
            )
        except MessageError:
            raise
        except Exception as exc:
            raise MessageError(f"bad setpoint: {type(exc).__name__}: {exc}") from None
        if sp.mode not in MODES:
            raise MessageError(f"bad setpoint: unknown mode {sp.mode!r}")
        values = (sp.roll, sp.pitch, sp.yaw_rate, sp.height)
        if any(v != v or v in (float("inf"), float("-inf")) for v in values):
            raise MessageError("bad setpoint: non-finite number")
        return sp
