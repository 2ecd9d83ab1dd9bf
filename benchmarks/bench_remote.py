"""Agent 4 on another "host" (a second network namespace) behind a slow, lossy TCP link, the rest of the swarm
in the first; realtime. Needs root. One row per link: delay, jitter, loss, captured, capture time, collisions,
deadline misses, latency p50/p99 (all agents, measured at the world).

    sudo python benchmarks/bench_remote.py [--links 20:5:2,50:10:2,80:10:2,120:10:2] [--seed 0] [--obstacles 10]
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from tests.test_netns import remote_agent_hunt  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--links", default="20:5:2,50:10:2,80:10:2,120:10:2")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--obstacles", type=int, default=10)
    a = ap.parse_args()
    print("delay_ms jitter_ms loss_% captured capture_s collisions misses p50_ms p99_ms")
    for link in a.links.split(","):
        d, j, l = (float(x) for x in link.split(":"))
        s, _ = remote_agent_hunt(d, j, l, a.obstacles, a.seed)
        print(d, j, l, s["captured"], s["capture_time"], s["collisions"], s["deadline_misses"], s["latency_ms"]["p50"],
              s["latency_ms"]["p99"], flush=True)


if __name__ == "__main__":
    main()
