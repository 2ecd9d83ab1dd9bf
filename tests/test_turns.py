"""The coordinator's turn order (pure): claims granted strictly by priority, whatever order they arrive in."""

import numpy as np

from agent.messages import ClaimOp, MessageError
from coordinator.messages import Grant
from coordinator.turns import Rounds

MEMBERS = (0, 1, 2)


def op(kind, agent, cls, cells=(), rnd=7):
    return ClaimOp(kind, rnd, agent, (cls, agent), MEMBERS, tuple(cells))


def path(x, n=4):
    return [(x, y) for y in range(n)]


def test_a_planner_is_answered_only_after_every_better_ranked_member_is_done():
    r = Rounds()
    assert r.handle(op("turn", 2, 1), token="q2") == []  # planner 2 asks first
    assert r.handle(op("turn", 1, 1), token="q1") == []  # planner 1 too; encircler 0 unheard
    out = r.handle(op("prefix", 0, 0, path(3)))  # encircler 0 books its path: planner 1's turn
    assert [t for t, _ in out] == ["q1"]
    grant = out[0][1]
    assert grant.ok and [c.agent_id for c in grant.claims] == [0]
    out = r.handle(op("claim", 1, 1, path(5)), token="c1")
    assert out[0][0] == "c1" and out[0][1].ok
    assert r.handle(op("done", 1, 1)) and r.holder == 2  # planner 2 now holds the turn, sees both paths
    assert r.queue[2] == []


def test_turn_reply_lists_the_claims_of_better_ranked_agents():
    r = Rounds()
    assert r.handle(op("turn", 2, 1), token="q2") == []
    assert r.handle(op("prefix", 0, 0, path(3))) == []
    (token, grant), = r.handle(op("prefix", 1, 0, path(6)))
    assert token == "q2" and grant.ok and sorted(c.agent_id for c in grant.claims) == [0, 1]


def test_a_double_booking_is_refused_and_a_prefix_books_what_is_free():
    r = Rounds()
    r.handle(op("prefix", 0, 0, path(3)))
    r.handle(op("prefix", 1, 0, [(5, 0), (4, 1), (3, 2), (3, 3)]))  # runs into 0's cells at layers 2, 3
    assert r.table.claims(7) == []  # nothing is booked before every member has been heard
    (_, granted), = r.handle(op("turn", 2, 1), token="q")
    claims = {c.agent_id: c for c in granted.claims}
    assert len(claims[0].cells) == 4 and len(claims[1].cells) == 2  # 1 got only its free prefix
    (_, refused), = r.handle(op("claim", 2, 1, path(3)), token="c")
    assert not refused.ok


def test_old_rounds_and_strangers_are_refused_and_a_new_round_resets():
    r = Rounds()
    r.handle(op("turn", 1, 1), token="old")
    out = r.handle(op("prefix", 0, 0, path(3), rnd=8))  # round 8 starts: round 7's waiting query is refused
    assert ("old", Grant(7, False)) in out
    (_, g), = r.handle(op("turn", 1, 1, rnd=6), token="stale")
    assert not g.ok
    stranger = ClaimOp("turn", 8, 9, (1, 9), MEMBERS, ())
    (_, g), = r.handle(stranger, token="x")
    assert not g.ok


def test_a_dead_member_is_dropped_its_claims_freed_and_the_round_goes_on():
    r = Rounds()
    r.handle(op("prefix", 1, 0, path(3)))
    assert r.handle(op("turn", 2, 1), token="q2") == []  # waits for 0, who is silent
    assert r.silent() == {0}
    out = r.drop(0)
    assert [t for t, _ in out] == ["q2"]
    r.drop(1)
    assert r.table.claims(7) == []  # 1 died: its path is free again


def test_claim_message_rejects_garbage():
    import pytest

    for data in (b"", b"\x93garbage", ClaimOp("fly", 1, 1, (0, 1)).pack(), b"\x81\xa6schema\xa5other"):
        with pytest.raises(MessageError):
            ClaimOp.unpack(data)
    o = op("claim", 1, 1, path(2))
    assert ClaimOp.unpack(o.pack()) == o
    assert Grant.unpack(Grant(3, True, ()).pack()) == Grant(3, True, ())
    with pytest.raises(Exception):
        Grant.unpack(b"\x00")


def test_a_claim_sent_as_a_put_is_booked_in_turn_without_an_answer():
    r = Rounds()
    r.handle(op("prefix", 0, 0, path(3)))
    r.handle(op("prefix", 1, 0, path(6)))
    r.handle(op("turn", 2, 1), token="q")
    assert r.handle(op("claim", 2, 1, path(8))) == []  # no token: nothing to answer
    r.handle(op("done", 2, 1))
    assert sorted(c.agent_id for c in r.table.claims(7)) == [0, 1, 2]


def test_a_planner_derives_the_non_planners_claims_the_table_would_hold():
    from agent.hunter import Hunter
    from agent.params import Params
    from agent.process import RemoteTable
    from coordinator.table import ReservationTable
    from tools.net import Keys
    from world.scenario import generate
    from world.sim import Simulator

    world = Simulator(generate("static", 5, 5, 0)).state()
    hunters = [Hunter(i, Params()) for i in range(5)]
    intents = [h.prepare(world) for h in hunters]
    table = ReservationTable()
    for h, it in sorted(zip(hunters, intents), key=lambda x: x[1].priority):
        if it.mode in ("encircle", "beta"):
            h.claim(world, it, table)
    expected = table.claims(world.tick)
    assert len(expected) >= 2
    remote = RemoteTable(None, Keys(), 4, 0.0)
    remote.begin(world.tick, (1, 4), tuple(range(5)), intents[4].forecast)
    derived = remote.non_planner_claims([it.priority for it in intents])
    assert [(c.agent_id, c.priority) for c in derived] == [(c.agent_id, c.priority) for c in expected]
    assert all(np.array_equal(a.cells, b.cells) for a, b in zip(derived, expected))
