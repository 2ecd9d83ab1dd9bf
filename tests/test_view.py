"""The live view: the reference Foxglove WebSocket client (@foxglove/ws-protocol, node) against `hunt sim
--foxglove`; a viewer that comes and goes mid-hunt changes nothing; the shipped layout names real topics."""

from __future__ import annotations

import json
import pathlib
import socket
import subprocess
import time

from tests.test_distributed import HUNT, ROOT, SAME, hunt, leftovers, prefix
from tools import recording
from tools.scene import AGENTS_TOPIC, RESERVATIONS_TOPIC, SCENE_TOPIC

LAYOUT = ROOT / "docs" / "foxglove-layout.json"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def client(node_tools: pathlib.Path, port: int, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(["node", "ws_client.js", str(port), *extra], cwd=node_tools, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def connect(node_tools, port: int, *extra: str, within: float = 60.0) -> subprocess.Popen:
    """A client, retried until the server is up (the launcher starts the viewer first)."""
    deadline = time.monotonic() + within
    while True:
        c = client(node_tools, port, *extra)
        try:
            c.wait(1.0)
        except subprocess.TimeoutExpired:
            return c  # connected
        if c.returncode != 3 or time.monotonic() > deadline:
            return c
        c.communicate()
        time.sleep(0.2)


def lines(out: str) -> list[dict]:
    return [json.loads(line) for line in out.splitlines() if line.startswith("{")]


def layout_topics() -> set[str]:
    """Every topic a panel of the layout reads (message paths start with the topic)."""
    found = set()
    for value in json.loads(LAYOUT.read_text())["configById"].values():
        for p in value.get("paths", []):
            found.add(p["value"].split(".")[0])
        if "topicPath" in value:
            found.add(value["topicPath"].split(".")[0])
        found |= set(value.get("topics", {}))
    return found


def test_reference_client_sees_every_channel_and_a_scene_per_world_state(node_tools):
    tag, port = prefix(), free_port()
    sim = subprocess.Popen(HUNT + ["sim", "--json", "--prefix", tag, "--obstacles", "10", "--seed", "1", "--foxglove", f"127.0.0.1:{port}"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    c = connect(node_tools, port, "--timeout", "180")
    out, err = c.communicate(timeout=200)
    sim_out, sim_err = sim.communicate(timeout=200)
    assert c.returncode == 0, err
    assert sim.returncode == 0, sim_err[-2000:]
    assert f"ws://127.0.0.1:{port}" in sim_err and leftovers(tag) == []
    got = lines(out)
    adv = {a["advertise"]["topic"]: a["advertise"] for a in got if "advertise" in a}
    scene = adv[SCENE_TOPIC]
    assert (scene["encoding"], scene["schemaName"], scene["schemaEncoding"]) == ("protobuf", "foxglove.SceneUpdate", "protobuf")
    assert scene["schemaLength"] > 1000  # the FileDescriptorSet, base64
    keys = [f"{tag}/world/state", f"{tag}/world/summary", f"{tag}/alive"] + [
        f"{tag}/agent/{a}/{k}" for a in range(5) for k in ("setpoint", "claim", "status")]
    for key in keys + [AGENTS_TOPIC, RESERVATIONS_TOPIC]:
        a = adv[key]
        want = recording.ALIVE_SCHEMA if key.endswith("/alive") else recording.expected_schema(key) or a["schemaName"]
        assert (a["encoding"], a["schemaEncoding"], a["schemaName"]) == ("json", "jsonschema", want), key
        assert a["schemaLength"] > 50, key
    msgs = [m for m in got if "m" in m]
    states = [m for m in msgs if m["m"] == f"{tag}/world/state"]
    scenes = {m["t"] for m in msgs if m["m"] == SCENE_TOPIC}
    summary = json.loads(sim_out.strip().splitlines()[-1])
    assert len(states) >= 0.9 * summary["sim_time"] / 0.1  # it saw (nearly) the whole hunt
    first_scene = min(int(t) for t in scenes)
    assert all(s["t"] in scenes for s in states if int(s["t"]) > first_scene)  # a scene with every world state
    seen = {m["m"] for m in msgs}
    assert set(keys) - {f"{tag}/alive"} <= seen | {f"{tag}/agent/{a}/claim" for a in range(5)}
    # the shipped layout reads topics this server has (its swarm keys under the default prefix `hunt`)
    for topic in layout_topics():
        assert topic.replace("hunt/", f"{tag}/", 1) in adv, topic


def test_a_viewer_coming_and_going_mid_hunt_changes_nothing(node_tools):
    # 5 s held after the capture: the second viewer starts after the first has left, and on a fast machine
    # the lockstep hunt alone (87 ticks) could end before it has seen 20 ticks
    flags = ["--obstacles", "10", "--seed", "0", "--hold", "5"]
    code, ref, err = hunt("sim", "--inprocess", "--json", *flags)
    assert code == 0, err
    tag, port = prefix(), free_port()
    sim = subprocess.Popen(HUNT + ["sim", "--json", "--verbose", "--lockstep", "--prefix", tag, *flags, "--foxglove", f"127.0.0.1:{port}"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    first = connect(node_tools, port, "--close-after", "20", "--timeout", "120")  # connects at the start, leaves at tick ~20
    out1, _ = first.communicate(timeout=150)
    second = client(node_tools, port, "--close-after", "20", "--timeout", "120")  # comes mid-hunt, leaves mid-hunt
    out2, err2 = second.communicate(timeout=150)
    sim_out, sim_err = sim.communicate(timeout=300)
    assert sim.returncode == 0, sim_err[-2000:]
    got = json.loads(sim_out.strip().splitlines()[-1])
    for key in SAME:  # on a difference, the swarm's log says what happened (a peer refused, an agent left...)
        assert got[key] == ref[key], (key, sim_err[-4000:])
    ticks = [[m["tick"] for m in lines(o) if m.get("m") == f"{tag}/world/state"] for o in (out1, out2)]
    assert len(ticks[0]) == 20 and len(ticks[1]) == 20, err2
    assert ticks[1][0] > ticks[0][-1] and ticks[1][-1] < round(got["sim_time"] / 0.1) - 1  # really mid-hunt
    assert leftovers(tag) == []


def test_a_busy_or_bad_address_is_one_line_before_anything_starts():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        busy = f"127.0.0.1:{s.getsockname()[1]}"
        tag = prefix()
        for cmd in (["sim", "--prefix", tag, "--foxglove", busy], ["view", "--prefix", tag, "--foxglove", busy],
                    ["sim", "--prefix", tag, "--foxglove", "localhost"], ["view", "--foxglove", "127.0.0.1:99999"]):
            p = subprocess.run(HUNT + cmd, capture_output=True, text=True, timeout=60, cwd=ROOT)
            assert p.returncode == 2 and p.stderr.count("\n") == 1 and "--foxglove" in p.stderr, (cmd, p.stderr)
            assert "Traceback" not in p.stderr
    assert leftovers(tag) == []


def test_the_layout_is_well_formed():
    doc = json.loads(LAYOUT.read_text())
    assert set(doc) >= {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"}

    def panels(node):
        return [node] if isinstance(node, str) else panels(node["first"]) + panels(node["second"])

    ids = panels(doc["layout"])
    assert sorted(ids) == sorted(doc["configById"]) and len(set(ids)) == len(ids)
    kinds = {i.split("!")[0] for i in ids}
    assert {"3D", "Plot", "StateTransitions"} <= kinds
    topics = layout_topics()
    assert {SCENE_TOPIC, AGENTS_TOPIC} <= topics
    fields = json.dumps(doc["configById"])
    for field in ("radial", "angular", "latency_ms", "mode"):
        assert f"}}.{field}" in fields, field
