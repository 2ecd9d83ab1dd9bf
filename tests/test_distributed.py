"""The swarm as real processes over Zenoh (loopback unix sockets only, multicast scouting off)."""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import subprocess
import sys
import threading
import time
import uuid

import msgpack
import pytest

from world.messages import WorldState
from world.wire import MessageError

ROOT = pathlib.Path(__file__).resolve().parent.parent
HUNT = [os.path.join(os.path.dirname(sys.executable), "hunt")]
if not os.path.exists(HUNT[0]):
    HUNT = [sys.executable, "-m", "tools.cli"]
SAME = ("captured", "capture_time", "capture_time_first_entry", "clean", "capture_time_fixed", "capture_time_turning",
        "capture_time_first_entry_turning", "capture_criterion", "agent_capture_times", "path_length", "agent_path_lengths", "min_agent_separation",
        "min_agent_clearance", "min_obstacle_clearance", "min_wall_clearance", "collisions", "mode_share")


def prefix() -> str:
    return f"t{uuid.uuid4().hex[:10]}/hunt"


def leftovers(tag: str) -> list[int]:
    """Processes whose command line mentions this test's key prefix."""
    out = []
    for d in pathlib.Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if tag.encode() in (d / "cmdline").read_bytes():
                    out.append(int(d.name))
            except OSError:
                pass
    return out


def hunt(*args: str, timeout: float = 240) -> tuple[int, dict | None, str]:
    p = subprocess.run(HUNT + list(args), capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    lines = [l for l in p.stdout.splitlines() if l.startswith("{")]
    return p.returncode, (json.loads(lines[-1]) if lines else None), p.stderr


def run_swarm(*args: str, timeout: float = 240) -> dict:
    tag = prefix()
    code, summary, err = hunt("sim", "--json", "--prefix", tag, *args, timeout=timeout)
    assert code == 0 and summary is not None, err[-2000:]
    assert leftovers(tag) == [], "a child process outlived the launcher"
    return summary


@pytest.mark.parametrize("scenario", [("static", "20", "0"), ("moving", "10", "1"), ("moving", "10", "1", "plan_every=1", "plan_ahead=true"),
                                      ("moving", "20", "37001", "ring_turn=false")])
def test_lockstep_equals_inprocess(scenario):
    kind, m, seed, *params = scenario
    flags = ["--scenario", kind, "--obstacles", m, "--seed", seed] + [f for p in params for f in ("--param", p)]
    code, ref, err = hunt("sim", "--inprocess", "--json", *flags)
    assert code == 0, err
    got = run_swarm("--lockstep", *flags)
    for key in SAME:
        assert got[key] == ref[key], key
    assert got["clock"] == "lockstep" and got["deadline_misses"] == 0 and got["processes"] == 7
    assert got["mode_share"].get("plan", 0) > 0  # the reservation table really was used
    # the world ended it on the ring the agents fly, as the in-process loop did: turned (the default) or fixed
    criterion, suffix = ("fixed", "_fixed") if "ring_turn=false" in params else ("turned", "_turning")
    assert got["capture_criterion"] == criterion and got["captured"] and got["sim_time"] == got["capture_time"]
    assert got["capture_time"] == got["capture_time" + suffix]


@pytest.mark.slow
def test_sigkill_an_agent_the_others_close_the_ring():
    s = run_swarm("--obstacles", "10", "--seed", "0", "--inject", "kill:agent:2@3s")
    assert s["captured"] and s["collisions"] == 0
    assert [m["event"] for m in s["membership"] if m["agent"] == 2] == ["left"]
    assert set(s["agent_capture_times"]) == {"0", "1", "3", "4"}  # a ring of the four survivors
    assert s["injected"][0]["fault"] == "kill:agent:2@3s"


@pytest.mark.slow
def test_sigstop_an_agent_it_is_dropped_then_rejoins():
    s = run_swarm("--obstacles", "10", "--seed", "0", "--inject", "stop:agent:1@3s+2s")
    events = [(m["event"], m["time"]) for m in s["membership"] if m["agent"] == 1]
    assert [e for e, _ in events] == ["left", "back"]
    assert events[0][1] - 3.0 < 1.5  # noticed within about a second (the 1 s lease)
    assert s["captured"] and s["collisions"] == 0 and "1" in s["agent_capture_times"]


def _session(mode: str, endpoints_key: str, endpoint: str):
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5(endpoints_key, json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def client(endpoint: str):
    return _session("client", "connect/endpoints", endpoint)


def router(endpoint: str):
    return _session("router", "listen/endpoints", endpoint)


class Listener:
    """A client session on the launcher's router, collecting (world time, setpoint) as they come."""

    def __init__(self, endpoint: str, tag: str) -> None:
        self.endpoint, self.tag = endpoint, tag
        self.time = 0.0
        self.setpoints: list[tuple[float, float, dict]] = []  # (wall, world time, setpoint)
        self._lock = threading.Lock()
        for _ in range(200):  # the launcher's router may not be up yet
            try:
                self.session = client(endpoint)
                break
            except Exception:
                time.sleep(0.1)
        self.subs = [
            self.session.declare_subscriber(f"{tag}/world/state", self._world),
            self.session.declare_subscriber(f"{tag}/agent/*/setpoint", self._setpoint),
        ]

    def _world(self, sample) -> None:
        try:
            self.time = WorldState.unpack(sample.payload.to_bytes()).time
        except MessageError:
            pass  # a test's own garbage

    def _setpoint(self, sample) -> None:
        try:
            sp = msgpack.unpackb(sample.payload.to_bytes())
        except Exception:
            return
        with self._lock:
            self.setpoints.append((time.monotonic(), self.time, sp))

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        self.session.close()


def start_swarm(tmp_path, *args: str):
    """`hunt sim` on a router of its own at a known socket, and a Listener on it: (tag, endpoint, process, listener).
    Its stderr goes to a file (`proc.stderr_path`): a pipe nobody reads until the end fills up and blocks the
    children's writes."""
    tag = prefix()
    endpoint = f"unixsock-stream/{tmp_path}/router.sock"
    err = open(tmp_path / "swarm.err", "w")
    proc = subprocess.Popen(HUNT + ["sim", "--json", "--prefix", tag, "--listen", endpoint, *args],
                            stdout=subprocess.PIPE, stderr=err, text=True, cwd=ROOT)
    err.close()
    proc.stderr_path = tmp_path / "swarm.err"
    while not os.path.exists(f"{tmp_path}/router.sock") and proc.poll() is None:
        time.sleep(0.05)
    return tag, endpoint, proc, Listener(endpoint, tag)


def swarm_with_listener(tmp_path, *args: str) -> tuple[int, dict | None, Listener]:
    tag, endpoint, proc, listener = start_swarm(tmp_path, *args)
    try:
        out, err = proc.communicate(timeout=240)
    finally:
        listener.close()
    lines = [l for l in out.splitlines() if l.startswith("{")]
    assert leftovers(tag) == []
    return proc.returncode, (json.loads(lines[-1]) if lines else None), listener


@pytest.mark.slow
def test_without_a_coordinator_agents_stop_planning_and_resume_when_it_is_back(tmp_path):
    # 2 s before the kill: on a busy machine the first second's rounds can all run past setpoint_wait, and a
    # planner with no plan held yet flies (and names) the encirclement
    code, s, heard = swarm_with_listener(tmp_path, "--obstacles", "30", "--seed", "1",
                                         "--inject", "kill:coordinator@2s", "--inject", "start:coordinator@4s")
    assert code == 0 and s["captured"] and s["collisions"] == 0
    modes = [(t, sp["mode"]) for _, t, sp in heard.setpoints]
    assert any(m == "plan" for t, m in modes if t < 2.0)
    assert not any(m == "plan" for t, m in modes if 2.3 < t < 4.0)  # no table: no planning
    assert any(m == "plan" for t, m in modes if t > 4.5)  # planning again


@pytest.mark.slow
def test_when_the_world_dies_every_agent_hovers_within_half_a_second(tmp_path):
    code, s, heard = swarm_with_listener(tmp_path, "--obstacles", "10", "--seed", "0", "--inject", "kill:world@3s")
    assert code == 1 and s is None  # no world, no summary
    last_state = max(w for w, t, _ in heard.setpoints if t < 3.05 and _["mode"] != "hover") if heard.setpoints else 0
    after = [(w, sp) for w, t, sp in heard.setpoints if w > last_state + 0.05]
    assert after, "no setpoints after the world died"
    for agent in range(5):
        mine = [(w, sp) for w, sp in after if sp["id"] == agent]
        assert mine, f"agent {agent} went silent instead of hovering"
        first = mine[0]
        assert first[0] - last_state < 0.5 + 0.2
        assert all(sp["mode"] == "hover" and sp["roll"] == 0 and sp["pitch"] == 0 for _, sp in mine)


@pytest.mark.slow
def test_a_new_agent_joins_the_ring():
    s = run_swarm("--obstacles", "10", "--seed", "0", "--inject", "start:agent:5@2s")
    joined = [m for m in s["membership"] if m["event"] == "joined"]
    assert [m["agent"] for m in joined] == [5]
    assert s["captured"] and s["collisions"] == 0 and set(s["agent_capture_times"]) == {"0", "1", "2", "3", "4", "5"}


def test_garbled_and_foreign_messages_are_dropped_and_counted(tmp_path):
    tag = prefix()
    endpoint = f"unixsock-stream/{tmp_path}/router.sock"
    flags = ["--obstacles", "10", "--seed", "0"]
    proc = subprocess.Popen(HUNT + ["sim", "--json", "--lockstep", "--prefix", tag, "--listen", endpoint, *flags],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    while not os.path.exists(f"{tmp_path}/router.sock"):
        time.sleep(0.05)
    listener = Listener(endpoint, tag)
    s = listener.session
    while listener.time == 0.0 and proc.poll() is None:
        time.sleep(0.02)
    for key in ("world/state", "agent/0/setpoint", "agent/1/claim", "agent/x/setpoint"):
        s.put(f"{tag}/{key}", b"\x93garbage")
    s.put(f"{tag}/agent/3/setpoint", msgpack.packb({"schema": "someone.else/9", "id": 3}))
    replies = list(s.get(f"{tag}/coordinator/turn/0", payload=b"not msgpack", timeout=2.0))
    listener.close()
    out, err = proc.communicate(timeout=240)
    summary = json.loads(out.strip().splitlines()[-1])
    assert proc.returncode == 0 and summary["captured"]
    assert summary["dropped_messages"] == 3  # the world's: two setpoint keys with garbage and the foreign one
    drops = summary["drops"]
    assert drops["world"] == {"agent/*/setpoint": 3}
    assert drops["coordinator"] == {"world/state": 1, "agent/*/claim": 1, "coordinator/turn/*": 1}
    assert all(drops[f"agent {i}"] == {"world/state": 1} for i in range(5))
    assert replies and replies[0].err is not None  # the coordinator answered the garbage query with an error
    assert "Traceback" not in err
    code, ref, _ = hunt("sim", "--inprocess", "--json", *flags)
    assert {k: summary[k] for k in SAME} == {k: ref[k] for k in SAME}  # nothing leaked into the hunt


def test_bad_fault_schedule_is_one_error_line():
    for bad, says in (("explode:agent:1@3s", "action must be one of"), ("kill:agent@3s", "needs an id"),
                      ("stop:agent:1@3s", "needs a duration"), ("soon", "ACTION:ROLE")):
        code, summary, err = hunt("sim", "--inject", bad)
        assert code == 2 and summary is None
        assert err.strip().count("\n") == 0 and says in err, err


@pytest.mark.slow
def test_ctrl_c_stops_every_process_and_reports_the_episode_so_far(tmp_path):
    import signal

    tag = prefix()
    endpoint = f"unixsock-stream/{tmp_path}/router.sock"
    proc = subprocess.Popen(HUNT + ["sim", "--json", "--prefix", tag, "--listen", endpoint, "--obstacles", "10"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    while not os.path.exists(f"{tmp_path}/router.sock"):
        time.sleep(0.05)
    listener = Listener(endpoint, tag)
    while listener.time < 1.0 and proc.poll() is None:
        time.sleep(0.05)
    listener.close()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 130
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["interrupted"] and 1.0 <= summary["sim_time"] < 20
    assert leftovers(tag) == [] and "Traceback" not in err


@pytest.mark.slow
def test_a_launcher_killed_with_sigkill_leaves_no_child_behind(tmp_path):
    """`hunt sim` killed with no chance to stop its children (SIGKILL, the OOM killer, a test runner's kill):
    they notice it is gone and stop as on SIGTERM. Before, the coordinator and the agents ran on for ever."""
    import signal

    tag, _, proc, listener = start_swarm(tmp_path, "--obstacles", "10", "--hold", "60")
    own_tmp: list[str] = []
    try:
        while listener.time < 1.0 and proc.poll() is None:
            time.sleep(0.05)
        children = [p for p in leftovers(tag) if p != proc.pid]
        assert len(children) == 7, children  # coordinator, 5 agents, world
        own_tmp = [os.path.dirname(os.fsdecode(a)) for p in children
                   for a in pathlib.Path(f"/proc/{p}/cmdline").read_bytes().split(b"\0") if a.endswith(b"scenario.toml")]
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
        deadline = time.monotonic() + 15
        while leftovers(tag) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert leftovers(tag) == [] and own_tmp
    finally:
        listener.close()
        for pid in leftovers(tag):  # a failing run still leaves nothing
            os.kill(pid, signal.SIGKILL)
        for folder in own_tmp:  # what the killed launcher had no chance to remove
            shutil.rmtree(folder, ignore_errors=True)
    err = proc.stderr_path.read_text()
    assert "Traceback" not in err and "is gone: stopping" in err, err[-2000:]


@pytest.mark.slow
def test_two_swarms_share_one_router_under_two_prefixes(tmp_path):
    ep = f"unixsock-stream/{tmp_path}/shared.sock"
    r = router(ep)
    try:
        tags = [prefix(), prefix()]
        runs = [("--obstacles", "10", "--seed", "0"), ("--obstacles", "20", "--seed", "1", "--agents", "4")]
        procs = [subprocess.Popen(HUNT + ["sim", "--lockstep", "--json", "--prefix", t, "--connect", ep, *flags],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
                 for t, flags in zip(tags, runs)]
        outs = [p.communicate(timeout=240) for p in procs]
    finally:
        r.close()
    for (out, err), flags, tag, p in zip(outs, runs, tags, procs):
        assert p.returncode == 0, err[-1500:]
        got = json.loads(out.strip().splitlines()[-1])
        code, ref, _ = hunt("sim", "--inprocess", "--json", *flags)
        assert all(got[k] == ref[k] for k in SAME), "one swarm heard the other"
        assert got["dropped_messages"] == 0 and leftovers(tag) == []


def test_a_lockstep_agent_waiting_for_a_coordinator_stops_at_once_on_sigterm(tmp_path):
    """CI once saw `hunt agent --lockstep` outlive SIGTERM by 20 s: it waited up to 30 s for a coordinator before
    announcing itself, deaf to the signal."""
    endpoint = f"unixsock-stream/{tmp_path}/router.sock"
    r = router(endpoint)
    try:
        tag = prefix()
        p = subprocess.Popen(HUNT + ["agent", "--id", "0", "--lockstep", "--prefix", tag, "--mode", "client", "--connect", endpoint,
                                     "--no-multicast-scouting"], cwd=ROOT, stderr=subprocess.PIPE, text=True)
        time.sleep(5.0)  # past its warm-up: waiting for a coordinator that never comes
        assert p.poll() is None
        stopped = time.monotonic()
        p.terminate()
        _, err = p.communicate(timeout=30)
        assert time.monotonic() - stopped < 3.0 and "Traceback" not in err, err
    finally:
        r.close()
