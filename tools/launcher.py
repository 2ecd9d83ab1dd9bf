"""`hunt sim` without `--inprocess`: the swarm as separate processes.

Starts an embedded Zenoh router on a unix socket of its own (unless `--connect` names one), then the recorder
(`--record`) and the live view (`--foxglove`) if asked, the coordinator, N agents and the world, each as the
command `hunt record|view|coordinator|agent|world ...`; follows the episode time to fire the `--inject` faults;
on a terminal draws one status line (time, tick, agents in the ring, modes, latency, misses); waits for the
world's summary; stops every child (SIGTERM, then SIGKILL after a grace period), also on Ctrl-C, and closes
its sessions. Killed itself with no chance to do that (SIGKILL), its children see it gone and stop
(`tools.net.child_env`).
"""

from __future__ import annotations

import json
import logging
import os
import queue
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time

import msgpack

from agent.messages import Roster
from tools.faults import Fault
from tools.net import Keys, NetError, Stopper, child_env, open_session
from world import scenario_file
from world.messages import TIMES
from world.wire import ID_RANGE, integer, number

log = logging.getLogger("hunt")
GRACE = 3.0  # s a child gets to exit after SIGTERM
WORLD_DEATH_LINGER = 2.0  # s the agents keep running after an injected world death, to show their hover


def hunt_command() -> list[str]:
    script = os.path.join(os.path.dirname(sys.executable), "hunt")
    return [script] if os.path.exists(script) else [sys.executable, "-m", "tools.cli"]


class Swarm:
    piped = ("world",)  # the children whose output is read (the world's summary line)
    turning = False  # the swarm flies `ring_turn`: the world ends the episode on the turned ring (`run` sets it)

    def __init__(self, args, scenario, params_argv: list[str]) -> None:
        self.args = args
        self.scenario = scenario
        self.params_argv = params_argv
        self.tmp = tempfile.mkdtemp(prefix="hunt-")
        self.children: dict[str, subprocess.Popen] = {}
        self.router = None
        self.session = None
        self.injected: list[dict] = []
        self.world_time = 0.0
        self.worlds = Roster()
        self._subs: list = []
        self._time_changed = threading.Condition()

    def zenoh_flags(self) -> list[str]:
        a = self.args
        if a.connect:
            endpoints = list(a.connect)
        else:
            endpoints = a.listen or [f"unixsock-stream/{self.tmp}/router.sock"]
        flags = ["--mode", "client"]
        for e in endpoints:
            flags += ["--connect", e]
        if a.config:
            flags += ["--config", a.config]
        return flags + ["--no-multicast-scouting", "--prefix", a.prefix]

    def start_router(self) -> None:
        a = self.args
        if not a.connect:
            listen = a.listen or [f"unixsock-stream/{self.tmp}/router.sock"]
            self.router = open_session(a, mode="router", listen=listen)
            self.session = self.router
        else:
            self.session = open_session(a, mode="client", listen=[])

    def spawn(self, role: str, extra: list[str]) -> None:
        program = {"recorder": "record", "viewer": "view"}.get(role, role.split(":")[0])
        cmd = hunt_command() + [program] + extra + self.zenoh_flags()
        if self.args.verbose:
            cmd.append("--verbose")
        out = subprocess.PIPE if role in self.piped else subprocess.DEVNULL
        self.children[role] = subprocess.Popen(cmd, stdout=out, stdin=subprocess.DEVNULL, text=True, env=child_env())

    def agent_flags(self, agent_id: int) -> list[str]:
        a = self.args
        clock = ["--lockstep"] if a.lockstep else []
        return ["--id", str(agent_id)] + clock + self.params_argv

    def start_recorder(self, stopper: Stopper) -> None:
        meta = {"command": " ".join(sys.argv), "scenario": scenario_file.dump(self.scenario), "seed": self.scenario.seed,
                "scenario_name": self.scenario.name}
        meta_file = os.path.join(self.tmp, "metadata.json")
        with open(meta_file, "w") as f:
            json.dump(meta, f)
        self.spawn("recorder", ["--out", self.args.record, "--metadata", meta_file])
        self.wait_token("recorder", Keys(self.args.prefix).alive_recorder, stopper)

    def wait_token(self, role: str, key: str, stopper: Stopper) -> None:
        """The recorder and the viewer first, and only once they are subscribed does the swarm start: nothing is missed."""
        deadline = time.monotonic() + 30
        while not stopper.stopped and time.monotonic() < deadline and self.children[role].poll() is None:
            if any(True for _ in self.session.liveliness().get(key, timeout=0.5)):
                return
            time.sleep(0.05)
        raise NetError(f"the {role} did not start" + (f" (exit code {self.children[role].poll()})" if self.children[role].poll() else ""))

    def start_watchers(self, stopper: Stopper) -> None:
        """The recorder (`--record`) and the live view (`--foxglove`), each subscribed before the swarm starts."""
        a = self.args
        if a.record:
            self.start_recorder(stopper)
        if a.foxglove:
            self.spawn("viewer", ["--foxglove", a.foxglove])
            self.wait_token("viewer", Keys(a.prefix).alive_viewer, stopper)
            print(f"hunt sim: live in Foxglove: Open connection, ws://{a.foxglove}", file=sys.stderr, flush=True)

    def start(self, stopper: Stopper) -> None:
        a = self.args
        self.start_router()
        self.scenario_file = os.path.join(self.tmp, "scenario.toml")
        scenario_file.save(self.scenario, self.scenario_file)
        self.start_watchers(stopper)
        clock = ["--lockstep"] if a.lockstep else []
        self.spawn("coordinator", clock)
        for i in range(len(self.scenario.agents)):
            if i not in a.external_agent:
                self.spawn(f"agent:{i}", self.agent_flags(i))
        self.spawn("world", ["--scenario-file", self.scenario_file, "--hold", str(a.hold), "--wait-coordinator",
                             "--start-timeout", repr(self.start_timeout()),
                             "--dt", repr(self.dt), "--alpha", repr(self.alpha),
                             "--capture", "turned" if self.turning else "fixed"] + clock)
        self.follow_world()

    def follow_world(self) -> None:
        """The world's token and its states: the episode time of the world's own episode (the fault schedule)."""
        keys = Keys(self.args.prefix)
        self._subs = [self.session.liveliness().declare_subscriber(keys.alive_worlds, self._on_world_token, history=True),
                      self.session.declare_subscriber(keys.world_state, self._on_world)]

    def _on_world_token(self, sample) -> None:
        t = Keys(self.args.prefix).token(str(sample.key_expr))
        if t is not None and t[0] == "world":
            (self.worlds.gone if str(sample.kind).endswith("DELETE") else self.worlds.appeared)("world", t[2])

    def start_timeout(self) -> float:
        """Seconds the world waits for the swarm: every agent warms up (about 1.5 s of CPU) before it announces
        itself, and the agents share this machine's cores; an external agent gets a minute more."""
        agents = len(self.scenario.agents)
        return 30.0 + 3.0 * agents / (os.cpu_count() or 1) + (30.0 if self.args.external_agent else 0.0)

    def _on_world(self, sample) -> None:
        """Only the episode time is needed (for the fault schedule), of the world's own episode: no full
        decode on every tick."""
        try:
            d = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
            if integer(d, "episode", ID_RANGE) != self.worlds.bound("world"):
                return
            t = number(d, "time", TIMES)
        except Exception:
            return
        with self._time_changed:
            self.world_time = t
            self._time_changed.notify_all()

    def run_faults(self, faults: list[Fault], stopper: Stopper) -> None:
        for f in sorted(faults, key=lambda f: f.at):
            with self._time_changed:
                while self.world_time < f.at - 1e-9 and not stopper.stopped and self.world_alive():
                    self._time_changed.wait(0.1)
            if stopper.stopped or not self.world_alive():
                return
            self.inject(f)

    def world_alive(self) -> bool:
        w = self.children.get("world")
        return w is not None and w.poll() is None

    def inject(self, f: Fault) -> None:
        name = f.role if f.agent_id is None else f"agent:{f.agent_id}"
        child = self.children.get(name)
        record = {"fault": f.text, "time": round(self.world_time, 3)}
        if f.action == "start":
            if child is not None and child.poll() is None:
                record["skipped"] = "already running"
            else:
                self.spawn(name, self.agent_flags(f.agent_id) if f.role == "agent" else (["--lockstep"] if self.args.lockstep else []))
        elif child is None or child.poll() is not None:
            record["skipped"] = "not running"
        elif f.action == "kill":
            child.kill()
        elif f.action == "term":
            child.terminate()
        elif f.action == "stop":
            child.send_signal(signal.SIGSTOP)
            threading.Timer(f.duration, lambda: child.poll() is None and child.send_signal(signal.SIGCONT)).start()
        self.injected.append(record)
        log.info("injected %s at %.2f s", f.text, self.world_time)

    def wait_summary(self, stopper: Stopper, timeout: float) -> dict | None:
        world = self.children["world"]
        deadline = time.monotonic() + timeout
        while not stopper.stopped and world.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        if world.poll() is None:  # Ctrl-C or timeout: the world ends the episode early and still reports
            world.send_signal(signal.SIGCONT)
            world.terminate()
            try:
                world.wait(GRACE)
            except subprocess.TimeoutExpired:
                return None
        if any(f["fault"].endswith("world") or ":world@" in f["fault"] for f in self.injected):
            stopper.wait(WORLD_DEATH_LINGER)  # let the agents show what they do without a world
        out = world.stdout.read() if world.stdout else ""
        for line in reversed(out.strip().splitlines()):
            if line.startswith("{"):
                return json.loads(line)
        if out.strip():
            print(out.strip(), file=sys.stderr)
        return None

    def stop(self) -> None:
        recorder = self.children.pop("recorder", None)
        self._stop_children()
        if recorder is not None:  # last, so it sees everything; it has time to finish the file
            self.children["recorder"] = recorder
            if recorder.poll() is None:
                recorder.send_signal(signal.SIGCONT)
                recorder.terminate()
            try:
                recorder.wait(30)
            except subprocess.TimeoutExpired:
                recorder.kill()
                recorder.wait()
        for sub in self._subs:
            sub.undeclare()
        if self.session is not None:
            self.session.close()
        shutil.rmtree(self.tmp, ignore_errors=True)

    def _stop_children(self) -> None:
        for child in self.children.values():
            if child.poll() is None:
                try:
                    child.send_signal(signal.SIGCONT)
                    child.terminate()
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + GRACE
        for child in self.children.values():
            try:
                child.wait(max(0.05, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()


class StatusLine:
    """One live line on a terminal (stderr): episode time, tick, agents in the ring, modes, latency and misses
    as this process sees the messages (the world's summary has its own exact counts). Callbacks only queue;
    a thread redraws at most `REDRAW` times a second; `close()` clears the line."""

    REDRAW = 4.0

    def __init__(self, session, keys: Keys) -> None:
        from tqdm import tqdm

        from tools.scene import Observer

        self.observer = Observer()
        self.inbox: queue.Queue = queue.Queue()
        self.bar = tqdm(bar_format="{desc}", file=sys.stderr, leave=False, dynamic_ncols=True)
        self._subs = [session.declare_subscriber(k, lambda s: self.inbox.put((str(s.key_expr), s.payload.to_bytes(), time.time_ns())))
                      for k in (keys.world_state, f"{keys.prefix}/agent/*/status", f"{keys.prefix}/agent/*/setpoint")]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from tools import recording
        from tools.scene import AGENTS_TOPIC

        last = 0.0
        while not self._stop.is_set():
            try:
                key, data, recv = self.inbox.get(timeout=0.1)
            except queue.Empty:
                continue
            _, schema, message = recording.classify(key, data)
            for _, _, agents in self.observer.feed(schema, message, recv, {AGENTS_TOPIC}):
                if time.monotonic() - last >= 1 / self.REDRAW:
                    last = time.monotonic()
                    self.bar.set_description_str(status_text(agents))

    @classmethod
    def on_terminal(cls, session, args) -> "StatusLine | None":
        """A status line if both outputs are a terminal and no `--json` was asked; else None."""
        if args.json or not (sys.stdout.isatty() and sys.stderr.isatty()):
            return None
        return cls(session, Keys(args.prefix))

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self._stop.set()
        self._thread.join(1.0)
        self.bar.close()


def status_text(agents: dict) -> str:
    """`hunt.agents/1` as one line."""
    rows = agents["agents"]
    modes = {}
    for r in rows:
        modes[r["mode"]] = modes.get(r["mode"], 0) + 1
    lat = sorted(r["latency_ms"] for r in rows) or [0.0]
    return (f"t {agents['time']:6.1f} s  tick {agents['tick']:5d}  in ring {agents['in_ring']}/{len(rows)}  "
            + " ".join(f"{m} {n}" for m, n in sorted(modes.items()))
            + f"  latency p50 {lat[len(lat) // 2]:.1f} max {lat[-1]:.1f} ms  misses {sum(r['missed'] for r in rows)}")


def run(args, scenario, params, params_argv: list[str], faults: list[Fault]) -> dict | None:
    stopper = Stopper()
    swarm = Swarm(args, scenario, params_argv)
    swarm.dt, swarm.alpha, swarm.turning = params.dt, params.alpha, params.ring_turn
    status = None
    try:
        swarm.start(stopper)
        status = StatusLine.on_terminal(swarm.session, args)
        fault_thread = threading.Thread(target=swarm.run_faults, args=(faults, stopper), daemon=True)
        fault_thread.start()
        limit = scenario.time_limit + args.hold
        summary = swarm.wait_summary(stopper, timeout=(limit * 20 if args.lockstep else limit * 2) + 60)
        if summary is not None:
            summary["injected"] = swarm.injected
            summary["processes"] = len(swarm.children)
        return summary
    finally:
        if status is not None:
            status.close()
        swarm.stop()
