"""The world state: what the world (simulator or motion capture) publishes each control tick.

The world is its producer, so its schema lives here. On the wire it is a msgpack map (see docs/protocol.md);
in memory it carries numpy arrays so the agent's core can use it directly. Units: metres, seconds, radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import msgpack
import numpy as np

SCHEMA = "hunt.world_state/1"


class MessageError(ValueError):
    """A message that is not a valid instance of its schema (garbled, foreign or from another version)."""


@dataclass(frozen=True)
class Ring:
    """The capture criterion (eqs. 8-9): every agent at radius within eps_r of `radius` and within eps_phi of
    a distinct one of the N equally spaced angles k * 2 pi / N around the target."""

    radius: float = 1.0  # r_d, m
    eps_r: float = 0.1  # m
    eps_phi: float = 0.2618  # rad (15 deg)


@dataclass(frozen=True)
class WorldState:
    tick: int
    time: float
    arena: tuple[float, float]  # (width, height), origin at the lower-left corner
    ring: Ring
    target_position: np.ndarray  # (2,)
    target_velocity: np.ndarray  # (2,)
    target_acceleration: np.ndarray  # (2,)
    obstacle_positions: np.ndarray  # (M, 2)
    obstacle_velocities: np.ndarray  # (M, 2)
    obstacle_radii: np.ndarray  # (M,)
    agent_ids: np.ndarray  # (N,) int, sorted ascending
    agent_states: np.ndarray  # (N, 6): x, y, vx, vy, ax, ay
    agent_radii: np.ndarray  # (N,)
    stale: bool = False  # the source lost track of something (mocap gap); agents hover
    # The angle assignment's input: agent and target positions at the tick the current set of agents began.
    basis_tick: int = 0
    basis_agent_positions: np.ndarray | None = None  # (N, 2); None: this state's own positions
    basis_target_position: np.ndarray | None = None  # (2,)
    _index: dict = field(default=None, compare=False, repr=False)

    def index_of(self, agent_id: int) -> int:
        """Row of an agent in the agent arrays; KeyError if it is not in this state."""
        if self._index is None:
            object.__setattr__(self, "_index", {int(a): i for i, a in enumerate(self.agent_ids)})
        return self._index[int(agent_id)]

    def assignment_basis(self) -> tuple[np.ndarray, np.ndarray]:
        """(agent positions (N, 2), target position (2,)) the angle assignment is computed from."""
        if self.basis_agent_positions is None:
            return self.agent_states[:, 0:2], self.target_position
        return self.basis_agent_positions, self.basis_target_position

    def to_dict(self) -> dict:
        positions, target = self.assignment_basis()
        return {
            "schema": SCHEMA,
            "tick": int(self.tick),
            "time": float(self.time),
            "arena": [float(self.arena[0]), float(self.arena[1])],
            "ring": {"radius": self.ring.radius, "eps_r": self.ring.eps_r, "eps_phi": self.ring.eps_phi},
            "target": {
                "position": self.target_position.tolist(),
                "velocity": self.target_velocity.tolist(),
                "acceleration": self.target_acceleration.tolist(),
            },
            "obstacles": {
                "position": self.obstacle_positions.tolist(),
                "velocity": self.obstacle_velocities.tolist(),
                "radius": self.obstacle_radii.tolist(),
            },
            "agents": {
                "id": [int(a) for a in self.agent_ids],
                "state": self.agent_states.tolist(),
                "radius": self.agent_radii.tolist(),
            },
            "stale": bool(self.stale),
            "basis": {"tick": int(self.basis_tick), "agent_positions": positions.tolist(), "target_position": target.tolist()},
        }

    def pack(self) -> bytes:
        return msgpack.packb(self.to_dict(), use_bin_type=True)

    @staticmethod
    def json_schema() -> dict:
        num, xy = {"type": "number"}, {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}

        def obj(props: dict, description: str = "") -> dict:
            return {"type": "object", "description": description, "properties": props, "required": sorted(props)}

        def rows(item: dict) -> dict:
            return {"type": "array", "items": item}

        return {
            "title": SCHEMA,
            **obj({
                "schema": {"const": SCHEMA}, "tick": {"type": "integer"}, "time": num, "arena": xy,
                "ring": obj({"radius": num, "eps_r": num, "eps_phi": num}, "r_d (m), tolerances (m, rad)"),
                "target": obj({"position": xy, "velocity": xy, "acceleration": xy}, "m, m/s, m/s^2"),
                "obstacles": obj({"position": rows(xy), "velocity": rows(xy), "radius": rows(num)}),
                "agents": obj({
                    "id": rows({"type": "integer"}),
                    "state": rows({"type": "array", "items": num, "minItems": 6, "maxItems": 6}),
                    "radius": rows(num),
                }, "hunting agents: state = x, y, vx, vy, ax, ay"),
                "stale": {"type": "boolean"},
                "basis": obj({"tick": {"type": "integer"}, "agent_positions": rows(xy), "target_position": xy},
                             "input of the angle assignment"),
            }, "The world state of one control tick (m, s, rad)"),
        }

    @staticmethod
    def from_dict(d: dict) -> "WorldState":
        try:
            if d.get("schema") != SCHEMA:
                raise MessageError(f"schema is {d.get('schema')!r}, expected {SCHEMA!r}")
            tgt, obs, ags, ring = d["target"], d["obstacles"], d["agents"], d["ring"]
            m = len(obs["radius"])
            n = len(ags["id"])
            state = WorldState(
                tick=int(d["tick"]),
                time=float(d["time"]),
                arena=(float(d["arena"][0]), float(d["arena"][1])),
                ring=Ring(float(ring["radius"]), float(ring["eps_r"]), float(ring["eps_phi"])),
                target_position=_array(tgt["position"], (2,)),
                target_velocity=_array(tgt["velocity"], (2,)),
                target_acceleration=_array(tgt["acceleration"], (2,)),
                obstacle_positions=_array(obs["position"], (m, 2)),
                obstacle_velocities=_array(obs["velocity"], (m, 2)),
                obstacle_radii=_array(obs["radius"], (m,)),
                agent_ids=np.asarray([int(a) for a in ags["id"]], dtype=np.int64),
                agent_states=_array(ags["state"], (n, 6)),
                agent_radii=_array(ags["radius"], (n,)),
                stale=bool(d.get("stale", False)),
                basis_tick=int(d["basis"]["tick"]),
                basis_agent_positions=_array(d["basis"]["agent_positions"], (n, 2)),
                basis_target_position=_array(d["basis"]["target_position"], (2,)),
            )
        except MessageError:
            raise
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            raise MessageError(f"bad world state: {type(exc).__name__}: {exc}") from None
        if len(set(state.agent_ids.tolist())) != n:
            raise MessageError("bad world state: duplicate agent ids")
        return state

    @staticmethod
    def unpack(data: bytes) -> "WorldState":
        try:
            d = msgpack.unpackb(data, raw=False)
        except Exception as exc:  # msgpack raises several unrelated types on garbage
            raise MessageError(f"not msgpack: {type(exc).__name__}") from None
        if not isinstance(d, dict):
            raise MessageError("world state is not a map")
        return WorldState.from_dict(d)


def _array(values, shape: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    if a.size == 0 and 0 in shape:
        return np.zeros(shape)
    if a.shape != shape:
        raise MessageError(f"bad world state: array of shape {a.shape}, expected {shape}")
    if not np.all(np.isfinite(a)):
        raise MessageError("bad world state: non-finite number")
    return a
