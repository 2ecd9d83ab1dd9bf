"""What `hunt bench` makes of its episodes: one row per cell (scenario kind, obstacle count, method), the
paper's tables with ours beside them, JSON, CSV and plots. Rows come from per-episode summaries alone, so they
do not depend on the worker count or on the order episodes finish in.

A row's headline (`success_rate`, `clean_success_rate`, `capture_time_*`, `capture_time_first_entry_*`,
`path_length_*`, `failed_seeds`) is each episode's own capture, the one that ended it (`capture_criterion`, the
summaries' headline keys): eq. 9's fixed slots, or for a swarm whose ring may turn (`ring_turn`) its turned
ring. Beside it every row scores both ways: `*_fixed` on the fixed slots, `*_turning` on a turned ring.
`success_rate_first_entry` and `clean_success_rate_first_entry` are the paper's metric on the episode's own
ring (every agent has been in its slot, not all at once), and the first entry's mean is over those episodes."""

from __future__ import annotations

import csv
import json
import math
import os

import numpy as np

from tools import paper

METHODS = ("mpc", "orca")
KINDS = ("static", "moving")
ROW_FIELDS = (
    "scenario", "obstacles", "method", "agents", "episodes", "capture_criterion", "success_rate", "clean_success_rate",
    "success_rate_first_entry", "clean_success_rate_first_entry",
    "capture_time_mean", "capture_time_std", "capture_time_first_entry_mean", "capture_time_first_entry_std",
    "success_rate_fixed", "clean_success_rate_fixed", "capture_time_fixed_mean", "capture_time_fixed_std",
    "success_rate_turning", "clean_success_rate_turning", "capture_time_turning_mean", "capture_time_turning_std",
    "capture_time_first_entry_turning_mean", "capture_time_first_entry_turning_std", "path_length_mean",
    "path_length_std", "collisions", "collisions_agent", "collisions_obstacle", "collisions_wall",
    "episodes_with_collision", "min_agent_separation", "min_agent_separation_p1", "min_agent_clearance",
    "min_agent_clearance_p1", "min_obstacle_clearance", "min_obstacle_clearance_p1", "failed_seeds", "min_gap",
    "wall_time_mean", "cpu_time_mean",
)
WALL_TIME_FIELDS = ("wall_time_mean", "cpu_time_mean")  # machine-dependent: the rest is deterministic


def _mean_std(values: list[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    mean = sum(values) / len(values)
    return round(mean, 4), round(math.sqrt(sum((v - mean) ** 2 for v in values) / len(values)), 4)


def _worst(values, percentile: float = 0.0) -> float | None:
    """The smallest of the episodes' values, or their `percentile` (1: the 1st percentile)."""
    values = [v for v in values if v is not None]
    if not values:
        return None
    return round(float(np.percentile(values, percentile)) if percentile else min(values), 4)


def _keys(suffix: str) -> dict:
    return dict(captured="captured" + suffix, time="capture_time" + suffix, first="capture_time_first_entry" + suffix,
                clean="clean" + suffix, first_clean="clean_first_entry" + suffix)


OWN, FIXED, TURNED = _keys(""), _keys("_fixed"), _keys("_turning")  # the episode's own criterion, and both ways


def _scored(group: list[dict], keys: dict) -> tuple:
    """Success and clean rates, the capture time's and the first entry's mean and std on one criterion (the
    first entry's over every episode in which each agent entered, captured all at once or not)."""
    captured = [s for s in group if s[keys["captured"]]]
    firsts = [s[keys["first"]] for s in group if s[keys["first"]] is not None]
    return (round(len(captured) / len(group), 4), round(sum(1 for s in captured if s[keys["clean"]]) / len(group), 4),
            *_mean_std([s[keys["time"]] for s in captured]), *_mean_std(firsts))


def _first_entry_rates(group: list[dict]) -> tuple[float, float | None]:
    """The paper's success (every agent has been in the ring) and its clean share; None for logs before the key."""
    entered = sum(1 for s in group if s[OWN["first"]] is not None)
    clean = None if any(OWN["first_clean"] not in s for s in group) else sum(1 for s in group if s[OWN["first_clean"]])
    return round(entered / len(group), 4), None if clean is None else round(clean / len(group), 4)


def rows_from(summaries: list[dict]) -> list[dict]:
    """One row per (scenario, obstacles, method); std is the population std over captured episodes (for the
    first entry: over those captured on the paper's metric)."""
    cells: dict[tuple, list[dict]] = {}
    for s in summaries:
        key = (s["scenario"] if s["file"] else s["kind"], s["obstacles"], s["method"], s["agents"])
        cells.setdefault(key, []).append(s)
    order = {k: i for i, k in enumerate(KINDS)}
    rows = []
    for (scenario, m, method, agents), group in sorted(cells.items(), key=lambda kv: (order.get(kv[0][0], 9), kv[0][0], kv[0][1], METHODS.index(kv[0][2]), kv[0][3])):
        group.sort(key=lambda s: (s["seed"] is None, s["seed"]))
        captured = [s for s in group if s["captured"]]
        success, clean, t_mean, t_std, f_mean, f_std = _scored(group, OWN)
        fixed, turned = _scored(group, FIXED), _scored(group, TURNED)
        entered, entered_clean = _first_entry_rates(group)
        p_mean, p_std = _mean_std([s["path_length"] for s in captured])
        gap = group[0]["min_gap"]
        rows.append(dict(
            scenario=scenario, obstacles=m, method=method, agents=agents, episodes=len(group),
            capture_criterion="/".join(sorted({s["capture_criterion"] for s in group})),
            success_rate=success, clean_success_rate=clean, capture_time_mean=t_mean, capture_time_std=t_std,
            success_rate_first_entry=entered, clean_success_rate_first_entry=entered_clean,
            capture_time_first_entry_mean=f_mean, capture_time_first_entry_std=f_std,
            success_rate_fixed=fixed[0], clean_success_rate_fixed=fixed[1],
            capture_time_fixed_mean=fixed[2], capture_time_fixed_std=fixed[3],
            success_rate_turning=turned[0], clean_success_rate_turning=turned[1],
            capture_time_turning_mean=turned[2], capture_time_turning_std=turned[3],
            capture_time_first_entry_turning_mean=turned[4], capture_time_first_entry_turning_std=turned[5],
            path_length_mean=p_mean, path_length_std=p_std,
            collisions=sum(s["collisions"] for s in group),
            min_agent_separation=_worst([s["min_agent_separation"] for s in group]),
            min_agent_separation_p1=_worst([s["min_agent_separation"] for s in group], 1),
            min_agent_clearance=_worst([s["min_agent_clearance"] for s in group]),
            min_agent_clearance_p1=_worst([s["min_agent_clearance"] for s in group], 1),
            min_obstacle_clearance=_worst([s["min_obstacle_clearance"] for s in group]),
            min_obstacle_clearance_p1=_worst([s["min_obstacle_clearance"] for s in group], 1),
            collisions_agent=sum(s["collision_kinds"]["agent"] for s in group),
            collisions_obstacle=sum(s["collision_kinds"]["obstacle"] for s in group),
            collisions_wall=sum(s["collision_kinds"]["wall"] for s in group),
            episodes_with_collision=sum(1 for s in group if s["collisions"]),
            failed_seeds=" ".join(str(s["seed"]) for s in group if not s["captured"]),
            min_gap="none" if gap is None else gap,
            wall_time_mean=round(sum(s["wall_time"] for s in group) / len(group), 4),
            cpu_time_mean=round(sum(s.get("cpu_time", 0.0) for s in group) / len(group), 4),
        ))
    return rows




def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.0f}"


def _pair(a, b) -> str:
    return "-" if a is None else f"{a:.2f}, {b:.2f}"


def _ms(mean, std) -> str:
    return "-" if mean is None else f"{mean:.1f}±{std:.1f}"


def turns(rows: list[dict]) -> bool:
    """Whether any of these rows' episodes ended on a turned ring (rows written before the field: fixed)."""
    return any("turned" in r.get("capture_criterion", "fixed") for r in rows)


def table(rows: list[dict]) -> str:
    """The paper's tables with ours beside them: success for every kind, time and distance for moving."""
    out = []
    kinds = list(dict.fromkeys(r["scenario"] for r in rows))
    for kind in kinds:
        sub = [r for r in rows if r["scenario"] == kind]
        counts = sorted({r["obstacles"] for r in sub})
        methods = [m for m in METHODS if any(r["method"] == m for r in sub)]
        cell = {(r["obstacles"], r["method"]): r for r in sub}
        n_eps = sorted({r["episodes"] for r in sub})
        n_agents = sorted({r["agents"] for r in sub})
        head = f"{kind}: {'/'.join(map(str, n_eps))} episodes per cell, {'/'.join(map(str, n_agents))} agents, min_gap {sub[0]['min_gap']}"
        turning = [m for m in methods if turns([r for r in sub if r["method"] == m])]
        for method in turning:
            head += (f"; {method.upper()}'s ring may turn (ring_turn): its lines are its turned ring's, the one its"
                     " episodes end on (eq. 9's fixed slots, which it does not aim at, are in the JSON)")
        lines = [head, "| # of obstacles | " + " | ".join(map(str, counts)) + " |", "|---" * (len(counts) + 1) + "|"]

        def line(label, fn):
            lines.append(f"| {label} | " + " | ".join(fn(m) for m in counts) + " |")

        def of(method, key, fmt):
            return lambda m: fmt(cell[(m, method)], key) if (m, method) in cell else "-"

        pct = lambda r, k: _pct(r[k])
        ms = lambda r, k: _ms(r[k + "_mean"], r[k + "_std"])
        for method in methods:
            line(f"{method.upper()} success % (ours)", of(method, "success_rate", pct))
            if kind == "static":
                line(f"{method.upper()} success % (paper)", lambda m: str(paper.TABLE_I[method].get(m, "-")))
            line(f"{method.upper()} clean success % (ours)", of(method, "clean_success_rate", pct))
            line(f"{method.upper()} success % / clean %, first entry (paper's metric)", of(method, None, lambda r, k: (
                f"{_pct(r.get('success_rate_first_entry'))} / {_pct(r.get('clean_success_rate_first_entry'))}")))
        for method in methods:
            line(f"{method.upper()} time s, first entry (ours)", of(method, "capture_time_first_entry", ms))
            if kind == "moving":
                line(f"{method.upper()} time s (paper)", lambda m: _ms(*paper.TABLE_II_TIME[method][m]) if m in paper.TABLE_II_TIME[method] else "-")
            line(f"{method.upper()} time s, all in the ring (ours)", of(method, "capture_time", ms))
        for method in (m for m in methods if m not in turning):
            line(f"{method.upper()} success % / clean %, a turned ring counts", of(method, None, lambda r, k: f"{_pct(r['success_rate_turning'])} / {_pct(r['clean_success_rate_turning'])}"))
            line(f"{method.upper()} time s, all in a turned ring", of(method, "capture_time_turning", ms))
        for method in methods:
            line(f"{method.upper()} dist. m (ours)", of(method, "path_length", ms))
            if kind == "moving":
                line(f"{method.upper()} dist. m (paper)", lambda m: _ms(*paper.TABLE_II_DIST[method][m]) if m in paper.TABLE_II_DIST[method] else "-")
        for method in methods:
            line(f"{method.upper()} collisions a/o/w", of(method, None, lambda r, k: "{collisions_agent}/{collisions_obstacle}/{collisions_wall}".format(**r)))
            line(f"{method.upper()} least agent / obstacle clearance m (min, 1st pct)", of(method, None, lambda r, k: "{} / {}".format(
                _pair(r["min_agent_clearance"], r["min_agent_clearance_p1"]), _pair(r["min_obstacle_clearance"], r["min_obstacle_clearance_p1"]))))
        out.append("\n".join(lines))
    return "\n\n".join(out)


def write_json(rows: list[dict], path: str) -> None:
    with open(path, "w", encoding="utf-8") as f:
        json.dump(rows, f, indent=1)
        f.write("\n")


def write_csv(rows: list[dict], path: str) -> None:
    with open(path, "w", encoding="utf-8", newline="") as f:
        w = csv.DictWriter(f, fieldnames=ROW_FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: "" if r[k] is None else r[k] for k in ROW_FIELDS})


def plot_rows(rows: list[dict], folder: str) -> list[str]:
    """Per scenario kind: success rate and capture time against obstacle count, the paper's values as marks."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = {"mpc": "tab:blue", "orca": "tab:red"}
    written = []
    for kind in dict.fromkeys(r["scenario"] for r in rows):
        if kind not in KINDS:
            continue
        sub = [r for r in rows if r["scenario"] == kind]
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
        for method in METHODS:
            rs = sorted((r for r in sub if r["method"] == method), key=lambda r: r["obstacles"])
            if not rs:
                continue
            xs = [r["obstacles"] for r in rs]
            c = colors[method]
            ring = ", turned ring" if turns(rs) else ""
            a1.plot(xs, [100 * r["success_rate"] for r in rs], "o-", color=c, label=f"{method.upper()}{ring} (ours)")
            a1.plot(xs, [100 * r["clean_success_rate"] for r in rs], "s:", color=c, label=f"{method.upper()}{ring} clean (ours)")
            firsts = [(r["obstacles"], r.get("success_rate_first_entry")) for r in rs]
            if all(f is not None for _, f in firsts):
                a1.plot(xs, [100 * f for _, f in firsts], "^-.", color=c, alpha=0.7, label=f"{method.upper()}{ring} first entry (paper's metric)")
            for key, fmt, what in (("capture_time", "o-", "all in the ring"), ("capture_time_first_entry", "s:", "first entry")):
                t = [(r["obstacles"], r[key + "_mean"], r[key + "_std"]) for r in rs if r[key + "_mean"] is not None]
                if t:
                    a2.errorbar([x for x, _, _ in t], [m for _, m, _ in t], yerr=[s for _, _, s in t], fmt=fmt, color=c,
                                capsize=3, label=f"{method.upper()}{ring} {what} (ours)")
            if kind == "static":
                px = sorted(paper.TABLE_I[method])
                a1.plot(px, [paper.TABLE_I[method][x] for x in px], "x--", color=c, alpha=0.6, ms=9, label=f"{method.upper()} (paper)")
            else:
                px = sorted(paper.TABLE_II_TIME[method])
                a2.plot(px, [paper.TABLE_II_TIME[method][x][0] for x in px], "x--", color=c, alpha=0.6, ms=9, label=f"{method.upper()} (paper)")
        a1.set(xlabel="obstacles", ylabel="success (%)", title=f"{kind}: captures (clean: no collision) within {30 if kind == 'static' else 60} s", ylim=(-2, 102))
        a2.set(xlabel="obstacles", ylabel="capture time (s), captured episodes", title=f"{kind}: mean capture time ± std")
        for a in (a1, a2):
            a.grid(alpha=0.3)
            a.legend(fontsize=8)
        fig.tight_layout()
        path = os.path.join(folder, f"bench-{kind}.png")
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written


