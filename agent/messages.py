"""What an agent publishes: its Crazyflie setpoint each tick (the agent owns this schema).

A setpoint is exactly what `cflib`'s `send_zdistance_setpoint(roll, pitch, yawrate, zdistance)` takes:
roll and pitch in degrees, yaw rate in deg/s, height in metres. `mode` says which part of Algorithm 3
produced it ("encircle", "plan", "beta", "hover") and is for logs and plots only.
"""

from __future__ import annotations

from dataclasses import dataclass

import msgpack

SCHEMA = "hunt.setpoint/1"
MODES = ("encircle", "plan", "beta", "hover")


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


CLAIM_SCHEMA = "hunt.claim/1"
CLAIM_OPS = ("turn", "claim", "prefix", "done")


@dataclass(frozen=True)
class ClaimOp:
    """An agent's message to the coordinator in planning round `round` (= the world tick).

    Every agent sends, per round, `prefix` (its predicted path, booked as far as it is free; non-planners) or
    `turn` (a query, answered with the round's claims when every better-ranked agent is done), then any `claim`
    queries (book a planned path, answered ok or refused) and `done`. `members` are the hunting agents of that
    tick, so the coordinator knows whom to wait for. `cells` (T + 1, 2) are grid cells at planner layers 0..T.
    """

    op: str
    round: int
    agent_id: int
    priority: tuple[int, int]
    members: tuple[int, ...] = ()
    cells: tuple = ()

    def pack(self) -> bytes:
        return msgpack.packb(
            {
                "schema": CLAIM_SCHEMA, "op": self.op, "round": self.round, "id": self.agent_id,
                "priority": list(self.priority), "members": list(self.members),
                "cells": [list(map(int, c)) for c in self.cells],
            },
            use_bin_type=True,
        )

    @staticmethod
    def unpack(data: bytes) -> "ClaimOp":
        try:
            d = msgpack.unpackb(data, raw=False)
            if not isinstance(d, dict) or d.get("schema") != CLAIM_SCHEMA:
                raise MessageError("not a claim message")
            op = ClaimOp(
                op=str(d["op"]), round=int(d["round"]), agent_id=int(d["id"]),
                priority=tuple(int(x) for x in d["priority"]), members=tuple(int(x) for x in d["members"]),
                cells=tuple(tuple(int(x) for x in c) for c in d["cells"]),
            )
        except MessageError:
            raise
        except Exception as exc:
            raise MessageError(f"bad claim message: {type(exc).__name__}: {exc}") from None
        if op.op not in CLAIM_OPS or len(op.priority) != 2 or any(len(c) != 2 for c in op.cells):
            raise MessageError("bad claim message: unknown op or malformed priority / cells")
        return op
