"""Issue 13's probes against the real shells (Coordinator, AgentProcess, WorldProcess on a real router, fed
crafted messages) and the real processes: restarts, impostors, duplicates, other parameters, a silent agent, a
lost message. Each one used to break the swarm; each now fails safe."""

from __future__ import annotations

import json
import math
import subprocess
import threading
import time
from dataclasses import replace

import msgpack
import pytest

from agent.messages import ClaimOp, Hello, Setpoint, flat_fields
from agent.params import Params
from coordinator.messages import Grant, RoundRecord
from tests.test_distributed import HUNT, ROOT, SAME, client, hunt, leftovers, prefix, router, start_swarm
from tools.net import Keys
from world.generator import generate
from world.messages import WorldState
from world.sim import Simulator
from world.wire import pack

FP = Hello(0, 1, "test", flat_fields(Params())).fingerprint


class Stop:
    """What the shells' loops ask of a Stopper, without taking over the test process's signals."""

    def __init__(self) -> None:
        self.event = threading.Event()

    @property
    def stopped(self) -> bool:
        return self.event.is_set()

    def wait(self, seconds: float) -> bool:
        return self.event.wait(seconds)


@pytest.fixture
def net(tmp_path):
    """A router on a unix socket; `net()` opens a client session on it (all closed at the end)."""
    ep = f"unixsock-stream/{tmp_path}/r.sock"
    r = router(ep)
    sessions = []

    def session():
        sessions.append(client(ep))
        return sessions[-1]

    yield session
    for s in sessions:
        s.close()
    r.close()


def states(n_agents: int, episode: int, ticks):
    sim = Simulator(generate("static", 0, n_agents, 0))
    base = sim.state()
    return [replace(base, tick=t, time=0.1 * t, episode=episode, basis_tick=0) for t in ticks]


def wait_until(predicate, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def ask(session, key: str, payload: bytes, timeout: float = 2.0) -> Grant | None:
    for reply in session.get(key, payload=payload, timeout=timeout):
        if reply.ok is not None:
            return Grant.unpack(reply.ok.payload.to_bytes())
    return None


class CoordinatorRig:
    """The real Coordinator serving on its own thread; agents 0..2 are tokens and crafted ops; the world a token
    and crafted states."""

    def __init__(self, net) -> None:
        from coordinator.service import Coordinator

        self.keys = Keys(prefix())
        self.s = net()
        self.coord = Coordinator(net(), self.keys, lockstep=True, silent_after=0.04, turn_timeout=0.04, lease=30.0)
        self.stop = Stop()
        self.thread = threading.Thread(target=self.coord.serve, args=(self.stop,), daemon=True)
        self.thread.start()
        self.tokens = {a: self.s.liveliness().declare_token(self.keys.alive_agent(a, 100 + a, FP)) for a in range(3)}
        self.world = None
        self.records: list[RoundRecord] = []
        self.sub = self.s.declare_subscriber(self.keys.coordinator_round, lambda smp: self.records.append(RoundRecord.unpack(smp.payload.to_bytes())))
        assert wait_until(lambda: len(self.coord.agents.accepted_names()) == 3)

    def new_world(self, episode: int) -> None:
        if self.world is not None:
            self.world.undeclare()
        self.world = self.s.liveliness().declare_token(self.keys.alive_world(episode))
        assert wait_until(lambda: self.coord.rounds.episode == episode)

    def publish(self, state: WorldState) -> None:
        self.s.put(self.keys.world_state, state.pack())
        assert wait_until(lambda: state.tick in self.coord.rounds.worlds)

    def op(self, kind: str, agent: int, rnd: int, episode: int, cls: int = 0, key_id: int | None = None, inc=None, **kw):
        key_id = agent if key_id is None else key_id
        o = ClaimOp(kind, rnd, agent, (cls, agent), kw.get("cells", ()), episode, 100 + agent if inc is None else inc)
        if kind == "turn" or kw.get("query"):
            return ask(self.s, (self.keys.turn if kind == "turn" else self.keys.claim)(key_id), o.pack())
        self.s.put(self.keys.claim_op(key_id), o.pack())
        return None

    def close(self) -> None:
        self.stop.event.set()
        self.thread.join(5)
        for t in list(self.tokens.values()) + ([self.world] if self.world else []) + [self.sub]:
            t.undeclare()
        self.coord.close()


def test_a_new_world_episode_resets_the_coordinator_and_a_far_future_round_touches_nothing(net):
    """Probe 1: after a world restart (rounds from 0 again) the coordinator refused 100 of 100 turns, and one op
    with an enormous round did the same."""
    rig = CoordinatorRig(net)
    try:
        rig.new_world(1)
        for w in states(3, 1, range(40, 50)):
            rig.publish(w)
        for a in range(3):
            rig.op("done", a, 49, 1)
        assert wait_until(lambda: rig.coord.rounds.round == 49)
        rig.new_world(2)  # a new episode: rounds start at 0 again
        forged = rig.op("turn", 2, 10**6, 2, cls=1)
        assert forged is not None and not forged.ok and forged.reason == "unknown round"
        assert rig.coord.drops.by_key == {"coordinator/turn/*": 1} and rig.coord.rounds.round is None
        granted = 0
        for w in states(3, 2, range(100)):
            rig.publish(w)
            rig.op("done", 0, w.tick, 2)
            rig.op("done", 1, w.tick, 2)
            g = rig.op("turn", 2, w.tick, 2, cls=1)
            granted += bool(g and g.ok and g.episode == 2 and g.round == w.tick and g.coordinator == rig.coord.me)
            rig.op("done", 2, w.tick, 2, cls=1)
        assert granted == 100
        assert wait_until(lambda: sum(r.episode == 2 for r in rig.records) >= 99)
        last = [r for r in rig.records if r.episode == 2][-1]
        assert last.complete and last.priorities == ((0, 0), (0, 1), (1, 2)) and [d.op for d in last.decisions][-1] == "done"
    finally:
        rig.close()


def test_ops_that_overtake_an_episodes_first_state_or_its_world_token_wait_for_them(net):
    """Lockstep after a world restart diverged from in-process about once in 28 episodes: an agent's first op of
    an episode could reach the coordinator before tick 0's world state (Zenoh orders two senders' messages in no
    way), and with no state of the episode yet it was refused as a far-future round (the agent did not plan, the
    round waited for a member whose `done` was dropped, the world resent the state); with the state and the op
    both ahead of the world's token, the op was tried before the state and then waited in vain."""
    rig = CoordinatorRig(net)
    try:
        for episode, token_first in ((1, True), (2, False)):
            w, = states(3, episode, [0])
            if token_first:
                rig.new_world(episode)
            elif rig.world is not None:
                rig.world.undeclare()
                rig.world = None
                assert wait_until(lambda: rig.coord.worlds.bound("world") is None)
            rig.op("done", 0, 0, episode)  # both encirclers' ops come before the state of their round
            rig.op("done", 1, 0, episode)
            if not token_first:
                rig.s.put(rig.keys.world_state, w.pack())
            assert wait_until(lambda: len(rig.coord.waiting) == (2 if token_first else 3)), rig.coord.drops.by_key
            if token_first:
                rig.s.put(rig.keys.world_state, w.pack())
            else:
                rig.world = rig.s.liveliness().declare_token(rig.keys.alive_world(episode))
            g = rig.op("turn", 2, 0, episode, cls=1)  # the planner's turn comes: the encirclers are done
            assert g is not None and g.ok and (g.episode, g.round) == (episode, 0), g
            assert g.priorities == ((0, 0), (0, 1), (1, 2))
            rig.op("done", 2, 0, episode, cls=1)
            assert wait_until(lambda: any(r.episode == episode and r.complete for r in rig.records))
            assert rig.coord.drops.by_key == {} and len(rig.coord.waiting) == 0
    finally:
        rig.close()


def test_a_world_state_that_lists_an_agent_whose_token_has_not_come_yet_waits_for_it(net):
    """CI: lockstep diverged from in-process (capture 8.8 s, not 8.7): the world saw agent 2's token before the
    coordinator did, the coordinator took tick 0 without agent 2, refused its turn as "not a member" and agent 2
    did not plan that tick."""
    rig = CoordinatorRig(net)
    try:
        rig.new_world(1)
        w, = states(4, 1, [0])  # agents 0..3; agent 3's token is not declared yet
        rig.s.put(rig.keys.world_state, w.pack())
        assert wait_until(lambda: len(rig.coord.waiting) == 1) and 0 not in rig.coord.rounds.worlds
        rig.tokens[3] = rig.s.liveliness().declare_token(rig.keys.alive_agent(3, 103, FP))
        assert wait_until(lambda: 0 in rig.coord.rounds.worlds)
        assert rig.coord.rounds.worlds[0][0] == {0, 1, 2, 3}
        for a in range(3):
            rig.op("done", a, 0, 1)
        g = rig.op("turn", 3, 0, 1, cls=1)
        assert g is not None and g.ok and g.priorities == ((0, 0), (0, 1), (0, 2), (1, 3)), g
        rig.op("done", 3, 0, 1, cls=1)
        assert wait_until(lambda: any(r.episode == 1 and r.complete for r in rig.records))
        assert rig.coord.drops.by_key == {}
    finally:
        rig.close()


def test_an_op_speaks_only_for_its_own_key_and_incarnation(net):
    """Probe 2: from its own key agent 0 could mark agent 3 done, give it a priority, or book cells as agent 5."""
    rig = CoordinatorRig(net)
    try:
        rig.new_world(1)
        rig.publish(states(3, 1, [0])[0])
        rig.op("done", 2, 0, 1, key_id=0)  # agent 0 marks agent 2 done: dropped
        impostor = rig.op("turn", 2, 0, 1, cls=1, key_id=0)  # agent 0 asks as agent 2
        assert impostor is not None and not impostor.ok and impostor.reason == "not its key"
        stale = rig.op("turn", 2, 0, 1, cls=1, inc=999)  # an old incarnation of agent 2
        assert stale is not None and not stale.ok and stale.reason == "other incarnation"
        bad = dict(ClaimOp("claim", 0, 0, (1, 0), ((1, 1),), 1, 100).to_dict(), id=5, priority=[-1, 5])
        assert not [r for r in rig.s.get(rig.keys.claim(0), payload=pack(bad), timeout=2.0) if r.ok is not None]
        rig.op("done", 0, 0, 1)
        rig.op("done", 1, 0, 1)
        real = rig.op("turn", 2, 0, 1, cls=1)  # the real agent 2 still has its turn, seeing nobody's claims
        assert real is not None and real.ok and real.claims == () and (1, 2) in real.priorities
        assert wait_until(lambda: sum(rig.coord.drops.by_key.values()) == 4)
        assert rig.coord.drops.by_key == {"agent/*/claim": 1, "coordinator/turn/*": 2, "coordinator/claim/*": 1}
    finally:
        rig.close()


def test_a_coordinator_answers_as_soon_as_its_token_is_seen(net):
    """The agents ask for turns once they see the coordinator's token; it used to appear before the queryables,
    0.3 s early (the duplicate check in between), so a lockstep agent's first turns reached nothing and it did
    not plan them: lockstep then differed from in-process, and the rounds were missing from the recording."""
    from coordinator.service import Coordinator

    keys, watcher, stop = Keys(prefix()), net(), Stop()
    seen = threading.Event()
    sub = watcher.liveliness().declare_subscriber(keys.alive_coordinators, lambda smp: seen.set())
    served: list = []

    def serve():
        served.append(Coordinator(net(), keys, lockstep=True, silent_after=0.04, turn_timeout=0.04, lease=30.0))
        served[0].serve(stop)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        assert seen.wait(10)
        replies = list(watcher.get(keys.turn(0), payload=b"not a claim op", timeout=2.0))
        assert len(replies) == 1 and replies[0].ok is None  # the malformed op's error, from the coordinator
    finally:
        stop.event.set()
        thread.join(5)
        sub.undeclare()
        if served:
            served[0].close()


@pytest.mark.parametrize("lockstep", [True, False])
def test_a_lockstep_agent_asks_again_until_the_coordinators_queryable_is_reached(net, lockstep):
    """A query that reaches no queryable ends at once with no reply. While the coordinator's token is alive, a
    lockstep agent asks again (in a mesh of peers a token may come before a queryable's route): a turn it
    skipped, it would not plan, and lockstep would differ from in-process. Realtime gives up at once and
    encircles (its backoff), as before."""
    from agent.process import RemoteTable

    keys, s = Keys(prefix()), net()
    table = RemoteTable(s, keys, 0, timeout=3.0, confirm_claims=lockstep)
    table.coordinator = 7
    later: list = []

    def answer(query):
        query.reply(query.key_expr, Grant(0, True, (), ((1, 0),), 0, 7).pack())

    timer = threading.Timer(0.3, lambda: later.append(net().declare_queryable(keys.turn(0), answer)))
    timer.start()
    try:
        started = time.monotonic()
        turn = table.turn(0, 0, (1, 0))
        took = time.monotonic() - started
        if lockstep:
            assert turn is not None and turn.priorities == ((1, 0),) and 0.25 < took < 2.0
        else:
            assert turn is None and table.failed and took < 0.25
    finally:
        timer.join()
        for q in later:
            q.undeclare()


def test_a_second_coordinator_refuses_itself_within_a_second(net):
    """Probe 3: two coordinators answered with two independent tables."""
    from coordinator.service import Coordinator, Duplicate

    rig = CoordinatorRig(net)
    try:
        started = time.monotonic()
        with pytest.raises(Duplicate, match="already running"):
            Coordinator(net(), rig.keys, lockstep=True, silent_after=0.04, turn_timeout=0.04, lease=2.0)
        assert time.monotonic() - started < 1.0
        assert rig.thread.is_alive()  # the first keeps serving
    finally:
        rig.close()


def test_a_second_agent_with_a_live_id_refuses_itself_within_a_second(net):
    """Probe 3: a second `hunt agent --id 2` merged its token with the first's on one key."""
    from agent.process import Duplicate, refuse_if_taken

    keys = Keys(prefix())
    first = net()
    token = first.liveliness().declare_token(keys.alive_agent(2, 100, FP))
    seen: list = []
    sub = first.liveliness().declare_subscriber(keys.alive_agent_any(2), lambda smp: seen.append((str(smp.key_expr), str(smp.kind))))
    try:
        started = time.monotonic()
        with pytest.raises(Duplicate, match="agent 2 is already running"):
            refuse_if_taken(net(), keys, Hello(2, 200, "test", flat_fields(Params())))
        assert time.monotonic() - started < 1.0
        assert wait_until(lambda: len(seen) == 2)  # the second showed its token a moment (the world records it) ...
        assert [k for k, _ in seen] == [keys.alive_agent(2, 200, FP)] * 2 and seen[-1][1].endswith("DELETE")
        alive = {str(r.ok.key_expr) for r in net().liveliness().get(keys.alive_agent_any(2), timeout=1.0) if r.ok is not None}
        assert alive == {keys.alive_agent(2, 100, FP)}  # ... and the first's stays
    finally:
        sub.undeclare()
        token.undeclare()


def agent_rig(net, params: Params = Params(), **kw):
    from agent.process import AgentProcess

    keys = Keys(prefix())
    s = net()
    proc = AgentProcess(net(), keys, 0, params, stale_after=0.5, query_timeout=0.08, **kw)
    stop = Stop()
    thread = threading.Thread(target=proc.run, args=(stop,), daemon=True)
    thread.start()
    heard: list = []
    subs = [s.declare_subscriber(f"{keys.prefix}/agent/0/{k}", lambda smp: heard.append(msgpack.unpackb(smp.payload.to_bytes())))
            for k in ("setpoint", "claim")]

    def close():
        stop.event.set()
        thread.join(5)
        for x in subs:
            x.undeclare()
        proc.close()

    return keys, s, proc, heard, close


def test_an_agent_that_missed_the_new_episodes_first_ticks_hunts_from_the_state_it_gets(net):
    """Probe 1: an agent that missed tick 0 of a new episode ignored the whole episode (its ticks were older)."""
    keys, s, proc, heard, close = agent_rig(net)
    try:
        w1 = s.liveliness().declare_token(keys.alive_world(1))
        for w in states(3, 1, range(5)):
            s.put(keys.world_state, w.pack())
            time.sleep(0.02)
        assert wait_until(lambda: any(m["episode"] == 1 and m["tick"] == 4 for m in heard))
        w1.undeclare()
        w2 = s.liveliness().declare_token(keys.alive_world(2))
        for w in states(3, 2, range(3, 6)):  # ticks 0..2 of episode 2 never came
            s.put(keys.world_state, w.pack())
            time.sleep(0.02)
        assert wait_until(lambda: any(m["episode"] == 2 and m["tick"] == 3 for m in heard))
        answered = [(m["episode"], m["tick"]) for m in heard if m["schema"] == "hunt.setpoint/2"]
        assert answered[-3:] == [(2, 3), (2, 4), (2, 5)]
        assert all(m["incarnation"] == proc.me for m in heard)
        w2.undeclare()
    finally:
        close()


def test_a_backing_off_agent_says_done_at_once(net):
    """Probe 5: an agent that backed off sent nothing, so every round waited 40 ms for it."""
    keys, s, proc, heard, close = agent_rig(net)
    try:
        c = s.liveliness().declare_token(keys.alive_coordinator(5))
        w = s.liveliness().declare_token(keys.alive_world(1))
        assert wait_until(lambda: proc.coordinator_alive)
        proc.no_planning_until = time.monotonic() + 100  # a slow turn a moment ago
        s.put(keys.world_state, states(3, 1, [0])[0].pack())
        assert wait_until(lambda: any(m["schema"] == "hunt.claim/2" for m in heard))
        done, = [m for m in heard if m["schema"] == "hunt.claim/2"]
        assert (done["op"], done["priority"], done["round"], done["episode"]) == ("done", [0, 0], 0, 1)
        for t in (c, w):
            t.undeclare()
    finally:
        close()


def planning_state(episode: int) -> WorldState:
    """Tick 0 of a generated static arena in which agent 0 plans."""
    from agent.hunter import Hunter

    for seed in range(50):
        world = replace(Simulator(generate("static", 30, 3, seed)).state(), episode=episode)
        if Hunter(0).prepare(world).mode == "plan":
            return world
    raise AssertionError("no arena in which agent 0 plans at once")


@pytest.mark.parametrize("overrides, early", [({"plan_ahead": True}, True), ({}, True), ({"setpoint_wait": 1.0}, False)],
                         ids=["plan_ahead", "past_setpoint_wait", "within_setpoint_wait"])
def test_a_planners_setpoint_does_not_wait_for_a_slow_turn(net, overrides, early):
    """A real-time planner's setpoint does not wait for a turn that comes after `setpoint_wait` (2 ms): it flies
    the plan held when the round began (none here: the encirclement law), and the plan the round books is
    flown on the next tick. With plan_ahead it goes out before the turn is asked for. A slow coordinator delays
    the next plan, not the drone. Waiting longer than the turn takes, the setpoint follows the answer."""
    keys, s, proc, heard, close = agent_rig(net, Params().with_overrides(overrides))
    answered: list = []

    def answer(query):
        time.sleep(0.04)  # a slow coordinator, within the agent's 80 ms
        answered.append(time.monotonic())
        op = ClaimOp.unpack(query.payload.to_bytes())
        query.reply(query.key_expr, Grant(op.round, True, (), ((0, 1), (0, 2), (1, 0)), op.episode, 5).pack())

    queryable = s.declare_queryable(keys.turn(0), answer)
    heard_at: list = []
    timed = s.declare_subscriber(keys.setpoint(0), lambda smp: heard_at.append(time.monotonic()))
    tokens = [s.liveliness().declare_token(keys.alive_coordinator(5)), s.liveliness().declare_token(keys.alive_world(1))]
    try:
        assert wait_until(lambda: proc.coordinator_alive)
        world = planning_state(1)
        s.put(keys.world_state, world.pack())
        assert wait_until(lambda: heard_at and answered and any(m.get("op") == "done" for m in heard)
                          and any(m["schema"] == "hunt.setpoint/2" for m in heard))
        assert (heard_at[0] < answered[0]) == early
        assert [m["op"] for m in heard if m["schema"] == "hunt.claim/2"] == ["claim", "done"]  # it planned, and booked
        setpoints = [m for m in heard if m["schema"] == "hunt.setpoint/2"]
        assert len(setpoints) == 1 and setpoints[0]["mode"] == ("encircle" if early else "plan")
        assert proc.late_setpoints == (1 if early and "plan_ahead" not in overrides else 0)
        s.put(keys.world_state, replace(world, tick=1).pack())  # between planning ticks: the booked plan is flown
        assert wait_until(lambda: any(m["schema"] == "hunt.setpoint/2" and m["tick"] == 1 for m in heard))
        assert [m["mode"] for m in heard if m["schema"] == "hunt.setpoint/2"] == [setpoints[0]["mode"], "plan"]
        assert len(answered) == 1
    finally:
        for t in tokens:
            t.undeclare()
        timed.undeclare()
        queryable.undeclare()
        close()


def test_a_late_setpoint_goes_out_once():
    """LateSetpoint: before its time nothing is made and the caller steers; after it, exactly the one made is
    sent and returned; one that fails to be made leaves the caller to steer, with a warning."""
    from agent.process import LateSetpoint

    made, sent = [], []
    early = LateSetpoint(time.perf_counter() + 10.0, lambda: made.append(1) or "late", sent.append)
    assert early.settle() is None and not made and not sent
    late = LateSetpoint(time.perf_counter() - 1.0, lambda: "late", sent.append)
    assert wait_until(lambda: sent)
    assert late.settle() == "late" and sent == ["late"]

    def broken():
        raise ValueError("no scene")

    failed = LateSetpoint(time.perf_counter(), broken, sent.append)
    time.sleep(0.05)
    assert failed.settle() is None and sent == ["late"]


def test_a_lost_answer_costs_a_lockstep_tick_half_a_second_not_ten(net):
    """Probe 6: one lost message stalled a lockstep round for 10 s; now the world asks again."""
    from world.process import WorldProcess

    keys = Keys(prefix())
    agent = net()
    token = agent.liveliness().declare_token(keys.alive_agent(0, 7, FP))
    skipped = []

    def answer(sample):
        w = WorldState.unpack(sample.payload.to_bytes())
        if w.tick == 3 and not skipped:
            skipped.append(w.tick)  # this answer is "lost"
            return
        agent.put(keys.setpoint(0), Setpoint(0, w.tick, 1.0, 0.0, 0.0, 1.0, "encircle", w.episode, 7).pack())

    sub = agent.declare_subscriber(keys.world_state, answer)
    sim = Simulator(generate("static", 0, 1, 0))
    with WorldProcess(net(), keys, sim, lockstep=True, hold=0.0, time_limit=1.0, resend_after=0.3) as proc:
        stop = Stop()
        assert proc.wait_for_agents([0], stop, 5.0)
        started = time.monotonic()
        summary = proc.run(stop)
        took = time.monotonic() - started
    sub.undeclare()
    token.undeclare()
    assert skipped == [3] and summary["resent_states"] == 1 and math.isclose(summary["sim_time"], 1.0)
    assert took < 0.3 + 2.0 and summary["aborted"] is None


def test_a_hover_of_an_earlier_episode_that_comes_before_its_agents_token_is_late_not_dropped(net):
    """A world started under a hovering swarm: a hover setpoint of the last episode can beat its agent's token."""
    from world.process import WorldProcess

    keys = Keys(prefix())
    agent = net()
    sim = Simulator(generate("static", 0, 1, 0))
    with WorldProcess(net(), keys, sim, lockstep=True, hold=0.0, time_limit=1.0) as proc:
        hover = Setpoint(0, 40, 0.0, 0.0, 0.0, 1.0, "hover", proc.episode - 1, 7).pack()
        assert wait_until(lambda: agent.put(keys.setpoint(0), hover) or len(proc.waiting) > 0, 5.0)
        token = agent.liveliness().declare_token(keys.alive_agent(0, 7, FP))
        assert wait_until(lambda: len(proc.waiting) == 0 and proc.late > 0, 5.0)
        assert proc.drops.count == 0
        late = proc.late
        stranger = Setpoint(3, 40, 0.0, 0.0, 0.0, 1.0, "hover", proc.episode - 1, 9).pack()  # nobody vouches for it
        agent.put(keys.setpoint(3), stranger)
        assert wait_until(lambda: len(proc.waiting) == 1, 5.0)
        time.sleep(proc.waiting.patience + 0.1)
        token.undeclare()  # the next token event finds it waited in vain
        assert wait_until(lambda: proc.drops.count == 1, 5.0) and proc.late == late


def test_a_world_told_nothing_ends_the_episode_on_the_ring_the_agents_hellos_say(net, monkeypatch, caplog):
    """`--capture auto`: the criterion is the accepted agents' `ring_turn`; with no hello, the turned ring and
    one warning line."""
    import world.process as wp

    monkeypatch.setattr(wp, "HELLO_WAIT", 0.5)
    keys = Keys(prefix())
    agent = net()
    for ring_turn, said in ((False, True), (True, True), (False, False)):
        hello = Hello(0, 7, "test", flat_fields(Params(ring_turn=ring_turn)))
        sim = Simulator(generate("static", 0, 1, 0))
        with wp.WorldProcess(net(), keys, sim, lockstep=True, hold=0.0, time_limit=1.0, turning=None) as proc:
            assert proc.referee.turning is False  # not judged yet
            token = agent.liveliness().declare_token(keys.alive_agent(0, 7, hello.fingerprint))
            if said:
                assert wait_until(lambda: agent.put(keys.hello(0), hello.pack()) or proc.agents.hello_of(0), 5.0)
            caplog.clear()
            assert proc.wait_for_agents([0], Stop(), 10.0)
            token.undeclare()
        assert proc.referee.turning is (ring_turn if said else True)
        assert proc.referee.scorer.turning is proc.referee.turning
        assert ("no agent's hello" in caplog.text) is not said


# --- the real processes ------------------------------------------------------------------------------------

def test_a_world_restarted_three_times_plans_and_captures_each_episode_as_a_fresh_one(tmp_path):
    """Probe 1 end to end: one coordinator and five agents, four worlds one after the other (lockstep). The
    agents fly the paper's fixed slots; each world, told nothing, learns that from their hellos."""
    tag = prefix()
    ep = f"unixsock-stream/{tmp_path}/r.sock"
    r = router(ep)
    flags = ["--mode", "client", "--connect", ep, "--no-multicast-scouting", "--prefix", tag]
    scenario = ["--obstacles", "10", "--seed", "0"]
    procs = [subprocess.Popen(HUNT + ["coordinator", "--lockstep", *flags], cwd=ROOT)]
    fixed = ["--param", "ring_turn=false"]
    procs += [subprocess.Popen(HUNT + ["agent", "--id", str(i), "--lockstep", *flags, *fixed], cwd=ROOT) for i in range(5)]
    try:
        code, ref, err = hunt("sim", "--inprocess", "--json", *scenario, *fixed)
        assert code == 0, err
        episodes = []
        for _ in range(4):
            code, got, err = hunt("world", "--lockstep", "--wait-coordinator", *scenario, *flags)
            assert code == 0, err[-2000:]
            episodes.append(got)
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(timeout=20)
        r.close()
    assert len({e["episode"] for e in episodes}) == 4
    assert ref["capture_criterion"] == "fixed"
    for got in episodes:
        assert {k: got[k] for k in SAME} == {k: ref[k] for k in SAME}
        assert got["mode_share"].get("plan", 0) > 0 and got["resent_states"] == 0 and got["refused"] == []
        assert all(not c for c in got["drops"].values()), got["drops"]
    assert leftovers(tag) == []


def finish(proc, listener) -> tuple[dict, str]:
    """The summary and stderr of a swarm of `start_swarm`."""
    listener.close()
    out, _ = proc.communicate(timeout=240)
    err = proc.stderr_path.read_text()
    assert proc.returncode == 0, err[-2000:]
    return json.loads(out.strip().splitlines()[-1]), err


@pytest.mark.slow
def test_a_second_agent_with_the_same_id_and_a_second_coordinator_refuse_themselves(tmp_path):
    """Probe 3: two tokens on one key merged; the world took the first setpoint of a tick, the radio the last."""
    tag, endpoint, proc, listener = start_swarm(tmp_path, "--obstacles", "10", "--seed", "0", "--hold", "4")
    flags = ["--mode", "client", "--connect", endpoint, "--no-multicast-scouting", "--prefix", tag]
    assert wait_until(lambda: listener.time > 1.0, 60)
    dups = [subprocess.run(HUNT + [*cmd, *flags], capture_output=True, text=True, cwd=ROOT, timeout=60)
            for cmd in (["agent", "--id", "2"], ["coordinator"])]
    summary, err = finish(proc, listener)
    assert leftovers(tag) == []
    for d, says in zip(dups, ("hunt agent: error: agent 2 is already running", "hunt coordinator: error: a coordinator is already running")):
        assert d.returncode == 1 and d.stderr.strip().count("\n") == 0 and d.stderr.startswith(says), d.stderr
    who = [e["who"] for e in summary["refused"]]
    assert sorted(who) == ["agent 2", "coordinator"] and all("second incarnation" in e["reason"] for e in summary["refused"])
    assert summary["captured"] and summary["collisions"] == 0 and summary["membership"] == []
    assert "Traceback" not in err


@pytest.mark.slow
def test_an_agent_with_other_parameters_is_refused_naming_the_parameter(tmp_path):
    """Probe 4: an agent started with --param v_max=1.2 flew a path other than the one booked for it."""
    tag, endpoint, proc, listener = start_swarm(tmp_path, "--obstacles", "10", "--seed", "0", "--external-agent", "4")
    flags = ["--mode", "client", "--connect", endpoint, "--no-multicast-scouting", "--prefix", tag]
    odd = subprocess.Popen(HUNT + ["agent", "--id", "4", "--param", "v_max=1.2", *flags], cwd=ROOT,
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        summary, err = finish(proc, listener)
    finally:
        odd.terminate()
        odd_err = odd.communicate(timeout=20)[1]
    assert leftovers(tag) == []
    refused, = summary["refused"]
    assert refused["who"] == "agent 4" and refused["reason"] == "v_max=1.2 (the swarm's 1.5)"
    assert "agent 4 is refused by the swarm (v_max=1.2 (the swarm's 1.5))" in odd_err
    assert odd_err.count("refused by the swarm") == 1
    assert summary["captured"] and summary["collisions"] == 0 and set(summary["agent_capture_times"]) == {"0", "1", "2", "3"}


@pytest.mark.slow
def test_one_silent_agent_costs_the_others_one_deadline_not_one_per_round(tmp_path):
    """Probe 5: a frozen agent made every round wait 40 ms for it until its token went (the 1 s lease)."""
    tag = prefix()
    out = tmp_path / "silent.mcap"
    code, summary, err = hunt("sim", "--json", "--prefix", tag, "--obstacles", "10", "--seed", "0",
                              "--inject", "stop:agent:0@2s+0.8s", "--record", str(out))
    assert code == 0 and summary["captured"] and summary["collisions"] == 0, err[-2000:]
    from tools import recording

    rounds = [RoundRecord.from_dict(m.message) for m in recording.read_messages(str(out)) if m.topic == f"{tag}/coordinator/round"]
    skips = [why for r in rounds for a, why in r.skipped if a == 0]
    assert skips.count("silent") <= 2 and skips.count("quiet") >= 3  # skipped at once after the first deadline
