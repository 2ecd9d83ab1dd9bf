"""Measurement only (benchmarks/bench_path.py puts this directory on PYTHONPATH): with HUNT_TRACE=DIR every hunt
process of a `hunt sim` logs monotonic timestamps (ns, one clock for every process on the machine) and thread
CPU times along the path of each tick, and writes them to DIR/<role>-<pid>.txt at exit. It wraps methods of the
shells (agent/process.py, world/process.py, coordinator/service.py) as they are imported; nothing they compute
changes. Works on any checkout with the same method names (old code: put its tree after this one on PYTHONPATH)."""

import atexit
import importlib.abc
import importlib.util
import os
import sys
import threading
import time

DIR = os.environ.get("HUNT_TRACE")
ns, cpu, pcpu = time.monotonic_ns, time.thread_time_ns, time.process_time_ns
LOG: list = []
role = ["other"]


def rec(*fields) -> None:
    LOG.append(fields)


def dump() -> None:
    if LOG:
        with open(os.path.join(DIR, f"{role[0]}-{os.getpid()}.txt"), "w") as f:
            f.writelines(" ".join(map(str, r)) + "\n" for r in LOG)


def timed(cls, name, tag, fields):
    """Wrap cls.name: one record (tag, *fields(self, args, result), start, end, thread CPU, process CPU)."""
    f = getattr(cls, name)

    def wrapper(self, *a, **k):
        t, c = ns(), cpu()
        out = f(self, *a, **k)
        rec(tag, *fields(self, a, out), t, ns(), cpu() - c, pcpu())
        return out
    setattr(cls, name, wrapper)


def agent(m) -> None:
    import agent.hunter as hunter
    import agent.messages as messages

    role[0] = "agent"
    tick = lambda self, a, out: (self.agent_id, self._latest.tick if self._latest is not None else -1)
    timed(m.AgentProcess, "_on_world", "recv", tick)  # the callback: decode and hand to the main thread
    timed(m.AgentProcess, "answer", "answer", lambda self, a, out: (self.agent_id, a[0].tick))
    timed(m.RemoteTable, "_ask", "ask", lambda self, a, out: (self.agent_id, self.round, a[1].op))
    done = m.RemoteTable.done

    def table_done(self, *a):
        if not self.ended:
            rec("done", self.agent_id, self.round, ns())
        done(self, *a)
    m.RemoteTable.done = table_done
    timed(hunter.Hunter, "prepare", "prepare", lambda self, a, out: (self.agent_id, a[0].tick, out.mode))
    # the act stage: act (the round and the setpoint), or on its own the setpoint after the round (steer) or
    # one that did not wait for it (fly); one record a call from the process, none for act's own calls
    inside = threading.local()
    for name in ("act", "steer", "fly"):
        if hasattr(hunter.Hunter, name):
            f = getattr(hunter.Hunter, name)

            def wrapper(self, *a, _f=f, **k):
                if getattr(inside, "on", False):
                    return _f(self, *a, **k)
                inside.on = True
                t, c = ns(), cpu()
                try:
                    return _f(self, *a, **k)
                finally:
                    inside.on = False
                    rec("act", self.agent_id, a[0].tick, t, ns(), cpu() - c, pcpu())
            setattr(hunter.Hunter, name, wrapper)
    timed(messages.Setpoint, "pack", "setpoint", lambda self, a, out: (self.agent_id, self.tick))


def world(m) -> None:
    role[0] = "world"
    timed(m.WorldProcess, "_publish", "publish", lambda self, a, out: (a[0].tick,))
    sender = lambda self, a, out: (str(a[0].key_expr).split("/")[-2], self._tick)
    timed(m.WorldProcess, "_on_setpoint", "setpoint", sender)
    timed(m.WorldProcess, "_on_status", "status", sender)


def coordinator(m) -> None:
    import queue

    role[0] = "coordinator"

    def what(self, a, out):
        kind, item = a
        return kind, str(item.key_expr).rsplit("/", 2)[-2 if kind == "put" else -1], self.rounds.round

    timed(m.Coordinator, "_event", "event", what)

    class Queue(queue.Queue):  # when each callback queued its event (the serving loop takes them in order)
        def put(self, item, *a, **k):
            rec("queued", item[0], ns())
            super().put(item, *a, **k)
    m.queue = type("queue", (), {"Queue": Queue, "Empty": queue.Empty})


SHELLS = {"agent.process": agent, "world.process": world, "coordinator.service": coordinator}


class Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name not in SHELLS:
            return None
        sys.meta_path.remove(self)
        try:
            spec = importlib.util.find_spec(name)
        finally:
            sys.meta_path.insert(0, self)
        load = spec.loader.exec_module

        def exec_module(module):
            load(module)
            SHELLS[name](module)
        spec.loader.exec_module = exec_module
        return spec


if DIR:
    atexit.register(dump)
    sys.meta_path.insert(0, Finder())
