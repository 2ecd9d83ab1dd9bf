"""MCAP recordings: everything is in the file, Foxglove-readable, replayable, and survives a killed recorder."""

from __future__ import annotations

import json
import pathlib
import subprocess
import time

import jsonschema
import pytest

from agent.messages import Setpoint
from tests.test_distributed import HUNT, ROOT, client, leftovers, prefix, router
from tools import recording
from world.messages import WorldState


EVERY = 2  # the recorded planners plan every other tick (`plan_every`), so the turns they skip are seen too


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One lockstep episode recorded by `hunt sim --record`."""
    path = tmp_path_factory.mktemp("rec") / "hunt.mcap"
    tag = prefix()
    p = subprocess.run(HUNT + ["sim", "--lockstep", "--json", "--verbose", "--prefix", tag, "--obstacles", "10", "--seed", "0",
                               "--param", f"plan_every={EVERY}", "--record", str(path)],
                       capture_output=True, text=True, timeout=240, cwd=ROOT)
    assert p.returncode == 0, p.stderr[-2000:]
    assert leftovers(tag) == []
    summary = json.loads(p.stdout.strip().splitlines()[-1])
    summary["_log"] = p.stderr[-4000:]  # the swarm's verbose log, for a failure to show
    return str(path), tag, summary


def test_every_world_state_and_setpoint_is_in_the_file(recorded):
    path, tag, summary = recorded
    msgs = list(recording.read_messages(path))
    ticks = round(summary["sim_time"] / 0.1)  # states 0 .. ticks - 1 were published
    states = [m for m in msgs if m.topic == f"{tag}/world/state"]
    assert [m.message["tick"] for m in states] == list(range(ticks))
    for agent in range(5):
        sps = [m.message for m in msgs if m.topic == f"{tag}/agent/{agent}/setpoint"]
        assert [m["tick"] for m in sps if m["mode"] != "hover"] == list(range(ticks))
        # an agent that hears nothing more after the last state hovers until the summary reaches it: by design
        assert all(m["tick"] == ticks - 1 for m in sps if m["mode"] == "hover")
    scenes = [m for _, ch, m in recording.read_records(path) if ch.topic == recording.SCENE_TOPIC]
    assert len(scenes) == ticks and [m.log_time for m in scenes] == [m.log_time for m in states]
    assert len([m for m in msgs if m.topic == "/agents"]) == ticks
    assert [m.message["captured"] for m in msgs if m.topic == f"{tag}/world/summary"] == [True]
    meta = recording.read_metadata(path)
    assert "seed = 0" in meta["hunt"]["scenario"] and "--record" in meta["hunt"]["command"]
    assert int(meta["hunt.counts"]["received"]) > 0


def test_messages_validate_against_their_schemas(recorded):
    from mcap.reader import make_reader

    path, tag, _ = recorded
    with open(path, "rb") as f:
        reader = make_reader(f)
        seen, scenes = {}, []
        for schema, channel, message in reader.iter_messages():
            if schema.name == recording.SCENE_SCHEMA:  # Foxglove's own typed message, as the SDK encodes it
                assert (channel.message_encoding, schema.encoding) == ("protobuf", "protobuf")
                scenes.append(message.data)
                continue
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            seen.setdefault(schema.name, []).append((json.loads(schema.data), json.loads(message.data)))
    assert {"hunt.world_state/2", "hunt.setpoint/2", "hunt.claim/2", "hunt.agent_status/2", "hunt.hello/1", "hunt.round/1",
            "hunt.agents/1", "hunt.reservations/1"} <= set(seen)
    assert scenes and all(len(s) > 500 for s in scenes)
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
    assert [r.round for r in records] == list(range(ticks)) and all(r.complete for r in records), summary["_log"]
    assert {r.episode for r in records} == {summary["episode"]}
    for r in records:
        assert sorted(d.agent_id for d in r.decisions if d.op == "done") == list(r.members) == list(range(5))
        assert sorted(p[1] for p in r.priorities) == list(range(5))
    planned = {(m.message["tick"], m.message["id"]) for m in msgs if m.topic.endswith("/status") and m.message["mode"] == "plan"}
    turns = {(r.round, d.agent_id) for r in records for d in r.decisions if d.op == "turn" and d.ok}
    fresh = {(t, a) for t, a in planned if t % EVERY == 0 or (t - 1, a) not in planned}
    assert planned and fresh <= turns  # every plan made came with a granted turn
    assert planned - fresh and not (planned - fresh) & turns  # flown on between planning ticks: no turn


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


def test_the_file_is_chunked_indexed_compressed_and_no_bigger_than_unchunked_json(recorded, tmp_path):
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    path, _, _ = recorded
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert len(summary.chunk_indexes) >= 2 and {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert all(c.message_index_offsets for c in summary.chunk_indexes)
    records = list(recording.read_records(path))
    assert summary.statistics.message_count == len(records)
    # the same messages the way the recorder wrote them before (one unchunked, uncompressed stream)
    flat = tmp_path / "flat.mcap"
    with open(flat, "wb") as out:
        w = Writer(out, use_chunking=False, compression=CompressionType.NONE)
        w.start(profile="", library="hunt")
        ids = {}
        for schema, channel, m in records:
            if channel.topic not in ids:
                sid = w.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.topic] = w.register_channel(channel.topic, channel.message_encoding, sid)
            w.add_message(ids[channel.topic], m.log_time, m.data, m.publish_time)
        w.finish()
    assert pathlib.Path(path).stat().st_size < flat.stat().st_size / 3


def test_a_recorder_killed_with_sigkill_loses_at_most_the_last_second(tmp_path):
    from mcap.reader import make_reader

    tag, out = prefix(), tmp_path / "k.mcap"
    r, s, proc = start_recorder(tmp_path, tag, out)
    rate, sent = 50, 0
    started = time.monotonic()
    while time.monotonic() - started < 3.0:
        s.put(f"{tag}/agent/0/setpoint", Setpoint(0, sent, 1.0, 0.0, 0.0, 1.0, "encircle", 1, 1).pack())
        sent += 1
        time.sleep(max(0.0, started + sent / rate - time.monotonic()))
    proc.kill()
    proc.wait()
    s.close()
    r.close()
    ticks = [m.message["tick"] for m in recording.read_messages(str(out)) if m.topic == f"{tag}/agent/0/setpoint"]
    assert ticks == list(range(len(ticks))) and len(ticks) >= sent - rate  # what came in the last second at most is lost
    fixed = tmp_path / "fixed.mcap"
    p = subprocess.run(HUNT + ["record", "--recover", str(out), "--out", str(fixed)], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    with open(fixed, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.chunk_indexes and summary.statistics.message_count >= len(ticks)


def node_count(node_tools, path) -> dict:
    p = subprocess.run(["node", "count_indexed.mjs", str(path)], cwd=node_tools, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_a_20_agent_realtime_recording_opens_in_the_indexed_typescript_reader(node_tools, tmp_path):
    """@mcap/core's McapIndexedReader is what Foxglove and Lichtblick open a file with (else they read it whole)."""
    import dataclasses
    from collections import Counter

    from world import generator, scenario_file

    scenario = dataclasses.replace(generator.generate("static", 10, 20, 3), time_limit=12.0)
    scenario_file.save(scenario, tmp_path / "s.toml")
    path, tag = tmp_path / "twenty.mcap", prefix()
    # held after capture, so the file has 100 states however soon the ring closes (the realtime clock varies)
    p = subprocess.run(HUNT + ["sim", "--prefix", tag, "--scenario-file", str(tmp_path / "s.toml"), "--record", str(path),
                               "--hold", "4"], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert p.returncode == 0, p.stderr[-2000:]
    assert leftovers(tag) == []
    assert "20 agents" in p.stdout and "in ring" not in p.stdout + p.stderr  # off a terminal: no status line
    got = node_count(node_tools, path)
    assert "error" not in got, got
    python = Counter(ch.topic for _, ch, _ in recording.read_records(str(path)))
    written = int(recording.read_metadata(str(path))["hunt.counts"]["written"])
    assert got["indexed"] == got["statisticsMessageCount"] == sum(python.values()) == written
    assert got["perTopic"] == dict(python)
    assert got["chunkIndexes"] >= 2 and got["compression"] == ["zstd"]
    assert got["perTopic"][recording.SCENE_TOPIC] == got["perTopic"][f"{tag}/world/state"] >= 100
    assert sum(1 for t in got["perTopic"] if t.endswith("/setpoint")) == 20
    # cut like a killed recorder: the indexed reader refuses it; the recovered copy opens with every message left
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size * 2 // 3])
    assert "error" in node_count(node_tools, cut)
    fixed = tmp_path / "fixed.mcap"
    p = subprocess.run(HUNT + ["record", "--recover", str(cut), "--out", str(fixed)], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    again = node_count(node_tools, fixed)
    assert again["indexed"] == len(list(recording.read_records(str(cut)))) > got["indexed"] / 2
