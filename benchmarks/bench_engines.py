"""Which engine `hunt bench` spreads its episodes over: local worker processes (the default), Dask, or Ray.

    python benchmarks/bench_engines.py [--scenario static,moving] [--obstacles 10,30] [--episodes 10]
                                       [--workers 2] [--engines default,dask,ray]

The same MPC episodes (tools.bench's own job list) run on each engine, each engine in a fresh process:
`default` and `dask` through tools.bench.execute itself (its spawn pool, its local Dask cluster), `ray` as
`ray.remote` tasks on `ray.init(num_cpus=W)`. Per engine: wall time from before the engine starts to after it
has shut down, wall time of the episodes alone (the first episode's start to the last one's end), the peak RSS
summed over the process tree and its CPU (sampled every 0.2 s), the engine's import time in a fresh
interpreter (median of 3), what it adds to an install of hunt (its packages' files, beyond hunt's own
dependencies), the load average before and after, and whether every episode's summary equals the default's
(wall and CPU times left out). One episode of each kind runs first, untimed, to fill numba's kernel cache.
Ray is optional: without it, one line says how to get it.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import importlib.util
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

from tools import bench
from tools.bench import run_episode as _run_episode

ENGINES = ("default", "dask", "ray")
MODULE = dict(default="multiprocessing", dask="distributed", ray="ray")
MISSING = dict(dask="distributed not installed: pip install -e '.[cluster]'", ray="ray not installed: pip install ray")
TIMING = ("wall_time", "cpu_time")  # the machine's; the rest of a summary is the seed's


def timed_episode(job: dict) -> dict:
    """tools.bench.run_episode, with when it started and ended (the clock every local process shares)."""
    started = time.time()
    s = _run_episode(job)
    s["span"] = (started, time.time())
    return s


def jobs_of(a) -> tuple[list[dict], int]:
    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    args = p.parse_args(["--method", "mpc", "--scenario", a.scenario, "--obstacles", a.obstacles,
                         "--episodes", str(a.episodes), "--workers", str(a.workers)])
    jobs, info = bench.plan(args)
    return jobs, info["workers"]


def execute_ray(jobs: list[dict], workers: int) -> list[dict]:
    import logging

    import ray

    ray.init(num_cpus=workers, include_dashboard=False, logging_level=logging.ERROR, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=1)(timed_episode)
        pending = [task.remote(j) for j in jobs]
        done = []
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            done.extend(ray.get(ready))
        return done
    finally:
        ray.shutdown()


def one(engine: str, a, out: str) -> None:
    """In the child: run the jobs on `engine`, write the timings and the summaries to `out`."""
    jobs, workers = jobs_of(a)
    started = time.time()
    if engine == "ray":
        summaries = execute_ray(jobs, workers)
    else:
        # the bench's own path; its workers look run_episode up here (spawn: this file's timed_episode by name;
        # Dask: cloudpickle sends timed_episode by value)
        bench.run_episode = timed_episode
        summaries, interrupted = bench.execute(jobs, workers, None, "local" if engine == "dask" else None)
        assert not interrupted
    ended = time.time()
    spans = [s.pop("span") for s in summaries]
    first, last = min(t0 for t0, _ in spans), max(t1 for _, t1 in spans)
    with open(out, "w") as f:
        json.dump(dict(total=ended - started, episodes=last - first, start=first - started, stop=ended - last,
                       summaries=summaries), f)


def tree(pid: int):
    import psutil

    root = psutil.Process(pid)
    return [root] + root.children(recursive=True)


def measure(engine: str, argv: list[str]) -> dict:
    """Run `engine` in a child process; sample its process tree's RSS and CPU every 0.2 s."""
    try:
        import psutil
    except ImportError:
        psutil = None
    with tempfile.TemporaryDirectory(prefix="hunt-engines-") as tmp:
        out = os.path.join(tmp, "out.json")
        load_before = os.getloadavg()
        proc = subprocess.Popen([sys.executable, __file__, "--one", engine, "--out", out] + argv)
        peak, cpu, seen = 0, {}, {}
        while proc.poll() is None:
            if psutil is not None:
                rss = 0
                try:
                    procs = tree(proc.pid)
                except psutil.NoSuchProcess:
                    procs = []
                for p in procs:
                    try:
                        with p.oneshot():
                            rss += p.memory_info().rss
                            t = p.cpu_times()
                            cpu[p.pid] = t.user + t.system
                            seen[p.pid] = p
                    except psutil.NoSuchProcess:
                        pass
                peak = max(peak, rss)
            time.sleep(0.2)
        load_after = os.getloadavg()
        left = [p for p in seen.values() if p.is_running() and p.status() != psutil.STATUS_ZOMBIE] if seen else []
        for p in left:  # ours: the engine left it behind
            p.terminate()
        if proc.returncode != 0:
            raise SystemExit(f"bench_engines: {engine} failed (exit {proc.returncode})")
        with open(out) as f:
            r = json.load(f)
    r.update(peak_rss=peak or None, tree_cpu=sum(cpu.values()) if psutil else None, left_behind=len(left),
             load=(load_before[0], load_after[0]))
    return r


def import_time(engine: str) -> float:
    code = f"import time; t = time.perf_counter(); import {MODULE[engine]}; print(time.perf_counter() - t)"
    return statistics.median(float(subprocess.check_output([sys.executable, "-c", code])) for _ in range(3))


def _closure(names: list[str]) -> set[str]:
    """The distributions `names` install (their requirements without extras, recursively)."""
    from packaging.requirements import Requirement

    found, todo = set(), list(names)
    while todo:
        name = re.sub(r"[-_.]+", "-", todo.pop()).lower()
        if name in found:
            continue
        try:
            dist = importlib.metadata.distribution(name)
        except importlib.metadata.PackageNotFoundError:
            continue
        found.add(name)
        for text in dist.requires or []:
            req = Requirement(text)
            if req.marker is None or req.marker.evaluate({"extra": ""}):
                todo.append(req.name)
    return found


def install_size(engine: str) -> tuple[float, int]:
    """MB of files, and how many packages, the engine adds to hunt's own dependencies."""
    if engine == "default":
        return 0.0, 0
    added = _closure([MODULE[engine]]) - _closure(["hunt"])
    size = 0
    for name in added:
        for f in importlib.metadata.distribution(name).files or []:
            path = f.locate()
            if os.path.isfile(path):
                size += os.path.getsize(path)
    return size / 1e6, len(added)


def _key(s: dict):
    return (s["kind"], s["obstacles"], s["seed"])


def same(a: list[dict], b: list[dict]) -> bool:
    strip = lambda ss: [{k: v for k, v in s.items() if k not in TIMING} for s in sorted(ss, key=_key)]  # noqa: E731
    return strip(a) == strip(b)


def _mb(x) -> str:
    return "-" if x is None else f"{x / 1e6:.0f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="static,moving")
    ap.add_argument("--obstacles", default="10,30")
    ap.add_argument("--episodes", type=int, default=10, help="per cell (default 10: 40 episodes)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--engines", default=",".join(ENGINES))
    ap.add_argument("--one", choices=ENGINES, help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.one:
        return one(a.one, a, a.out)
    engines = [e.strip() for e in a.engines.split(",")]
    if "default" not in engines or any(e not in ENGINES for e in engines):
        raise SystemExit(f"bench_engines: --engines: a list of {', '.join(ENGINES)} with default in it")
    argv = ["--scenario", a.scenario, "--obstacles", a.obstacles, "--episodes", str(a.episodes), "--workers", str(a.workers)]
    jobs = jobs_of(a)[0]
    # numba's kernel cache filled first (the first run after an install compiles), so no engine pays for it
    warm = {j["kind"]: j for j in jobs}
    subprocess.run([sys.executable, "-c", f"from tools.bench import run_episode\nfor j in {list(warm.values())!r}: run_episode(j)"],
                   check=True)
    n = len(jobs)
    print(f"{n} MPC episodes ({a.scenario} x {a.obstacles} obstacles x {a.episodes} seeds) on {a.workers} workers\n")
    print("| engine | wall, start to shut down (s) | episodes alone (s) | start / stop (s) | peak RSS of the tree (MB) "
          "| CPU of the tree (s) | of it not in an episode (s) | import (s) | install adds (MB, packages) "
          "| rows equal the default's | load before / after |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    results = {}
    for engine in engines:
        if engine != "default" and importlib.util.find_spec(MODULE[engine]) is None:
            print(MISSING[engine])
            continue
        results[engine] = r = measure(engine, argv)
        mb, count = install_size(engine)
        own = sum(s["cpu_time"] for s in r["summaries"])
        cpu = "- | -" if r["tree_cpu"] is None else f"{r['tree_cpu']:.1f} | {r['tree_cpu'] - own:.1f}"
        equal = "below" if "default" not in results else "yes" if same(r["summaries"], results["default"]["summaries"]) else "NO"
        left = f" ({r['left_behind']} processes left behind)" if r["left_behind"] else ""
        print(f"| {engine} | {r['total']:.2f} | {r['episodes']:.2f} | {r['start']:.2f} / {r['stop']:.2f} "
              f"| {_mb(r['peak_rss'])} | {cpu} | {import_time(engine):.2f} | {mb:.0f}, {count} "
              f"| {equal}{left} | {r['load'][0]:.2f} / {r['load'][1]:.2f} |",
              flush=True)
    differ = [e for e, r in results.items() if not same(r["summaries"], results["default"]["summaries"])]
    print(f"\nevery engine's episodes equal the default's: {'yes' if not differ else 'NO: ' + ', '.join(differ)}")


if __name__ == "__main__":
    main()
