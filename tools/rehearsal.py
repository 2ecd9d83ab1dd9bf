"""`hunt sim --rehearsal`: a whole real flight with simulated Crazyflies instead of radios and motion capture.

Every program of a real flight runs unchanged, in the order docs/deploy.md gives: `hunt router`, (`hunt
record`, `hunt view`), `hunt coordinator`, the agents, `hunt radio` (its drones connect over cflib's udp:// driver and wait
on the ground), then `hunt world --source mocap --mocap-type rehearsal` (the poses flow: the drones take off).
`hunt crazyflies` stands in for the hardware: the firmware model of each drone (tools/firmware.py) takes the
CRTP packets cflib builds, and the motion capture reports where they fly. This conductor follows the episode
time (it tells the drones, so the target and the obstacles move as in the scenario, and fires `--inject`),
waits for the world's summary and then for the bridge to put every drone down, and adds to the summary
`flights` (how each drone's flight ended, from the simulated drones) and `radio` (the bridge's counts).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import select
import signal
import subprocess
import threading
import time

from agent.messages import Setpoint
from tools.launcher import GRACE, StatusLine, Swarm, hunt_command
from tools.net import Keys, NetError, Stopper, child_env, open_session
from tools.radio import STOP_TIMEOUT
from world import scenario_file
from world.wire import pack

SETUP_S = 15.0  # s of episode time on top of the scenario's limit: settling, arming, the take-off
LAND_WAIT = 25.0  # s the conductor waits, after the world ended, for the bridge to put every drone down
WATCHDOG_SHOW = 3.0  # s after the bridge is gone: what the firmware's watchdog does is seen (it falls at 2 s)
HOSTILE = (("roll", math.nan), ("roll", 1e39), ("pitch", 90.0), ("yaw_rate", 5000.0))
HOSTILE_RATE = 20.0  # Hz: twice the agents' rate, so the hostile ones are most of what comes


class Rehearsal(Swarm):
    piped = ("world", "radio")

    def __init__(self, args, scenario, params_argv: list[str]) -> None:
        super().__init__(args, scenario, params_argv)
        self.drones: subprocess.Popen | None = None
        self.flights: list | None = None
        self.radio_report: dict | None = None
        self.hostile_sent = 0
        self.ended_by = None
        self._tell = threading.Lock()

    def start(self, stopper: Stopper) -> None:
        a = self.args
        self.scenario_file = os.path.join(self.tmp, "scenario.toml")
        scenario_file.save(self.scenario, self.scenario_file)
        robots = os.path.join(self.tmp, "robots.toml")
        cmd = hunt_command() + ["crazyflies", "--scenario-file", self.scenario_file, "--out", robots]
        for name, deg in a.heading:
            cmd += ["--heading", f"{name}={deg}"]
        if a.trace:
            cmd += ["--trace", a.trace]
        self.drones = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=child_env())
        ready = self._read_drones(30.0)
        if ready is None or "ready" not in ready:
            raise RuntimeError("the simulated drones (hunt crazyflies) did not start")
        self.start_router()
        self.start_watchers(stopper)
        self.spawn("coordinator", [])
        for i in range(len(self.scenario.agents)):
            if i not in a.external_agent:
                self.spawn(f"agent:{i}", self.agent_flags(i))
        self.spawn("radio", ["--robots", robots, "--json"])
        limit = self.scenario.time_limit + SETUP_S
        self.spawn("world", ["--source", "mocap", "--mocap-type", "rehearsal", "--mocap-host", ready["ready"]["mocap"],
                             "--robots", robots, "--time-limit", repr(limit), "--hold", str(a.hold), "--wait-coordinator",
                             "--start-timeout", "60", "--dt", repr(self.dt)])
        self.follow_world()

    def start_router(self) -> None:
        """`hunt router` as a program of its own (unless --connect names one), then this conductor's session."""
        a = self.args
        endpoint = a.connect[0] if a.connect else (a.listen or [f"unixsock-stream/{self.tmp}/router.sock"])[0]
        if not a.connect:
            self.children["router"] = subprocess.Popen(hunt_command() + ["router", "--listen", endpoint, "--no-multicast-scouting",
                                                                         "--prefix", a.prefix],
                                                       stdout=subprocess.DEVNULL, stdin=subprocess.DEVNULL, env=child_env())
        client = argparse.Namespace(**{**vars(a), "connect": [endpoint], "listen": [], "config": None})
        for _ in range(100):
            try:
                self.session = open_session(client, mode="client", listen=[])
                return
            except NetError:
                time.sleep(0.1)
        raise RuntimeError(f"no router at {endpoint}")

    def _read_drones(self, timeout: float) -> dict | None:
        ready, _, _ = select.select([self.drones.stdout], [], [], timeout)
        line = self.drones.stdout.readline() if ready else ""
        return json.loads(line) if line.startswith("{") else None

    def tell(self, line: str) -> None:
        """A line to the simulated drones (time, occlude)."""
        with self._tell:
            try:
                self.drones.stdin.write(line + "\n")
                self.drones.stdin.flush()
            except (BrokenPipeError, ValueError, OSError):
                pass

    def _on_world(self, sample) -> None:
        super()._on_world(sample)
        self.tell(f"time {self.world_time!r}")

    def inject(self, f) -> None:
        if f.action == "occlude":
            self.tell(f"occlude {f.role} {f.duration!r}")
        elif f.action == "bad":
            threading.Thread(target=self._hostile, args=(f.agent_id, f.duration), daemon=True).start()
        else:
            super().inject(f)
            return
        self.injected.append({"fault": f.text, "time": round(self.world_time, 3)})

    def _hostile(self, agent_id: int, seconds: float) -> None:
        """Setpoints nobody should send, on agent `agent_id`'s key, cycling through HOSTILE."""
        key = Keys(self.args.prefix).setpoint(agent_id)
        end = time.monotonic() + seconds
        k = 0
        while time.monotonic() < end and self.session is not None:
            field, value = HOSTILE[k % len(HOSTILE)]
            d = Setpoint(agent_id, round(self.world_time / self.dt), 0.0, 0.0, 0.0, 1.0).to_dict()
            d[field] = value
            self.session.put(key, pack(d))
            k += 1
            time.sleep(1.0 / HOSTILE_RATE)
        self.hostile_sent = k

    def wait_summary(self, stopper: Stopper, timeout: float) -> dict | None:
        """The world's summary: when it ends, or, once the bridge is gone (killed, or `hunt stop` put every drone
        down), after the firmware had its say; then the world is stopped as a pilot would."""
        world, radio = self.children["world"], self.children["radio"]
        deadline = time.monotonic() + timeout
        self.ended_by = "world"
        while world.poll() is None and not stopper.stopped and time.monotonic() < deadline:
            if radio.poll() is not None:
                self.ended_by = "radio"
                stopper.wait(WATCHDOG_SHOW)
                break
            time.sleep(0.05)
        if stopper.stopped:
            self.ended_by = "signal"
        return super().wait_summary(stopper, 0.0)

    def wait_down(self, stopper: Stopper) -> None:
        """After the world: the bridge puts every drone down and exits; if it is gone, the firmware has its say."""
        radio = self.children["radio"]
        deadline = time.monotonic() + LAND_WAIT
        while radio.poll() is None and time.monotonic() < deadline and not stopper.stopped:
            time.sleep(0.1)
        if radio.poll() not in (None, 0) and self.ended_by != "radio":
            stopper.wait(WATCHDOG_SHOW)

    def _stop_children(self) -> None:
        """The world, the coordinator and the agents as in `hunt sim`; then the bridge, with the time to land its
        drones (SIGTERM lands them); then the drones, which say how each flight ended."""
        radio = self.children.pop("radio", None)
        router = self.children.pop("router", None)
        super()._stop_children()
        if radio is not None:
            self.children["radio"] = radio
            if radio.poll() is None:
                radio.send_signal(signal.SIGCONT)
                radio.terminate()
            try:
                out, _ = radio.communicate(timeout=STOP_TIMEOUT + 5)
            except subprocess.TimeoutExpired:
                radio.kill()
                out, _ = radio.communicate()
            lines = [l for l in (out or "").splitlines() if l.startswith("{")]
            self.radio_report = json.loads(lines[-1]) if lines else None
        if self.drones is not None:
            with self._tell:
                try:
                    self.drones.stdin.close()
                except OSError:
                    pass
            try:
                self.drones.wait(10)
            except subprocess.TimeoutExpired:
                self.drones.kill()
                self.drones.wait()
            out = self.drones.stdout.read()
            reports = [json.loads(l) for l in out.splitlines() if l.startswith('{"flights"')]
            self.flights = reports[-1]["flights"] if reports else None
        if router is not None:
            self.children["router"] = router

    def stop(self) -> None:
        router = self.children.get("router")
        super().stop()
        if router is not None and router.poll() is None:
            router.terminate()
            try:
                router.wait(GRACE)
            except subprocess.TimeoutExpired:
                router.kill()
                router.wait()


def run(args, scenario, params, params_argv: list[str], faults) -> tuple[dict, bool]:
    """(the rehearsal's result line, whether the world ended with a summary)."""
    stopper = Stopper()
    r = Rehearsal(args, scenario, params_argv)
    r.dt, r.alpha = params.dt, params.alpha
    summary, status = None, None
    try:
        r.start(stopper)
        status = StatusLine.on_terminal(r.session, args)
        threading.Thread(target=r.run_faults, args=(faults, stopper), daemon=True).start()
        limit = scenario.time_limit + SETUP_S + args.hold
        summary = r.wait_summary(stopper, timeout=limit * 2 + 60)
        r.wait_down(stopper)
        processes = len(r.children) + 1  # and the drones
    finally:
        if status is not None:
            status.close()
        r.stop()
    out = dict(summary or {})
    out.update(rehearsal=True, ended_by=r.ended_by, injected=r.injected, processes=processes, flights=r.flights, radio=r.radio_report,
               hostile_setpoints=r.hostile_sent)
    return out, summary is not None
