import json
import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from agent import hunter as hunter_module
from agent.dynamics import MAX_TILT_DEG, acceleration_to_setpoint, max_acceleration, setpoint_to_acceleration
from agent.encircle import EncirclementLaw
from agent.hunter import Hunter
from agent.params import Params
from agent.safety import safe_input
from coordinator.table import ReservationTable
from tools.cli import main
from tools.episode import run_mpc
from world import generator as sc
from world import scenario_file
from world.messages import Ring, WorldState

EXAMPLES = "examples/scenarios"


def run(path_or_kind, m=None, seed=None, **params):
    s = scenario_file.load(path_or_kind) if m is None else sc.generate(path_or_kind, m, 5, seed)
    return run_mpc(s, Params().with_overrides(params)).summary


@pytest.mark.parametrize("kind, m, seed", [("static", 10, 0), ("static", 10, 2), ("moving", 10, 1)])
def test_collision_free_capture_on_fixed_seeds(kind, m, seed):
    s = run(kind, m, seed)
    assert s["captured"], s
    assert s["collisions"] == 0 and s["min_obstacle_clearance"] > 0 and s["min_agent_clearance"] > 0


def test_an_agent_stuck_behind_a_neighbour_settled_on_its_slot_plans_around_it():
    # static-50 seed 3011: agent 2's way to its slot passes agent 3's; agent 3, settled, never plans, and the
    # smaller id used to wait for the larger to plan: pressed against it for 20 s, not captured in 30 s
    s = run("static", 50, 3011)
    assert s["captured"] and s["collisions"] == 0, s


def test_planners_queued_behind_an_agent_the_simultaneity_term_holds_go_round_it():
    # static-50 seed 28236: agent 0, settled 0.4 m off the ring (the planners' radial errors hold it there),
    # stands in the way of three planners; the joint prediction had it move in as they came, so their plans
    # waited for it and it for them, for 25 s. Predicted with the planners held, it stays, and they go round.
    # Found with the slots fixed; a ring that may turn lets the three in beside it either way
    s = run("static", 50, 28236, ring_turn=False)
    assert s["captured"] and s["collisions"] == 0, s
    assert not run("static", 50, 28236, hold_planners=False, ring_turn=False)["captured"]
    assert run("static", 50, 28236)["clean"]


def test_two_planners_pressed_together_in_a_neck_the_worse_ranked_gives_way():
    # static-50 seed 29191: agents 2 and 4 meet at the 0.05 m gap above a 0.56 m neck, each pushing south at
    # full tilt; the safety layer holds both at rest (the leader can slide towards the neck only by closing
    # on the follower, the follower cannot back off that way without closing on an obstacle), for good.
    # Agent 4 now backs off from agent 2 after 1 s of it, and agent 2 goes through
    s = run("static", 50, 29191)
    assert s["captured"] and s["collisions"] == 0 and s["min_agent_clearance"] >= 0.049, s
    assert not run("static", 50, 29191, give_way=False)["captured"]


def _pressed(speed_of_0=0.0, target=(10.0, 10.0)):
    """Agents 0 and 1 side by side at the 0.05 m gap, both at rest (agent 0's speed given), the target far."""
    states = np.zeros((2, 6))
    states[0, 0:4] = (5.0, 5.0, speed_of_0, 0.0)
    states[1, 0:2] = (5.45, 5.0)
    return WorldState(7, 0.7, (15.0, 15.0), Ring(1.0, 0.1, math.radians(15)), np.array(target), np.zeros(2),
                      np.zeros(2), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.arange(2), states, np.full(2, 0.2))


def test_give_way_the_larger_id_backs_off_a_stopped_neighbour_until_there_is_room():
    import agent.hunter as hunter_module

    world, push = _pressed(), np.array([-2.0, 0.0])  # agent 1 pushes into agent 0
    follower, leader = Hunter(1), Hunter(0)
    follower._blocked = leader._blocked = hunter_module.GIVE_WAY_TICKS
    assert np.array_equal(leader._give_way(world, 0, -push), -push)  # the better-ranked one never gives way
    away = follower._give_way(world, 1, push)
    assert away[0] > 0 and abs(away[1]) < 1e-12 and np.hypot(*away) == pytest.approx(0.5 * Params().a_max)
    assert follower._giving_way == (0, 7 + 20)
    world.agent_states[1, 0] = 5.45 + hunter_module.GIVE_WAY_ROOM  # room enough: its own input again
    assert np.array_equal(follower._give_way(world, 1, push), push) and follower._giving_way is None
    held_only_briefly = Hunter(1)
    held_only_briefly._blocked = hunter_module.GIVE_WAY_TICKS - 1
    assert np.array_equal(held_only_briefly._give_way(_pressed(), 1, push), push)
    moving = Hunter(1)
    moving._blocked = hunter_module.GIVE_WAY_TICKS
    assert np.array_equal(moving._give_way(_pressed(speed_of_0=0.2), 1, push), push)  # a leader under way: no
    at_ring = Hunter(1)  # pressed together at the ring the world takes the assignment again: no
    at_ring._blocked = hunter_module.GIVE_WAY_TICKS
    assert np.array_equal(at_ring._give_way(_pressed(target=(5.2, 6.0)), 1, push), push)


def test_the_planners_book_around_an_encircling_path_predicted_with_the_planners_held():
    # agent 0 where the radial errors of two far agents hold it (3 m off the ring each); the joint law has
    # all three come in, agent 0 too; held, the two stay out, and agent 0's path stays where it is
    p = Params()
    law = EncirclementLaw.build(3, p.weights, replace(p.drone, dt=p.dt_plan))
    held_off = -law.k_other[0, 0] * 6.0 / law.k_self[0, 0]
    target, states = np.array([7.5, 7.5]), np.zeros((3, 6))
    for i, (r, a) in enumerate([(1.0 + held_off, 0.0), (4.0, 2 * math.pi / 3), (4.0, 4 * math.pi / 3)]):
        states[i, 0:2] = target + r * np.array([math.cos(a), math.sin(a)])
    world = WorldState(0, 0.0, (15.0, 15.0), Ring(1.0, 0.1, math.radians(15)), target, np.zeros(2), np.zeros(2),
                       np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.arange(3), states, np.full(3, 0.2))
    fc = Hunter(0).prepare(world).forecast
    start = fc.grid.cell_of(states[0:1, 0:2])[0]
    held, joint = fc.claim_cells(0, frozenset({0})), fc.agent_cells(0)
    assert (held == start).all()
    assert start[0] - joint[-1][0] >= 2 and (joint[:, 1] == start[1]).all()  # in along the x axis
    assert np.array_equal(fc.claim_cells(0, frozenset({0, 1, 2})), joint)  # no planner: the joint path
    assert fc.claim_cells(7, frozenset({0})) is None
    off = Hunter(0, Params(hold_planners=False)).prepare(world).forecast
    assert np.array_equal(off.claim_cells(0, frozenset({0})), joint)


def test_agents_cut_off_by_a_gap_the_grid_closes_get_through_it():
    # static-50 seed 9023: a fence of obstacles round the target whose gaps (~0.6-0.8 m) the grid closes at
    # hard_margin; every plan found no way but through an obstacle's cells and the agents hovered for 30 s
    s = run("static", 50, 9023)
    assert s["captured"] and s["collisions"] == 0, s
    assert s["min_obstacle_clearance"] >= 0.049


def test_a_planner_the_grid_walls_in_encircles_instead_of_braking_in_place(monkeypatch):
    # static-50 seed 9083 (before 5acc3e4 sent its agents another way): two agents whose grid had no way out
    # even at rescue_margin braked in place for 30 s; encircling (beta and the safety layer guarding) they slid
    # through the gap the grid cannot see. Here an agent at rest plans (an obstacle lies on its way) and finds
    # no path: it must fly the encirclement law through the safety layer, not hover
    target, states = np.array([7.5, 7.5]), np.zeros((1, 6))
    states[0, 0:2] = (3.0, 7.5)
    world = WorldState(0, 0.0, (15.0, 15.0), Ring(1.0, 0.1, math.radians(15)), target, np.zeros(2), np.zeros(2),
                       np.array([[5.0, 7.5]]), np.zeros((1, 2)), np.array([0.5]), np.arange(1), states, np.full(1, 0.2))
    hunter = Hunter(0)
    intent = hunter.prepare(world)
    assert intent.mode == "plan"
    monkeypatch.setattr(hunter_module.planner, "plan", lambda *args, **kwargs: None)
    setpoint = hunter.act(world, intent, ReservationTable()).setpoint
    u, _ = safe_input(Hunter._encircle(world, intent.forecast, 0), intent.forecast.safety_scene(), 0, {})
    roll, pitch, _ = acceleration_to_setpoint(u)
    assert setpoint.mode == "encircle" and (setpoint.roll, setpoint.pitch) == (roll, pitch)
    assert pitch > 5.0  # towards the slot at full tilt, where braking from rest would give none


@pytest.mark.parametrize("plan_ahead", [True, False])
def test_with_plan_ahead_a_plan_is_flown_from_the_tick_after_the_round_that_made_it(plan_ahead):
    # in real time a planner's setpoint then never waits for its turn (tests/test_protocol.py)
    target, states = np.array([7.5, 7.5]), np.zeros((1, 6))
    states[0, 0:2] = (3.0, 7.5)
    world = WorldState(0, 0.0, (15.0, 15.0), Ring(1.0, 0.1, math.radians(15)), target, np.zeros(2), np.zeros(2),
                       np.array([[5.0, 7.5]]), np.zeros((1, 2)), np.array([0.5]), np.arange(1), states, np.full(1, 0.2))
    hunter, table = Hunter(0, Params(plan_ahead=plan_ahead)), ReservationTable()
    first = hunter.act(world, hunter.prepare(world), table)
    booked, = table.claims(0)  # it planned in this round either way
    assert first.setpoint.mode == ("encircle" if plan_ahead else "plan")  # plan_ahead: no plan made before it
    later = replace(world, tick=1, time=0.1)
    second = hunter.act(later, hunter.prepare(later), ReservationTable())
    assert second.setpoint.mode == "plan" and np.array_equal(second.path, hunter.cache.get(
        world, hunter.assignment(world), hunter.params).grid.center(booked.cells))  # the plan booked at tick 0


def test_during_its_round_a_planner_still_holds_the_plan_an_earlier_round_made():
    # a realtime setpoint past setpoint_wait flies Hunter.held from a timer thread while the round runs
    # (agent/process.py): until the new plan is booked, that is the last planning tick's plan, flown 2 ticks on
    target, states = np.array([7.5, 7.5]), np.zeros((1, 6))
    states[0, 0:2] = (3.0, 7.5)
    world = WorldState(0, 0.0, (15.0, 15.0), Ring(1.0, 0.1, math.radians(15)), target, np.zeros(2), np.zeros(2),
                       np.array([[5.0, 7.5]]), np.zeros((1, 2)), np.array([0.5]), np.arange(1), states, np.full(1, 0.2))
    hunter = Hunter(0)
    hunter.act(world, hunter.prepare(world), ReservationTable())
    made = hunter.held
    assert made is not None and made[0] == 0
    later = replace(world, tick=2, time=0.2)  # the next planning tick (plan_every = 2)
    intent = hunter.prepare(later)
    flown_meanwhile = []

    class SlowTable(ReservationTable):
        def turn(self, *a):
            flown_meanwhile.append((hunter.held, hunter.fly(later, intent, hunter.held)))
            return super().turn(*a)

    hunter.plan_round(later, intent, SlowTable())
    (held, action), = flown_meanwhile
    assert held is made and action.setpoint.mode == "plan" and np.array_equal(action.path, made[1])
    assert hunter.held[0] == 2  # the round's own plan, flown from the next tick


def test_an_agent_whose_speed_estimate_is_beyond_the_envelope_never_sends_more_than_the_attitude_limit():
    # a mocap pose after an occlusion can make the velocity estimate jump: braking -k v from 2.6 m/s asks for
    # 3.6 m/s^2, the QP's polygon grows to hold it, and the setpoint is that answer scaled to 15 deg combined
    target, states = np.array([7.5, 7.5]), np.zeros((1, 6))
    states[0, 0:4] = (3.0, 3.0, -1.9, -1.8)
    world = WorldState(0, 0.0, (15.0, 15.0), Ring(1.0, 0.1, math.radians(15)), target, np.zeros(2), np.zeros(2),
                       np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.arange(1), states, np.full(1, 0.2))
    hunter = Hunter(0)
    intent = hunter.prepare(world)
    setpoint = hunter.act(world, intent, ReservationTable()).setpoint
    u, _ = safe_input(Hunter._encircle(world, intent.forecast, 0), intent.forecast.safety_scene(), 0, {})
    assert np.hypot(*u) > 1.3 * max_acceleration()  # the case: the layer's answer is beyond the limit
    assert math.hypot(setpoint.roll, setpoint.pitch) == pytest.approx(MAX_TILT_DEG, abs=1e-9)
    sent = setpoint_to_acceleration(setpoint.roll, setpoint.pitch)
    assert np.allclose(sent, u * max_acceleration() / np.hypot(*u))  # its direction kept


def test_simultaneity_cost_brings_the_agents_in_together():
    # the paper's Figs. 1-2: target (3, 2), r_d = 1 m, one agent far behind
    with_ks = run(f"{EXAMPLES}/fig1.toml")
    without = run(f"{EXAMPLES}/fig1.toml", k_s=0)
    spread = lambda s: max(s["agent_capture_times"].values()) - min(s["agent_capture_times"].values())
    assert with_ks["captured"] and without["captured"]
    assert spread(with_ks) <= 0.5
    assert spread(without) >= 3.0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["circling_target", "moving_target"])
def test_a_moving_target_is_encircled_and_followed(name):
    s = run_mpc(scenario_file.load(f"{EXAMPLES}/{name}.toml"), hold=10.0).summary
    assert s["captured"] and s["collisions"] == 0
    assert s["held_in_ring"] >= 0.9


def test_episodes_are_deterministic():
    a = run("static", 20, 4)
    b = run("static", 20, 4)
    a.pop("wall_time"), b.pop("wall_time")
    assert a == b


def test_a_written_scenario_reruns_the_same_episode(tmp_path, capsys):
    out = tmp_path / "s.toml"
    assert main(["scenario", "--scenario", "moving", "--obstacles", "15", "--seed", "5", "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["sim", "--inprocess", "--scenario", "moving", "--obstacles", "15", "--seed", "5", "--json"]) == 0
    from_seed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert main(["sim", "--inprocess", "--scenario-file", str(out), "--json"]) == 0
    from_file = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("captured", "capture_time", "path_length", "min_agent_separation", "min_obstacle_clearance", "collisions"):
        assert from_seed[key] == from_file[key]


def test_json_line_has_the_promised_fields(capsys):
    assert main(["sim", "--inprocess", "--obstacles", "10", "--seed", "0", "--json"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    d = json.loads(line)
    for key in ("captured", "capture_time", "agent_capture_times", "path_length", "min_agent_separation",
                "min_obstacle_clearance", "collisions", "agents", "obstacles", "method", "seed", "sim_time"):
        assert key in d
    assert d["agents"] == 5 and d["obstacles"] == 10 and d["method"] == "mpc" and d["seed"] == 0


def test_plot_is_written(tmp_path):
    out = tmp_path / "hunt.png"
    assert main(["sim", "--inprocess", "--scenario-file", f"{EXAMPLES}/fig1.toml", "--plot", str(out)]) == 0
    assert out.stat().st_size > 10_000


def test_malformed_scenario_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[arena]\nsize = [15, 15]\n[target]\nposition = [5, 5]\n[[agents]]\nposition = [1, 1]\n[[obstacles]]\nposition = [3, 3]\nradius = -1\n')
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "sim", "--inprocess", "--scenario-file", str(bad)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.toml" in lines[0] and "obstacles[0].radius" in lines[0]
    assert "Traceback" not in proc.stderr


def test_unknown_param_is_a_clear_error(capsys):
    assert main(["sim", "--inprocess", "--param", "k_z=3"]) == 2
    assert "unknown parameter 'k_z'" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("name", ["u_trap", "wall_gap"])
def test_hard_hand_made_cases_capture_without_collision(name):
    s = run(f"{EXAMPLES}/{name}.toml")
    assert s["captured"] and s["collisions"] == 0, s


@pytest.mark.slow
def test_a_dense_arena_captures_without_collision():
    s = run("static", 50, 1)
    assert s["captured"] and s["collisions"] == 0, s


PAPER = dict(connectivity=4, plan_goal="target", beta_mode="replace", safety_layer=False, tracker="spline", plan_every=1,
             hold_planners=False, k_u=1.5, ring_turn=False)  # the slower law: with beta alone the faster one grazes more (docs/gains.md)


@pytest.mark.parametrize("kind, m, seed", [("static", 10, 0), ("moving", 10, 2)])
def test_the_papers_variant_still_hunts(kind, m, seed):
    # 4-connected planner, the target's cell as the goal, beta alone when active, no safety layer, the spline tracker,
    # the slots fixed
    s = run(kind, m, seed, **PAPER)
    assert s["captured"] and s["capture_criterion"] == "fixed", s
    assert s["mode_share"].get("beta", 0) < 0.2


@pytest.mark.parametrize("bad", ["connectivity=5", "k_s=abc", "cell=-1", "safety_layer=maybe", "plan_goal=center",
                                 "evasion_starts=2.5", "evasion_starts=-1", "plan_every=0", "plan_every=31"])
def test_bad_param_values_are_one_clear_error(bad, capsys):
    assert main(["sim", "--inprocess", "--param", bad]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hunt: error: --param")


@pytest.mark.parametrize("argv, flag", [
    (["sim", "--inprocess", "--hold", "-5"], "--hold"),  # was taken as 0
    (["sim", "--inprocess", "--hold", "nan"], "--hold"),  # was taken as the time limit
    (["sim", "--min-gap", "nan"], "--min-gap"),
    (["world", "--dt", "0"], "--dt"),
    (["world", "--time-limit", "-3"], "--time-limit"),
    (["world", "--alpha", "inf"], "--alpha"),
    (["coordinator", "--lease", "-1"], "--lease"),
    (["agent", "--id", "0", "--stale-after", "abc"], "--stale-after"),
    (["replay", "x.mcap", "--speed", "0"], "--speed"),
    (["acl", "--agents", "0", "--out", "x"], "--agents"),
    (["acl", "--agents", "2", "--port", "70000", "--out", "x"], "--port"),
])
def test_a_bad_number_on_the_command_line_is_refused_with_its_flag_named(argv, flag, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"hunt {argv[0]}: error: argument {flag}"), err
    assert "Traceback" not in "\n".join(err)


def test_an_external_agent_the_scenario_lacks_is_one_error_line(capsys):
    assert main(["sim", "--agents", "5", "--external-agent", "5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["hunt: error: --external-agent 5: the scenario's agents are 0..4"]


def test_unwritable_plot_fails_before_the_episode(tmp_path, capsys):
    assert main(["sim", "--inprocess", "--plot", str(tmp_path / "missing" / "x.png")]) == 2
    assert "cannot write" in capsys.readouterr().err


def test_a_silent_drone_does_what_the_firmware_does_and_a_held_one_brakes_no_harder_than_the_limit():
    import numpy as np

    from agent.dynamics import WATCHDOG_LEVEL_S, WATCHDOG_STOP_S, max_acceleration
    from agent.messages import Setpoint
    from world.sim import Simulator

    sim = Simulator(sc.generate("static", 0, 2, 0))
    push = {i: Setpoint(i, 0, 0.0, 10.0, 0.0, 1.0) for i in (0, 1)}  # +x at 10 deg
    for _ in range(10):
        sim.step(push)
    speeds = {0: [], 1: []}
    for k in range(round(WATCHDOG_STOP_S / sim.dt) + 1):  # agent 0 silent, agent 1 held (its bridge hovers it)
        sim.step({}, hover=frozenset({1}))
        for i, a in enumerate(sim.agent_ids):
            speeds[int(a)].append(float(sim.agents[i, 2]))
        if k == round(WATCHDOG_LEVEL_S / sim.dt) - 2:
            assert sim.inputs[0, 0] > 1.0  # still its last command
    level = round(WATCHDOG_LEVEL_S / sim.dt) + 10  # its attitude lag settled
    assert speeds[0][-1] == pytest.approx(speeds[0][level], abs=1e-3) and speeds[0][-1] > speeds[0][0]  # levelled: drifts on
    assert list(sim.agent_ids) == [1] and sim.falls == [(pytest.approx(3.0, abs=0.11), 0)]  # motors off after 2 s: gone
    held = np.array(speeds[1])
    assert abs(held[-1]) < 0.1 and np.max(-np.diff(held)) / sim.dt < max_acceleration()  # braked, within the limit


@pytest.mark.parametrize("every, ahead", [(1, False), (2, False), (2, True)])
def test_a_planner_plans_on_planning_ticks_only_and_flies_its_plan_in_between(monkeypatch, every, ahead):
    turns, planning = [], []
    asked = ReservationTable.turn

    def turn(self, round_id, agent_id, priority):
        turns.append((round_id, agent_id))
        return asked(self, round_id, agent_id, priority)

    def observe(world, intent, action):
        if action.setpoint.mode == "plan":
            planning.append((int(world.tick), int(intent.priority[1]), action.path.copy()))

    monkeypatch.setattr(ReservationTable, "turn", turn)
    run_mpc(sc.generate("moving", 30, 5, 3), Params().with_overrides({"plan_every": every, "plan_ahead": ahead}), time_limit=15.0,
            observe=observe)
    planned = {(tick, a) for tick, a in turns}
    ticks = {(tick, a): path for tick, a, path in planning}
    on = [(tick, a) for tick, a in ticks if (tick - 1, a) in ticks]  # planning on from the tick before
    assert len(on) > 20
    for tick, a in on:
        fresh = tick % every == 0
        assert ((tick, a) in planned) == fresh
        new = (tick - int(ahead)) % every == 0  # plan_ahead: a plan is flown from the tick after it was made
        assert new or np.array_equal(ticks[tick, a], ticks[tick - 1, a])  # the plan made a tick ago, flown on
