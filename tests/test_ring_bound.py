"""benchmarks/ring_bound.py: the arena's bound on capture, on arenas whose answer is known."""

import importlib.util
import math
from pathlib import Path

import numpy as np

from world.scenario import Obstacle, Scenario, Target

_spec = importlib.util.spec_from_file_location("ring_bound", Path(__file__).parents[1] / "benchmarks" / "ring_bound.py")
ring_bound = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ring_bound)


def arena(obstacles=()):
    starts = tuple((7.5 + 3 * math.cos(a), 7.5 + 3 * math.sin(a)) for a in 2 * np.pi * np.arange(5) / 5 + 0.3)
    return Scenario((15.0, 15.0), Target((7.5, 7.5)), starts, tuple(obstacles), time_limit=10.0)


def test_reach_time_is_the_bang_bang_time():
    assert ring_bound.reach_time(0.0, 1.5, 2.6) == 0.0
    assert math.isclose(ring_bound.reach_time(0.2, 1.5, 2.6), math.sqrt(2 * 0.2 / 2.6))
    # 1.5 m/s reached after 1.5 / 2.6 s and 0.43 m, the rest at 1.5 m/s
    assert math.isclose(ring_bound.reach_time(3.0, 1.5, 2.6), 1.5 / 2.6 + (3.0 - 1.5 ** 2 / 5.2) / 1.5)


def test_an_empty_arena_allows_capture_from_when_the_agents_can_arrive():
    times, fixed, turning = ring_bound.clear_ticks(arena(), 1.5, 2.6)
    first = ring_bound.reach_time(3.0 - 1.1, 1.5, 2.6)
    assert math.isclose(times[0], math.ceil(first / 0.1 - 1e-9) * 0.1)
    assert times[-1] == 10.0 and fixed.all() and turning.all()


def test_an_obstacle_on_a_slot_closes_the_fixed_ring_but_not_a_turning_one():
    on_slot = Obstacle((8.5, 7.5), 0.45)  # within 0.29 m of all of slot 0's region (+-15 deg, +-0.1 m): < 0.45 + 0.2
    _, fixed, turning = ring_bound.clear_ticks(arena([on_slot]), 1.5, 2.6)
    assert not fixed.any() and turning.all()
    ring = Obstacle((7.5, 7.5), 1.2)  # the whole band
    _, fixed, turning = ring_bound.clear_ticks(arena([ring]), 1.5, 2.6)
    assert not fixed.any() and not turning.any()


def test_a_moving_obstacle_opens_the_slot_when_it_has_gone():
    passing = Obstacle((8.5, 7.5), 0.45, (0.0, 0.2))  # leaves slot 0 northwards
    times, fixed, _ = ring_bound.clear_ticks(arena([passing]), 1.5, 2.6)
    assert not fixed[0] and fixed[-1]
    opened = times[np.argmax(fixed)]
    # the region's southern corner (r 1.1, -15 deg: (8.56, 7.22)) is the first point 0.65 m from the centre, at
    # 1.74 s (the agents can be there from 1.6 s)
    assert math.isclose(opened, 1.8)
    assert fixed[times >= opened].all()


def test_a_hold_counts_a_point_only_while_it_stays_clear_that_long():
    passing = Obstacle((8.5, 4.0), 0.45, (0.0, 0.5))  # covers all of slot 0's region from 6.4 s until 7.7 s
    times, fixed, _ = ring_bound.clear_ticks(arena([passing]), 1.5, 2.6)
    _, held, _ = ring_bound.clear_ticks(arena([passing]), 1.5, 2.6, hold=3.0)
    closes = int(np.argmin(fixed))
    opens = closes + int(np.argmax(fixed[closes:]))
    assert fixed[:closes].all() and not fixed[closes:opens].any() and fixed[opens:].all()
    assert math.isclose(times[closes], 6.4) and math.isclose(times[opens], 7.7)
    assert held[: closes - 30].all() and not held[closes - 30: opens].any() and held[opens:].all()  # 3 s before


def test_the_longest_window_is_the_longest_run_of_possible_ticks():
    passing = Obstacle((8.5, 4.0), 0.45, (0.0, 0.5))  # slot 0 closed from 6.4 s to 7.7 s (3 s earlier with a hold)
    times, fixed, _ = ring_bound.clear_ticks(arena([passing]), 1.5, 2.6)
    _, held, _ = ring_bound.clear_ticks(arena([passing]), 1.5, 2.6, hold=3.0)
    assert math.isclose(times[0], 1.6)
    assert math.isclose(ring_bound.longest_window(fixed), 4.8)  # 1.6 s to 6.4 s, longer than 7.7 s to 10 s
    assert math.isclose(ring_bound.longest_window(held), 2.4)  # 7.7 s to 10 s: the first run now ends at 3.4 s
    assert ring_bound.longest_window(np.zeros(5, dtype=bool)) == 0.0


def test_a_held_turn_must_stay_possible_through_the_whole_run():
    on_slot = Obstacle((8.5, 7.5), 0.45)  # closes slot 0 for good: the fixed ring never, some turn always
    times, fixed, per_theta = ring_bound.clear_ticks(arena([on_slot]), 1.5, 2.6, thetas=True)
    assert per_theta.shape == (len(times), 144) and not fixed.any() and not per_theta[:, 0].any()
    assert math.isclose(ring_bound.longest_held_window(per_theta), len(times) * 0.1)
    # the possible turn moves from one to another: every tick has one, no one turn lasts more than 3 ticks
    moving = np.array([[1, 0], [1, 0], [0, 1], [0, 1], [0, 1]], dtype=bool)
    assert math.isclose(ring_bound.longest_window(moving.any(axis=1)), 0.5)
    assert math.isclose(ring_bound.longest_held_window(moving), 0.3)


def test_a_gap_narrows_what_counts_as_clear():
    post = Obstacle((8.5, 7.5), 0.05)  # on slot 0's centre: its region reaches 0.29 m from it
    _, fixed0, _ = ring_bound.clear_ticks(arena([post]), 1.5, 2.6)  # 0.29 >= 0.05 + 0.2: a contact-free point
    _, fixed1, _ = ring_bound.clear_ticks(arena([post]), 1.5, 2.6, gap=0.1)  # 0.29 < 0.35
    assert fixed0.all() and not fixed1.any()


def test_the_command_line_writes_the_table_and_the_json(tmp_path, monkeypatch, capsys):
    out = tmp_path / "bound.json"
    monkeypatch.setattr("sys.argv", ["ring_bound.py", "--obstacles", "10", "--episodes", "2", "--seed", "3",
                                     "--mpc", "--workers", "1", "--json", str(out)])
    ring_bound.main()
    table = capsys.readouterr().out.splitlines()
    assert table[0].startswith("| obstacles |") and "MPC: agents in the ring" in table[0]
    assert table[2].startswith("| 10 | 100 / 100 |")
    (row,) = __import__("json").loads(out.read_text())
    assert row["obstacles"] == 10 and row["episodes"] == 2 and 0 < row["share_fixed"] <= row["share_turning"] <= 1
    assert 0 <= row["mpc_in_ring_mean"] <= 5 and abs(sum(row["mpc_missing"].values()) - 1) < 1e-9
    assert set(row["window_at_least_fixed"]) == {"1", "2", "4"} and row["longest_window_fixed_mean"] > 4
    assert row["window_at_least_fixed"]["4"] == 1.0 and row["mpc_clean_with_window"]["4"] == row["mpc_clean"]
    assert row["mpc_clean_without_window"] is None and 0 <= row["mpc_clean"] <= 1
    assert row["window_at_least_turning"]["4"] == 1.0 and row["longest_window_turning_mean"] >= row["longest_window_fixed_mean"]
