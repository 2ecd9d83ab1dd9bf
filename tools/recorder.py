"""`hunt record --out FILE.mcap`: a process that writes every message it sees under `--key` (default
`<prefix>/**`) to MCAP (tools/recording.py), and the liveliness changes, and with each world state what
tools/scene.py derives (`/scene`, `/agents`, `/reservations`).

Zenoh callbacks only queue; one thread writes, and closes a chunk every `FLUSH_EVERY` s. SIGINT / SIGTERM: stop subscribing, write what is
queued, finish the file (summary and index), print how many messages came in and went out.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import sys
import threading
import time

from tools import recording
from tools.scene import Observer
from tools.net import Keys, Shell, Stopper, open_session

log = logging.getLogger("hunt")


def check_writable(path: str) -> str | None:
    """None if `path` can be created; else why not (one line)."""
    folder = os.path.dirname(os.path.abspath(path)) or "."
    if os.path.isdir(path):
        return f"{path} is a directory"
    if not os.path.isdir(folder):
        return f"folder {folder} does not exist"
    if not os.access(folder, os.W_OK) or (os.path.exists(path) and not os.access(path, os.W_OK)):
        return f"{path} is not writable"
    return None


def version() -> str:
    try:
        from importlib.metadata import version as v

        return v("hunt")
    except Exception:
        return "unknown"


class Recorder(Shell):
    def __init__(self, session, keys: Keys, key_expr: str, stream, metadata: dict) -> None:
        self.session, self.keys = session, keys
        self.log = recording.McapLog(stream)
        self.log.metadata("hunt", metadata)
        self.log.flush()
        self.observer = Observer()
        self.inbox: queue.Queue = queue.Queue()
        self.received = 0
        self._lock = threading.Lock()
        self._entities = [
            session.declare_subscriber(key_expr, self._on_sample),
            session.liveliness().declare_subscriber(f"{keys.prefix}/alive/**", self._on_alive, history=True),
        ]
        self._entities.insert(0, session.liveliness().declare_token(keys.alive_recorder))  # last: subscribed
        self.written: int | None = None

    def _on_sample(self, sample) -> None:
        recv = recording.now_ns()
        stamp = None
        ts = sample.timestamp
        if ts is not None:
            try:
                stamp = int(ts.get_time().timestamp() * 1e9)
            except Exception:
                stamp = None
        with self._lock:
            self.received += 1
        self.inbox.put(("sample", str(sample.key_expr), sample.payload.to_bytes(), recv, stamp))

    def _on_alive(self, sample) -> None:
        self.inbox.put(("alive", str(sample.key_expr), not str(sample.kind).endswith("DELETE"), recording.now_ns(), None))

    def write_pending(self, until: float | None = None) -> None:
        """Write what is queued, waiting for more until `until` (monotonic s); None: only what is queued now."""
        while True:
            wait = 0.0 if until is None else min(0.05, until - time.monotonic())
            if wait < 0:
                return
            try:
                kind, key, data, recv, stamp = self.inbox.get(timeout=wait) if wait > 0 else self.inbox.get_nowait()
            except queue.Empty:
                if until is None:
                    return
                continue
            if kind == "alive":
                self.log.write(f"{self.keys.prefix}/alive", recording.ALIVE_SCHEMA, {"key": key, "alive": data}, recv)
                continue
            topic, schema, message = recording.classify(key, data)
            self.log.write(topic, schema, message, recv, stamp)
            for derived_topic, derived_schema, derived in self.observer.feed(schema, message, recv):
                self.log.write(derived_topic, derived_schema, derived, recv, stamp)

    def run(self, stopper: Stopper) -> None:
        """Close a chunk every FLUSH_EVERY s however busy or quiet the swarm is."""
        while not stopper.stopped:
            self.write_pending(until=time.monotonic() + recording.FLUSH_EVERY)
            self.log.flush()

    def close(self) -> None:
        """Stop subscribing, write what is queued, finish the file (once)."""
        if self.written is not None:
            return
        super().close()
        self.write_pending()
        self.log.metadata("hunt.counts", {"received": self.received, "written": self.log.count})
        self.log.finish()
        self.written = self.log.count


def run(args) -> int:
    if args.recover:
        problem = check_writable(args.out)
        if problem:
            print(f"hunt record: error: {problem}", file=sys.stderr)
            return 2
        if not os.path.isfile(args.recover):
            print(f"hunt record: error: no such recording {args.recover}", file=sys.stderr)
            return 2
        n = recording.recover(args.recover, args.out)
        print(f"recovered {n} messages from {args.recover} into {args.out}")
        return 0
    problem = check_writable(args.out)
    if problem:
        print(f"hunt record: error: {problem}", file=sys.stderr)
        return 2
    metadata = {"command": " ".join(sys.argv), "version": version(), "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    if args.metadata:
        try:
            with open(args.metadata) as f:
                metadata.update(json.load(f))
        except (OSError, ValueError) as exc:
            print(f"hunt record: error: cannot read --metadata {args.metadata}: {exc}", file=sys.stderr)
            return 2
    stopper = Stopper()
    keys = Keys(args.prefix)
    with open_session(args) as session, open(args.out, "wb") as stream, \
            Recorder(session, keys, args.key or keys.everything, stream, metadata) as rec:
        rec.run(stopper)
    print(f"recorded {rec.received} messages ({rec.written} records with scenes and liveliness) to {args.out}", flush=True)
    return 0
