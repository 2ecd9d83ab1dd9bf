"""An agent on another host: two network namespaces joined by a veth pair, the swarm in one, agent 4 in the
other, connected over TCP through a slow, lossy link (20 ms +- 5 ms, 2 % loss). The kernel here has no
`tc netem`, so the link is `tools/lossy_link.py` in the path (docs/benchmarks.md). Needs root and `ip`."""

from __future__ import annotations

import json
import os
import random
import shutil
import subprocess
import sys
import time

import pytest

from tests.test_distributed import HUNT, ROOT, leftovers, prefix

def _can_make_netns() -> bool:
    if os.geteuid() != 0 or shutil.which("ip") is None:
        return False
    probe = f"huntprobe{os.getpid()}"
    ok = subprocess.run(["ip", "netns", "add", probe], capture_output=True).returncode == 0
    if ok:
        subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return ok


needs_netns = pytest.mark.skipif(not _can_make_netns(), reason="needs root, iproute2 and network namespaces")


def sh(*cmd: str) -> None:
    subprocess.run(cmd, check=True, capture_output=True)


class TwoHosts:
    """ns `a` (the swarm's host) and ns `b` (a companion computer), 10.231.<k>.1 and .2; removed at the end."""

    def __init__(self) -> None:
        k = random.randrange(1, 250)
        tag = f"{os.getpid() % 10000}{k}"
        self.a, self.b = f"hunta{tag}", f"huntb{tag}"
        self.ip_a, self.ip_b = f"10.231.{k}.1", f"10.231.{k}.2"
        self.va, self.vb = f"hva{tag}"[:15], f"hvb{tag}"[:15]

    def __enter__(self):
        sh("ip", "netns", "add", self.a)
        sh("ip", "netns", "add", self.b)
        sh("ip", "link", "add", self.va, "type", "veth", "peer", "name", self.vb)
        sh("ip", "link", "set", self.va, "netns", self.a)
        sh("ip", "link", "set", self.vb, "netns", self.b)
        for ns, dev, ip in ((self.a, self.va, self.ip_a), (self.b, self.vb, self.ip_b)):
            sh("ip", "-n", ns, "addr", "add", f"{ip}/24", "dev", dev)
            sh("ip", "-n", ns, "link", "set", dev, "up")
            sh("ip", "-n", ns, "link", "set", "lo", "up")
        return self

    def __exit__(self, *exc) -> None:
        for ns in (self.a, self.b):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)

    def run(self, ns: str, cmd: list[str], **kw) -> subprocess.Popen:
        return subprocess.Popen(["ip", "netns", "exec", ns, *cmd], cwd=ROOT, text=True, **kw)


def remote_agent_hunt(delay: float, jitter: float, loss: float, obstacles: int = 10, seed: int = 0) -> tuple[dict, str]:
    """The swarm in ns a with agent 4 in ns b behind the lossy link; returns the summary and agent 4's log."""
    tag = prefix()
    with TwoHosts() as net:
        link = net.run(net.a, [sys.executable, "-m", "tools.lossy_link", "--listen", f"{net.ip_a}:7448", "--to",
                               f"{net.ip_a}:7447", "--delay", str(delay), "--jitter", str(jitter), "--loss", str(loss)])
        sim = net.run(net.a, HUNT + ["sim", "--json", "--prefix", tag, "--listen", f"tcp/{net.ip_a}:7447", "--external-agent", "4",
                                     "--obstacles", str(obstacles), "--seed", str(seed)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        time.sleep(1.0)
        remote = net.run(net.b, HUNT + ["agent", "--id", "4", "--mode", "client", "--connect", f"tcp/{net.ip_a}:7448",
                                        "--no-multicast-scouting", "--prefix", tag, "-v"], stderr=subprocess.PIPE)
        try:
            out, err = sim.communicate(timeout=240)
        finally:
            for p in (remote, link):
                p.terminate()
            remote_err = remote.communicate(timeout=20)[1]
            link.wait(timeout=20)
    assert leftovers(tag) == []
    lines = [l for l in out.splitlines() if l.startswith("{")]
    assert sim.returncode == 0 and lines, err[-2000:]
    return json.loads(lines[-1]), remote_err


@needs_netns
@pytest.mark.slow
def test_an_agent_on_another_host_behind_a_lossy_link_joins_the_hunt():
    summary, remote_log = remote_agent_hunt(delay=20, jitter=5, loss=2)
    assert summary["captured"] and summary["collisions"] == 0
    assert "4" in summary["agent_capture_times"]  # the remote agent is in the ring
    assert "answered" in remote_log and "Traceback" not in remote_log
    assert subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout.count("hunta") == 0
