"""The robot config file (like Crazyswarm2's `crazyflies.yaml`, in TOML): which Crazyflies fly, on which radio
URI, as which agent, tracked as which rigid body; the target's and the obstacles' rigid bodies. Read by the
radio bridge (`hunt radio`) and the motion-capture world (`hunt world --source mocap`).

    [arena]
    size = [4.0, 4.0]            # m, the mocap frame's origin at a corner
    [swarm]
    height = 1.0                 # hold height, m
    [target]
    body = "target"
    [[obstacles]]
    body = "pole1"
    radius = 0.25
    [[robots]]
    name = "cf1"
    uri = "radio://0/80/2M/E7E7E7E701"
    id = 0
    body = "cf1"                 # optional, default: the name
    start = [0.5, 0.5]

Every error is one line naming the file and the field.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from world.messages import Ring
from world.scenario import AGENT_RADIUS, Obstacle, Scenario, ScenarioError, Target, ring_for

URI_SCHEMES = ("radio://", "usb://", "udp://", "tcp://")


class ConfigError(ScenarioError):
    pass


@dataclass(frozen=True)
class Robot:
    name: str
    uri: str
    agent_id: int
    body: str
    start: tuple[float, float]


@dataclass(frozen=True)
class Body:
    body: str
    radius: float = 0.0


@dataclass(frozen=True)
class RobotConfig:
    arena: tuple[float, float]
    robots: tuple[Robot, ...]
    target: Body
    obstacles: tuple[Body, ...] = ()
    height: float = 1.0
    agent_radius: float = AGENT_RADIUS
    ring: Ring | None = None
    source: str = "<config>"
    by_id: dict = field(default_factory=dict, compare=False, repr=False)

    def robot(self, agent_id: int) -> Robot:
        """KeyError with a clear message for an agent id no robot has."""
        for r in self.robots:
            if r.agent_id == agent_id:
                return r
        raise KeyError(f"no robot with agent id {agent_id} in {self.source}")

    def scenario(self, time_limit: float = 600.0) -> Scenario:
        """The scenario a motion-capture world scores against: the arena, the robots' starts, the ring."""
        n = len(self.robots)
        ring = self.ring or ring_for(n, self.agent_radius)
        robots = sorted(self.robots, key=lambda r: r.agent_id)
        return Scenario(
            arena=self.arena, target=Target(position=(self.arena[0] / 2, self.arena[1] / 2)),
            agents=tuple(r.start for r in robots), obstacles=tuple(Obstacle((0.0, 0.0), b.radius) for b in self.obstacles),
            agent_radius=self.agent_radius, ring=ring, time_limit=time_limit, name=f"mocap:{self.source}",
        )


def load(path) -> RobotConfig:
    import tomllib
    from pathlib import Path

    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{source}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {str(exc).splitlines()[0]}") from None
    return parse(doc, source)


def parse(doc: dict, source: str = "<config>") -> RobotConfig:
    def err(where: str, what: str) -> ConfigError:
        return ConfigError(f"{source}: {where}: {what}")

    def only(table: dict, allowed: tuple, where: str) -> None:
        if not isinstance(table, dict):
            raise err(where, "must be a table")
        extra = sorted(set(table) - set(allowed))
        if extra:
            raise err(where, f"unknown key {extra[0]!r} (known: {', '.join(allowed)})")

    def number(v, where: str, positive: bool = False) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v or v in (float("inf"), float("-inf")):
            raise err(where, f"must be a number, got {v!r}")
        if positive and v <= 0:
            raise err(where, f"must be > 0, got {v!r}")
        return float(v)

    def pair(v, where: str) -> tuple[float, float]:
        if not isinstance(v, list) or len(v) != 2:
            raise err(where, f"must be [x, y], got {v!r}")
        return number(v[0], where), number(v[1], where)

    def text(v, where: str) -> str:
        if not isinstance(v, str) or not v.strip():
            raise err(where, f"must be a non-empty string, got {v!r}")
        return v

    only(doc, ("arena", "swarm", "capture", "target", "obstacles", "robots"), "top level")
    for need in ("arena", "target", "robots"):
        if need not in doc:
            raise err(need, "missing")
    only(doc["arena"], ("size",), "arena")
    arena = pair(doc["arena"].get("size"), "arena.size")
    if min(arena) <= 0:
        raise err("arena.size", "must be positive")
    swarm = doc.get("swarm", {})
    only(swarm, ("height", "agent_radius"), "swarm")
    height = number(swarm.get("height", 1.0), "swarm.height", positive=True)
    agent_radius = number(swarm.get("agent_radius", AGENT_RADIUS), "swarm.agent_radius", positive=True)
    ring = None
    if "capture" in doc:
        cap = doc["capture"]
        only(cap, ("radius", "eps_r", "eps_phi"), "capture")
        ring = Ring(*(number(cap.get(k, d), f"capture.{k}", positive=True) for k, d in (("radius", 1.0), ("eps_r", 0.1), ("eps_phi", 0.2618))))
    only(doc["target"], ("body",), "target")
    target = Body(text(doc["target"].get("body"), "target.body"))
    obstacles = []
    if not isinstance(doc.get("obstacles", []), list):
        raise err("obstacles", "must be an array of tables ([[obstacles]])")
    for k, o in enumerate(doc.get("obstacles", [])):
        where = f"obstacles[{k}]"
        only(o, ("body", "radius"), where)
        obstacles.append(Body(text(o.get("body"), f"{where}.body"), number(o.get("radius"), f"{where}.radius", positive=True)))
    if not isinstance(doc["robots"], list) or not doc["robots"]:
        raise err("robots", "needs at least one [[robots]] table")
    robots = []
    for k, r in enumerate(doc["robots"]):
        where = f"robots[{k}]"
        only(r, ("name", "uri", "id", "body", "start"), where)
        name = text(r.get("name"), f"{where}.name")
        uri = text(r.get("uri"), f"{where}.uri")
        if not uri.startswith(URI_SCHEMES):
            raise err(f"{where}.uri", f"must start with one of {', '.join(URI_SCHEMES)}, got {uri!r}")
        agent_id = r.get("id")
        if isinstance(agent_id, bool) or not isinstance(agent_id, int) or agent_id < 0:
            raise err(f"{where}.id", f"must be an integer >= 0, got {agent_id!r}")
        start = pair(r.get("start"), f"{where}.start")
        if not (0 <= start[0] <= arena[0] and 0 <= start[1] <= arena[1]):
            raise err(f"{where}.start", f"{start} is outside the arena {arena}")
        robots.append(Robot(name, uri, agent_id, text(r.get("body", name), f"{where}.body"), start))
    for attr, what in (("name", "name"), ("uri", "uri"), ("agent_id", "id"), ("body", "body")):
        seen = {}
        for k, r in enumerate(robots):
            v = getattr(r, attr)
            if v in seen:
                raise err(f"robots[{k}].{what}", f"{v!r} is also robots[{seen[v]}]'s")
            seen[v] = k
    bodies = [r.body for r in robots] + [target.body] + [o.body for o in obstacles]
    dup = sorted({b for b in bodies if bodies.count(b) > 1})
    if dup:
        raise err("bodies", f"rigid body {dup[0]!r} is named twice")
    return RobotConfig(arena, tuple(robots), target, tuple(obstacles), height, agent_radius, ring, source)
