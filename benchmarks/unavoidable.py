"""The independent check behind docs/results.md: could a collision with a moving obstacle have been avoided?

For each such event of an MPC episode, from the colliding agent's state `LOOKBACK` (1 s) before the contact, a
search over admissible inputs (piecewise constant over the control period, inside the attitude-limit disc, on
the same drone model) maximises the smallest surface clearance the agent keeps until `AFTER` (1 s) after the
contact, to every obstacle and every other agent as they actually moved and to the walls. If the best input
sequence found still touches something, the event is "unavoidable" (for this search); if the search finds
one that keeps every clearance >= 0, the event was avoidable and counts against the safety layer.

The search is a nonlinear programme (maximise t subject to every clearance >= t) solved with SLSQP from
several starts: no input, the inputs the agent flew, and full tilt in 8 directions. It shares nothing with the
safety layer but the drone model.

    python benchmarks/unavoidable.py episodes.jsonl [--param NAME=VALUE ...] [--max-episodes N] [--plot DIR]

The episodes are replayed with the default parameters and the `--param`s given: pass the bench's own. A
replay whose collisions differ from the log's is named in a warning line.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from multiprocessing import get_context

import numpy as np
from scipy.optimize import minimize

from agent.dynamics import ALPHA, DT, discrete_model, max_acceleration
from agent.params import ParamError, parse_overrides

LOOKBACK = 1.0  # s before the contact the search starts from
AFTER = 1.0  # s after the contact the agent must still be clear
STARTS = 8  # directions of the full-tilt starting guesses


def propagation(steps: int, dt: float = DT, alpha: float = ALPHA) -> tuple[np.ndarray, np.ndarray]:
    """(Phi (K, 2, 6), Gamma (K, K, 2, 2)): position after step k = Phi[k] x0 + sum_j Gamma[k, j] u_j."""
    fx, fu = discrete_model(dt, alpha)
    phi = np.zeros((steps, 2, 6))
    gamma = np.zeros((steps, steps, 2, 2))
    power = np.eye(6)
    for k in range(steps):
        power = fx @ power
        phi[k] = power[0:2]
    for k in range(steps):
        for j in range(k + 1):
            gamma[k, j] = (np.linalg.matrix_power(fx, k - j) @ fu)[0:2]
    return phi, gamma


def best_clearance(x0: np.ndarray, radius: float, circles: np.ndarray, radii: np.ndarray, arena, flown: np.ndarray,
                   dt: float = DT, alpha: float = ALPHA) -> tuple[float, np.ndarray]:
    """Max over admissible inputs of the smallest surface clearance over the steps. `circles` (K, M, 2) are the
    positions of everything round the agent after each step, `radii` (M,); `flown` (K, 2) the inputs it flew.
    Returns (clearance, positions (K, 2) of the best sequence)."""
    steps = len(circles)
    phi, gamma = propagation(steps, dt, alpha)
    a_max = max_acceleration()
    free = np.einsum("kij,j->ki", phi, x0)
    g = gamma.transpose(0, 2, 1, 3).reshape(steps * 2, steps * 2)  # rows: (k, axis); columns: (j, axis)
    w, h = arena

    def positions(z):
        return free + (g @ z[:-1]).reshape(steps, 2)

    def gaps(z):
        p = positions(z)
        d = p[:, None, :] - circles
        dist = np.hypot(d[..., 0], d[..., 1]) - radii[None, :] - radius
        walls = np.stack([p[:, 0], w - p[:, 0], p[:, 1], h - p[:, 1]], axis=1) - radius
        return np.concatenate([dist.ravel(), walls.ravel()]) - z[-1]

    def gaps_jac(z):
        p = positions(z)
        d = p[:, None, :] - circles
        dist = np.maximum(np.hypot(d[..., 0], d[..., 1]), 1e-9)
        unit = d / dist[..., None]  # (K, M, 2)
        gk = g.reshape(steps, 2, steps * 2)
        jc = np.einsum("kmi,kin->kmn", unit, gk).reshape(-1, steps * 2)
        jw = np.concatenate([gk[:, 0:1], -gk[:, 0:1], gk[:, 1:2], -gk[:, 1:2]], axis=1).reshape(-1, steps * 2)
        jac = np.vstack([jc, jw])
        return np.hstack([jac, -np.ones((len(jac), 1))])

    def tilt(z):
        u = z[:-1].reshape(steps, 2)
        return a_max**2 - np.sum(u * u, axis=1)

    def tilt_jac(z):
        u = z[:-1].reshape(steps, 2)
        jac = np.zeros((steps, steps * 2 + 1))
        jac[np.arange(steps), 2 * np.arange(steps)] = -2 * u[:, 0]
        jac[np.arange(steps), 2 * np.arange(steps) + 1] = -2 * u[:, 1]
        return jac

    starts = [np.zeros((steps, 2)), np.clip(flown, -a_max, a_max)]
    for k in range(STARTS):
        ang = 2 * math.pi * k / STARTS
        starts.append(np.tile(0.95 * a_max * np.array([math.cos(ang), math.sin(ang)]), (steps, 1)))
    best, best_p = -np.inf, None
    cons = [{"type": "ineq", "fun": gaps, "jac": gaps_jac}, {"type": "ineq", "fun": tilt, "jac": tilt_jac}]
    for u0 in starts:
        z0 = np.concatenate([u0.ravel(), [0.0]])
        z0[-1] = float(np.min(gaps(z0) + z0[-1]))
        res = minimize(lambda z: -z[-1], z0, jac=lambda z: np.concatenate([np.zeros(steps * 2), [-1.0]]),
                       constraints=cons, method="SLSQP", options={"maxiter": 200, "ftol": 1e-6})
        z = res.x
        u = z[:-1].reshape(steps, 2)
        scale = np.minimum(1.0, a_max / np.maximum(np.hypot(u[:, 0], u[:, 1]), 1e-12))
        z = np.concatenate([(u * scale[:, None]).ravel(), [0.0]])  # exactly admissible, then scored
        value = float(np.min(gaps(z)))
        if value > best:
            best, best_p = value, positions(z)
        if best >= 0:
            break
    return best, best_p


def flown_inputs(states: np.ndarray, dt: float = DT, alpha: float = ALPHA) -> np.ndarray:
    """The inputs (K, 2) that took the acceleration from each state to the next (the lag inverted)."""
    e = math.exp(-alpha * dt)
    return (states[1:, 4:6] - e * states[:-1, 4:6]) / (1 - e)


def check_episode(entry: dict, overrides: dict | None = None) -> list[dict]:
    """Every collision with a moving obstacle in one logged MPC episode, each with the search's verdict."""
    from agent.params import Params
    from failures import replay  # benchmarks/ is on the path of a script and of its spawned workers
    from tools.episode import run_mpc
    from world import generator

    scenario = generator.generate(entry["kind"], entry["obstacles"], 5, entry["seed"], min_gap=entry["min_gap"])
    episode = run_mpc(scenario, Params().with_overrides(overrides or {}))
    if episode.summary["collisions"] != entry["collisions"]:
        print(f"unavoidable: warning: {entry['kind']}-{entry['obstacles']} seed {entry['seed']} replays with "
              f"{episode.summary['collisions']} collisions, the log has {entry['collisions']}: other parameters?",
              flush=True)
    log, _ = replay(episode)
    tr = episode.trace
    moving = np.array([o.velocity != (0.0, 0.0) for o in scenario.obstacles], dtype=bool)
    radii = np.array([o.radius for o in scenario.obstacles], dtype=float)
    out = []
    for t, kind, a, b in log:
        if kind != "obstacle" or not moving[b]:
            continue
        k = int(round(t / DT))
        k0 = max(0, k - int(round(LOOKBACK / DT)))
        k1 = min(len(tr.times) - 1, k + int(round(AFTER / DT)))
        others = [i for i in range(len(tr.agents[0])) if i != a]
        circles = np.array([np.vstack([tr.obstacles[j], tr.agents[j][others]]) for j in range(k0 + 1, k1 + 1)])
        r_all = np.concatenate([radii, np.full(len(others), scenario.agent_radius)])
        states = np.array([tr.states[j][a] for j in range(k0, k1 + 1)])
        value, path = best_clearance(states[0], scenario.agent_radius, circles, r_all, scenario.arena, flown_inputs(states))
        out.append(dict(kind=entry["kind"], obstacles=entry["obstacles"], seed=entry["seed"], time=round(t, 2), agent=a,
                        obstacle=int(b), best_clearance=round(value, 4), avoidable=bool(value >= 0),
                        path=[[round(float(x), 3) for x in p] for p in path], start=k0))
    return out


def plot(event: dict, folder: str, overrides: dict | None = None) -> str:
    """The unavoidable event: the obstacles and agents over the window, the best escape the search found."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agent.params import Params
    from tools.episode import run_mpc
    from world import generator

    scenario = generator.generate(event["kind"], event["obstacles"], 5, event["seed"])
    tr = run_mpc(scenario, Params().with_overrides(overrides or {})).trace
    k0, a = event["start"], event["agent"]
    k1 = min(len(tr.times) - 1, k0 + len(event["path"]))
    fig, ax = plt.subplots(figsize=(6, 6))
    for j in range(k0, k1 + 1, 5):
        alpha = 0.15 + 0.85 * (j - k0) / max(k1 - k0, 1)
        for i, o in enumerate(tr.obstacles[j]):
            ax.add_patch(plt.Circle(o, scenario.obstacles[i].radius, fill=False, color="red" if i == event["obstacle"] else "gray", alpha=alpha))
        for i, p in enumerate(tr.agents[j]):
            ax.add_patch(plt.Circle(p, scenario.agent_radius, color="tab:blue" if i == a else "tab:green", alpha=alpha * 0.6))
    path = np.array(event["path"])
    ax.plot(path[:, 0], path[:, 1], "k--", lw=1, label="best escape found")
    c = tr.agents[k0][a]
    ax.set(xlim=(c[0] - 3, c[0] + 3), ylim=(c[1] - 3, c[1] + 3), aspect="equal",
           title=f"{event['kind']}-{event['obstacles']}-s{event['seed']} t={event['time']} s: agent {a}, "
                 f"best clearance {event['best_clearance']:.2f} m")
    ax.legend(fontsize=8)
    path_out = os.path.join(folder, f"unavoidable-{event['kind']}-{event['obstacles']}-s{event['seed']}-t{event['time']}.png")
    fig.savefig(path_out, dpi=90)
    plt.close(fig)
    return path_out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("log", help="a hunt bench --log file")
    p.add_argument("--max-episodes", type=int, default=None)
    p.add_argument("--plot", metavar="DIR", help="a picture of every unavoidable event")
    p.add_argument("--json", metavar="FILE", help="every event with its verdict")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="as the bench ran")
    args = p.parse_args()
    try:
        overrides = parse_overrides(args.param)
    except ParamError as e:
        p.error(str(e))
    try:
        with open(args.log) as f:
            entries = [json.loads(line) for line in f if line.strip()]
        todo = [e for e in entries if e["method"] == "mpc" and e["collision_kinds"]["obstacle"] and e["kind"] == "moving"]
    except OSError as e:
        p.error(f"{args.log}: cannot read: {e.strerror}")
    except (ValueError, TypeError, KeyError) as e:
        p.error(f"{args.log}: not a hunt bench --log file ({type(e).__name__}: {e})")
    todo = todo[: args.max_episodes]
    with get_context("spawn").Pool(2) as pool:
        events = [ev for evs in pool.starmap(check_episode, [(e, overrides) for e in todo]) for ev in evs]
    avoidable = [e for e in events if e["avoidable"]]
    print(f"{len(events)} collisions with moving obstacles in {len(todo)} episodes: {len(avoidable)} avoidable, "
          f"{len(events) - len(avoidable)} unavoidable by the search")
    for e in events:
        print(f"  {e['kind']}-{e['obstacles']}-s{e['seed']} t={e['time']} agent {e['agent']} obstacle {e['obstacle']}: "
              f"best clearance {e['best_clearance']:+.3f} m -> {'AVOIDABLE' if e['avoidable'] else 'unavoidable'}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(events, f)
    if args.plot:
        os.makedirs(args.plot, exist_ok=True)
        for e in events:
            if not e["avoidable"]:
                print("wrote", plot(e, args.plot, overrides))


if __name__ == "__main__":
    main()
