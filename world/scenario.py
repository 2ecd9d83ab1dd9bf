"""Scenarios: the arena, the target and its motion, the agents' start positions and the obstacles.

One in-memory form (`Scenario`), two ways in: `generate()` (seeded, see docs/scenarios.md for the rules that
keep it feasible) and `load()` of a TOML file; one way out, `dump()`, so any generated episode can be shared,
edited and rerun with `--scenario-file`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from world.messages import Ring

TARGET_MOTIONS = ("static", "constant_velocity", "circle")
AGENT_RADIUS = 0.2  # m
ARENA = (15.0, 15.0)  # m
TIME_LIMITS = {"static": 30.0, "moving": 60.0}  # s


class ScenarioError(ValueError):
    """A malformed scenario; the message names the file (when there is one) and the bad field."""


@dataclass(frozen=True)
class Obstacle:
    position: tuple[float, float]
    radius: float
    velocity: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class Target:
    position: tuple[float, float]
    motion: str = "static"
    velocity: tuple[float, float] = (0.0, 0.0)  # constant_velocity
    center: tuple[float, float] = (0.0, 0.0)  # circle
    angular_speed: float = 0.0  # circle, rad/s about `center`, starting from `position`


@dataclass(frozen=True)
class Scenario:
    arena: tuple[float, float]
    target: Target
    agents: tuple[tuple[float, float], ...]
    obstacles: tuple[Obstacle, ...] = ()
    agent_radius: float = AGENT_RADIUS
    ring: Ring = field(default_factory=Ring)
    time_limit: float = 30.0
    name: str = "custom"
    seed: int | None = None

    @property
    def moving(self) -> bool:
        return any(o.velocity != (0.0, 0.0) for o in self.obstacles)


def ring_radius_for(n_agents: int, agent_radius: float = AGENT_RADIUS, base: float = 1.0, gap: float = 0.4) -> float:
    """r_d: 1 m as in the paper's Fig. 1, grown for large swarms so that neighbours on the ring keep `gap`
    between their surfaces (chord 2 r_d sin(pi/N) >= 2 r + gap)."""
    if n_agents < 2:
        return base
    need = (2 * agent_radius + gap) / (2 * math.sin(math.pi / n_agents))
    return max(base, math.ceil(need * 10) / 10)


def ring_for(n_agents: int, agent_radius: float = AGENT_RADIUS) -> Ring:
    """Capture tolerances: eps_r = 0.1 m and eps_phi = 15 deg as in the paper's experiments, eps_phi shrunk
    below half the slot spacing (pi / N) so the slot an agent sits in is never ambiguous."""
    eps_phi = min(math.radians(15.0), 0.45 * math.pi / max(n_agents, 1))
    return Ring(radius=ring_radius_for(n_agents, agent_radius), eps_r=0.1, eps_phi=eps_phi)


def target_state(target: Target, t: float, arena: tuple[float, float], keep_out: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Target (position, velocity, acceleration) at time t. A constant-velocity target is reflected so its
    capture ring (radius `keep_out`) stays inside the arena."""
    p0 = np.asarray(target.position, dtype=float)
    if target.motion == "static":
        return p0, np.zeros(2), np.zeros(2)
    if target.motion == "circle":
        c = np.asarray(target.center, dtype=float)
        w = float(target.angular_speed)
        ang = w * t
        rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
        rel = rot @ (p0 - c)
        vel = w * np.array([-rel[1], rel[0]])
        return c + rel, vel, -(w * w) * rel
    v = np.asarray(target.velocity, dtype=float)
    pos, vel = np.empty(2), np.empty(2)
    for k in range(2):
        lo, hi = keep_out, arena[k] - keep_out
        pos[k], vel[k] = _reflect(p0[k], v[k], t, lo, hi)
    return pos, vel, np.zeros(2)


def _reflect(p0: float, v: float, t: float, lo: float, hi: float) -> tuple[float, float]:
    """Position and velocity at time t of a point moving at v between walls lo and hi, bouncing elastically."""
    span = hi - lo
    if span <= 0 or v == 0.0:
        return p0, v
    s = (p0 - lo + v * t) % (2 * span)
    if s <= span:
        return lo + s, v
    return lo + 2 * span - s, -v


# --------------------------------------------------------------------------------------------------------
# Generation
# --------------------------------------------------------------------------------------------------------

GENERATED_KINDS = ("static", "moving")
TARGET_MARGIN = 0.5  # m, target ring (plus an agent) kept this far from every wall
CLUSTER_DISTANCE = (4.0, 8.0)  # m, agent cluster centre from the target
CLUSTER_WALL_MARGIN = 1.5  # m
AGENT_WALL_MARGIN = 0.5  # m, agent start centres from every wall
AGENT_SPACING = 0.8  # m, between agent start centres
OBSTACLE_RADII = (0.3, 1.0)  # m
OBSTACLE_MAX_SPEED = 0.5  # m/s, moving kind
RING_CLEARANCE = 0.3  # m, obstacle surface beyond ring.radius + eps_r + agent radius
START_CLEARANCE = 0.5  # m, obstacle surface beyond agent radius from every start centre
GRID_RESOLUTION = 0.1  # m, feasibility raster
GRID_INFLATION = 0.05  # m, beyond obstacle radius + agent radius
DRAWS_PER_OBSTACLE = 2000
DRAW_BATCH = 64  # obstacle candidates checked at once
OBSTACLE_SET_ATTEMPTS = 100
DEFAULT_MIN_GAP = 0.0  # m: obstacles may touch, not overlap; calibrated so ORCA comes closest to the paper's Table I


def generate(kind: str, n_obstacles: int, n_agents: int = 5, seed: int = 0, min_gap: float | None = DEFAULT_MIN_GAP) -> Scenario:
    """A seeded random episode; the same arguments always give the identical `Scenario`.

    Rules (also in docs/scenarios.md):

    * Arena `ARENA` (15 x 15 m, origin lower-left), agent radius `AGENT_RADIUS`, ring `ring_for(n_agents)`,
      time limit `TIME_LIMITS[kind]`, name ``"{kind}-{n_obstacles}-s{seed}"`` (``"-n{n_agents}"`` appended
      when n_agents != 5), `seed` stored.
    * Target: static, uniform with margin m = ring.radius + ring.eps_r + agent_radius + 0.5 from every wall,
      so the whole capture ring (and an agent on it) fits inside the arena.
    * Agents: a loose cluster. Its centre is at a uniform angle and a distance uniform in [4, 8] m from the
      target, redrawn until it is >= 1.5 m inside every wall. Agents are rejection-sampled uniformly in a disc
      of radius max(1.5, 0.5 sqrt(n_agents)) about that centre, each >= 0.5 m inside the walls and >= 0.8 m
      (centre to centre) from the others; after 200 failed draws in a row the disc grows by 10 %.
    * Obstacles: radius uniform in [0.3, 1.0], centre uniform such that the circle lies in the arena. A draw
      is rejected if its surface is closer than ring.radius + ring.eps_r + agent_radius + 0.3 to the target
      centre (capture ring kept clear), closer than agent_radius + 0.5 to any agent start centre (starts kept
      clear), or - unless min_gap is None, which lets obstacles overlap and touch - closer than min_gap to an
      accepted obstacle's surface. Up to 2000 draws per obstacle; if one cannot be placed the whole set is
      restarted. Moving kind: velocity of uniform direction and speed uniform in [0, 0.5] m/s; static: zero.
    * Feasibility (`is_feasible`): on a 0.1 m raster, every agent start must lie in the free component of the
      target. Otherwise the obstacle set is redrawn; after 100 obstacle-set attempts (placement restarts and
      infeasible sets both count) ScenarioError is raised.

    Two RNG streams: ``default_rng([seed, 0, n_agents])`` draws the target and the agent starts, so a seed
    gives the same target and starts for every obstacle count and both kinds;
    ``default_rng([seed, 1, n_obstacles, kind == "moving", n_agents])`` draws the obstacles. min_gap is not
    part of the obstacle stream: changing only min_gap replays the same draws with a different rejection rule.
    """
    if kind not in GENERATED_KINDS:
        raise ScenarioError(f"kind: expected one of {', '.join(GENERATED_KINDS)}, got {kind!r}")
    for label, value, low in (("n_obstacles", n_obstacles, 0), ("n_agents", n_agents, 1), ("seed", seed, 0)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ScenarioError(f"{label}: expected an integer >= {low}, got {value!r}")
    if min_gap is not None and not (math.isfinite(min_gap) and min_gap >= 0):
        raise ScenarioError(f"min_gap: expected a number >= 0 or None, got {min_gap!r}")
    n_obstacles, n_agents, seed = int(n_obstacles), int(n_agents), int(seed)

    arena = ARENA
    agent_radius = AGENT_RADIUS
    ring = ring_for(n_agents, agent_radius)
    keep = ring.radius + ring.eps_r + agent_radius

    start_rng = np.random.default_rng([seed, 0, n_agents])
    target_pos = _draw_target(start_rng, arena, keep + TARGET_MARGIN)
    agents = _draw_agents(start_rng, arena, target_pos, n_agents)
    target = Target(position=(float(target_pos[0]), float(target_pos[1])))

    obstacle_rng = np.random.default_rng([seed, 1, n_obstacles, int(kind == "moving"), n_agents])
    name = f"{kind}-{n_obstacles}-s{seed}" + ("" if n_agents == 5 else f"-n{n_agents}")
    agent_tuple = tuple((float(x), float(y)) for x, y in agents)
    for _ in range(OBSTACLE_SET_ATTEMPTS):
        obstacles = _draw_obstacles(
            obstacle_rng, arena, n_obstacles, target_pos, agents,
            ring_keep=keep + RING_CLEARANCE, start_keep=agent_radius + START_CLEARANCE,
            min_gap=min_gap, moving=kind == "moving",
        )
        if obstacles is None:
            continue
        scenario = Scenario(
            arena=arena, target=target, agents=agent_tuple, obstacles=obstacles, agent_radius=agent_radius,
            ring=ring, time_limit=TIME_LIMITS[kind], name=name, seed=seed,
        )
        if is_feasible(scenario):
            return scenario
    raise ScenarioError(
        f"{name}: obstacles: no feasible set of {n_obstacles} obstacles (min_gap={min_gap}) "
        f"in {OBSTACLE_SET_ATTEMPTS} attempts; use fewer obstacles or a smaller min_gap"
    )


def _draw_target(rng: np.random.Generator, arena: tuple[float, float], margin: float) -> np.ndarray:
    if 2 * margin >= min(arena):
        raise ScenarioError(f"ring: a capture ring with wall margin {margin:.2f} m does not fit in the arena {arena}")
    u = rng.random(2)
    return np.array([margin + u[0] * (arena[0] - 2 * margin), margin + u[1] * (arena[1] - 2 * margin)])


def _draw_agents(rng: np.random.Generator, arena: tuple[float, float], target: np.ndarray, n: int) -> np.ndarray:
    size = np.asarray(arena, dtype=float)
    for _ in range(100_000):
        u = rng.random(2)
        ang = 2 * math.pi * u[0]
        dist = CLUSTER_DISTANCE[0] + u[1] * (CLUSTER_DISTANCE[1] - CLUSTER_DISTANCE[0])
        centre = target + dist * np.array([math.cos(ang), math.sin(ang)])
        if np.all(centre >= CLUSTER_WALL_MARGIN) and np.all(centre <= size - CLUSTER_WALL_MARGIN):
            break
    else:  # cannot happen in a 15 m arena; guards smaller ones
        raise ScenarioError("agents: no cluster centre 4-8 m from the target fits in the arena")
    disc = max(1.5, 0.5 * math.sqrt(n))
    placed = np.empty((n, 2))
    count, failures = 0, 0
    while count < n:
        u = rng.random(2)
        rho, ang = disc * math.sqrt(u[0]), 2 * math.pi * u[1]
        p = centre + rho * np.array([math.cos(ang), math.sin(ang)])
        ok = np.all(p >= AGENT_WALL_MARGIN) and np.all(p <= size - AGENT_WALL_MARGIN)
        if ok and count:
            ok = np.min(np.sum((placed[:count] - p) ** 2, axis=1)) >= AGENT_SPACING**2
        if ok:
            placed[count] = p
            count += 1
            failures = 0
        else:
            failures += 1
            if failures >= 200:
                disc *= 1.1
                failures = 0
    return placed


def _draw_obstacles(
    rng: np.random.Generator, arena: tuple[float, float], n: int, target: np.ndarray, agents: np.ndarray,
    ring_keep: float, start_keep: float, min_gap: float | None, moving: bool,
) -> tuple[Obstacle, ...] | None:
    """One obstacle set, or None if some obstacle could not be placed in DRAWS_PER_OBSTACLE draws."""
    lo_r, hi_r = OBSTACLE_RADII
    centres = np.empty((n, 2))
    radii = np.empty(n)
    out: list[Obstacle] = []
    for k in range(n):
        # Candidates are drawn in batches of DRAW_BATCH and checked together; the first acceptable one in
        # draw order is taken and the rest of its batch is discarded (deterministic, and still at most
        # DRAWS_PER_OBSTACLE candidates per obstacle).
        drawn, found = 0, None
        while found is None and drawn < DRAWS_PER_OBSTACLE:
            m = min(DRAW_BATCH, DRAWS_PER_OBSTACLE - drawn)
            drawn += m
            u = rng.random((m, 3))
            r = lo_r + u[:, 0] * (hi_r - lo_r)
            c = np.stack([r + u[:, 1] * (arena[0] - 2 * r), r + u[:, 2] * (arena[1] - 2 * r)], axis=1)
            ok = np.hypot(*(c - target).T) - r >= ring_keep
            if len(agents):
                d = np.hypot(c[:, None, 0] - agents[None, :, 0], c[:, None, 1] - agents[None, :, 1])
                ok &= d.min(axis=1) - r >= start_keep
            if min_gap is not None and k:
                d = np.hypot(c[:, None, 0] - centres[None, :k, 0], c[:, None, 1] - centres[None, :k, 1])
                ok &= (d - radii[None, :k]).min(axis=1) - r >= min_gap
            hits = np.flatnonzero(ok)
            if hits.size:
                found = int(hits[0])
        if found is None:
            return None
        c, r = c[found], float(r[found])
        centres[k], radii[k] = c, r
        velocity = (0.0, 0.0)
        if moving:
            v = rng.random(2)
            ang, speed = 2 * math.pi * v[0], OBSTACLE_MAX_SPEED * v[1]
            velocity = (speed * math.cos(ang), speed * math.sin(ang))
        out.append(Obstacle(position=(float(c[0]), float(c[1])), radius=float(r), velocity=velocity))
    return tuple(out)


def free_grid(scenario: Scenario, resolution: float = GRID_RESOLUTION) -> np.ndarray:
    """Boolean raster (rows = y, columns = x, cell (i, j) centred at ((j + .5) res, (i + .5) res)) of where an
    agent's centre may be at t = 0: not within radius + agent_radius + 0.05 of an obstacle centre, not within
    agent_radius of a wall."""
    w, h = scenario.arena
    nx, ny = max(1, math.ceil(w / resolution - 1e-9)), max(1, math.ceil(h / resolution - 1e-9))
    xs, ys = (np.arange(nx) + 0.5) * resolution, (np.arange(ny) + 0.5) * resolution
    r = scenario.agent_radius
    free = ((ys >= r) & (ys <= h - r))[:, None] & ((xs >= r) & (xs <= w - r))[None, :]
    if scenario.obstacles:
        pos = np.array([o.position for o in scenario.obstacles], dtype=float)
        reach = np.array([o.radius for o in scenario.obstacles], dtype=float) + r + GRID_INFLATION
        for start in range(0, len(pos), 64):  # bounded memory: (64, ny, nx) at a time
            sl = slice(start, start + 64)
            dx2 = (xs[None, :] - pos[sl, 0, None]) ** 2
            dy2 = (ys[None, :] - pos[sl, 1, None]) ** 2
            hit = (dy2[:, :, None] + dx2[:, None, :]) <= (reach[sl] ** 2)[:, None, None]
            free &= ~hit.any(axis=0)
    return free


def is_feasible(scenario: Scenario, resolution: float = GRID_RESOLUTION) -> bool:
    """True if every agent start lies in the same 4-connected free component as the target (at t = 0) on the
    `free_grid` raster, i.e. a path of free cells joins each agent to the target."""
    from scipy import ndimage

    free = free_grid(scenario, resolution)
    labels, _ = ndimage.label(free)  # default structure: 4-connectivity in 2-D
    ny, nx = free.shape

    def cell(p) -> tuple[int, int]:
        j = min(max(int(math.floor(p[0] / resolution)), 0), nx - 1)
        i = min(max(int(math.floor(p[1] / resolution)), 0), ny - 1)
        return i, j

    goal = labels[cell(scenario.target.position)]
    return bool(goal) and all(labels[cell(a)] == goal for a in scenario.agents)


# --------------------------------------------------------------------------------------------------------
# TOML I/O
# --------------------------------------------------------------------------------------------------------

_TOP_KEYS = ("episode", "capture", "arena", "target", "agents", "obstacles")
_EPISODE_KEYS = ("name", "time_limit", "seed", "agent_radius")
_CAPTURE_KEYS = ("radius", "eps_r", "eps_phi")
_TARGET_KEYS = ("position", "motion", "velocity", "center", "angular_speed")
_MOTION_FIELDS = {"velocity": "constant_velocity", "center": "circle", "angular_speed": "circle"}


def load(path) -> Scenario:
    """Read a scenario TOML file (format: docs/scenarios.md). Errors name the path and the field."""
    from pathlib import Path

    source = str(path)
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise ScenarioError(f"{source}: cannot read: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    return loads(text, source=source)


def loads(text: str, source: str = "<string>") -> Scenario:
    """Parse and validate scenario TOML text. `source` names it in error messages (and, for a file, gives
    the default episode name: the file's stem)."""
    import tomllib

    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {_one_line(str(exc))}") from None
    return _Reader(source).scenario(doc)


def dump(scenario: Scenario) -> str:
    """The TOML text of a scenario; loads(dump(s)) == s exactly (floats are written with repr)."""
    s = scenario
    f = _toml_float
    seed = "" if s.seed is None else f", seed {s.seed}"
    lines = [
        f"# hunt scenario {_toml_str(s.name)}{seed}: {len(s.agents)} agents, {len(s.obstacles)} obstacles.",
        "# Rerun this exact episode by passing this file with --scenario-file; format: docs/scenarios.md.",
        "",
        "[episode]",
        f"name = {_toml_str(s.name)}",
        f"time_limit = {f(s.time_limit)}",
    ]
    if s.seed is not None:
        lines.append(f"seed = {int(s.seed)}")
    lines += [
        f"agent_radius = {f(s.agent_radius)}",
        "",
        "[capture]",
        f"radius = {f(s.ring.radius)}",
        f"eps_r = {f(s.ring.eps_r)}",
        f"eps_phi = {f(s.ring.eps_phi)}  # rad",
        "",
        "[arena]",
        f"size = {_toml_pair(s.arena)}",
        "",
        "[target]",
        f"position = {_toml_pair(s.target.position)}",
        f"motion = {_toml_str(s.target.motion)}",
    ]
    t = s.target
    if t.motion == "constant_velocity" or tuple(t.velocity) != (0.0, 0.0):
        lines.append(f"velocity = {_toml_pair(t.velocity)}")
    if t.motion == "circle" or tuple(t.center) != (0.0, 0.0) or t.angular_speed != 0.0:
        lines.append(f"center = {_toml_pair(t.center)}")
        lines.append(f"angular_speed = {f(t.angular_speed)}")
    for a in s.agents:
        lines += ["", "[[agents]]", f"position = {_toml_pair(a)}"]
    for o in s.obstacles:
        lines += ["", "[[obstacles]]", f"position = {_toml_pair(o.position)}", f"radius = {f(o.radius)}"]
        if tuple(o.velocity) != (0.0, 0.0):
            lines.append(f"velocity = {_toml_pair(o.velocity)}")
    return "\n".join(lines) + "\n"


def save(scenario: Scenario, path) -> None:
    """Write `dump(scenario)` to path (UTF-8)."""
    from pathlib import Path

    Path(path).write_text(dump(scenario), encoding="utf-8")


def _toml_float(x: float) -> str:
    return repr(float(x))  # repr round-trips exactly and is valid TOML (inf/nan too, though loads rejects them)


def _toml_pair(p) -> str:
    return f"[{_toml_float(p[0])}, {_toml_float(p[1])}]"


def _toml_str(s: str) -> str:
    out = []
    for ch in str(s):
        if ch in '"\\':
            out.append("\\" + ch)
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _show(value) -> str:
    """A value as it would look in TOML, shortened, for error messages."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, str):
        text = repr(value)
    elif isinstance(value, dict):
        text = "a table"
    elif isinstance(value, list):
        text = "[" + ", ".join(_show(v) for v in value) + "]"
    else:
        text = repr(value)
    text = _one_line(text)
    return text if len(text) <= 60 else text[:57] + "..."


class _Reader:
    """Validates a parsed TOML document; every error is one line, "{source}: {field}: {problem}"."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, problem: str):
        raise ScenarioError(f"{self.source}: {where}: {_one_line(problem)}")

    def keys(self, table: dict, allowed: tuple[str, ...], prefix: str) -> None:
        for key in table:
            if key not in allowed:
                self.fail(f"{prefix}.{key}" if prefix else key, "unknown field")

    def table(self, doc: dict, key: str, where: str, required: bool) -> dict | None:
        value = doc.get(key)
        if value is None:
            if required:
                self.fail(where, "required section is missing")
            return None
        if not isinstance(value, dict):
            self.fail(where, f"expected a table [{where}], got {_show(value)}")
        return value

    def number(self, value, where: str, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(where, f"expected a {'positive ' if positive else ''}number, got {_show(value)}")
        try:
            x = float(value)
        except OverflowError:
            x = math.inf
        if not math.isfinite(x):
            self.fail(where, f"expected a finite number, got {_show(value)}")
        if positive and not x > 0:
            self.fail(where, f"expected a positive number, got {_show(value)}")
        return x

    def pair(self, value, where: str) -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2 or any(
            isinstance(v, bool) or not isinstance(v, (int, float)) for v in value
        ):
            self.fail(where, f"expected a pair of numbers [x, y], got {_show(value)}")
        return (self.number(value[0], where), self.number(value[1], where))

    def required(self, table: dict, key: str, where: str, why: str = ""):
        if key not in table:
            self.fail(where, f"required field is missing{why}")
        return table[key]

    def inside(self, p: tuple[float, float], arena: tuple[float, float], where: str, margin: float = 0.0) -> None:
        if not (margin <= p[0] <= arena[0] - margin and margin <= p[1] <= arena[1] - margin):
            box = f"[{margin!r}, {arena[0] - margin!r}] x [{margin!r}, {arena[1] - margin!r}]"
            what = f"at least agent_radius ({margin!r}) inside the arena, in {box}" if margin else f"inside the arena {box}"
            self.fail(where, f"expected a point {what}, got {_show(list(p))}")

    def scenario(self, doc: dict) -> Scenario:
        self.keys(doc, _TOP_KEYS, "")

        episode = self.table(doc, "episode", "episode", required=False) or {}
        self.keys(episode, _EPISODE_KEYS, "episode")
        if "name" in episode:
            name = episode["name"]
            if not isinstance(name, str) or not name.strip():
                self.fail("episode.name", f"expected a non-empty string, got {_show(name)}")
        else:
            name = _default_name(self.source)
        seed = episode.get("seed")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            self.fail("episode.seed", f"expected an integer, got {_show(seed)}")
        agent_radius = AGENT_RADIUS
        if "agent_radius" in episode:
            agent_radius = self.number(episode["agent_radius"], "episode.agent_radius", positive=True)

        arena_t = self.table(doc, "arena", "arena", required=True)
        self.keys(arena_t, ("size",), "arena")
        arena = self.pair(self.required(arena_t, "size", "arena.size"), "arena.size")
        if not (arena[0] > 0 and arena[1] > 0):
            self.fail("arena.size", f"expected two positive numbers, got {_show(list(arena))}")

        target = self.target(self.table(doc, "target", "target", required=True), arena)
        agents = self.agents(doc.get("agents"), arena, agent_radius)
        obstacles = self.obstacles(doc.get("obstacles"), arena)

        default_ring = ring_for(len(agents), agent_radius)
        capture = self.table(doc, "capture", "capture", required=False) or {}
        self.keys(capture, _CAPTURE_KEYS, "capture")
        ring = Ring(
            **{
                k: (self.number(capture[k], f"capture.{k}", positive=True) if k in capture else getattr(default_ring, k))
                for k in _CAPTURE_KEYS
            }
        )
        if ring.eps_r >= ring.radius:
            self.fail("capture.eps_r", f"expected less than capture.radius ({ring.radius!r}), got {ring.eps_r!r}")
        if ring.eps_phi > math.pi:
            self.fail("capture.eps_phi", f"expected at most pi radians, got {ring.eps_phi!r}")

        moving = target.motion != "static" or any(o.velocity != (0.0, 0.0) for o in obstacles)
        time_limit = TIME_LIMITS["moving" if moving else "static"]
        if "time_limit" in episode:
            time_limit = self.number(episode["time_limit"], "episode.time_limit", positive=True)

        return Scenario(
            arena=arena, target=target, agents=agents, obstacles=obstacles, agent_radius=agent_radius, ring=ring,
            time_limit=time_limit, name=name, seed=seed,
        )

    def target(self, t: dict, arena: tuple[float, float]) -> Target:
        self.keys(t, _TARGET_KEYS, "target")
        position = self.pair(self.required(t, "position", "target.position"), "target.position")
        self.inside(position, arena, "target.position")
        motion = t.get("motion", "static")
        if motion not in TARGET_MOTIONS:
            self.fail("target.motion", f"expected one of {', '.join(TARGET_MOTIONS)}, got {_show(motion)}")
        for key, owner in _MOTION_FIELDS.items():
            if key in t and motion != owner:
                self.fail(f"target.{key}", f"only used with motion = {owner!r} (motion is {motion!r})")
        kwargs: dict = {}
        why = f" (needed for motion = {motion!r})"
        if motion == "constant_velocity":
            kwargs["velocity"] = self.pair(self.required(t, "velocity", "target.velocity", why), "target.velocity")
        if motion == "circle":
            center = self.pair(self.required(t, "center", "target.center", why), "target.center")
            kwargs["center"] = center
            kwargs["angular_speed"] = self.number(
                self.required(t, "angular_speed", "target.angular_speed", why), "target.angular_speed"
            )
            rho = math.hypot(position[0] - center[0], position[1] - center[1])
            if not (center[0] - rho >= 0 and center[0] + rho <= arena[0] and center[1] - rho >= 0
                    and center[1] + rho <= arena[1]):
                self.fail("target.center", f"the target's circle (radius {rho:.3g} m about {_show(list(center))}) "
                                           "leaves the arena")
        return Target(position=position, motion=motion, **kwargs)

    def array_of_tables(self, value, where: str) -> list:
        if value is None:
            return []
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            self.fail(where, f"expected an array of tables ([[{where}]]), got {_show(value)}")
        return value

    def agents(self, value, arena: tuple[float, float], agent_radius: float) -> tuple[tuple[float, float], ...]:
        items = self.array_of_tables(value, "agents")
        if not items:
            self.fail("agents", "at least one agent is required")
        out: list[tuple[float, float]] = []
        for i, a in enumerate(items):
            where = f"agents[{i}]"
            self.keys(a, ("position",), where)
            p = self.pair(self.required(a, "position", f"{where}.position"), f"{where}.position")
            self.inside(p, arena, f"{where}.position", margin=agent_radius)
            for j, q in enumerate(out):
                d = math.hypot(p[0] - q[0], p[1] - q[1])
                if d < 2 * agent_radius:
                    self.fail(f"{where}.position", f"overlaps agents[{j}] (centres {d:.3g} m apart, "
                                                   f"need at least 2 x agent_radius = {2 * agent_radius!r})")
            out.append(p)
        return tuple(out)

    def obstacles(self, value, arena: tuple[float, float]) -> tuple[Obstacle, ...]:
        out = []
        for i, o in enumerate(self.array_of_tables(value, "obstacles")):
            where = f"obstacles[{i}]"
            self.keys(o, ("position", "radius", "velocity"), where)
            p = self.pair(self.required(o, "position", f"{where}.position"), f"{where}.position")
            self.inside(p, arena, f"{where}.position")
            r = self.number(self.required(o, "radius", f"{where}.radius"), f"{where}.radius", positive=True)
            v = self.pair(o["velocity"], f"{where}.velocity") if "velocity" in o else (0.0, 0.0)
            out.append(Obstacle(position=p, radius=r, velocity=v))
        return tuple(out)


def _default_name(source: str) -> str:
    from pathlib import PurePath

    if source.startswith("<"):
        return "custom"
    return PurePath(source).stem or "custom"
