"""Realtime latency of the distributed swarm: world-state publish to the setpoint answering it, measured at
the world, and deadline misses, for several swarm sizes. Each run is `hunt sim` (one process per agent).

    python benchmarks/bench_latency.py [--agents 5,10,20] [--obstacles 10] [--seeds 0,1] [--scenario static]

prints one row per run: agents, seed, ticks, latency p50 / p99 / max (ms), deadline misses (share of the
setpoints due), captured, collisions.
"""

import argparse
import json
import os
import subprocess
import sys

HUNT = os.path.join(os.path.dirname(sys.executable), "hunt")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--agents", default="5,10,20")
    ap.add_argument("--obstacles", default="10")
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--scenario", default="static")
    ap.add_argument("--hold", default="0")
    ap.add_argument("extra", nargs="*", help="more hunt sim flags, after --")
    a = ap.parse_args()
    print("agents seed ticks p50_ms p99_ms max_ms misses miss_share captured collisions")
    for n in a.agents.split(","):
        for seed in a.seeds.split(","):
            cmd = [HUNT, "sim", "--json", "--agents", n, "--obstacles", a.obstacles, "--seed", seed,
                   "--scenario", a.scenario, "--hold", a.hold, *a.extra]
            run = subprocess.run(cmd, capture_output=True, text=True)
            out = run.stdout.strip().splitlines()
            if run.returncode != 0 or not out:  # e.g. the world's start timeout on a loaded machine: say so, go on
                why = (run.stderr.strip().splitlines() or ["no output"])[-1]
                print(n, seed, f"failed (exit {run.returncode}): {why}", flush=True)
                continue
            s = json.loads(out[-1])
            lat = s["latency_ms"]
            due = lat["n"] + s["deadline_misses"]
            print(n, seed, round(s["sim_time"] / 0.1), lat["p50"], lat["p99"], lat["max"], s["deadline_misses"],
                  f"{s['deadline_misses'] / max(due, 1):.3%}", s["captured"], s["collisions"], flush=True)


if __name__ == "__main__":
    main()
