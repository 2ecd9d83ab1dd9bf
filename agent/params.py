"""Every tunable number of the agent, in one frozen dataclass. docs/gains.md says why each has its value.

`Params.with_overrides({"k_s": 0})` is how the command line's `--param NAME=VALUE` reaches it, through
`parse_overrides`, the one parser every program and benchmark uses.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field

from agent import dynamics
from agent.avoidance import BetaParams
from agent.lqr import EncirclementWeights, TrackingWeights
from agent.safety import SafetyParams


GROUPS = ("weights", "tracking", "beta", "safety")  # nested parameter groups; their field names are unique


@dataclass(frozen=True)
class Params:
    dt: float = dynamics.DT  # s, control period
    alpha: float = dynamics.ALPHA
    max_tilt_deg: float = dynamics.MAX_TILT_DEG
    v_max: float = 1.5  # m/s, the same speed limit the ORCA baseline gets
    height: float = dynamics.HEIGHT  # m
    weights: EncirclementWeights = field(default_factory=EncirclementWeights)
    tracking: TrackingWeights = field(default_factory=TrackingWeights)
    beta: BetaParams = field(default_factory=BetaParams)
    safety: SafetyParams = field(default_factory=SafetyParams)
    window: float = 3.0  # s, t_w: prediction and planning window (paper: 3 s)
    exit_window: float = 8.0  # s, horizon a planning agent's encirclement must be clear over to stop planning
    final_approach: float = 0.75  # m: this close to its slot an agent encircles (a grid cell cannot hit a 0.1 m ring)
    dt_plan: float = 0.2  # s, planner layer spacing (paper: 0.2 s)
    cell: float = 0.25  # m, planner grid resolution
    hard_margin: float = 0.05  # m, beyond the agent radius: cells closer to an obstacle are blocked in the grid
    rescue_margin: float = 0.0  # m: where no path exists with hard_margin, the grid is tried again with this
    necks: bool = True  # a gap between obstacles is a way in the grid exactly when the agent and its safety gap fit
    cover_grid: bool = False  # obstacles also grown by half a cell diagonal in the grid (closes narrow gaps: docs/gains.md)
    plan_margin: float = 0.2  # m, beyond the agent radius: cells closer cost j_margin per layer
    j_margin: float = 2.0  # cost per layer spent in the margin band
    margin_wavefront: bool = True  # J(t_f) counts the margin band's cost too (False: steps only, as the paper's)
    footprint: int = 1  # cells: others' claimed cells are grown by this many cells when planning
    connectivity: int = 8  # planner moves: 8 (diagonal steps too) or 4 (the paper's eq. 26)
    j_t: float = 1.0  # time cost per layer (eq. 27)
    j_s: float = 1.0  # step cost per move (eq. 27)
    plan_goal: str = "slot"  # "slot": the agent's own ring slot; "target": the target's cell (the paper)
    trailing_goal: bool = True  # a slot a moving obstacle covers at t_f is planned for behind the obstacle's trailing edge
    tracker: str = "horizon"  # a plan is tracked by the finite-horizon LQR over its cells; "spline": the paper's
    hold_planners: bool = True  # planners book around encircling agents' paths predicted with the planners held still
    plan_every: int = 2  # ticks: a planner plans on ticks that are multiples of this (once a layer) and flies its plan in between
    setpoint_wait: float = 0.002  # s: in real time, the longest a planner's setpoint waits for its round, from the world state's arrival; then it flies the plan it held (docs/gains.md)
    plan_ahead: bool = False  # a plan is flown from the tick after the round that made it, in every mode: setpoints never wait for the round (docs/gains.md)
    hold_reversal: bool = True  # the horizon tracker flies a plan up to its first step back, that cell held
    spline_start: str = "velocity"  # the tracking spline starts at the agent's velocity; "not-a-knot": scipy's default
    beta_mode: str = "add"  # "add": beta on top of the mode's input; "replace": beta alone when active (the paper)
    beta_closing: bool = False  # the beta range also grows with the closing speed (the safety layer does that job)
    safety_layer: bool = True  # the safety layer (agent/safety.py, docs/safety.md) has the last word on every input
    give_way: bool = True  # a planner the safety layer holds at rest against a stopped better-ranked agent backs off (docs/gains.md)
    ring_turn: bool = True  # the formation may turn to where moving obstacles leave its slots free (agent/formation.py)
    ring_clearance: float = 0.15  # m beyond the agent radius a turning ring keeps its slots from obstacles
    predict_gap: float = 0.15  # m, predicted surface gap that counts as an obstacle interaction

    def __post_init__(self) -> None:
        choices = {"connectivity": (4, 8), "plan_goal": ("slot", "target"), "beta_mode": ("add", "replace"),
                   "spline_start": ("velocity", "not-a-knot"), "tracker": ("horizon", "spline")}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {', '.join(map(str, allowed))}, got {getattr(self, name)!r}")
        for name in ("dt", "alpha", "max_tilt_deg", "v_max", "window", "exit_window", "dt_plan", "cell"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        if self.dt_plan < self.dt:
            raise ValueError("dt_plan must be at least dt")
        if not 1 <= self.plan_every < (self.layers - 1) * self.layer_steps:
            raise ValueError(f"plan_every must be at least 1 and shorter than a plan, got {self.plan_every!r}")
        if self.safety.evasion_starts < 0:
            raise ValueError(f"evasion_starts must be at least 0, got {self.safety.evasion_starts!r}")

    @functools.cached_property  # computed once, kept in the instance's __dict__ (fields, equality, hash untouched)
    def a_max(self) -> float:
        return dynamics.max_acceleration(self.max_tilt_deg)

    @functools.cached_property
    def drone(self) -> dynamics.Drone:
        """The drone as the controller models it, at the control period."""
        return dynamics.Drone(self.alpha, self.dt, self.a_max, self.v_max)

    @functools.cached_property
    def layers(self) -> int:
        return int(round(self.window / self.dt_plan)) + 1

    @functools.cached_property
    def layer_steps(self) -> int:
        """Control periods in one planner layer (dt_plan >= dt)."""
        return max(int(round(self.dt_plan / self.dt)), 1)

    def with_overrides(self, values: dict[str, float]) -> "Params":
        """Set fields by name; nested ones too ("k_s", "c1", "k_p" reach the weight groups). Unknown names
        raise KeyError naming the field."""
        top, groups = {}, {g: {} for g in GROUPS}
        for name, value in values.items():
            if name in {f.name for f in dataclasses.fields(self)} and name not in groups:
                top[name] = _convert(getattr(self, name), value)
                continue
            for group in groups:
                sub = getattr(self, group)
                if name in {f.name for f in dataclasses.fields(sub)}:
                    groups[group][name] = _convert(getattr(sub, name), value)
                    break
            else:
                raise KeyError(name)
        out = dataclasses.replace(self, **top)
        for group, vals in groups.items():
            if vals:
                out = dataclasses.replace(out, **{group: dataclasses.replace(getattr(out, group), **vals)})
        return out

    @staticmethod
    def names() -> list[str]:
        p = Params()
        names = [f.name for f in dataclasses.fields(p) if f.name not in GROUPS]
        for group in GROUPS:
            names += [f.name for f in dataclasses.fields(getattr(p, group))]
        return names


class ParamError(ValueError):
    """A bad NAME=VALUE: one line that says what and, for an unknown name, which are known."""


def parse_overrides(texts) -> dict[str, str]:
    """NAME=VALUE texts (the `--param` flags) -> {name: value}, checked against Params; raises ParamError."""
    overrides = {}
    for text in texts:
        name, sep, value = text.partition("=")
        if not sep or not name.strip():
            raise ParamError(f"--param: expected NAME=VALUE, got {text!r}")
        overrides[name.strip()] = value.strip()
    try:
        Params().with_overrides(overrides)
    except KeyError as exc:
        raise ParamError(f"--param: unknown parameter {exc.args[0]!r}; known: {', '.join(Params.names())}") from None
    except (TypeError, ValueError) as exc:
        raise ParamError(f"--param: bad value: {exc}") from None
    return overrides


def _convert(current, value):
    if isinstance(current, bool):
        if isinstance(value, str):
            if value.lower() not in ("true", "false", "1", "0", "yes", "no", "on", "off"):
                raise ValueError(f"expected a boolean, got {value!r}")
            return value.lower() in ("true", "1", "yes", "on")
        return bool(value)
    if isinstance(current, str):
        return str(value)
    return type(current)(value)
