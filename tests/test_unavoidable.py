"""benchmarks/unavoidable.py replays a logged episode with the bench's parameters, and says when the replay is
not the logged episode."""

import importlib.util
from pathlib import Path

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
