"""What the coordinator sends (it owns these schemas): a grant answering an op (the turn with the round's
claims, or the answer to a claim), and after every round the record of what it decided (`RoundRecord`, put on
`<p>/coordinator/round` so recordings have the reservation traffic). On the wire msgpack maps; see
docs/protocol.md."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agent.messages import CELL_INDEX, CLAIM_OPS, MAX_LAYERS, PRIORITY_CLASSES
from agent.planner import Claim
from world.wire import (
    AGENT_IDS, BOOL, ID_RANGE, INT, MAX_AGENTS, TICKS, MessageError, array, choice, counts, counts_schema, decode,
    flag, from_dict, int_in, integer, ints, items, num_in, number, obj, pack,
)

SCHEMA = "hunt.grant/2"
# Why an op was refused ("" when it was not). The first four are normal (a late agent, a race); the rest are
# an agent or a stranger breaking the protocol, and are also counted as dropped messages.
REASONS = ("", "old round", "not in the round", "refused claim", "reset",
           "other episode", "unknown round", "not a member", "not its key", "other incarnation", "refused member",
           "bad cells")
DROP_REASONS = frozenset(REASONS[5:])
MAX_DECISIONS = 16 * MAX_AGENTS


def priority_of(p, what: str = "priority") -> tuple[int, int]:
    if not isinstance(p, (list, tuple)) or len(p) != 2:
        raise MessageError(f"{what} is not a pair")
    cls = integer({"c": p[0]}, "c", (0, 1))
    if cls not in PRIORITY_CLASSES:
        raise MessageError(f"{what} class {cls}")
    return cls, integer({"id": p[1]}, "id", AGENT_IDS)


def _claims_to_wire(claims) -> list:
    return [{"id": c.agent_id, "priority": list(c.priority), "cells": np.asarray(c.cells).tolist()} for c in claims]


def _claims_from_wire(d: dict, name: str) -> tuple[Claim, ...]:
    out = []
    for c in items(d, name, MAX_AGENTS):
        if not isinstance(c, dict):
            raise MessageError(f"{name}: a claim that is not a map")
        cells = ints(items(c, "cells", MAX_LAYERS), (-1, 2), *CELL_INDEX, "cells")
        out.append(Claim(integer(c, "id", AGENT_IDS), priority_of(c["priority"]), cells))
    return tuple(out)


CLAIMS_SCHEMA = array(obj({"id": int_in(AGENT_IDS), "priority": array(INT, 2),
                           "cells": array(array(int_in(CELL_INDEX), 2), max_items=MAX_LAYERS)}), max_items=MAX_AGENTS)


@dataclass(frozen=True)
class Grant:
    round: int
    ok: bool  # turn granted / claim booked; False: refused (see `reason`)
    claims: tuple[Claim, ...] = ()  # with a turn: every claim of the round so far (all better-ranked agents)
    priorities: tuple[tuple[int, int], ...] = ()  # with a turn: every member's priority this round
    episode: int = 0
    coordinator: int = 0  # the incarnation of the coordinator that answered
    reason: str = ""

    def pack(self) -> bytes:
        return pack({
            "schema": SCHEMA, "episode": int(self.episode), "round": int(self.round), "coordinator": int(self.coordinator),
            "ok": bool(self.ok), "reason": self.reason, "claims": _claims_to_wire(self.claims),
            "priorities": [list(p) for p in self.priorities],
        })

    @staticmethod
    def _read(d: dict) -> "Grant":
        return Grant(
            integer(d, "round", TICKS), flag(d, "ok"), _claims_from_wire(d, "claims"),
            tuple(priority_of(p) for p in items(d, "priorities", MAX_AGENTS)),
            integer(d, "episode", ID_RANGE), integer(d, "coordinator", ID_RANGE), choice(d, "reason", REASONS),
        )

    @staticmethod
    def unpack(data: bytes) -> "Grant":
        return decode(data, SCHEMA, Grant._read, "grant")

    @staticmethod
    def json_schema() -> dict:
        return obj({
            "schema": {"const": SCHEMA}, "episode": int_in(ID_RANGE), "round": int_in(TICKS),
            "coordinator": int_in(ID_RANGE), "ok": BOOL, "reason": {"enum": list(REASONS)},
            "claims": CLAIMS_SCHEMA, "priorities": array(array(INT, 2), max_items=MAX_AGENTS),
        }, "The coordinator's answer to an op", SCHEMA)


ROUND_SCHEMA = "hunt.round/1"
SKIPS = ("silent", "slow turn", "quiet", "gone")


@dataclass(frozen=True)
class Decision:
    """One op the coordinator took in a round, and what it answered (ok, or refused and why), `at` and
    `answered` in ms since the round began (answered: when the answer went out; for a put, when it was taken)."""

    agent_id: int
    op: str
    at: float
    answered: float
    ok: bool
    reason: str = ""

    def to_dict(self) -> dict:
        return {"id": self.agent_id, "op": self.op, "at": round(self.at, 3), "answered": round(self.answered, 3),
                "ok": self.ok, "reason": self.reason}


@dataclass(frozen=True)
class RoundRecord:
    """What the coordinator decided in one planning round: the members and their priorities, every op taken
    and its answer, who was skipped and why, the claims booked, and the coordinator's counts so far."""

    episode: int
    round: int
    coordinator: int
    members: tuple[int, ...]
    priorities: tuple[tuple[int, int], ...]
    decisions: tuple[Decision, ...]
    skipped: tuple[tuple[int, str], ...] = ()  # (agent, why)
    claims: tuple[Claim, ...] = ()
    complete: bool = True  # every member was done (False: the round was cut short by a newer one or a reset)
    refused: int = 0  # ops refused so far (all reasons)
    dropped: dict = field(default_factory=dict)  # key expression -> messages dropped so far

    def to_dict(self) -> dict:
        return {
            "schema": ROUND_SCHEMA, "episode": self.episode, "round": self.round, "coordinator": self.coordinator,
            "members": list(self.members), "priorities": [list(p) for p in self.priorities],
            "decisions": [x.to_dict() for x in self.decisions],
            "skipped": [{"id": a, "why": w} for a, w in self.skipped], "claims": _claims_to_wire(self.claims),
            "complete": self.complete, "refused": self.refused, "dropped": dict(self.dropped),
        }

    def pack(self) -> bytes:
        return pack(self.to_dict())

    @staticmethod
    def _read(d: dict) -> "RoundRecord":
        decisions = []
        for x in items(d, "decisions", MAX_DECISIONS):
            if not isinstance(x, dict):
                raise MessageError("a decision that is not a map")
            decisions.append(Decision(integer(x, "id", AGENT_IDS), choice(x, "op", CLAIM_OPS), number(x, "at", (0.0, 1e9)),
                                      number(x, "answered", (0.0, 1e9)), flag(x, "ok"), choice(x, "reason", REASONS)))
        skipped = []
        for x in items(d, "skipped", MAX_AGENTS):
            if not isinstance(x, dict):
                raise MessageError("a skip that is not a map")
            skipped.append((integer(x, "id", AGENT_IDS), choice(x, "why", SKIPS)))
        return RoundRecord(
            integer(d, "episode", ID_RANGE), integer(d, "round", TICKS), integer(d, "coordinator", ID_RANGE),
            tuple(integer({"id": a}, "id", AGENT_IDS) for a in items(d, "members", MAX_AGENTS)),
            tuple(priority_of(p) for p in items(d, "priorities", MAX_AGENTS)), tuple(decisions), tuple(skipped),
            _claims_from_wire(d, "claims"), flag(d, "complete"), integer(d, "refused", ID_RANGE), counts(d, "dropped"),
        )

    @staticmethod
    def unpack(data: bytes) -> "RoundRecord":
        return decode(data, ROUND_SCHEMA, RoundRecord._read, "round record")

    @staticmethod
    def from_dict(d: dict) -> "RoundRecord":
        return from_dict(d, ROUND_SCHEMA, RoundRecord._read, "round record")

    @staticmethod
    def json_schema() -> dict:
        ms = num_in((0.0, 1e9))
        return obj({
            "schema": {"const": ROUND_SCHEMA}, "episode": int_in(ID_RANGE), "round": int_in(TICKS),
            "coordinator": int_in(ID_RANGE), "members": array(int_in(AGENT_IDS), max_items=MAX_AGENTS),
            "priorities": array(array(INT, 2), max_items=MAX_AGENTS),
            "decisions": array(obj({"id": int_in(AGENT_IDS), "op": {"enum": list(CLAIM_OPS)}, "at": ms, "answered": ms,
                                    "ok": BOOL, "reason": {"enum": list(REASONS)}},
                                   "an op and its answer, ms since the round began"), max_items=MAX_DECISIONS),
            "skipped": array(obj({"id": int_in(AGENT_IDS), "why": {"enum": list(SKIPS)}}), max_items=MAX_AGENTS),
            "claims": CLAIMS_SCHEMA, "complete": BOOL, "refused": int_in(ID_RANGE),
            "dropped": counts_schema("messages the coordinator dropped, by key"),
        }, "What the coordinator decided in one planning round: every turn and grant, with priorities", ROUND_SCHEMA)
