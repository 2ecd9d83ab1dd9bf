"""The figures of docs/deploy.md: each fault of a real flight in the rehearsal (`hunt sim --rehearsal`), what the
drones did, from the simulated drones' own record (`--trace`) and the JSON line.

    python benchmarks/rehearsal.py [--runs N]

Prints one line per case and run: capture, collisions (world-scored and physical), how each drone's flight
ended and, for the faults, the times that docs/deploy.md promises (still within, landed within, fell after).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import tempfile

HUNT = [os.path.join(os.path.dirname(sys.executable), "hunt")]
SMALL = ["--agents", "3", "--obstacles", "5", "--seed", "0"]
CASES = {
    "hunt": SMALL + ["--heading", "cf1=30"],
    "world killed": SMALL + ["--inject", "kill:world@9s"],
    "agent killed": SMALL + ["--inject", "kill:agent:1@8s"],
    "occluded 1 s": SMALL + ["--inject", "occlude:cf2@8s+1s"],
    "occluded 4 s": SMALL + ["--inject", "occlude:cf2@8s+4s"],
    "hostile 2 s": SMALL + ["--inject", "bad:agent:0@7s"],
    "bridge killed": ["--agents", "2", "--obstacles", "0", "--seed", "0", "--inject", "kill:radio@7s"],
    "5 agents, one killed": ["--agents", "5", "--obstacles", "10", "--seed", "0", "--inject", "kill:agent:2@8s"],
}


def still_from(rows, name, after, speed=0.1):
    m = [(float(r["time"]), math.hypot(float(r["vx"]), float(r["vy"]))) for r in rows if r["name"] == name and float(r["time"]) >= after]
    return next(t for t, _ in m if all(v < speed for t2, v in m if t2 >= t))


def one(case: str, flags: list[str]) -> str:
    with tempfile.TemporaryDirectory() as tmp:
        trace = os.path.join(tmp, "trace.csv")
        p = subprocess.run(HUNT + ["sim", "--rehearsal", "--json", "--trace", trace, *flags], capture_output=True, text=True)
        r = json.loads([l for l in p.stdout.splitlines() if l.startswith("{")][-1])
        rows = list(csv.DictReader(open(trace)))
    fl = r["flights"]
    out = [f"{case}: captured {r.get('captured')} at {r.get('capture_time')} s, collisions {r.get('collisions')} "
           f"(physical {sum(f['collisions'] for f in fl)}), flights " + ", ".join(f"{f['name']} {f['end']} {f['time']}" for f in fl)]
    if r["injected"]:
        t = r["injected"][0]["time"]
        if case in ("world killed", "agent killed", "5 agents, one killed"):
            names = [f["name"] for f in fl] if case == "world killed" else ["cf1" if case == "agent killed" else "cf2"]
            out.append("still (<0.1 m/s) after " + ", ".join(f"{n} {still_from(rows, n, t) - t:.2f} s" for n in names)
                       + "; landed after " + ", ".join(f"{f['name']} {f['time'] - t:.2f} s" for f in fl if f["name"] in names))
        if case == "bridge killed":
            out.append("fell after " + ", ".join(f"{f['name']} {f['time'] - t:.2f} s" for f in fl))
        if case.startswith("occluded"):
            cf2 = next(f for f in fl if f["name"] == "cf2")
            out.append(f"cf2 {'landed after %.2f s' % (cf2['time'] - t) if cf2['time'] < t + 6 else 'flew on'}")
        if case == "hostile 2 s":
            out.append(f"{r['hostile_setpoints']} sent, cf0 refused {r['radio']['radio']['cf0']['refused']}, "
                       f"max tilt reaching a drone {max(f['max_tilt'] for f in fl)} deg")
    return "; ".join(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--case", action="append", choices=list(CASES))
    a = ap.parse_args()
    for case in a.case or CASES:
        for _ in range(a.runs):
            print(one(case, CASES[case]), flush=True)


if __name__ == "__main__":
    main()
