"""What every message of the swarm shares, whoever produces it: a msgpack map with a `schema` field naming its
type and version, one error type for anything that is not a valid instance, one decode helper, and the pieces
of the JSON Schemas the recorder stores beside each message. Each producer keeps its own schema in its own
module (agent/messages.py, coordinator/messages.py, world/messages.py, world/process.py); this module knows none
of them, so every producer may import it.

Bounds: every field of every message is checked on decoding by the reader helpers below (`integer`, `number`,
`text`, `choice`, `flag`, `items`, `floats`): a value of the wrong type or outside its range is a MessageError,
so an out-of-range message is dropped, never acted on. The ranges shared by every schema are here (`ID_RANGE`
for episodes and incarnations, `TICKS`, `AGENT_IDS`); each producer's module has its own.
"""

from __future__ import annotations

from typing import Callable, TypeVar

import msgpack
import numpy as np

T = TypeVar("T")


class MessageError(ValueError):
    """A message that is not a valid instance of its schema (garbled, foreign or from another version)."""


def pack(d: dict) -> bytes:
    return msgpack.packb(d, use_bin_type=True)


def decode(data: bytes, schema: str, build: Callable[[dict], T], what: str) -> T:
    """msgpack bytes -> `build(the map)`, or MessageError naming `what` for garbage, a foreign schema or a field
    `build` could not read."""
    if len(data) > MAX_PAYLOAD:
        raise MessageError(f"{len(data)} bytes: larger than {MAX_PAYLOAD}")
    try:
        d = msgpack.unpackb(data, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise MessageError(f"not msgpack: {type(exc).__name__}") from None
    return from_dict(d, schema, build, what)


def from_dict(d, schema: str, build: Callable[[dict], T], what: str) -> T:
    """The same for an already decoded map (the recorder and the plots read JSON)."""
    if not isinstance(d, dict):
        raise MessageError(f"{what} is not a map")
    if d.get("schema") != schema:
        raise MessageError(f"not a {what}: schema is {d.get('schema')!r}, expected {schema!r}")
    try:
        return build(d)
    except MessageError as exc:
        raise MessageError(f"bad {what}: {exc}") from None
    except (KeyError, TypeError, ValueError, IndexError, AttributeError, OverflowError) as exc:
        raise MessageError(f"bad {what}: {type(exc).__name__}: {exc}") from None


# --- bounds ------------------------------------------------------------------------------------------------

ID_RANGE = (0, 2**53 - 1)  # episodes and incarnations (0: none, in-process); integers every JSON reader keeps exact
TICKS = (0, 2**31 - 1)  # world ticks and planning rounds
AGENT_IDS = (0, 999)
MAX_AGENTS = 100  # hunting agents in one world state
MAX_PAYLOAD = 1 << 20  # bytes: anything larger is dropped before it is decoded


def integer(d: dict, name: str, bounds: tuple[int, int]) -> int:
    """`d[name]` as an int within `bounds` (inclusive); a bool, float or string is not an int."""
    v = d[name]
    if isinstance(v, bool) or not isinstance(v, int):
        raise MessageError(f"{name} is not an integer")
    if not bounds[0] <= v <= bounds[1]:
        raise MessageError(f"{name} = {v} outside [{bounds[0]}, {bounds[1]}]")
    return v


def number(d: dict, name: str, bounds: tuple[float, float]) -> float:
    """`d[name]` as a float within `bounds` (inclusive; NaN never is)."""
    v = d[name]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise MessageError(f"{name} is not a number")
    v = float(v)
    if not bounds[0] <= v <= bounds[1]:
        raise MessageError(f"{name} = {v!r} outside [{bounds[0]}, {bounds[1]}]")
    return v


def flag(d: dict, name: str) -> bool:
    v = d[name]
    if not isinstance(v, bool):
        raise MessageError(f"{name} is not a boolean")
    return v


def text(d: dict, name: str, max_len: int) -> str:
    v = d[name]
    if not isinstance(v, str) or len(v) > max_len:
        raise MessageError(f"{name} is not a string of at most {max_len} characters")
    return v


def choice(d: dict, name: str, allowed) -> str:
    v = d[name]
    if not isinstance(v, str) or v not in allowed:
        raise MessageError(f"{name} = {v!r} is not one of {', '.join(map(str, allowed))}")
    return v


def items(d: dict, name: str, max_len: int, kind: type = list) -> list | dict:
    """`d[name]` as a list (or a map: kind=dict) of at most `max_len` entries."""
    v = d[name]
    if not isinstance(v, kind) or len(v) > max_len:
        raise MessageError(f"{name} is not a {kind.__name__} of at most {max_len} entries")
    return v


def floats(values, shape: tuple[int, ...], low, high, name: str) -> np.ndarray:
    """A float array of exactly `shape` with every entry in [low, high] (scalars, or arrays broadcasting
    against it: per-column bounds)."""
    a = np.asarray(values)
    if a.size == 0 and 0 in shape:
        return np.zeros(shape)
    if a.shape != shape:
        raise MessageError(f"{name}: array of shape {a.shape}, expected {shape}")
    if a.dtype.kind not in "iuf":
        raise MessageError(f"{name}: not an array of numbers")
    a = a.astype(float, copy=False)
    if isinstance(low, (int, float)) and isinstance(high, (int, float)):
        inside = a.min() >= low and a.max() <= high  # NaN fails too
    else:
        inside = ((a >= low) & (a <= high)).all()
    if not inside:
        raise MessageError(f"{name}: a number outside [{low}, {high}]")
    return a


def ints(values, shape: tuple[int, ...], low, high, name: str) -> np.ndarray:
    """An int64 array of exactly `shape` (any length where shape has -1) with entries in [low, high]."""
    a = np.asarray(values)
    if a.size == 0:
        return np.zeros(tuple(0 if n == -1 else n for n in shape), dtype=np.int64)
    if a.ndim != len(shape) or any(n != -1 and n != m for n, m in zip(shape, a.shape)):
        raise MessageError(f"{name}: array of shape {a.shape}, expected {shape}")
    if a.dtype.kind not in "iu":
        raise MessageError(f"{name}: not an array of integers")
    if not (a.min() >= low and a.max() <= high):
        raise MessageError(f"{name}: an integer outside [{low}, {high}]")
    return a.astype(np.int64, copy=False)


def counts(d: dict, name: str) -> dict[str, int]:
    """A drop-count map {key expression: count} (every status and round record carries its sender's)."""
    out = {}
    for k, v in items(d, name, MAX_COUNT_KEYS, dict).items():
        if not isinstance(k, str) or len(k) > 128:
            raise MessageError(f"{name}: a key that is not a short string")
        out[k] = integer({k: v}, k, ID_RANGE)
    return out


MAX_COUNT_KEYS = 64


# --- JSON Schema pieces (the recorder writes them beside every message) ---------------------------------------

NUM, INT, STR, BOOL = {"type": "number"}, {"type": "integer"}, {"type": "string"}, {"type": "boolean"}


def int_in(bounds: tuple[int, int]) -> dict:
    return {"type": "integer", "minimum": bounds[0], "maximum": bounds[1]}


def num_in(bounds: tuple[float, float]) -> dict:
    return {"type": "number", "minimum": bounds[0], "maximum": bounds[1]}


def obj(props: dict, description: str = "", title: str | None = None) -> dict:
    out = {"type": "object", "description": description, "properties": props, "required": sorted(props)}
    return out if title is None else {"title": title, **out}


def array(item: dict, n: int | None = None, max_items: int | None = None) -> dict:
    out = {"type": "array", "items": item}
    if n is not None:
        out["minItems"] = out["maxItems"] = n
    elif max_items is not None:
        out["maxItems"] = max_items
    return out


def counts_schema(description: str) -> dict:
    """JSON Schema of a drop-count map {key expression: count}."""
    return {"type": "object", "description": description, "additionalProperties": int_in(ID_RANGE)}


# --- messages that came too early -----------------------------------------------------------------------------

WAIT = "wait"  # what a taker returns for a message that may become valid once something else arrives


class Waiting:
    """Messages that came before what vouches for them: Zenoh orders neither a liveliness token's declaration
    nor two messages from two senders, so a hello can come before its agent's token, an op before the world
    state of its round, a world state before its world's token. Such a message waits here, is given to the
    taker again whenever something arrives that may vouch for it (`retry`), and after `patience` seconds is
    dropped (`expired`: the caller counts it). Pure: the caller gives the time."""

    def __init__(self, patience: float = 1.0, room: int = 256) -> None:
        self.patience, self.room = patience, room
        self._items: list[tuple[float, object]] = []

    def __len__(self) -> int:
        return len(self._items)

    def hold(self, item, now: float) -> list:
        """Keep `item`; returns the oldest items pushed out when there is no room (to drop)."""
        self._items.append((now, item))
        out = []
        while len(self._items) > self.room:
            out.append(self._items.pop(0)[1])
        return out

    def retry(self, take: Callable[[object], object], now: float) -> list:
        """`take(item)` for every waiting item, which keeps waiting if that returns WAIT; returns the items
        that waited longer than `patience` (not retried: to drop)."""
        items, self._items = self._items, []
        expired = []
        for since, item in items:
            if now - since > self.patience:
                expired.append(item)
            elif take(item) == WAIT:
                self._items.append((since, item))
        return expired

    def next_expiry(self) -> float | None:
        """When the oldest item has waited `patience` (the caller's clock), or None if nothing waits."""
        return self._items[0][0] + self.patience if self._items else None

    def expired(self, now: float) -> list:
        """The items that waited longer than `patience`, removed (to drop)."""
        old = [item for since, item in self._items if now - since > self.patience]
        self._items = [(since, item) for since, item in self._items if now - since <= self.patience]
        return old
