"""Every decoder of the protocol, fed garbage, random maps and mutated messages (hypothesis): the only error is
MessageError, and whatever it accepts is within the bounds of its schema. Then the bounds one by one (probe 6 of
issue 13), the simulator's clamp, and the roster (duplicates, fingerprints)."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from agent.dynamics import MAX_TILT_DEG
from agent.messages import ClaimOp, Hello, Roster, Setpoint, Status, fingerprint, flat_fields
from agent.params import Params
from agent.planner import Claim
from coordinator.messages import Decision, Grant, RoundRecord
from tools.radio import STATES, RadioStatus
from world.generator import generate
from world.messages import Poses, WorldState, read_summary, summary_message
from world.sim import Simulator
from world.wire import WAIT, MessageError, Waiting, pack

FAST = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def world_state() -> WorldState:
    from dataclasses import replace

    return replace(Simulator(generate("static", 5, 3, 1)).state(), episode=7)


def samples() -> dict:
    """name -> (decoder, a valid message as a map)."""
    w = world_state()
    hello = Hello(2, 11, "0.1.0+abc", {"v_max": 1.5, "plan_goal": "slot", "safety_layer": True, "footprint": 1}, 7)
    rec = RoundRecord(7, 3, 9, (0, 1), ((0, 0), (1, 1)), (Decision(1, "turn", 0.5, 1.5, True),), ((2, "silent"),),
                      (Claim(1, (1, 1), np.array([[1, 2], [2, 2]])),), True, 4, {"world/state": 2})
    grant = Grant(3, True, (Claim(1, (1, 1), np.array([[1, 2], [2, 2]])),), ((0, 0), (1, 1)), 7, 9)
    return {
        "setpoint": (Setpoint.unpack, Setpoint(1, 3, 2.0, -3.0, 0.0, 1.0, "plan", 7, 11).to_dict()),
        "claim": (ClaimOp.unpack, ClaimOp("claim", 3, 1, (1, 1), ((1, 2), (2, 2)), 7, 11, 0.25).to_dict()),
        "status": (Status.unpack, Status(1, 3, "plan", 1.2, ((1.0, 2.0),), 3.5, 7, 11, {"world/state": 1}).to_dict()),
        "hello": (Hello.unpack, msgpack.unpackb(hello.pack())),
        "grant": (Grant.unpack, msgpack.unpackb(grant.pack())),
        "round": (RoundRecord.unpack, rec.to_dict()),
        "world": (WorldState.unpack, w.to_dict()),
        "poses": (Poses.unpack, msgpack.unpackb(Poses(3, {"cf1": (1.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0)}, 7, {"cf1": (0.5, 0.0, 1.0, 0.0)}).pack())),
        "radio status": (RadioStatus.unpack, msgpack.unpackb(RadioStatus((("cf1", 0, "flying", True), ("cf2", 1, "landed", False))).pack())),
        "summary": (read_summary, msgpack.unpackb(summary_message({"captured": True, "sim_time": 8.7, "seed": 0}, 7))),
    }


SAMPLES = samples()
NAMES = sorted(SAMPLES)
scalars = st.one_of(st.none(), st.booleans(), st.integers(min_value=-2**63, max_value=2**64 - 1),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12), st.binary(max_size=12))
trees = st.recursive(scalars, lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=6), kids, max_size=4),
                     max_leaves=12)


def decode(name: str, data: bytes):
    """The decoder's answer: a message, or None for a MessageError; any other exception fails the test."""
    try:
        out = SAMPLES[name][0](data)
    except MessageError:
        return None
    assert_within_bounds(name, out)
    return out


def decode_map(name: str, d: dict):
    """`decode` of a map hypothesis drew (one msgpack cannot pack, e.g. an int beyond 64 bits, is skipped)."""
    try:
        payload = pack(d)
    except (OverflowError, ValueError):
        return None
    return decode(name, payload)


def assert_within_bounds(name: str, m) -> None:
    if name == "setpoint":
        assert abs(m.roll) <= MAX_TILT_DEG and abs(m.pitch) <= MAX_TILT_DEG and m.yaw_rate == 0 and 0 <= m.height <= 3
    elif name == "claim":
        assert m.priority[1] == m.agent_id and m.priority[0] in (0, 1) and (m.op == "claim") == bool(m.cells)
        assert all(0 <= x <= 9999 for c in m.cells for x in c) and 0 <= m.round < 2**31
    elif name == "world":
        for a in (m.agent_states, m.obstacle_positions, m.obstacle_radii, m.target_position):
            assert np.all(np.isfinite(a))
        assert np.all(np.diff(m.agent_ids) > 0) and np.all(m.obstacle_radii > 0) and m.basis_tick <= m.tick
        assert len(m.agent_ids) == len(m.agent_states) == len(m.basis_agent_positions)
    elif name == "poses":
        assert all(len(p) == 7 and all(math.isfinite(x) for x in p) for p in m.bodies.values())
        assert set(m.motion) <= set(m.bodies) and all(abs(v) <= 50 for mo in m.motion.values() for v in mo)
    elif name == "radio status":
        assert all(0 <= i <= 999 and s in STATES and isinstance(h, bool) and len(n) <= 64 for n, i, s, h in m.drones)
    elif name == "grant":
        assert all(c.priority[0] in (0, 1) for c in m.claims)


@pytest.mark.parametrize("name", NAMES)
def test_valid_messages_decode(name):
    assert decode(name, pack(SAMPLES[name][1])) is not None


@pytest.mark.parametrize("name", NAMES)
@FAST
@given(data=st.binary(max_size=300))
def test_random_bytes_are_a_message_error_or_a_message(name, data):
    decode(name, data)


@pytest.mark.parametrize("name", NAMES)
@FAST
@given(data=st.data())
def test_random_maps_of_the_right_schema_are_refused_or_within_bounds(name, data):
    """The schema's own field names (and a stranger), every value random."""
    fields = sorted(k for k in SAMPLES[name][1] if k != "schema") + ["stranger"]
    d = data.draw(st.dictionaries(st.sampled_from(fields), trees, max_size=len(fields)))
    d["schema"] = SAMPLES[name][1]["schema"]
    decode_map(name, d)


@pytest.mark.parametrize("name", NAMES)
@FAST
@given(data=st.data())
def test_a_mutated_field_is_refused_or_within_bounds(name, data):
    d = dict(SAMPLES[name][1])
    field = data.draw(st.sampled_from(sorted(k for k in d if k != "schema")))
    d[field] = data.draw(trees)
    decode_map(name, d)


@pytest.mark.parametrize("name", NAMES)
def test_a_missing_field_is_refused(name):
    d = SAMPLES[name][1]
    for field in d:
        if field != "schema" and not (name == "summary" and field not in ("episode", "captured", "sim_time")):
            assert decode(name, pack({k: v for k, v in d.items() if k != field})) is None, field


@pytest.mark.parametrize("name", ["setpoint", "claim", "status", "world", "round"])
@FAST
@given(data=st.data())
def test_a_nested_number_out_of_place_is_refused_or_within_bounds(name, data):
    """Deep mutations: one number anywhere in the message replaced by an extreme value."""
    d = msgpack.unpackb(pack(SAMPLES[name][1]))
    paths = list(_numbers(d))
    if not paths:
        return
    path = data.draw(st.sampled_from(paths))
    value = data.draw(st.sampled_from([math.nan, math.inf, -1e300, 1e300, -1, 2**62, 10**4, 16.0, True, "3"]))
    target = d
    for k in path[:-1]:
        target = target[k]
    target[path[-1]] = value
    decode_map(name, d)


def _numbers(node, path=()):
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _numbers(v, path + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _numbers(v, path + (i,))
    elif isinstance(node, (int, float)) and not isinstance(node, bool):
        yield path


# --- the bounds, one by one (probe 6) ------------------------------------------------------------------------

@pytest.mark.parametrize("field, value", [("roll", 15.01), ("pitch", -20.0), ("yaw_rate", 1.0), ("height", 10.0),
                                          ("roll", math.nan), ("tick", -1), ("id", 1000), ("tick", 2.0), ("mode", "fly"),
                                          ("episode", 2**53), ("incarnation", "1")])
def test_a_setpoint_beyond_what_a_drone_flies_is_refused(field, value):
    d = dict(SAMPLES["setpoint"][1], **{field: value})
    with pytest.raises(MessageError):
        Setpoint.unpack(pack(d))


@pytest.mark.parametrize("change", [
    {"round": 2**62}, {"priority": [-1, 5]}, {"priority": [1, 5]}, {"priority": [2, 1]}, {"cells": [[1, 10**4]]},
    {"cells": [[1, -1]]}, {"cells": [[1, 2, 3]]}, {"cells": [[0, 0]] * 513}, {"cell": 0.0}, {"op": "done"},
])
def test_a_claim_op_out_of_bounds_is_refused(change):
    with pytest.raises(MessageError):
        ClaimOp.unpack(pack(dict(SAMPLES["claim"][1], **change)))


def test_a_world_state_out_of_bounds_is_refused():
    good = SAMPLES["world"][1]

    def bad(**change):
        d = msgpack.unpackb(pack(good))
        for path, value in change.items():
            node = d
            *head, last = path.split("__")
            for k in head:
                node = node[k]
            node[last] = value
        with pytest.raises(MessageError):
            WorldState.unpack(pack(d))

    bad(agents__id=[2, 1, 0])  # not ascending
    bad(agents__id=[0, 0, 1])
    bad(arena=[0.0, 10.0])
    bad(obstacles__radius=[-1.0] * len(good["obstacles"]["radius"]))
    bad(target__velocity=[1e3, 0.0])
    bad(target__position=[math.nan, 1.0])
    bad(basis__tick=good["tick"] + 1)
    bad(ring__eps_r=5.0)  # wider than the ring
    bad(tick=True)


def test_poses_are_validated():
    for body in ([0, 0, 0, 0, 0, 0, 0], [1e4, 0, 0, 0, 0, 0, 1], [0, 0, 0, 0, 0, 1], [0, 0, math.nan, 0, 0, 0, 1]):
        with pytest.raises(MessageError):
            Poses.unpack(pack({"schema": "hunt.poses/2", "episode": 1, "tick": 0, "bodies": {"cf1": body}, "motion": {}}))
    ok = [1.0, 0, 1.0, 0, 0, 0, 1]
    assert Poses.unpack(pack({"schema": "hunt.poses/2", "episode": 1, "tick": 0, "bodies": {"cf1": ok}, "motion": {}})).bodies
    for motion in ({"cf1": [11.0, 0, 0, 0]}, {"cf1": [0, 0, math.nan, 0]}, {"cf2": [0, 0, 0, 0]}, {"cf1": [0, 0, 0]}):
        with pytest.raises(MessageError):
            Poses.unpack(pack({"schema": "hunt.poses/2", "episode": 1, "tick": 0, "bodies": {"cf1": ok}, "motion": motion}))


def test_radio_statuses_are_validated():
    good = {"name": "cf1", "id": 0, "state": "flying", "hunting": True}
    for bad in ({"state": "dancing"}, {"id": 5000}, {"id": -1}, {"hunting": 1}, {"name": "x" * 65}, {"id": 1.0}):
        with pytest.raises(MessageError):
            RadioStatus.unpack(pack({"schema": "hunt.radio_status/1", "drones": [dict(good, **bad)]}))
    with pytest.raises(MessageError):
        RadioStatus.unpack(pack({"schema": "hunt.radio_status/1", "drones": [good] * 65}))


def test_the_simulator_clamps_what_a_drone_cannot_fly():
    def pushed(sp):
        sim = Simulator(generate("static", 0, 1, 0))
        sim.step({0: sp})
        return sim.agents[0, 4:6].copy(), sim.clamped

    limit, n = pushed(Setpoint(0, 0, 0.0, MAX_TILT_DEG, 0.0, 1.0))
    beyond, clamped = pushed(Setpoint(0, 0, 0.0, 40.0, 0.0, 1.0))
    assert n == 0 and clamped == 1 and np.array_equal(limit, beyond)
    spinning, clamped = pushed(Setpoint(0, 0, 0.0, MAX_TILT_DEG, 90.0, 1.0))
    assert clamped == 1 and np.array_equal(limit, spinning)  # yaw is held: the attitude acts as with yaw rate 0
    level, clamped = pushed(Setpoint(0, 0, math.nan, math.nan, 0.0, 1.0))
    assert clamped == 1 and np.allclose(level, pushed(Setpoint(0, 0, 0.0, 0.0, 0.0, 1.0))[0])
    corner, clamped = pushed(Setpoint(0, 0, 12.0, -12.0, 0.0, 1.0))  # each axis within, 17 deg together
    assert clamped == 1 and np.hypot(*corner) == pytest.approx(np.hypot(*limit)) and corner[0] == pytest.approx(corner[1])


# --- who is who ------------------------------------------------------------------------------------------------

def hello(agent, inc, **params):
    return Hello(agent, inc, "0.1.0+abc", flat_fields(Params().with_overrides(params)))


def test_the_first_incarnation_of_an_id_counts_and_a_second_is_a_duplicate():
    r = Roster()
    fp = hello(0, 1).fingerprint
    assert not r.appeared(3, 200, fp)
    assert r.appeared(3, 100, fp)  # a second one, even if older by its clock: the first seen keeps its place
    assert r.bound(3) == 200 and r.accepted(3, 200) and not r.accepted(3, 100)
    assert r.elder(3, 200) == 100  # (two that start at once: the younger refuses itself)
    r.gone(3, 200)
    assert r.bound(3) == 100


def test_the_swarms_fingerprint_is_the_majoritys_and_the_odd_member_is_refused_naming_the_parameter():
    r = Roster()
    hellos = [hello(a, 10 + a) for a in range(4)] + [hello(4, 14, v_max=1.2)]
    for h in hellos:
        r.appeared(h.agent_id, h.incarnation, h.fingerprint)
        assert r.hello(h) is None
    assert r.reference() == hellos[0].fingerprint
    assert r.accepted_names() == {0, 1, 2, 3}
    assert r.why_refused(4) == "v_max=1.2 (the swarm's 1.5)"
    assert r.hello(hello(5, 99)) == WAIT  # its token may be on its way
    two = Roster()
    for h in (hellos[4], hellos[0]):  # a tie: the earliest's fingerprint
        two.appeared(h.agent_id, h.incarnation, h.fingerprint)
    assert two.accepted_names() == {4}


def test_who_is_bound_and_the_swarms_fingerprint_follow_every_token_once_asked():
    r = Roster()
    swarm, odd = hello(0, 1).fingerprint, hello(0, 1, v_max=1.2).fingerprint
    assert r.bound(0) is None and r.reference() is None  # asked before anything is alive
    r.appeared(0, 10, odd)
    assert r.bound(0) == 10 and r.reference() == odd and r.accepted(0)
    for a in (1, 2):
        r.appeared(a, 20 + a, swarm)
    assert r.reference() == swarm and not r.accepted(0) and r.accepted_names() == {1, 2}
    r.appeared(0, 5, swarm)  # a second incarnation: the first keeps its place
    assert r.bound(0) == 10
    r.gone(0, 10)
    assert r.bound(0) == 5 and r.accepted(0, 5) and r.accepted_names() == {0, 1, 2}
    r.gone(1, 21)
    r.gone(2, 22)
    r.gone(0, 5)
    assert r.bound(0) is None and r.reference() is None and r.accepted_names() == set()


OTHER_VALUE = {"plan_goal": "target", "beta_mode": "replace", "connectivity": 4, "spline_start": "not-a-knot",
               "tracker": "spline"}  # where a nudged value is not allowed


def test_a_fingerprint_covers_the_version_and_every_parameter():
    p = flat_fields(Params())
    assert len(p) == len(Params.names())
    for name, value in p.items():  # every parameter, nested groups (weights, beta, safety, ...) too, changes it
        if name in OTHER_VALUE or isinstance(value, bool):
            other = OTHER_VALUE.get(name, not value)
        else:
            other = value + 1 if isinstance(value, int) else value * 1.1 + 0.01
        changed = flat_fields(Params().with_overrides({name: other}))
        assert changed[name] != value and fingerprint("1", changed) != fingerprint("1", p), name
    assert fingerprint("1", p) == fingerprint("1", dict(reversed(list(p.items()))))
    assert fingerprint("1", p) != fingerprint("2", p) != fingerprint("1", dict(p, k_s=0.0))
    with pytest.raises(MessageError):  # a hello must say its true fingerprint
        Hello.unpack(pack(dict(SAMPLES["hello"][1], fingerprint="0" * 16)))


def test_waiting_messages_are_retried_then_dropped():
    w = Waiting(patience=1.0, room=2)
    assert w.hold("a", 0.0) == [] and w.hold("b", 0.5) == [] and w.hold("c", 0.6) == ["a"]
    taken = []
    assert w.retry(lambda item: taken.append(item) if item == "b" else WAIT, 0.9) == []
    assert taken == ["b"] and len(w) == 1 and w.next_expiry() == 1.6  # when the oldest left ("c") is due
    assert w.expired(1.7) == ["c"] and len(w) == 0 and w.next_expiry() is None
