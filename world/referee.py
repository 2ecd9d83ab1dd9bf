"""When an episode ends and what it scored: the one rule every clock uses (in-process, lockstep, realtime).

The episode runs until capture plus `hold` seconds (to see the ring kept), or the time limit. Capture is eq. 9's,
the slots fixed at k 2 pi / N, or with `turning` (a swarm whose formation may turn, `ring_turn`) the ring turned
by any one angle; the summary scores both either way, and says which ended it (`capture_criterion`).
"""

from __future__ import annotations

from agent.messages import Setpoint
from world.messages import WorldState
from world.scenario import Scenario
from world.scoring import Scorer


class Referee:
    def __init__(self, scenario: Scenario, method: str = "mpc", hold: float = 0.0, time_limit: float | None = None,
                 turning: bool = False) -> None:
        self.scenario = scenario
        self.method = method
        self.hold = hold
        self.turning = turning
        self.limit = scenario.time_limit if time_limit is None else time_limit
        self.scorer = Scorer(hold, turning)
        self.mode_ticks: dict[str, int] = {}
        self.held_ticks = self.held_in_ring = 0
        self.over = False
        self.last_time = 0.0

    def judge_on(self, turning: bool) -> None:
        """What ends the episode, set before its first tick: a world learns it from the agents' hellos."""
        self.turning = self.scorer.turning = turning

    def start(self, world: WorldState) -> None:
        self.scorer.update(world)
        self.last_time = world.time
        self.over = world.time >= self.limit - 1e-9

    def answered(self, setpoints: dict[int, Setpoint]) -> None:
        """The setpoints the world integrates this tick (for the share of ticks spent in each mode)."""
        for sp in setpoints.values():
            self.mode_ticks[sp.mode] = self.mode_ticks.get(sp.mode, 0) + 1

    def update(self, world: WorldState) -> bool:
        """Score the new state; True when the episode is over."""
        s = self.scorer
        s.update(world)
        self.last_time = world.time
        captured = s.capture_time_turning if self.turning else s.capture_time
        if captured is not None:
            if world.time - captured >= self.hold - 1e-9:
                self.over = True
                return True
            self.held_ticks += 1
            self.held_in_ring += s.in_turned_ring_now if self.turning else s.in_ring_now
        self.over = world.time >= self.limit - 1e-9
        return self.over

    def summary(self, wall_time: float) -> dict:
        summary = self.scorer.summary()
        total = max(sum(self.mode_ticks.values()), 1)
        summary.update(
            agents=len(self.scenario.agents),
            obstacles=len(self.scenario.obstacles),
            method=self.method,
            capture_criterion="turned" if self.turning else "fixed",
            seed=self.scenario.seed,
            scenario=self.scenario.name,
            sim_time=round(self.last_time, 6),
            mode_share={m: round(c / total, 4) for m, c in sorted(self.mode_ticks.items())},
            wall_time=round(wall_time, 3),
        )
        if self.hold > 0:
            summary["held_in_ring"] = round(self.held_in_ring / self.held_ticks, 4) if self.held_ticks else None
        return summary
