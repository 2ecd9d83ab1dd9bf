"""An agent process from start to ready: from spawning `hunt agent --id 0` to its liveliness token (it announces
itself only after its warm-up: imports, gains, the compiled kernels loaded or compiled).

    python benchmarks/bench_startup.py [--runs 5] [--cold]

Each run starts one agent against an embedded router on a unix socket, waits for its token, stops it (SIGTERM).
`--cold` gives every run an empty numba cache (NUMBA_CACHE_DIR): the first start after an install; without it
the kernels come from the cache the first run left. Besides the wall time it gives the CPU time the agent had
used when it announced itself (Linux /proc): on a machine that others load, that is what its start costs.
"""

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np
import zenoh

from tools.launcher import hunt_command
from tools.net import Keys


def cpu_seconds(pid: int) -> float:
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


def start_to_ready(sock: str, session, env: dict) -> tuple[float, float]:
    seen = threading.Event()
    sub = session.liveliness().declare_subscriber(Keys("hunt").alive_agent_any(0), lambda s: seen.set())
    started = time.perf_counter()
    proc = subprocess.Popen(hunt_command() + ["agent", "--id", "0", "--mode", "client", "--connect", sock,
                                              "--no-multicast-scouting"], env=env, stdin=subprocess.DEVNULL)
    try:
        if not seen.wait(120):
            raise RuntimeError("the agent did not announce itself in 120 s")
        return time.perf_counter() - started, cpu_seconds(proc.pid)
    finally:
        proc.terminate()
        proc.wait(10)
        sub.undeclare()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--cold", action="store_true", help="an empty kernel cache for every run")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="hunt-start-") as tmp:
        sock = f"unixsock-stream/{tmp}/router.sock"
        conf = zenoh.Config()
        conf.insert_json5("mode", '"router"')
        conf.insert_json5("listen/endpoints", f'["{sock}"]')
        conf.insert_json5("scouting/multicast/enabled", "false")
        with zenoh.open(conf) as session:
            times = []
            for k in range(a.runs):
                env = dict(os.environ)
                if a.cold:
                    env["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix=f"numba-{k}-", dir=tmp)
                times.append(start_to_ready(sock, session, env))
                print(f"run {k}: {times[-1][0]:.2f} s, {times[-1][1]:.2f} s of CPU", file=sys.stderr)
    t, cpu = np.array(times).T
    print(f"agent start to ready ({'cold' if a.cold else 'warm'} cache, {a.runs} runs): median {np.median(t):.2f} s, "
          f"min {t.min():.2f} s, max {t.max():.2f} s; CPU median {np.median(cpu):.2f} s, min {cpu.min():.2f} s")


if __name__ == "__main__":
    main()
