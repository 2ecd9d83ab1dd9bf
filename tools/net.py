"""Zenoh sessions from the common flags (the zenoh-python examples' `--mode --connect --listen --config
--no-multicast-scouting`, plus `--prefix`), the key names, and clean shutdown on SIGINT / SIGTERM."""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import re
import signal
import threading
import time

from world.wire import MessageError

LEASE_MS = 1000  # transport lease: a frozen process is noticed in about 0.8 s (../shared/notes/zenoh.md)
CONNECT_WAIT_S = 30.0  # a client keeps trying its --connect endpoints this long at start (a router started later)
CONNECT_RETRY_S = 0.5
_STOPPING = threading.Event()  # a Stopper's signal: a client still waiting for its router gives up
LAUNCHER_ENV = "HUNT_LAUNCHER_PID"  # set by a launcher for the children it owns: they stop when it is gone
LAUNCHER_POLL_S = 0.25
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
    g.add_argument("--connect-timeout", type=float, default=None, metavar="SECONDS",
                   help=f"a client keeps trying its --connect endpoints this long at start (default {CONNECT_WAIT_S:g}; "
                        "with --config: the file's connect/timeout_ms)")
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


def connect_wait(args) -> float | None:
    """Seconds a client keeps trying its endpoints at start: the flag, else CONNECT_WAIT_S unless a --config
    file is given (then its own connect/timeout_ms, or Zenoh's: fail at once)."""
    wait = getattr(args, "connect_timeout", None)
    if wait is None and not getattr(args, "config", None):
        wait = CONNECT_WAIT_S
    if wait is not None and not (wait >= 0 and math.isfinite(wait)):
        raise NetError(f"--connect-timeout must be a number of seconds >= 0, not {wait}")
    return wait


def open_session(args, mode: str | None = None, listen: list[str] | None = None):
    """A session from the flags. A client whose --connect endpoints do not answer yet tries again every
    CONNECT_RETRY_S for `connect_wait` seconds (SIGINT or SIGTERM end the wait: KeyboardInterrupt)."""
    import zenoh

    conf = make_config(args, mode, listen)
    wait = connect_wait(args)
    if (mode or args.mode) != "client" or not args.connect:
        wait = None
    deadline, told = time.monotonic() + (wait or 0.0), False
    while True:
        try:
            return zenoh.open(conf)
        except Exception as exc:
            left = deadline - time.monotonic()
            if left <= 0:
                tried = f" (tried for {wait:g} s)" if wait else ""
                raise NetError(f"cannot open a zenoh session: {_first_line(exc)}{tried}") from None
            if not told:
                log.info("no router at %s yet: trying for up to %g s", ", ".join(args.connect), wait)
                told = True
        if _STOPPING.wait(min(CONNECT_RETRY_S, left)):
            raise KeyboardInterrupt


def _first_line(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return re.sub(r"\s+at /\S+\.rs:\d+\.?$", "", text[0]) if text else type(exc).__name__


class Keys:
    """Every key of a swarm (docs/protocol.md). Liveliness tokens name their holder's incarnation (the world's is
    its episode), and an agent's its fingerprint too, so two holders of one name are two tokens, not one."""

    def __init__(self, prefix: str = "hunt") -> None:
        p = prefix.strip("/")
        self.prefix = p
        self.world_state = f"{p}/world/state"
        self.world_summary = f"{p}/world/summary"
        self.world_poses = f"{p}/world/poses"
        self.setpoints = f"{p}/agent/*/setpoint"
        self.claims_ops = f"{p}/agent/*/claim"
        self.statuses = f"{p}/agent/*/status"
        self.hellos = f"{p}/agent/*/hello"
        self.turns = f"{p}/coordinator/turn/*"
        self.claims = f"{p}/coordinator/claim/*"
        self.coordinator_round = f"{p}/coordinator/round"
        self.alive = f"{p}/alive/**"
        self.alive_agents = f"{p}/alive/agent/**"
        self.alive_worlds = f"{p}/alive/world/**"
        self.alive_coordinators = f"{p}/alive/coordinator/**"
        self.alive_recorder = f"{p}/alive/recorder"
        self.radio_status = f"{p}/radio/status"
        self.radio_stop = f"{p}/radio/stop"
        self.alive_radios = f"{p}/alive/radio/**"
        self.alive_viewer = f"{p}/alive/viewer"
        self.everything = f"{p}/**"

    def setpoint(self, agent_id: int) -> str:
        return f"{self.prefix}/agent/{agent_id}/setpoint"

    def status(self, agent_id: int) -> str:
        return f"{self.prefix}/agent/{agent_id}/status"

    def claim_op(self, agent_id: int) -> str:
        return f"{self.prefix}/agent/{agent_id}/claim"

    def hello(self, agent_id: int) -> str:
        return f"{self.prefix}/agent/{agent_id}/hello"

    def turn(self, agent_id: int) -> str:
        return f"{self.prefix}/coordinator/turn/{agent_id}"

    def claim(self, agent_id: int) -> str:
        return f"{self.prefix}/coordinator/claim/{agent_id}"

    def alive_agent(self, agent_id: int, incarnation: int, fingerprint: str) -> str:
        return f"{self.prefix}/alive/agent/{agent_id}/{incarnation}/{fingerprint}"

    def alive_agent_any(self, agent_id: int) -> str:
        return f"{self.prefix}/alive/agent/{agent_id}/**"

    def alive_radio(self, agent_id: int, incarnation: int) -> str:
        """A radio bridge's token for the drone of one agent: one bridge flies it."""
        return f"{self.prefix}/alive/radio/{agent_id}/{incarnation}"

    def radio_token(self, key: str) -> tuple[int, int] | None:
        """(agent id, bridge incarnation) of a `alive_radio` key, or None."""
        parts = str(key)[len(self.prefix) + 1:].split("/")
        if parts[:2] != ["alive", "radio"] or len(parts) != 4:
            return None
        agent, inc = _decimal(parts[2]), _decimal(parts[3])
        return None if agent is None or inc is None else (agent, inc)

    def alive_coordinator(self, incarnation: int) -> str:
        return f"{self.prefix}/alive/coordinator/{incarnation}"

    def alive_world(self, episode: int) -> str:
        return f"{self.prefix}/alive/world/{episode}"

    @staticmethod
    def last_int(key: str) -> int | None:
        """The agent id in `.../agent/<id>/...` or `.../alive/agent/<id>`; None if it is not a number."""
        parts = str(key).split("/")
        for i, part in enumerate(parts[:-1]):
            if part == "agent":
                return _decimal(parts[i + 1])
        return None

    @staticmethod
    def not_own(msg, key: str) -> str | None:
        """Why a message is not its key's agent's (its `agent_id` is another's), or None."""
        return None if Keys.last_int(key) == msg.agent_id else f"agent {msg.agent_id}'s message on another agent's key"

    def query_id(self, key: str) -> int | None:
        """The agent id at the end of `<p>/coordinator/turn/<id>` or `.../claim/<id>`."""
        return _decimal(str(key).rsplit("/", 1)[-1])

    def token(self, key: str) -> tuple | None:
        """A liveliness token's (role, name, incarnation, fingerprint): ("agent", id, inc, fp), ("coordinator",
        "coordinator", inc, ""), ("world", "world", episode, ""); None for a key that is not one of ours."""
        parts = str(key)[len(self.prefix) + 1:].split("/")
        if parts[:2] == ["alive", "agent"] and len(parts) == 5:
            agent, inc, fp = _decimal(parts[2]), _decimal(parts[3]), parts[4]
            if agent is not None and inc is not None and len(fp) == 16 and all(c in "0123456789abcdef" for c in fp):
                return "agent", agent, inc, fp
        elif parts[:1] == ["alive"] and len(parts) == 3 and parts[1] in ("coordinator", "world"):
            inc = _decimal(parts[2])
            if inc is not None:
                return parts[1], parts[1], inc, ""
        return None

    def pattern(self, key: str) -> str:
        """The key expression a key belongs to, for the drop counts: ids and incarnations become `*`."""
        parts = str(key)[len(self.prefix) + 1:].split("/") if str(key).startswith(self.prefix + "/") else ["?"]
        if parts[0] == "agent" and len(parts) >= 2:
            parts[1] = "*"
        elif parts[0] == "coordinator" and len(parts) >= 3:
            parts[2] = "*"
        elif parts[0] == "alive" and len(parts) > 2:
            parts = parts[:2] + ["**"]
        return "/".join(parts)[:64]


def _decimal(text: str) -> int | None:
    """A non-negative decimal within the id range (2^53), or None."""
    if not text.isdigit() or len(text) > 16 or not text.isascii():
        return None
    value = int(text)
    return value if value < 2**53 else None


def incarnation() -> int:
    """This process's incarnation: microseconds since the epoch at start (unique, and ordered by start)."""
    return time.time_ns() // 1000


def live_tokens(session, key: str, settle: float = 0.3) -> set[str]:
    """The keys of the live liveliness tokens under `key`. A session just opened may not know the others'
    tokens yet (it answers from what it knows), so it asks a few times over `settle` seconds."""
    found: set[str] = set()
    deadline = time.monotonic() + settle
    while True:
        found |= {str(r.ok.key_expr) for r in session.liveliness().get(key, timeout=0.5) if r.ok is not None}
        if time.monotonic() >= deadline:
            return found
        time.sleep(0.1)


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


def child_env() -> dict[str, str]:
    """The environment of a child this process launches and owns (`hunt sim`, also with `--rehearsal`): the child's
    `Stopper` stops it, as SIGTERM would, once this process is gone, even killed with SIGKILL."""
    return {**os.environ, LAUNCHER_ENV: str(os.getpid())}


class Stopper:
    """Set by SIGINT or SIGTERM, or when the launcher that owns this process is gone (`child_env`): loops check
    it and leave, `finally` blocks close sessions and children (a radio bridge lands its drones)."""

    def __init__(self) -> None:
        self.event = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)
        launcher = os.environ.pop(LAUNCHER_ENV, None)  # this process's own children are not the launcher's
        if launcher:
            try:
                pid = int(launcher)
            except ValueError:
                log.warning("%s=%r is not a process id: ignored", LAUNCHER_ENV, launcher)
            else:
                threading.Thread(target=self._watch, args=(pid,), name="launcher-watch", daemon=True).start()

    def _watch(self, launcher: int) -> None:
        while not self.event.wait(LAUNCHER_POLL_S):
            if os.getppid() != launcher:  # orphaned: re-parented to init or a subreaper
                log.warning("the process that launched this one (pid %d) is gone: stopping", launcher)
                self._on_signal(signal.SIGTERM, None)
                return

    def _on_signal(self, signum, frame) -> None:
        self.event.set()
        _STOPPING.set()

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
    """Garbled, foreign, out-of-range or misaddressed messages: dropped, counted by key expression (`Keys.pattern`),
    warned about: the first few one by one, then at most one line every `QUIET` seconds (a flood of hostile
    messages must not become a flood of lines)."""

    FIRST, QUIET = 5, 10.0

    def __init__(self, keys: Keys | None = None) -> None:
        self.keys = keys
        self.count = 0
        self.by_key: dict[str, int] = {}
        self._lock = threading.Lock()
        self._said_at, self._said = 0.0, 0  # when the last line was written, and the count then

    def drop(self, key: str, reason: str) -> None:
        pattern = self.keys.pattern(key) if self.keys is not None else str(key)[:64]
        now = time.monotonic()
        with self._lock:
            self.count += 1
            n = self.count
            self.by_key[pattern] = self.by_key.get(pattern, 0) + 1
            say = n <= self.FIRST or now - self._said_at >= self.QUIET
            if say:
                since, self._said_at, self._said = self._said, now, n
        if say and n <= self.FIRST:
            log.warning("dropped a message on %s (%s); %d dropped so far", key, reason, n)
        elif say:
            log.warning("dropped %d more messages, the last on %s (%s); %d dropped so far", n - since, key, reason, n)

    def read(self, sample, decode, check=None):
        """The message in a Zenoh sample, or None if it is dropped (and counted): `decode(payload)` must succeed
        and `check(message, key)`, if given, find nothing against it (it returns a reason or None)."""
        key = str(sample.key_expr)
        try:
            msg = decode(sample.payload.to_bytes())
            why = None if check is None else check(msg, key)
        except MessageError as exc:
            msg, why = None, str(exc)
        if why is not None:
            self.drop(key, why)
            return None
        return msg

    def read_token(self, sample) -> tuple | None:
        """A liveliness change as (role, name, incarnation, fingerprint, gone) (`Keys.token`), or None for a
        key that is not a token of this protocol (counted when it appears)."""
        key, gone = str(sample.key_expr), str(sample.kind).endswith("DELETE")
        t = self.keys.token(key)
        if t is None:
            if not gone:
                self.drop(key, "not a token of this protocol")
            return None
        return (*t, gone)

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self.by_key)
