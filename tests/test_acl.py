"""Who may command a drone: the configurations of `hunt acl` (passwords, access control, TLS) on a real router."""

from __future__ import annotations

import json
import subprocess
import time

import pytest
import zenoh

from agent.messages import Setpoint
from tests.test_distributed import HUNT, ROOT
from tools.acl import generate
from tools.radio import STOP_ACK_SCHEMA
from world.wire import pack


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def open_cfg(path: str, **extra):
    conf = zenoh.Config.from_file(path)
    for k, v in extra.items():
        conf.insert_json5(k, v)
    return zenoh.open(conf)


@pytest.mark.parametrize("tls", [False, True])
def test_only_the_swarms_agents_publish_setpoints_and_only_the_coordinator_answers(tmp_path, tls):
    port = free_port()
    files = generate(str(tmp_path), 2, prefix="hunt", host="127.0.0.1", port=port, tls=tls)
    router = open_cfg(files[0])
    sessions = []  # closed whatever happens: a session left open hangs the test run at exit
    try:
        world = open_cfg(str(tmp_path / "world.json5"))
        heard = []
        sub = world.declare_subscriber("hunt/agent/*/setpoint", lambda s: heard.append(Setpoint.unpack(s.payload.to_bytes())))
        agent0 = open_cfg(str(tmp_path / "agent-0.json5"))
        agent1 = open_cfg(str(tmp_path / "agent-1.json5"))
        radio = open_cfg(str(tmp_path / "radio.json5"))
        coord = open_cfg(str(tmp_path / "coordinator.json5"))
        sessions = [radio, coord, agent1, agent0, world]
        q = coord.declare_queryable("hunt/coordinator/turn/*", lambda query: query.reply(query.key_expr, b"granted"))
        fake_coord = agent0.declare_queryable("hunt/coordinator/claim/*", lambda query: query.reply(query.key_expr, b"forged"))
        time.sleep(0.5)
        agent0.put("hunt/agent/0/setpoint", Setpoint(0, 1, 2.0, 3.0, 0.0, 1.0).pack())
        agent0.put("hunt/agent/1/setpoint", Setpoint(1, 1, 9.0, 9.0, 0.0, 1.0).pack())  # not its drone
        radio.put("hunt/agent/0/setpoint", Setpoint(0, 1, 15.0, 15.0, 0.0, 1.0).pack())  # listens only
        time.sleep(0.5)
        assert [(s.agent_id, s.roll) for s in heard] == [(0, 2.0)]
        bridges = []  # only the radio holds a drone (one bridge per drone); an agent cannot keep the bridge off it
        watch = world.liveliness().declare_subscriber("hunt/alive/radio/**", lambda s: bridges.append(str(s.key_expr)), history=True)
        held = [radio.liveliness().declare_token("hunt/alive/radio/0/1"), agent0.liveliness().declare_token("hunt/alive/radio/1/2")]
        time.sleep(0.5)
        assert bridges == ["hunt/alive/radio/0/1"]
        for t in held + [watch]:
            t.undeclare()
        answers = [r.ok.payload.to_bytes() for r in agent0.get("hunt/coordinator/turn/0", timeout=2.0) if r.ok]
        assert answers == [b"granted"]
        forged = [r for r in agent1.get("hunt/coordinator/claim/1", timeout=1.0) if r.ok]
        assert forged == []  # an agent cannot pose as the coordinator
        with pytest.raises(Exception):  # a stranger with a made-up password is not let in
            bad = json.loads((tmp_path / "agent-1.json5").read_text())
            bad["transport"]["auth"]["usrpwd"]["password"] = "guess"
            (tmp_path / "bad.json5").write_text(json.dumps(bad))
            open_cfg(str(tmp_path / "bad.json5"))
        for s in (sub, q, fake_coord):
            s.undeclare()
    finally:
        for s in sessions:
            s.close()
        router.close()


def test_agent_0s_credentials_are_refused_on_agent_3s_keys_puts_queries_and_tokens(tmp_path):
    """Identity (issue 13): agent I speaks only as I on every key; agent 3 itself gets through on each."""
    port = free_port()
    generate(str(tmp_path), 4, prefix="hunt", host="127.0.0.1", port=port)
    router = open_cfg(str(tmp_path / "router.json5"))
    sessions = []
    try:
        world, coord, agent0, agent3 = (open_cfg(str(tmp_path / f"{r}.json5")) for r in ("world", "coordinator", "agent-0", "agent-3"))
        sessions = [world, coord, agent0, agent3]
        heard, tokens = [], []
        subs = [world.declare_subscriber(f"hunt/agent/3/{k}", lambda s: heard.append((str(s.key_expr), s.payload.to_bytes())))
                for k in ("setpoint", "status", "hello")]
        subs.append(coord.declare_subscriber("hunt/agent/3/claim", lambda s: heard.append((str(s.key_expr), s.payload.to_bytes()))))
        subs += [coord.declare_queryable(f"hunt/coordinator/{k}/*", lambda q: (heard.append((str(q.key_expr), b"asked")),
                                                                                 q.reply(q.key_expr, b"ok"))) for k in ("turn", "claim")]
        subs.append(world.liveliness().declare_subscriber("hunt/alive/agent/**", lambda s: tokens.append(str(s.key_expr)), history=True))
        time.sleep(0.5)
        for who in (agent0, agent3):
            tag = b"from 0" if who is agent0 else b"from 3"
            for k in ("setpoint", "claim", "status", "hello"):
                who.put(f"hunt/agent/3/{k}", tag)
            for k in ("turn", "claim"):
                replies = [r for r in who.get(f"hunt/coordinator/{k}/3", payload=tag, timeout=1.0) if r.ok is not None]
                assert (len(replies) == 1) == (who is agent3), k
            subs.append(who.liveliness().declare_token(f"hunt/alive/agent/3/{1 if who is agent0 else 2}/{'0' * 16}"))
        time.sleep(0.5)
        assert sorted(k for k, v in heard if v == b"from 3") == sorted(
            ["hunt/agent/3/setpoint", "hunt/agent/3/claim", "hunt/agent/3/status", "hunt/agent/3/hello"])
        assert len([k for k, v in heard if v == b"asked"]) == 2  # agent 3's two queries; agent 0's never arrived
        assert not [k for k, v in heard if v == b"from 0"]
        assert tokens == [f"hunt/alive/agent/3/2/{'0' * 16}"]  # agent 0 cannot hold agent 3's token
        for s in subs:
            s.undeclare()
    finally:
        for s in sessions:
            s.close()
        router.close()


def test_only_the_pilot_can_stop_the_drones_and_only_the_radio_says_what_they_do(tmp_path):
    port = free_port()
    files = generate(str(tmp_path), 1, prefix="hunt", host="127.0.0.1", port=port)
    router = open_cfg(files[0])
    try:
        radio = open_cfg(str(tmp_path / "radio.json5"))
        asked = []
        q = radio.declare_queryable("hunt/radio/stop", lambda query: (asked.append(1), query.reply(query.key_expr, b"landing")))
        world = open_cfg(str(tmp_path / "world.json5"))
        heard = []
        sub = world.declare_subscriber("hunt/radio/status", lambda s: heard.append(s.payload.to_bytes()))
        pilot, agent0 = open_cfg(str(tmp_path / "pilot.json5")), open_cfg(str(tmp_path / "agent-0.json5"))
        time.sleep(0.5)
        assert [r for r in agent0.get("hunt/radio/stop", timeout=1.0) if r.ok] == []  # an agent cannot land the swarm
        assert [r for r in world.get("hunt/radio/stop", timeout=1.0) if r.ok] == []
        assert asked == []
        assert [r.ok.payload.to_bytes() for r in pilot.get("hunt/radio/stop", timeout=2.0) if r.ok] == [b"landing"]
        q.undeclare()  # now as a pilot and an agent type it: `hunt stop --config ...`, against the bridge's answer
        ack = pack({"schema": STOP_ACK_SCHEMA, "drones": ["cf1"], "host": "base"})
        q = radio.declare_queryable("hunt/radio/stop", lambda query: (asked.append(2), query.reply(query.key_expr, ack)))
        time.sleep(0.3)
        stop = [subprocess.run(HUNT + ["stop", "--config", str(tmp_path / f"{role}.json5"), "--timeout", "1.5"], capture_output=True,
                               text=True, cwd=ROOT, timeout=60) for role in ("agent-0", "pilot")]
        assert stop[0].returncode == 1 and "no radio bridge answered" in stop[0].stderr and "Traceback" not in stop[0].stderr
        assert stop[1].returncode == 0 and "landing: cf1 (hunt radio on base)" in stop[1].stdout, stop[1].stderr
        assert asked == [1, 2]
        agent0.put("hunt/radio/status", b"forged")
        radio.put("hunt/radio/status", b"real")
        time.sleep(0.5)
        assert heard == [b"real"]
        q.undeclare()
        sub.undeclare()
        for x in (agent0, pilot, world, radio):
            x.close()
    finally:
        router.close()


def test_acl_cli_writes_one_config_per_role(tmp_path):
    p = subprocess.run(HUNT + ["acl", "--agents", "3", "--out", str(tmp_path / "z")], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    names = sorted(f.name for f in (tmp_path / "z").iterdir())
    assert {"router.json5", "world.json5", "coordinator.json5", "agent-0.json5", "agent-2.json5", "radio.json5", "pilot.json5",
            "users.txt"} <= set(names)
    assert oct((tmp_path / "z" / "users.txt").stat().st_mode)[-3:] == "600"


@pytest.mark.slow
def test_a_whole_hunt_runs_through_the_access_controlled_router(tmp_path):
    port = free_port()
    generate(str(tmp_path), 2, prefix="hunt", port=port)
    cfg = lambda role: ["--config", str(tmp_path / f"{role}.json5")]
    procs = [subprocess.Popen(HUNT + ["router", *cfg("router")], cwd=ROOT, stdout=subprocess.DEVNULL)]
    time.sleep(1.0)
    procs.append(subprocess.Popen(HUNT + ["coordinator", "--lockstep", *cfg("coordinator")], cwd=ROOT))
    procs += [subprocess.Popen(HUNT + ["agent", "--id", str(i), "--lockstep", *cfg(f"agent-{i}")], cwd=ROOT) for i in range(2)]
    try:
        world = subprocess.run(HUNT + ["world", "--lockstep", "--agents", "2", "--obstacles", "5", "--seed", "3", "--wait-coordinator",
                                       *cfg("world")], cwd=ROOT, capture_output=True, text=True, timeout=240)
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(timeout=20)
    assert world.returncode == 0, world.stderr
    summary = json.loads(world.stdout.strip().splitlines()[-1])
    code, ref, _ = _inprocess("--agents", "2", "--obstacles", "5", "--seed", "3")
    assert summary["captured"] and summary["capture_time"] == ref["capture_time"] and summary["path_length"] == ref["path_length"]
    assert summary["capture_criterion"] == ref["capture_criterion"] == "turned"  # the world read it from the hellos


def _inprocess(*flags):
    p = subprocess.run(HUNT + ["sim", "--inprocess", "--json", *flags], capture_output=True, text=True, cwd=ROOT)
    return p.returncode, json.loads(p.stdout.strip().splitlines()[-1]), p.stderr
