"""A live swarm fed random and hostile messages on every key (tools/fuzz.py) for 60 s at 1 kHz, loopback only:
no crash, no traceback, no stall, nothing acted on (every message is counted as dropped by every process that
receives it: the counts in the world's summary add up), and the hunt still captures with 0 collisions."""

from __future__ import annotations

import time
from dataclasses import replace

import pytest

from tests.test_distributed import client, start_swarm
from tests.test_protocol import finish, wait_until
from tools.fuzz import RECEIVERS, TOKEN_SHARE, Fuzzer, loopback_only
from tools.net import Keys
from world import scenario_file
from world.generator import generate

SECONDS, RATE = 60.0, 1000.0


def expected_drops(sent: dict, agents: int) -> dict:
    out: dict = {}
    for pattern, n in sent.items():
        for r in RECEIVERS[pattern]:
            for who in ([f"agent {i}" for i in range(agents)] if r == "agents" else [r]):
                if n:
                    out.setdefault(who, {})[pattern] = n
    return out


def fuzzed_hunt(tmp_path, seconds: float, rate: float, seed: int = 13, token_share: float = TOKEN_SHARE) -> tuple[dict, dict, float, str]:
    """A realtime hunt (static, 10 obstacles, seed 0) that outlasts `seconds` of fuzzing at `rate` Hz, the ring
    held after the capture: (summary, messages sent by key, how long the sending took, the swarm's stderr)."""
    scenario = tmp_path / "long.toml"
    scenario_file.save(replace(generate("static", 10, 5, 0), time_limit=seconds + 8), str(scenario))
    tag, endpoint, proc, listener = start_swarm(tmp_path, "--scenario-file", str(scenario), "--hold", "1000")
    loopback_only(endpoint)
    s = client(endpoint)
    fuzzer = Fuzzer(s, Keys(tag), seed=seed, token_share=token_share)
    try:
        assert wait_until(lambda: listener.time > 0.5 and fuzzer.episode, 60)
        started = time.monotonic()
        sent = fuzzer.run(seconds, rate) if rate > 0 else {}
        took = time.monotonic() - started
    finally:
        fuzzer.close()
        s.close()
    summary, err = finish(proc, listener)
    return summary, sent, took, err


@pytest.mark.slow
def test_sixty_seconds_of_hostile_traffic_on_every_key(tmp_path):
    summary, sent, took, err = fuzzed_hunt(tmp_path, SECONDS, RATE)
    seen = {k: summary[k] for k in ("captured", "collisions", "held_in_ring", "deadline_misses", "latency_ms", "membership",
                                    "refused", "aborted")}
    assert "Traceback" not in err
    assert took < SECONDS + 5 and all(sent.values())
    assert summary["captured"] and summary["collisions"] == 0 and summary["aborted"] is None, seen
    assert summary["held_in_ring"] > 0.95, seen
    assert summary["refused"] == [] and summary["membership"] == [], seen  # no one was taken for another
    assert summary["deadline_misses"] <= 0.05 * summary["latency_ms"]["n"], seen  # no stall
    assert sum(sent.values()) >= 0.9 * SECONDS * RATE, sum(sent.values())
    assert summary["drops"] == expected_drops(sent, 5)  # every message dropped by every receiver, once
