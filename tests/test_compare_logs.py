"""benchmarks/compare_logs.py: two bench logs of the same seeds, cell by cell, with the paired sign test."""

import importlib.util
import json
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location("compare_logs", Path(__file__).parents[1] / "benchmarks" / "compare_logs.py")
compare_logs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(compare_logs)


def episode(seed, clean, obstacle_hits=0, wall_time=1.0):
    captured = clean or obstacle_hits > 0
    return {"seed": seed, "kind": "moving", "obstacles": 50, "method": "mpc", "captured": captured,
            "clean": clean and not obstacle_hits, "capture_time": 20.0 if captured else None,
            "collision_kinds": {"agent": 0, "obstacle": obstacle_hits, "wall": 0}, "wall_time": wall_time}


def write(path, rows):
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return str(path)


def test_flips_each_way_are_counted_and_a_lopsided_split_is_significant(tmp_path, capsys):
    before = [episode(s, clean=s < 80) for s in range(100)]
    after = [episode(s, clean=s < 65 or 80 <= s < 82, obstacle_hits=int(s == 99), wall_time=2.0) for s in range(100)]
    c = compare_logs.compare({e["seed"]: e for e in before}, {e["seed"]: e for e in after})
    assert (c["lost"], c["won"]) == (15, 2) and c["p"] < 0.01
    assert c["clean"] == (80.0, 67.0) and c["differ"] == 18  # the wall time alone does not make a difference
    assert c["collisions"] == ("0 (0) / 0 (0) / 0 (0)", "0 (0) / 1 (1) / 0 (0)")
    assert (c["new_hits"], c["gone_hits"]) == (1, 0) and c["p_hits"] == pytest.approx(1.0)
    assert compare_logs.main([write(tmp_path / "a", before), write(tmp_path / "b", after)]) == 0
    out = capsys.readouterr().out
    assert "| mpc moving-50 | 100 (18) |" in out and out.rstrip().endswith("| 1 / 0, 1.000 |")


def test_episodes_that_gain_or_lose_a_collision_are_paired_like_the_clean_flips():
    before = {s: episode(s, clean=True, obstacle_hits=3 if s < 12 else 0) for s in range(60)}
    after = {s: episode(s, clean=True, obstacle_hits=1 if s in (0, 40) else 0) for s in range(60)}
    c = compare_logs.compare(before, after)
    assert (c["new_hits"], c["gone_hits"]) == (1, 11) and c["p_hits"] < 0.01


def test_an_even_split_is_not_significant():
    before = {s: episode(s, clean=s % 2 == 0) for s in range(40)}
    after = {s: episode(s, clean=s % 2 == 1) for s in range(40)}
    c = compare_logs.compare(before, after)
    assert (c["lost"], c["won"]) == (20, 20) and c["p"] == pytest.approx(1.0)


def test_a_line_that_is_not_a_summary_is_one_error_line(tmp_path):
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"seed": 1}\n')
    with pytest.raises(SystemExit, match="line 1 is not a bench summary"):
        compare_logs.load(str(bad))
