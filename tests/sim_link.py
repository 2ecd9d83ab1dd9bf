"""A `sim://<name>` link for cflib: the real `Crazyflie` talks to an in-process `tools.firmware.SimCrazyflie`
(the rehearsal serves the same model over `udp://`). `register()` puts the driver first in cflib's list."""

from __future__ import annotations

import queue
import threading
import time

import cflib.crtp
from cflib.crtp.crtpdriver import CRTPDriver
from cflib.crtp.exceptions import WrongUriType

from tools.firmware import SimCrazyflie

DRONES: dict[str, SimCrazyflie] = {}
LOCK = threading.Lock()


class SimDriver(CRTPDriver):
    def __init__(self) -> None:
        super().__init__()
        self.needs_resending = False  # nothing is lost: no retry timers
        self.drone: SimCrazyflie | None = None
        self.replies: queue.Queue = queue.Queue()
        self.link_error_callback = None

    def connect(self, uri, radio_link_statistics_callback, link_error_callback):
        if not uri.startswith("sim://"):
            raise WrongUriType("not a sim:// URI")
        if uri not in DRONES:
            raise Exception(f"no simulated drone {uri}")
        self.drone, self.link_error_callback = DRONES[uri], link_error_callback

    def send_packet(self, pk):
        if self.drone is not None:
            with LOCK:
                replies = self.drone.handle(pk, time.monotonic())
            for r in replies:
                self.replies.put(r)

    def receive_packet(self, wait=0):
        try:
            if wait == 0:
                return self.replies.get(False)
            return self.replies.get(True, None if wait < 0 else wait)
        except queue.Empty:
            return None

    def get_status(self):
        return "simulated"

    def get_name(self):
        return "sim"

    def scan_interface(self, address=None):
        return [[u, ""] for u in sorted(DRONES)]

    def close(self):
        self.drone = None


def register() -> None:
    if SimDriver not in cflib.crtp.CLASSES:
        cflib.crtp.CLASSES.insert(0, SimDriver)
