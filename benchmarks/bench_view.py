"""What the live view costs the swarm. A "world" session in this process, a client of a router in its own process
(as in `hunt sim`), publishes real world states
(a generated arena, N agents) at the control rate, with a status, a setpoint and a claim op per agent per tick
as the agents would, first with nobody watching, then with `hunt view` attached (its own process, a Zenoh client
like a recorder) and the reference Foxglove client connected to it and subscribed to every channel.

    python benchmarks/bench_view.py [--agents 5,20] [--obstacles 50] [--ticks 300] [--node DIR]

A subscriber process stands in for the agents (a world state nobody subscribes to is not even sent).
Prints per configuration (nobody watching; `hunt view` attached with no client; and with the client): the world's
put of its state, p50 / p99 / max, in wall time and in the CPU time of the world's thread (us), which is all a
tick costs the world for the view (the router sends the view its copy); the view's CPU per tick (ms, its
process's user + system time over the run); and how many world states and scenes the client received. `--node DIR`: where the npm
packages of tests/js are installed (default: the tests' cache, ~/.cache/hunt/node-*).
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import subprocess
import sys
import tempfile
import time
from types import SimpleNamespace

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from agent.messages import ClaimOp, Setpoint, Status  # noqa: E402
from tools.net import Keys, open_session  # noqa: E402
from world import generator  # noqa: E402
from world.sim import Simulator  # noqa: E402

HUNT = os.path.join(os.path.dirname(sys.executable), "hunt")
AGENTS = """
import sys, time, zenoh
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", '["' + sys.argv[1] + '"]')
conf.insert_json5("scouting/multicast/enabled", "false")
with zenoh.open(conf) as s:
    sub = s.declare_subscriber(sys.argv[2], lambda sample: None)
    token = s.liveliness().declare_token(sys.argv[2].replace("/**", "/alive/bench-agents"))
    while True:
        time.sleep(1)
"""


def cpu_seconds(pid: int) -> float:
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def wait_token(session, key: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if any(True for _ in session.liveliness().get(key, timeout=0.5)):
            return
    raise RuntimeError(f"no {key}")


def run(n: int, obstacles: int, ticks: int, watch: str, node: str | None, tmp: str) -> dict:
    """watch: "none", "view" (hunt view attached, nobody connected to it) or "client" (and the reference client)."""
    tag = f"bench{os.getpid()}/hunt"
    keys = Keys(tag)
    ep = f"unixsock-stream/{tmp}/r{n}{watch}.sock"
    flags = SimpleNamespace(mode=None, connect=[], listen=[], config=None, no_multicast_scouting=True)
    router = subprocess.Popen([HUNT, "router", "--listen", ep, "--no-multicast-scouting"], stdout=subprocess.DEVNULL)
    world = None
    for _ in range(100):  # the router is its own process, as in hunt sim (the launcher's), not this one's
        try:
            world = open_session(SimpleNamespace(**{**vars(flags), "connect": [ep]}), mode="client", listen=[])
            break
        except Exception:
            time.sleep(0.1)
    pub = world.declare_publisher(keys.world_state)
    agents = subprocess.Popen([sys.executable, "-c", AGENTS, ep, keys.everything])  # someone always listens, as the agents do
    wait_token(world, f"{tag}/alive/bench-agents")
    view = client = None
    if watch != "none":
        port = 18000 + os.getpid() % 1000
        view = subprocess.Popen([HUNT, "view", "--foxglove", f"127.0.0.1:{port}", "--mode", "client", "--connect", ep,
                                 "--no-multicast-scouting", "--prefix", tag], stdout=subprocess.DEVNULL)
        wait_token(world, keys.alive_viewer)
        if node and watch == "client":
            client = subprocess.Popen(["node", "ws_client.js", str(port), "--timeout", str(ticks / 5 + 60)], cwd=node,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            time.sleep(1.5)
    sim = Simulator(generator.generate("moving", obstacles, n, 1))
    puts = []
    cpu0 = cpu_seconds(view.pid) if view else 0.0
    start = time.monotonic()
    for k in range(ticks):
        state = sim.state()
        t0, c0 = time.perf_counter(), time.thread_time()
        pub.put(state.pack())
        puts.append((time.perf_counter() - t0, time.thread_time() - c0))
        for i, a in enumerate(state.agent_ids.tolist()):
            x, y = state.agent_states[i, 0:2]
            path = np.linspace([x, y], state.target_position, 16)
            world.put(keys.setpoint(a), Setpoint(a, state.tick, 1.0, -1.0, 0.0, 1.0, "plan" if a % 3 == 0 else "encircle").pack())
            world.put(keys.claim_op(a), ClaimOp("done", state.tick, a, (1 if a % 3 == 0 else 0, a), tuple(range(n))).pack())
            world.put(keys.status(a), Status(a, state.tick, "plan" if a % 3 == 0 else "encircle", 2 * np.pi * a / n,
                                             tuple(map(tuple, path)), 3.0).pack())
        sim.step({})
        time.sleep(max(0.0, start + (k + 1) * 0.1 - time.monotonic()))
    world.put(keys.world_summary, b"\x81\xa6schema\xaehunt.summary/1")
    time.sleep(1.0)
    puts = np.asarray(puts) * 1e6
    out = {"agents": n, "watched": watch, "put_wall_us": [round(float(np.percentile(puts[:, 0], q)), 1) for q in (50, 99, 100)],
           "put_cpu_us": [round(float(np.percentile(puts[:, 1], q)), 1) for q in (50, 99, 100)]}
    if view:
        out["view_cpu_ms_per_tick"] = round((cpu_seconds(view.pid) - cpu0) / ticks * 1e3, 2)
        if client:
            text, _ = client.communicate(timeout=120)
            msgs = [json.loads(line) for line in text.splitlines() if line.startswith('{"m"')]
            out["client_world_states"] = sum(1 for m in msgs if m["m"].endswith("/world/state"))
            out["client_scenes"] = sum(1 for m in msgs if m["m"] == "/scene")
        view.terminate()
        view.wait(10)
    agents.terminate()
    agents.wait(10)
    world.close()
    router.terminate()
    router.wait(10)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--agents", default="5,20")
    ap.add_argument("--obstacles", type=int, default=50)
    ap.add_argument("--ticks", type=int, default=300)
    ap.add_argument("--node", default=None)
    a = ap.parse_args()
    node = a.node or next(iter(sorted(glob.glob(os.path.expanduser("~/.cache/hunt/node-*/ws_client.js")))), None)
    node = os.path.dirname(node) if node and node.endswith(".js") else node
    with tempfile.TemporaryDirectory() as tmp:
        for n in map(int, a.agents.split(",")):
            for watch in ("none", "view", "client"):
                print(json.dumps(run(n, a.obstacles, a.ticks, watch, node, tmp)), flush=True)


if __name__ == "__main__":
    main()
