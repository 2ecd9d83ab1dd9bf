"""Random and hostile messages on every key of a swarm, for the protocol's fuzz test and benchmark (not a
`hunt` command: it is pointed at a swarm on this machine only, a unix socket or 127.0.0.1).

`Fuzzer.run(seconds, rate)` sends, from a seeded generator, at `rate` messages a second spread over every key
of docs/protocol.md: garbage, maps of the right schema with random fields, real-looking messages with one field
out of its bounds, of another episode, from an incarnation that is not the live one, on another agent's key,
for a far-future round; and liveliness tokens whose keys are not of the protocol's shape (a few alive at a time,
`TOKEN_SHARE` of what is sent).
It never forges a live process's incarnation: a message with all of that right is the
real sender's to make, and access control (`hunt acl`) is what stops a stranger from making it. Every message is
one that every receiver must drop; `sent` counts them by key expression, `RECEIVERS` says who receives each
(with N agents), so the swarm's drop counts can be checked to add up.
"""

from __future__ import annotations

import random
import threading
import time
from dataclasses import replace

import msgpack
import zenoh

from agent.messages import ClaimOp, Hello, Setpoint, Status
from coordinator.messages import RoundRecord
from tools.net import Keys
from world.generator import generate
from world.messages import Poses, summary_message
from world.sim import Simulator
from world.wire import pack

# key expression -> who drops it: "world", "coordinator", "agents" (every agent)
RECEIVERS = {
    "world/state": ("coordinator", "agents"),
    "world/summary": ("agents",),
    "world/poses": (),  # the radio's (none in a simulated swarm)
    "agent/*/setpoint": ("world",),
    "agent/*/claim": ("coordinator",),
    "agent/*/status": ("world",),
    "agent/*/hello": ("world", "coordinator", "agents"),
    "coordinator/turn/*": ("coordinator",),
    "coordinator/claim/*": ("coordinator",),
    "coordinator/round": ("world",),
    "radio/status": ("world",),  # never a valid one: it would ground a simulated swarm's hunters
    "alive/agent/**": ("world", "coordinator", "agents"),
    "alive/world/**": ("world", "coordinator", "agents"),
    "alive/coordinator/**": ("world", "coordinator", "agents"),
}
TOKENS_ALIVE = 32  # malformed tokens held at a time: a new one undeclares the oldest
# A token is a declaration: every session's routing tables take it and its undeclaration. At an even share
# (3 of 14 kinds: ~170 declared and ~170 undeclared a second) 2 cores saturate (the router alone 41 % CPU)
# and the sender falls to ~81 % of 1 kHz; messages are what the rate is about.
TOKEN_SHARE = 0.02
BURST_S = 0.005  # s between the sender's wake-ups
DRAIN_S = 2.0  # s left for the queues to empty before the tokens and the session go


def loopback_only(endpoint: str) -> None:
    if not (endpoint.startswith("unixsock-stream/") or "/127.0.0.1:" in endpoint or "/localhost:" in endpoint):
        raise ValueError(f"the fuzzer talks to this machine only, not {endpoint}")


class Fuzzer:
    def __init__(self, session, keys: Keys, seed: int = 0, agents: int = 5, token_share: float = TOKEN_SHARE) -> None:
        self.session, self.keys, self.agents = session, keys, agents
        self.rng = random.Random(seed)
        self.sent = {pattern: 0 for pattern in RECEIVERS}
        self.episode = 0  # the live world's, learnt from its token, so messages of this episode are tried too
        self._lock = threading.Lock()
        self._tokens: list = []
        self._made = 0  # tokens declared so far
        self._sub = session.liveliness().declare_subscriber(keys.alive_worlds, self._on_world, history=True)
        base = Simulator(generate("static", 3, agents, 0)).state()
        self.world = replace(base, episode=1)
        self.kinds = [
            ("world/state", self._world_state), ("world/summary", self._summary), ("world/poses", self._poses),
            ("agent/*/setpoint", self._setpoint), ("agent/*/claim", self._claim_put), ("agent/*/status", self._status),
            ("agent/*/hello", self._hello), ("coordinator/turn/*", self._turn), ("coordinator/claim/*", self._claim_query),
            ("coordinator/round", self._round), ("radio/status", self._radio_status), ("alive/agent/**", self._agent_token),
            ("alive/world/**", self._world_token), ("alive/coordinator/**", self._coordinator_token),
        ]
        tokens = sum(p.startswith("alive/") for p, _ in self.kinds)
        token_weight = token_share * (len(self.kinds) - tokens) / ((1 - token_share) * tokens)
        self.weights = [token_weight if p.startswith("alive/") else 1.0 for p, _ in self.kinds]

    def _on_world(self, sample) -> None:
        t = self.keys.token(str(sample.key_expr))
        if t is not None and not str(sample.kind).endswith("DELETE"):
            self.episode = t[2]

    def close(self, drain: float = DRAIN_S) -> None:
        """Undeclare the tokens, after `drain` s in which what is still queued reaches the receivers (closing
        the session at once would lose the last fraction of a second sent, and the counts would not add up)."""
        time.sleep(drain)
        for t in self._tokens:
            t.undeclare()
        self._tokens.clear()
        self._sub.undeclare()

    def run(self, seconds: float, rate: float, stop: threading.Event | None = None) -> dict[str, int]:
        """Send `seconds * rate` messages in about `seconds`: those due every `BURST_S` go out together (one
        wake-up per burst, not per message: on a busy machine each wake-up waits for a core)."""
        start = time.monotonic()
        total = round(seconds * rate)
        n = 0
        while n < total and time.monotonic() - start < seconds and not (stop and stop.is_set()):
            due = min(total, int((time.monotonic() - start) * rate) + 1)
            while n < due and time.monotonic() - start < seconds:
                self._send_one()
                n += 1
            time.sleep(max(BURST_S, start + n / rate - time.monotonic()))
        return dict(self.sent)

    def _send_one(self) -> None:
        pattern, make = self.rng.choices(self.kinds, self.weights)[0]
        key, payload, how = make()
        if how == "get":
            # the replies (refusals) are not read; a callback here costs the sender ~0.3-2 ms per query
            self.session.get(key, payload=payload, timeout=0.5)
        elif how == "token":
            self._tokens.append(self.session.liveliness().declare_token(key))
            if len(self._tokens) > TOKENS_ALIVE:
                self._tokens.pop(0).undeclare()
        else:
            # blocking, not dropping, on a full queue: what is counted as sent is what was sent
            self.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
        self.sent[pattern] += 1

    # --- what is sent ------------------------------------------------------------------------------------

    def _stranger(self) -> int:
        """An incarnation no live process has (microseconds since the epoch are far larger)."""
        return self.rng.randrange(1, 10**9)

    def _agent(self) -> int:
        return self.rng.choice([self.rng.randrange(self.agents), self.rng.randrange(self.agents), 500])

    def _episode(self) -> int:
        return self.rng.choice([self.episode, self.episode, self.rng.randrange(1, 2**53)])

    def _garbage(self) -> bytes:
        r = self.rng.random()
        if r < 0.3:
            return bytes(self.rng.randrange(256) for _ in range(self.rng.randrange(1, 64)))
        if r < 0.6:
            return pack({self.rng.choice(["schema", "id", "tick", "x"]): self.rng.choice([None, -1, 1e300, "hunt.setpoint/2", [1, 2], {}])
                         for _ in range(self.rng.randrange(1, 6))})
        return pack(self.rng.choice([[], 3, "hunt", {"schema": "someone.else/1"}, {"schema": None}]))

    def _spoil(self, d: dict, fields: dict) -> bytes:
        """A real-looking message with one field made impossible."""
        name = self.rng.choice(sorted(fields))
        return pack(dict(d, **{name: self.rng.choice(fields[name])}))

    def _world_state(self):
        key = self.keys.world_state
        r = self.rng.random()
        if r < 0.3:
            return key, self._garbage(), "put"
        w = replace(self.world, tick=self.rng.randrange(0, 10**6), episode=self._episode())
        if r < 0.6 and w.episode != self.episode:
            return key, w.pack(), "put"  # a real-looking state of an episode that is not the world's
        d = w.to_dict()
        bad = {"arena": [[0.0, 5.0], [1e6, 1.0], [float("nan"), 3.0]], "tick": [-1, 2**40, 1.5],
               "agents": [dict(d["agents"], id=list(reversed(d["agents"]["id"]))), dict(d["agents"], radius=[-1.0] * self.agents)],
               "target": [dict(d["target"], position=[float("inf"), 0.0]), dict(d["target"], velocity=[1e4, 0.0])],
               "ring": [dict(d["ring"], eps_r=100.0), dict(d["ring"], radius=0.0)], "stale": [1, "no"],
               "basis": [dict(d["basis"], tick=2**31 - 1)]}
        return key, self._spoil(dict(d, episode=self.episode), bad), "put"

    def _summary(self):
        key = self.keys.world_summary
        if self.rng.random() < 0.4:
            return key, self._garbage(), "put"
        other = self.rng.randrange(1, 2**53)
        return key, summary_message({"captured": True, "sim_time": 1.0}, other if other != self.episode else other + 1), "put"

    def _poses(self):
        bodies = {"cf1": [1.0, 2.0, 1.0, 0.0, 0.0, 0.0, self.rng.choice([1.0, 0.0, 5.0])]}
        return self.keys.world_poses, Poses(self.rng.randrange(1000), bodies, self._episode()).pack(), "put"

    def _setpoint(self):
        agent = self._agent()
        key = self.keys.setpoint(self.rng.choice([agent, agent, "x"]))
        if self.rng.random() < 0.3:
            return key, self._garbage(), "put"
        sp = Setpoint(agent, self.rng.randrange(10**6), 1.0, -1.0, 0.0, 1.0, "plan", self._episode(), self._stranger())
        bad = {"roll": [15.5, -90.0, float("nan")], "yaw_rate": [1.0, -30.0], "height": [-1.0, 50.0], "id": [agent + 1, -3],
               "incarnation": [self._stranger()], "mode": ["fly"]}
        return key, self._spoil(sp.to_dict(), bad), "put"

    def _op(self, kind: str) -> bytes:
        agent = self._agent()
        o = ClaimOp(kind, self.rng.choice([0, 5, 10**6, 2**31 - 1]), agent, (int(kind != "done"), agent),
                    ((1, 1), (2, 2)) if kind == "claim" else (), self._episode(), self._stranger())
        r = self.rng.random()
        if r < 0.25:
            return self._garbage()
        bad = {"round": [2**62, -1], "priority": [[-1, agent], [1, agent + 1], [5, agent]], "cells": [[[10**5, 1]], [[1]]],
               "cell": [0.0, -1.0], "incarnation": [self._stranger()], "id": [agent + 1]}
        return self._spoil(o.to_dict(), bad)

    def _claim_put(self):
        return self.keys.claim_op(self._agent()), self._op(self.rng.choice(["claim", "done"])), "put"

    def _turn(self):
        return self.keys.turn(self._agent()), self._op("turn"), "get"

    def _claim_query(self):
        return self.keys.claim(self._agent()), self._op("claim"), "get"

    def _status(self):
        agent = self._agent()
        if self.rng.random() < 0.3:
            return self.keys.status(agent), self._garbage(), "put"
        st = Status(agent, self.rng.randrange(10**6), "plan", 1.0, ((1.0, 1.0),), 2.0, self._episode(), self._stranger(), {"x": 1})
        bad = {"incarnation": [self._stranger()], "phi_d": [100.0], "path": [[[1e9, 0.0]]], "dropped": [{"x": -1}], "id": [agent + 1]}
        return self.keys.status(agent), self._spoil(st.to_dict(), bad), "put"

    def _hello(self):
        agent = self._agent()
        if self.rng.random() < 0.3:
            return self.keys.hello(agent), self._garbage(), "put"
        h = Hello(agent, self._stranger(), "0.0.0", {"v_max": self.rng.random()}, self._episode())
        d = msgpack.unpackb(h.pack())
        bad = {"fingerprint": ["0" * 16], "id": [agent + 1], "incarnation": [self._stranger()], "params": [{"v": [1]}]}
        return self.keys.hello(agent), self._spoil(d, bad), "put"

    def _token(self, shapes: list[str]):
        """A token key under one of the protocol's families that is not of its shape (every receiver drops it).
        Each key is new (`n` counts them): Zenoh merges two live tokens on one key, so a repeat would reach no one."""
        return f"{self.keys.prefix}/alive/{self.rng.choice(shapes)}", b"", "token"

    def _n(self) -> int:
        self._made += 1
        return self._made

    def _agent_token(self):
        a, n, fp = self._agent(), self._n(), "0123456789abcdef"
        return self._token([f"agent/{a}/{n}", f"agent/{a}/{n}/{fp}/more", f"agent/two/{n}/{fp}", f"agent/{a}/{n}/{'Z' * 16}",
                            f"agent/{a}/{n}/{fp[:15]}", f"agent/{a}/{2**60 + n}/{fp}"])

    def _world_token(self):
        n = self._n()
        return self._token([f"world/first{n}", f"world/{n}/{self._stranger()}", f"world/{2**60 + n}"])

    def _coordinator_token(self):
        n = self._n()
        return self._token([f"coordinator/x{n}", f"coordinator/{n}/more", f"coordinator/{2**60 + n}"])

    def _radio_status(self):
        key = self.keys.radio_status
        if self.rng.random() < 0.3:
            return key, self._garbage(), "put"
        drone = {"name": "cf1", "id": self._agent(), "state": "flying", "hunting": False}
        bad = {"name": ["x" * 65, 3], "id": [-1, 1000, 1.5], "state": ["dancing", None], "hunting": [1, "yes"]}
        name = self.rng.choice(sorted(bad))
        return key, pack({"schema": "hunt.radio_status/1", "drones": [dict(drone, **{name: self.rng.choice(bad[name])})]}), "put"

    def _round(self):
        key = self.keys.coordinator_round
        if self.rng.random() < 0.3:
            return key, self._garbage(), "put"
        rec = RoundRecord(self._episode(), self.rng.randrange(10**6), self._stranger(), (0, 1), ((0, 0), (1, 1)), ())
        bad = {"coordinator": [self._stranger()], "members": [[-1]], "decisions": [[{"id": 0}]], "dropped": [{"x": "many"}]}
        return key, self._spoil(rec.to_dict(), bad), "put"
