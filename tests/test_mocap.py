"""Motion capture as the world, end to end with libmotioncapture's mock backend: mocap world -> agents -> setpoints."""

from __future__ import annotations

import subprocess
import time

import msgpack
import pytest

from tests.test_distributed import HUNT, ROOT, leftovers, prefix
from tests.test_distributed import client, router
from world import robots as rb
from world.mocap import Tracker, mock_bodies

CONFIG = "examples/robots.toml"


def swarm(tmp_path, tag, world_extra=(), seconds=4.0):
    ep = f"unixsock-stream/{tmp_path}/r.sock"
    r = router(ep)
    flags = ["--mode", "client", "--connect", ep, "--no-multicast-scouting", "--prefix", tag]
    procs = [subprocess.Popen(HUNT + ["coordinator", *flags], cwd=ROOT, stderr=subprocess.PIPE, text=True)]
    procs += [subprocess.Popen(HUNT + ["agent", "--id", str(i), *flags], cwd=ROOT, stderr=subprocess.PIPE, text=True) for i in range(3)]
    procs.append(subprocess.Popen(HUNT + ["world", "--source", "mocap", "--mocap-type", "mock", "--robots", CONFIG, "--time-limit", "30",
                                          *world_extra, *flags], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    s = client(ep)
    got = {"state": [], "setpoint": [], "poses": []}
    subs = [s.declare_subscriber(f"{tag}/world/state", lambda m: got["state"].append(msgpack.unpackb(m.payload.to_bytes()))),
            s.declare_subscriber(f"{tag}/agent/*/setpoint", lambda m: got["setpoint"].append(msgpack.unpackb(m.payload.to_bytes()))),
            s.declare_subscriber(f"{tag}/world/poses", lambda m: got["poses"].append(msgpack.unpackb(m.payload.to_bytes())))]
    deadline = time.monotonic() + 60
    while len(got["state"]) < seconds * 10 and time.monotonic() < deadline and procs[-1].poll() is None:
        time.sleep(0.1)
    for p in procs:
        p.terminate()
    errs = [p.communicate(timeout=20)[1] for p in procs]
    for x in subs:
        x.undeclare()
    s.close()
    r.close()
    assert leftovers(tag) == []
    return got, errs


@pytest.mark.slow
def test_mock_mocap_world_drives_the_agents(tmp_path):
    got, errs = swarm(tmp_path, prefix())
    states = got["state"]
    assert len(states) >= 40 and not any(w["stale"] for w in states)
    assert states[-1]["agents"]["id"] == [0, 1, 2]
    assert states[-1]["agents"]["state"][0][0:2] == [0.5, 0.5]  # cf1 where the mock puts it
    assert len(states[-1]["obstacles"]["radius"]) == 2
    late = [sp for sp in got["setpoint"] if sp["tick"] >= 10]
    assert {sp["id"] for sp in late} == {0, 1, 2}
    assert all(sp["mode"] != "hover" for sp in late) and any(abs(sp["roll"]) + abs(sp["pitch"]) > 1 for sp in late)
    assert got["poses"] and got["poses"][-1]["bodies"]["cf3_markers"][0:3] == [2.0, 3.5, 1.0]
    assert all("Traceback" not in e for e in errs)


@pytest.mark.slow
def test_a_missing_body_makes_the_world_stale_and_the_agents_hover(tmp_path):
    bodies = mock_bodies(rb.load(CONFIG)).split(";")
    without_cf2 = ";".join(b for b in bodies if not b.startswith("cf2("))
    got, errs = swarm(tmp_path, prefix(), ["--mocap-option", f"rigid_bodies={without_cf2}"], seconds=2.0)
    assert got["state"] and all(w["stale"] for w in got["state"])
    assert got["setpoint"] and all(sp["mode"] == "hover" and sp["roll"] == sp["pitch"] == 0 for sp in got["setpoint"])
    world_err = errs[-1]
    assert "'cf2' missing" in world_err and "Traceback" not in world_err


def test_tracker_estimates_velocity_and_acceleration():
    tr = Tracker()
    for k in range(200):  # x = 0.5 t^2: v = t, a = 1
        t = k * 0.01
        tr.update([0.5 * t * t, 2.0 * t, 1.0], (0, 0, 0, 1), t)
    assert tr.v[0] == pytest.approx(1.99, abs=0.05) and tr.v[1] == pytest.approx(2.0, abs=1e-6)
    assert tr.a[0] == pytest.approx(1.0, abs=0.1) and abs(tr.a[1]) < 1e-6


def test_unknown_mocap_type_and_unreachable_host_are_one_line():
    p = subprocess.run(HUNT + ["world", "--source", "mocap", "--mocap-type", "vicon", "--mocap-host", "127.0.0.1",
                               "--mocap-timeout", "2", "--robots", CONFIG, "--check"], capture_output=True, text=True, cwd=ROOT, timeout=30)
    assert p.returncode == 2 and "no answer from the vicon motion capture at 127.0.0.1" in p.stdout + p.stderr
    p = subprocess.run(HUNT + ["world", "--source", "mocap", "--robots", CONFIG], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2 and "needs --robots" in p.stderr
