"""The angle assignment's basis (world/basis.py): taken when the hunters change and again when the hunt is
jammed at the ring."""

from __future__ import annotations

import math

import numpy as np

from agent.params import Params
from tools.episode import run_mpc
from world import basis as wb
from world.generator import generate
from world.messages import Ring

RING = Ring(2.0, 0.1, math.radians(15))
TARGET = np.array([5.0, 5.0])


def on_ring(angles_deg, radius: float = 2.0) -> np.ndarray:
    a = np.radians(angles_deg)
    return TARGET + radius * np.stack([np.cos(a), np.sin(a)], axis=1)


def run(b: wb.Basis, positions, seconds: float, velocities=None, members=(0, 1, 2, 3, 4)) -> list[int]:
    """The basis tick after each 0.1 s tick, the agents at `positions` with `velocities` (default still)."""
    states = np.hstack([positions, np.zeros_like(positions) if velocities is None else velocities])
    out = []
    for k in range(int(round(seconds / 0.1))):
        b.update(members, k, 0.1 * k, states, TARGET, np.zeros(2), RING)
        out.append(b.tick)
    return out


def test_the_basis_is_taken_when_the_hunters_change():
    b = wb.Basis()
    far = TARGET + np.array([[6.0, 0.0], [0.0, 6.0], [-4.0, 0.0], [0.0, -4.0], [3.0, 3.0]])
    assert run(b, far, 1.0) == [0] * 10
    assert np.array_equal(b.agent_positions, far)
    b.update((0, 1, 2, 3), 10, 1.0, np.hstack([far[:4], np.zeros((4, 2))]), TARGET, np.zeros(2), RING)
    assert b.tick == 10 and len(b.agent_positions) == 4 and b.retaken == 0


def test_a_hunt_jammed_at_the_ring_takes_the_basis_again_after_jam_s_and_no_sooner():
    b = wb.Basis()
    jammed = on_ring([0, 72, 144, 216, 250])  # all at the radius, two agents in one slot's neighbourhood
    ticks = run(b, jammed, 2 * wb.JAM_S + 0.15)
    first = int(round(wb.JAM_S / 0.1)) + 1  # the jam is first seen at tick 1, after the basis of tick 0
    assert ticks[:first] == [0] * first and ticks[first] == first  # taken JAM_S after that
    assert ticks[first + first - 1] == 2 * first - 1 and b.retaken == 2  # and again if it lasts
    assert np.array_equal(b.agent_positions, jammed)


def test_a_hunt_captured_or_with_an_agent_away_from_the_ring_or_still_moving_keeps_its_basis():
    captured = on_ring([0, 72, 144, 216, 288])
    b = wb.Basis()
    assert run(b, captured, 2 * wb.JAM_S) == [0] * int(round(2 * wb.JAM_S / 0.1))
    one_out = on_ring([0, 72, 144, 216, 250])
    one_out[4] = TARGET + (2.0 + wb.JAM_BAND + 0.1) * np.array([math.cos(1.0), math.sin(1.0)])
    b = wb.Basis()
    assert run(b, one_out, 2 * wb.JAM_S) == [0] * int(round(2 * wb.JAM_S / 0.1)) and b.retaken == 0
    moving_on = np.zeros((5, 2))
    moving_on[4] = [0.0, wb.JAM_SPEED + 0.05]  # the fifth still on its way round
    b = wb.Basis()
    assert run(b, on_ring([0, 72, 144, 216, 250]), 2 * wb.JAM_S, moving_on)[-1] == 0 and b.retaken == 0


def test_twenty_agents_an_agent_behind_its_neighbours_is_let_into_the_ring_by_the_basis_taken_again(monkeypatch):
    """Static-10 seed 20010, 20 agents: one agent ends on the far side of its neighbours from its slot and never
    gets past them while the assignment stays the one of the start; with the basis taken again once the hunt
    is jammed, the ring is captured with no collision. The jam was found with the slower encirclement law
    (`k_u` 1.5, the default until 2026-12-24) and the slots fixed, which this test keeps: with 0.5, or with a
    ring that may turn, the agent gets past on its own."""
    sc = generate("static", 10, 20, 20010)
    slower = Params().with_overrides({"k_u": 1.5, "ring_turn": False})
    ep = run_mpc(sc, slower)
    assert ep.summary["captured"] and ep.summary["collisions"] == 0
    monkeypatch.setattr(wb, "JAM_S", math.inf)
    ep = run_mpc(sc, slower)
    assert not ep.summary["captured"] and ep.summary["collisions"] == 0
