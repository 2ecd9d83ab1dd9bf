"""The rooms of docs/architecture.md: the pure core does no I/O, world and agent share only messages
(and the drone model)."""

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parent.parent
CORE = [
    "agent/dynamics.py", "agent/lqr.py", "agent/encircle.py", "agent/avoidance.py", "agent/costgrid.py",
    "agent/planner.py", "agent/tracking.py", "agent/hunter.py", "agent/params.py", "agent/limits.py", "agent/orca.py",
    "coordinator/table.py", "coordinator/turns.py", "world/sim.py", "world/scoring.py", "world/referee.py",
]
IO_MODULES = {"zenoh", "cflib", "time", "socket", "subprocess", "threading", "mcap", "motioncapture", "os", "io"}
WORLD_MAY_IMPORT_FROM_AGENT = {"agent.dynamics", "agent.messages"}


def imports(path):
    tree = ast.parse((ROOT / path).read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Call) and getattr(node.func, "id", None) == "open":
            names.add("<open()>")
    return names


def test_core_does_no_io():
    for path in CORE:
        bad = {n for n in imports(path) if n.split(".")[0] in IO_MODULES or n == "<open()>"}
        assert not bad, f"{path} imports {bad}"


def test_world_and_agent_share_only_messages():
    for path in (ROOT / "world").glob("*.py"):
        agent = {n for n in imports(path.relative_to(ROOT)) if n.startswith("agent")}
        assert agent <= WORLD_MAY_IMPORT_FROM_AGENT, f"{path.name} imports {agent}"
    for path in (ROOT / "agent").glob("*.py"):
        world = {n for n in imports(path.relative_to(ROOT)) if n.startswith("world")}
        assert world <= {"world.messages"}, f"{path.name} imports {world}"
