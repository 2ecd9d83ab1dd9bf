"""What decoding (with every bound checked) costs per message, against msgpack alone (issue 13).

    python benchmarks/bench_decode.py [--obstacles 50 --agents 5 --n 2000]
"""

from __future__ import annotations

import argparse
import os
import sys
import timeit
from dataclasses import replace

import msgpack
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from agent.messages import ClaimOp, Hello, Setpoint, Status, flat_fields  # noqa: E402
from agent.params import Params  # noqa: E402
from agent.planner import Claim  # noqa: E402
from coordinator.messages import Decision, Grant, RoundRecord  # noqa: E402
from world.generator import generate  # noqa: E402
from world.messages import WorldState  # noqa: E402
from world.sim import Simulator  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--obstacles", type=int, default=50)
    ap.add_argument("--agents", type=int, default=5)
    ap.add_argument("--n", type=int, default=2000)
    args = ap.parse_args()
    n, a = args.n, args.agents
    world = replace(Simulator(generate("static", args.obstacles, a, 3)).state(), episode=1)
    cells = tuple((i, i) for i in range(16))
    claims = tuple(Claim(i, (1, i), np.array(cells)) for i in range(a))
    samples = {
        f"world state ({a} agents, {args.obstacles} obstacles)": (world.pack(), WorldState.unpack),
        "setpoint": (Setpoint(1, 3, 2.0, -3.0, 0.0, 1.0, "plan", 1, 2).pack(), Setpoint.unpack),
        "claim op (16 cells)": (ClaimOp("claim", 3, 1, (1, 1), cells, 1, 2).pack(), ClaimOp.unpack),
        "agent status (16 points)": (Status(1, 3, "plan", 1.0, tuple((0.5 * i, 1.0) for i in range(16)), 2.0, 1, 2, {"world/state": 3}).pack(),
                                     Status.unpack),
        f"grant ({a} claims)": (Grant(3, True, claims, tuple((1, i) for i in range(a)), 1, 2).pack(), Grant.unpack),
        "hello": (Hello(1, 2, "0.1.0+abcdef12", flat_fields(Params())).pack(), Hello.unpack),
        f"round record ({a} members)": (RoundRecord(1, 3, 2, tuple(range(a)), tuple((0, i) for i in range(a)),
                                                     tuple(Decision(i, "done", 1.0, 1.0, True) for i in range(a)), (), claims).pack(),
                                         RoundRecord.unpack),
    }
    print(f"{n} decodes each, one core:")
    print("| message | bytes | decode with bounds, us | msgpack alone, us |")
    print("|---|---|---|---|")
    for name, (data, decode) in samples.items():
        full = timeit.timeit(lambda: decode(data), number=n) / n * 1e6
        raw = timeit.timeit(lambda: msgpack.unpackb(data, raw=False), number=n) / n * 1e6
        print(f"| {name} | {len(data)} | {full:.1f} | {raw:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
