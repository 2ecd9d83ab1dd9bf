"""The world state: what the world (simulator or motion capture) publishes each control tick.

The world is its producer, so its schema lives here. On the wire it is a msgpack map (see docs/protocol.md);
in memory it carries numpy arrays so the agent's core can use it directly. Units: metres, seconds, radians.
`episode` is the world process's (0 in-process); every field is checked against the bounds below on decoding.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from world.wire import (
    AGENT_IDS, BOOL, ID_RANGE, MAX_AGENTS, NUM, TICKS, MessageError, array, decode, flag, floats, from_dict, int_in,
    integer, ints, items, num_in, number, obj, pack,
)

SCHEMA = "hunt.world_state/2"
ARENA = (0.1, 1000.0)  # m, width and height
MAX_OBSTACLES = 1000
SPEED = 50.0  # m/s, |vx|, |vy| of anything
ACCELERATION = 100.0  # m/s^2, |ax|, |ay|
RADII = (1e-3, 100.0)  # m, obstacles (and hovering drones)
AGENT_RADII = (1e-3, 5.0)  # m
RING_RADII = (1e-3, 1000.0)  # m
EPS_PHI = (0.0, 3.1416)  # rad
TIMES = (0.0, 1e9)  # s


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
    episode: int = 0  # the world process's episode (0: in-process)
    _index: dict = field(default=None, compare=False, repr=False)

    def index_of(self, agent_id: int) -> int:
        """Row of an agent in the agent arrays; KeyError if it is not in this state."""
        if self._index is None:
            object.__setattr__(self, "_index", {int(a): i for i, a in enumerate(self.agent_ids)})
        return self._index[int(agent_id)]

    @property
    def target_state(self) -> np.ndarray:
        """(6,) the target as an agent's state: position, velocity, acceleration."""
        return np.concatenate([self.target_position, self.target_velocity, self.target_acceleration])

    def assignment_basis(self) -> tuple[np.ndarray, np.ndarray]:
        """(agent positions (N, 2), target position (2,)) the angle assignment is computed from."""
        if self.basis_agent_positions is None:
            return self.agent_states[:, 0:2], self.target_position
        return self.basis_agent_positions, self.basis_target_position

    def to_dict(self) -> dict:
        positions, target = self.assignment_basis()
        return {
            "schema": SCHEMA,
            "episode": int(self.episode),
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
        return pack(self.to_dict())

    @staticmethod
    def json_schema() -> dict:
        xy, v, a = array(NUM, 2), array(num_in((-SPEED, SPEED)), 2), array(num_in((-ACCELERATION, ACCELERATION)), 2)
        return obj({
            "schema": {"const": SCHEMA}, "episode": int_in(ID_RANGE), "tick": int_in(TICKS), "time": num_in(TIMES),
            "arena": array(num_in(ARENA), 2),
            "ring": obj({"radius": num_in(RING_RADII), "eps_r": NUM, "eps_phi": num_in(EPS_PHI)},
                        "r_d (m), tolerances (m, rad); eps_r <= r_d"),
            "target": obj({"position": xy, "velocity": v, "acceleration": a}, "m, m/s, m/s^2; position near the arena"),
            "obstacles": obj({"position": array(xy, max_items=MAX_OBSTACLES), "velocity": array(v, max_items=MAX_OBSTACLES),
                              "radius": array(num_in(RADII), max_items=MAX_OBSTACLES)}),
            "agents": obj({"id": array(int_in(AGENT_IDS), max_items=MAX_AGENTS), "state": array(array(NUM, 6), max_items=MAX_AGENTS),
                           "radius": array(num_in(AGENT_RADII), max_items=MAX_AGENTS)},
                          "hunting agents, ids ascending: state = x, y, vx, vy, ax, ay"),
            "stale": BOOL,
            "basis": obj({"tick": int_in(TICKS), "agent_positions": array(xy, max_items=MAX_AGENTS), "target_position": xy},
                         "input of the angle assignment; tick <= the state's tick"),
        }, "The world state of one control tick (m, s, rad); positions within one arena size of the arena", SCHEMA)

    @staticmethod
    def _read(d: dict) -> "WorldState":
        tgt, obs, ags, ring, basis = (items(d, k, 8, dict) for k in ("target", "obstacles", "agents", "ring", "basis"))
        arena = floats(items(d, "arena", 2), (2,), *ARENA, "arena")
        lo, hi = -arena, 2 * arena  # positions: within one arena size of the arena
        state_lo = np.array([lo[0], lo[1], -SPEED, -SPEED, -ACCELERATION, -ACCELERATION])
        state_hi = np.array([hi[0], hi[1], SPEED, SPEED, ACCELERATION, ACCELERATION])
        m = len(items(obs, "radius", MAX_OBSTACLES))
        n = len(items(ags, "id", MAX_AGENTS))
        radius = number(ring, "radius", RING_RADII)
        tick = integer(d, "tick", TICKS)
        ids = ints(ags["id"], (n,), *AGENT_IDS, "agent ids")
        if n > 1 and not (ids[1:] > ids[:-1]).all():
            raise MessageError("agent ids not strictly ascending")
        states = floats(ags["state"], (n, 6), state_lo, state_hi, "agent states")
        return WorldState(
            tick=tick,
            time=number(d, "time", TIMES),
            arena=(float(arena[0]), float(arena[1])),
            ring=Ring(radius, number(ring, "eps_r", (0.0, radius)), number(ring, "eps_phi", EPS_PHI)),
            target_position=floats(tgt["position"], (2,), lo, hi, "target position"),
            target_velocity=floats(tgt["velocity"], (2,), -SPEED, SPEED, "target velocity"),
            target_acceleration=floats(tgt["acceleration"], (2,), -ACCELERATION, ACCELERATION, "target acceleration"),
            obstacle_positions=floats(obs["position"], (m, 2), lo, hi, "obstacle positions"),
            obstacle_velocities=floats(obs["velocity"], (m, 2), -SPEED, SPEED, "obstacle velocities"),
            obstacle_radii=floats(obs["radius"], (m,), *RADII, "obstacle radii"),
            agent_ids=ids,
            agent_states=states,
            agent_radii=floats(ags["radius"], (n,), *AGENT_RADII, "agent radii"),
            stale=flag(d, "stale"),
            basis_tick=integer(basis, "tick", (0, tick)),
            basis_agent_positions=floats(basis["agent_positions"], (n, 2), lo, hi, "basis agent positions"),
            basis_target_position=floats(basis["target_position"], (2,), lo, hi, "basis target position"),
            episode=integer(d, "episode", ID_RANGE),
        )

    @staticmethod
    def from_dict(d: dict) -> "WorldState":
        return from_dict(d, SCHEMA, WorldState._read, "world state")

    @staticmethod
    def unpack(data: bytes) -> "WorldState":
        return decode(data, SCHEMA, WorldState._read, "world state")



SUMMARY_SCHEMA = "hunt.summary/2"
MAX_SUMMARY_FIELDS = 64


def summary_message(summary: dict, episode: int) -> bytes:
    """The summary line (`hunt sim --json`) as the message on `<p>/world/summary`."""
    return pack({"schema": SUMMARY_SCHEMA, **summary, "episode": int(episode)})


def _read_summary(d: dict) -> dict:
    """The fields anything reads are checked (`episode`, `captured`, `sim_time`); the others are for people and
    bounded by the size of the message."""
    if len(d) > MAX_SUMMARY_FIELDS:
        raise MessageError(f"more than {MAX_SUMMARY_FIELDS} fields")
    integer(d, "episode", ID_RANGE)
    flag(d, "captured")
    number(d, "sim_time", TIMES)
    return d


def read_summary(data: bytes) -> dict:
    return decode(data, SUMMARY_SCHEMA, _read_summary, "summary")


POSES_SCHEMA = "hunt.poses/2"
MAX_BODIES = 256
POSE_POSITION = 1e3  # m, |x|, |y|, |z|
POSE_LOW = np.array([-POSE_POSITION] * 3 + [-1.0] * 4)  # x, y, z, then a quaternion's components
MOTION_HIGH = np.array([10.0, 10.0, 50.0, 50.0])  # m/s, m/s^2: |vx|, |vy|, |ax|, |ay| of a body's motion estimate


def _pose(p, name: str) -> tuple:
    a = floats(p, (7,), POSE_LOW, -POSE_LOW, name)
    if not 0.9 <= float(np.linalg.norm(a[3:])) <= 1.1:
        raise MessageError(f"{name}: not a unit quaternion")
    return tuple(a.tolist())


def _motion(m, name: str) -> tuple:
    return tuple(floats(m, (4,), -MOTION_HIGH, MOTION_HIGH, f"{name} motion").tolist())


@dataclass(frozen=True)
class Poses:
    """The tracked rigid bodies of one motion-capture frame, for the radio's extpos: name -> (x, y, z, qx, qy,
    qz, qw), m and a unit quaternion, and name -> the world's estimate of its motion (vx, vy, ax, ay), m/s and
    m/s^2, with which the radio starts a hold (mocap source only; sent at the capture rate)."""

    tick: int
    bodies: dict
    episode: int = 0
    motion: dict = field(default_factory=dict)

    @staticmethod
    def of(tick: int, frame: dict, episode: int) -> "Poses":
        """From a source's frame {name: (pose, motion)}: a body whose pose is out of bounds is left out (and a
        motion that is, alone), so one glitching body never costs the others their extpos."""
        bodies, motion = {}, {}
        for name, (p, m) in frame.items():
            try:
                bodies[name] = _pose(p, name)
            except MessageError:
                continue
            try:
                motion[name] = _motion(m, name)
            except MessageError:
                pass
        return Poses(tick, bodies, episode, motion)

    def pack(self) -> bytes:
        return pack({"schema": POSES_SCHEMA, "episode": int(self.episode), "tick": int(self.tick),
                     "bodies": {name: [float(x) for x in p] for name, p in self.bodies.items()},
                     "motion": {name: [float(x) for x in m] for name, m in self.motion.items()}})

    @staticmethod
    def json_schema() -> dict:
        return obj({"schema": {"const": POSES_SCHEMA}, "episode": int_in(ID_RANGE), "tick": int_in(TICKS),
                    "bodies": {"type": "object", "maxProperties": MAX_BODIES, "additionalProperties": array(NUM, 7)},
                    "motion": {"type": "object", "maxProperties": MAX_BODIES, "additionalProperties": array(NUM, 4)}},
                   "Rigid-body poses: x, y, z (m), qx, qy, qz, qw; motion: vx, vy (m/s), ax, ay (m/s^2)", POSES_SCHEMA)

    @staticmethod
    def _read(d: dict) -> "Poses":
        bodies, motion = {}, {}
        for name, p in items(d, "bodies", MAX_BODIES, dict).items():
            if not isinstance(name, str) or not 0 < len(name) <= 64:
                raise MessageError("a body name that is not a short string")
            bodies[name] = _pose(p, name)
        for name, m in items(d, "motion", MAX_BODIES, dict).items():
            if name not in bodies:
                raise MessageError("a motion for a body without a pose")
            motion[name] = _motion(m, name)
        return Poses(integer(d, "tick", TICKS), bodies, integer(d, "episode", ID_RANGE), motion)

    @staticmethod
    def unpack(data: bytes) -> "Poses":
        return decode(data, POSES_SCHEMA, Poses._read, "poses")
