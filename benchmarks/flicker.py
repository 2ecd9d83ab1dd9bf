"""How often a planning agent's input flickers: it is told the other way for a tick or two and back.

Per planning agent and tick, the input is the acceleration its setpoint asks for (after the safety layer, what
the drone is told). A flicker is a run of at most `--longest` ticks (default 2: one planner layer, what a plan
flown for two ticks, `plan_every=2`, flickers for) whose inputs are opposite (cosine below -0.5) to the inputs
of the tick before and the tick after the run, those two agreeing (cosine above 0.5), all at least LEAST
m/s^2: a route that turns round and back, or a plan that goes, waits, goes again (the tracker accelerates,
brakes, accelerates). `--longest 1` is the count docs/results.md gave before 2026-12-23 (one tick only).
`route` counts the ticks whose planned path's first move (the first waypoint off its start within HEAD
layers) flickers the same way.

    python benchmarks/flicker.py [--scenario static,moving] [--obstacles 10,30,50] [--episodes 10] [--seed 0]
        [--param NAME=VALUE ...] [--workers 2] [--longest 2]

Prints, per cell, the planning ticks, the flickers among them (count and share) and the episodes' success.
"""

from __future__ import annotations

import argparse
from multiprocessing import get_context

import numpy as np

from agent.params import ParamError, Params, parse_overrides

HEAD = 3  # layers of the path searched for its first move
LEAST = 0.3  # m/s^2: an input smaller than this has no direction to flicker


def heading(path: np.ndarray) -> np.ndarray | None:
    """Unit vector of the path's first move, or None if it stays put for HEAD layers."""
    for k in range(1, min(HEAD + 1, len(path))):
        d = path[k] - path[0]
        n = float(np.hypot(*d))
        if n > 1e-9:
            return d / n
    return None


def flickers(headings: list, longest: int = 2) -> int:
    """Reversals for at most `longest` ticks and back in a sequence of unit vectors (None: not planning, or no
    direction): each counted once."""
    count = 0
    for n in range(1, longest + 1):
        for k in range(1, len(headings) - n):
            a, run, c = headings[k - 1], headings[k:k + n], headings[k + n]
            if a is None or c is None or any(b is None for b in run) or a @ c <= 0.5:
                continue
            if all(b @ a < -0.5 and b @ c < -0.5 for b in run) and all(b @ run[0] > 0.5 for b in run):
                count += 1
    return count


def episode(job: tuple) -> dict:
    kind, obstacles, seed, overrides, longest = job
    from agent.dynamics import setpoint_to_acceleration
    from tools.episode import run_mpc
    from world.generator import generate

    headings: dict[int, list] = {}
    inputs: dict[int, list] = {}

    def observe(world, intent, action):
        sp = action.setpoint
        planned = sp.mode == "plan" and intent.mode == "plan"
        headings.setdefault(sp.agent_id, []).append(heading(action.path) if planned else None)
        u = setpoint_to_acceleration(sp.roll, sp.pitch)
        n = float(np.hypot(*u))
        inputs.setdefault(sp.agent_id, []).append(u / n if planned and n >= LEAST else None)

    summary = run_mpc(generate(kind, obstacles, 5, seed), Params().with_overrides(overrides), observe=observe).summary
    return {"planning": sum(v is not None for us in inputs.values() for v in us),
            "flickers": sum(flickers(us, longest) for us in inputs.values()),
            "route": sum(flickers(hs, longest) for hs in headings.values()), "captured": summary["captured"],
            "collisions": summary["collisions"]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="static,moving")
    p.add_argument("--obstacles", default="10,30,50")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--longest", type=int, default=2, help="ticks a reversal may last and still count (default 2)")
    a = p.parse_args()
    try:
        overrides = parse_overrides(a.param)
        counts = [int(n) for n in a.obstacles.split(",")]
    except ValueError as e:  # a ParamError is one too
        p.error(str(e) if isinstance(e, ParamError) else f"--obstacles: {e}")
    if a.episodes < 1 or a.workers < 1 or a.longest < 1 or not set(a.scenario.split(",")) <= {"static", "moving"}:
        p.error("--episodes, --workers and --longest must be at least 1, --scenario static, moving or both")
    cells = [(k, n) for k in a.scenario.split(",") for n in counts]
    jobs = [(k, n, a.seed + e, overrides, a.longest) for k, n in cells for e in range(a.episodes)]
    with get_context("spawn").Pool(a.workers) as pool:
        results = pool.map(episode, jobs)
    print("| cell | planning ticks | flickers | share % | of them the route | success % | collisions |")
    print("|---|---|---|---|---|---|---|")
    for i, (k, n) in enumerate(cells):
        rows = results[i * a.episodes:(i + 1) * a.episodes]
        planning, flick = sum(r["planning"] for r in rows), sum(r["flickers"] for r in rows)
        print(f"| {k}-{n} | {planning} | {flick} | {100 * flick / max(planning, 1):.1f} | {sum(r['route'] for r in rows)} | "
              f"{100 * sum(r['captured'] for r in rows) / len(rows):.0f} | {sum(r['collisions'] for r in rows)} |")


if __name__ == "__main__":
    main()
