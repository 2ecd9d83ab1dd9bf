"""Algorithm 3 for one agent: from a world state and a reservation table to a Crazyflie setpoint.

    intent = hunter.prepare(world)                 # steps 1-10: assignment, prediction, beta / plan / encircle
    action = hunter.act(world, intent, table)      # steps 11-16: plan in priority order, track; the setpoint

The two calls serve every clock: the in-process loop calls `act` in priority order with a local table, an
agent process with the coordinator's. `prepare` reads no table; it keeps one bit of state, whether the agent
planned last tick (leaving the planner takes a longer clear horizon). In `act` a planner waits for its turn,
plans around the claims of every better-ranked agent and books its path; every agent then says it is done.
Planning ticks are every `plan_every` ticks (2: once a 0.2 s layer; 1: every tick, as the paper): between
them a planner flies the plan it made and takes no turn (an agent that has just started planning plans at
once).
Encircling (and beta) agents rank (0, id) and send no path: the planners derive theirs from the joint
prediction with the planners held (`coordinator.table.derived_claims`, `Forecast.claim_cells`); planners
rank (1, id). So when the turns go in priority order every planner plans around every non-planner's path
(step 11) and every higher-ranked planner's (Algorithm 2).

What every agent computes identically from the same world state (the angle assignment, the joint prediction,
the cost grid) sits in a `Forecast`; agents sharing a process share it through a `ForecastCache`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from agent import costgrid, formation, planner
from agent.avoidance import Surroundings, beta_input, comes_within
from agent.dynamics import acceleration_to_setpoint, obstacle_tracks
from agent.encircle import EncirclementLaw, assign_slots, encirclement_inputs, predict_encirclement, slot_angles
from agent.limits import limit_one
from agent.lqr import tracking_gain
from agent.messages import Setpoint
from agent.params import Params
from agent.planner import ENCIRCLE_CLASS, PLAN_CLASS, SlotTable
from agent.safety import SafetyScene, safe_input
from agent.tracking import hold_at_first_reversal, horizon_input, spline_reference, tracking_input
from coordinator.table import derived_claims
from world.messages import WorldState

GIVE_WAY_SPEED = 0.05  # m/s: at rest, for the give-way rule (`Hunter._give_way`)
GIVE_WAY_PUSH = 0.5  # m/s^2: a nominal input this large, ...
GIVE_WAY_LEFT = 0.1  # ... of which the safety layer leaves less than this share, holds the agent back
GIVE_WAY_TICKS = 10  # ticks held back in a row before it backs off
GIVE_WAY_GAP = 0.1  # m: surface gap to the better-ranked agent it backs off from
GIVE_WAY_ROOM = 0.3  # m: surface gap at which it stops backing off
GIVE_WAY_S = 2.0  # s: the longest it backs off
GIVE_WAY_TILT = 0.5  # share of the attitude limit it backs off with
GIVE_WAY_OFF_RING = 0.75  # m: the agent it backs off from this far from the ring radius (world/basis.py's band)


@dataclass
class Forecast:
    """Algorithm 3, step 1, and Algorithm 1: what follows from one world state for all agents.

    The encirclement prediction is made at the planner's layer spacing (the paper's 0.2 s), with the LQR gain
    of that period, so layer n of the prediction is layer n of the grid. It is extended on demand: an agent
    leaving the planner checks a longer horizon than one entering it (`Params.exit_window`).
    """

    world: WorldState
    params: Params
    phi_base: np.ndarray  # (N,) each agent row's slot angle from the assignment
    phi_d: np.ndarray  # (N,) desired angle of each agent row: phi_base, turned with the ring (`ring_turn`)
    law: EncirclementLaw  # at the control period
    law_pred: EncirclementLaw  # at the prediction (layer) period
    _predicted: tuple | None = field(default=None, repr=False)  # (positions (K + 1, N, 2), the states at K), set at once
    _cost: np.ndarray | None = field(default=None, repr=False)
    _rescue: np.ndarray | None = field(default=None, repr=False)
    _graph: costgrid.GridGraph | None = field(default=None, repr=False)
    _safety: SafetyScene | None = field(default=None, repr=False)
    _track: np.ndarray | None = field(default=None, repr=False)
    _settled: np.ndarray | None = field(default=None, repr=False)
    _grid: costgrid.Grid | None = field(default=None, repr=False)
    _slots: dict = field(default_factory=dict, repr=False)  # by time: every row's place on the ring
    _cells: dict = field(default_factory=dict, repr=False)  # by row: its predicted path's cells
    _held: dict = field(default_factory=dict, repr=False)  # by held set: every row's predicted cells with them held

    @staticmethod
    def build(world: WorldState, phi_base: np.ndarray, params: Params) -> "Forecast":
        n, drone = len(world.agent_ids), params.drone
        law = EncirclementLaw.build(n, params.weights, drone)
        law_pred = EncirclementLaw.build(n, params.weights, replace(drone, dt=params.dt_plan))
        fc = Forecast(world, params, phi_base, phi_base, law, law_pred)
        if params.ring_turn:
            radius = float(world.agent_radii.max()) if n else 0.2
            tracks = fc.obstacle_steps(int(round(formation.LOOK_AHEAD / params.dt)))
            fc.phi_d = phi_base + formation.rotation(world, phi_base, radius + params.ring_clearance, params.dt, tracks)
        return fc

    def predicted(self, layers: int) -> np.ndarray:
        """Predicted positions (layers, N, 2) at t = 0, dt_plan, ...

        Extended in fixed chunks of the planner window, so the numbers do not depend on which horizon was asked
        for first: an agent alone in its process computes exactly what agents sharing a forecast compute."""
        w, p = self.world, self.params
        chunk = max(p.layers - 1, 1)
        known = self._predicted  # one attribute set at once: a late setpoint's thread may ask too (agent/process.py)
        grown = known
        while grown is None or len(grown[0]) < layers:
            have = 0 if grown is None else len(grown[0])
            start = w.agent_states if grown is None else grown[1]
            t0 = p.dt_plan * max(have - 1, 0)
            more, state = predict_encirclement(
                start, w.target_position + t0 * w.target_velocity, w.target_velocity, self.phi_d, w.ring.radius,
                self.law_pred, chunk,
            )
            grown = (more if grown is None else np.concatenate([grown[0], more[1:]]), state)
        if grown is not known:
            self._predicted = grown
        return grown[0][:layers]

    @property
    def has_prediction(self) -> bool:
        return self._predicted is not None

    def obstacle_steps(self, steps: int) -> np.ndarray:
        """Obstacle centres (steps + 1, M, 2) every control period from now, as the world moves them: at constant
        velocity, bouncing off the walls (the simulator's own rule, `dynamics.bounce`). Computed once per world
        state for the longest horizon asked; the planner, the interaction test and the safety layer share it."""
        w, p = self.world, self.params
        if self._track is None or len(self._track) < steps + 1:
            longest = max(steps, int(round(p.exit_window / p.dt)))
            self._track = obstacle_tracks(w.obstacle_positions, w.obstacle_velocities, w.obstacle_radii, w.arena, longest, p.dt)
        return self._track[: steps + 1]

    def obstacle_track(self, layers: int) -> np.ndarray:
        """Obstacle centres (layers, M, 2) at t = 0, dt_plan, ... (Algorithm 1, step 1), from `obstacle_steps`."""
        per = self.params.layer_steps
        return self.obstacle_steps((layers - 1) * per)[::per]

    def safety_scene(self) -> SafetyScene:
        """What the safety layer of every agent needs from this world state (computed once)."""
        if self._safety is None:
            w = self.world
            p = self.params
            steps = max(int(round(p.safety.safety_horizon / p.dt)), 1)
            self._safety = SafetyScene(w.agent_states, w.agent_radii, w.obstacle_positions, w.obstacle_velocities,
                                       w.obstacle_radii, w.arena, p.safety, p.drone, self.obstacle_steps(steps))
        return self._safety

    @property
    def grid(self) -> costgrid.Grid:
        if self._grid is None:
            self._grid = costgrid.Grid(self.world.arena[0], self.world.arena[1], self.params.cell)
        return self._grid

    def cell_costs(self, rescue: bool = False) -> np.ndarray:
        """Per planner layer and cell (L, nx, ny): BLOCKED where the agent would touch an obstacle, `j_margin`
        within `plan_margin` of that, 0 elsewhere - computed on first use, once per world state. Obstacles are
        grown by what the grid cannot see: a path between cell centres passes up to half a cell diagonal from
        the nearest centre, and an obstacle moves |v| dt_plan / 2 either side of a layer's instant.

        `rescue`: the same grid with the blocked cells at `rescue_margin` instead of `hard_margin`, for an agent
        that has no way to its goal in the first (a gap the grid closes that the agent fits through: the
        safety layer, not the grid, keeps its clearance)."""
        if rescue:
            if self._rescue is None:
                self._rescue = self._costs(rescue=True)
            return self._rescue
        if self._cost is None:
            self._cost = self._costs(rescue=False)
        return self._cost

    def _costs(self, rescue: bool) -> np.ndarray:
        p, w = self.params, self.world
        hard_margin = p.rescue_margin if rescue else p.hard_margin
        radius = self._agent_radius()
        centers = self.obstacle_track(p.layers)
        radii, pad = self._grown_radii(), self._pad()
        cost = costgrid.obstacle_costs(self.grid, centers, radii, pad + hard_margin, pad + p.plan_margin, p.j_margin,
                                       costgrid.BLOCKED)
        if p.necks:
            # a gap the safety layer lets no agent through is closed, whatever the cells say; in the rescue grid
            # a gap it does let one through is opened, where no cell centre hits its clear part
            fits = 2 * (radius + p.safety.safety_gap)
            costgrid.shape_necks(cost, self.grid, centers, radii, fits, pad + hard_margin, costgrid.BLOCKED,
                                 p.j_margin if rescue else None)
        return cost

    def _agent_radius(self) -> float:
        return float(self.world.agent_radii.max()) if len(self.world.agent_radii) else 0.2

    def _grown_radii(self) -> np.ndarray:
        """Obstacle radii as the grid sees them: grown by their motion either side of a layer's instant."""
        w = self.world
        return w.obstacle_radii + np.hypot(w.obstacle_velocities[:, 0], w.obstacle_velocities[:, 1]) * self.params.dt_plan / 2

    def _pad(self) -> float:
        """What the grid adds to a grown obstacle radius besides the margin: the agent, and with `cover_grid` the
        half cell diagonal a path between cell centres can miss."""
        p = self.params
        return self._agent_radius() + (p.cell / np.sqrt(2) if p.cover_grid else 0.0)

    def grid_graph(self) -> costgrid.GridGraph | None:
        """The 8-connected graph of the cells free at t_f, shared by every agent's wavefronts this tick."""
        p = self.params
        if p.connectivity != 8:
            return None
        if self._graph is None:
            last = self.cell_costs()[-1]
            toll = costgrid.margin_tolls(last) if p.margin_wavefront else None
            self._graph = costgrid.GridGraph(last < costgrid.BLOCKED, p.j_s + p.j_t, costgrid.SQRT2 * p.j_s + p.j_t, toll)
        return self._graph

    def goal_cell(self, row: int) -> tuple[int, int]:
        """Where the planner leads an agent at t_f: the target's cell (the paper) or the agent's own slot on
        the ring (plan_goal = "slot"), both predicted at constant velocity. A slot a moving obstacle covers at
        t_f is waited for behind the obstacle (`trailing_goal`), where it comes free first."""
        p, w = self.params, self.world
        t_f = p.dt_plan * (p.layers - 1)
        goal = self.slot(row, t_f) if p.plan_goal == "slot" else w.target_position + t_f * w.target_velocity
        ix, iy = self.grid.cell_of(goal)
        cell = int(ix), int(iy)
        if p.plan_goal == "slot" and p.trailing_goal and len(w.obstacle_radii):
            return self._behind_cover(goal, cell)
        return cell

    def _behind_cover(self, goal: np.ndarray, cell: tuple[int, int]) -> tuple[int, int]:
        """`cell` (the goal's) if it is free at t_f; else the cell behind the trailing edge of the moving obstacle
        that covers the goal deepest there, if that cell is free; else `cell`."""
        p, w = self.params, self.world
        last = self.cell_costs()[-1]
        if last[cell] < costgrid.BLOCKED:
            return cell
        track = self.obstacle_steps((p.layers - 1) * p.layer_steps)
        centres, velocities = track[-1], (track[-1] - track[-2]) / p.dt  # at t_f, after any bounce
        reach = self._grown_radii() + self._pad() + p.hard_margin  # the grid's blocked disc
        depth = reach - np.hypot(goal[0] - centres[:, 0], goal[1] - centres[:, 1])
        m = int(np.argmax(depth))
        if depth[m] <= 0 or np.hypot(velocities[m, 0], velocities[m, 1]) < planner.TRAIL_MIN_SPEED:
            return cell
        wait = planner.trailing_point(goal, centres[m], velocities[m], float(reach[m]), planner.TRAIL_CELLS * p.cell)
        inside = np.clip(wait, 0.01, np.asarray(w.arena, dtype=float) - 0.01)
        ix, iy = self.grid.cell_of(inside)
        behind = int(ix), int(iy)
        return behind if last[behind] < costgrid.BLOCKED else cell

    def slots(self, t: float = 0.0) -> np.ndarray:
        """Every agent row's place on the ring (N, 2) at time t, the target predicted at constant velocity
        (computed once per world state and time: every planner's goal asks)."""
        if t not in self._slots:
            w = self.world
            ring = np.stack([np.cos(self.phi_d), np.sin(self.phi_d)], axis=1)
            self._slots[t] = w.target_position + t * w.target_velocity + w.ring.radius * ring
            self._slots[t].setflags(write=False)
        return self._slots[t]

    def slot(self, row: int, t: float = 0.0) -> np.ndarray:
        """The agent's place on the ring at time t."""
        return self.slots(t)[row]

    def settled(self) -> np.ndarray:
        """Per agent row: within `final_approach` of its slot, where an agent encircles and never plans (computed
        once per world state: every agent's `prepare` and `interacts` ask)."""
        if self._settled is None:
            gaps = self.world.agent_states[:, 0:2] - self.slots()
            self._settled = np.hypot(gaps[:, 0], gaps[:, 1]) < self.params.final_approach
            self._settled.setflags(write=False)
        return self._settled

    def layer_cells(self, row: int) -> np.ndarray:
        """Agent row's predicted encirclement path as grid cells at the planner layers (computed once per world
        state: every planner derives the others' paths)."""
        if row not in self._cells:
            self._cells[row] = self.grid.cell_of(self.predicted(self.params.layers)[:, row])
            self._cells[row].setflags(write=False)
        return self._cells[row]

    def agent_cells(self, agent_id: int) -> np.ndarray | None:
        """`layer_cells` by agent id; None for an agent not in this world state."""
        try:
            return self.layer_cells(self.world.index_of(agent_id))
        except KeyError:
            return None

    def claim_cells(self, agent_id: int, encircling: frozenset) -> np.ndarray | None:
        """A non-planner's path as the planners book around it (`derived_claims`): the joint prediction with
        every agent but the `encircling` ones held where it is, keeping its radial error
        (`Params.hold_planners`). At a planner's turn every encircling agent has ranked before it and is
        known; the others plan. The joint law has every agent come in, so it would predict that an encircling
        agent the simultaneity term holds off the ring moves in as the planners come; planners waiting behind
        it for that wait for ever, while it waits for them. With the planners held, it is predicted to stay
        off the ring, and they go round it. None: not in this world state."""
        w, p = self.world, self.params
        try:
            row = w.index_of(agent_id)
        except KeyError:
            return None
        held = np.array([int(a) not in encircling for a in w.agent_ids])
        key = frozenset(np.flatnonzero(held).tolist())
        if not p.hold_planners or not key:
            return self.layer_cells(row)
        if key not in self._held:
            pred, _ = predict_encirclement(w.agent_states, w.target_position, w.target_velocity, self.phi_d,
                                           w.ring.radius, self.law_pred, p.layers - 1, held)
            self._held[key] = self.grid.cell_of(pred)  # (layers, N, 2)
            self._held[key].setflags(write=False)
        return self._held[key][:, row]

    def interacts(self, row: int, window: float) -> bool:
        """Algorithm 3, step 5: would the encirclement law bring this agent within the beta range of an
        obstacle, a wall or another agent (all following the same law) within `window` seconds? Of two agents
        predicted to meet, only the later in priority order (larger id) plans: it routes around the other's
        claimed path while the other keeps encircling; but an agent settled on its slot never plans, so one that
        would meet it plans whatever the ids (else the two press against each other, the layer keeping them
        apart, until the time runs out)."""
        w, p = self.world, self.params
        layers = int(round(window / p.dt_plan)) + 1
        pred = self.predicted(layers)
        own = pred[:, row]
        limit = w.agent_radii[row] + p.predict_gap
        if comes_within(own, self.obstacle_track(layers), w.obstacle_radii, limit, w.arena):
            return True
        others = (w.agent_ids < w.agent_ids[row]) | self.settled()
        others[row] = False
        return comes_within(own, pred, w.agent_radii, limit, None, others)


class ForecastCache:
    """One Forecast per (tick, assignment); agents that share a process share the work."""

    def __init__(self) -> None:
        self._value: Forecast | None = None

    def get(self, world: WorldState, phi_base: np.ndarray, params: Params) -> Forecast:
        v = self._value
        if v is None or v.world is not world or v.params is not params or not np.array_equal(v.phi_base, phi_base):
            self._value = Forecast.build(world, phi_base, params)
        return self._value


@dataclass
class Intent:
    mode: str  # "encircle", "beta", "plan", "hover"
    priority: tuple
    u: np.ndarray | None  # decided input for the non-planning modes
    forecast: Forecast | None
    row: int
    u_beta: np.ndarray | None = None  # beta_mode "add": the active beta term, added to the mode's input


class Action(NamedTuple):
    """What `act` decided: the setpoint, and for status and plots the agent's slot angle and the path it
    follows (planner waypoints) or is predicted to follow (the encirclement prediction), (L, 2) or empty."""

    setpoint: Setpoint
    phi_d: float
    path: np.ndarray


class Hunter:
    def __init__(self, agent_id: int, params: Params = Params(), cache: ForecastCache | None = None) -> None:
        self.agent_id = int(agent_id)
        self.params = params
        self.cache = cache if cache is not None else ForecastCache()
        self._members: tuple[int, ...] | None = None
        self._phi_d: np.ndarray | None = None
        self._planning = False  # planned last tick: leaving the planner needs a clear exit_window
        self._held: tuple | None = None  # (tick, cells, velocity) of the plan flown until the next planning tick
        self._avoiding: dict[int, tuple] = {}  # how the safety layer avoids each moving obstacle in its way
        self._blocked = 0  # ticks in a row the safety layer held it at rest against its nominal input
        self._giving_way: tuple[int, int] | None = None  # (agent id it backs off from, tick it stops)

    def assignment(self, world: WorldState) -> np.ndarray:
        """Desired angle of every agent row, by the Hungarian algorithm on the positions at the tick the current
        set of agents began (the world state carries them), so it is stable through the hunt, redone when agents
        join or leave, and identical in every agent, also one that joined or woke up later."""
        key = (tuple(int(a) for a in world.agent_ids), world.basis_tick)
        if key != self._members:
            positions, target = world.assignment_basis()
            slots = assign_slots(positions, target)
            self._phi_d = slot_angles(len(key[0]))[slots]
            self._members = key
        return self._phi_d

    def prepare(self, world: WorldState, planning: bool = True) -> Intent:
        """Steps 1-10 for this agent. `planning=False` (no reservation table reachable): encircle with beta and
        the safety layer only."""
        row = world.index_of(self.agent_id)
        if world.stale:
            return Intent("hover", (ENCIRCLE_CLASS, self.agent_id), np.zeros(2), None, row)
        fc = self.cache.get(world, self.assignment(world), self.params)
        p = self.params
        state = world.agent_states[row]
        others = np.arange(len(world.agent_ids)) != row
        mates, m = world.agent_states[others], len(world.obstacle_radii)
        near = Surroundings(
            world.agent_radii[row],
            np.concatenate([world.obstacle_positions, mates[:, 0:2]]),
            np.concatenate([world.obstacle_radii, world.agent_radii[others]]),
            np.concatenate([world.obstacle_velocities, mates[:, 2:4]]),
            world.arena, np.arange(m + len(mates)) >= m,
        )
        u_beta, active = beta_input(state[0:2], state[2:4], near, p.beta, p.a_max if p.beta_closing else 0.0, p.alpha)
        if active and p.beta_mode == "replace":
            return Intent("beta", (ENCIRCLE_CLASS, self.agent_id), limit_one(u_beta, state, p.drone), fc, row)
        boost = u_beta if active else None
        window = p.exit_window if self._planning else p.window
        self._planning = planning and not fc.settled()[row] and fc.interacts(row, window)
        if self._planning:
            return Intent("plan", (PLAN_CLASS, self.agent_id), None, fc, row, boost)
        return Intent("encircle", (ENCIRCLE_CLASS, self.agent_id), self._encircle(world, fc, row), fc, row, boost)

    def act(self, world: WorldState, intent: Intent, table: SlotTable) -> Action:
        """Steps 11-16 for this agent: a planner plans in its turn on a planning tick (`plan_every`), flies that
        plan on the ticks in between, and tracks it; the agent's part of the round ends (`table.done`); then the
        beta term, the safety layer, the setpoint. With `plan_ahead` the setpoint comes first (`fly`) and the
        round after it (`plan_round`): a plan is flown from the tick after the round that made it."""
        if self.params.plan_ahead:
            action = self.fly(world, intent)
            self.plan_round(world, intent, table)
            return action
        self.plan_round(world, intent, table)
        return self.steer(world, intent)

    @property
    def held(self) -> tuple | None:
        """The plan this agent holds: (tick made, cells, velocity then), or None."""
        return self._held

    def fly(self, world: WorldState, intent: Intent, held: tuple | None = None) -> Action:
        """This tick's setpoint without waiting for the round: a planner flies the plan an earlier round made
        (`held`; None: the one it holds now, and as a plan made this tick is not flown, None and a plan made
        this tick fly alike), up to `plan_every` ticks old (none: the encirclement law, as on the tick before
        it planned). `plan_ahead` calls it before `plan_round`; a real-time agent whose round
        runs past `setpoint_wait` calls it during the round, with the plan held when the round began."""
        held = self._held if held is None else held
        fresh = held is not None and 0 < world.tick - held[0] <= self.params.plan_every
        return self._steer(world, intent, held if fresh else None)

    def steer(self, world: WorldState, intent: Intent) -> Action:
        """This tick's setpoint after this tick's round: a planner flies the plan it holds now."""
        return self._steer(world, intent, self._held)

    def takes_turn(self, world: WorldState, intent: Intent) -> bool:
        """Whether this agent plans in its turn this round: a planner on a planning tick, or one that holds no
        plan from the last planning tick (between planning ticks it flies that one and takes no turn)."""
        held, p = self._held, self.params
        between = held is not None and world.tick % p.plan_every and 0 < world.tick - held[0] < p.plan_every
        return intent.mode == "plan" and not between

    def plan_round(self, world: WorldState, intent: Intent, table: SlotTable) -> None:
        """This agent's part of the planning round: a planner on a planning tick plans in its turn and books its
        path (kept in `_held`, which holds the earlier plan until then); between planning ticks it keeps the
        plan it has. Then `table.done`."""
        kept = None
        if self.takes_turn(world, intent):
            path = self._plan(world, intent, table)
            state = world.agent_states[intent.row]
            kept = None if path is None else (int(world.tick), path, state[2:4].copy())
        elif intent.mode == "plan":
            kept = self._held  # between planning ticks: the plan made on the last one, flown on
        self._held = kept
        table.done(world.tick, self.agent_id, intent.priority)

    def _steer(self, world: WorldState, intent: Intent, flown: tuple | None) -> Action:
        """The input from the mode (a planner tracks its `flown` plan: (tick made, cells, velocity then); other
        modes ignore it), the beta term and the safety layer, as a setpoint."""
        mode, u, p = intent.mode, intent.u, self.params
        state = world.agent_states[intent.row]
        path = None
        if mode == "plan":
            if flown is None:  # no plan (walled in in the grid): encircle; beta and the safety layer still guard
                mode, u = "encircle", self._encircle(world, intent.forecast, intent.row)
            else:
                path, steps = flown[1], world.tick - flown[0]
                if p.tracker == "horizon":
                    cells = hold_at_first_reversal(path) if p.hold_reversal else path
                    u = limit_one(horizon_input(state, cells, p.dt, p.dt_plan, p.alpha, p.tracking, steps), state, p.drone)
                else:
                    v0 = flown[2] if p.spline_start == "velocity" else None
                    ref, jerk = spline_reference(path, p.dt_plan, steps * p.dt, v0)
                    u = limit_one(tracking_input(state, ref, jerk, tracking_gain(p.tracking, p.dt, p.alpha), p.alpha), state, p.drone)
        if intent.u_beta is not None:
            u = limit_one(u + intent.u_beta, state, p.drone)
            mode = "beta"
        if p.safety_layer and intent.forecast is not None:
            giving_way = p.give_way and intent.mode == "plan"  # a planner's rule
            nominal = self._give_way(world, intent.row, u) if giving_way else u
            u, _ = safe_input(nominal, intent.forecast.safety_scene(), intent.row, self._avoiding)
            push = float(np.hypot(*nominal))
            pressed = (giving_way and float(np.hypot(*world.agent_states[intent.row, 2:4])) < GIVE_WAY_SPEED
                       and push > GIVE_WAY_PUSH and float(np.hypot(*u)) < GIVE_WAY_LEFT * push)
            self._blocked = self._blocked + 1 if pressed else 0
            if not giving_way:
                self._giving_way = None
        else:
            self._blocked, self._giving_way = 0, None
        roll, pitch, _ = acceleration_to_setpoint(u, 0.0, p.max_tilt_deg)
        setpoint = Setpoint(self.agent_id, int(world.tick), roll, pitch, 0.0, p.height, mode)
        fc = intent.forecast
        if path is None and fc is not None and fc.has_prediction:  # computed anyway when it looked ahead
            path = fc.predicted(p.layers)[:, intent.row]
        return Action(setpoint, float(fc.phi_d[intent.row]) if fc is not None else 0.0,
                      np.zeros((0, 2)) if path is None else path)

    def _give_way(self, world: WorldState, row: int, u: np.ndarray) -> np.ndarray:
        """A planner's nominal input, or a push away from the agent it gives way to. Two planners pressed together
        at the safety gap, each pushing the other's way (in a neck, static-50 29191), are both held at rest by
        the safety layer for good: after GIVE_WAY_TICKS of that, the worse-ranked (larger id) backs off from
        a stopped better-ranked neighbour within GIVE_WAY_GAP until GIVE_WAY_ROOM is between them, or for
        GIVE_WAY_S. Not from an agent at the ring: there agents stand pressed together on their way to their
        slots until the world takes the assignment again (world/basis.py; 20 agents lost 6 of 80 episodes to
        backing off there). From the world state alone, so every agent and every clock decide alike; the safety layer
        still has the last word."""
        states, p = world.agent_states, self.params
        if self._giving_way is None and self._blocked >= GIVE_WAY_TICKS:
            gaps = np.hypot(*(states[:, 0:2] - states[row, 0:2]).T) - world.agent_radii - world.agent_radii[row]
            stopped = np.hypot(*states[:, 2:4].T) < GIVE_WAY_SPEED
            off_ring = np.abs(np.hypot(*(states[:, 0:2] - world.target_position).T) - world.ring.radius) > GIVE_WAY_OFF_RING
            near = np.flatnonzero((world.agent_ids < self.agent_id) & stopped & off_ring & (gaps < GIVE_WAY_GAP))
            if len(near):
                k = near[np.argmin(gaps[near])]
                self._giving_way = (int(world.agent_ids[k]), int(world.tick) + round(GIVE_WAY_S / p.dt))
        if self._giving_way is None:
            return u
        other, until = self._giving_way
        k = np.flatnonzero(world.agent_ids == other)
        away = states[row, 0:2] - states[k[0], 0:2] if len(k) else None
        if away is None or world.tick >= until or np.hypot(*away) - world.agent_radii[[row, k[0]]].sum() >= GIVE_WAY_ROOM:
            self._giving_way, self._blocked = None, 0  # it left, time is up, or there is room
            return u
        return GIVE_WAY_TILT * p.a_max * away / max(np.hypot(*away), 1e-9)

    @staticmethod
    def _encircle(world: WorldState, fc: Forecast, row: int) -> np.ndarray:
        """The joint encirclement law's input for agent row."""
        return encirclement_inputs(world.agent_states, world.target_state, fc.phi_d, world.ring.radius, fc.law)[row]

    def _plan(self, world: WorldState, intent: Intent, table: SlotTable) -> np.ndarray | None:
        """Algorithm 2, this agent's share: its path's waypoints (L, 2), booked in the table; None if there is
        no table, no way out, or the booking was refused twice."""
        fc, p, row = intent.forecast, self.params, intent.row
        cost, goal = fc.cell_costs(), fc.goal_cell(row)
        grid = fc.grid
        start = grid.cell_of(world.agent_states[row, 0:2])
        for _ in range(2):  # a refused claim (a race with another process) gets one fresh try
            turn = table.turn(world.tick, self.agent_id, intent.priority)
            if turn is None:
                return None
            encircling = frozenset(agent for cls, agent in turn.priorities if cls == ENCIRCLE_CLASS)
            claims = derived_claims(world.tick, turn.priorities, lambda agent: fc.claim_cells(agent, encircling))
            claims += list(turn.claims)
            reserved = planner.footprint_mask(cost.shape, claims, self.agent_id, p.footprint)
            cells = planner.plan(cost, reserved, start, goal, p.j_t, p.j_s, p.connectivity, fc.grid_graph(),
                                 p.margin_wavefront)
            if cells is None or planner.blocked_steps(cost, cells):
                # no way but through an obstacle's cells: try the gaps the grid closes that the agent fits
                rescue = fc.cell_costs(rescue=True)
                other = planner.plan(rescue, reserved, start, goal, p.j_t, p.j_s, p.connectivity, None,
                                     p.margin_wavefront)
                if other is not None and (cells is None or not planner.blocked_steps(rescue, other)):
                    cells = other
            if cells is None:
                return None
            if table.claim(world.tick, self.agent_id, intent.priority, cells):
                return grid.center(cells)
        return None


__all__ = ["Hunter", "Intent", "Action", "Forecast", "ForecastCache"]
