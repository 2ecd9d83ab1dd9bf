"""`hunt view`: watch a running swarm live in Foxglove (or Lichtblick): "Open connection", Foxglove WebSocket,
`ws://127.0.0.1:8765`. The server is Foxglove's own SDK (foxglove-sdk); this process is a Zenoh client like
the recorder, so any swarm it can reach (a `hunt sim`, a real flight) can be watched, and the swarm does no
extra work for it: its world publishes as before and the router fans out one more copy.

Channels are the recording's (tools/recording.py, one registry): every key of the swarm on its own channel
with its producer's JSON Schema (those of `recording.KEYS` are advertised as soon as the key or an agent
that has it appears), the liveliness changes, and what tools/scene.py derives with each world state (`/scene`,
`/agents`, `/reservations`), so docs/foxglove-layout.json serves a live hunt and a recording alike. A derived
topic is only computed while a client subscribes to it.

Zenoh callbacks only queue; one thread logs to the server. SIGINT / SIGTERM: stop subscribing, stop the server.
"""

from __future__ import annotations

import logging
import queue
import threading

from tools import recording
from tools.net import Keys, Shell, Stopper
from tools.scene import AGENTS_TOPIC, RESERVATIONS_TOPIC, SCENE_TOPIC, Observer

log = logging.getLogger("hunt")
DEFAULT_ADDRESS = "127.0.0.1:8765"
DERIVED = {SCENE_TOPIC: recording.SCENE_SCHEMA, AGENTS_TOPIC: "hunt.agents/1", RESERVATIONS_TOPIC: "hunt.reservations/1"}


class ViewError(ValueError):
    """A Foxglove address that cannot be served; one line for the user."""


def parse_address(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise ViewError(f"--foxglove: expected HOST:PORT, e.g. {DEFAULT_ADDRESS}, got {text!r}")
    try:
        number = int(port)
    except ValueError:
        number = -1
    if not 0 <= number <= 65535:
        raise ViewError(f"--foxglove: port must be 0..65535, got {port!r}")
    return host.strip("[]"), number


class Subscriptions:
    """A `foxglove.websocket.ServerListener`: which topics some client subscribes to now."""

    def __init__(self) -> None:
        self._count: dict[str, int] = {}
        self._lock = threading.Lock()
        self.changed = threading.Condition(self._lock)

    def on_subscribe(self, client, channel) -> None:
        with self._lock:
            self._count[channel.topic] = self._count.get(channel.topic, 0) + 1
            self.changed.notify_all()

    def on_unsubscribe(self, client, channel) -> None:
        with self._lock:
            n = self._count.get(channel.topic, 0) - 1
            if n > 0:
                self._count[channel.topic] = n
            else:
                self._count.pop(channel.topic, None)
            self.changed.notify_all()

    def topics(self) -> set[str]:
        with self._lock:
            return set(self._count)


class View(Shell):
    def __init__(self, session, keys: Keys, host: str, port: int, key_expr: str | None = None) -> None:
        import foxglove

        self.session, self.keys = session, keys
        self.context = foxglove.Context()
        self.subscriptions = Subscriptions()
        try:
            self.server = foxglove.start_server(name=f"hunt ({keys.prefix})", host=host, port=port, context=self.context,
                                                server_listener=self.subscriptions)
        except RuntimeError as exc:
            raise ViewError(f"--foxglove: cannot serve on {host}:{port}: {str(exc).split(': ')[-1]}") from None
        self.port = self.server.port
        self.observer = Observer()
        self.channels: dict[str, object] = {}
        self.inbox: queue.Queue = queue.Queue()
        self.logged = 0
        for topic, schema in DERIVED.items():
            self.channel(topic, schema)
        self.channel(f"{keys.prefix}/alive", recording.ALIVE_SCHEMA)
        for pattern, schema in recording.KEYS:
            if "*" not in pattern:
                self.channel(f"{keys.prefix}/{pattern}", schema)
        self._entities = [
            session.declare_subscriber(key_expr or keys.everything, self._on_sample),
            session.liveliness().declare_subscriber(f"{keys.prefix}/alive/**", self._on_alive, history=True),
        ]
        self._entities.insert(0, session.liveliness().declare_token(keys.alive_viewer))  # last: subscribed

    def _on_sample(self, sample) -> None:
        self.inbox.put(("sample", str(sample.key_expr), sample.payload.to_bytes(), recording.now_ns()))

    def _on_alive(self, sample) -> None:
        self.inbox.put(("alive", str(sample.key_expr), not str(sample.kind).endswith("DELETE"), recording.now_ns()))

    def channel(self, topic: str, schema: str):
        ch = self.channels.get(topic)
        if ch is None:
            import foxglove

            if schema == recording.SCENE_SCHEMA:
                from foxglove.channels import SceneUpdateChannel

                ch = SceneUpdateChannel(topic, context=self.context)
            else:
                enc = recording.encoding(schema)
                ch = foxglove.Channel(topic, schema=foxglove.Schema(name=schema, encoding=enc.schema_encoding, data=enc.schema_data),
                                      message_encoding=enc.message_encoding, context=self.context)
            self.channels[topic] = ch
        return ch

    def publish(self, topic: str, schema: str, message, log_time: int) -> None:
        ch = self.channel(topic, schema)
        ch.log(message if schema == recording.SCENE_SCHEMA else recording.encode(message), log_time=log_time)
        self.logged += 1

    def handle(self, kind: str, key: str, data, recv: int) -> None:
        if kind == "alive":
            self.publish(f"{self.keys.prefix}/alive", recording.ALIVE_SCHEMA, {"key": key, "alive": data}, recv)
            return
        topic, schema, message = recording.classify(key, data)
        self.publish(topic, schema, message, recv)
        if schema == recording.WORLD_SCHEMA:
            self._agent_channels(message)
        wanted = self.subscriptions.topics() & DERIVED.keys()
        for derived_topic, derived_schema, derived in self.observer.feed(schema, message, recv, wanted):
            self.publish(derived_topic, derived_schema, derived, recv)

    def _agent_channels(self, world: dict) -> None:
        """Every agent's keys are channels from the first world state it is in (before it has sent anything)."""
        for agent in world["agents"]["id"]:
            for pattern, schema in recording.KEYS:
                if "*" in pattern:
                    self.channel(f"{self.keys.prefix}/{pattern.replace('*', str(agent))}", schema)

    def run(self, stopper: Stopper) -> None:
        while not stopper.stopped:
            try:
                item = self.inbox.get(timeout=0.05)
            except queue.Empty:
                continue
            try:
                self.handle(*item)
            except Exception as exc:  # one odd message must not stop the view
                log.warning("could not show a message on %s: %s", item[1], exc)

    def close(self) -> None:
        super().close()
        self.server.stop()


def run(args) -> int:
    import sys

    from tools.net import open_session

    try:
        host, port = parse_address(args.foxglove)
    except ViewError as exc:
        print(f"hunt view: error: {exc}", file=sys.stderr)
        return 2
    stopper = Stopper()
    with open_session(args) as session:
        try:
            view = View(session, Keys(args.prefix), host, port, args.key)
        except ViewError as exc:
            print(f"hunt view: error: {exc}", file=sys.stderr)
            return 2
        with view:
            print(f"hunt view: Foxglove WebSocket on ws://{host}:{view.port} (Foxglove: Open connection); Ctrl-C stops", flush=True)
            view.run(stopper)
    print(f"hunt view: showed {view.logged} messages", flush=True)
    return 0
