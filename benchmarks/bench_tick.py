"""Time one control tick (all agents: prepare + act, in priority order), one agent's own part of it, and the
cost grid alone.

    python benchmarks/bench_tick.py [--seeds 3] [--ticks 150] [--clock wall|cpu] [--param NAME=VALUE ...]

A tick is timed on real episodes (the first --ticks ticks of seeds 0..--seeds-1), so the mix of encircling
and planning agents is the real one. "one agent" is what an agent process computes for itself each tick: its
own forecast (joint prediction, cost grid when it plans), prepare and act; every agent is timed alone, as if
no other agent shared its forecast (the episodes are the same). "grid" is Algorithm 1 plus one agent's plan
from scratch: the occupancy of all layers, the wavefront, the backward pass and the path. The core is warmed
up first, as an agent process is before it announces itself. `--clock cpu` times with this thread's CPU
time instead of the wall clock: on a machine that others load, it leaves out the waits for a core.
"""

from __future__ import annotations

import argparse
import time

CLOCK = time.perf_counter

import numpy as np

from agent import planner
from agent.hunter import Forecast, ForecastCache, Hunter
from agent.params import ParamError, Params, parse_overrides
from agent.process import warm_up
from coordinator.table import ReservationTable
from world.generator import generate
from world.sim import Simulator


def tick_times(kind: str, m: int, seeds: int, ticks: int, params: Params, alone: bool = False) -> list[float]:
    """Seconds per tick (all agents sharing one forecast), or with `alone` per agent and tick (each its own)."""
    out = []
    for seed in range(seeds):
        sim = Simulator(generate(kind, m, 5, seed))
        shared, table = ForecastCache(), ReservationTable()
        world = sim.state()
        hunters = [Hunter(int(a), params, ForecastCache() if alone else shared) for a in world.agent_ids]
        for _ in range(ticks):
            t0 = CLOCK()
            intents = []
            for h in hunters:
                intents.append((h, h.prepare(world), CLOCK()))
            intents.sort(key=lambda hi: hi[1].priority)
            setpoints, spent = {}, {}
            for h, intent, _ in intents:
                t1 = CLOCK()
                setpoints[h.agent_id] = h.act(world, intent, table).setpoint
                spent[h.agent_id] = CLOCK() - t1
            if alone:  # prepare's share: the time since the previous agent's prepare ended
                marks = [t0] + [t for _, _, t in sorted(intents, key=lambda hi: hi[2])]
                out += [spent[h.agent_id] + (t - before) for (h, _, t), before in zip(sorted(intents, key=lambda hi: hi[2]), marks)]
            else:
                out.append(CLOCK() - t0)
            world = sim.step(setpoints)
    return out


def grid_times(kind: str, m: int, p: Params, repeats: int = 50) -> list[float]:
    """Algorithm 1 and one agent's planning from scratch: both occupancies, the wavefront, the backward pass."""
    w = Simulator(generate(kind, m, 5, 0)).state()
    h = Hunter(0, p)
    phi_d = h.assignment(w)
    out = []
    for _ in range(repeats):
        t0 = CLOCK()
        fc = Forecast.build(w, phi_d, p)
        cost = fc.cell_costs()
        start = fc.grid.cell_of(w.agent_states[0, 0:2])
        planner.plan(cost, np.zeros(cost.shape, dtype=bool), start, fc.goal_cell(0), p.j_t, p.j_s, p.connectivity)
        out.append(CLOCK() - t0)
    return out


def ms(values: list[float], q: float) -> float:
    return 1000 * float(np.quantile(values, q))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--ticks", type=int, default=150)
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall")
    args = ap.parse_args()
    global CLOCK
    CLOCK = time.thread_time if args.clock == "cpu" else time.perf_counter
    try:
        params = Params().with_overrides(parse_overrides(args.param))
    except ParamError as e:
        ap.error(str(e))
    warm_up(params)  # as an agent process does before it announces itself: kernels loaded, gains cached
    rows = []
    for kind in ("static", "moving"):
        for m in (10, 50):
            rows.append((f"tick, 5 agents, {kind} {m}", tick_times(kind, m, args.seeds, args.ticks, params)))
    for kind in ("static", "moving"):
        for m in (10, 50):
            rows.append((f"one agent alone, {kind} {m}", tick_times(kind, m, args.seeds, args.ticks, params, alone=True)))
    for kind in ("static", "moving"):
        for m in (10, 50):
            rows.append((f"cost grid alone, {kind} {m}", grid_times(kind, m, params)))
    print("| case | median (ms) | p90 (ms) | p99 (ms) | max (ms) |")
    print("|---|---|---|---|---|")
    for name, t in rows:
        print(f"| {name} | {ms(t, .5):.2f} | {ms(t, .9):.2f} | {ms(t, .99):.2f} | {1000 * max(t):.2f} |")


if __name__ == "__main__":
    main()
