"""Where a realtime tick's world-to-setpoint time goes: runs `hunt sim` (one process per agent) with the tracer of
benchmarks/path_trace on PYTHONPATH and splits every setpoint's latency into the stages of its path, on the
one monotonic clock of the machine.

    python benchmarks/bench_path.py [hunt sim flags, e.g. --scenario static --obstacles 20 --seed 11 --hold 10]
    PYTHONPATH=OLD_TREE python benchmarks/bench_path.py ...   # the same on another checkout (the tracer goes first)

Stages, per setpoint (ms): publish (the world packs and puts its state; the world's latency clock starts
before it), to agent (transit: world -> router -> the agent's callback), decode (the callback: unpack and check
the state, hand it over), hand-off (callback -> the agent's main thread), prepare, act (of it: the turn's wait
for a planner), rest (setpoint and the round's done), to world (transit: agent -> router -> the world's
callback). Then the coordinator: when each agent's op reaches it after the agent sent it, and its queue; then
each process's CPU per tick (thread CPU of the traced parts, and the whole process's).
"""

import collections
import glob
import os
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
HUNT = os.path.join(os.path.dirname(sys.executable), "hunt")
MS = 1e-6


def records(d: str) -> dict:
    out = collections.defaultdict(list)
    for f in glob.glob(os.path.join(d, "*.txt")):
        role = os.path.basename(f).split("-")[0]
        out[role].append([line.split() for line in open(f)])
    return out


def pct(v, qs=(50, 90, 99)) -> str:
    return " ".join(f"{np.percentile(v, q):7.2f}" for q in qs) if len(v) else "      -" * len(qs)


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="hunt-path-") as trace:
        env = dict(os.environ, HUNT_TRACE=trace,
                   PYTHONPATH=os.pathsep.join([os.path.join(HERE, "path_trace")] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
        run = subprocess.run([HUNT, "sim", *sys.argv[1:]], env=env, capture_output=True, text=True)
        r = records(trace)
    if run.returncode != 0 or len(r["world"]) != 1 or len(r["coordinator"]) != 1:
        print(f"bench_path: error: hunt sim exited {run.returncode} with no trace of one world and one coordinator: "
              + (run.stderr.strip().splitlines() or [""])[-1], file=sys.stderr)
        return 1
    print("\n".join(run.stdout.strip().splitlines()[-2:]))
    (world,) = r["world"]
    published = {int(x[1]): (int(x[2]), int(x[3])) for x in world if x[0] == "publish"}
    arrived = {}
    for x in world:
        if x[0] == "setpoint":
            arrived.setdefault((int(x[1]), int(x[2])), int(x[3]))
    done_at, rows, cpu = {}, [], {}
    for rows_of_one in r["agent"]:
        by = collections.defaultdict(dict)
        first = next((i for i, x in enumerate(rows_of_one) if x[0] == "recv"), len(rows_of_one))
        for x in rows_of_one[first:]:  # (before: the warm-up's made-up ticks)
            if x[0] == "done":
                done_at[(int(x[1]), int(x[2]))] = int(x[3])
                continue
            if x[0] not in ("recv", "answer", "prepare", "act", "setpoint", "ask"):
                continue
            key = (int(x[1]), int(x[2]))
            if x[0] == "ask":
                by[key].setdefault("turn", 0)
                if x[3] == "turn":
                    by[key]["turn"] += int(x[5]) - int(x[4])
                continue
            vals = [int(v) for v in x[-4:]]
            if x[0] == "prepare":
                by[key].setdefault("mode", x[3])
            by[key].setdefault(x[0], vals)  # the first (a failed turn prepares and acts again)
        answers = sorted((k[1], v["answer"]) for k, v in by.items() if "answer" in v)
        if len(answers) > 20:
            (t0, a0), (t1, a1) = answers[5], answers[-5]
            traced = sum(v["answer"][2] + v.get("recv", [0, 0, 0])[2] for k, v in by.items() if "answer" in v and t0 < k[1] <= t1)
            cpu[f"agent {next(k[0] for k in by if 'answer' in by[k])}"] = ((a1[3] - a0[3]) / (t1 - t0), traced / (t1 - t0))
        for (agent, tick), s in by.items():
            if tick not in published or (agent, tick) not in arrived or not all(k in s for k in ("recv", "answer", "prepare", "act", "setpoint")):
                continue
            p0, p1 = published[tick]
            rows.append(dict(
                total=arrived[(agent, tick)] - p0, publish=p1 - p0, to_agent=s["recv"][0] - p1,
                decode=s["recv"][1] - s["recv"][0], decode_cpu=s["recv"][2], hand_off=s["answer"][0] - s["recv"][1],
                prepare=s["prepare"][1] - s["prepare"][0], prepare_cpu=s["prepare"][2],
                act=s["act"][1] - s["act"][0], act_cpu=s["act"][2], turn_wait=s.get("turn", 0),
                rest=s["setpoint"][1] - s["act"][1], to_world=arrived[(agent, tick)] - s["setpoint"][1],
                planner=s.get("mode") == "plan"))
    tot = np.array([x["total"] for x in rows]) * MS
    slow = tot >= np.percentile(tot, 95)
    plan = np.array([x["planner"] for x in rows])
    print(f"\n{len(rows)} setpoints ({plan.sum()} of planners); ms      p50     p90     p99 | mean: all, slowest 5 %, planners")
    for k in rows[0]:
        if k == "planner":
            continue
        v = np.array([x[k] for x in rows]) * MS
        print(f"  {k:12s} {pct(v)} | {v.mean():6.2f} {v[slow].mean():6.2f} {v[plan].mean() if plan.any() else 0:6.2f}")
    # the coordinator: each op's transit (agent's put -> its callback), its queue (callback -> serving loop)
    (coord,) = r["coordinator"]
    queued = [int(x[2]) for x in coord if x[0] == "queued"]
    events = [x for x in coord if x[0] == "event"]
    transit, waits, handle = [], collections.defaultdict(list), collections.defaultdict(list)
    for q, e in zip(queued, events):
        kind, sender, rnd, t0, t1 = e[1], e[2], e[3], int(e[4]), int(e[5])
        waits[kind].append((t0 - q) * MS)
        handle[kind].append(e[6] and int(e[6]) * MS)
        if kind == "put" and rnd != "None" and sender.isdigit() and (int(sender), int(rnd)) in done_at:
            transit.append((q - done_at.pop((int(sender), int(rnd)))) * MS)
    print(f"\ncoordinator           p50     p90     p99")
    print(f"  done: agent -> callback {pct(transit)}")
    for k in sorted(waits):
        print(f"  {k:6s} queue {pct(waits[k])}   handling CPU {pct(handle[k])}  ({len(waits[k])})")
    for name, rows_of in (("world", world), ("coordinator", coord)):
        ticks = [(int(x[1]), int(x[-1])) for x in rows_of if x[0] == "publish"] if name == "world" else \
                [(int(x[3]), int(x[-1])) for x in rows_of if x[0] == "event" and x[1] == "world" and x[3] != "None"]
        if len(ticks) > 20:
            (t0, c0), (t1, c1) = ticks[5], ticks[-5]
            cpu[name] = ((c1 - c0) / (t1 - t0), None)
    print("\nCPU per tick (ms): process, of it the traced callback + answer")
    for k, (whole, traced) in sorted(cpu.items()):
        print(f"  {k:12s} {whole * MS:6.2f}" + (f"   {traced * MS:6.2f}" if traced is not None else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
