"""Where a world state comes from: the interface every world source implements (the simulator,
`world/sim.py`; motion capture, `world/mocap.py`), so the world process and everything downstream do not know
which one runs. Like Crazyswarm2's simulator backends: a clock, a step, membership, a shutdown.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from agent.messages import Setpoint
from world.messages import WorldState
from world.scenario import Scenario


class WorldSource(Protocol):
    dt: float  # s, the control period
    scenario: Scenario  # what the episode is scored against

    @property
    def time(self) -> float:
        """Episode time of the current state, s."""

    def state(self) -> WorldState:
        """The current world state (hunting agents, target, obstacles; drones without an agent as obstacles)."""

    def step(self, setpoints: dict[int, Setpoint], hover: frozenset = frozenset()) -> WorldState:
        """Advance one tick with these setpoints; the agents in `hover` stopped answering. The next state."""

    def has_agent(self, agent_id: int) -> bool:
        """A drone for this agent exists (hunting or not)."""

    def is_hunting(self, agent_id: int) -> bool:
        ...

    def set_hunting(self, agent_id: int, hunting: bool) -> None:
        """Its agent left (False: the drone brakes, is an obstacle to the others and lands) or came back."""

    def add_agent(self, agent_id: int, position: np.ndarray) -> None:
        """A new agent: its drone takes off at `position` and hunts (a source may refuse an unknown robot)."""

    def set_airborne(self, agent_id: int, airborne: bool) -> bool:
        """The radio bridge says whether this robot's drone flies under its agent (only a flying one hunts);
        True if that changed. The simulator has no radio: always False."""

    def poses(self, timeout: float = 0.0) -> dict[str, tuple[list[float], list[float]]] | None:
        """The rigid bodies seen since the last call (waiting up to `timeout` for a frame), for the radio at the
        capture rate: ([x, y, z, qx, qy, qz, qw], [vx, vy, ax, ay]) each; None: no bodies."""

    def close(self) -> None:
        """Release what the source holds (a motion-capture connection); idempotent."""
