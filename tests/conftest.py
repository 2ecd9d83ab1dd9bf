"""Shared fixtures: `node_tools`, the reference Foxglove WebSocket client and the TypeScript MCAP reader the
viewers use (tests/js/), installed once with npm from tests/js/package-lock.json into a cache folder; the
tests that need them skip with one line where node or the npm registry is not there."""

from __future__ import annotations

import hashlib
import os
import pathlib
import shutil
import subprocess

import pytest

JS = pathlib.Path(__file__).resolve().parent / "js"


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
