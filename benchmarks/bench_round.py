"""The planning round's critical path: what a tick takes when every agent has a core of its own.

    python benchmarks/bench_round.py [--agents 5,10,20,50] [--kind static] [--obstacles 10] [--seeds 2] [--ticks 150]

Each agent computes for itself, as in its own process (its own forecast), on real episodes (the first --ticks
ticks of seeds 0..--seeds-1, in-process). A round's turns are granted one after another in priority order once
every member has sent its first op (after its prepare), so with one core per agent a tick's compute takes

    critical = max over agents of prepare + the planners' turns one after another (each `_plan`: turn, cost
               grid, footprints, plan, claim) + max over agents of the rest of act (tracking, beta, safety)

Times are this thread's CPU time (a loaded machine's waits for a core left out). Prints per size: planners per
tick, the critical path and the turns' share of it (median, p99, max), and the whole swarm's CPU per tick (what
one shared core would spend). Network hops are not in it: add one coordinator round trip per turn.

`--concurrent` measures a protocol we do not run (docs/benchmarks.md, stop 41): every planner plans at once
against the non-planners' paths alone, the claims are booked in priority order, and a claim that comes within
a better-ranked booked path's footprint is refused and planned again around the booked ones, one after
another. Its critical path is the slowest first plan plus the second plans in turn; the episodes differ (so
do their planners) from the protocol's.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from agent.hunter import ForecastCache, Hunter
from agent.params import Params
from agent.planner import Turn, conflicts
from agent.process import warm_up
from coordinator.table import ReservationTable
from world.generator import generate
from world.sim import Simulator

CLOCK = time.thread_time


class ConcurrentTable(ReservationTable):
    """The in-process table of `--concurrent`: a planner's first turn of a round shows it no claims; its claim
    is refused if it comes within `footprint` cells of a better-ranked booked one at a layer after the first
    (what planning around it would have kept clear); a second turn shows every better-ranked claim. Records
    each plan's CPU (turn to claim) in `plans`: (round, agent, first?, seconds)."""

    def __init__(self, footprint: int) -> None:
        super().__init__()
        self.footprint, self.plans, self._first, self._since = footprint, [], {}, {}

    def turn(self, round_id, agent_id, priority):
        if not self._enter(round_id):
            return None
        if (round_id, agent_id) in self._first:
            self._first[round_id, agent_id] = False
            return super().turn(round_id, agent_id, priority)
        self._first[round_id, agent_id] = True
        self._since[agent_id] = CLOCK()
        return Turn((), tuple(sorted(self._priorities.values())))

    def claim(self, round_id, agent_id, priority, cells):
        first = self._first.get((round_id, agent_id), False)
        self.plans.append((round_id, agent_id, first, CLOCK() - self._since.get(agent_id, CLOCK())))
        self._since[agent_id] = CLOCK()
        cells = np.asarray(cells, dtype=np.int64)
        if first:
            for c in self.claims(round_id, before=tuple(priority)):
                n = min(len(cells), len(c.cells))
                if conflicts(cells, c.cells) or (n > 1 and (np.abs(cells[1:n] - c.cells[1:n]).max(axis=1) <= self.footprint).any()):
                    return False
        return super().claim(round_id, agent_id, priority, cells)


def timed_plan(hunter: Hunter, spent: list[float]):
    plan = hunter._plan

    def wrapper(*args):
        t0 = CLOCK()
        try:
            return plan(*args)
        finally:
            spent.append(CLOCK() - t0)
    return wrapper


def rounds(n: int, kind: str, m: int, seeds: int, ticks: int, params: Params,
           concurrent: bool = False) -> list[tuple]:
    """Per tick: (planners, critical path s, the turns' part of it s, the swarm's CPU s, plans made, the planners'
    CPU s)."""
    out = []
    for seed in range(seeds):
        sim = Simulator(generate(kind, m, n, seed))
        table = ConcurrentTable(params.footprint) if concurrent else ReservationTable()
        world = sim.state()
        hunters = [Hunter(int(a), params, ForecastCache()) for a in world.agent_ids]
        turns: dict[int, list[float]] = {h.agent_id: [] for h in hunters}
        for h in hunters:
            h._plan = timed_plan(h, turns[h.agent_id])
        for _ in range(ticks):
            prepared = []
            for h in hunters:
                t0 = CLOCK()
                prepared.append((h, h.prepare(world), CLOCK() - t0))
            prepared.sort(key=lambda hit: hit[1].priority)
            setpoints, turn_times, rest = {}, [], []
            for h, intent, _ in prepared:
                before = len(turns[h.agent_id])
                t0 = CLOCK()
                setpoints[h.agent_id] = h.act(world, intent, table).setpoint
                spent = CLOCK() - t0
                turn = sum(turns[h.agent_id][before:])
                if len(turns[h.agent_id]) > before:
                    turn_times.append(turn)
                rest.append(spent - turn)
            own = [p for _, _, p in prepared]
            chain, plans = sum(turn_times), len(turn_times)
            if concurrent:
                mine = [(first, spent) for r, _, first, spent in table.plans if r == world.tick]
                firsts = [spent for first, spent in mine if first]
                chain = (max(firsts) if firsts else 0.0) + sum(spent for first, spent in mine if not first)
                plans = len(mine)
            critical = max(own) + chain + max(rest)
            out.append((len(turn_times), critical, chain, sum(own) + sum(turn_times) + sum(rest), plans, sum(turn_times)))
            world = sim.step(setpoints)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--agents", default="5,10,20,50")
    ap.add_argument("--kind", default="static")
    ap.add_argument("--obstacles", type=int, default=10)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--ticks", type=int, default=150)
    ap.add_argument("--concurrent", action="store_true", help="planners plan at once, refused claims again in turn")
    args = ap.parse_args()
    params = Params()
    warm_up(params)
    print("| agents | planners per tick (mean / max) | critical path median / p99 / max (ms) | "
          "of it the turns, median / p99 (ms) | one turn, median (ms) | the swarm's CPU per tick, median (ms) | "
          "plans per planner |")
    print("|---|---|---|---|---|---|---|")
    for n in map(int, args.agents.split(",")):
        r = np.asarray(rounds(n, args.kind, args.obstacles, args.seeds, args.ticks, params, args.concurrent))
        planners, critical, turns, total, plans, planning = r.T
        per_turn = planning[planners > 0] / planners[planners > 0]
        q = lambda a, p: 1e3 * float(np.quantile(a, p)) if len(a) else float("nan")
        print(f"| {n} | {planners.mean():.1f} / {int(planners.max())} | {q(critical, .5):.2f} / {q(critical, .99):.2f} / "
              f"{1e3 * critical.max():.2f} | {q(turns, .5):.2f} / {q(turns, .99):.2f} | {q(per_turn, .5):.2f} | "
              f"{q(total, .5):.2f} | {plans.sum() / max(planners.sum(), 1):.2f} |", flush=True)


if __name__ == "__main__":
    main()
