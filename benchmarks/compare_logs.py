"""Two `hunt bench --log` files of the same seeds side by side: is a change better, or only different?

    python benchmarks/compare_logs.py BEFORE.jsonl AFTER.jsonl

Per cell (scenario kind, obstacle count, method): success and clean success (captured with no collision) before
and after, collisions by kind with the episodes they are in, the mean time with all in the ring, how many
episodes differ at all (any summary field but the wall and CPU times), and the paired test the seeds allow:
of the episodes whose clean success flipped, how many flipped each way, and the two-sided sign test's p (the
chance of a split at least that uneven if the change made no difference). Two runs of 300 episodes at 80 %
differ by several points by chance alone; the flips say more than the two rates do. The same for collisions:
the episodes that have one after and not before, and the other way (contacts are heavy-tailed: a few
episodes hold most of them, so the episodes say more than the count).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import defaultdict

from scipy.stats import binomtest

TIMES = ("wall_time", "cpu_time")
KINDS = ("agent", "obstacle", "wall")


def load(path: str) -> dict[tuple, dict[int, dict]]:
    """cell (kind, obstacles, method) -> seed -> summary."""
    cells: dict[tuple, dict[int, dict]] = defaultdict(dict)
    with open(path) as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                s = json.loads(line)
                cells[(s["kind"], int(s["obstacles"]), s["method"])][int(s["seed"])] = s
            except (ValueError, KeyError, TypeError) as exc:
                raise SystemExit(f"compare_logs: error: {path} line {n} is not a bench summary ({exc})")
    return cells


def collisions(episodes: list[dict]) -> str:
    parts = []
    for kind in KINDS:
        hits = [e.get("collision_kinds", {}).get(kind, 0) for e in episodes]
        parts.append(f"{sum(hits)} ({sum(1 for h in hits if h)})")
    return " / ".join(parts)


def compare(before: dict[int, dict], after: dict[int, dict]) -> dict:
    seeds = sorted(set(before) & set(after))
    old, new = [before[s] for s in seeds], [after[s] for s in seeds]
    pct = lambda rows, key: 100.0 * sum(bool(r[key]) for r in rows) / max(len(rows), 1)
    ring = lambda rows: [r["capture_time"] for r in rows if r["captured"] and r.get("capture_time") is not None]
    lost = sum(1 for a, b in zip(old, new) if a["clean"] and not b["clean"])
    won = sum(1 for a, b in zip(old, new) if not a["clean"] and b["clean"])
    hit = lambda r: bool(r.get("collisions", sum(r.get("collision_kinds", {}).values())))
    new_hits = sum(1 for a, b in zip(old, new) if not hit(a) and hit(b))
    gone_hits = sum(1 for a, b in zip(old, new) if hit(a) and not hit(b))
    differ = sum(1 for a, b in zip(old, new) if {k: v for k, v in a.items() if k not in TIMES}
                 != {k: v for k, v in b.items() if k not in TIMES})
    mean = lambda v: sum(v) / len(v) if v else math.nan
    return {
        "episodes": len(seeds), "unpaired": len(set(before) ^ set(after)),
        "success": (pct(old, "captured"), pct(new, "captured")), "clean": (pct(old, "clean"), pct(new, "clean")),
        "collisions": (collisions(old), collisions(new)), "ring": (mean(ring(old)), mean(ring(new))),
        "differ": differ, "lost": lost, "won": won,
        "p": binomtest(lost, lost + won).pvalue if lost + won else 1.0,
        "new_hits": new_hits, "gone_hits": gone_hits,
        "p_hits": binomtest(new_hits, new_hits + gone_hits).pvalue if new_hits + gone_hits else 1.0,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before")
    ap.add_argument("after")
    args = ap.parse_args(argv)
    try:
        old, new = load(args.before), load(args.after)
    except OSError as exc:
        print(f"compare_logs: error: {exc}", file=sys.stderr)
        return 2
    shared = sorted(set(old) & set(new))
    if not shared:
        print("compare_logs: error: the two logs share no cell (scenario kind, obstacles, method)", file=sys.stderr)
        return 2
    print("| cell | episodes (differ) | success % | clean % | collisions agent / obstacle / wall (episodes) "
          "| all in the ring s | clean lost / won, sign test p | episodes with a collision new / gone, p |")
    print("|---|---|---|---|---|---|---|---|")
    for cell in shared:
        c = compare(old[cell], new[cell])
        name = f"{cell[2]} {cell[0]}-{cell[1]}"
        extra = f", {c['unpaired']} unpaired" if c["unpaired"] else ""
        print(f"| {name} | {c['episodes']} ({c['differ']}{extra}) | {c['success'][0]:.1f} -> {c['success'][1]:.1f} "
              f"| {c['clean'][0]:.1f} -> {c['clean'][1]:.1f} | {c['collisions'][0]} -> {c['collisions'][1]} "
              f"| {c['ring'][0]:.1f} -> {c['ring'][1]:.1f} | {c['lost']} / {c['won']}, {c['p']:.3f} "
              f"| {c['new_hits']} / {c['gone_hits']}, {c['p_hits']:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
