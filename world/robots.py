"""The robot config: which Crazyflies fly, on which radio URI, as which agent, tracked as which rigid body; the
target's and the obstacles' rigid bodies; the arena. Read by the radio bridge (`hunt radio`) and the
motion-capture world (`hunt world --source mocap`). Three ways to give it, each taken wherever `--robots` is:

- a TOML file (examples/robots.toml):

    [arena]
    size = [4.0, 4.0]            # m
    origin = [0.0, 0.0]          # optional: the arena's lower-left corner in the mocap frame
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
    start = [0.5, 0.5]           # in the arena

- Crazyswarm2's `crazyflies.yaml` as it is (`robots: {name: {enabled, uri, initial_position, type}}`): the
  enabled robots, agent ids 0, 1, ... in the file's order, each tracked as the rigid body of its name (the
  Crazyswarm2 rule), `initial_position` in the mocap frame; everything hunt-specific at its default (`YAML_ARENA`
  centred on the mocap origin, height 1 m, target body "target", no obstacles);
- a TOML file as above whose `crazyswarm2 = "crazyflies.yaml"` (relative to it) brings the robots from that
  file instead of `[[robots]]` (examples/crazyswarm2/).

Every error is one line naming the file and the field.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from world.messages import Ring
from world.scenario import AGENT_RADIUS, Obstacle, Scenario, ScenarioError, Target, ring_for
from world.toml_fields import Fields, read_toml, read_yaml

URI_SCHEMES = ("radio://", "usb://", "udp://", "tcp://")
YAML_ARENA = ((4.0, 4.0), (-2.0, -2.0))  # size and lower-left corner (m) of a crazyflies.yaml given alone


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
    origin: tuple[float, float] = (0.0, 0.0)  # the arena's lower-left corner in the mocap frame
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
    if str(path).endswith((".yaml", ".yml")):
        (size, origin) = YAML_ARENA
        return parse({"arena": {"size": list(size), "origin": list(origin)}, "target": {"body": "target"}, "crazyswarm2": str(path)},
                     str(path), folder=None)
    return parse(read_toml(path, ConfigError), str(path), folder=Path(path).parent)


def parse(doc: dict, source: str = "<config>", folder: Path | None = None) -> RobotConfig:
    f = Fields(source, ConfigError)
    f.keys(doc, ("crazyswarm2", "arena", "swarm", "capture", "target", "obstacles", "robots"), "")
    arena_t = f.table(doc, "arena", "arena", required=True)
    f.keys(arena_t, ("size", "origin"), "arena")
    arena = f.pair(f.required(arena_t, "size", "arena.size"), "arena.size")
    if min(arena) <= 0:
        f.fail("arena.size", f"expected two positive numbers, got {list(arena)}")
    origin = f.pair(arena_t.get("origin", [0.0, 0.0]), "arena.origin")
    swarm = f.table(doc, "swarm", "swarm", required=False) or {}
    f.keys(swarm, ("height", "agent_radius"), "swarm")
    height = f.number(swarm.get("height", 1.0), "swarm.height", positive=True)
    agent_radius = f.number(swarm.get("agent_radius", AGENT_RADIUS), "swarm.agent_radius", positive=True)
    ring = None
    cap = f.table(doc, "capture", "capture", required=False)
    if cap is not None:
        f.keys(cap, ("radius", "eps_r", "eps_phi"), "capture")
        ring = Ring(*(f.number(cap.get(k, d), f"capture.{k}", positive=True) for k, d in (("radius", 1.0), ("eps_r", 0.1), ("eps_phi", 0.2618))))
    target_t = f.table(doc, "target", "target", required=True)
    f.keys(target_t, ("body",), "target")
    target = Body(f.text(f.required(target_t, "body", "target.body"), "target.body"))
    obstacles = []
    for k, o in enumerate(f.array_of_tables(doc.get("obstacles"), "obstacles")):
        where = f"obstacles[{k}]"
        f.keys(o, ("body", "radius"), where)
        obstacles.append(Body(f.text(f.required(o, "body", f"{where}.body"), f"{where}.body"),
                              f.number(f.required(o, "radius", f"{where}.radius"), f"{where}.radius", positive=True)))
    if "crazyswarm2" in doc:
        if "robots" in doc:
            f.fail("robots", "the robots come from the crazyswarm2 file: drop [[robots]] or crazyswarm2")
        path = Path(f.text(doc["crazyswarm2"], "crazyswarm2"))
        path = path if folder is None or path.is_absolute() else folder / path
        robots = crazyswarm2_robots(read_yaml(path, ConfigError), str(path), arena, origin)
    else:
        robots = toml_robots(f, doc, arena)
    for attr, what in (("name", "name"), ("uri", "uri"), ("agent_id", "id"), ("body", "body")):
        seen = {}
        for r, rf, where in robots:
            v = getattr(r, attr)
            if v in seen:
                rf.fail(f"{where}.{what}", f"{v!r} is also {seen[v]}'s")
            seen[v] = where
    bodies = [r.body for r, _, _ in robots] + [target.body] + [o.body for o in obstacles]
    dup = sorted({b for b in bodies if bodies.count(b) > 1})
    if dup:
        f.fail("bodies", f"rigid body {dup[0]!r} is named twice")
    return RobotConfig(arena, tuple(r for r, _, _ in robots), target, tuple(obstacles), height, agent_radius, ring, source, origin=origin)


def _robot(f: Fields, where: str, name: str, uri: str, agent_id: int, body: str, start, start_field: str, arena,
           given=None, origin=(0.0, 0.0)) -> Robot:
    """A robot whose `start` is in the arena frame (`given`: as the file gave it, for the message)."""
    if not uri.startswith(URI_SCHEMES):
        f.fail(f"{where}.uri", f"must start with one of {', '.join(URI_SCHEMES)}, got {uri!r}")
    if not (0 <= start[0] <= arena[0] and 0 <= start[1] <= arena[1]):
        frame = f" from {list(origin)}" if any(origin) else ""
        f.fail(f"{where}.{start_field}", f"{list(given or start)} is outside the arena {arena}{frame}"
               + (" (set [arena] size and origin in a TOML file with crazyswarm2 = ..., see examples/crazyswarm2)" if given else ""))
    return Robot(name, uri, agent_id, body, (float(start[0]), float(start[1])))


def toml_robots(f: Fields, doc: dict, arena) -> list[tuple[Robot, Fields, str]]:
    robot_tables = f.array_of_tables(f.required(doc, "robots", "robots"), "robots")
    if not robot_tables:
        f.fail("robots", "needs at least one [[robots]] table")
    robots = []
    for k, r in enumerate(robot_tables):
        where = f"robots[{k}]"
        f.keys(r, ("name", "uri", "id", "body", "start"), where)
        name = f.text(f.required(r, "name", f"{where}.name"), f"{where}.name")
        uri = f.text(f.required(r, "uri", f"{where}.uri"), f"{where}.uri")
        agent_id = f.integer(f.required(r, "id", f"{where}.id"), f"{where}.id", low=0)
        start = f.pair(f.required(r, "start", f"{where}.start"), f"{where}.start")
        robots.append((_robot(f, where, name, uri, agent_id, f.text(r.get("body", name), f"{where}.body"), start, "start", arena), f, where))
    return robots


def crazyswarm2_robots(doc: dict, source: str, arena, origin) -> list[tuple[Robot, Fields, str]]:
    """The enabled robots of a Crazyswarm2 `crazyflies.yaml` (its other settings are Crazyswarm2's business and
    left alone); agent ids in the file's order; `initial_position` is in the mocap frame."""
    f = Fields(source, ConfigError)
    table = f.required(doc, "robots", "robots")
    if not isinstance(table, dict) or not table:
        f.fail("robots", "expected a mapping of robot names to {enabled, uri, initial_position, type}")
    types = doc.get("robot_types")
    robots = []
    for name, r in table.items():
        where = f"robots.{name}"
        if not isinstance(r, dict):
            f.fail(where, "expected a mapping {enabled, uri, initial_position, type}")
        enabled = r.get("enabled", True)
        if not isinstance(enabled, bool):
            f.fail(f"{where}.enabled", f"expected true or false, got {enabled!r}")
        if not enabled:
            continue
        uri = f.text(f.required(r, "uri", f"{where}.uri"), f"{where}.uri")
        position = f.vector(f.required(r, "initial_position", f"{where}.initial_position"), f"{where}.initial_position", 3)
        x, y = position[0], position[1]
        if "type" in r and isinstance(types, dict) and r["type"] not in types:
            f.fail(f"{where}.type", f"{r['type']!r} is not one of robot_types ({', '.join(map(str, types))})")
        start = (x - origin[0], y - origin[1])
        robots.append((_robot(f, where, str(name), uri, len(robots), str(name), start, "initial_position", arena, list(position), origin), f, where))
    if not robots:
        f.fail("robots", "no robot is enabled")
    return robots
