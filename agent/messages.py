"""What an agent publishes (it owns these schemas): its Crazyflie setpoint each tick, its ops to the
coordinator (`ClaimOp`), its status, its hello (version and parameters), and what its liveliness token says
(`Roster` reads the tokens of a role: who is who, duplicates, and whose fingerprint differs from the swarm's).

A setpoint is exactly what `cflib`'s `send_zdistance_setpoint(roll, pitch, yawrate, zdistance)` takes:
roll and pitch in degrees, yaw rate in deg/s, height in metres. `mode` says which part of Algorithm 3
produced it ("encircle", "plan", "beta", "hover"; "orca" for the baseline) and is for logs and plots only.

Every message carries the world episode it belongs to and the sender's incarnation (0 for both in-process);
docs/protocol.md has the rules. Each decoder checks every field against the bounds here.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass, field

from agent.dynamics import MAX_TILT_DEG
from agent.planner import ENCIRCLE_CLASS, PLAN_CLASS
from world.wire import (
    AGENT_IDS, ID_RANGE, INT, STR, TICKS, WAIT, MessageError, array, choice, counts, counts_schema, decode,
    floats, from_dict, int_in, integer, ints, items, num_in, number, obj, pack, text,
)

SCHEMA = "hunt.setpoint/2"
MODES = ("encircle", "plan", "beta", "hover", "orca")  # "orca": the baseline (agent/orca.py)
TILTS = (-MAX_TILT_DEG, MAX_TILT_DEG)  # deg, roll and pitch
YAW_RATES = (0.0, 0.0)  # deg/s: the agents hold yaw (the model has none), so the only yaw rate is 0
HEIGHTS = (0.0, 3.0)  # m
MAX_LAYERS = 512  # cells of a claim, points of a status path
CELL_INDEX = (0, 9999)  # a grid cell's ix, iy (the grid of the arena is checked by the coordinator)
CELL_SIZES = (0.01, 10.0)  # m
POSITION = 1e4  # m: |x|, |y| of a status path point
COMPUTE_MS = (0.0, 1e7)
PHI = (-7.0, 7.0)  # rad


@dataclass(frozen=True)
class Setpoint:
    agent_id: int
    tick: int  # the world-state tick this setpoint answers
    roll: float  # deg
    pitch: float  # deg
    yaw_rate: float  # deg/s
    height: float  # m
    mode: str = "encircle"
    episode: int = 0  # the world episode of that tick
    incarnation: int = 0  # the agent process that sent it

    def to_dict(self) -> dict:
        return {
            "schema": SCHEMA,
            "episode": self.episode,
            "incarnation": self.incarnation,
            "id": self.agent_id,
            "tick": self.tick,
            "roll": self.roll,
            "pitch": self.pitch,
            "yaw_rate": self.yaw_rate,
            "height": self.height,
            "mode": self.mode,
        }

    def pack(self) -> bytes:
        return pack(self.to_dict())

    @staticmethod
    def json_schema() -> dict:
        return obj({
            "schema": {"const": SCHEMA}, "episode": int_in(ID_RANGE), "incarnation": int_in(ID_RANGE),
            "id": int_in(AGENT_IDS), "tick": int_in(TICKS), "roll": num_in(TILTS), "pitch": num_in(TILTS),
            "yaw_rate": num_in(YAW_RATES), "height": num_in(HEIGHTS), "mode": {"enum": list(MODES)},
        }, "Crazyflie setpoint: roll, pitch (deg), yaw rate (deg/s), height (m), answering world tick `tick`", SCHEMA)

    @staticmethod
    def _read(d: dict) -> "Setpoint":
        return Setpoint(
            agent_id=integer(d, "id", AGENT_IDS),
            tick=integer(d, "tick", TICKS),
            roll=number(d, "roll", TILTS),
            pitch=number(d, "pitch", TILTS),
            yaw_rate=number(d, "yaw_rate", YAW_RATES),
            height=number(d, "height", HEIGHTS),
            mode=choice(d, "mode", MODES),
            episode=integer(d, "episode", ID_RANGE),
            incarnation=integer(d, "incarnation", ID_RANGE),
        )

    @staticmethod
    def unpack(data: bytes) -> "Setpoint":
        return decode(data, SCHEMA, Setpoint._read, "setpoint")


CLAIM_SCHEMA = "hunt.claim/2"
CLAIM_OPS = ("turn", "claim", "done")
PRIORITY_CLASSES = (ENCIRCLE_CLASS, PLAN_CLASS)


@dataclass(frozen=True)
class ClaimOp:
    """An agent's message to the coordinator in planning round `round` (= the world tick) of `episode`.

    Every agent ends its part of a round with `done`. A planner first asks for its `turn` (a query, answered
    with the round's claims and every member's priority when every better-ranked agent is done), then books
    its path with `claim` (a query answered ok or refused, or in realtime a put). A non-planner sends only
    `done`: the planners derive its path from the joint prediction (`coordinator.table.derived_claims`).
    The round's members are the hunting agents of that tick's world state (the coordinator reads it). `cells`
    (T + 1, 2) of a `claim` are cells of the grid of `cell` metres over the arena, at planner layers 0..T.
    The priority is (class, id) with this op's id: an agent speaks only for itself.
    """

    op: str
    round: int
    agent_id: int
    priority: tuple[int, int]
    cells: tuple = ()
    episode: int = 0
    incarnation: int = 0
    cell: float = 0.25  # m, the grid resolution of `cells`

    def to_dict(self) -> dict:
        return {
            "schema": CLAIM_SCHEMA, "op": self.op, "episode": self.episode, "round": self.round, "id": self.agent_id,
            "incarnation": self.incarnation, "priority": list(self.priority), "cell": self.cell,
            "cells": [list(map(int, c)) for c in self.cells],
        }

    def pack(self) -> bytes:
        return pack(self.to_dict())

    @staticmethod
    def json_schema() -> dict:
        return obj({
            "schema": {"const": CLAIM_SCHEMA}, "op": {"enum": list(CLAIM_OPS)}, "episode": int_in(ID_RANGE),
            "round": int_in(TICKS), "id": int_in(AGENT_IDS), "incarnation": int_in(ID_RANGE),
            "priority": array(INT, 2), "cell": num_in(CELL_SIZES),
            "cells": array(array(int_in(CELL_INDEX), 2), max_items=MAX_LAYERS),
        }, "An agent's op in planning round `round`: cells are grid cells at planner layers 0..T", CLAIM_SCHEMA)

    @staticmethod
    def _read(d: dict) -> "ClaimOp":
        agent = integer(d, "id", AGENT_IDS)
        prio = items(d, "priority", 2)
        if len(prio) != 2 or integer({"c": prio[0]}, "c", (0, 1)) not in PRIORITY_CLASSES or prio[1] != agent:
            raise MessageError(f"priority {prio!r} is not (0 or 1, {agent})")
        op = choice(d, "op", CLAIM_OPS)
        cells = ints(items(d, "cells", MAX_LAYERS), (-1, 2), *CELL_INDEX, "cells")
        if (op == "claim") != (len(cells) > 0):
            raise MessageError("a claim books at least one cell, other ops none")
        return ClaimOp(
            op=op, round=integer(d, "round", TICKS), agent_id=agent, priority=(int(prio[0]), agent),
            cells=tuple(map(tuple, cells.tolist())), episode=integer(d, "episode", ID_RANGE),
            incarnation=integer(d, "incarnation", ID_RANGE), cell=number(d, "cell", CELL_SIZES),
        )

    @staticmethod
    def unpack(data: bytes) -> "ClaimOp":
        return decode(data, CLAIM_SCHEMA, ClaimOp._read, "claim message")


STATUS_SCHEMA = "hunt.agent_status/2"


@dataclass(frozen=True)
class Status:
    """What an agent did this tick, for logs, recordings and plots: its mode, its slot angle and the path it
    follows or is predicted to follow (planner waypoints or the encirclement prediction, at the planner's
    layers), how long the tick took it, and how many messages it has dropped (by key, for the world's
    summary). Nothing steers by it."""

    agent_id: int
    tick: int
    mode: str
    phi_d: float  # rad, its slot on the ring
    path: tuple  # ((x, y), ...) m
    compute_ms: float
    episode: int = 0
    incarnation: int = 0
    dropped: dict = field(default_factory=dict)  # key expression -> messages dropped so far

    def to_dict(self) -> dict:
        return {
            "schema": STATUS_SCHEMA, "episode": self.episode, "incarnation": self.incarnation, "id": self.agent_id,
            "tick": self.tick, "mode": self.mode, "phi_d": self.phi_d,
            "path": [[float(x), float(y)] for x, y in self.path], "compute_ms": self.compute_ms,
            "dropped": dict(self.dropped),
        }

    def pack(self) -> bytes:
        return pack(self.to_dict())

    @staticmethod
    def json_schema() -> dict:
        return obj({
            "schema": {"const": STATUS_SCHEMA}, "episode": int_in(ID_RANGE), "incarnation": int_in(ID_RANGE),
            "id": int_in(AGENT_IDS), "tick": int_in(TICKS), "mode": {"enum": list(MODES)}, "phi_d": num_in(PHI),
            "path": array(array(num_in((-POSITION, POSITION)), 2), max_items=MAX_LAYERS),
            "compute_ms": num_in(COMPUTE_MS), "dropped": counts_schema("messages this agent dropped, by key"),
        }, "An agent's mode, slot angle (rad), followed or predicted path (m) and compute time (ms) for one tick",
            STATUS_SCHEMA)

    @staticmethod
    def _read(d: dict) -> "Status":
        path = floats(items(d, "path", MAX_LAYERS), (len(d["path"]), 2), -POSITION, POSITION, "path")
        return Status(
            integer(d, "id", AGENT_IDS), integer(d, "tick", TICKS), choice(d, "mode", MODES),
            number(d, "phi_d", PHI), tuple(map(tuple, path.tolist())), number(d, "compute_ms", COMPUTE_MS),
            integer(d, "episode", ID_RANGE), integer(d, "incarnation", ID_RANGE), counts(d, "dropped"),
        )

    @staticmethod
    def from_dict(d: dict) -> "Status":
        return from_dict(d, STATUS_SCHEMA, Status._read, "agent status")

    @staticmethod
    def unpack(data: bytes) -> "Status":
        return decode(data, STATUS_SCHEMA, Status._read, "agent status")


# --- who an agent is: its hello and its liveliness token ----------------------------------------------------

HELLO_SCHEMA = "hunt.hello/1"
MAX_PARAMS = 128
FINGERPRINT_LEN = 16  # hex digits


def flat_fields(params) -> dict:
    """A dataclass of parameters (nested groups too) as {name: value}, the names `--param NAME=VALUE` takes."""
    out = {}
    for f in dataclasses.fields(params):
        value = getattr(params, f.name)
        if dataclasses.is_dataclass(value):
            out.update(flat_fields(value))
        else:
            out[f.name] = value
    return out


def fingerprint(version: str, params: dict) -> str:
    """What every agent of a swarm must share: the code's version and every parameter, hashed."""
    return hashlib.sha256(pack([version, sorted(params.items())])).hexdigest()[:FINGERPRINT_LEN]


@dataclass(frozen=True)
class Hello:
    """An agent's version and parameters, put on `<p>/agent/<id>/hello` right after its token appears and
    again whenever a world or coordinator token appears; its fingerprint is also in the token's key, so a
    member whose parameters differ is noticed at once and this message says which parameter."""

    agent_id: int
    incarnation: int
    version: str
    params: dict
    episode: int = 0  # the episode the agent follows when it says hello (0: none yet); nobody checks it

    @property
    def fingerprint(self) -> str:
        return fingerprint(self.version, self.params)

    def pack(self) -> bytes:
        return pack({"schema": HELLO_SCHEMA, "episode": self.episode, "id": self.agent_id,
                     "incarnation": self.incarnation, "version": self.version, "fingerprint": self.fingerprint,
                     "params": dict(self.params)})

    @staticmethod
    def json_schema() -> dict:
        scalar = {"type": ["number", "string", "boolean"]}
        return obj({
            "schema": {"const": HELLO_SCHEMA}, "episode": int_in(ID_RANGE), "id": int_in(AGENT_IDS),
            "incarnation": int_in(ID_RANGE), "version": STR, "fingerprint": STR,
            "params": {"type": "object", "additionalProperties": scalar, "maxProperties": MAX_PARAMS},
        }, "An agent's code version and parameters (what its fingerprint hashes)", HELLO_SCHEMA)

    @staticmethod
    def _read(d: dict) -> "Hello":
        params = {}
        for name, value in items(d, "params", MAX_PARAMS, dict).items():
            if not isinstance(name, str) or not 0 < len(name) <= 64:
                raise MessageError("a parameter name that is not a short string")
            if isinstance(value, str):
                text({name: value}, name, 64)
            elif isinstance(value, (int, float)) and not isinstance(value, bool):
                number({name: value}, name, (-1e12, 1e12))
            elif not isinstance(value, bool):
                raise MessageError(f"parameter {name} is not a number, a string or a boolean")
            params[name] = value
        h = Hello(integer(d, "id", AGENT_IDS), integer(d, "incarnation", ID_RANGE), text(d, "version", 64), params,
                  integer(d, "episode", ID_RANGE))
        if text(d, "fingerprint", FINGERPRINT_LEN) != h.fingerprint:
            raise MessageError("the fingerprint is not that of its version and parameters")
        return h

    @staticmethod
    def unpack(data: bytes) -> "Hello":
        return decode(data, HELLO_SCHEMA, Hello._read, "hello")


def difference(mine: Hello | None, theirs: Hello | None) -> str:
    """One line on how two members differ: the version, else the parameters (at most three named)."""
    if mine is None or theirs is None:
        return "its version or parameters differ (no hello to say which)"
    if mine.version != theirs.version:
        return f"version {mine.version}, the swarm's {theirs.version}"
    names = sorted(set(mine.params) | set(theirs.params))
    diff = [f"{n}={mine.params.get(n, 'unset')} (the swarm's {theirs.params.get(n, 'unset')})"
            for n in names if mine.params.get(n) != theirs.params.get(n)]
    more = f" and {len(diff) - 3} more" if len(diff) > 3 else ""
    return ", ".join(diff[:3]) + more if diff else "its fingerprint differs"


_REFERENCE = object()  # Roster._derived's key of the swarm's fingerprint (no name is this object)


class Roster:
    """Who is who, from the liveliness tokens of one role: agents (named by id), coordinators or worlds (one
    name each). Pure: the shells feed it token events and hellos.

    Per name the incarnations alive, in the order their tokens appeared: the first is the one that counts
    (`bound`), a later one is a duplicate (it refuses itself; nothing it sends is taken). An agent's token also
    carries its fingerprint: the swarm's (`reference`) is the one most bound members share (a tie: the
    earliest's), and a bound member with another one is refused (`accepted` is False)."""

    def __init__(self) -> None:
        self._seq = 0
        self._live: dict = {}  # name -> {incarnation: (seq, fingerprint)}
        self._hellos: dict = {}  # (name, incarnation) -> Hello
        self._changed()

    def _changed(self) -> None:
        """Forget what was derived from the tokens (asked per member and message, changed only by a token). One
        new dict: a reader in another thread that computed from the old tokens fills the old one."""
        self._derived: dict = {}  # name -> its bound incarnation (None: not alive); REFERENCE -> the fingerprint

    def appeared(self, name, incarnation: int, fingerprint_: str = "") -> bool:
        """A token appeared; True if another incarnation of `name` is alive (a duplicate)."""
        live = self._live.setdefault(name, {})
        if incarnation not in live:
            self._seq += 1
            live[incarnation] = (self._seq, fingerprint_)
            self._changed()
        return len(live) > 1

    def gone(self, name, incarnation: int) -> None:
        live = self._live.get(name, {})
        live.pop(incarnation, None)
        if not live:
            self._live.pop(name, None)
        self._hellos.pop((name, incarnation), None)
        self._changed()

    def bound(self, name) -> int | None:
        derived = self._derived
        if name not in derived:
            live = self._live.get(name)
            derived[name] = min(live, key=lambda i: live[i][0]) if live else None
        return derived[name]

    def elder(self, name, incarnation: int) -> int | None:
        """A live incarnation of `name` older (smaller) than `incarnation`: who wins when two start at once."""
        older = [i for i in self._live.get(name, {}) if i < incarnation]
        return min(older) if older else None

    def incarnations(self, name) -> list[int]:
        return list(self._live.get(name, {}))

    def names(self) -> list:
        return sorted(self._live)

    def reference(self) -> str | None:
        """The swarm's fingerprint: the most common among bound members; a tie goes to the earliest's."""
        derived = self._derived
        if _REFERENCE not in derived:
            votes: dict[str, list] = {}
            for name, live in self._live.items():
                seq, fp = live[self.bound(name)]
                v = votes.setdefault(fp, [0, seq])
                v[0] += 1
                v[1] = min(v[1], seq)
            derived[_REFERENCE] = min(votes, key=lambda fp: (-votes[fp][0], votes[fp][1])) if votes else None
        return derived[_REFERENCE]

    def fingerprint(self, name) -> str | None:
        b = self.bound(name)
        return None if b is None else self._live[name][b][1]

    def accepted(self, name, incarnation: int | None = None) -> bool:
        """`name` is alive, `incarnation` (if given) is its bound one, and its fingerprint is the swarm's."""
        b = self.bound(name)
        if b is None or (incarnation is not None and incarnation != b):
            return False
        return self._live[name][b][1] == self.reference()

    def accepted_names(self) -> set:
        ref = self.reference()
        return {n for n, live in self._live.items() if live[self.bound(n)][1] == ref}

    def hello(self, h: Hello) -> str | None:
        """Keep an agent's hello; WAIT if its token is not (yet) alive, why not if it says another fingerprint."""
        live = self._live.get(h.agent_id, {})
        if h.incarnation not in live:
            return WAIT
        if live[h.incarnation][1] != h.fingerprint:
            return "its fingerprint is not its token's"
        self._hellos[(h.agent_id, h.incarnation)] = h
        return None

    def hello_of(self, name) -> Hello | None:
        return self._hellos.get((name, self.bound(name)))

    def _peer(self, name):
        ref = self.reference()
        return next((n for n in sorted(self._live, key=str) if n != name and self.fingerprint(n) == ref), None)

    def can_say_why(self, name, own: Hello | None = None) -> bool:
        """The hellos `why_refused` needs are here: the member's and a member's that is not refused."""
        peer = self._peer(name)
        return (own or self.hello_of(name)) is not None and peer is not None and self.hello_of(peer) is not None

    def why_refused(self, name, own: Hello | None = None) -> str:
        """How a refused member differs from the swarm, from its hello (`own`: the caller's, if it is that
        member) and the hello of a member that is not refused."""
        peer = self._peer(name)
        return difference(own or self.hello_of(name), None if peer is None else self.hello_of(peer))
