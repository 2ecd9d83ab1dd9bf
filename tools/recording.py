"""MCAP recordings of a swarm that a person can open (Foxglove, Lichtblick) and a program can replay, and the
registry of what every key carries, which the live view (tools/view.py) shares.

Every Zenoh message under the recorded keys becomes one MCAP message on a channel named by its key, encoded
as JSON with the JSON Schema of its producer (`json_schema()` beside each message type), so every field can be
plotted. A payload that is not the message its key should carry is kept, base64, on `_raw/<key>`; liveliness
changes are on `<prefix>/alive`. The derived topics of tools/scene.py ride along: `/scene` (Foxglove's typed
`foxglove.SceneUpdate`, protobuf), `/agents`, `/reservations`.
The file is chunked, indexed and zstd-compressed (Foxglove opens it without reading it whole); the recorder
closes a chunk every `FLUSH_EVERY` s, so after a SIGKILL everything up to the last flush is still readable
(`read_messages` copes; `hunt record --recover` writes a complete, indexed copy).
"""

from __future__ import annotations

import base64
import json
import time
from dataclasses import dataclass
from typing import Iterator

import msgpack

from agent.messages import CLAIM_SCHEMA, STATUS_SCHEMA, SCHEMA as SETPOINT_SCHEMA, ClaimOp, Setpoint, Status
from tools.scene import AGENTS_SCHEMA, RESERVATIONS_SCHEMA, SCENE_SCHEMA, SCENE_TOPIC, agents_schema, reservations_schema
from world.messages import SCHEMA as WORLD_SCHEMA, WorldState
from world.process import POSES_SCHEMA, SUMMARY_SCHEMA

FLUSH_EVERY = 0.5  # s: how much a killed recorder can lose (plus what was still on its way)
RAW_SCHEMA = "hunt.raw/1"
ALIVE_SCHEMA = "hunt.liveliness/1"

# Every key of a swarm (docs/protocol.md) under its prefix, `*` one chunk, and the schema it carries. A new key
# is one line here: the recorder records it with its schema and the live view shows it as a channel.
KEYS = (
    ("world/state", WORLD_SCHEMA),
    ("world/summary", SUMMARY_SCHEMA),
    ("world/poses", POSES_SCHEMA),
    ("agent/*/setpoint", SETPOINT_SCHEMA),
    ("agent/*/claim", CLAIM_SCHEMA),
    ("agent/*/status", STATUS_SCHEMA),
)

_SCHEMAS = {
    WORLD_SCHEMA: WorldState.json_schema,
    SETPOINT_SCHEMA: Setpoint.json_schema,
    CLAIM_SCHEMA: ClaimOp.json_schema,
    STATUS_SCHEMA: Status.json_schema,
    SUMMARY_SCHEMA: lambda: {"title": SUMMARY_SCHEMA, "type": "object", "description": "An episode's summary (docs/protocol.md)",
                             "properties": {"schema": {"const": SUMMARY_SCHEMA}, "captured": {"type": "boolean"}}, "required": ["schema"]},
    POSES_SCHEMA: lambda: {"title": POSES_SCHEMA, "type": "object", "description": "Motion-capture poses for the radio's extpos",
                           "properties": {"schema": {"const": POSES_SCHEMA}, "tick": {"type": "integer"},
                                          "bodies": {"type": "object", "additionalProperties": {"type": "array", "items": {"type": "number"}}}},
                           "required": ["schema", "tick", "bodies"]},
    RAW_SCHEMA: lambda: {"title": RAW_SCHEMA, "type": "object", "description": "A payload that was not the key's message",
                         "properties": {"key": {"type": "string"}, "reason": {"type": "string"}, "base64": {"type": "string"}},
                         "required": ["key", "reason", "base64"]},
    ALIVE_SCHEMA: lambda: {"title": ALIVE_SCHEMA, "type": "object", "description": "A liveliness token appeared or went",
                           "properties": {"key": {"type": "string"}, "alive": {"type": "boolean"}}, "required": ["key", "alive"]},
    AGENTS_SCHEMA: agents_schema,
    RESERVATIONS_SCHEMA: reservations_schema,
}


def _matches(key: str, pattern: str) -> bool:
    want, parts = pattern.split("/"), key.split("/")
    tail = parts[len(parts) - len(want):]
    return len(parts) > len(want) and all(w in ("*", p) for w, p in zip(want, tail))


def expected_schema(key: str) -> str | None:
    """The message a key carries (docs/protocol.md); None for keys this project does not define."""
    for pattern, schema in KEYS:
        if _matches(key, pattern):
            return schema
    return None


def json_schema(name: str) -> dict:
    return _SCHEMAS[name]()


@dataclass(frozen=True)
class Encoding:
    schema_encoding: str
    schema_data: bytes
    message_encoding: str


_ENCODINGS: dict[str, Encoding] = {}


def encoding(name: str) -> Encoding:
    """How a schema's messages are stored: JSON with a JSON Schema, or for the scene Foxglove's protobuf."""
    e = _ENCODINGS.get(name)
    if e is None:
        if name == SCENE_SCHEMA:
            from foxglove.messages import SceneUpdate

            s = SceneUpdate.get_schema()
            e = Encoding(s.encoding, bytes(s.data), "protobuf")
        else:
            e = Encoding("jsonschema", json.dumps(json_schema(name)).encode(), "json")
        _ENCODINGS[name] = e
    return e


def encode(message) -> bytes:
    """A dict as compact JSON; a typed foxglove message as its protobuf bytes."""
    if isinstance(message, dict):
        return json.dumps(message, separators=(",", ":")).encode()
    return message.encode()


def classify(key: str, payload: bytes) -> tuple[str, str, dict]:
    """(topic, schema name, JSON-able message) for one Zenoh sample."""
    want = expected_schema(key)
    try:
        d = msgpack.unpackb(payload, raw=False)
        reason = None if isinstance(d, dict) and want is not None and d.get("schema") == want else "not the key's message"
    except Exception as exc:
        reason = f"not msgpack ({type(exc).__name__})"
    if reason is None:
        try:
            json.dumps(d, allow_nan=False)
            return key, want, d
        except (TypeError, ValueError):
            reason = "not representable as JSON"
    return f"_raw/{key}", RAW_SCHEMA, {"key": key, "reason": reason, "base64": base64.b64encode(payload).decode()}


# --- writing ------------------------------------------------------------------------------------------------

class McapLog:
    """A chunked, indexed, zstd-compressed MCAP writer with one channel per topic, registered on first use.
    `flush()` closes the open chunk and hands it to the OS: a killed writer keeps everything flushed."""

    def __init__(self, stream) -> None:
        from mcap.writer import CompressionType, Writer

        self.stream = stream
        self.writer = Writer(stream, compression=CompressionType.ZSTD)
        self.writer.start(profile="", library="hunt")
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.count = 0

    def write(self, topic: str, schema: str, message, log_time: int, publish_time: int | None = None) -> None:
        self.write_data(topic, schema, encoding(schema), encode(message), log_time, publish_time)

    def write_data(self, topic: str, schema: str, enc: Encoding, data: bytes, log_time: int, publish_time: int | None = None) -> None:
        cid = self.channels.get(topic)
        if cid is None:
            sid = self.schemas.get(schema)
            if sid is None:
                sid = self.schemas[schema] = self.writer.register_schema(schema, enc.schema_encoding, enc.schema_data)
            cid = self.channels[topic] = self.writer.register_channel(topic, enc.message_encoding, sid)
        self.writer.add_message(cid, log_time, data, log_time if publish_time is None else publish_time)
        self.count += 1

    def metadata(self, name: str, values: dict) -> None:
        self.writer.add_metadata(name, {k: str(v) for k, v in values.items()})

    def flush(self) -> None:
        self.writer.flush()

    def finish(self) -> None:
        self.writer.finish()
        self.stream.flush()


@dataclass
class Recorded:
    topic: str
    schema: str
    log_time: int  # ns
    publish_time: int  # ns
    message: dict


def read_records(path: str) -> Iterator[tuple]:
    """(schema, channel, message) records of the `mcap` reader in log-time order; a file cut short (a killed
    recorder) is read up to where it ends."""
    from mcap.reader import NonSeekingReader, make_reader

    with open(path, "rb") as f:
        try:
            reader = make_reader(f)
            reader.get_summary()
            items = list(reader.iter_messages(log_time_order=True))
        except Exception:
            f.seek(0)
            items = []
            try:
                for item in NonSeekingReader(f).iter_messages(log_time_order=False):
                    items.append(item)
            except Exception:
                pass  # the last chunk was cut off
            items.sort(key=lambda it: it[2].log_time)
    yield from items


def read_messages(path: str) -> Iterator[Recorded]:
    """Every JSON message (all but the scene) in log-time order, also of a file cut short."""
    for schema, channel, message in read_records(path):
        if channel.message_encoding != "json":
            continue
        try:
            yield Recorded(channel.topic, schema.name if schema else "", message.log_time, message.publish_time,
                           json.loads(message.data))
        except ValueError:
            continue


def read_metadata(path: str) -> dict[str, dict]:
    """Every metadata record, read front to back, so a file cut short keeps the ones written before the cut."""
    from mcap.records import Metadata
    from mcap.stream_reader import StreamReader

    out = {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Metadata):
                    out[record.name] = dict(record.metadata)
        except Exception:
            pass  # the last record was cut off
    return out


def recover(src: str, dst: str) -> int:
    """Copy every readable message (and the metadata) of a possibly cut-off recording into a complete file."""
    meta = read_metadata(src)
    with open(dst, "wb") as out:
        log = McapLog(out)
        for name, values in meta.items():
            log.metadata(name, values)
        for schema, channel, m in read_records(src):
            enc = Encoding(schema.encoding, bytes(schema.data), channel.message_encoding) if schema else encoding(RAW_SCHEMA)
            log.write_data(channel.topic, schema.name if schema else RAW_SCHEMA, enc, m.data, m.log_time, m.publish_time)
        log.finish()
        return log.count


def now_ns() -> int:
    return time.time_ns()
