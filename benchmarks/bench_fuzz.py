"""The swarm under hostile traffic (issue 13): a realtime hunt whose every key gets random and hostile messages
(tools/fuzz.py) at each rate for the given time, against the same hunt without them.

    python benchmarks/bench_fuzz.py --seconds 60 --rates 0,1000
    python benchmarks/bench_fuzz.py --seconds 60 --rates 1000 --token-share 0.214   # tokens as 3 of 14 kinds
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from tests.test_fuzz import expected_drops, fuzzed_hunt  # noqa: E402
from tools.fuzz import TOKEN_SHARE  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rates", default="0,1000")
    ap.add_argument("--token-share", type=float, default=TOKEN_SHARE, help="of what is sent, liveliness tokens")
    args = ap.parse_args()
    print("| fuzz (msg/s) | tokens | sent | dropped by the swarm | add up | captured | collisions | held in ring | latency p50 / p99 (ms) | deadline misses |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for rate in (float(r) for r in args.rates.split(",")):
        with tempfile.TemporaryDirectory() as tmp:
            s, sent, took, err = fuzzed_hunt(pathlib.Path(tmp), args.seconds, rate, token_share=args.token_share)
        dropped = sum(n for counts in s["drops"].values() for n in counts.values())
        lat = s["latency_ms"]
        tokens = sum(n for k, n in sent.items() if k.startswith("alive/"))
        print(f"| {rate:.0f} | {tokens} | {sum(sent.values())} in {took:.1f} s | {dropped} | {s['drops'] == expected_drops(sent, 5) or not rate} | "
              f"{s['captured']} | {s['collisions']} | {s['held_in_ring']} | {lat['p50']} / {lat['p99']} | "
              f"{s['deadline_misses']} of {lat['n']} |" + (" traceback!" if "Traceback" in err else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
