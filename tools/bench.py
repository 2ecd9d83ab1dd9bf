"""`hunt bench`: the paper's Tables I and II, MPC against the ORCA baseline, on generated (or given) scenarios.

A cell is (scenario kind, obstacle count, method). Episode k of every cell of a kind and count uses the scenario
`generate(kind, count, 5, seed + k, min_gap)`, so both methods fly exactly the same arenas. Episodes run in
worker processes; rows are computed from per-episode summaries, so they do not depend on the worker count or
on the order episodes finish in.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import signal
import sys
import time

from tools import paper

METHODS = ("mpc", "orca")
KINDS = ("static", "moving")
ROW_FIELDS = (
    "scenario", "obstacles", "method", "episodes", "success_rate", "capture_time_mean", "capture_time_std",
    "path_length_mean", "path_length_std", "collisions", "min_agent_separation", "min_obstacle_clearance",
    "collisions_agent", "collisions_obstacle", "collisions_wall", "episodes_with_collision", "failed_seeds",
    "min_gap", "wall_time_mean", "cpu_time_mean",
)
WALL_TIME_FIELDS = ("wall_time_mean", "cpu_time_mean")  # machine-dependent: the rest is deterministic


class BenchError(ValueError):
    """Bad input to the bench: one line, printed before anything runs."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="static,moving", metavar="KINDS", help="static, moving or both (default static,moving)")
    p.add_argument("--obstacles", default="10,20,30,40,50", metavar="LIST", help="obstacle counts (default 10,20,30,40,50)")
    p.add_argument("--episodes", default="100", metavar="K", help="episodes per cell (default 100)")
    p.add_argument("--method", default="mpc,orca", metavar="LIST", help="mpc, orca or both (default mpc,orca)")
    p.add_argument("--seed", default="0", metavar="S", help="episode k uses scenario seed S + k (default 0)")
    p.add_argument("--workers", default=None, metavar="W", help="worker processes (default: all cores)")
    p.add_argument("--min-gap", default=None, metavar="METRES",
                   help="generator's least gap between obstacles; 'none' lets them overlap (the hard set); default: the generator's (0.0)")
    p.add_argument("--scenario-file", nargs="+", default=[], metavar="F", help="bench these TOML scenarios instead (one episode each)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="agent parameter override (docs/gains.md), repeatable")
    p.add_argument("--json", metavar="FILE", help="write the rows as a JSON list")
    p.add_argument("--csv", metavar="FILE", help="write the rows as CSV")
    p.add_argument("--log", metavar="FILE", help="write every episode's summary, one JSON object a line")
    p.add_argument("--plot", metavar="DIR", help="success rate and capture time plots, and one picture per failed MPC episode")


# --- input ------------------------------------------------------------------------------------------------


def _int_list(text: str, flag: str, low: int) -> list[int]:
    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise BenchError(f"{flag}: expected a comma-separated list of integers, got {text!r}") from None
    if not values or any(v < low for v in values):
        raise BenchError(f"{flag}: expected integers >= {low}, got {text!r}")
    return sorted(set(values))


def _choices(text: str, flag: str, allowed: tuple[str, ...]) -> list[str]:
    values = [x.strip().lower() for x in text.split(",") if x.strip()]
    bad = [v for v in values if v not in allowed]
    if not values or bad:
        raise BenchError(f"{flag}: unknown {', '.join(map(repr, bad)) or 'empty list'}; expected {' or '.join(allowed)}")
    return [a for a in allowed if a in values]


def _int(text, flag: str, low: int) -> int:
    try:
        value = int(text)
    except (TypeError, ValueError):
        raise BenchError(f"{flag}: expected an integer >= {low}, got {text!r}") from None
    if value < low:
        raise BenchError(f"{flag}: expected an integer >= {low}, got {text!r}")
    return value


def _writable_file(path: str, flag: str) -> None:
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path) or not os.path.isdir(folder) or not os.access(folder, os.W_OK):
        raise BenchError(f"{flag}: cannot write {path}: its folder does not exist or is not writable")


def _plot_dir(path: str) -> None:
    if os.path.exists(path) and not os.path.isdir(path):
        raise BenchError(f"--plot: {path} exists and is not a folder")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise BenchError(f"--plot: cannot create {path}: {exc.strerror or exc}") from None
    if not os.access(path, os.W_OK):
        raise BenchError(f"--plot: cannot write in {path}")
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise BenchError("--plot needs matplotlib: pip install -e '.[plot]'") from None


def plan(args) -> tuple[list[dict], dict]:
    """Validate everything and list the episodes to run; raises BenchError (one line) on bad input."""
    from agent.params import Params
    from world import scenario as sc

    methods = _choices(args.method, "--method", METHODS)
    episodes = _int(args.episodes, "--episodes", 1)
    seed = _int(args.seed, "--seed", 0)
    workers = _int(args.workers, "--workers", 1) if args.workers is not None else (os.cpu_count() or 1)
    overrides = {}
    for text in args.param:
        name, sep, value = text.partition("=")
        if not sep or not name.strip():
            raise BenchError(f"--param: expected NAME=VALUE, got {text!r}")
        overrides[name.strip()] = value.strip()
    try:
        Params().with_overrides(overrides)
    except KeyError as exc:
        raise BenchError(f"--param: unknown parameter {exc.args[0]!r}; known: {', '.join(Params.names())}") from None
    except (TypeError, ValueError) as exc:
        raise BenchError(f"--param: bad value: {exc}") from None
    min_gap = sc.DEFAULT_MIN_GAP
    if args.min_gap is not None:
        if args.min_gap.lower() in ("none", "touch"):
            min_gap = None
        else:
            try:
                min_gap = float(args.min_gap)
            except ValueError:
                min_gap = -1.0
            if not (math.isfinite(min_gap) and min_gap >= 0):
                raise BenchError(f"--min-gap: expected a number >= 0 or 'none', got {args.min_gap!r}")
    for flag in ("json", "csv", "log"):
        if getattr(args, flag):
            _writable_file(getattr(args, flag), f"--{flag}")
    if args.plot:
        _plot_dir(args.plot)
    jobs = []
    if args.scenario_file:
        for path in args.scenario_file:
            s = sc.load(path)  # ScenarioError: one line naming the file and field
            kind = "moving" if s.moving or s.target.motion != "static" else "static"
            for method in methods:
                jobs.append(dict(file=path, kind=kind, obstacles=len(s.obstacles), seed=s.seed, method=method))
    else:
        kinds = _choices(args.scenario, "--scenario", KINDS)
        counts = _int_list(args.obstacles, "--obstacles", 0)
        for kind in kinds:
            for m in counts:
                for k in range(episodes):
                    for method in methods:
                        jobs.append(dict(file=None, kind=kind, obstacles=m, seed=seed + k, method=method))
    for j in jobs:
        j.update(min_gap="n/a" if j["file"] else min_gap, overrides=overrides, plot=args.plot)
    # the slow ones first, so the last minutes are not one long episode on one core
    jobs.sort(key=lambda j: (j["method"] != "mpc", j["kind"] != "moving", -j["obstacles"], j["seed"]))
    return jobs, dict(methods=methods, workers=max(1, min(workers, len(jobs))), min_gap=min_gap)


# --- episodes (in the workers) -----------------------------------------------------------------------------


def scenario_of(job: dict):
    from world import scenario as sc

    if job["file"]:
        return sc.load(job["file"])
    return sc.generate(job["kind"], job["obstacles"], 5, job["seed"], min_gap=job["min_gap"])


def run_episode(job: dict) -> dict:
    """One episode's summary (trace dropped); draws a failed MPC episode when the bench plots."""
    from agent.params import Params
    from tools.episode import run_mpc, run_orca

    scenario = scenario_of(job)
    params = Params().with_overrides(job["overrides"])
    cpu = time.process_time()
    episode = (run_orca if job["method"] == "orca" else run_mpc)(scenario, params)
    s = episode.summary
    s.update(kind=job["kind"], file=job["file"], min_gap=job["min_gap"], cpu_time=round(time.process_time() - cpu, 3))
    if job["plot"] and job["method"] == "mpc" and not s["captured"]:
        from tools.plot import plot_episode

        name = os.path.splitext(os.path.basename(job["file"]))[0] if job["file"] else scenario.name
        plot_episode(episode, os.path.join(job["plot"], f"failed-mpc-{name}.png"))
    return s


def _worker_init() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle


# --- rows ---------------------------------------------------------------------------------------------------


def _mean_std(values: list[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    mean = sum(values) / len(values)
    return round(mean, 4), round(math.sqrt(sum((v - mean) ** 2 for v in values) / len(values)), 4)


def _worst(values) -> float | None:
    values = [v for v in values if v is not None]
    return round(min(values), 4) if values else None


def rows_from(summaries: list[dict]) -> list[dict]:
    """One row per (scenario, obstacles, method); std is the population std over captured episodes."""
    cells: dict[tuple, list[dict]] = {}
    for s in summaries:
        key = (s["scenario"] if s["file"] else s["kind"], s["obstacles"], s["method"])
        cells.setdefault(key, []).append(s)
    order = {k: i for i, k in enumerate(KINDS)}
    rows = []
    for (scenario, m, method), group in sorted(cells.items(), key=lambda kv: (order.get(kv[0][0], 9), kv[0][0], kv[0][1], METHODS.index(kv[0][2]))):
        group.sort(key=lambda s: (s["seed"] is None, s["seed"]))
        captured = [s for s in group if s["captured"]]
        t_mean, t_std = _mean_std([s["capture_time"] for s in captured])
        p_mean, p_std = _mean_std([s["path_length"] for s in captured])
        gap = group[0]["min_gap"]
        rows.append(dict(
            scenario=scenario, obstacles=m, method=method, episodes=len(group),
            success_rate=round(len(captured) / len(group), 4),
            capture_time_mean=t_mean, capture_time_std=t_std, path_length_mean=p_mean, path_length_std=p_std,
            collisions=sum(s["collisions"] for s in group),
            min_agent_separation=_worst(s["min_agent_separation"] for s in group),
            min_obstacle_clearance=_worst(s["min_obstacle_clearance"] for s in group),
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


# --- output -------------------------------------------------------------------------------------------------


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.0f}"


def _ms(mean, std) -> str:
    return "-" if mean is None else f"{mean:.1f}±{std:.1f}"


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
        head = f"{kind}: {'/'.join(map(str, n_eps))} episodes per cell, min_gap {sub[0]['min_gap']}"
        lines = [head, "| # of obstacles | " + " | ".join(map(str, counts)) + " |", "|---" * (len(counts) + 1) + "|"]

        def line(label, fn):
            lines.append(f"| {label} | " + " | ".join(fn(m) for m in counts) + " |")

        for method in methods:
            line(f"{method.upper()} success % (ours)", lambda m: _pct(cell[(m, method)]["success_rate"]) if (m, method) in cell else "-")
            if kind == "static":
                line(f"{method.upper()} success % (paper)", lambda m: str(paper.TABLE_I[method].get(m, "-")))
        for method in methods:
            line(f"{method.upper()} time s (ours)", lambda m: _ms(cell[(m, method)]["capture_time_mean"], cell[(m, method)]["capture_time_std"]) if (m, method) in cell else "-")
            if kind == "moving":
                line(f"{method.upper()} time s (paper)", lambda m: _ms(*paper.TABLE_II_TIME[method][m]) if m in paper.TABLE_II_TIME[method] else "-")
        for method in methods:
            line(f"{method.upper()} dist. m (ours)", lambda m: _ms(cell[(m, method)]["path_length_mean"], cell[(m, method)]["path_length_std"]) if (m, method) in cell else "-")
            if kind == "moving":
                line(f"{method.upper()} dist. m (paper)", lambda m: _ms(*paper.TABLE_II_DIST[method][m]) if m in paper.TABLE_II_DIST[method] else "-")
        for method in methods:
            line(f"{method.upper()} collisions a/o/w", lambda m: "{collisions_agent}/{collisions_obstacle}/{collisions_wall}".format(**cell[(m, method)]) if (m, method) in cell else "-")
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
            a1.plot(xs, [100 * r["success_rate"] for r in rs], "o-", color=c, label=f"{method.upper()} (ours)")
            t = [(r["obstacles"], r["capture_time_mean"], r["capture_time_std"]) for r in rs if r["capture_time_mean"] is not None]
            if t:
                a2.errorbar([x for x, _, _ in t], [m for _, m, _ in t], yerr=[s for _, _, s in t], fmt="o-", color=c, capsize=3, label=f"{method.upper()} (ours)")
            if kind == "static":
                px = sorted(paper.TABLE_I[method])
                a1.plot(px, [paper.TABLE_I[method][x] for x in px], "x--", color=c, alpha=0.6, ms=9, label=f"{method.upper()} (paper)")
            else:
                px = sorted(paper.TABLE_II_TIME[method])
                a2.plot(px, [paper.TABLE_II_TIME[method][x][0] for x in px], "x--", color=c, alpha=0.6, ms=9, label=f"{method.upper()} (paper)")
        a1.set(xlabel="obstacles", ylabel="success (%)", title=f"{kind}: captures within {30 if kind == 'static' else 60} s", ylim=(-2, 102))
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


# --- running ------------------------------------------------------------------------------------------------


class Progress:
    """A progress bar with an ETA on stderr; a plain line every 10 s when stderr is not a terminal."""

    def __init__(self, total: int, stream=sys.stderr) -> None:
        self.total, self.stream, self.done = total, stream, 0
        self.start = self.last = time.monotonic()
        self.tty = hasattr(stream, "isatty") and stream.isatty()

    def update(self, done: int) -> None:
        self.done = done
        now = time.monotonic()
        if not self.tty and now - self.last < 10 and done < self.total:
            return
        self.last = now
        elapsed = now - self.start
        eta = elapsed / done * (self.total - done) if done else float("nan")
        bar = "#" * int(30 * done / self.total)
        text = f"[{bar:<30}] {done}/{self.total} episodes, {_clock(elapsed)} elapsed, ETA {_clock(eta)}"
        self.stream.write(("\r" + text) if self.tty else text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _clock(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "--:--"
    m, s = divmod(int(round(seconds)), 60)
    return f"{m // 60}:{m % 60:02d}:{s:02d}" if m >= 60 else f"{m}:{s:02d}"


def execute(jobs: list[dict], workers: int, progress: Progress | None = None) -> tuple[list[dict], bool]:
    """Run the episodes; returns (summaries of those that finished, interrupted)."""
    done: list[dict] = []
    if workers <= 1:
        try:
            for job in jobs:
                done.append(run_episode(job))
                if progress:
                    progress.update(len(done))
        except KeyboardInterrupt:
            return done, True
        return done, False
    import multiprocessing

    pool = multiprocessing.get_context("spawn").Pool(workers, initializer=_worker_init)
    try:
        for s in pool.imap_unordered(run_episode, jobs):
            done.append(s)
            if progress:
                progress.update(len(done))
    except KeyboardInterrupt:
        pool.terminate()
        pool.join()
        return done, True
    except BaseException:
        pool.terminate()
        pool.join()
        raise
    pool.close()
    pool.join()
    return done, False


def run(args) -> int:
    from world.scenario import ScenarioError

    try:
        jobs, info = plan(args)
    except (BenchError, ScenarioError) as exc:
        print(f"hunt: error: {exc}", file=sys.stderr)
        return 2
    started = time.monotonic()
    print(f"hunt bench: {len(jobs)} episodes on {info['workers']} worker processes", file=sys.stderr)
    progress = Progress(len(jobs))
    summaries, interrupted = execute(jobs, info["workers"], progress)
    progress.close()
    wall = time.monotonic() - started
    if interrupted:
        print(f"hunt bench: interrupted; keeping the {len(summaries)} of {len(jobs)} episodes that finished", file=sys.stderr)
    rows = rows_from(summaries)
    try:
        if args.json:
            write_json(rows, args.json)
        if args.csv:
            write_csv(rows, args.csv)
        if args.log:
            with open(args.log, "w", encoding="utf-8") as f:
                for s in sorted(summaries, key=lambda s: (s["kind"], s["obstacles"], s["method"], s["seed"] is None, s["seed"])):
                    f.write(json.dumps(s, separators=(",", ":")) + "\n")
        if args.plot and rows:
            plot_rows(rows, args.plot)
    except OSError as exc:
        print(f"hunt: error: cannot write: {exc.strerror or exc}: {exc.filename}", file=sys.stderr)
        return 2
    if rows and not (args.json or args.csv):
        print(table(rows))
    cpu = sum(s.get("cpu_time", 0.0) for s in summaries)
    print(f"hunt bench: {len(summaries)} episodes in {_clock(wall)} of wall time ({_clock(cpu)} of CPU in the episodes)", file=sys.stderr)
    return 130 if interrupted else 0
