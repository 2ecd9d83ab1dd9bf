"""benchmarks/way_out.py: the search over the safety layer's own model finds a way out where one exists and
reports none where an obstacle fills a corner."""

import importlib.util
from pathlib import Path

import numpy as np

from agent import safety
from agent.dynamics import Drone, max_acceleration
from agent.safety import SafetyParams, SafetyScene

_spec = importlib.util.spec_from_file_location("way_out", Path(__file__).parents[1] / "benchmarks" / "way_out.py")
way_out = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(way_out)

DRONE, PARAMS, ARENA, R = Drone(a_max=max_acceleration()), SafetyParams(), (15.0, 15.0), 0.2


def scene(agent, obstacle, velocity, radius):
    return SafetyScene(np.array([[*agent, 0, 0, 0, 0]], dtype=float), np.array([R]), np.array([obstacle], dtype=float),
                       np.array([velocity], dtype=float), np.array([radius]), ARENA, PARAMS, DRONE)


def test_the_search_slips_out_sideways_where_the_evasion_from_rest_does_not():
    # backed against the west wall, an obstacle coming head-on (tests/test_safety.py's case)
    s = scene((R + 0.1, 7.5), (R + 0.1 + R + 1.5, 7.5), (-0.5, 0.0), 0.5)
    hard = safety.hard_constraints(s, 0)
    _, from_rest = safety.evasion(s, 0, hard, np.zeros(2), [np.zeros((safety.EVASION_SEGMENTS, 2))])
    assert from_rest < 0 <= way_out.best_margin(s, 0, hard)


def test_the_search_finds_no_way_out_of_a_corner_an_obstacle_sweeps():
    s = scene((R + 0.06, R + 0.06), (R + 0.06 + 1.2, R + 0.06 + 1.2), (-1.0, -1.0), 1.2)
    margin = way_out.best_margin(s, 0, safety.hard_constraints(s, 0))
    assert -np.inf < margin < 0


def test_the_verdicts():
    assert way_out.verdict({"search": -0.01, "flown": -0.05}) == "no way out on the model"
    assert way_out.verdict({"search": 0.03, "flown": -0.05}) == "missed a way out"
    assert way_out.verdict({"search": 0.03, "flown": -1e-9}) == ""
