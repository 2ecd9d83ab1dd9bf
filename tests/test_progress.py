"""Progress on a terminal only: `hunt sim`'s live status line and `hunt bench`'s bar (tqdm), under a real
pseudo-terminal; nothing extra when the output is not a terminal or with --json."""

from __future__ import annotations

import fcntl
import os
import pty
import re
import select
import struct
import subprocess
import termios
import time

from tests.test_distributed import HUNT, ROOT, leftovers, prefix

SMALL = ["--agents", "3", "--obstacles", "0", "--seed", "0"]


def in_terminal(cmd: list[str], timeout: float = 180) -> tuple[int, str]:
    """Run with stdin, stdout and stderr on a pseudo-terminal; (exit code, everything it wrote)."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 160, 0, 0))  # a terminal has a size
    p = subprocess.Popen(cmd, stdin=slave, stdout=slave, stderr=slave, cwd=ROOT, close_fds=True)
    os.close(slave)
    out = bytearray()
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.5)
            if ready:
                try:
                    chunk = os.read(master, 65536)
                except OSError:  # EIO: the child closed the terminal
                    break
                if not chunk:
                    break
                out += chunk
            elif p.poll() is not None:
                break
    finally:
        os.close(master)
        if p.poll() is None:
            p.kill()
        p.wait()
    return p.returncode, out.decode(errors="replace")


def test_a_hunt_on_a_terminal_shows_one_live_status_line():
    tag = prefix()
    code, out = in_terminal(HUNT + ["sim", "--prefix", tag, *SMALL])
    assert code == 0, out[-2000:]
    frames = [f for f in out.split("\r") if "in ring" in f]
    assert len(frames) >= 3, out[-2000:]  # redrawn in place as the hunt goes
    last = frames[-1]
    for word in ("t ", "tick", "in ring", "/3", "latency", "misses"):
        assert word in last, last
    assert re.search(r"captured( \(turned ring\))? in", out.splitlines()[-2] + out.splitlines()[-1])  # then the summary
    assert "Traceback" not in out and leftovers(tag) == []


def test_no_status_line_with_json():
    """(Off a terminal: tests/test_recording.py's 20-agent hunt prints none either.)"""
    tag = prefix()
    code, out = in_terminal(HUNT + ["sim", "--prefix", tag, "--json", *SMALL])
    assert code == 0 and "in ring" not in out and out.strip().splitlines()[-1].startswith("{"), out[-2000:]
    assert leftovers(tag) == []


def test_bench_progress_is_a_bar_on_a_terminal_and_silent_otherwise():
    cmd = HUNT + ["bench", "--scenario", "static", "--obstacles", "0", "--episodes", "2", "--method", "orca", "--workers", "1"]
    code, out = in_terminal(cmd)
    assert code == 0 and "2/2" in out and "episode" in out and "100%" in out, out[-2000:]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=180, cwd=ROOT)
    assert p.returncode == 0 and "2/2" not in p.stderr and "%|" not in p.stderr
    assert p.stderr.count("\n") == 2  # the start and end lines only
