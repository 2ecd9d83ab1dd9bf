"""Is there a way out on the safety layer's own model? For one agent before a moment of an episode, per tick:
what the layer did (its status, its evasion plan's margin when it sought one) and the most clearance any plan
of the evasion's shape keeps on the same model, by a search: random and constant plans, the best refined by
Nelder-Mead, the first input on the layer's hard rows, every input within the attitude limit and every
segment's end within the speed cap.
- search > 0 > flown (the clearance the layer's own model gives what it flew): the layer missed a way out
  that its model has;
- search < 0: on the layer's model (moving obstacles at constant velocity, the other agents braking) there is
  none; benchmarks/unavoidable.py searches against what actually moved instead.

    python benchmarks/way_out.py --scenario moving --obstacles 50 --seed 81 --agent 2 --time 5.3
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.optimize import minimize

import agent.hunter as hunter
from agent import safety
from agent.params import ParamError, Params, parse_overrides
from tools.episode import run_mpc
from world.generator import generate

PENALTY = 10.0  # m of margin per unit of constraint violation in the search's objective


def best_margin(scene: safety.SafetyScene, row: int, hard: safety.Constraints, seed: int = 0,
                samples: int = 1500, refined: int = 4) -> float:
    """The most clearance (m beyond `safety_gap`, the evasion's `trajectory_margin`) a feasible plan of
    EVASION_SEGMENTS inputs held EVASION_HOLD periods, then braking, keeps; -inf if the search found none."""
    rng = np.random.default_rng(seed)
    d, p = scene.drone, scene.params
    k_seg = safety.EVASION_SEGMENTS
    r, m, rv, mv = safety.evasion_rows(d.dt, d.alpha, p.brake_gain, len(scene.m) - 1, k_seg, safety.EVASION_HOLD)
    free, v_free = r @ scene.axes[row], rv @ scene.axes[row]
    ends = [min((k + 1) * safety.EVASION_HOLD, len(m)) - 1 for k in range(k_seg)]
    centers, need = safety.surroundings(scene, row)
    own = scene.radii[row] + p.safety_gap
    _, inner = safety.input_polygon()
    a_max = d.a_max * inner

    def margin_and_violation(flat):
        plan = flat.reshape(k_seg, 2)
        over = np.maximum(np.hypot(plan[:, 0], plan[:, 1]) - a_max, 0.0).sum()
        v = v_free[ends] + mv[ends] @ plan
        over += np.maximum(np.hypot(v[:, 0], v[:, 1]) - safety.SPEED_CAP, 0.0).sum()
        if len(hard.b):
            over += np.maximum(hard.b - hard.a @ plan[0], 0.0).sum()
        return safety.trajectory_margin(free + m @ plan, centers, need, scene.arena, own), over

    def objective(flat):
        margin, over = margin_and_violation(flat)
        return -(margin - PENALTY * over)

    plans = list(rng.uniform(-0.7, 0.7, (samples, k_seg, 2)) * a_max)
    for angle in np.linspace(0.0, 2 * np.pi, 32, endpoint=False):
        for tilt in (0.3, 0.6, 0.9):
            plans.append(np.tile(tilt * a_max * np.array([np.cos(angle), np.sin(angle)]), (k_seg, 1)))
    scores = np.array([objective(plan.ravel()) for plan in plans])
    best = -np.inf
    for i in np.argsort(scores)[:refined]:
        result = minimize(objective, plans[i].ravel(), method="Nelder-Mead",
                          options={"maxiter": 3000, "xatol": 1e-5, "fatol": 1e-6})
        margin, over = margin_and_violation(result.x)
        if over < 1e-4:
            best = max(best, float(margin))
    return best


def trace(kind: str, obstacles: int, seed: int, agent: int, at: float, before: float, params: Params,
          agents: int = 5) -> list[dict]:
    """Fly the episode; for `agent` on every tick in [at - before, at]: time, mode, the layer's status, the
    margin of its evasion plan (None if it sought none), that of what it flew, and the search's best margin on
    the same scene."""
    calls, ticks = {}, []
    layer_input, layer_evasion = hunter.safe_input, safety.evasion

    def evasion(scene, row, *args, **kwargs):
        plan, margin = layer_evasion(scene, row, *args, **kwargs)
        calls[row]["evasion"] = margin
        return plan, margin

    def safe_input(u_nominal, scene, row, modes=None):
        calls[row] = {"evasion": None}
        u, status = layer_input(u_nominal, scene, row, modes)
        flown = calls[row]["evasion"] if status == "evading" else safety.braking_margin(scene, row, u)
        calls[row].update(scene=scene, status=status, flown=float(flown))
        return u, status

    def observe(world, intent, action):
        if int(world.agent_ids[intent.row]) != agent or not at - before - 1e-9 <= world.time <= at + 1e-9:
            return
        call = calls.pop(intent.row, None)
        if call is None or "scene" not in call:
            return
        scene = call["scene"]
        ticks.append({"time": round(float(world.time), 3), "mode": action.setpoint.mode, "status": call["status"],
                      "evasion": call["evasion"], "flown": call["flown"],
                      "search": best_margin(scene, intent.row, safety.hard_constraints(scene, intent.row))})

    hunter.safe_input, safety.evasion = safe_input, evasion
    try:
        run_mpc(generate(kind, obstacles, agents, seed), params, observe=observe)
    finally:
        hunter.safe_input, safety.evasion = layer_input, layer_evasion
    return ticks


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", choices=("static", "moving"), default="moving")
    ap.add_argument("--obstacles", type=int, default=50)
    ap.add_argument("--agents", type=int, default=5)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--agent", type=int, required=True)
    ap.add_argument("--time", type=float, required=True, metavar="SECONDS", help="the moment (a contact's time)")
    ap.add_argument("--before", type=float, default=1.5, metavar="SECONDS", help="how long before it (default 1.5)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE")
    args = ap.parse_args()
    try:
        params = Params().with_overrides(parse_overrides(args.param))
    except ParamError as e:
        ap.error(str(e))
    rows = trace(args.scenario, args.obstacles, args.seed, args.agent, args.time, args.before, params, args.agents)
    print("| t (s) | mode | layer | its evasion plan keeps (m) | what it flew keeps (m) | the search keeps (m) | |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        ev = "" if r["evasion"] is None else f"{r['evasion']:+.3f}"
        print(f"| {r['time']:.1f} | {r['mode']} | {r['status']} | {ev} | {r['flown']:+.3f} | {r['search']:+.3f} | {verdict(r)} |")


def verdict(row: dict) -> str:
    if row["search"] < 0:
        return "no way out on the model"
    return "missed a way out" if row["flown"] < -safety.MET else ""


if __name__ == "__main__":
    main()
