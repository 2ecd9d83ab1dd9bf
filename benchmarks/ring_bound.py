"""What the arena allows: an upper bound on capture that no controller can beat, from the obstacles' motion alone.

The obstacles ignore the agents (they move at constant velocity and bounce off the walls), so their positions
at every tick are known from the scenario. An episode can end captured and clean at tick t only if, at t,
each of the N capture regions (radius within eps_r of r_d, angle within eps_phi of its slot) holds a point
where an agent's disc touches no obstacle and no wall, and t is no earlier than every agent can reach the
ring from its start (at most v_max and a_max from rest; the attitude lag ignored, so this is a lower bound on
the time). This tool finds, per episode, every such tick: for the paper's fixed slots k 2 pi / N (eq. 9) and for a
ring that may turn (slots theta + k 2 pi / N, any one theta). An episode without one cannot be captured
cleanly by any controller, so the share of episodes with one bounds clean success from above; the share of
ticks, and whether any tick after LATE is one, say how long the arena keeps the chance open.

The regions are tested on a grid of points (RADII radii x one point per ANGLE_STEP of angle); a point counts
as clear when its gap is at least -SLACK, half the grid's diagonal, so a clear point between grid points is
never missed (the bound stays a bound; it may only be a little loose). Walls count the same way.

    python benchmarks/ring_bound.py [--scenario moving] [--obstacles 10,20,30,40,50] [--episodes 100] [--seed 0]
        [--gap 0.0] [--hold 0.0] [--mpc] [--workers 2] [--json FILE]

`--hold S`: a point counts only if it stays clear for S seconds more. With S = 3 (`moving_horizon`) it asks what
the safety layer's soft rows ask of an agent at rest: not to stand where an obstacle will pass within 3 s. That
bounds a controller that keeps that rule, not every controller.

Each row also counts the episodes whose longest run of possible ticks (fixed slots) lasts at least 1, 2 and 4 s:
a controller that needs that long to bring its agents in once the slots clear (and keeps `--hold`'s rule) can
capture only in those. The same for a ring that may turn but holds one turn throughout the run (the agents
come in to slots that stay put).

`--mpc` also flies MPC (default parameters, the slots fixed: `ring_turn=false`) on each episode and says, on
the ticks where capture was possible before it captured, how many agents were in the ring and where the others
were: mode and distance from the ring radius (near: under 0.3 m, mid: under 1 m, far; "-angle": in the radial
band, off its slot's angle); and its clean success in all episodes, in those with a run of 1, 2 and 4 s, and in
those without a 1 s run.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import json
import math
from multiprocessing import get_context

import numpy as np

from agent.dynamics import DT, obstacle_tracks
from agent.params import Params
from world.generator import generate

RADII = 9  # radii sampled across the band r_d +- eps_r
ANGLE_STEP = math.radians(0.5)  # angle between sampled points around the ring
LATE = 15.0  # s: "possible after": some tick from then on
WINDOWS = (1.0, 2.0, 4.0)  # s: episodes whose longest run of possible ticks (fixed slots) lasts at least this


def reach_time(distance: float, v_max: float, a_max: float) -> float:
    """The least time to cover `distance` from rest with |a| <= a_max and |v| <= v_max."""
    if distance <= 0:
        return 0.0
    if distance <= v_max * v_max / (2 * a_max):  # v_max not reached
        return math.sqrt(2 * distance / a_max)
    return v_max / a_max + (distance - v_max * v_max / (2 * a_max)) / v_max


def clear_ticks(scenario, v_max: float, a_max: float, gap: float = 0.0, dt: float = DT,
                hold: float = 0.0, thetas: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times, fixed, turning): the ticks from the first one at which every agent can be on the ring to the time
    limit, and at each whether every capture region has a clear point (fixed slots; some turn of the ring).
    `hold` (s): a point counts only if it stays clear from that tick for `hold` seconds more (an agent at rest
    there is not in any obstacle's way over the safety layer's horizon). `thetas`: `turning` is (ticks, one
    per ANGLE_STEP of a slot spacing), whether the ring turned by that much is possible."""
    ring, n = scenario.ring, len(scenario.agents)
    target = np.array(scenario.target.position)
    if scenario.target.motion != "static":
        raise ValueError("ring_bound: a static target only")
    starts = np.array(scenario.agents)
    gaps = np.hypot(*(starts - target).T) - (ring.radius + ring.eps_r)
    t_reach = max(reach_time(float(d), v_max, a_max) for d in gaps)
    steps = int(round(scenario.time_limit / dt))
    held = int(round(hold / dt))
    positions = np.array([o.position for o in scenario.obstacles]).reshape(-1, 2)
    velocities = np.array([o.velocity for o in scenario.obstacles]).reshape(-1, 2)
    radii = np.array([o.radius for o in scenario.obstacles])
    tracks = obstacle_tracks(positions, velocities, radii, scenario.arena, steps + held, dt)  # the simulator's motion
    count = int(round(2 * math.pi / ANGLE_STEP))
    phi = 2 * math.pi * np.arange(count) / count
    rad = np.linspace(ring.radius - ring.eps_r, ring.radius + ring.eps_r, RADII)
    slack = 0.5 * math.hypot(rad[1] - rad[0], (ring.radius + ring.eps_r) * 2 * math.pi / count)
    points = target + np.stack([rad[:, None] * np.cos(phi), rad[:, None] * np.sin(phi)], -1)  # (RADII, count, 2)
    own = scenario.agent_radius + gap
    w, h = scenario.arena
    walls_ok = ((points[..., 0] - own >= -slack) & (w - points[..., 0] - own >= -slack)
                & (points[..., 1] - own >= -slack) & (h - points[..., 1] - own >= -slack))
    spacing = count // n  # one slot spacing in angle samples
    half = int(math.floor(ring.eps_phi / ANGLE_STEP + 1e-9))
    if count % n:
        raise ValueError("ANGLE_STEP must divide a slot spacing")
    first = int(math.ceil(t_reach / dt - 1e-9))
    ticks = np.arange(first, steps + 1)
    fixed, turning = np.zeros(len(ticks), dtype=bool), np.zeros((len(ticks), spacing), dtype=bool)

    def clear_at(k: int) -> np.ndarray:
        centre_gap = np.hypot(*(tracks[k] - target).T) - radii
        near = centre_gap < ring.radius + ring.eps_r + own  # the others cannot reach the band
        d = points[:, :, None, :] - tracks[k][near][None, None]
        return walls_ok & np.all(np.hypot(d[..., 0], d[..., 1]) - radii[near] - own >= -slack, axis=-1)

    ahead = collections.deque((clear_at(k) for k in range(first, first + held)), maxlen=held + 1)
    for i, k in enumerate(ticks):
        ahead.append(clear_at(k + held))  # ticks k .. k + held: clear at all of them
        clear = np.logical_and.reduce(ahead)
        column = clear.any(axis=0)  # (count,): some radius of the band is clear at this angle
        window = np.zeros(count, dtype=bool)  # at angle sample c: some column within +-eps_phi is clear
        for s in range(-half, half + 1):
            window |= np.roll(column, -s)
        per_theta = np.ones(spacing, dtype=bool)
        for slot in range(n):
            per_theta &= window[slot * spacing: (slot + 1) * spacing]
        fixed[i], turning[i] = per_theta[0], per_theta
    return ticks * dt, fixed, turning if thetas else turning.any(axis=1)


def longest_window(possible: np.ndarray, dt: float = DT) -> float:
    """The longest run of consecutive possible ticks, in seconds (0: none). A controller that needs S seconds to
    bring every agent in once the obstacles leave the slots can capture only in an episode with a run of S."""
    best = run = 0
    for flag in possible:
        run = run + 1 if flag else 0
        best = max(best, run)
    return best * dt


def longest_held_window(per_theta: np.ndarray, dt: float = DT) -> float:
    """The longest run of ticks on which one and the same turn of the ring is possible throughout (`clear_ticks`
    with `thetas`): what a turning ring needs that holds its rotation while its agents come in."""
    return max((longest_window(per_theta[:, j], dt) for j in range(per_theta.shape[1])), default=0.0)


def missed(scenario, possible: dict[int, bool]) -> tuple[list[int], dict[str, int], bool]:
    """MPC on `scenario`: on each tick in `possible` (tick -> capture possible) up to its capture, the agents in
    the ring, and where the others were, by mode and distance from the ring radius; and whether MPC captured
    with no collision."""
    from tools.episode import run_mpc
    from world.scoring import members

    ep = run_mpc(scenario, Params(ring_turn=False))  # the fixed slots, whose windows `possible` has
    tr, ring = ep.trace, scenario.ring
    inside, where = [], {}
    for k, t in enumerate(tr.times):
        if not possible.get(int(round(t / DT)), False):
            continue
        d = tr.agents[k] - tr.target[k]
        error = np.abs(np.hypot(d[:, 0], d[:, 1]) - ring.radius)
        ok = members(tr.agents[k], tr.target[k], ring)
        inside.append(int(ok.sum()))
        for i in np.flatnonzero(~ok):
            band = "near" if error[i] < 0.3 else "mid" if error[i] < 1.0 else "far"
            key = f"{tr.modes[k][i]}-{band}" + ("-angle" if error[i] <= ring.eps_r else "")
            where[key] = where.get(key, 0) + 1
    return inside, where, bool(ep.summary["clean"])


def _episode(job: tuple) -> dict:
    kind, m, seed, gap, fly, hold = job
    p = Params()
    scenario = generate(kind, m, 5, seed)
    times, fixed, per_theta = clear_ticks(scenario, p.v_max, p.a_max, gap, hold=hold, thetas=True)  # the controller's own limits
    turning = per_theta.any(axis=1)
    out = {"first": float(times[fixed][0]) if fixed.any() else None, "share": (float(fixed.mean()), float(turning.mean())),
           "after": (bool(fixed[times >= LATE].any()), bool(turning[times >= LATE].any())),
           "longest": longest_window(fixed), "longest_turning": longest_held_window(per_theta)}
    if fly:
        out["inside"], out["where"], out["clean"] = missed(scenario, {int(round(t / DT)): bool(f) for t, f in zip(times, fixed)})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="moving", choices=("static", "moving"))
    ap.add_argument("--obstacles", default="10,20,30,40,50")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--gap", type=float, default=0.0, help="m an agent keeps from obstacles and walls (0: contact-free)")
    ap.add_argument("--hold", type=float, default=0.0, help="s a clear point must stay clear (3: the safety layer's moving_horizon)")
    ap.add_argument("--mpc", action="store_true", help="also fly MPC and say where its agents were when capture was possible")
    ap.add_argument("--workers", type=int, default=2, help="processes (1: in this one)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    rows = []
    late = LATE

    def lasts(episode: dict, seconds: float, run: str = "longest") -> bool:  # its longest run of possible ticks is that long
        return episode[run] >= seconds - 1e-9

    print(f"| obstacles | possible at some tick, fixed slots % / turning % | first possible tick s, fixed (mean) | "
          f"share of ticks possible, fixed / turning % | episodes possible after {late:.0f} s, fixed / turning % | "
          f"episodes with a run of {' / '.join(f'{w:g}' for w in WINDOWS)} s possible, fixed % | "
          "the same, a turning ring held at one turn % |"
          + (" MPC: agents in the ring on them (mean) | where the others were (share) | MPC clean %: all / "
             f"with a run of {' / '.join(f'{w:g}' for w in WINDOWS)} s / without a {WINDOWS[0]:g} s run |" if args.mpc else ""))
    print("|---|---|---|---|---|---|---|" + ("---|---|---|" if args.mpc else ""))
    with get_context("spawn").Pool(args.workers) if args.workers > 1 else contextlib.nullcontext() as pool:
        for m in (int(x) for x in args.obstacles.split(",")):
            jobs = [(args.scenario, m, seed, args.gap, args.mpc, args.hold) for seed in range(args.seed, args.seed + args.episodes)]
            eps = pool.map(_episode, jobs) if pool is not None else [_episode(job) for job in jobs]
            ok = [e["first"] for e in eps if e["first"] is not None]
            row = {"scenario": args.scenario, "obstacles": m, "episodes": args.episodes, "seed": args.seed, "gap": args.gap, "hold": args.hold,
                   "possible_fixed": len(ok) / args.episodes,
                   "possible_turning": float(np.mean([e["share"][1] > 0 for e in eps])),
                   "first_possible_fixed_mean": float(np.mean(ok)) if ok else None,
                   "share_fixed": float(np.mean([e["share"][0] for e in eps])),
                   "share_turning": float(np.mean([e["share"][1] for e in eps])),
                   "possible_after_late_fixed": float(np.mean([e["after"][0] for e in eps])),
                   "possible_after_late_turning": float(np.mean([e["after"][1] for e in eps])), "late": late,
                   "longest_window_fixed_mean": float(np.mean([e["longest"] for e in eps])),
                   "window_at_least_fixed": {f"{w:g}": float(np.mean([lasts(e, w) for e in eps])) for w in WINDOWS},
                   "longest_window_turning_mean": float(np.mean([e["longest_turning"] for e in eps])),
                   "window_at_least_turning": {f"{w:g}": float(np.mean([lasts(e, w, "longest_turning") for e in eps]))
                                               for w in WINDOWS}}
            extra = ""
            if args.mpc:
                inside = sum((e["inside"] for e in eps), [])
                where: dict[str, int] = {}
                for e in eps:
                    for key, v in e["where"].items():
                        where[key] = where.get(key, 0) + v
                total = max(sum(where.values()), 1)
                row["mpc_in_ring_mean"] = float(np.mean(inside)) if inside else None
                row["mpc_missing"] = {k: v / total for k, v in sorted(where.items(), key=lambda kv: -kv[1])}
                top = ", ".join(f"{k} {100 * v:.0f}" for k, v in list(row["mpc_missing"].items())[:5])

                def clean_share(chosen):
                    picked = [e["clean"] for e in chosen]
                    return float(np.mean(picked)) if picked else None

                row["mpc_clean"] = clean_share(eps)
                row["mpc_clean_with_window"] = {f"{w:g}": clean_share([e for e in eps if lasts(e, w)]) for w in WINDOWS}
                row["mpc_clean_without_window"] = clean_share([e for e in eps if not lasts(e, WINDOWS[0])])
                shares = [row["mpc_clean"], *row["mpc_clean_with_window"].values(), row["mpc_clean_without_window"]]
                pct = ["-" if v is None else f"{100 * v:.0f}" for v in shares]
                extra = f" {row['mpc_in_ring_mean'] or 0:.2f} | {top} | {pct[0]} / {' / '.join(pct[1:-1])} / {pct[-1]} |"
            rows.append(row)
            mean = "-" if not ok else f"{np.mean(ok):.1f}"
            print(f"| {m} | {100 * row['possible_fixed']:.0f} / {100 * row['possible_turning']:.0f} | {mean} | "
                  f"{100 * row['share_fixed']:.0f} / {100 * row['share_turning']:.0f} | "
                  f"{100 * row['possible_after_late_fixed']:.0f} / {100 * row['possible_after_late_turning']:.0f} | "
                  + " / ".join(f"{100 * v:.0f}" for v in row["window_at_least_fixed"].values()) + " | "
                  + " / ".join(f"{100 * v:.0f}" for v in row["window_at_least_turning"].values()) + " |" + extra,
                  flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
