"""What a viewer derives from the swarm's messages, the same for the live view (tools/view.py), the recordings
(tools/recorder.py) and `hunt sim`'s status line: `Observer.feed` takes every message as it arrives and, with
each world state, gives

- `/scene`: a `foxglove.SceneUpdate` (Foxglove's own typed message from foxglove-sdk, protobuf): the arena,
  the obstacles and their predicted tracks over the planner window, the target and its track, the ring and
  each agent's slot, each agent coloured by its mode with its label, its path and its reserved cells;
- `/agents` (`hunt.agents/1`): per agent its mode, radial error r - r_d, angular error phi - phi_d, whether it
  is in the ring, its compute time and its latency (world state to setpoint, as seen here) and misses;
- `/reservations` (`hunt.reservations/1`): the last planning round as the coordinator's grants describe it
  (every member's priority, the planners' booked cells, the paths they keep clear of), rebuilt from the agents'
  ops and statuses, since grants are query replies a subscriber never sees.

Statuses and setpoints answer a world state after it was published, so the scene of tick k shows the paths of
tick k - 1 and `/agents` at tick k the latency of tick k - 1.
"""

from __future__ import annotations

import math

import numpy as np

from agent.encircle import wrap
from agent.messages import CLAIM_SCHEMA, SCHEMA as SETPOINT_SCHEMA, STATUS_SCHEMA
from agent.params import Params
from agent.planner import ENCIRCLE_CLASS
from world.messages import SCHEMA as WORLD_SCHEMA, WorldState
from world.scoring import ring_membership

SCENE_TOPIC = "/scene"
SCENE_SCHEMA = "foxglove.SceneUpdate"
AGENTS_TOPIC = "/agents"
AGENTS_SCHEMA = "hunt.agents/1"
RESERVATIONS_TOPIC = "/reservations"
RESERVATIONS_SCHEMA = "hunt.reservations/1"
MODE_COLORS = {  # r, g, b
    "encircle": (0.15, 0.45, 0.95), "plan": (0.1, 0.75, 0.3), "beta": (1.0, 0.55, 0.0),
    "hover": (0.55, 0.55, 0.55), "orca": (0.6, 0.3, 0.85),
}


def polar_error(x: float, y: float, target, r_d: float, phi_d: float) -> tuple[float, float]:
    """(r - r_d, phi - phi_d wrapped to [-pi, pi)) of a position around the target."""
    dx, dy = x - target[0], y - target[1]
    return float(math.hypot(dx, dy) - r_d), float(wrap(math.atan2(dy, dx) - phi_d))


def agents_schema() -> dict:
    from world.wire import BOOL, INT, NUM, STR, array, obj

    agent = obj({"id": INT, "mode": STR, "radial": NUM, "angular": NUM, "in_ring": BOOL, "compute_ms": NUM,
                 "latency_ms": NUM, "missed": INT},
                "radial error (m), angular error (rad), compute (ms) and world-to-setpoint latency as seen by the "
                "viewer (ms) of the tick before; missed: setpoints that did not come before the next world state")
    return obj({"tick": INT, "time": NUM, "in_ring": INT, "agents": array(agent)},
               "Each hunting agent at one world state, for plots", AGENTS_SCHEMA)


def reservations_schema() -> dict:
    from world.wire import INT, array, obj

    claim = obj({"id": INT, "priority": array(INT, 2), "cells": array(array(INT, 2)), "booked": {"type": "boolean"}},
                "cells at planner layers 0..T; booked: a planner's path (false: a non-planner's predicted path, kept clear by the planners)")
    return obj({"round": INT, "priorities": array(array(INT, 2)), "claims": array(claim)},
               "A planning round as the coordinator's grants give it: [class, id] per member (1 plans), the cells held",
               RESERVATIONS_SCHEMA)


class Observer:
    def __init__(self, params: Params = Params(), height: float | None = None) -> None:
        self.params = params
        self.height = params.height if height is None else height
        self.statuses: dict[int, dict] = {}  # agent -> its latest status
        self.world: WorldState | None = None
        self.world_at = 0  # ns, when the latest world state came
        self.answered: dict[int, int] = {}  # agent -> ns its setpoint for the latest world state came
        self.missed: dict[int, int] = {}
        self.latency: dict[int, float] = {}  # ms, of the tick before
        self.priorities: dict[int, dict[int, tuple]] = {}  # round -> agent -> priority (from `done` ops)

    def feed(self, schema: str, message: dict, recv_ns: int, wanted=None) -> list[tuple[str, str, object]]:
        """The derived messages (topic, schema, SceneUpdate or dict) this message completes, of the topics in
        `wanted` (None: all); [] for most messages."""
        if schema == STATUS_SCHEMA:
            self.statuses[int(message["id"])] = message
        elif schema == SETPOINT_SCHEMA:
            if self.world is not None and int(message["tick"]) == self.world.tick:
                self.answered.setdefault(int(message["id"]), recv_ns)
        elif schema == CLAIM_SCHEMA:
            if message["op"] == "done":
                self.priorities.setdefault(int(message["round"]), {})[int(message["id"])] = tuple(message["priority"])
        elif schema == WORLD_SCHEMA:
            return self._on_world(message, recv_ns, wanted)
        return []

    def _on_world(self, message: dict, recv_ns: int, wanted) -> list:
        try:
            world = WorldState.from_dict(message)
        except ValueError:
            return []
        before = self.world
        if before is not None:
            for a in before.agent_ids.tolist():
                if a in self.answered:
                    self.latency[a] = round((self.answered[a] - self.world_at) / 1e6, 3)
                else:
                    self.missed[a] = self.missed.get(a, 0) + 1
        self.world, self.world_at, self.answered = world, recv_ns, {}
        want = {SCENE_TOPIC, AGENTS_TOPIC, RESERVATIONS_TOPIC} if wanted is None else set(wanted)
        reservations = self.reservations(world.tick - 1) if want & {SCENE_TOPIC, RESERVATIONS_TOPIC} else None
        for r in [r for r in self.priorities if r < world.tick - 1]:
            del self.priorities[r]
        out = []
        if SCENE_TOPIC in want:
            out.append((SCENE_TOPIC, SCENE_SCHEMA, self.scene(world, reservations, recv_ns)))
        if AGENTS_TOPIC in want:
            out.append((AGENTS_TOPIC, AGENTS_SCHEMA, self.agents(world)))
        if RESERVATIONS_TOPIC in want:
            out.append((RESERVATIONS_TOPIC, RESERVATIONS_SCHEMA, reservations))
        return out

    def slot(self, agent_id: int) -> float | None:
        st = self.statuses.get(agent_id)
        return None if st is None else float(st["phi_d"])

    def agents(self, world: WorldState) -> dict:
        ok = ring_membership(world)
        out = []
        for i, a in enumerate(world.agent_ids.tolist()):
            st = self.statuses.get(a, {})
            phi_d = self.slot(a)
            x, y = world.agent_states[i, 0:2]
            radial, angular = polar_error(x, y, world.target_position, world.ring.radius, 0.0 if phi_d is None else phi_d)
            out.append({"id": a, "mode": st.get("mode", "unknown"), "radial": round(radial, 4),
                        "angular": round(angular, 4) if phi_d is not None else 0.0, "in_ring": bool(ok[i]),
                        "compute_ms": float(st.get("compute_ms", 0.0)), "latency_ms": self.latency.get(a, 0.0),
                        "missed": self.missed.get(a, 0)})
        return {"schema": AGENTS_SCHEMA, "tick": world.tick, "time": round(world.time, 6), "in_ring": int(ok.sum()),
                "agents": out}

    def cells(self, agent_id: int, world: WorldState) -> np.ndarray | None:
        """An agent's path of its latest status as planner cells (what it booked, or its predicted path)."""
        st = self.statuses.get(agent_id)
        if st is None or len(st["path"]) == 0:
            return None
        from agent.costgrid import Grid

        return Grid(world.arena[0], world.arena[1], self.params.cell).cell_of(np.asarray(st["path"], dtype=float))

    def reservations(self, round_id: int) -> dict:
        """The round's priorities and held cells: each planner's path as it booked it, and, in a round with a
        planner, each other agent's predicted path, which the planners keep clear of (they book it for it as
        far as it is free, predicted with the planners held: `coordinator.table.derived_claims`,
        `Forecast.claim_cells`; not redone here, it costs 20 ms at 20 agents)."""
        world = self.world
        prio = self.priorities.get(round_id, {})
        claims = []
        if world is not None and any(p[0] != ENCIRCLE_CLASS for p in prio.values()):
            for a, p in sorted(prio.items(), key=lambda ap: ap[1]):
                cells = self.cells(a, world)
                if cells is not None:
                    claims.append({"id": a, "priority": list(p), "cells": cells.tolist(), "booked": p[0] != ENCIRCLE_CLASS})
        return {"schema": RESERVATIONS_SCHEMA, "round": int(round_id), "priorities": [list(p) for p in sorted(prio.values())],
                "claims": claims}

    def scene(self, world: WorldState, reservations: dict, stamp_ns: int):
        """The `foxglove.SceneUpdate` of a world state: everything is replaced each time (one deletion of all)."""
        from foxglove.messages import (
            Color, CubePrimitive, CylinderPrimitive, LinePrimitive, LinePrimitiveLineType, Point3, Pose, Quaternion,
            SceneEntity, SceneEntityDeletion, SceneEntityDeletionType, SceneUpdate, SpherePrimitive, TextPrimitive,
            Timestamp, Vector3,
        )

        z = self.height
        stamp = Timestamp(sec=stamp_ns // 1_000_000_000, nsec=stamp_ns % 1_000_000_000)
        still = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)

        def pose(x, y, h=z):
            return Pose(position=Vector3(x=float(x), y=float(y), z=float(h)), orientation=still)

        def color(rgb, a=1.0):
            return Color(r=rgb[0], g=rgb[1], b=rgb[2], a=a)

        def line(points, rgb, a=1.0, width=0.03, loop=False):
            return LinePrimitive(type=LinePrimitiveLineType.LineLoop if loop else LinePrimitiveLineType.LineStrip,
                                 pose=pose(0, 0, 0), thickness=width, points=[Point3(x=float(x), y=float(y), z=float(h)) for x, y, h in points],
                                 color=color(rgb, a))

        def entity(eid, **primitives):
            return SceneEntity(timestamp=stamp, frame_id="world", id=eid, **primitives)

        p = self.params
        t_f = p.dt_plan * (p.layers - 1)
        w, h = world.arena
        grey = (0.6, 0.6, 0.6)
        entities = [entity("arena", lines=[line([(0, 0, 0), (w, 0, 0), (w, h, 0), (0, h, 0)], grey, width=0.05, loop=True)])]
        obstacles, tracks = [], []
        for (x, y), (vx, vy), rad in zip(world.obstacle_positions, world.obstacle_velocities, world.obstacle_radii):
            size = Vector3(x=2 * float(rad), y=2 * float(rad), z=z)
            obstacles.append(CylinderPrimitive(pose=pose(x, y, z / 2), size=size, bottom_scale=1.0, top_scale=1.0,
                                               color=color((0.4, 0.4, 0.45), 0.85)))
            if vx or vy:  # where it will be over the planner window, at constant velocity (what the agents assume)
                ex, ey = x + t_f * vx, y + t_f * vy
                tracks.append(line([(x, y, z), (ex, ey, z)], (0.4, 0.4, 0.45), 0.8, width=0.02))
                obstacles.append(CylinderPrimitive(pose=pose(ex, ey, z / 2), size=size, bottom_scale=1.0, top_scale=1.0,
                                                   color=color((0.4, 0.4, 0.45), 0.2)))
        entities.append(entity("obstacles", cylinders=obstacles, lines=tracks))
        tx, ty = world.target_position
        tvx, tvy = world.target_velocity
        r = world.ring.radius
        red = (0.9, 0.1, 0.1)
        ring = [(tx + r * math.cos(a), ty + r * math.sin(a), z) for a in np.linspace(0, 2 * math.pi, 64, endpoint=False)]
        target_lines = [line(ring, red, 0.6, width=0.02, loop=True)]
        if tvx or tvy:
            target_lines.append(line([(tx, ty, z), (tx + t_f * tvx, ty + t_f * tvy, z)], red, 0.6, width=0.02))
        entities.append(entity("target", spheres=[SpherePrimitive(pose=pose(tx, ty), size=Vector3(x=0.3, y=0.3, z=0.3), color=color(red))],
                               lines=target_lines))
        held = {c["id"]: c for c in reservations["claims"]}
        for i, a in enumerate(world.agent_ids.tolist()):
            st = self.statuses.get(a, {})
            mode = st.get("mode", "hover")
            rgb = MODE_COLORS.get(mode, grey)
            x, y = world.agent_states[i, 0:2]
            d = 2 * float(world.agent_radii[i])
            parts = dict(
                spheres=[SpherePrimitive(pose=pose(x, y), size=Vector3(x=d, y=d, z=d), color=color(rgb))],
                texts=[TextPrimitive(pose=pose(x, y, z + 0.35), billboard=True, font_size=14.0, scale_invariant=True,
                                     color=color((1.0, 1.0, 1.0)), text=f"{a} {mode}")],
                lines=[], cubes=[])
            phi_d = self.slot(a)
            if phi_d is not None:
                sx, sy = tx + r * math.cos(phi_d), ty + r * math.sin(phi_d)
                parts["cubes"].append(CubePrimitive(pose=pose(sx, sy), size=Vector3(x=0.12, y=0.12, z=0.12), color=color(rgb, 0.9)))
                parts["lines"].append(line([(x, y, z), (sx, sy, z)], rgb, 0.25, width=0.01))
            path = st.get("path", [])
            if len(path) > 1:
                parts["lines"].append(line([(px, py, z) for px, py in path], rgb, 1.0 if mode == "plan" else 0.6))
            claim = held.get(a)
            if claim is not None:
                size = Vector3(x=p.cell * 0.9, y=p.cell * 0.9, z=0.02)
                alpha = 0.45 if claim["booked"] else 0.2
                parts["cubes"] += [CubePrimitive(pose=pose((cx + 0.5) * p.cell, (cy + 0.5) * p.cell, 0.01), size=size,
                                                 color=color(rgb, alpha)) for cx, cy in claim["cells"]]
            entities.append(entity(f"agent/{a}", **parts))
        return SceneUpdate(deletions=[SceneEntityDeletion(timestamp=stamp, type=SceneEntityDeletionType.All)], entities=entities)
