"""benchmarks/unavoidable.py replays a logged episode with the bench's parameters, and says when the replay is
not the logged episode."""

import importlib.util
from pathlib import Path

import pytest

from agent.params import Params

BENCH = Path(__file__).parents[1] / "benchmarks"
_spec = importlib.util.spec_from_file_location("unavoidable", BENCH / "unavoidable.py")
unavoidable = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(unavoidable)


def test_a_replay_runs_with_the_given_parameters_and_a_mismatch_is_named(monkeypatch, capsys):
    import tools.episode

    seen = []
    real = tools.episode.run_mpc

    def run_mpc(scenario, params, **kw):
        seen.append(params)
        return real(scenario, params, time_limit=3.0)

    monkeypatch.setattr(tools.episode, "run_mpc", run_mpc)
    monkeypatch.syspath_prepend(str(BENCH))  # it imports its sibling failures.py, as a script does
    entry = dict(kind="moving", obstacles=10, seed=1, min_gap=0.0, collisions=4)
    assert unavoidable.check_episode(entry, {"plan_every": "1"}) == []
    assert seen[-1] == Params(plan_every=1)
    assert "replays with 0 collisions, the log has 4" in capsys.readouterr().out
    unavoidable.check_episode(dict(entry, collisions=0))
    assert seen[-1] == Params() and "warning" not in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["nope.jsonl"], "nope.jsonl: cannot read"),
    (["{bad}"], "not a hunt bench --log file"),
    (["{empty}", "--param", "no_such=1"], "--param: unknown parameter 'no_such'; known: "),
    (["{empty}", "--param", "plan_every"], "--param: expected NAME=VALUE"),
])
def test_a_bad_log_or_param_is_one_error_line(tmp_path, monkeypatch, capsys, argv, message):
    (tmp_path / "bad.jsonl").write_text('{"method": "mpc"}\n')
    (tmp_path / "empty.jsonl").write_text("")
    argv = [a.format(bad=tmp_path / "bad.jsonl", empty=tmp_path / "empty.jsonl") for a in argv]
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("sys.argv", ["unavoidable.py", *argv])
    with pytest.raises(SystemExit) as info:
        unavoidable.main()
    err = capsys.readouterr().err
    assert info.value.code == 2 and message in err and "Traceback" not in err
