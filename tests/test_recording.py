"""MCAP recordings: everything is in the file, Foxglove-readable, replayable, and survives a killed recorder."""

from __future__ import annotations

import json
import subprocess
import time

import jsonschema
import pytest

from tests.test_distributed import HUNT, ROOT, client, leftovers, prefix, router
from tools import recording
from world.messages import WorldState


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One lockstep episode recorded by `hunt sim --record`."""
    path = tmp_path_factory.mktemp("rec") / "hunt.mcap"
    tag = prefix()
    p = subprocess.run(HUNT + ["sim", "--lockstep", "--json", "--prefix", tag, "--obstacles", "10", "--seed", "0",
                               "--record", str(path)], capture_output=True, text=True, timeout=240, cwd=ROOT)
    assert p.returncode == 0, p.stderr[-2000:]
    assert leftovers(tag) == []
    return str(path), tag, json.loads(p.stdout.strip().splitlines()[-1])


def test_every_world_state_and_setpoint_is_in_the_file(recorded):
    path, tag, summary = recorded
    msgs = list(recording.read_messages(path))
    ticks = round(summary["sim_time"] / 0.1)  # states 0 .. ticks - 1 were published
    states = [m for m in msgs if m.topic == f"{tag}/world/state"]
    assert [m.message["tick"] for m in states] == list(range(ticks))
    for agent in range(5):
        sps = [m.message["tick"] for m in msgs if m.topic == f"{tag}/agent/{agent}/setpoint"]
        assert sps == list(range(ticks))
    assert len([m for m in msgs if m.topic == recording.SCENE_TOPIC]) == ticks
    assert [m.message["captured"] for m in msgs if m.topic == f"{tag}/world/summary"] == [True]
    meta = recording.read_metadata(path)
    assert "seed = 0" in meta["hunt"]["scenario"] and "--record" in meta["hunt"]["command"]
    assert int(meta["hunt.counts"]["received"]) > 0


def test_messages_validate_against_their_schemas(recorded):
    from mcap.reader import make_reader

    path, tag, _ = recorded
    with open(path, "rb") as f:
        reader = make_reader(f)
        seen = {}
        for schema, channel, message in reader.iter_messages():
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            seen.setdefault(schema.name, []).append((json.loads(schema.data), json.loads(message.data)))
    assert {"hunt.world_state/2", "hunt.setpoint/2", "hunt.claim/2", "hunt.agent_status/2", "hunt.hello/1", "hunt.round/1",
            "foxglove.SceneUpdate"} <= set(seen)
    for name, items in seen.items():
        for schema, message in items[:: max(1, len(items) // 20)]:
            jsonschema.validate(message, schema)
    bad = dict(seen["hunt.world_state/2"][0][1], tick="three")
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, seen["hunt.world_state/2"][0][0])


def test_the_coordinators_decisions_are_in_the_file_every_turn_and_grant_with_round_and_priorities(recorded):
    from coordinator.messages import RoundRecord

    path, tag, summary = recorded
    msgs = list(recording.read_messages(path))
    records = [RoundRecord.from_dict(m.message) for m in msgs if m.topic == f"{tag}/coordinator/round"]
    ticks = round(summary["sim_time"] / 0.1)
    assert [r.round for r in records] == list(range(ticks)) and all(r.complete for r in records)
    assert {r.episode for r in records} == {summary["episode"]}
    for r in records:
        assert sorted(d.agent_id for d in r.decisions if d.op == "done") == list(r.members) == list(range(5))
        assert sorted(p[1] for p in r.priorities) == list(range(5))
    planned = {(m.message["tick"], m.message["id"]) for m in msgs if m.topic.endswith("/status") and m.message["mode"] == "plan"}
    turns = {(r.round, d.agent_id) for r in records for d in r.decisions if d.op == "turn" and d.ok}
    assert planned and planned <= turns  # every plan came with a granted turn


def test_replay_republishes_equal_messages(recorded, tmp_path):
    path, tag, summary = recorded
    ep = f"unixsock-stream/{tmp_path}/r.sock"
    r = router(ep)
    got, tokens = [], []
    s = client(ep)
    sub = s.declare_subscriber(f"{tag}/world/state", lambda smp: got.append(smp.payload.to_bytes()))
    alive = s.liveliness().declare_subscriber(f"{tag}/alive/world/*", lambda smp: tokens.append(str(smp.key_expr)))
    p = subprocess.run(HUNT + ["replay", path, "--speed", "20", "--key", f"{tag}/world/**", "--mode", "client",
                               "--connect", ep, "--no-multicast-scouting", "--prefix", tag],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    time.sleep(0.3)
    sub.undeclare()
    alive.undeclare()
    s.close()
    r.close()
    assert p.returncode == 0, p.stderr
    assert f"{tag}/alive/world/{summary['episode']}" in tokens  # agents on the bench follow the replayed episode
    originals = [m.message for m in recording.read_messages(path) if m.topic == f"{tag}/world/state"]
    assert len(got) == len(originals)
    for data, original in zip(got, originals):
        assert WorldState.unpack(data) .to_dict() == WorldState.from_dict(original).to_dict()


def test_plot_draws_trajectories_and_errors(recorded, tmp_path):
    path, _, _ = recorded
    p = subprocess.run(HUNT + ["plot", path, "--out", str(tmp_path / "plots")], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    for name in ("trajectories.png", "errors.png"):
        assert (tmp_path / "plots" / name).stat().st_size > 10_000


def start_recorder(tmp_path, tag, out):
    ep = f"unixsock-stream/{tmp_path}/r.sock"
    r = router(ep)
    proc = subprocess.Popen(HUNT + ["record", "--out", str(out), "--mode", "client", "--connect", ep,
                                    "--no-multicast-scouting", "--prefix", tag],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    s = client(ep)
    for _ in range(300):
        if any(True for _ in s.liveliness().get(f"{tag}/alive/recorder", timeout=0.5)):
            break
        time.sleep(0.05)
    return r, s, proc


def publish_some(s, tag, n):
    from agent.messages import Setpoint

    for k in range(n):
        s.put(f"{tag}/agent/0/setpoint", Setpoint(0, k, 1.5, -2.0, 0.0, 1.0, "encircle", 1, 1).pack())
    s.put(f"{tag}/agent/0/setpoint", b"\xc1 garbage")
    time.sleep(1.0)


@pytest.mark.parametrize("sig", ["TERM", "INT"])
def test_sigterm_or_sigint_finishes_a_valid_file(tmp_path, sig):
    import signal

    from mcap.reader import make_reader

    tag, out = prefix(), tmp_path / "a.mcap"
    r, s, proc = start_recorder(tmp_path, tag, out)
    publish_some(s, tag, 50)
    proc.send_signal(getattr(signal, f"SIG{sig}"))
    stdout, err = proc.communicate(timeout=30)
    s.close()
    r.close()
    assert proc.returncode == 0 and "Traceback" not in err
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count >= 51
    msgs = list(recording.read_messages(str(out)))
    assert [m.message["tick"] for m in msgs if m.topic == f"{tag}/agent/0/setpoint"] == list(range(50))
    raw = [m for m in msgs if m.topic == f"_raw/{tag}/agent/0/setpoint"]
    assert len(raw) == 1 and "msgpack" in raw[0].message["reason"]  # the garbage is kept, not dropped


def test_after_sigkill_the_messages_are_readable_and_recoverable(tmp_path):
    from mcap.reader import make_reader

    tag, out = prefix(), tmp_path / "k.mcap"
    r, s, proc = start_recorder(tmp_path, tag, out)
    publish_some(s, tag, 30)
    proc.kill()
    proc.wait()
    s.close()
    r.close()
    msgs = list(recording.read_messages(str(out)))
    assert [m.message["tick"] for m in msgs if m.topic == f"{tag}/agent/0/setpoint"] == list(range(30))
    fixed = tmp_path / "fixed.mcap"
    p = subprocess.run(HUNT + ["record", "--recover", str(out), "--out", str(fixed)], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    with open(fixed, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == len(msgs)
    for path in (out, fixed):  # the metadata written before the kill survives, and is copied
        assert "record" in recording.read_metadata(str(path))["hunt"]["command"]


def test_an_unwritable_path_is_one_error_before_the_swarm_starts(tmp_path):
    tag = prefix()
    started = time.monotonic()
    p = subprocess.run(HUNT + ["sim", "--prefix", tag, "--record", "/nonexistent/dir/x.mcap"], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "does not exist" in p.stderr
    assert time.monotonic() - started < 10 and leftovers(tag) == []
    p = subprocess.run(HUNT + ["record", "--out", str(tmp_path)], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2 and "is a directory" in p.stderr
