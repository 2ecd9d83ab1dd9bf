"""hunt bench and the ORCA baseline: small benches write well-formed rows, the same seed gives the same rows,
ORCA captures in the open and goes round an obstacle, bad input is one error line before anything runs."""

import csv
import json
import math

import numpy as np
import pytest

from agent.orca import OrcaSwarm, circumscribed_polygon
from tools import bench, bench_report, paper
from tools.cli import main
from tools.episode import run_mpc, run_orca
from world import generator as sc
from world.sim import Simulator

SMALL = ["bench", "--scenario", "static", "--obstacles", "10", "--episodes", "2", "--method", "mpc,orca"]


def _rows(path):
    return json.loads(path.read_text())


def _without_wall_time(rows):
    return [{k: v for k, v in r.items() if k not in bench_report.WALL_TIME_FIELDS} for r in rows]


@pytest.fixture(scope="module")
def small_bench(tmp_path_factory):
    d = tmp_path_factory.mktemp("bench")
    assert main(SMALL + ["--workers", "1", "--json", str(d / "a.json"), "--csv", str(d / "a.csv"), "--log", str(d / "a.jsonl")]) == 0
    return d


def test_small_bench_writes_well_formed_rows(small_bench):
    rows = _rows(small_bench / "a.json")
    assert [(r["scenario"], r["obstacles"], r["method"]) for r in rows] == [("static", 10, "mpc"), ("static", 10, "orca")]
    for r in rows:
        assert set(r) == set(bench_report.ROW_FIELDS)
        assert r["episodes"] == 2 and 0 <= r["success_rate"] <= 1
        assert r["collisions"] == r["collisions_agent"] + r["collisions_obstacle"] + r["collisions_wall"]
        if r["success_rate"] > 0:
            assert r["capture_time_mean"] > 0 and r["capture_time_std"] >= 0 and r["path_length_mean"] > 0
        assert r["min_agent_separation"] > 0 and r["min_gap"] == sc.DEFAULT_MIN_GAP
    with open(small_bench / "a.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert len(table) == 2 and list(table[0]) == list(bench_report.ROW_FIELDS)
    for r, c in zip(rows, table):
        assert c["method"] == r["method"] and float(c["success_rate"]) == r["success_rate"]
        assert int(c["collisions"]) == r["collisions"]
    episodes = [json.loads(line) for line in (small_bench / "a.jsonl").read_text().splitlines()]
    assert sorted((e["method"], e["seed"]) for e in episodes) == [("mpc", 0), ("mpc", 1), ("orca", 0), ("orca", 1)]


def test_agents_sets_how_many_hunt_in_every_generated_episode(tmp_path):
    out, log = tmp_path / "n.json", tmp_path / "n.jsonl"
    assert main(["bench", "--scenario", "static", "--obstacles", "0", "--episodes", "2", "--method", "mpc,orca", "--agents", "8",
                 "--workers", "1", "--json", str(out), "--log", str(log)]) == 0
    assert [(r["method"], r["agents"]) for r in _rows(out)] == [("mpc", 8), ("orca", 8)]
    episodes = [json.loads(line) for line in log.read_text().splitlines()]
    assert len(episodes) == 4 and {(e["agents"], len(e["agent_capture_times"])) for e in episodes if e["captured"]} == {(8, 8)}
    assert any(e["captured"] for e in episodes)


def test_same_seed_same_rows_whatever_the_worker_count(small_bench, tmp_path):
    assert main(SMALL + ["--workers", "2", "--json", str(tmp_path / "b.json")]) == 0
    assert _without_wall_time(_rows(tmp_path / "b.json")) == _without_wall_time(_rows(small_bench / "a.json"))


def test_episode_k_is_the_same_scenario_for_both_methods(small_bench):
    episodes = [json.loads(line) for line in (small_bench / "a.jsonl").read_text().splitlines()]
    names = {(e["method"], e["seed"]): e["scenario"] for e in episodes}
    assert names[("mpc", 0)] == names[("orca", 0)] == "static-10-s0"
    assert names[("mpc", 1)] == names[("orca", 1)] == "static-10-s1"


def test_another_seed_gives_other_rows(small_bench, tmp_path):
    assert main(SMALL[:-2] + ["--method", "orca", "--seed", "5", "--workers", "1", "--json", str(tmp_path / "c.json")]) == 0
    orca = [r for r in _rows(small_bench / "a.json") if r["method"] == "orca"]
    assert _without_wall_time(_rows(tmp_path / "c.json")) != _without_wall_time(orca)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_orca_captures_without_obstacles(seed):
    s = run_orca(sc.generate("static", 0, 5, seed)).summary
    assert s["captured"] and s["method"] == "orca" and s["collisions"] == 0
    assert s["capture_time"] < 15


def test_orca_goes_round_a_static_obstacle_and_past_a_moving_one():
    one = sc.Obstacle(position=(7.5, 7.5), radius=0.8)
    base = dict(arena=(15.0, 15.0), target=sc.Target(position=(12.0, 7.5)), agents=((3.0, 7.5),), ring=sc.ring_for(1))
    straight = run_orca(sc.Scenario(**base, obstacles=()))
    blocked = run_orca(sc.Scenario(**base, obstacles=(one,)))
    assert straight.summary["captured"] and blocked.summary["captured"]
    assert blocked.summary["collisions"] == 0 and blocked.summary["min_obstacle_clearance"] > 0
    assert blocked.summary["path_length"] > straight.summary["path_length"] + 0.1
    crossing = sc.Obstacle(position=(7.5, 3.0), radius=0.5, velocity=(0.0, 0.5))
    swarm = OrcaSwarm(Simulator(sc.Scenario(**base, obstacles=(one, crossing))).state())
    assert list(swarm.moving) == [1] and swarm.count == 2  # the moving one is an RVO2 agent, the still one a polygon


def test_circumscribed_polygon_is_counter_clockwise_and_touches_the_circle():
    pts = circumscribed_polygon((2.0, 3.0), 0.5, 16)
    area = sum(a[0] * b[1] - b[0] * a[1] for a, b in zip(pts, pts[1:] + pts[:1])) / 2
    assert area > math.pi * 0.5**2  # counter-clockwise, and it covers the circle
    mid = [((a[0] + b[0]) / 2, (a[1] + b[1]) / 2) for a, b in zip(pts, pts[1:] + pts[:1])]
    assert all(abs(math.dist(m, (2.0, 3.0)) - 0.5) < 1e-9 for m in mid)


def test_orca_and_mpc_fly_the_same_world_and_setpoints():
    s = sc.generate("static", 10, 5, 3)
    a, b = run_orca(s, time_limit=2.0), run_mpc(s, time_limit=2.0)
    assert a.trace.agents[0].tolist() == b.trace.agents[0].tolist()
    assert set(a.trace.modes[0]) == {"orca"} and a.summary["sim_time"] == b.summary["sim_time"] == 2.0


def summary(seed, fixed, turned=(None, None), path=20.0, collisions=0, criterion="fixed", turned_clean=None,
            first_clean=None):
    """A bench summary as the scorer writes it: `fixed` and `turned` are (capture time, first entry) or None."""
    s = dict(scenario=f"static-10-s{seed}", kind="static", file=None, obstacles=10, method="mpc", agents=5, seed=seed,
             path_length=path, collisions=collisions, capture_criterion=criterion,
             collision_kinds={"agent": collisions, "obstacle": 0, "wall": 0}, min_agent_separation=0.5 + seed,
             min_agent_clearance=0.1 + seed, min_obstacle_clearance=0.1 * seed, min_gap=0.0, wall_time=1.0)
    for suffix, (t, first), clean in (("_fixed", fixed, collisions == 0), ("_turning", turned, turned_clean)):
        s.update({"captured" + suffix: t is not None, "capture_time" + suffix: t, "capture_time_first_entry" + suffix: first,
                  "clean" + suffix: t is not None and (collisions == 0 if clean is None else clean),
                  "clean_first_entry" + suffix: first is not None and (collisions == 0 if first_clean is None else first_clean)})
    own = "_turning" if criterion == "turned" else "_fixed"
    return dict(s, **{k: s[k + own] for k in ("captured", "capture_time", "capture_time_first_entry", "clean", "clean_first_entry")})


def test_rows_average_over_captured_episodes_only_and_the_first_entry_over_those_the_paper_counts():
    rows = [summary(2, (None, None), path=50.0, collisions=3), summary(0, (10.0, 9.0)), summary(1, (12.0, 11.0), path=30.0, collisions=1)]
    (row,) = bench_report.rows_from(rows)
    assert row["episodes"] == 3 and row["success_rate"] == round(2 / 3, 4) and row["capture_criterion"] == "fixed"
    assert row["clean_success_rate"] == round(1 / 3, 4)  # captured with no collision: seed 0 only
    assert row["capture_time_mean"] == 11.0 and row["capture_time_std"] == 1.0
    assert row["capture_time_first_entry_mean"] == 10.0 and row["capture_time_first_entry_std"] == 1.0
    assert row["success_rate_first_entry"] == round(2 / 3, 4) and row["clean_success_rate_first_entry"] == round(1 / 3, 4)
    assert row["min_agent_clearance"] == 0.1 and row["min_agent_clearance_p1"] == round(float(np.percentile([0.1, 1.1, 2.1], 1)), 4)
    assert row["path_length_mean"] == 25.0 and row["path_length_std"] == 5.0
    assert row["collisions"] == 4 and row["episodes_with_collision"] == 2 and row["failed_seeds"] == "2"
    assert row["min_agent_separation"] == 0.5 and row["min_obstacle_clearance"] == 0.0
    assert (row["success_rate_fixed"], row["clean_success_rate_fixed"]) == (row["success_rate"], row["clean_success_rate"])
    # every agent entered but never all at once (seed 3): the paper's success, and its time in the mean;
    # seed 1's collision came after its first entry, so on the paper's metric it is clean
    rows[2] = summary(1, (12.0, 11.0), path=30.0, collisions=1, first_clean=True)
    rows.append(summary(3, (None, 13.0), path=40.0))
    (row,) = bench_report.rows_from(rows)
    assert row["success_rate"] == 0.5 and row["capture_time_mean"] == 11.0 and row["path_length_mean"] == 25.0
    assert row["success_rate_first_entry"] == 0.75 and row["clean_success_rate_first_entry"] == 0.75
    assert row["capture_time_first_entry_mean"] == 11.0 and row["capture_time_first_entry_std"] == round(math.sqrt(8 / 3), 4)
    old = [{k: v for k, v in s.items() if not k.startswith("clean_first_entry")} for s in rows]  # a log before the key
    (row,) = bench_report.rows_from(old)
    assert row["success_rate_first_entry"] == 0.75 and row["clean_success_rate_first_entry"] is None
    assert "| MPC success % / clean %, first entry (paper's metric) | 75 / - |" in bench_report.table([row])
    # a swarm whose ring may turn: its headline is its turned ring's with its own clean flag (seed 1's collision
    # came after its turned capture), and the fixed slots beside it (seed 0 only: 1 ended before its fixed capture)
    rows = [summary(2, (None, None), path=50.0, collisions=3, criterion="turned"),
            summary(0, (9.0, 8.0), (8.0, 7.0), criterion="turned"),
            summary(1, (None, None), (10.0, 9.0), path=30.0, collisions=1, criterion="turned", turned_clean=True)]
    (row,) = bench_report.rows_from(rows)
    assert row["capture_criterion"] == "turned"
    assert row["success_rate"] == row["clean_success_rate"] == row["success_rate_turning"] == round(2 / 3, 4)
    assert row["clean_success_rate_turning"] == round(2 / 3, 4)
    assert row["capture_time_mean"] == row["capture_time_turning_mean"] == 9.0
    assert row["capture_time_first_entry_mean"] == row["capture_time_first_entry_turning_mean"] == 8.0
    assert row["success_rate_fixed"] == row["clean_success_rate_fixed"] == round(1 / 3, 4)
    assert row["capture_time_fixed_mean"] == 9.0 and row["failed_seeds"] == "2"
    assert row["path_length_mean"] == 25.0  # over the episodes captured on their own criterion


def test_table_puts_the_papers_numbers_beside_ours():
    rows = [dict(scenario="static", obstacles=50, method=m, agents=5, episodes=4, success_rate=0.5, clean_success_rate=0.25,
                 capture_time_mean=10.0, capture_time_std=1.0, capture_time_first_entry_mean=8.0,
                 capture_time_first_entry_std=0.5, success_rate_turning=0.75, clean_success_rate_turning=0.5,
                 capture_time_turning_mean=9.0, capture_time_turning_std=1.5, path_length_mean=20.0, path_length_std=2.0, collisions=0,
                 collisions_agent=0, collisions_obstacle=0, collisions_wall=0, min_agent_clearance=0.05,
                 min_agent_clearance_p1=0.06, min_obstacle_clearance=0.05, min_obstacle_clearance_p1=0.07, min_gap=0.0)
            for m in ("mpc", "orca")]
    rows += [dict(r, scenario="moving") for r in rows]
    text = bench_report.table(rows)
    assert f"| ORCA success % (paper) | {paper.TABLE_I['orca'][50]} |" in text
    assert "| MPC time s (paper) | 17.8±5.4 |" in text and "| ORCA dist. m (paper) | 25.7±10.6 |" in text
    assert "| MPC success % (ours) | 50 |" in text and "| MPC clean success % (ours) | 25 |" in text
    assert "ring may turn" not in text
    turned = bench_report.table([dict(r, capture_criterion="turned" if r["method"] == "mpc" else "fixed") for r in rows])
    assert turned.count("MPC's ring may turn (ring_turn): its lines are its turned ring's") == 2 and "ORCA's ring" not in turned
    assert "| MPC success % / clean %, a turned ring counts" not in turned  # its headline is that already
    assert "| ORCA success % / clean %, a turned ring counts | 75 / 50 |" in turned
    assert "| MPC time s, first entry (ours) | 8.0±0.5 |" in text and "| MPC time s, all in the ring (ours) | 10.0±1.0 |" in text
    assert "| MPC success % / clean %, a turned ring counts | 75 / 50 |" in text and "| MPC time s, all in a turned ring | 9.0±1.5 |" in text


def test_interrupt_keeps_what_finished(monkeypatch, tmp_path, capsys):
    calls = []

    def fake(job):
        if calls:
            raise KeyboardInterrupt
        calls.append(job)
        return run_orca(bench.scenario_of(job)).summary | dict(kind=job["kind"], file=None, min_gap=job["min_gap"])

    monkeypatch.setattr(bench, "run_episode", fake)
    out = tmp_path / "i.json"
    assert main(["bench", "--scenario", "static", "--obstacles", "0", "--episodes", "3", "--method", "orca",
                 "--workers", "1", "--json", str(out)]) == 130
    assert "interrupted" in capsys.readouterr().err
    (row,) = _rows(out)
    assert row["episodes"] == 1


@pytest.mark.parametrize("extra, message", [
    (["--obstacles", "10,x"], "--obstacles"),
    (["--obstacles", "-1"], "--obstacles"),
    (["--method", "mpc,rrt"], "--method"),
    (["--scenario", "windy"], "--scenario"),
    (["--episodes", "0"], "--episodes"),
    (["--agents", "0"], "--agents"),
    (["--workers", "two"], "--workers"),
    (["--min-gap", "-0.1"], "--min-gap"),
    (["--param", "no_such=1"], "--param"),
    (["--json", "/nonexistent-folder/rows.json"], "--json"),
    (["--csv", "/nonexistent-folder/rows.csv"], "--csv"),
    (["--scenario-file", "/nonexistent-folder/s.toml"], "cannot read"),
])
def test_bad_input_is_one_error_line_before_anything_runs(extra, message, capsys):
    assert main(["bench", "--episodes", "1"] + extra) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hunt: error:") and message in err[0], captured.err
    assert captured.out == ""


def test_plot_into_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["bench", "--plot", str(f)]) == 2
    assert "not a folder" in capsys.readouterr().err


@pytest.mark.slow
def test_a_local_dask_cluster_gives_the_same_rows(small_bench, tmp_path):
    assert main(SMALL + ["--workers", "2", "--dask", "local", "--json", str(tmp_path / "d.json")]) == 0
    assert _without_wall_time(_rows(tmp_path / "d.json")) == _without_wall_time(_rows(small_bench / "a.json"))


def test_an_unreachable_dask_scheduler_is_one_error_line(capsys):
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        assert main(SMALL + ["--episodes", "1", "--dask", "tcp://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("hunt: error: --dask: cannot reach the scheduler at tcp://127.0.0.1:9")
