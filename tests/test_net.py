"""tools/net.py: a client started before its router waits for it; a bad wait is one clear line."""

import argparse
import signal
import subprocess
import threading
import time

import pytest

from tests.test_distributed import HUNT, ROOT, router
from tools.net import NetError, add_zenoh_args, open_session


def flags(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_zenoh_args(p)
    return p.parse_args(list(argv))


def test_a_client_started_before_its_router_joins_when_the_router_comes(tmp_path):
    ep = f"unixsock-stream/{tmp_path}/r.sock"
    late = []
    starter = threading.Timer(1.5, lambda: late.append(router(ep)))
    starter.start()
    started = time.monotonic()
    try:
        with open_session(flags("--mode", "client", "--connect", ep, "--no-multicast-scouting", "--connect-timeout", "20")):
            waited = time.monotonic() - started
    finally:
        starter.join()
        for r in late:
            r.close()
    assert 1.4 < waited < 20


def test_a_client_with_no_router_gives_up_after_its_wait_with_one_line(tmp_path):
    args = flags("--mode", "client", "--connect", f"unixsock-stream/{tmp_path}/none.sock", "--no-multicast-scouting",
                 "--connect-timeout", "0.5")
    started = time.monotonic()
    with pytest.raises(NetError, match=r"cannot open a zenoh session: .*\(tried for 0.5 s\)$"):
        open_session(args)
    assert time.monotonic() - started < 10


@pytest.mark.parametrize("value", ["-1", "nan", "inf"])
def test_a_bad_connect_timeout_is_one_clear_line(tmp_path, value):
    p = subprocess.run(HUNT + ["agent", "--id", "0", "--mode", "client", "--connect", f"unixsock-stream/{tmp_path}/x.sock",
                               "--no-multicast-scouting", "--connect-timeout", value],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert p.returncode != 0 and "--connect-timeout must be" in p.stderr and "Traceback" not in p.stderr
    assert p.stderr.strip().count("\n") == 0, p.stderr


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_ends_the_wait_for_a_router_at_once(tmp_path, sig):
    p = subprocess.Popen(HUNT + ["agent", "--id", "0", "--mode", "client", "--connect", f"unixsock-stream/{tmp_path}/x.sock",
                                 "--no-multicast-scouting", "-v"], stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert "no router at" in p.stderr.readline()  # waiting, for up to 30 s
        p.send_signal(sig)
        sent = time.monotonic()
        rest = p.communicate(timeout=20)[1]
        assert time.monotonic() - sent < 5 and p.returncode == 130
        assert "interrupted" in rest and "Traceback" not in rest
    finally:
        p.kill()
        p.wait()


@pytest.mark.parametrize("launcher, stops", [("parent", False), ("other", True), ("garbage", False)])
def test_a_stopper_stops_when_its_launcher_is_no_longer_its_parent(monkeypatch, caplog, launcher, stops):
    import os

    from tools import net

    value = {"parent": str(os.getppid()), "other": str(os.getpid()), "garbage": "12x"}[launcher]
    monkeypatch.setenv(net.LAUNCHER_ENV, value)
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        stopper = net.Stopper()
        assert net.LAUNCHER_ENV not in os.environ  # not handed on to this process's own children
        assert stopper.event.wait(4 * net.LAUNCHER_POLL_S) == stops
        assert ("is gone: stopping" in caplog.text) == stops
        assert ("is not a process id" in caplog.text) == (launcher == "garbage")
    finally:
        stopper.event.set()  # ends its watch
        net._STOPPING.clear()
        for sig, h in handlers.items():
            signal.signal(sig, h)
