"""A ring that may turn (agent/formation.py) and its capture criterion (world/scoring.py), scored beside eq. 9's."""

import math
from dataclasses import replace

import numpy as np

from agent import formation
from agent.encircle import slot_angles
from world.messages import Ring, WorldState
from world.referee import Referee
from world.scenario import Scenario, Target
from world.scoring import Scorer, ring_membership, turned_ring_membership

TARGET = np.array([7.5, 7.5])


def world(angles, radius=1.0, obstacles=np.zeros((0, 2)), radii=np.zeros(0), velocities=None):
    states = np.zeros((len(angles), 6))
    states[:, 0:2] = TARGET + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return WorldState(0, 0.0, (15.0, 15.0), Ring(1.0, 0.1, math.radians(15)), TARGET, np.zeros(2), np.zeros(2),
                      obstacles, np.zeros_like(obstacles) if velocities is None else velocities, radii,
                      np.arange(len(angles)), states, np.full(len(angles), 0.2))


def test_a_turned_ring_counts_only_in_the_turned_criterion():
    slots = slot_angles(5)
    assert ring_membership(world(slots)).all() and turned_ring_membership(world(slots))
    turned = world(slots + 0.4)  # the whole ring 23 deg round: not eq. 9's slots, but a ring
    assert not ring_membership(turned).any() and turned_ring_membership(turned)
    bent = slots + 0.4
    bent[2] += math.radians(32)  # one agent more than 2 eps_phi out of the turned formation
    assert not turned_ring_membership(world(bent))
    doubled = slots.copy()
    doubled[1] = doubled[0] + 0.05  # two agents in one slot
    assert not turned_ring_membership(world(doubled))
    assert not turned_ring_membership(world(slots + 0.4, radius=1.2))  # off the ring radially


def test_a_turned_ring_is_clean_when_nothing_touched_an_agent_before_its_capture_and_through_the_hold():
    turned = slot_angles(5) + 0.4  # captured on the turned criterion only, at t = 0
    on_agent = TARGET[None] + np.array([[math.cos(turned[0]), math.sin(turned[0])]])
    for hold, clean in ((0.0, True), (1.0, False)):
        s = Scorer(hold)
        s.update(world(turned))
        s.update(replace(world(turned, obstacles=on_agent, radii=np.array([0.3])), tick=5, time=0.5))  # a contact
        s.update(replace(world(turned), tick=10, time=1.0))
        out = s.summary()
        assert out["captured_turning"] and not out["captured"] and out["collisions"] == 1 and not out["clean_fixed"]
        assert out["clean_turning"] is clean  # the contact came after the capture, but within a 1 s hold


def test_the_papers_clean_capture_counts_collisions_up_to_the_last_agents_first_entry_and_through_the_hold():
    slots = slot_angles(5)
    late = slots.copy()
    late[4] += math.radians(40)  # agent 4 off its slot until t = 1
    apart = slots.copy()
    apart[:4] += math.radians(40)  # then only agent 4 in: every agent has entered, never all at once
    for contact, hold, clean in ((0.5, 0.0, False), (2.0, 0.0, True), (2.0, 1.0, False)):
        s = Scorer(hold)
        for t, angles in ((0.0, late), (0.5, late), (1.0, apart), (2.0, apart), (3.0, apart)):
            on_agent = TARGET[None] + np.array([[math.cos(angles[0]), math.sin(angles[0])]])
            w = world(angles, obstacles=on_agent, radii=np.array([0.3])) if t == contact else world(angles)
            s.update(replace(w, tick=int(10 * t), time=t))
        out = s.summary()
        assert out["capture_time"] is None and out["capture_time_first_entry"] == 1.0 and out["collisions"] == 1
        assert not out["clean"] and out["clean_first_entry"] is clean and out["clean_first_entry_fixed"] is clean


def test_a_turned_rings_first_entry_is_the_latest_agent_in_its_slot_of_one_and_the_same_turn():
    turned = slot_angles(5) + 0.4
    far = turned.copy()
    far[3:] += math.radians(36)  # agents 3, 4 a half spacing round: in a ring turned the other way
    s = Scorer(turning=True)
    s.update(world(far))  # t = 0: agents 0-2 in the 0.4 ring, 3-4 in the 0.4 + 36 deg one
    s.update(replace(world(turned), tick=20, time=2.0))  # t = 2: all five in the 0.4 ring (captured)
    out = s.summary()
    assert out["capture_time_turning"] == 2.0 and out["capture_time_first_entry_turning"] == 2.0
    assert out["agent_capture_times"] == out["agent_capture_times_turning"] == {"0": 0.0, "1": 0.0, "2": 0.0, "3": 2.0, "4": 2.0}
    assert out["agent_capture_times_fixed"] == {"3": 0.0, "4": 0.0}  # 13 deg short of eq. 9's next slots
    assert out["capture_time_first_entry"] == 2.0 and out["capture_time_first_entry_fixed"] is None
    s = Scorer()
    late = turned.copy()
    late[4] += math.radians(40)
    s.update(replace(world(late), time=0.0))  # agent 4 out of the 0.4 ring; 0-3 in it
    s.update(replace(world(late, radius=1.5), tick=10, time=1.0))  # everybody off the ring
    half = late.copy()
    half[4] = turned[4]
    half[:4] += math.radians(40)  # now only agent 4 is in its slot of the 0.4 ring
    s.update(replace(world(half), tick=30, time=3.0))
    out = s.summary()
    assert out["capture_time_turning"] is None and out["capture_time_first_entry_turning"] == 3.0  # per agent, as the paper's


def test_a_turning_swarms_episode_ends_on_the_turned_ring_and_says_so():
    scenario = Scenario((15.0, 15.0), Target(tuple(TARGET)), tuple((1.0, float(y)) for y in range(5)), (), time_limit=10.0)
    turned = slot_angles(5) + 0.4  # a ring on the turned criterion only, from t = 0
    for turning, over in ((True, [False, True]), (False, [False, False])):
        ref = Referee(scenario, hold=0.2, turning=turning)
        ref.start(world(turned))
        assert [ref.update(replace(world(turned), tick=k, time=0.1 * k)) for k in (1, 2)] == over  # ends 0.2 s on
        out = ref.summary(0.0)
        assert out["capture_criterion"] == ("turned" if turning else "fixed")
        assert out["captured_turning"] and not out["captured_fixed"] and out.get("held_in_ring") == (1.0 if turning else None)
        assert out["captured"] is turning  # the headline is the criterion the episode is judged on


def test_the_formation_holds_where_it_is_when_nothing_is_in_the_way():
    base = slot_angles(5)
    assert abs(formation.rotation(world(base + 0.2), base, 0.35, 0.1) - 0.2) < 1e-9
    assert formation.rotation(world(base + 0.2, radius=6.0), base, 0.35, 0.1) == 0.0  # nobody near the ring yet


def test_the_formation_turns_off_an_obstacle_on_a_slot_and_every_agent_agrees():
    base = slot_angles(5)
    w = world(base, obstacles=TARGET[None] + np.array([[1.0, 0.0]]), radii=np.array([0.3]))  # on slot 0
    rot = formation.rotation(w, base, 0.25, 0.1)
    slot0 = TARGET + np.array([math.cos(rot), math.sin(rot)])
    assert np.hypot(*(slot0 - w.obstacle_positions[0])) - 0.3 >= 0.25 - 0.02  # slot 0 cleared (to the 2 deg grid)
    assert abs(rot) <= math.pi / 5 + 1e-9  # by at most half a spacing
    assert formation.rotation(w, base, 0.25, 0.1) == rot  # a pure function of the world state


def test_the_formation_looks_ahead_at_a_moving_obstacle():
    base = slot_angles(5)
    coming = world(base, obstacles=TARGET[None] + np.array([[2.5, 0.0]]), radii=np.array([0.4]), velocities=np.array([[-0.5, 0.0]]))
    assert formation.rotation(coming, base, 0.35, 0.1) != 0.0  # it reaches slot 0 within the look-ahead
    leaving = world(base, obstacles=TARGET[None] + np.array([[2.5, 0.0]]), radii=np.array([0.4]), velocities=np.array([[0.5, 0.0]]))
    assert formation.rotation(leaving, base, 0.35, 0.1) == 0.0
