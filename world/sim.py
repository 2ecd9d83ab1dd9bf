"""The simulated world: integrates each agent from the Crazyflie setpoint it sent, moves the target and the
obstacles, and publishes the world state. A `world.source.WorldSource`, as the motion-capture source is.

Agents are integrated with the same drone model the agents use (agent.dynamics: the physics, shared so there
is one copy of it), driven through the same setpoint conversion the radio would send. A silent drone does what
the firmware does with the last command it got: it holds it, levels after `WATCHDOG_LEVEL_S` and stops its
motors after `WATCHDOG_STOP_S` (it falls and is gone), unless it is told to hover: then it is held as the radio
bridge holds a drone of a silent or dead agent, the firmware's hover (`agent.dynamics.hover_input`) with its
velocity ramped down from where the hold began (`hold_velocity`). What a drone cannot do is clamped (a combined
tilt beyond MAX_TILT_DEG; any yaw rate: the model holds yaw) and counted in `clamped`.
"""

from __future__ import annotations

import math

import numpy as np

from agent.dynamics import (ALPHA, DT, MAX_TILT_DEG, WATCHDOG_LEVEL_S, WATCHDOG_STOP_S, bounce, clamp_tilt, hold_velocity,
                            hover_input, setpoint_to_acceleration, step)
from agent.messages import Setpoint
from world.basis import Basis
from world.messages import WorldState
from world.scenario import Scenario, target_state

TARGET_KEEP_OUT_MARGIN = 0.3  # m beyond the ring + agent radius that a constant-velocity target keeps from the walls
LAND_AFTER = 3.0  # s a drone hovers without its agent before it lands and leaves the arena
HOLD_STEP = 0.01  # s: the rate a held drone's hover loop is integrated at (the firmware's runs at 100 Hz and more)


class Simulator:
    """Bodies are hunting (their agent is alive) or hovering (their agent died or froze: they brake, appear to
    the hunters as moving obstacles and land after `LAND_AFTER`). Hunting agents are the state's agents."""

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
        self.hunting = np.ones(n, dtype=bool)
        self.hover_since = np.zeros(n)
        self.obstacle_positions = np.array([o.position for o in scenario.obstacles], dtype=float).reshape(-1, 2)
        self.obstacle_velocities = np.array([o.velocity for o in scenario.obstacles], dtype=float).reshape(-1, 2)
        self.obstacle_radii = np.array([o.radius for o in scenario.obstacles], dtype=float)
        self.silent = np.zeros(n)  # s since each drone's last command (the firmware's setpoint age)
        self.hold_since = np.full(n, np.nan)  # when each held drone's hold began (nan: not held)
        self.hold_start = np.zeros((n, 2))  # and its velocity then
        self.falls: list[tuple[float, int]] = []  # (time, agent id): motors stopped by the firmware's watchdog
        self.target_keep_out = target_keep_out(scenario)
        self.tick = 0
        self.clamped = 0  # setpoints with an attitude or yaw rate the drone cannot fly
        self.basis = Basis()

    @property
    def time(self) -> float:
        return self.tick * self.dt

    def state(self) -> WorldState:
        tp, tv, ta = target_state(self.scenario.target, self.time, self.scenario.arena, self.target_keep_out)
        h = self.hunting
        members = tuple(int(a) for a in self.agent_ids[h])
        self.basis.update(members, self.tick, self.time, self.agents[h], tp, tv, self.scenario.ring)
        idle = ~h
        return WorldState(
            tick=self.tick,
            time=self.time,
            arena=tuple(self.scenario.arena),
            ring=self.scenario.ring,
            target_position=tp,
            target_velocity=tv,
            target_acceleration=ta,
            obstacle_positions=np.vstack([self.obstacle_positions, self.agents[idle, 0:2]]),
            obstacle_velocities=np.vstack([self.obstacle_velocities, self.agents[idle, 2:4]]),
            obstacle_radii=np.concatenate([self.obstacle_radii, self.agent_radii[idle]]),
            agent_ids=self.agent_ids[h].copy(),
            agent_states=self.agents[h].copy(),
            agent_radii=self.agent_radii[h].copy(),
            basis_tick=self.basis.tick,
            basis_agent_positions=self.basis.agent_positions,
            basis_target_position=self.basis.target_position,
        )

    def apply(self, setpoints: dict[int, Setpoint]) -> np.ndarray:
        """Take the setpoints for this tick; hunting agents without one keep their last input. Which got one."""
        got = np.zeros(len(self.agent_ids), dtype=bool)
        for i, agent_id in enumerate(self.agent_ids):
            sp = setpoints.get(int(agent_id))
            if sp is not None and self.hunting[i]:
                roll, pitch, clamped = clamp_tilt(_finite(sp.roll), _finite(sp.pitch))
                if clamped or (roll, pitch, sp.yaw_rate) != (sp.roll, sp.pitch, 0.0):
                    self.clamped += 1
                self.inputs[i] = setpoint_to_acceleration(roll, pitch)
                got[i] = True
        return got

    def step(self, setpoints: dict[int, Setpoint], hover: frozenset = frozenset()) -> WorldState:
        """Integrate one tick; agents in `hover` (their setpoints stopped) brake like agentless drones."""
        got = self.apply(setpoints)
        idle = ~self.hunting | np.isin(self.agent_ids, list(hover))
        fresh = idle & np.isnan(self.hold_since)
        self.hold_since[fresh], self.hold_start[fresh] = self.time, self.agents[fresh, 2:4]
        self.hold_since[~idle] = np.nan
        commanded = got | idle
        self.silent = np.where(commanded, 0.0, self.silent)
        level = self.silent > WATCHDOG_LEVEL_S - 1e-9
        if level.any():
            self.inputs[level] = 0.0
        held = self.agents[idle]
        self.agents = step(self.agents, self.inputs, self.dt, self.alpha)
        if idle.any():
            self.agents[idle] = self._hold(held, self.hold_start[idle], self.time - self.hold_since[idle])
        self.silent = np.where(commanded, 0.0, self.silent + self.dt)
        self._move_obstacles()
        self.tick += 1
        self._land()
        self._fall()
        return self.state()

    def has_agent(self, agent_id: int) -> bool:
        return bool(np.any(self.agent_ids == agent_id))

    def is_hunting(self, agent_id: int) -> bool:
        return bool(np.any(self.hunting[self.agent_ids == agent_id]))

    def set_hunting(self, agent_id: int, hunting: bool) -> None:
        """An agent died or froze (False: its drone hovers, then lands) or came back (True)."""
        i = np.flatnonzero(self.agent_ids == agent_id)
        if len(i) and self.hunting[i[0]] != hunting:
            self.hunting[i[0]] = hunting
            self.hover_since[i[0]] = self.time
            if hunting:
                self.inputs[i[0]] = 0.0

    def add_agent(self, agent_id: int, position) -> None:
        """A new drone takes off at `position` (at rest) and hunts."""
        if self.has_agent(agent_id):
            self.set_hunting(agent_id, True)
            return
        order = np.searchsorted(self.agent_ids, agent_id)
        row = np.zeros(6)
        row[0:2] = position
        self.agent_ids = np.insert(self.agent_ids, order, agent_id)
        self.agents = np.insert(self.agents, order, row, axis=0)
        self.agent_radii = np.insert(self.agent_radii, order, self.scenario.agent_radius)
        self.inputs = np.insert(self.inputs, order, np.zeros(2), axis=0)
        self.hunting = np.insert(self.hunting, order, True)
        self.hover_since = np.insert(self.hover_since, order, 0.0)
        self.silent = np.insert(self.silent, order, 0.0)
        self.hold_since = np.insert(self.hold_since, order, np.nan)
        self.hold_start = np.insert(self.hold_start, order, np.zeros(2), axis=0)

    def _land(self) -> None:
        gone = ~self.hunting & (self.time - self.hover_since >= LAND_AFTER - 1e-9)
        for agent_id in self.agent_ids[gone]:
            self.remove_agent(int(agent_id))

    def _hold(self, states: np.ndarray, start: np.ndarray, since: np.ndarray) -> np.ndarray:
        """Held drones over one tick: the firmware's hover loop runs fast (every HOLD_STEP s), not at the tick."""
        n = max(1, round(self.dt / HOLD_STEP))
        for k in range(n):
            u = hover_input(states[:, 2:4], hold_velocity(start, since + k * self.dt / n), MAX_TILT_DEG)  # the bridge's cap
            states = step(states, u, self.dt / n, self.alpha)
        return states

    def _fall(self) -> None:
        for agent_id in self.agent_ids[self.silent > WATCHDOG_STOP_S - 1e-9]:
            self.falls.append((round(self.time, 6), int(agent_id)))
            self.remove_agent(int(agent_id))

    def _move_obstacles(self) -> None:
        if len(self.obstacle_radii):
            self.obstacle_positions, self.obstacle_velocities = bounce(
                self.obstacle_positions, self.obstacle_velocities, self.obstacle_radii, self.scenario.arena, self.dt)

    def set_airborne(self, agent_id: int, airborne: bool) -> bool:
        return False  # no radio: every drone flies

    def poses(self, timeout: float = 0.0) -> None:
        return None  # simulated drones need no extpos

    def close(self) -> None:
        pass

    def remove_agent(self, agent_id: int) -> None:
        keep = self.agent_ids != agent_id
        self.agent_ids, self.agents = self.agent_ids[keep], self.agents[keep]
        self.agent_radii, self.inputs = self.agent_radii[keep], self.inputs[keep]
        self.hunting, self.hover_since = self.hunting[keep], self.hover_since[keep]
        self.silent, self.hold_since, self.hold_start = self.silent[keep], self.hold_since[keep], self.hold_start[keep]


def _finite(deg: float) -> float:
    """An attitude angle, level for a non-number."""
    return deg if math.isfinite(deg) else 0.0


def target_keep_out(scenario: Scenario) -> float:
    """How far a constant-velocity target keeps from the walls: the ring, an agent and a margin."""
    ring = scenario.ring
    return ring.radius + ring.eps_r + scenario.agent_radius + TARGET_KEEP_OUT_MARGIN


def spawn_point(scenario: Scenario, world: WorldState, clearance: float = 0.6, step_m: float = 0.5) -> np.ndarray:
    """Where a drone that joins mid-hunt takes off: the first point of a fixed scan (rows from the lower-left
    corner) that keeps `clearance` from obstacles, agents and walls and stays off the capture ring."""
    width, height = scenario.arena
    keep_target = scenario.ring.radius + scenario.ring.eps_r + scenario.agent_radius + clearance
    centres = np.vstack([world.obstacle_positions, world.agent_states[:, 0:2]])
    radii = np.concatenate([world.obstacle_radii, world.agent_radii])
    for y in np.arange(step_m, height - step_m / 2, step_m):
        for x in np.arange(step_m, width - step_m / 2, step_m):
            p = np.array([x, y])
            if np.linalg.norm(p - world.target_position) < keep_target:
                continue
            if len(radii) and np.any(np.linalg.norm(centres - p, axis=1) - radii < scenario.agent_radius + clearance):
                continue
            return p
    return np.array([width / 2, height / 2])
