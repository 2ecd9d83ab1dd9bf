"""The paper's baseline (Sec. IV): ORCA through RVO2 (the `pyrvo` binding), flown on the same drone model.

Each agent's goal is its slot on the capture ring, with the same Hungarian assignment the MPC agents use. RVO2
turns the preferred velocity towards the goal into a collision-avoiding velocity; a feedback controller on the
drone model tracks that velocity and emits the same Crazyflie setpoints as the MPC agents: the tracking LQR of
agent/tracking.py with a still position reference at the agent (so only its velocity and acceleration rows
act), then the same speed and attitude limits.

Obstacles as RVO2 sees them: static circles as counter-clockwise polygons circumscribing them, the arena as a
clockwise polygon (a bounding wall), moving circles as extra RVO2 agents that take no neighbours and whose
position and velocity are overwritten from the world every tick (they do not react; the hunters, as ORCA
assumes of any agent, still expect them to take half of the avoidance).

Pure computation: RVO2 does no I/O. One `OrcaSwarm` drives every agent of one episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agent.dynamics import acceleration_to_setpoint
from agent.encircle import assign_slots, slot_angles
from agent.limits import clip_norm, limit_input
from agent.lqr import tracking_gain
from agent.messages import Setpoint
from agent.params import Params
from agent.tracking import tracking_input
from world.messages import WorldState


@dataclass(frozen=True)
class OrcaParams:
    """RVO2's usual parameters (as in the issue's calibration); speed and radius are the MPC agents'."""

    neighbor_dist: float = 5.0  # m
    max_neighbors: int = 10
    time_horizon: float = 2.0  # s, against other agents
    time_horizon_obst: float = 1.0  # s, against obstacles
    radius: float = 0.25  # m: the agent radius (0.2) plus the MPC grid's hard margin (0.05)
    polygon_sides: int = 16  # static circles -> circumscribed polygons
    goal_rate: float = 1.0  # 1/s: preferred velocity = rate x (goal - position), capped at v_max (RVO2's examples)


def circumscribed_polygon(center, radius: float, sides: int) -> list[tuple[float, float]]:
    """Counter-clockwise vertices of the regular polygon whose edges touch the circle from outside."""
    r = radius / math.cos(math.pi / sides)
    return [
        (float(center[0] + r * math.cos(2 * math.pi * k / sides)), float(center[1] + r * math.sin(2 * math.pi * k / sides)))
        for k in range(sides)
    ]


class OrcaSwarm:
    """All agents of one episode under ORCA. Built from the first world state (static obstacles are those
    not moving then); `step(world)` returns one setpoint per agent id."""

    def __init__(self, world: WorldState, params: Params = Params(), orca: OrcaParams = OrcaParams()) -> None:
        import pyrvo

        self.params, self.orca = params, orca
        o = orca
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(params.dt)  # RVO2's default time step is 0
        sim.set_agent_defaults(o.neighbor_dist, o.max_neighbors, o.time_horizon, o.time_horizon_obst, o.radius, params.v_max)
        self.agent_ids = [int(a) for a in world.agent_ids]
        self.n = len(self.agent_ids)
        for i, p in enumerate(world.agent_states[:, 0:2]):
            self._check(sim.add_agent((float(p[0]), float(p[1]))), i)
        moving = np.hypot(*world.obstacle_velocities.T) > 0 if len(world.obstacle_radii) else np.zeros(0, bool)
        self.moving = np.flatnonzero(moving)
        for k, j in enumerate(self.moving):
            p, r = world.obstacle_positions[j], float(world.obstacle_radii[j])
            self._check(sim.add_agent((float(p[0]), float(p[1])), o.neighbor_dist, 0, o.time_horizon, o.time_horizon_obst, r, 10.0), self.n + k)
        for j in np.flatnonzero(~moving):
            sim.add_obstacle(circumscribed_polygon(world.obstacle_positions[j], float(world.obstacle_radii[j]), o.polygon_sides))
        w, h = world.arena
        sim.add_obstacle([(0.0, 0.0), (0.0, float(h)), (float(w), float(h)), (float(w), 0.0)])  # clockwise: the walls
        sim.process_obstacles()
        self.sim = sim
        self.count = self.n + len(self.moving)
        if sim.get_num_agents() != self.count:
            raise RuntimeError(f"RVO2 holds {sim.get_num_agents()} agents, expected {self.count}")
        self._assign(world)
        self.gain = tracking_gain(params.tracking, params.dt, params.alpha)

    @staticmethod
    def _check(index: int, expected: int) -> None:
        if index != expected:  # RVO2 answers a bad call with RVO_ERROR, and a bad index later segfaults
            raise RuntimeError(f"RVO2 gave agent index {index}, expected {expected}")

    def _assign(self, world: WorldState) -> None:
        """The slots from the world's assignment basis, as the MPC agents take them (`Hunter.assignment`)."""
        self.basis_tick = world.basis_tick
        self.phi_d = slot_angles(self.n)[assign_slots(*world.assignment_basis())]

    def goals(self, world: WorldState) -> np.ndarray:
        """(N, 2) each agent's slot on the ring, now."""
        if world.basis_tick != self.basis_tick:
            self._assign(world)
        return world.target_position + world.ring.radius * np.stack([np.cos(self.phi_d), np.sin(self.phi_d)], axis=1)

    def preferred_velocities(self, world: WorldState) -> np.ndarray:
        to_goal = self.goals(world) - world.agent_states[:, 0:2]
        return clip_norm(self.orca.goal_rate * to_goal + world.target_velocity, self.params.v_max)

    def velocities(self, world: WorldState) -> np.ndarray:
        """(N, 2) ORCA's new velocity for every agent, from the true positions and velocities."""
        if [int(a) for a in world.agent_ids] != self.agent_ids:
            raise ValueError("OrcaSwarm: the set of agents changed")
        sim, states = self.sim, world.agent_states
        pref = self.preferred_velocities(world)
        for i in range(self.n):
            sim.set_agent_position(i, (float(states[i, 0]), float(states[i, 1])))
            sim.set_agent_velocity(i, (float(states[i, 2]), float(states[i, 3])))
            sim.set_agent_pref_velocity(i, (float(pref[i, 0]), float(pref[i, 1])))
        for k, j in enumerate(self.moving):
            p, v = world.obstacle_positions[j], (float(world.obstacle_velocities[j, 0]), float(world.obstacle_velocities[j, 1]))
            sim.set_agent_position(self.n + k, (float(p[0]), float(p[1])))
            sim.set_agent_velocity(self.n + k, v)
            sim.set_agent_pref_velocity(self.n + k, v)
        sim.do_step()
        return np.array([sim.get_agent_velocity(i).to_tuple() for i in range(self.n)], dtype=float)

    def inputs(self, world: WorldState, v_ref: np.ndarray) -> np.ndarray:
        """Accelerations that track v_ref (N, 2): the tracking LQR with the position reference at the agent."""
        p, states = self.params, world.agent_states
        u = np.empty((self.n, 2))
        for i in range(self.n):
            ref = np.concatenate([states[i, 0:2], v_ref[i], np.zeros(2)])
            u[i] = tracking_input(states[i], ref, np.zeros(2), self.gain, p.alpha)
        return limit_input(u, states, p.v_max, p.a_max)

    def step(self, world: WorldState) -> dict[int, Setpoint]:
        u = self.inputs(world, self.velocities(world))
        out = {}
        for i, agent_id in enumerate(self.agent_ids):
            roll, pitch, _ = acceleration_to_setpoint(u[i], 0.0, self.params.max_tilt_deg)
            out[agent_id] = Setpoint(agent_id, int(world.tick), roll, pitch, 0.0, self.params.height, "orca")
        return out
