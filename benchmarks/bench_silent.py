"""What one silent agent costs the others (issue 13): realtime episodes in which agent 0 is frozen (SIGSTOP) for
0.8 s at 2 s, recorded; the other agents' compute time per tick (their status `compute_ms`, which includes the
wait for their turn) while it is frozen and outside, and the deadline misses. With the coordinator's round
records (hunt.round/1) also the turn waits and how agent 0 was skipped.

    python benchmarks/bench_silent.py --runs 4 [--seed 1 --obstacles 30]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import uuid

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from tools import recording  # noqa: E402

FROZEN = (2.0, 2.8)  # s of episode time agent 0 is stopped (what it answers after that is late, not silent)


def episode(seed: int, obstacles: int, freeze: bool, out: str) -> dict:
    tag = f"b{uuid.uuid4().hex[:8]}/hunt"
    cmd = [os.path.join(os.path.dirname(sys.executable), "hunt"), "sim", "--json", "--prefix", tag, "--seed", str(seed),
           "--obstacles", str(obstacles), "--record", out]
    if freeze:
        cmd += ["--inject", f"stop:agent:0@{FROZEN[0]}s+{FROZEN[1] - FROZEN[0]}s"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    summary = json.loads(p.stdout.strip().splitlines()[-1])
    computes = {"frozen": [], "other": []}
    waits, skips = {"frozen": [], "other": []}, []
    for m in recording.read_messages(out):
        d = m.message
        if m.topic.endswith("/status") and d.get("id", 0) != 0 and d.get("mode") == "plan":
            computes["frozen" if FROZEN[0] <= 0.1 * d["tick"] < FROZEN[1] else "other"].append(d["compute_ms"])
        elif m.topic.endswith("/coordinator/round"):
            when = "frozen" if FROZEN[0] <= 0.1 * d["round"] < FROZEN[1] else "other"
            waits[when] += [x["answered"] - x["at"] for x in d["decisions"] if x["op"] == "turn" and x["id"] != 0]
            skips += [s["why"] for s in d["skipped"] if s["id"] == 0]
    return {"summary": summary, "compute": computes, "waits": waits, "skips": skips}


def pct(values, q) -> str:
    return f"{np.percentile(values, q):.1f}" if len(values) else "-"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=4)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--obstacles", type=int, default=30)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = []
        for freeze in (False, True):
            runs = [episode(args.seed, args.obstacles, freeze, os.path.join(tmp, f"{freeze}{k}.mcap")) for k in range(args.runs)]
            pool = lambda part, when: [x for r in runs for x in r[part][when]]
            label = "agent 0 frozen 2.0-2.8 s" if freeze else "no fault"
            rows.append((label, pool("compute", "frozen"), pool("compute", "other"), pool("waits", "frozen"), pool("waits", "other"),
                         sum(r["summary"]["deadline_misses"] for r in runs), sum(r["summary"]["collisions"] for r in runs),
                         sum(r["summary"]["captured"] for r in runs), [s for r in runs for s in r["skips"]]))
    print(f"{args.runs} realtime episodes each, static, {args.obstacles} obstacles, seed {args.seed}; planners other than agent 0:")
    print("| episodes | planner compute ms p50 / p99, 2.0-2.8 s | elsewhere | turn wait ms p50 / p99, 2.0-2.8 s | elsewhere | deadline misses | collisions | captured | agent 0 skipped |")
    print("|---|---|---|---|---|---|---|---|---|")
    for label, cf, co, wf, wo, misses, coll, capt, skips in rows:
        counted = {s: skips.count(s) for s in sorted(set(skips))}
        print(f"| {label} | {pct(cf, 50)} / {pct(cf, 99)} | {pct(co, 50)} / {pct(co, 99)} | {pct(wf, 50)} / {pct(wf, 99)} | "
              f"{pct(wo, 50)} / {pct(wo, 99)} | {misses} | {coll} | {capt}/{args.runs} | {counted or '-'} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
