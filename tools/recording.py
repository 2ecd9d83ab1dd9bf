"""MCAP recordings of a swarm that a person can open (Foxglove, Lichtblick) and a program can replay.

Every Zenoh message under the recorded keys becomes one MCAP message on a channel named by its key, encoded
as JSON with the JSON Schema of its producer (`json_schema()` beside each message type), so every field can be
plotted. A payload that is not the message its key should carry is kept, base64, on `_raw/<key>`; liveliness
changes are on `<prefix>/alive`. `/scene` (`foxglove.SceneUpdate`) draws each world state in the 3D panel.
The file is written unchunked and flushed every `FLUSH_EVERY` s, so after a SIGKILL everything flushed is
still readable (`read_messages` copes; `hunt record --recover` writes a complete copy).
"""

from __future__ import annotations

import base64
import json
import math
import time
from dataclasses import dataclass
from typing import Iterator

import msgpack

from agent.messages import CLAIM_SCHEMA, HELLO_SCHEMA, STATUS_SCHEMA, SCHEMA as SETPOINT_SCHEMA, ClaimOp, Hello, Setpoint, Status
from coordinator.messages import ROUND_SCHEMA, RoundRecord
from world.messages import POSES_SCHEMA, SCHEMA as WORLD_SCHEMA, SUMMARY_SCHEMA, Poses, WorldState

FLUSH_EVERY = 0.2  # s
SCENE_TOPIC = "/scene"
SCENE_SCHEMA = "foxglove.SceneUpdate"
RAW_SCHEMA = "hunt.raw/1"
ALIVE_SCHEMA = "hunt.liveliness/1"

_SCHEMAS = {
    WORLD_SCHEMA: WorldState.json_schema,
    SETPOINT_SCHEMA: Setpoint.json_schema,
    CLAIM_SCHEMA: ClaimOp.json_schema,
    STATUS_SCHEMA: Status.json_schema,
    HELLO_SCHEMA: Hello.json_schema,
    ROUND_SCHEMA: RoundRecord.json_schema,
    POSES_SCHEMA: Poses.json_schema,
    SUMMARY_SCHEMA: lambda: {"title": SUMMARY_SCHEMA, "type": "object", "description": "An episode's summary (docs/protocol.md)",
                             "properties": {"schema": {"const": SUMMARY_SCHEMA}, "captured": {"type": "boolean"}}, "required": ["schema"]},
    RAW_SCHEMA: lambda: {"title": RAW_SCHEMA, "type": "object", "description": "A payload that was not the key's message",
                         "properties": {"key": {"type": "string"}, "reason": {"type": "string"}, "base64": {"type": "string"}},
                         "required": ["key", "reason", "base64"]},
    ALIVE_SCHEMA: lambda: {"title": ALIVE_SCHEMA, "type": "object", "description": "A liveliness token appeared or went",
                           "properties": {"key": {"type": "string"}, "alive": {"type": "boolean"}}, "required": ["key", "alive"]},
}


def expected_schema(key: str) -> str | None:
    """The message a key carries (docs/protocol.md); None for keys this project does not define."""
    parts = key.split("/")
    if len(parts) >= 2:
        found = {("world", "state"): WORLD_SCHEMA, ("world", "summary"): SUMMARY_SCHEMA, ("world", "poses"): POSES_SCHEMA,
                 ("coordinator", "round"): ROUND_SCHEMA}.get((parts[-2], parts[-1]))
        if found:
            return found
    if len(parts) >= 3 and parts[-3] == "agent":
        return {"setpoint": SETPOINT_SCHEMA, "claim": CLAIM_SCHEMA, "status": STATUS_SCHEMA, "hello": HELLO_SCHEMA}.get(parts[-1])
    return None


def json_schema(name: str) -> dict:
    return scene_schema() if name == SCENE_SCHEMA else _SCHEMAS[name]()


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


# --- the 3D scene -------------------------------------------------------------------------------------------

def _v3(x: float, y: float, z: float) -> dict:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _pose(x: float, y: float, z: float) -> dict:
    return {"position": _v3(x, y, z), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def _color(r: float, g: float, b: float, a: float = 1.0) -> dict:
    return {"r": r, "g": g, "b": b, "a": a}


def _entity(entity_id: str, stamp: dict, **primitives) -> dict:
    e = {"timestamp": stamp, "frame_id": "world", "id": entity_id, "lifetime": {"sec": 0, "nsec": 0},
         "frame_locked": False, "metadata": []}
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        e[kind] = primitives.get(kind, [])
    return e


def _line(points, color: dict, thickness: float = 0.03, loop: bool = False) -> dict:
    return {"type": 1 if loop else 0, "pose": _pose(0, 0, 0), "thickness": thickness, "scale_invariant": False,
            "points": [_v3(x, y, z) for x, y, z in points], "color": color, "colors": [], "indices": []}


def scene_update(world: dict, statuses: dict[int, dict], height: float = 1.0) -> dict:
    """A `foxglove.SceneUpdate` of one world state (as its dict) and the agents' latest statuses."""
    t = float(world["time"])
    stamp = {"sec": int(t), "nsec": int(round((t - int(t)) * 1e9)) % 1_000_000_000}
    w, h = world["arena"]
    arena = _entity("arena", stamp, lines=[_line([(0, 0, 0), (w, 0, 0), (w, h, 0), (0, h, 0)], _color(0.6, 0.6, 0.6), 0.05, loop=True)])
    tx, ty = world["target"]["position"]
    r = world["ring"]["radius"]
    ring = [(tx + r * math.cos(a), ty + r * math.sin(a), height) for a in (2 * math.pi * k / 48 for k in range(48))]
    target = _entity("target", stamp, spheres=[{"pose": _pose(tx, ty, height), "size": _v3(0.3, 0.3, 0.3), "color": _color(0.9, 0.1, 0.1)}],
                     lines=[_line(ring, _color(0.9, 0.1, 0.1, 0.5), 0.02, loop=True)])
    obs = world["obstacles"]
    cylinders = [{"pose": _pose(x, y, height / 2), "size": _v3(2 * rad, 2 * rad, height), "bottom_scale": 1.0, "top_scale": 1.0,
                  "color": _color(0.4, 0.4, 0.45, 0.8)} for (x, y), rad in zip(obs["position"], obs["radius"])]
    obstacles = _entity("obstacles", stamp, cylinders=cylinders)
    ags = world["agents"]
    spheres = [{"pose": _pose(s[0], s[1], height), "size": _v3(2 * rad, 2 * rad, 2 * rad), "color": _color(0.1, 0.4, 0.9)}
               for s, rad in zip(ags["state"], ags["radius"])]
    paths = [_line([(x, y, height) for x, y in st["path"]], _color(0.1, 0.7, 0.3) if st["mode"] == "plan" else _color(0.5, 0.6, 0.9, 0.6))
             for a, st in sorted(statuses.items()) if a in ags["id"] and len(st["path"]) > 1]
    agents = _entity("agents", stamp, spheres=spheres, lines=paths)
    return {"deletions": [], "entities": [arena, target, obstacles, agents]}


def scene_schema() -> dict:
    """The part of Foxglove's `foxglove.SceneUpdate` schema that `scene_update` fills (field names as Foxglove's)."""
    num = {"type": "number"}
    v3 = {"type": "object", "properties": {"x": num, "y": num, "z": num}, "required": ["x", "y", "z"]}
    quat = {"type": "object", "properties": {k: num for k in "xyzw"}, "required": list("xyzw")}
    pose = {"type": "object", "properties": {"position": v3, "orientation": quat}, "required": ["position", "orientation"]}
    color = {"type": "object", "properties": {k: num for k in "rgba"}, "required": list("rgba")}
    stamp = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}, "required": ["sec", "nsec"]}
    sphere = {"type": "object", "properties": {"pose": pose, "size": v3, "color": color}, "required": ["pose", "size", "color"]}
    cylinder = {"type": "object", "properties": {"pose": pose, "size": v3, "bottom_scale": num, "top_scale": num, "color": color},
                "required": ["pose", "size", "bottom_scale", "top_scale", "color"]}
    line = {"type": "object", "properties": {
        "type": {"type": "integer"}, "pose": pose, "thickness": num, "scale_invariant": {"type": "boolean"},
        "points": {"type": "array", "items": v3}, "color": color, "colors": {"type": "array", "items": color},
        "indices": {"type": "array", "items": {"type": "integer"}}}, "required": ["type", "pose", "thickness", "points", "color"]}
    anything = {"type": "array"}
    entity = {"type": "object", "properties": {
        "timestamp": stamp, "frame_id": {"type": "string"}, "id": {"type": "string"}, "lifetime": stamp,
        "frame_locked": {"type": "boolean"}, "metadata": anything, "arrows": anything, "cubes": anything,
        "spheres": {"type": "array", "items": sphere}, "cylinders": {"type": "array", "items": cylinder},
        "lines": {"type": "array", "items": line}, "triangles": anything, "texts": anything, "models": anything},
        "required": ["timestamp", "frame_id", "id"]}
    return {"title": "foxglove.SceneUpdate", "description": "An update to the entities displayed in a 3D scene",
            "type": "object", "properties": {"deletions": anything, "entities": {"type": "array", "items": entity}}}


# --- writing ------------------------------------------------------------------------------------------------

class McapLog:
    """A writer with one channel per topic, registered on first use."""

    def __init__(self, stream, chunked: bool = False) -> None:
        from mcap.writer import CompressionType, Writer

        self.stream = stream
        self.writer = Writer(stream, use_chunking=chunked, compression=CompressionType.ZSTD if chunked else CompressionType.NONE)
        self.writer.start(profile="", library="hunt")
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.count = 0

    def write(self, topic: str, schema: str, message: dict, log_time: int, publish_time: int | None = None) -> None:
        cid = self.channels.get(topic)
        if cid is None:
            sid = self.schemas.get(schema)
            if sid is None:
                sid = self.writer.register_schema(schema, "jsonschema", json.dumps(json_schema(schema)).encode())
                self.schemas[schema] = sid
            cid = self.writer.register_channel(topic, "json", sid)
            self.channels[topic] = cid
        data = json.dumps(message, separators=(",", ":")).encode()
        self.writer.add_message(cid, log_time, data, log_time if publish_time is None else publish_time)
        self.count += 1

    def metadata(self, name: str, values: dict) -> None:
        self.writer.add_metadata(name, {k: str(v) for k, v in values.items()})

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


def read_messages(path: str) -> Iterator[Recorded]:
    """Every message in log-time order; a file cut short (a killed recorder) is read up to where it ends."""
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
                pass  # the last record was cut off
            items.sort(key=lambda it: it[2].log_time)
    for schema, channel, message in items:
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
        log = McapLog(out, chunked=True)
        for name, values in meta.items():
            log.metadata(name, values)
        for r in read_messages(src):
            log.write(r.topic, r.schema, r.message, r.log_time, r.publish_time)
        log.finish()
        return log.count


def now_ns() -> int:
    return time.time_ns()
