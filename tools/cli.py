"""The `hunt` command: one console script, a subcommand per job."""

from __future__ import annotations

import os

# Before numpy loads OpenBLAS: every matrix here is tiny, so BLAS threads only cost. On 2 busy cores a threaded
# triangular solve of the LQR took 3.5 ms instead of microseconds (an agent's warm-up: 1.2 s -> 0.5 s).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402

from world.generator import DEFAULT_MIN_GAP  # noqa: E402
from world.scenario import ScenarioError  # noqa: E402

EXIT_USAGE = 2
DEFAULT_FOXGLOVE = "127.0.0.1:8765"  # Foxglove's "Open connection" default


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
    try:
        return _at_least_zero(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"must be a number >= 0 or 'none', got {text!r}") from None


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def _at_least_zero(text: str) -> float:
    value = _number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return value


def _above_zero(text: str) -> float:
    value = _number(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return value


def _port(text: str) -> int:
    value = _count(text)
    if value > 65535:
        raise argparse.ArgumentTypeError(f"a port is 1..65535, got {text!r}")
    return value


def _param(text: str) -> tuple[str, str]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name.strip(), value.strip()


def _param_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--param", action="append", default=[], metavar="NAME=VALUE",
        help="override an agent parameter (see docs/gains.md), e.g. k_s=0; repeatable",
    )


def _process_args(p: argparse.ArgumentParser) -> None:
    from tools.net import add_zenoh_args

    add_zenoh_args(p)
    p.add_argument("-v", "--verbose", action="store_true", help="log what happens (membership, faults)")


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
    sim.add_argument("--hold", type=_at_least_zero, default=0.0, metavar="SECONDS", help="keep running after capture")
    _param_arg(sim)
    clock = sim.add_mutually_exclusive_group()
    clock.add_argument("--lockstep", action="store_true", help="distributed: the world waits for every setpoint (equals --inprocess)")
    clock.add_argument("--realtime", action="store_true", help="distributed: the world ticks on the wall clock (the default)")
    sim.add_argument("--inject", action="append", default=[], metavar="FAULT",
                     help="distributed: a fault, e.g. kill:agent:2@5s, stop:agent:1@4s+2s, kill:coordinator@6s; repeatable")
    sim.add_argument("--external-agent", type=int, action="append", default=[], metavar="I",
                     help="distributed: agent I runs elsewhere (hunt agent --id I --connect ...); the world waits for it")
    sim.add_argument("--record", metavar="FILE.mcap", help="distributed: record every message to MCAP (hunt record)")
    sim.add_argument("--rehearsal", action="store_true",
                     help="a real flight's programs (router, world --source mocap, coordinator, agents, radio) against simulated "
                          "Crazyflies (docs/deploy.md); --inject also takes kill:radio@T, occlude:NAME@T+D, bad:agent:I@T")
    sim.add_argument("--heading", type=_param, action="append", default=[], metavar="NAME=DEG",
                     help="rehearsal: drone NAME (cf0, cf1, ...) stands at this heading; repeatable")
    sim.add_argument("--trace", metavar="FILE.csv", help="rehearsal: every simulated drone's state at 20 Hz")
    sim.add_argument("--foxglove", nargs="?", const=DEFAULT_FOXGLOVE, default=None, metavar="HOST:PORT",
                     help=f"distributed: watch it live in Foxglove (hunt view) on HOST:PORT (default {DEFAULT_FOXGLOVE})")
    _process_args(sim)

    world = sub.add_parser("world", help="the world process: simulated source, clock, scoring")
    world.add_argument("--source", choices=("sim", "mocap"), default="sim", help="where the world state comes from")
    world.add_argument("--robots", metavar="robots.toml", help="mocap: the robot config (examples/robots.toml)")
    world.add_argument("--mocap-type", choices=("optitrack", "vicon", "qualisys", "vrpn", "mock", "rehearsal"), default=None,
                       help="mocap: the system; rehearsal: the simulated drones of hunt crazyflies")
    world.add_argument("--mocap-host", metavar="H", help="mocap: the motion capture system's host name or address (rehearsal: HOST:PORT)")
    world.add_argument("--mocap-option", type=_param, action="append", default=[], metavar="KEY=VALUE",
                       help="mocap: more libmotioncapture options, e.g. rigid_bodies=... for mock; repeatable")
    world.add_argument("--mocap-timeout", type=_above_zero, default=10.0, metavar="SECONDS", help="mocap: give up connecting after (default 10)")
    world.add_argument("--check", action="store_true", help="mocap: print which configured bodies are seen, then exit")
    _scenario_args(world)
    world.add_argument("--scenario-file", metavar="F", help="TOML scenario (overrides the generator flags)")
    world.add_argument("--lockstep", action="store_true", help="advance only when every hunting agent answered")
    world.add_argument("--hold", type=_at_least_zero, default=0.0, metavar="SECONDS", help="keep running after capture")
    world.add_argument("--capture", choices=("auto", "fixed", "turned"), default="auto",
                       help="what ends the episode: 'auto' (default) the ring the agents fly, from their hellos' ring_turn; "
                            "'turned' the ring turned by any one angle; 'fixed' eq. 9's fixed slots")
    world.add_argument("--time-limit", type=_above_zero, default=None, metavar="SECONDS", help="override the scenario's limit")
    world.add_argument("--dt", type=_above_zero, default=0.1, metavar="SECONDS", help="control period (default 0.1)")
    world.add_argument("--alpha", type=_above_zero, default=5.5759, help="drone model constant (default 5.5759)")
    world.add_argument("--wait-agents", type=int, default=None, metavar="N", help="agents to wait for before tick 0 (default: the scenario's)")
    world.add_argument("--wait-coordinator", action="store_true", help="also wait for a coordinator before tick 0")
    world.add_argument("--start-timeout", type=_above_zero, default=30.0, metavar="SECONDS")
    _process_args(world)

    coord = sub.add_parser("coordinator", help="the reservation table behind a Zenoh queryable")
    coord.add_argument("--lockstep", action="store_true", help="wait for every member's claims (no deadlines)")
    coord.add_argument("--silent-after", type=_above_zero, default=40.0, metavar="MS", help="realtime: skip a member silent this long in a round")
    coord.add_argument("--turn-timeout", type=_above_zero, default=40.0, metavar="MS", help="realtime: skip a member holding its turn this long")
    coord.add_argument("--lease", type=_above_zero, default=2.0, metavar="SECONDS", help="clear the table after this long without claims")
    _process_args(coord)

    rec = sub.add_parser("record", help="record every message of a swarm to MCAP (Foxglove-ready)")
    rec.add_argument("--out", required=True, metavar="FILE.mcap")
    rec.add_argument("--key", default=None, metavar="KEYEXPR", help="what to record (default <prefix>/**)")
    rec.add_argument("--metadata", metavar="FILE.json", help="more metadata to store (the launcher's scenario and command)")
    rec.add_argument("--recover", metavar="CUT.mcap", help="do not record: copy a cut-off recording into a complete --out")
    _process_args(rec)

    view = sub.add_parser("view", help="watch a running swarm live in Foxglove (the Foxglove WebSocket protocol)",
                          description="Serve a running swarm (hunt sim, a real flight) to Foxglove or Lichtblick: "
                                      "Open connection, Foxglove WebSocket, ws://HOST:PORT.")
    view.add_argument("--foxglove", default=DEFAULT_FOXGLOVE, metavar="HOST:PORT", help=f"where to serve (default {DEFAULT_FOXGLOVE})")
    view.add_argument("--key", default=None, metavar="KEYEXPR", help="what to show (default <prefix>/**)")
    _process_args(view)

    rep = sub.add_parser("replay", help="republish a recording on Zenoh with its original spacing")
    rep.add_argument("file", metavar="FILE.mcap")
    rep.add_argument("--speed", type=_above_zero, default=1.0, help="times faster than recorded (default 1)")
    rep.add_argument("--key", default=None, metavar="KEYEXPR", help="only keys matching this, e.g. 'hunt/world/**'")
    rep.add_argument("--wait", type=_at_least_zero, default=0.5, metavar="SECONDS", help="pause before the first message (default 0.5)")
    _process_args(rep)

    plo = sub.add_parser("plot", help="pictures of a recording: trajectories, radial and angular errors")
    plo.add_argument("file", metavar="FILE.mcap")
    plo.add_argument("--out", required=True, metavar="DIR")

    radio = sub.add_parser("radio", help="the Crazyradio bridge: agents' setpoints to real Crazyflies (cflib)")
    radio.add_argument("--robots", required=True, metavar="robots.toml",
                       help="robot config (examples/robots.toml); --config stays the Zenoh configuration, as everywhere")
    radio.add_argument("--robot", action="append", default=[], metavar="NAME", help="only these robots (this dongle's); repeatable")
    radio.add_argument("--rate", type=_above_zero, default=20.0, metavar="HZ",
                       help="the bridge's tick: checks and repeated commands per second per drone (default 20)")
    radio.add_argument("--json", action="store_true", help="at exit, the per-drone report as one JSON line")
    _process_args(radio)

    stop = sub.add_parser("stop", help="every drone of the swarm brakes and lands where it is (any machine on its network)")
    stop.add_argument("--timeout", type=_above_zero, default=3.0, metavar="SECONDS", help="wait this long for the bridges' answers (default 3)")
    _process_args(stop)

    cfs = sub.add_parser("crazyflies", help="simulated Crazyflies on udp:// and their motion capture (the rehearsal's hardware)")
    cfs.add_argument("--scenario-file", required=True, metavar="F", help="the scenario: arena, drones' starts, target, obstacles")
    cfs.add_argument("--out", required=True, metavar="robots.toml", help="write the rehearsal's robot config here")
    cfs.add_argument("--heading", type=_param, action="append", default=[], metavar="NAME=DEG", help="a drone's heading; repeatable")
    cfs.add_argument("--mocap-rate", type=_above_zero, default=100.0, metavar="HZ", help="motion capture frames per second (default 100)")
    cfs.add_argument("--trace", metavar="FILE.csv", help="every drone's state at 20 Hz")

    acl = sub.add_parser("acl", help="Zenoh configs with passwords and access control (and TLS) for a real swarm")
    acl.add_argument("--agents", type=_count, required=True, metavar="N")
    acl.add_argument("--out", required=True, metavar="DIR")
    acl.add_argument("--prefix", default="hunt", metavar="KEY")
    acl.add_argument("--host", default="127.0.0.1", metavar="H", help="the router's address as the others reach it")
    acl.add_argument("--port", type=_port, default=7447)
    acl.add_argument("--tls", action="store_true", help="TLS between hosts: a CA and the router's certificate (openssl)")

    rtr = sub.add_parser("router", help="a Zenoh router (e.g. with the access control of hunt acl)")
    _process_args(rtr)

    agent = sub.add_parser("agent", help="one agent: encirclement, beta, planning, setpoints")
    agent.add_argument("--id", type=int, required=True, metavar="I", help="agent id (0..N-1 for the scenario's drones)")
    agent.add_argument("--lockstep", action="store_true", help="wait for the coordinator before joining; long query timeouts")
    agent.add_argument("--stale-after", type=_above_zero, default=0.5, metavar="SECONDS", help="hover when no world state for this long")
    agent.add_argument("--query-timeout", type=_above_zero, default=None, metavar="MS", help="give up on the coordinator after (default 80, lockstep 10000)")
    _param_arg(agent)
    _process_args(agent)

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
        if args.command in ("world", "coordinator", "agent", "record", "view", "replay", "radio", "stop"):
            return cmd_process(args)
        if args.command == "crazyflies":
            from tools.crazyflies import run

            return run(args)
        if args.command == "plot":
            return cmd_plot(args)
        if args.command == "acl":
            from tools.acl import run

            return run(args)
        if args.command == "router":
            return cmd_router(args)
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
    from world import generator, scenario_file

    if getattr(args, "scenario_file", None):
        return scenario_file.load(args.scenario_file)
    if args.agents < 1 or args.obstacles < 0:
        raise ScenarioError("--agents must be >= 1 and --obstacles >= 0")
    return generator.generate(args.scenario, args.obstacles, args.agents, args.seed, args.min_gap)


def params_from(args):
    from agent.params import ParamError, Params, parse_overrides

    try:
        return Params().with_overrides(parse_overrides(args.param))
    except ParamError as exc:
        raise ScenarioError(str(exc)) from None


def cmd_process(args) -> int:
    from tools.net import NetError, setup_logging

    setup_logging(args.command, args.verbose)
    try:
        if args.command == "world":
            from world.process import run

            if args.source == "mocap":
                if not args.robots or not args.mocap_type:
                    print("hunt world: error: --source mocap needs --robots robots.toml and --mocap-type", file=sys.stderr)
                    return EXIT_USAGE
                if args.lockstep:
                    print("hunt world: error: motion capture runs on the wall clock; drop --lockstep", file=sys.stderr)
                    return EXIT_USAGE
                return run(args, None)
            return run(args, load_scenario(args))
        if args.command == "coordinator":
            from coordinator.service import run

            return run(args)
        if args.command == "record":
            from tools.recorder import run

            return run(args)
        if args.command == "radio":
            from tools.radio import run

            return run(args)
        if args.command == "stop":
            from tools.radio import stop

            return stop(args)
        if args.command == "view":
            from tools.view import run

            return run(args)
        if args.command == "replay":
            from tools.replay import run

            return run(args)
        from agent.process import run

        if args.query_timeout is None:
            args.query_timeout = 10000.0 if args.lockstep else 80.0
        return run(args, params_from(args))
    except NetError as exc:
        print(f"hunt {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


def cmd_distributed(args) -> int:
    from tools import faults, launcher
    from tools.net import NetError, setup_logging

    setup_logging("sim", args.verbose)
    if args.method != "mpc":
        print("hunt: error: the distributed runtime runs --method mpc only", file=sys.stderr)
        return EXIT_USAGE
    try:
        schedule = [faults.parse(f) for f in args.inject]
    except faults.FaultError as exc:
        print(f"hunt: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    only = [f.text for f in schedule if f.rehearsal_only]
    if only and not args.rehearsal:
        print(f"hunt: error: --inject {only[0]} is a fault of a real flight: it needs --rehearsal", file=sys.stderr)
        return EXIT_USAGE
    if (args.heading or args.trace) and not args.rehearsal:
        print("hunt: error: --heading and --trace are for --rehearsal", file=sys.stderr)
        return EXIT_USAGE
    if args.rehearsal and args.lockstep:
        print("hunt: error: a rehearsal runs on the wall clock, as a real flight: drop --lockstep", file=sys.stderr)
        return EXIT_USAGE
    if args.plot:
        print("hunt: error: --plot needs --inprocess (use --record F.mcap, then hunt plot F.mcap --out DIR)", file=sys.stderr)
        return EXIT_USAGE
    if args.record:
        from tools.recorder import check_writable

        problem = check_writable(args.record)
        if problem:
            print(f"hunt: error: --record: {problem}", file=sys.stderr)
            return EXIT_USAGE
    if args.foxglove:
        problem = foxglove_problem(args.foxglove)
        if problem:
            print(f"hunt: error: --foxglove: {problem}", file=sys.stderr)
            return EXIT_USAGE
    scenario = load_scenario(args)
    strangers = sorted({i for i in args.external_agent if not 0 <= i < len(scenario.agents)})
    if strangers:
        print(f"hunt: error: --external-agent {strangers[0]}: the scenario's agents are 0..{len(scenario.agents) - 1}",
              file=sys.stderr)
        return EXIT_USAGE
    params = params_from(args)
    params_argv = [x for text in args.param for x in ("--param", text)]
    warm_kernels(params)  # here once, not in every agent at the same time on a fresh install
    if args.rehearsal:
        return cmd_rehearsal(args, scenario, params, params_argv, schedule)
    try:
        summary = launcher.run(args, scenario, params, params_argv, schedule)
    except NetError as exc:
        print(f"hunt: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if summary is None:
        print("hunt: error: the world ended without a summary (killed, or did not start)", file=sys.stderr)
        return 1
    if summary.get("interrupted"):
        print("hunt: interrupted; the episode so far:", file=sys.stderr)
    if args.json:
        print(json.dumps(summary, separators=(",", ":")))
    else:
        lat = summary["latency_ms"]
        print(describe(summary) + f"\n{summary['clock']}: latency p50 {lat['p50']} ms, p99 {lat['p99']} ms, "
              f"{summary['deadline_misses']} deadline misses; injected {[f['fault'] for f in summary['injected']]}")
    return 130 if summary.get("interrupted") else 0


def cmd_rehearsal(args, scenario, params, params_argv, schedule) -> int:
    from tools import rehearsal
    from tools.net import NetError

    try:
        result, ended = rehearsal.run(args, scenario, params, params_argv, schedule)
    except (NetError, RuntimeError) as exc:
        print(f"hunt: error: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(result, separators=(",", ":")))
    else:
        if ended:
            print(describe(result))
        else:
            print("the world ended without a summary (killed, or did not start)")
        for f in result["flights"] or []:
            at = "" if f["time"] is None else f" at {f['time']:.1f} s"
            print(f"{f['name']}: {f['end']}{at} at ({f['position'][0]:.2f}, {f['position'][1]:.2f}), {f['collisions']} collisions")
        print(f"injected {[f['fault'] for f in result['injected']]}")
    if result["ended_by"] == "signal":
        return 130
    return 0 if ended else 1


def foxglove_problem(address: str) -> str | None:
    """None if `HOST:PORT` can be served; else why not (one line), before anything starts."""
    import socket

    from tools.view import ViewError, parse_address

    try:
        host, port = parse_address(address)
    except ViewError as exc:
        return str(exc).removeprefix("--foxglove: ")
    try:
        with socket.create_server((host, port)):
            pass
    except OSError as exc:
        return f"cannot serve on {address}: {exc.strerror or exc}"
    return None


def cmd_sim(args, parser) -> int:
    if not args.inprocess:
        return cmd_distributed(args)
    if args.lockstep or args.realtime or args.inject or args.rehearsal or args.foxglove:
        print("hunt: error: --lockstep, --realtime, --rehearsal, --inject and --foxglove are for the distributed runtime (drop --inprocess)",
              file=sys.stderr)
        return EXIT_USAGE
    from tools.episode import run_mpc, run_orca

    if args.plot and not _writable(args.plot):
        print(f"hunt: error: cannot write {args.plot}: its folder does not exist or is not writable", file=sys.stderr)
        return EXIT_USAGE
    scenario = load_scenario(args)
    params = params_from(args)
    warm_kernels(params)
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


def warm_kernels(params) -> None:
    """Load the core's compiled kernels (agent.process.warm_up). After an install numba compiles them first
    (once; they are cached), which takes a while: say so."""
    import threading

    from agent.process import warm_up

    note = threading.Timer(2.0, lambda: print("hunt: compiling the planner's kernels (once after an install or an "
                                              "update, up to a minute)...", file=sys.stderr, flush=True))
    note.daemon = True
    note.start()
    try:
        warm_up(params)
    finally:
        note.cancel()


def _writable(path: str) -> bool:
    import os

    folder = os.path.dirname(os.path.abspath(path))
    return os.path.isdir(folder) and os.access(folder, os.W_OK) and not os.path.isdir(path)


def describe(s: dict) -> str:
    ring = " (turned ring)" if s.get("capture_criterion") == "turned" else ""
    head = f"captured{ring} in {s['capture_time']:.1f} s" if s["captured"] else f"not captured{ring} in {s['sim_time']:.1f} s"
    return (
        f"{s['scenario']} ({s['method']}, {s['agents']} agents, {s['obstacles']} obstacles): {head}; "
        f"path length {s['path_length']:.1f} m, {s['collisions']} collisions, "
        f"min agent separation {_m(s['min_agent_separation'])}, min obstacle clearance {_m(s['min_obstacle_clearance'])}; "
        f"{s['wall_time']:.2f} s of wall time"
    )


def _m(x) -> str:
    return "n/a" if x is None else f"{x:.2f} m"


def cmd_router(args) -> int:
    from tools.net import NetError, Stopper, open_session, setup_logging

    setup_logging("router", args.verbose)
    stopper = Stopper()
    try:
        session = open_session(args, mode="router")
    except NetError as exc:
        print(f"hunt router: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        print("router running; Ctrl-C stops it", flush=True)
        while not stopper.wait(0.5):
            pass
    finally:
        session.close()
    return 0


def cmd_plot(args) -> int:
    import os

    if not os.path.isfile(args.file):
        print(f"hunt plot: error: no such recording {args.file}", file=sys.stderr)
        return EXIT_USAGE
    try:
        from tools.plot import plot_recording

        paths = plot_recording(args.file, args.out)
    except ImportError:
        print("hunt plot: error: needs matplotlib: pip install -e '.[plot]'", file=sys.stderr)
        return EXIT_USAGE
    except (OSError, ValueError) as exc:
        print(f"hunt plot: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    print("wrote " + ", ".join(paths))
    return 0


def cmd_scenario(args) -> int:
    from world import scenario_file

    scenario = load_scenario(args)
    try:
        scenario_file.save(scenario, args.out)
    except OSError as exc:
        print(f"hunt: error: cannot write {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    print(f"wrote {args.out} ({scenario.name}); rerun it with: hunt sim --inprocess --scenario-file {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
