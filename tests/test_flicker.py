"""benchmarks/flicker.py: a reversal of a planning agent's input for a tick or two and back is counted, nothing
else is."""

import importlib.util
from pathlib import Path

import numpy as np

from agent.params import Params
from tools.episode import run_mpc
from world.generator import generate

_spec = importlib.util.spec_from_file_location("flicker", Path(__file__).parents[1] / "benchmarks" / "flicker.py")
flicker = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(flicker)

E, W, N = np.array([1.0, 0.0]), np.array([-1.0, 0.0]), np.array([0.0, 1.0])


def test_at_one_tick_only_a_reversal_for_one_tick_and_back_is_a_flicker():
    assert flicker.flickers([E, W, E], 1) == 1
    assert flicker.flickers([E, W, E, W, E], 1) == 3  # dithering: every inner tick
    assert flicker.flickers([E, W, W, E], 1) == 0  # turned round for two ticks: a decision, not a flicker
    assert flicker.flickers([E, E, W, W], 1) == 0  # turned round once
    assert flicker.flickers([E, N, E], 1) == 0  # a quarter turn is not a reversal
    assert flicker.flickers([E, None, W, E], 1) == 0  # not planning in between: no three ticks to compare


def test_by_default_a_reversal_for_two_ticks_counts_once_too():
    # an agent that plans every other tick and flies its plan in between flickers for two ticks
    assert flicker.flickers([E, W, W, E]) == 1
    assert flicker.flickers([E, W, E]) == 1
    assert flicker.flickers([E, W, W, W, E]) == 0  # three ticks: a decision
    assert flicker.flickers([E, W, N, E]) == 0  # not the same way back for both ticks


def test_a_path_heads_along_its_first_move():
    assert np.allclose(flicker.heading(np.array([[0.0, 0.0], [0.0, 0.0], [0.5, 0.0]])), E)
    assert flicker.heading(np.zeros((5, 2))) is None  # staying put has no heading


def test_observe_sees_every_agents_action_and_changes_nothing():
    scenario = generate("static", 10, 5, 3)
    seen = []
    watched = run_mpc(scenario, Params(), observe=lambda w, intent, action: seen.append((w.tick, action.setpoint.agent_id)))
    plain = run_mpc(scenario, Params())
    ticks = {t for t, _ in seen}
    assert len(seen) == 5 * len(ticks) and {a for _, a in seen} == {0, 1, 2, 3, 4}
    assert watched.summary["captured"]
    assert {k: v for k, v in watched.summary.items() if k != "wall_time"} == {k: v for k, v in plain.summary.items() if k != "wall_time"}
