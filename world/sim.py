"""The simulated world: integrates each agent from the Crazyflie setpoint it sent, moves the target and the
obstacles, and publishes the world state. Its interface is the one a motion-capture source will have:
`state()`, `step(setpoints) -> state`, plus `time`.

Agents are integrated with the same drone model the agents use (agent.dynamics: the physics, shared so there
is one copy of it), driven through the same setpoint conversion the radio would send. An agent that sent no
setpoint for a tick holds its last one (at the start: level attitude).
"""

from __future__ import annotations

import numpy as np

from agent.dynamics import ALPHA, DT, setpoint_to_acceleration, step
from agent.messages import Setpoint
from world.messages import WorldState
from world.scenario import Scenario, target_state

TARGET_KEEP_OUT_MARGIN = 0.3  # m beyond the ring + agent radius that a constant-velocity target keeps from the walls


class Simulator:
    def __init__(self, scenario: Scenario, dt: float = DT, alpha: float = ALPHA) -> None:
        self.scenario = scenario
        self.dt = dt
        self.alpha = alpha
        n = len(scenario.agents)
        self.agent_ids = np.arange(n, dtype=np.int64)
        self.agents = np.zeros((n, 6))
        self.agents[:, 0:2] = np.asarray(scenario.agents, dtype=float)
        self.agent_radii = np.full(n, scenario.agent_radius)
        self.inputs = np.zeros((n, 2))
        self.obstacle_positions = np.array([o.position for o in scenario.obstacles], dtype=float).reshape(-1, 2)
        self.obstacle_velocities = np.array([o.velocity for o in scenario.obstacles], dtype=float).reshape(-1, 2)
        self.obstacle_radii = np.array([o.radius for o in scenario.obstacles], dtype=float)
        ring = scenario.ring
        self.target_keep_out = ring.radius + ring.eps_r + scenario.agent_radius + TARGET_KEEP_OUT_MARGIN
        self.tick = 0

    @property
    def time(self) -> float:
        return self.tick * self.dt

    def state(self) -> WorldState:
        tp, tv, ta = target_state(self.scenario.target, self.time, self.scenario.arena, self.target_keep_out)
        return WorldState(
            tick=self.tick,
            time=self.time,
            arena=tuple(self.scenario.arena),
            ring=self.scenario.ring,
            target_position=tp,
            target_velocity=tv,
            target_acceleration=ta,
            obstacle_positions=self.obstacle_positions.copy(),
            obstacle_velocities=self.obstacle_velocities.copy(),
            obstacle_radii=self.obstacle_radii.copy(),
            agent_ids=self.agent_ids.copy(),
            agent_states=self.agents.copy(),
            agent_radii=self.agent_radii.copy(),
        )

    def apply(self, setpoints: dict[int, Setpoint]) -> None:
        """Take the setpoints for this tick; agents without one keep their last input."""
        for i, agent_id in enumerate(self.agent_ids):
            sp = setpoints.get(int(agent_id))
            if sp is not None:
                self.inputs[i] = setpoint_to_acceleration(sp.roll, sp.pitch)

    def step(self, setpoints: dict[int, Setpoint]) -> WorldState:
        self.apply(setpoints)
        self.agents = step(self.agents, self.inputs, self.dt, self.alpha)
        self._move_obstacles()
        self.tick += 1
        return self.state()

    def _move_obstacles(self) -> None:
        if not len(self.obstacle_radii):
            return
        p = self.obstacle_positions + self.dt * self.obstacle_velocities
        v = self.obstacle_velocities
        r = self.obstacle_radii[:, None]
        size = np.asarray(self.scenario.arena, dtype=float)[None, :]
        low = p - r < 0
        high = p + r > size
        p = np.where(low, 2 * r - p, p)
        p = np.where(high, 2 * (size - r) - p, p)
        v = np.where(low & (v < 0) | high & (v > 0), -v, v)
        self.obstacle_positions, self.obstacle_velocities = p, v

    def remove_agent(self, agent_id: int) -> None:
        keep = self.agent_ids != agent_id
        self.agent_ids, self.agents = self.agent_ids[keep], self.agents[keep]
        self.agent_radii, self.inputs = self.agent_radii[keep], self.inputs[keep]
