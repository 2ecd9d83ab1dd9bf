"""A TCP relay that makes a link slow and lossy, for kernels without `tc netem` (this machine's has none).

    python -m tools.lossy_link --listen 10.0.0.1:7448 --to 127.0.0.1:7447 --delay 20 --jitter 5 --loss 2

Each chunk read from one side is written to the other `delay +- jitter` ms later (uniform, seeded), never
before an earlier chunk (a TCP stream stays in order). A lost segment on TCP shows up as a retransmission:
with probability `loss` % a chunk is held `rto` ms more, and everything behind it waits (head-of-line
blocking), which is what a Zenoh session over TCP sees of packet loss.
"""

from __future__ import annotations

import argparse
import heapq
import random
import select
import signal
import socket
import threading
import time


class Pipe:
    def __init__(self, src: socket.socket, dst: socket.socket, delay: float, jitter: float, loss: float, rto: float, rng: random.Random) -> None:
        self.src, self.dst = src, dst
        self.delay, self.jitter, self.loss, self.rto, self.rng = delay, jitter, loss, rto, rng
        self.queue: list = []
        self.last_due = 0.0
        self.cv = threading.Condition()
        self.closed = False
        self.seq = 0

    def reader(self) -> None:
        while True:
            try:
                data = self.src.recv(65536)
            except OSError:
                data = b""
            now = time.monotonic()
            with self.cv:
                if not data:
                    self.closed = True
                    self.cv.notify()
                    return
                d = self.delay + self.rng.uniform(-self.jitter, self.jitter)
                if self.rng.random() < self.loss:
                    d += self.rto
                due = max(self.last_due, now + max(d, 0.0))
                self.last_due = due
                self.seq += 1
                heapq.heappush(self.queue, (due, self.seq, data))
                self.cv.notify()

    def writer(self) -> None:
        while True:
            with self.cv:
                while not self.queue and not self.closed:
                    self.cv.wait()
                if not self.queue and self.closed:
                    break
                due, _, data = self.queue[0]
                wait = due - time.monotonic()
                if wait > 0:
                    self.cv.wait(wait)
                    continue
                heapq.heappop(self.queue)
            try:
                self.dst.sendall(data)
            except OSError:
                break
        for s in (self.dst, self.src):
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass


def relay(listen: tuple[str, int], to: tuple[str, int], delay_ms: float, jitter_ms: float, loss_pct: float,
          rto_ms: float = 200.0, seed: int = 0, stop: threading.Event | None = None) -> None:
    stop = stop or threading.Event()
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    server.bind(listen)
    server.listen(16)
    rng = random.Random(seed)
    while not stop.is_set():
        ready, _, _ = select.select([server], [], [], 0.2)
        if not ready:
            continue
        a, _ = server.accept()
        try:
            b = socket.create_connection(to, timeout=5)
        except OSError:
            a.close()
            continue
        for s in (a, b):
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        for src, dst in ((a, b), (b, a)):
            p = Pipe(src, dst, delay_ms / 1e3, jitter_ms / 1e3, loss_pct / 100.0, rto_ms / 1e3, random.Random(rng.random()))
            threading.Thread(target=p.reader, daemon=True).start()
            threading.Thread(target=p.writer, daemon=True).start()
    server.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--listen", required=True, metavar="HOST:PORT")
    ap.add_argument("--to", required=True, metavar="HOST:PORT")
    ap.add_argument("--delay", type=float, default=20.0, metavar="MS")
    ap.add_argument("--jitter", type=float, default=5.0, metavar="MS")
    ap.add_argument("--loss", type=float, default=2.0, metavar="PERCENT")
    ap.add_argument("--rto", type=float, default=200.0, metavar="MS", help="what a lost segment costs (TCP's minimum RTO)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    host, port = a.listen.rsplit(":", 1)
    thost, tport = a.to.rsplit(":", 1)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    relay((host, int(port)), (thost, int(tport)), a.delay, a.jitter, a.loss, a.rto, a.seed, stop)


if __name__ == "__main__":
    main()
