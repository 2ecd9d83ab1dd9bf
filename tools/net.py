"""Zenoh sessions from the common flags (the zenoh-python examples' `--mode --connect --listen --config
--no-multicast-scouting`, plus `--prefix`), the key names, and clean shutdown on SIGINT / SIGTERM."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import threading

LEASE_MS = 1000  # transport lease: a frozen process is noticed in about 0.8 s (../shared/notes/zenoh.md)
log = logging.getLogger("hunt")


class NetError(RuntimeError):
    """A Zenoh configuration or endpoint that cannot be used; one line for the user."""


def add_zenoh_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("zenoh")
    g.add_argument("--mode", choices=("peer", "client", "router"), default=None, help="zenoh session mode (default peer)")
    g.add_argument("-e", "--connect", action="append", default=[], metavar="ENDPOINT", help="endpoint to connect to, e.g. tcp/10.0.0.1:7447; repeatable")
    g.add_argument("-l", "--listen", action="append", default=[], metavar="ENDPOINT", help="endpoint to listen on; repeatable")
    g.add_argument("-c", "--config", metavar="FILE", help="zenoh JSON5 configuration file (flags override it)")
    g.add_argument("--no-multicast-scouting", action="store_true", help="do not discover peers by multicast")
    g.add_argument("--prefix", default="hunt", metavar="KEY", help="key prefix of this swarm (default hunt)")


def make_config(args, mode: str | None = None, listen: list[str] | None = None):
    import zenoh

    try:
        conf = zenoh.Config.from_file(args.config) if args.config else zenoh.Config()
        m = mode or args.mode
        if m:
            conf.insert_json5("mode", json.dumps(m))
        connect = list(args.connect)
        if connect:
            conf.insert_json5("connect/endpoints", json.dumps(connect))
        lst = list(args.listen) if listen is None else listen
        if lst:
            conf.insert_json5("listen/endpoints", json.dumps(lst))
        if args.no_multicast_scouting:
            conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("transport/link/tx/lease", str(LEASE_MS))
        conf.insert_json5("timestamping/enabled", "{router: true, peer: true, client: true}")
    except Exception as exc:  # zenoh raises ZError with a long message
        raise NetError(f"bad zenoh configuration: {_first_line(exc)}") from None
    return conf


def open_session(args, mode: str | None = None, listen: list[str] | None = None):
    import zenoh

    conf = make_config(args, mode, listen)
    try:
        return zenoh.open(conf)
    except Exception as exc:
        raise NetError(f"cannot open a zenoh session: {_first_line(exc)}") from None


def _first_line(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


class Keys:
    """Every key of a swarm (docs/protocol.md)."""

    def __init__(self, prefix: str = "hunt") -> None:
        p = prefix.strip("/")
        self.prefix = p
        self.world_state = f"{p}/world/state"
        self.world_summary = f"{p}/world/summary"
        self.world_poses = f"{p}/world/poses"
        self.setpoints = f"{p}/agent/*/setpoint"
        self.claims_ops = f"{p}/agent/*/claim"
        self.turn = f"{p}/coordinator/turn"
        self.claim = f"{p}/coordinator/claim"
        self.alive = f"{p}/alive/**"
        self.alive_agents = f"{p}/alive/agent/*"
        self.alive_world = f"{p}/alive/world"
        self.alive_coordinator = f"{p}/alive/coordinator"
        self.alive_recorder = f"{p}/alive/recorder"
        self.radio_status = f"{p}/radio/status"
        self.radio_stop = f"{p}/radio/stop"
        self.alive_viewer = f"{p}/alive/viewer"
        self.everything = f"{p}/**"

    def setpoint(self, agent_id: int) -> str:
        return f"{self.prefix}/agent/{agent_id}/setpoint"

    def status(self, agent_id: int) -> str:
        return f"{self.prefix}/agent/{agent_id}/status"

    def claim_op(self, agent_id: int) -> str:
        return f"{self.prefix}/agent/{agent_id}/claim"

    def alive_agent(self, agent_id: int) -> str:
        return f"{self.prefix}/alive/agent/{agent_id}"

    @staticmethod
    def last_int(key: str) -> int | None:
        """The agent id in `.../agent/<id>/...` or `.../alive/agent/<id>`; None if it is not a number."""
        parts = str(key).split("/")
        for i, part in enumerate(parts[:-1]):
            if part == "agent":
                try:
                    return int(parts[i + 1])
                except ValueError:
                    return None
        return None


class Shell:
    """What every Zenoh shell of the project shares: the entities it declared (subscribers, queryables,
    publishers, tokens) are undeclared on `close()`, which `with` calls; the session itself is the caller's
    (`with open_session(args) as session, Shell(session, ...) as shell:`)."""

    _entities: list

    def close(self) -> None:
        for e in self._entities:
            try:
                e.undeclare()
            except Exception:  # already gone with its session
                pass
        self._entities = []

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Stopper:
    """Set by SIGINT or SIGTERM: loops check it and leave, `finally` blocks close sessions and children."""

    def __init__(self) -> None:
        self.event = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)

    def _on_signal(self, signum, frame) -> None:
        self.event.set()

    @property
    def stopped(self) -> bool:
        return self.event.is_set()

    def wait(self, seconds: float) -> bool:
        return self.event.wait(seconds)


def setup_logging(role: str, verbose: bool = False) -> None:
    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING,
        format=f"hunt {role}: %(levelname)s: %(message)s",
    )


class DropCounter:
    """Garbled or foreign messages: dropped, counted, warned about (the first few per key, then every 100th)."""

    def __init__(self) -> None:
        self.count = 0
        self._lock = threading.Lock()

    def drop(self, key: str, reason: str) -> None:
        with self._lock:
            self.count += 1
            n = self.count
        if n <= 5 or n % 100 == 0:
            log.warning("dropped a message on %s (%s); %d dropped so far", key, reason, n)
