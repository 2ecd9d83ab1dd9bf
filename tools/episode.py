"""One episode in one process (the architecture's "in-process" clock): the world, then every agent in
priority order with a local reservation table, tick after tick. The distributed runtime makes the same calls
across processes and is tested against this loop."""

from __future__ import annotations

import time as wallclock
from dataclasses import dataclass, field


from agent.hunter import ForecastCache, Hunter
from agent.orca import OrcaParams, OrcaSwarm
from agent.params import Params
from coordinator.table import ReservationTable
from world.scenario import Scenario
from world.referee import Referee
from world.sim import Simulator


@dataclass
class Trace:
    """What a plot needs: per tick, positions of everything and each agent's mode."""

    times: list = field(default_factory=list)
    agents: list = field(default_factory=list)  # (N, 2) per tick
    states: list = field(default_factory=list)  # (N, 6) per tick: x, y, vx, vy, ax, ay
    target: list = field(default_factory=list)
    obstacles: list = field(default_factory=list)
    modes: list = field(default_factory=list)  # list of mode strings per tick

    def add(self, world, modes) -> None:
        self.times.append(world.time)
        self.agents.append(world.agent_states[:, 0:2].copy())
        self.states.append(world.agent_states.copy())
        self.target.append(world.target_position.copy())
        self.obstacles.append(world.obstacle_positions.copy())
        self.modes.append(modes)


@dataclass
class Episode:
    summary: dict
    trace: Trace
    scenario: Scenario


def run_mpc(scenario: Scenario, params: Params = Params(), hold: float = 0.0, time_limit: float | None = None,
            observe=None) -> Episode:
    """Run until capture (plus `hold` seconds, to see the ring kept) or the time limit. `observe(world, intent,
    action)`, if given, sees every agent's intent and action each tick (benchmarks/flicker.py)."""
    cache = ForecastCache()
    table = ReservationTable()
    hunters: list[Hunter] = []

    def decide(world):
        if not hunters:
            hunters.extend(Hunter(int(a), params, cache) for a in world.agent_ids)
        intents = [(h, h.prepare(world)) for h in hunters]
        intents.sort(key=lambda hi: hi[1].priority)
        setpoints = {}
        for h, intent in intents:
            action = h.act(world, intent, table)
            setpoints[h.agent_id] = action.setpoint
            if observe is not None:
                observe(world, intent, action)
        return {h.agent_id: setpoints[h.agent_id] for h in hunters}

    return _run(scenario, params, decide, "mpc", hold, time_limit)


def run_orca(scenario: Scenario, params: Params = Params(), hold: float = 0.0, time_limit: float | None = None,
             orca: OrcaParams = OrcaParams()) -> Episode:
    """The ORCA baseline (agent/orca.py) on the same world, setpoints and scoring as `run_mpc`."""
    swarm: list[OrcaSwarm] = []

    def decide(world):
        if not swarm:
            swarm.append(OrcaSwarm(world, params, orca))
        return swarm[0].step(world)

    return _run(scenario, params, decide, "orca", hold, time_limit)


def _run(scenario: Scenario, params: Params, decide, method: str, hold: float, time_limit: float | None) -> Episode:
    """The loop both methods share; `decide(world)` gives one setpoint per agent id, in agent order. The end of
    the episode and its summary are the Referee's, as in the distributed world."""
    started = wallclock.perf_counter()
    sim = Simulator(scenario, dt=params.dt, alpha=params.alpha)
    referee = Referee(scenario, method, hold, time_limit, turning=method == "mpc" and params.ring_turn)
    trace = Trace()
    world = sim.state()
    referee.start(world)
    while not referee.over:
        setpoints = decide(world)
        referee.answered(setpoints)
        trace.add(world, [sp.mode for sp in setpoints.values()])
        world = sim.step(setpoints)
        referee.update(world)
    trace.add(world, trace.modes[-1] if trace.modes else [])
    return Episode(referee.summary(wallclock.perf_counter() - started), trace, scenario)
