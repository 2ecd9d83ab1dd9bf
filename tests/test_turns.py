"""The coordinator's turn order (pure): claims granted strictly by priority, whatever order they arrive in."""

import numpy as np

from agent.messages import ClaimOp
from coordinator.messages import Grant
from coordinator.table import derived_claims
from coordinator.turns import Rounds
from world.wire import MessageError

MEMBERS = (0, 1, 2)
ARENA = (10.0, 10.0)


def op(kind, agent, cls, cells=(), rnd=7, episode=0):
    return ClaimOp(kind, rnd, agent, (cls, agent), tuple(cells), episode)


def path(x, n=4):
    return [(x, y) for y in range(n)]


class Rounds(Rounds):
    """The real turn order, with the world states of rounds 0..29 and the shell's check before each op."""

    def __init__(self, members=MEMBERS, **kw) -> None:
        super().__init__(**kw)
        for tick in range(30):
            self.world(tick, members, ARENA)

    def handle(self, o, token=None, now=0.0):
        assert self.problem(o) is None, self.problem(o)
        return super().handle(o, token, now)


def test_a_planner_is_answered_only_after_every_better_ranked_member_is_done():
    r = Rounds()
    assert r.handle(op("turn", 2, 1), token="q2") == []  # planner 2 asks first
    assert r.handle(op("turn", 1, 1), token="q1") == []  # planner 1 too; encircler 0 unheard
    out = r.handle(op("done", 0, 0))  # encircler 0 is done (its path is derived, not sent): planner 1's turn
    assert [t for t, _ in out] == ["q1"]
    grant = out[0][1]
    assert grant.ok and grant.claims == () and grant.priorities == ((0, 0), (1, 1), (1, 2))
    out = r.handle(op("claim", 1, 1, path(5)), token="c1")
    assert out[0][0] == "c1" and out[0][1].ok
    assert r.handle(op("done", 1, 1)) and r.holder == 2  # planner 2 now holds the turn, sees 1's path
    assert r.queue[2] == []
    assert [c.agent_id for c in r.table.claims(7)] == [1]


def test_turn_reply_lists_the_claims_of_better_ranked_planners():
    r = Rounds()
    assert r.handle(op("turn", 2, 1), token="q2") == []
    assert r.handle(op("done", 0, 0)) == []
    (token, grant), = r.handle(op("turn", 1, 1), token="q1")
    assert token == "q1"
    r.handle(op("claim", 1, 1, path(6)), token="c1")
    (token, grant), = r.handle(op("done", 1, 1))
    assert token == "q2" and grant.ok and [c.agent_id for c in grant.claims] == [1]


def test_a_double_booking_is_refused():
    r = Rounds()
    r.handle(op("done", 0, 0))
    r.handle(op("turn", 1, 1), token="q1")
    r.handle(op("claim", 1, 1, path(3)), token="c1")
    r.handle(op("done", 1, 1))
    answers = dict(r.handle(op("turn", 2, 1), token="q"))  # everyone heard: 1's ops are answered, then 2's turn
    assert sorted(answers) == ["c1", "q", "q1"] and answers["c1"].ok
    assert [c.agent_id for c in answers["q"].claims] == [1]
    (_, refused), = r.handle(op("claim", 2, 1, path(3)), token="c")
    assert not refused.ok


def test_derived_claims_book_the_non_planners_paths_in_priority_order_as_far_as_free():
    paths = {0: np.array(path(3)), 1: np.array([(5, 0), (4, 1), (3, 2), (3, 3)]), 2: np.array(path(9))}
    claims = derived_claims(7, [(1, 2), (0, 1), (0, 0)], paths.get)  # 2 plans: not derived
    by_id = {c.agent_id: c for c in claims}
    assert sorted(by_id) == [0, 1]
    assert len(by_id[0].cells) == 4 and len(by_id[1].cells) == 2  # 1 runs into 0's cells at layer 2: its prefix
    assert derived_claims(7, [(0, 5)], paths.get) == []  # an agent not in the world state


def test_old_rounds_and_strangers_are_refused_and_a_new_round_resets():
    r = Rounds()
    r.handle(op("turn", 1, 1), token="old")
    out = r.handle(op("done", 0, 0, rnd=8))  # round 8 starts: round 7's waiting query is refused
    assert ("old", Grant(7, False, reason="old round")) in out
    (_, g), = r.handle(op("turn", 1, 1, rnd=6), token="stale")
    assert not g.ok
    stranger = ClaimOp("turn", 8, 9, (1, 9))
    assert r.problem(stranger) == "not a member"  # the shell refuses it (and counts it) without a turn


def test_a_dead_member_is_dropped_its_claims_freed_and_the_round_goes_on():
    r = Rounds()
    r.handle(op("turn", 1, 1), token="q1")  # waits for 0, who is silent
    r.handle(op("turn", 2, 1), token="q2")
    assert r.silent() == {0}
    out = r.drop(0)
    assert [t for t, _ in out] == ["q1"]
    r.handle(op("claim", 1, 1, path(3)), token="c1")
    assert [c.agent_id for c in r.table.claims(7)] == [1]
    out = r.drop(1)
    assert [t for t, _ in out] == ["q2"]  # 1 died in its turn: 2's turn
    assert r.table.claims(7) == []  # 1's path is free again


def test_claim_message_rejects_garbage():
    import pytest

    for data in (b"", b"\x93garbage", ClaimOp("fly", 1, 1, (0, 1)).pack(), b"\x81\xa6schema\xa5other",
                 ClaimOp("done", 1, 1, (0, 2)).pack(), ClaimOp("done", 1, 1, (-1, 1)).pack(), ClaimOp("claim", 1, 1, (1, 1)).pack()):
        with pytest.raises(MessageError):
            ClaimOp.unpack(data)
    o = op("claim", 1, 1, path(2))
    assert ClaimOp.unpack(o.pack()) == o
    assert Grant.unpack(Grant(3, True, ()).pack()) == Grant(3, True, ())
    with pytest.raises(Exception):
        Grant.unpack(b"\x00")


def test_a_claim_sent_as_a_put_is_booked_in_turn_without_an_answer():
    r = Rounds()
    r.handle(op("done", 0, 0))
    r.handle(op("done", 1, 0))
    r.handle(op("turn", 2, 1), token="q")
    assert r.handle(op("claim", 2, 1, path(8))) == []  # no token: nothing to answer
    r.handle(op("done", 2, 1))
    assert [c.agent_id for c in r.table.claims(7)] == [2]


def test_a_planner_derives_the_non_planners_claims_the_table_would_hold():
    from agent.hunter import Hunter
    from agent.params import Params
    from coordinator.table import ReservationTable
    from world.generator import generate
    from world.sim import Simulator

    world = Simulator(generate("static", 5, 5, 0)).state()
    hunters = [Hunter(i, Params()) for i in range(5)]
    intents = [h.prepare(world) for h in hunters]
    table = ReservationTable()
    for h, it in sorted(zip(hunters, intents), key=lambda x: x[1].priority):  # what the table would hold
        if it.mode in ("encircle", "beta"):
            table.claim_prefix(world.tick, h.agent_id, it.priority, it.forecast.layer_cells(it.row))
    expected = table.claims(world.tick)
    assert len(expected) >= 2
    derived = derived_claims(world.tick, [it.priority for it in intents], intents[4].forecast.agent_cells)
    assert [(c.agent_id, c.priority) for c in derived] == [(c.agent_id, c.priority) for c in expected]
    assert all(np.array_equal(a.cells, b.cells) for a, b in zip(derived, expected))


def test_a_far_future_round_is_refused_and_the_next_hundred_turns_are_granted():
    """Probe 1: one op with an enormous round used to move the table there, so every later op was old."""
    import pytest

    r = Rounds()
    with pytest.raises(MessageError):  # beyond every tick: not even a message
        ClaimOp.unpack(ClaimOp("done", 2**62, 0, (0, 0)).pack())
    r.handle(op("done", 0, 0, rnd=5))
    forged = op("turn", 1, 1, rnd=10**6)  # a round whose world state never came
    assert r.problem(forged) == "unknown round"
    assert r.round == 5 and r.table.round_id is None  # nothing touched
    granted = 0
    for rnd in range(6, 30):
        out = r.handle(op("done", 0, 0, rnd=rnd)) + r.handle(op("done", 2, 0, rnd=rnd))
        out += r.handle(op("turn", 1, 1, rnd=rnd), token=rnd) + r.handle(op("done", 1, 1, rnd=rnd))
        granted += sum(g.ok for t, g in out if t == rnd)
    assert granted == 24


def test_before_an_episodes_first_state_an_op_for_its_first_ticks_waits_and_a_later_one_is_refused():
    """An agent's first op of an episode can reach the coordinator before tick 0's world state: it was refused
    as a far-future round (the agent did not plan, lockstep diverged from in-process)."""
    import coordinator.turns

    r = coordinator.turns.Rounds(episode=3)  # no world state yet (this module's Rounds has 30)
    assert [r.problem(op("done", 0, 0, rnd=t, episode=3)) for t in (0, 1, 2, 10**6)] == ["early round", "early round", "unknown round", "unknown round"]
    r.world(0, [0], (10.0, 10.0))
    assert r.problem(op("done", 0, 0, rnd=0, episode=3)) is None and r.round is None


def test_an_op_of_another_episode_touches_nothing():
    r = Rounds(episode=5)
    assert r.problem(op("done", 0, 0, episode=4)) == "other episode"
    assert r.problem(op("done", 0, 0, episode=5)) is None
    assert r.round is None


def test_members_come_from_the_world_state_so_a_made_up_member_never_stalls_a_round():
    """Probe 2: an agent could name a member that does not exist; now the world state says who the members are."""
    r = Rounds(members=(0, 1))
    out = r.handle(op("done", 0, 0))
    out += r.handle(op("turn", 1, 1), token="q1")
    assert [t for t, g in out if g.ok] == ["q1"]
    assert r.problem(op("done", 9, 0)) == "not a member"


def test_a_claim_off_the_grid_or_jumping_cells_is_refused():
    r = Rounds()
    r.handle(op("done", 0, 0))
    r.handle(op("turn", 1, 1), token="q")
    assert r.problem(op("claim", 1, 1, [(39, 39), (40, 39)])) == "bad cells"  # 10 m / 0.25 m: cells 0..39
    assert r.problem(op("claim", 1, 1, [(3, 3), (5, 3)])) == "bad cells"  # two cells in one layer
    assert r.problem(op("claim", 1, 1, [(3, 3), (4, 4), (4, 4)])) is None


def test_a_silent_member_is_skipped_at_once_in_the_rounds_after_until_it_speaks():
    """Probe 5: the realtime deadline skipped a silent agent in every round, 40 ms each; now only once."""
    r = Rounds(lockstep=False)
    r.handle(op("done", 0, 0, rnd=1))
    r.handle(op("turn", 2, 1, rnd=1), token="q")
    (token, grant), = r.drop(1, release=False, why="silent")  # the shell's deadline: agent 1 said nothing
    assert token == "q" and grant.ok
    r.handle(op("done", 2, 1, rnd=1))
    r.handle(op("done", 0, 0, rnd=2))
    (token, grant), = r.handle(op("turn", 2, 1, rnd=2), token="q2")  # agent 1 is not waited for
    assert token == "q2" and grant.ok and r.records[-1].round == 1
    assert (0, 1) in grant.priorities  # taken to encircle: the planner keeps its predicted path clear
    r.handle(op("done", 2, 1, rnd=2))
    assert dict(r.records[-1].skipped) == {1: "quiet"}
    r.handle(op("done", 1, 0, rnd=3))  # it speaks again: a member like any other
    assert r.handle(op("turn", 2, 1, rnd=3), token="q3") == []  # waits for agent 0 now


def test_lockstep_waits_for_a_member_it_skipped_never():
    r = Rounds(lockstep=True)
    r.drop(1, release=False, why="silent")
    assert r.quiet == set()


def test_every_round_leaves_a_record_of_its_turns_and_grants():
    r = Rounds()
    r.handle(op("done", 0, 0), now=0.0)
    r.handle(op("turn", 1, 1), token="q", now=0.001)
    r.handle(op("claim", 1, 1, path(5)), token="c", now=0.002)
    r.handle(op("done", 1, 1), now=0.003)
    r.handle(op("turn", 2, 1), token="q2", now=0.004)
    r.handle(op("done", 2, 1), now=0.005)
    rec, = r.records
    assert rec.complete and rec.round == 7 and rec.members == (0, 1, 2)
    assert rec.priorities == ((0, 0), (1, 1), (1, 2))
    assert [(d.agent_id, d.op, d.ok) for d in rec.decisions] == [
        (0, "done", True), (1, "turn", True), (1, "claim", True), (1, "done", True), (2, "turn", True), (2, "done", True)]
    assert [c.agent_id for c in rec.claims] == [1]
    assert (rec.decisions[1].at, rec.decisions[1].answered) == (1.0, 4.0)  # agent 2 unheard until 4 ms
