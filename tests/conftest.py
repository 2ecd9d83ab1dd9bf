"""Shared fixtures: `node_tools`, the reference Foxglove WebSocket client and the TypeScript MCAP reader the
viewers use (tests/js/), installed once with npm from tests/js/package-lock.json into a cache folder; the
tests that need them skip with one line where node or the npm registry is not there."""

from __future__ import annotations

import hashlib
import os
import pathlib
import shutil
import signal
import subprocess
import threading
import time

import pytest

JS = pathlib.Path(__file__).resolve().parent / "js"


CHILD_GRACE_S = 10.0  # a hunt program stops its own children within its GRACE (3 s) after SIGTERM


def _children() -> list[int]:
    """This process's live children (not zombies), from /proc."""
    out = []
    for stat in pathlib.Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if fields[0] != "Z" and int(fields[1]) == os.getpid():
            out.append(int(stat.parent.name))
    return out


def _interrupt(signum, frame) -> None:
    for pid in _children():
        try:
            os.kill(pid, signal.SIGTERM)
        except OSError:
            pass
    deadline = time.monotonic() + CHILD_GRACE_S
    while _children() and time.monotonic() < deadline:
        time.sleep(0.05)
    raise KeyboardInterrupt


def pytest_configure(config) -> None:
    """A run stopped with SIGTERM (a CI timeout) stops the hunt programs its tests started as SIGTERM stops
    them (each stops its own children and removes its files), then unwinds as Ctrl-C does."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _interrupt)


@pytest.fixture(scope="session")
def node_tools() -> pathlib.Path:
    if shutil.which("node") is None or shutil.which("npm") is None:
        pytest.skip("node and npm are not installed")
    lock = (JS / "package-lock.json").read_bytes()
    base = pathlib.Path(os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache")
    folder = base / "hunt" / f"node-{hashlib.sha256(lock).hexdigest()[:12]}"
    if not (folder / ".installed").exists():
        folder.mkdir(parents=True, exist_ok=True)
        for name in ("package.json", "package-lock.json"):
            shutil.copy(JS / name, folder / name)
        try:
            p = subprocess.run(["npm", "ci", "--no-audit", "--no-fund", "--loglevel=error"], cwd=folder, capture_output=True,
                               text=True, timeout=300, env={**os.environ, "npm_config_update_notifier": "false"})
        except subprocess.TimeoutExpired:
            pytest.skip("npm ci took over 5 minutes (no registry?)")
        if p.returncode != 0:
            pytest.skip(f"npm ci failed (offline?): {(p.stderr.strip().splitlines() or ['?'])[-1]}")
        (folder / ".installed").write_text("ok\n")
    for script in JS.glob("*.*js"):  # scripts resolve their packages from where they are
        shutil.copy(script, folder / script.name)
    return folder


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels() -> None:
    """Fill numba's cache once, before any test spawns agents: on a fresh clone every agent process would
    compile the kernels at once (about 40 s of CPU each), and the world's start timeout runs out."""
    from agent.params import Params
    from agent.process import warm_up

    warm_up(Params())
