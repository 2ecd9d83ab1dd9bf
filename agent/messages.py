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


_NUM, _INT, _STR = {"type": "number"}, {"type": "integer"}, {"type": "string"}


def _obj(title: str, props: dict, description: str = "") -> dict:
    return {"title": title, "description": description, "type": "object", "properties": props, "required": sorted(props)}


def _list(item: dict, n: int | None = None) -> dict:
    out = {"type": "array", "items": item}
    if n is not None:
        out["minItems"] = out["maxItems"] = n
    return out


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
    def json_schema() -> dict:
        return _obj(SCHEMA, {
            "schema": {"const": SCHEMA}, "id": _INT, "tick": _INT, "roll": _NUM, "pitch": _NUM, "yaw_rate": _NUM,
            "height": _NUM, "mode": {"enum": list(MODES)},
        }, "Crazyflie setpoint: roll, pitch (deg), yaw rate (deg/s), height (m), answering world tick `tick`")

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
    def json_schema() -> dict:
        return _obj(CLAIM_SCHEMA, {
            "schema": {"const": CLAIM_SCHEMA}, "op": {"enum": list(CLAIM_OPS)}, "round": _INT, "id": _INT,
            "priority": _list(_INT, 2), "members": _list(_INT), "cells": _list(_list(_INT, 2)),
        }, "An agent's op in planning round `round`: cells are grid cells at planner layers 0..T")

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


STATUS_SCHEMA = "hunt.agent_status/1"


@dataclass(frozen=True)
class Status:
    """What an agent did this tick, for logs, recordings and plots (nothing acts on it): its mode, its slot
    angle and the path it follows or is predicted to follow (planner waypoints or the encirclement prediction,
    at the planner's layers), and how long the tick took it."""

    agent_id: int
    tick: int
    mode: str
    phi_d: float  # rad, its slot on the ring
    path: tuple  # ((x, y), ...) m
    compute_ms: float

    def to_dict(self) -> dict:
        return {
            "schema": STATUS_SCHEMA, "id": self.agent_id, "tick": self.tick, "mode": self.mode, "phi_d": self.phi_d,
            "path": [[float(x), float(y)] for x, y in self.path], "compute_ms": self.compute_ms,
        }

    def pack(self) -> bytes:
        return msgpack.packb(self.to_dict(), use_bin_type=True)

    @staticmethod
    def json_schema() -> dict:
        return _obj(STATUS_SCHEMA, {
            "schema": {"const": STATUS_SCHEMA}, "id": _INT, "tick": _INT, "mode": {"enum": list(MODES)},
            "phi_d": _NUM, "path": _list(_list(_NUM, 2)), "compute_ms": _NUM,
        }, "An agent's mode, slot angle (rad), followed or predicted path (m) and compute time (ms) for one tick")

    @staticmethod
    def from_dict(d: dict) -> "Status":
        try:
            if d.get("schema") != STATUS_SCHEMA:
                raise MessageError("not an agent status")
            return Status(int(d["id"]), int(d["tick"]), str(d["mode"]), float(d["phi_d"]),
                          tuple((float(x), float(y)) for x, y in d["path"]), float(d["compute_ms"]))
        except MessageError:
            raise
        except Exception as exc:
            raise MessageError(f"bad agent status: {type(exc).__name__}: {exc}") from None
