"""The `hunt` command: one console script, a subcommand per job."""

from __future__ import annotations

import argparse
import json
import sys

from world.scenario import DEFAULT_MIN_GAP, ScenarioError

EXIT_USAGE = 2


def _scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", choices=("static", "moving"), default="static", help="generated scenario kind")
    p.add_argument("--obstacles", type=int, default=20, metavar="M", help="number of obstacles (default 20)")
    p.add_argument("--agents", type=int, default=5, metavar="N", help="number of agents (default 5)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="scenario seed (default 0)")
    p.add_argument(
        "--min-gap", type=_gap, default=DEFAULT_MIN_GAP, metavar="METRES",
        help=f"least surface gap between generated obstacles; 'none' lets them overlap (default {DEFAULT_MIN_GAP})",
    )


def _gap(text: str) -> float | None:
    if text.lower() in ("none", "touch"):
        return None
    value = float(text)
    if value < 0:
        raise argparse.ArgumentTypeError("must be >= 0 or 'none'")
    return value


def _param(text: str) -> tuple[str, str]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name.strip(), value.strip()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hunt", description="Cooperative hunting with MPC for Crazyflie swarms.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sim = sub.add_parser("sim", help="run one simulated episode", description="Run one simulated hunt and score it.")
    sim.add_argument("--inprocess", action="store_true", help="world and all agents in this process")
    _scenario_args(sim)
    sim.add_argument("--scenario-file", metavar="F", help="TOML scenario (overrides the generator flags)")
    sim.add_argument("--method", choices=("mpc", "orca"), default="mpc")
    sim.add_argument("--json", action="store_true", help="print the result as one JSON line (the last line)")
    sim.add_argument("--plot", metavar="OUT.png", help="draw the arena and the trajectories")
    sim.add_argument("--hold", type=float, default=0.0, metavar="SECONDS", help="keep running after capture")
    sim.add_argument(
        "--param", type=_param, action="append", default=[], metavar="NAME=VALUE",
        help="override an agent parameter (see docs/gains.md), e.g. k_s=0; repeatable",
    )

    scen = sub.add_parser("scenario", help="write a generated scenario as TOML")
    _scenario_args(scen)
    scen.add_argument("--out", required=True, metavar="F.toml")

    from tools import bench

    bench.add_arguments(sub.add_parser("bench", help="the paper's Tables I and II: MPC against ORCA over many episodes"))
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "sim":
            return cmd_sim(args, parser)
        if args.command == "scenario":
            return cmd_scenario(args)
        if args.command == "bench":
            from tools import bench

            return bench.run(args)
    except ScenarioError as exc:
        print(f"hunt: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("hunt: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. piped into head
        sys.stderr.close()
        return 0
    parser.error(f"unknown command {args.command}")
    return EXIT_USAGE


def load_scenario(args):
    from world import scenario as sc

    if getattr(args, "scenario_file", None):
        return sc.load(args.scenario_file)
    if args.agents < 1 or args.obstacles < 0:
        raise ScenarioError("--agents must be >= 1 and --obstacles >= 0")
    return sc.generate(args.scenario, args.obstacles, args.agents, args.seed, args.min_gap)


def params_from(args):
    from agent.params import Params

    overrides = dict(args.param)
    try:
        return Params().with_overrides(overrides)
    except KeyError as exc:
        raise ScenarioError(f"--param: unknown parameter {exc.args[0]!r}; known: {', '.join(Params.names())}") from None
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"--param: bad value: {exc}") from None


def cmd_sim(args, parser) -> int:
    if not args.inprocess:
        print("hunt: error: the distributed launcher is not there yet; run with --inprocess", file=sys.stderr)
        return EXIT_USAGE
    from tools.episode import run_mpc, run_orca

    if args.plot and not _writable(args.plot):
        print(f"hunt: error: cannot write {args.plot}: its folder does not exist or is not writable", file=sys.stderr)
        return EXIT_USAGE
    scenario = load_scenario(args)
    params = params_from(args)
    episode = (run_orca if args.method == "orca" else run_mpc)(scenario, params, hold=args.hold)
    summary = episode.summary
    if args.plot:
        from tools.plot import plot_episode

        try:
            plot_episode(episode, args.plot)
        except OSError as exc:
            print(f"hunt: error: cannot write {args.plot}: {exc.strerror or exc}", file=sys.stderr)
            return EXIT_USAGE
        except ImportError:
            print("hunt: error: --plot needs matplotlib: pip install -e '.[plot]'", file=sys.stderr)
            return EXIT_USAGE
    if args.json:
        print(json.dumps(summary, separators=(",", ":")))
    else:
        print(describe(summary) + (f"\nplot: {args.plot}" if args.plot else ""))
    return 0


def _writable(path: str) -> bool:
    import os

    folder = os.path.dirname(os.path.abspath(path))
    return os.path.isdir(folder) and os.access(folder, os.W_OK) and not os.path.isdir(path)


def describe(s: dict) -> str:
    head = f"captured in {s['capture_time']:.1f} s" if s["captured"] else f"not captured in {s['sim_time']:.1f} s"
    return (
        f"{s['scenario']} ({s['method']}, {s['agents']} agents, {s['obstacles']} obstacles): {head}; "
        f"path length {s['path_length']:.1f} m, {s['collisions']} collisions, "
        f"min agent separation {_m(s['min_agent_separation'])}, min obstacle clearance {_m(s['min_obstacle_clearance'])}; "
        f"{s['wall_time']:.2f} s of wall time"
    )


def _m(x) -> str:
    return "n/a" if x is None else f"{x:.2f} m"


def cmd_scenario(args) -> int:
    from world import scenario as sc

    scenario = load_scenario(args)
    try:
        sc.save(scenario, args.out)
    except OSError as exc:
        print(f"hunt: error: cannot write {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    print(f"wrote {args.out} ({scenario.name}); rerun it with: hunt sim --inprocess --scenario-file {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
