"""The full flight rehearsal (`hunt sim --rehearsal`), real processes: hunt router, hunt coordinator, the agents,
hunt radio and hunt world --source mocap, unchanged, against simulated Crazyflies (hunt crazyflies) that take
the CRTP packets cflib builds and fly them with the firmware model. Each test is a goal of docs/deploy.md."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import threading
import time

import msgpack
import numpy as np
import pytest

from tests.test_distributed import HUNT, ROOT, client, leftovers, prefix

SMALL = ("--agents", "3", "--obstacles", "5", "--seed", "0")


def rehearse(tmp_path, *flags: str, timeout: float = 240) -> tuple[dict, list[dict], int]:
    tag = prefix()
    trace = tmp_path / "trace.csv"
    p = subprocess.run(HUNT + ["sim", "--rehearsal", "--json", "--prefix", tag, "--trace", str(trace), *flags],
                       capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    lines = [l for l in p.stdout.splitlines() if l.startswith("{")]
    assert lines, p.stderr[-3000:]
    assert leftovers(tag) == [] and leftovers(str(tmp_path)) == [], "a process outlived the rehearsal"
    assert "Traceback" not in p.stderr, p.stderr[-3000:]
    return json.loads(lines[-1]), list(csv.DictReader(open(trace))), p.returncode


def flights(result: dict) -> dict:
    return {f["name"]: f for f in result["flights"]}


def motion(trace: list[dict], name: str) -> list[tuple[float, float, float]]:
    """(time, horizontal speed, height) of one drone."""
    return [(float(r["time"]), math.hypot(float(r["vx"]), float(r["vy"])), float(r["z"])) for r in trace if r["name"] == name]


def still_from(trace, name: str, after: float, speed: float = 0.1) -> float:
    """When the drone got below `speed` after `after` and stayed below."""
    m = [(t, v) for t, v, _ in motion(trace, name) if t >= after]
    return next(t for t, _ in m if all(v2 < speed for t2, v2 in m if t2 >= t))


def all_down_unlocked(result: dict) -> bool:
    return all(f["end"] == "landed" and not f["locked"] and f["took_off"] for f in result["flights"])


@pytest.mark.slow
def test_a_rehearsal_hunt_captures_and_every_drone_lands_also_turned_30_deg_occluded_1_s_and_fed_hostile_setpoints(tmp_path):
    # --hold: the hunt can capture (8.5 s in-process) before cf2's occlusion is over, and the hold seen is then the end's
    result, trace, code = rehearse(tmp_path, *SMALL, "--hold", "3", "--heading", "cf1=30", "--inject", "occlude:cf2@8s+1s",
                                   "--inject", "bad:agent:0@7s")
    assert code == 0 and result["captured"] and result["collisions"] == 0 and result["ended_by"] == "world"
    fl = flights(result)
    assert all_down_unlocked(result) and all(f["collisions"] == 0 for f in fl.values())
    assert max(f["max_tilt"] for f in fl.values()) <= 15.0 + 1e-6  # nothing beyond the attitude limit reached a drone
    for f in fl.values():  # the set-up the bridge did, in the order it must
        assert f["setup"] == {"estimator": 2, "controller": 1, "hover_tilt": [15.0, 15.0], "ext_pos_std": 0.001, "ext_quat_std": 0.05,
                              "kalman_resets": 1}
        seen = [w for _, w in f["events"]]
        assert seen.index("extposes start") < seen.index("param kalman.resetEstimation=1") < seen.index("armed") < seen.index("flying")
        airborne = f["time"] - f["events"][seen.index("extposes start")][0]
        assert f["received"]["extpose"] / airborne > 60  # extposes at the capture rate (100 Hz), not the 10 Hz ticks
    radio = result["radio"]["radio"]
    # hostile setpoints on agent 0's key for 2 s: every one refused and counted, its drone never starved or dropped
    assert result["hostile_setpoints"] >= 30 and radio["cf0"]["refused"] >= result["hostile_setpoints"] - 2
    assert not any("levelled" in w for _, w in fl["cf0"]["events"]) and "lost" not in [e[1] for e in radio["cf0"]["events"]]
    # cf2 unseen for 1 s: it held, then flew on (no landing before the end)
    states = [e[1:] for e in radio["cf2"]["events"]]
    held = next(i for i, (s, why) in enumerate(states) if s == "holding" and "no pose of cf2" in why)
    assert states[held + 1][0] == "flying" and [s for s, _ in states].count("landing") == 1


@pytest.mark.slow
def test_a_drone_standing_30_deg_off_flies_its_agents_world_frame_command(tmp_path):
    """What the drone's true heading makes of each z-distance setpoint it flies (the trace's ux, uy) against
    the agent's own world-frame command (its setpoints, heard on the network): the same direction, not 30 deg off."""
    from agent.dynamics import setpoint_to_acceleration
    from tests.test_distributed import swarm_with_listener

    trace = tmp_path / "trace.csv"
    code, result, heard = swarm_with_listener(tmp_path, "--rehearsal", *SMALL, "--heading", "cf1=30", "--trace", str(trace))
    assert code == 0 and result["captured"] and result["collisions"] == 0 and all_down_unlocked(result)
    said = [(t, setpoint_to_acceleration(sp["roll"], sp["pitch"])) for _, t, sp in heard.setpoints if sp["id"] == 1]
    flown = [(float(r["time"]), np.array([float(r["ux"]), float(r["uy"])])) for r in csv.DictReader(open(trace))
             if r["name"] == "cf1" and r["ux"] != "nan"]
    off = []
    for t, u in flown:
        if np.hypot(*u) > 0.5:  # a clear direction: the nearest of the agent's commands around then
            near = [v for s, v in said if abs(s - t) < 0.3 and np.hypot(*v) > 0.25]
            if near:
                off.append(min(abs(math.degrees(math.atan2(u[0] * v[1] - u[1] * v[0], u @ v))) for v in near))
    # enough clear samples to judge (the hunt is over in ~10 s, so ~30-50 of them)
    assert len(off) > 20 and np.median(off) < 2.0 and np.percentile(off, 90) < 10.0, (len(off), np.median(off))
    assert abs(float(next(r for r in csv.DictReader(open(trace)) if r["name"] == "cf1")["yaw_deg"]) - 30.0) < 1e-6


@pytest.mark.slow
def test_the_world_killed_every_drone_is_still_within_1_5_s_and_landed_within_6_s(tmp_path):
    result, trace, code = rehearse(tmp_path, *SMALL, "--inject", "kill:world@9s")
    assert code == 1 and result["ended_by"] == "world" and "captured" not in result  # no world, no summary
    kill = result["injected"][0]["time"]
    fl = flights(result)
    assert all_down_unlocked(result) and all(f["collisions"] == 0 for f in fl.values())
    for name, f in fl.items():
        assert max(v for t, v, _ in motion(trace, name) if kill - 1.0 < t < kill) > 0.5  # they were hunting
        after = [(round(t - kill, 2), round(v, 2)) for t, v, _ in motion(trace, name) if kill - 0.2 < t < kill + 3.0]
        why = f"{name}: holds {result['radio']['radio'][name]['holds']}, events {f['events'][-6:]}, speed after the kill {after}"
        assert still_from(trace, name, kill) - kill < 1.5, why
        assert f["time"] - kill < 6.0, why


@pytest.mark.slow
def test_an_agent_killed_its_drone_stops_in_place_and_lands_and_the_others_recapture(tmp_path):
    result, trace, code = rehearse(tmp_path, *SMALL, "--inject", "kill:agent:1@8s")
    assert code == 0 and result["captured"] and result["collisions"] == 0
    assert set(result["agent_capture_times"]) == {"0", "2"}  # the ring of the two left
    fl = flights(result)
    assert all_down_unlocked(result) and all(f["collisions"] == 0 for f in fl.values())
    kill = result["injected"][0]["time"]
    at_kill = next((float(r["x"]), float(r["y"])) for r in trace if r["name"] == "cf1" and float(r["time"]) >= kill)
    assert still_from(trace, "cf1", kill) - kill < 1.5 and math.dist(at_kill, fl["cf1"]["position"]) < 1.0  # stopped in place
    events = [e[1:] for e in result["radio"]["radio"]["cf1"]["events"]]
    assert ["holding", "agent 1 is gone"] in events and ["landing", "no setpoint from agent 1 for 3.3 s"] in events
    assert fl["cf1"]["time"] - kill < 7.0 and fl["cf1"]["time"] < fl["cf0"]["time"]


@pytest.mark.slow
def test_a_body_lost_for_4_s_its_drone_lands_and_the_others_hunt_on(tmp_path):
    result, trace, code = rehearse(tmp_path, *SMALL, "--inject", "occlude:cf2@8s+4s")
    assert code == 0 and result["captured"] and set(result["agent_capture_times"]) == {"0", "1"}
    fl = flights(result)
    assert all_down_unlocked(result) and all(f["collisions"] == 0 for f in fl.values()) and result["collisions"] == 0
    events = [e[1:] for e in result["radio"]["radio"]["cf2"]["events"]]
    assert ["landing", "no pose of cf2 for 2.0 s"] in events and 8.0 + 2.0 < fl["cf2"]["time"] < 8.0 + 6.0
    assert {"agent": 2, "event": "down"} in [{k: m[k] for k in ("agent", "event")} for m in result["membership"]]


@pytest.mark.slow
def test_the_bridge_killed_the_firmware_levels_then_drops_every_drone_after_2_s(tmp_path):
    result, trace, code = rehearse(tmp_path, "--agents", "2", "--obstacles", "0", "--seed", "0", "--inject", "kill:radio@7s")
    assert result["ended_by"] == "radio" and result["radio"] is None
    kill = result["injected"][0]["time"]
    for f in result["flights"]:
        assert f["end"] == "fall" and f["locked"] and 1.8 < f["time"] - kill < 2.3
        assert any(w.startswith("levelled") and 0.4 < t - kill < 0.7 for t, w in f["events"])


@pytest.mark.slow
def test_started_before_the_world_the_drones_wait_then_fly_and_hunt_stop_from_another_process_lands_them(tmp_path):
    tag = prefix()
    endpoint = f"unixsock-stream/{tmp_path}/router.sock"
    proc = subprocess.Popen(HUNT + ["sim", "--rehearsal", "--json", "--prefix", tag, "--listen", endpoint, *SMALL, "--hold", "60"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    heard, lock = [], threading.Lock()
    try:
        while not os.path.exists(f"{tmp_path}/router.sock") and proc.poll() is None:
            time.sleep(0.05)
        s = None
        for _ in range(100):
            try:
                s = client(endpoint)
                break
            except Exception:
                time.sleep(0.1)

        def on(kind):
            def cb(sample):
                d = msgpack.unpackb(sample.payload.to_bytes())
                with lock:
                    heard.append((time.monotonic(), kind, d))
            return cb

        subs = [s.declare_subscriber(f"{tag}/radio/status", on("radio")), s.declare_subscriber(f"{tag}/world/state", on("world"))]
        deadline = time.monotonic() + 120
        flying_since = None
        while time.monotonic() < deadline and proc.poll() is None:
            with lock:
                last = next((d for _, k, d in reversed(heard) if k == "radio"), None)
            if last and all(x["state"] == "flying" for x in last["drones"]):
                flying_since = flying_since or time.monotonic()
                if time.monotonic() - flying_since > 2.0:
                    break
            time.sleep(0.1)
        with lock:
            stop_at = next(d["time"] for _, k, d in reversed(heard) if k == "world")
        p = subprocess.run(HUNT + ["stop", "--mode", "client", "--connect", endpoint, "--no-multicast-scouting", "--prefix", tag],
                           capture_output=True, text=True, timeout=30, cwd=ROOT)
        out, err = proc.communicate(timeout=120)
        for x in subs:
            x.undeclare()
        s.close()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert p.returncode == 0 and "landing: cf0, cf1, cf2" in p.stdout, p.stderr
    result = json.loads([l for l in out.splitlines() if l.startswith("{")][-1])
    assert result["ended_by"] == "radio" and all_down_unlocked(result)
    assert all(f["time"] - stop_at < 6.0 for f in result["flights"]) and result["collisions"] == 0
    # every drone waited on the ground at first, and none armed before world states and poses flowed. Whether
    # the bridge's first word comes before the world's first state is a race of start times (the radio's links
    # against the agents' ~1.3 s start), not a property of the bridge: a fresh clone's test run lost it
    first_world = next(t for t, k, _ in heard if k == "world")
    first_radio = next((d for _, k, d in heard if k == "radio"), None)
    assert first_radio is not None and all(x["state"] == "waiting" for x in first_radio["drones"])
    armed = next(t for t, k, d in heard if k == "radio" and any(x["state"] == "arming" for x in d["drones"]))
    assert armed - first_world > 1.0  # after the poses streamed and the Kalman filter was reset
    assert leftovers(tag) == [] and "Traceback" not in err


def test_the_faults_of_a_real_flight_need_the_rehearsal():
    for flags, says in ((["--inject", "kill:radio@3s"], "needs --rehearsal"), (["--inject", "occlude:cf1@3s+1s"], "needs --rehearsal"),
                        (["--inject", "bad:agent:1@3s"], "needs --rehearsal"), (["--rehearsal", "--lockstep"], "drop --lockstep"),
                        (["--inprocess", "--rehearsal"], "distributed runtime"), (["--heading", "cf1=30"], "for --rehearsal")):
        p = subprocess.run(HUNT + ["sim", *flags], capture_output=True, text=True, cwd=ROOT, timeout=60)
        assert p.returncode == 2 and says in p.stderr and p.stderr.strip().count("\n") == 0, p.stderr


def test_hunt_stop_with_nobody_to_answer_is_one_clear_line(tmp_path):
    from tests.test_distributed import router

    ep = f"unixsock-stream/{tmp_path}/r.sock"
    r = router(ep)
    try:
        p = subprocess.run(HUNT + ["stop", "--mode", "client", "--connect", ep, "--no-multicast-scouting", "--timeout", "1"],
                           capture_output=True, text=True, cwd=ROOT, timeout=60)
    finally:
        r.close()
    assert p.returncode == 1 and "no radio bridge answered" in p.stderr and "Traceback" not in p.stderr
