"""`hunt bench`: the paper's Tables I and II, MPC against the ORCA baseline, on generated (or given) scenarios.

A cell is (scenario kind, obstacle count, method). Episode k of every cell of a kind and count uses the scenario
`generate(kind, count, agents, seed + k, min_gap)` (5 agents unless `--agents`), so both methods fly exactly the
same arenas. This module reads the flags, lists the episodes and runs them in local worker processes, or on a
Dask cluster (`--dask`: every worker needs this project installed; with --plot, failed episodes are drawn on the
worker's disk);
tools/bench_report.py turns their summaries into rows, tables and plots. An episode is seeded, so the rows do
not depend on where it ran.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time

from tools.bench_report import KINDS, METHODS, plot_rows, rows_from, table, write_csv, write_json


class BenchError(ValueError):
    """Bad input to the bench: one line, printed before anything runs."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="static,moving", metavar="KINDS", help="static, moving or both (default static,moving)")
    p.add_argument("--obstacles", default="10,20,30,40,50", metavar="LIST", help="obstacle counts (default 10,20,30,40,50)")
    p.add_argument("--episodes", default="100", metavar="K", help="episodes per cell (default 100)")
    p.add_argument("--method", default="mpc,orca", metavar="LIST", help="mpc, orca or both (default mpc,orca)")
    p.add_argument("--agents", default="5", metavar="N", help="agents per generated episode (default 5, the paper's)")
    p.add_argument("--seed", default="0", metavar="S", help="episode k uses scenario seed S + k (default 0)")
    p.add_argument("--workers", default=None, metavar="W", help="worker processes (default: all cores)")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run the episodes on a Dask cluster: a scheduler's address (tcp://HOST:8786) or 'local' (a "
                        "local cluster of --workers processes); needs pip install -e '.[cluster]'")
    p.add_argument("--min-gap", default=None, metavar="METRES",
                   help="generator's least gap between obstacles; 'none' lets them overlap (the hard set); default: the generator's (0.0)")
    p.add_argument("--scenario-file", nargs="+", default=[], metavar="F", help="bench these TOML scenarios instead (one episode each)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="agent parameter override (docs/gains.md), repeatable")
    p.add_argument("--json", metavar="FILE", help="write the rows as a JSON list")
    p.add_argument("--csv", metavar="FILE", help="write the rows as CSV")
    p.add_argument("--log", metavar="FILE", help="write every episode's summary, one JSON object a line")
    p.add_argument("--plot", metavar="DIR", help="success rate and capture time plots, and one picture per failed MPC episode")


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
    from agent.params import ParamError, parse_overrides
    from world import generator, scenario_file

    methods = _choices(args.method, "--method", METHODS)
    episodes = _int(args.episodes, "--episodes", 1)
    seed = _int(args.seed, "--seed", 0)
    agents = _int(args.agents, "--agents", 1)
    workers = _int(args.workers, "--workers", 1) if args.workers is not None else (os.cpu_count() or 1)
    try:
        overrides = parse_overrides(args.param)
    except ParamError as exc:
        raise BenchError(str(exc)) from None
    min_gap = generator.DEFAULT_MIN_GAP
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
    if args.dask is not None:
        _dask_installed()
    for flag in ("json", "csv", "log"):
        if getattr(args, flag):
            _writable_file(getattr(args, flag), f"--{flag}")
    if args.plot:
        _plot_dir(args.plot)
    jobs = []
    if args.scenario_file:
        for path in args.scenario_file:
            s = scenario_file.load(path)  # ScenarioError: one line naming the file and field
            kind = "moving" if s.moving or s.target.motion != "static" else "static"
            for method in methods:
                jobs.append(dict(file=path, kind=kind, obstacles=len(s.obstacles), agents=len(s.agents), seed=s.seed, method=method))
    else:
        kinds = _choices(args.scenario, "--scenario", KINDS)
        counts = _int_list(args.obstacles, "--obstacles", 0)
        for kind in kinds:
            for m in counts:
                for k in range(episodes):
                    for method in methods:
                        jobs.append(dict(file=None, kind=kind, obstacles=m, agents=agents, seed=seed + k, method=method))
    for j in jobs:
        j.update(min_gap="n/a" if j["file"] else min_gap, overrides=overrides, plot=args.plot)
    # the slow ones first, so the last minutes are not one long episode on one core
    jobs.sort(key=lambda j: (j["method"] != "mpc", j["kind"] != "moving", -j["obstacles"], j["seed"]))
    return jobs, dict(methods=methods, workers=max(1, min(workers, len(jobs))), min_gap=min_gap, dask=args.dask)


def _dask_installed() -> None:
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise BenchError("--dask needs Dask distributed: pip install -e '.[cluster]'") from None


def scenario_of(job: dict):
    from world import generator, scenario_file

    if job["file"]:
        return scenario_file.load(job["file"])
    return generator.generate(job["kind"], job["obstacles"], job["agents"], job["seed"], min_gap=job["min_gap"])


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


def progress_bar(total: int, stream=sys.stderr):
    """tqdm's bar with an ETA on a terminal; nothing when the stream is not one (the last line still says how long it took)."""
    from tqdm import tqdm

    return tqdm(total=total, unit="episode", file=stream, disable=not (hasattr(stream, "isatty") and stream.isatty()),
                dynamic_ncols=True, smoothing=0.05)


def _clock(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "--:--"
    m, s = divmod(int(round(seconds)), 60)
    return f"{m // 60}:{m % 60:02d}:{s:02d}" if m >= 60 else f"{m}:{s:02d}"


def execute(jobs: list[dict], workers: int, progress=None, dask: str | None = None) -> tuple[list[dict], bool]:
    """Run the episodes, `progress.update(1)` after each; returns (summaries of those that finished, interrupted)."""
    if dask is not None:
        return _execute_dask(jobs, workers, progress, dask)
    done: list[dict] = []
    if workers <= 1:
        try:
            for job in jobs:
                done.append(run_episode(job))
                if progress is not None:
                    progress.update(1)
        except KeyboardInterrupt:
            return done, True
        return done, False
    import multiprocessing

    pool = multiprocessing.get_context("spawn").Pool(workers, initializer=_worker_init)
    try:
        for s in pool.imap_unordered(run_episode, jobs):
            done.append(s)
            if progress is not None:
                progress.update(1)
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


def _execute_dask(jobs: list[dict], workers: int, progress, address: str) -> tuple[list[dict], bool]:
    """The episodes as Dask tasks, on the scheduler at `address` or on a local cluster of `workers` processes
    (one thread each: an episode is single-threaded numpy). A worker that dies has its episodes rerun elsewhere."""
    import logging

    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if address == "local":
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR)
    try:
        try:
            client = Client(cluster if cluster is not None else address)  # waits distributed.comm.timeouts.connect
        except (OSError, ValueError) as exc:  # no scheduler there, or not an address
            raise BenchError(f"--dask: cannot reach the scheduler at {address}: {exc}") from None
        done: list[dict] = []
        with client:
            futures = client.map(run_episode, jobs, pure=False)
            try:
                for future in as_completed(futures):
                    done.append(future.result())
                    if progress is not None:
                        progress.update(1)
            except KeyboardInterrupt:
                client.cancel(futures)
                return done, True
        return done, False
    finally:
        if cluster is not None:
            cluster.close()


def run(args) -> int:
    from world.scenario import ScenarioError

    try:
        jobs, info = plan(args)
    except (BenchError, ScenarioError) as exc:
        print(f"hunt: error: {exc}", file=sys.stderr)
        return 2
    started = time.monotonic()
    where = f"the Dask cluster at {info['dask']}" if info["dask"] not in (None, "local") else f"{info['workers']} worker processes"
    print(f"hunt bench: {len(jobs)} episodes on {where}{' (a local Dask cluster)' if info['dask'] == 'local' else ''}", file=sys.stderr)
    progress = progress_bar(len(jobs))
    try:
        summaries, interrupted = execute(jobs, info["workers"], progress, info["dask"])
    except BenchError as exc:
        progress.close()
        print(f"hunt: error: {exc}", file=sys.stderr)
        return 2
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

