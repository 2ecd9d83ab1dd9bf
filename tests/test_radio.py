"""The radio bridge, closed loop in virtual time: cflib's own Commander, Extpos and Supervisor build the CRTP
packets, the firmware model (tools/firmware.py) decodes and flies them, its poses come back as the mocap's.
And once through cflib's real `Crazyflie` over an in-process link (tests/sim_link.py)."""

from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest
from cflib.crazyflie.commander import Commander
from cflib.crazyflie.extpos import Extpos
from cflib.crazyflie.localization import Localization
from cflib.crazyflie.supervisor import Supervisor

from agent.dynamics import max_acceleration
from agent.messages import Setpoint
from tests.test_distributed import HUNT, ROOT, prefix, router
from tools import radio
from tools.firmware import SimCrazyflie
from tools.net import Keys
from tools.radio import Bridge, DroneLink
from world import robots as rb
from world.messages import Poses, Ring, WorldState
from world.wire import pack

CONFIG = rb.load("examples/robots.toml")


class Callbacks:
    def __init__(self) -> None:
        self.cbs = []

    def add_callback(self, cb) -> None:
        self.cbs.append(cb)

    def call(self, *args) -> None:
        for cb in self.cbs:
            cb(*args)


class Params:
    """cflib's `cf.param` as far as the bridge uses it; a write reaches the drone and echoes back at once."""

    def __init__(self, cf) -> None:
        self.cf, self.callbacks, self.values = cf, {}, {}

    def set_value(self, name: str, value) -> None:
        self.cf.drone.set_param(name, float(value), self.cf.clock())
        group, param = name.split(".")
        self.values.setdefault(group, {})[param] = str(float(value))
        for cb in self.callbacks.get(name, []):
            cb(name, str(value))

    def add_update_callback(self, group=None, name=None, cb=None) -> None:
        self.callbacks.setdefault(f"{group}.{name}", []).append(cb)


class Wire:
    """A Crazyflie stand-in whose packets, built by cflib's real classes, go straight into a SimCrazyflie."""

    class _Platform:
        def get_protocol_version(self):
            return 12

    def __init__(self, drone: SimCrazyflie, clock) -> None:
        self.drone, self.clock = drone, clock
        self.platform = self._Platform()
        self.broken = False
        self.connection_lost = Callbacks()
        self.param = Params(self)
        self.commander, self.loc, self.extpos = Commander(self), Localization(self), Extpos(self)
        self.supervisor = Supervisor(self)

    def add_port_callback(self, port, cb) -> None:
        pass

    def send_packet(self, pk, *args, **kwargs) -> None:
        if self.broken:
            raise OSError("radio gone")
        self.drone.handle(pk, self.clock())


def world_state(tick: int, stale: bool = False) -> bytes:
    return WorldState(tick=tick, time=tick * 0.1, arena=(4.0, 4.0), ring=Ring(), target_position=np.array([2.0, 2.0]),
                      target_velocity=np.zeros(2), target_acceleration=np.zeros(2), obstacle_positions=np.zeros((0, 2)),
                      obstacle_velocities=np.zeros((0, 2)), obstacle_radii=np.zeros(0), agent_ids=np.zeros(0, dtype=np.int64),
                      agent_states=np.zeros((0, 6)), agent_radii=np.zeros(0), stale=stale).pack()


class Flight:
    """A bridge and its three simulated drones, stepped together: the test says what the mocap, the world and
    the agents do (100 Hz poses, 10 Hz world states, 10 Hz setpoints, the bridge's 10 Hz tick)."""

    def __init__(self, headings: dict | None = None) -> None:
        self.t = 0.0
        headings = headings or {}
        self.drones = {r.agent_id: SimCrazyflie(r.name, r.start, headings.get(r.name, 0.0), start=0.0) for r in CONFIG.robots}
        self.bridge = Bridge(CONFIG, {})
        for r in CONFIG.robots:
            wire = Wire(self.drones[r.agent_id], lambda: self.t)
            assert radio.configure(wire, r) is None
            self.bridge.attach(DroneLink(r, wire, CONFIG.height))
        self.link = self.bridge.links
        self.tick = 0
        self.trace: list[tuple[float, int, np.ndarray]] = []

    def run(self, seconds: float, poses=True, world=True, stale=False, agent=None, extra=None) -> None:
        """`poses`: True, False or a set of agent ids whose body is seen; `agent(t, agent_id, drone)` -> Setpoint
        or None; `extra(t)`: anything else at 100 Hz."""
        end = self.t + seconds
        while self.t < end - 1e-9:
            k = round(self.t * 100)
            for d in self.drones.values():
                d.advance(self.t)
            seen = {i for i in self.drones if poses is True or (poses and i in poses)}
            if seen:
                bodies = {self.link[i].robot.body: self.drones[i].pose() for i in seen}
                motion = {self.link[i].robot.body: [float(v) for v in self.drones[i].xy[2:6]] for i in seen}
                self.bridge.on_poses(Poses(self.tick, bodies, 1, motion).pack(), "hunt/world/poses", self.t)
            if extra:
                extra(self.t)
            if k % 10 == 0:
                if world:
                    self.bridge.on_world(world_state(self.tick, stale), "hunt/world/state", self.t)
                    self.tick += 1
                if agent:
                    for i, d in self.drones.items():
                        sp = agent(self.t, i, d)
                        if sp is not None:
                            self.bridge.on_setpoint(sp.pack(), f"hunt/agent/{i}/setpoint", self.t)
                self.bridge.tick(self.t)
                for i, d in self.drones.items():
                    self.trace.append((round(self.t, 3), i, d.xy.copy()))
            self.t = round(self.t + 0.01, 6)

    def airborne(self, agent=None) -> None:
        """Until every drone flies (its agent sending `agent`'s setpoints)."""
        for _ in range(100):
            self.run(0.1, agent=agent)
            if all(link.state == "flying" for link in self.link.values()):
                return
        raise AssertionError({i: l.state for i, l in self.link.items()})

    def speed(self, agent_id: int) -> float:
        return float(np.hypot(*self.drones[agent_id].xy[2:4]))


def hold_still(t, i, d):
    return Setpoint(i, 0, 0.0, 0.0, 0.0, 1.0)


def test_waits_on_the_ground_until_its_pose_and_the_world_flow_then_takes_off_after_the_set_up():
    f = Flight()
    f.run(5.0, poses=False)  # the world runs, the mocap does not see the drones
    f.run(5.0, world=False)  # the mocap sees them, no world
    assert all(link.state == "waiting" for link in f.link.values()) and not any(d.took_off for d in f.drones.values())
    f.airborne(hold_still)
    f.run(1.5, agent=hold_still)
    d = f.drones[0]
    assert d.z == pytest.approx(CONFIG.height, abs=0.05) and d.state == "flying"
    assert {n: d.params[n][1] for n in radio.FIRMWARE_PARAMS} == pytest.approx(radio.FIRMWARE_PARAMS)
    order = [what for _, what in sorted(d.events) if what in ("extposes start", "param kalman.resetEstimation=1", "armed", "flying")]
    assert order == ["extposes start", "param kalman.resetEstimation=1", "armed", "flying"]


def test_a_second_incarnation_of_an_agent_is_not_flown_while_the_first_speaks():
    f = Flight()
    f.airborne(hold_still)  # incarnation 0 flies
    b = f.bridge
    second = lambda roll, t: b.on_setpoint(Setpoint(0, 1, roll, 0.0, 0.0, 1.0, "plan", 1, 200).pack(), "hunt/agent/0/setpoint", t)
    b.on_setpoint(Setpoint(0, 1, 2.0, 0.0, 0.0, 1.0, "plan", 1, 0).pack(), "hunt/agent/0/setpoint", f.t)
    second(9.0, f.t + 0.01)
    assert f.link[0].setpoint.roll == 2.0 and b.drops.count == 1
    second(9.0, f.t + radio.SILENCE_S + 0.1)  # the first went silent (it died): the new one flies
    assert f.link[0].setpoint.roll == 9.0 and b.drops.count == 1


def test_a_duplicates_token_that_comes_and_goes_does_not_hold_the_first_agents_drone():
    f = Flight()
    f.airborne(hold_still)
    f.run(radio.FIRST_SETPOINT_S, agent=hold_still)
    first, second = (f"hunt/alive/agent/1/{inc}/{'0' * 16}" for inc in (100, 200))
    f.bridge.on_alive(first, True, f.t)
    f.bridge.on_alive(second, True, f.t)  # a second `hunt agent --id 1` shows its token a moment and leaves
    f.bridge.on_alive(second, False, f.t)
    assert f.link[1].state == "flying" and not f.link[1].agent_gone
    f.bridge.on_alive(first, False, f.t)
    assert f.link[1].state == "holding"


def test_a_hiccup_in_the_poses_pauses_the_take_off_a_lasting_loss_lands_it():
    f = Flight()
    while f.link[0].state != "takeoff":
        f.run(0.1, agent=hold_still)
    f.run(0.6, agent=hold_still)
    f.run(0.5, poses={1, 2}, agent=hold_still)  # cf1 unseen for 0.5 s mid-climb
    assert f.link[0].state == "takeoff" and f.link[0].z_cmd < f.link[1].z_cmd - 0.1  # its climb paused
    f.run(3.0, agent=hold_still)
    assert f.link[0].state == "flying"
    g = Flight()
    while g.link[0].state != "takeoff":
        g.run(0.1, agent=hold_still)
    g.run(0.6, agent=hold_still)
    g.run(radio.POSE_LAND_S + 0.2, poses={1, 2}, agent=hold_still)
    assert g.link[0].state == "landing" and g.link[1].state == "flying"


def test_a_hover_setpoint_left_from_before_the_take_off_does_not_keep_it_down():
    f = Flight()
    f.run(0.5, world=False, agent=lambda t, i, d: Setpoint(i, 0, 0.0, 0.0, 0.0, 1.0, "hover"))  # an agent without a world
    for _ in range(100):
        f.run(0.1)
        if all(link.state in ("flying", "holding") for link in f.link.values()):
            break
    f.run(0.2)
    assert all(link.state == "holding" and link.events[-1][2] == f"agent {i} hovers" for i, link in f.link.items())
    assert all(d.took_off and d.z > 0.8 * CONFIG.height for d in f.drones.values())


def test_a_positive_pitch_accelerates_toward_plus_x_and_the_firmware_model_is_the_other_way_round():
    f = Flight()
    f.airborne(hold_still)
    x0 = f.drones[0].xy[0]
    f.run(1.0, agent=lambda t, i, d: Setpoint(i, 0, 0.0, 5.0, 0.0, 1.0))  # the agents' convention: u_x = g pitch
    assert f.drones[0].xy[0] - x0 > 0.2 and abs(f.drones[0].xy[1] - CONFIG.robots[0].start[1]) < 0.02
    bare = SimCrazyflie("cf", (0.0, 0.0), start=0.0)  # the firmware's own convention: positive pitch is nose up
    bare.set_param("stabilizer.estimator", 2, 0.0)
    bare.armed, bare.state, bare.z = True, "flying", 1.0
    for k in range(100):
        bare._accept(("zdistance", 0.0, 5.0, 0.0, 1.0), k * 0.01)
        bare.advance(k * 0.01)
    assert bare.xy[0] < -0.2


def test_a_drone_standing_30_degrees_off_still_flies_the_agents_world_frame_command():
    f = Flight(headings={"cf1": 30.0})
    f.airborne(hold_still)
    p0 = f.drones[0].xy[0:2].copy()
    f.run(1.5, agent=lambda t, i, d: Setpoint(i, 0, 0.0, 5.0, 0.0, 1.0))
    v = f.drones[0].xy[2:4]
    assert abs(math.degrees(math.atan2(v[1], v[0]))) < 2.0 and f.drones[0].xy[0] - p0[0] > 0.3
    # without the heading (the quaternion read as level and straight) the same command goes 30 deg off
    g = Flight(headings={"cf1": 30.0})
    g.airborne(hold_still)
    g.link[0].yaw = 0.0
    real = DroneLink.pose
    DroneLink.pose = lambda self, p, now: real(self, [*p[0:3], 0.0, 0.0, 0.0, 1.0], now)
    try:
        g.run(1.5, agent=lambda t, i, d: Setpoint(i, 0, 0.0, 5.0, 0.0, 1.0))
    finally:
        DroneLink.pose = real
    w = g.drones[0].xy[2:4]
    assert math.degrees(math.atan2(w[1], w[0])) == pytest.approx(30.0, abs=3.0)


@pytest.mark.parametrize("field, value", [("roll", math.nan), ("roll", 1e39), ("pitch", 90.0), ("yaw_rate", 5000.0)])
def test_hostile_setpoints_are_refused_counted_and_the_drone_flies_on(field, value):
    f = Flight()
    f.airborne(hold_still)

    def hostile(t, i, d):
        sp = hold_still(t, i, d).to_dict()
        if i == 0:
            sp[field] = value
        return sp

    f.run(2.0, agent=hold_still, extra=lambda t: f.bridge.on_setpoint(pack(hostile(t, 0, None)), "hunt/agent/0/setpoint", t))
    link, d = f.link[0], f.drones[0]
    assert link.refused == 200 and link.state == "flying" and d.state == "flying"
    assert f.speed(0) < 0.05 and not any("levelled" in what for _, what in d.events)


def test_beyond_the_protocols_bounds_is_refused_and_a_tighter_link_clamps_and_counts():
    f = Flight()
    f.airborne(hold_still)
    f.bridge.on_setpoint(Setpoint(1, 1, 20.0, -22.0, 100.0, 1.0).pack(), "hunt/agent/1/setpoint", f.t)  # the decoder's +-15 deg, yaw rate 0
    assert f.link[1].setpoint.roll == 0.0 and f.link[1].refused == 1 and f.link[1].clamped == 0
    f.link[1].max_tilt = 3.0  # a link with a tighter limit clamps what reaches it
    f.bridge.on_setpoint(Setpoint(1, 2, 3.2, -4.0, 0.0, 1.0).pack(), "hunt/agent/1/setpoint", f.t)
    sp = f.link[1].setpoint  # the combined tilt, direction kept
    assert math.hypot(sp.roll, sp.pitch) == pytest.approx(3.0) and sp.roll / sp.pitch == pytest.approx(-0.8)
    assert f.link[1].clamped == 1 and f.link[1].refused == 1


def test_a_tilt_within_each_axis_but_not_combined_reaches_a_turned_drone_at_the_limit():
    f = Flight(headings={"cf1": 30.0})
    f.airborne(hold_still)
    f.run(1.0, agent=lambda t, i, d: Setpoint(i, 0, 12.0, -12.0, 0.0, 1.0))  # 17 deg together
    assert all(link.clamped >= 9 and link.refused == 0 for link in f.link.values())
    assert max(d.max_tilt for d in f.drones.values()) == pytest.approx(15.0, abs=1e-6)  # the firmware got 15, never more


def test_a_silent_agent_its_drone_brakes_holds_then_lands_where_it_is_unlocked():
    f = Flight()
    f.airborne(hold_still)
    f.run(1.0, agent=lambda t, i, d: Setpoint(i, 0, 0.0, 8.0, 0.0, 1.0))  # all three speed up along +x
    fast, speeds = f.speed(0), []
    f.run(0.3 + 1.2, agent=lambda t, i, d: None if i == 0 else hold_still(t, i, d), extra=lambda t: speeds.append(f.speed(0)))
    assert fast > 1.0 and f.link[0].state == "holding" and f.speed(0) < 0.1  # the firmware's hover is a brake...
    assert max(a - b for a, b in zip(speeds, speeds[1:])) / 0.01 < max_acceleration()  # ...no harder than any drone's
    where = f.drones[0].xy[0:2].copy()
    f.run(radio.LAND_AFTER_S + 3.5, agent=lambda t, i, d: None if i == 0 else hold_still(t, i, d))
    d = f.drones[0]
    assert f.link[0].state == "landed" and d.flight()["end"] == "landed" and np.hypot(*(d.xy[0:2] - where)) < 0.2
    f.run(radio.LANDED_LINGER_S + 1.0, agent=hold_still)
    assert d.state != "locked" and f.link[1].state == "flying"


def test_an_agent_whose_token_goes_has_its_drone_hold_at_once_and_back_it_flies_again():
    f = Flight()
    f.airborne(hold_still)
    f.run(radio.FIRST_SETPOINT_S, agent=hold_still)
    f.bridge.on_alive(f"hunt/alive/agent/1/100/{'0' * 16}", False, f.t)
    assert f.link[1].state == "holding" and f.link[1].events[-1][2] == "agent 1 is gone"
    n = f.drones[1].counts["zdistance"]
    f.run(0.2, agent=hold_still)  # its last setpoints, still arriving, are not flown
    assert f.drones[1].counts["zdistance"] == n and f.link[1].state == "holding" and f.link[0].state == "flying"
    f.bridge.on_alive(f"hunt/alive/agent/1/100/{'0' * 16}", True, f.t)
    f.run(0.2, agent=hold_still)
    assert f.link[1].state == "flying" and f.drones[1].counts["zdistance"] > n


def test_a_hold_starts_from_the_worlds_estimate_of_the_drones_velocity_and_only_a_recent_sane_one():
    link = DroneLink(CONFIG.robots[0], None, 1.0)
    assert link.velocity_now(1.0) == (0.0, 0.0)
    link.take_motion([1.0, 0.5, 2.0, 0.0], 1.0)
    assert link.velocity_now(1.1) == pytest.approx((1.0 + 2.0 * 0.1, 0.5))
    assert link.velocity_now(1.0 + radio.MAX_MOTION_AGE_S + 0.01) == (0.0, 0.0)
    link.take_motion([1.0, 0.5, 0.0, -40.0], 1.0)  # a glitch: no tilt within the limit accelerates it this fast
    a_max = radio.max_acceleration(radio.MAX_TILT_DEG)
    assert link.velocity_now(1.2) == pytest.approx((1.0, 0.5 - a_max * 0.2))
    for junk in ([math.nan, 0, 0, 0], [1e9, 0, 0, 0], ["x", 0, 0, 0], None, [1, 2]):
        link.take_motion(junk, 2.0)
    assert link.motion[4] == 1.0


def test_setpoints_again_after_a_short_silence_fly_on():
    f = Flight()
    f.airborne(hold_still)
    f.run(radio.FIRST_SETPOINT_S, agent=hold_still)
    f.run(0.6, agent=lambda t, i, d: None if i == 2 else hold_still(t, i, d))
    assert f.link[2].state == "holding"
    f.run(0.2, agent=hold_still)
    assert f.link[2].state == "flying"


def test_the_world_dies_every_drone_is_still_in_1_5_s_and_down_in_6_s():
    f = Flight()
    f.airborne(hold_still)
    f.run(1.2, agent=lambda t, i, d: Setpoint(i, 0, -6.0, 6.0, 0.0, 1.0))
    assert min(f.speed(i) for i in f.drones) > 1.4  # about the agents' speed limit
    kill = f.t
    f.run(1.5, world=False, poses=False, agent=lambda t, i, d: Setpoint(i, 0, 0.0, 0.0, 0.0, 1.0, "hover"))
    assert max(f.speed(i) for i in f.drones) < 0.1
    f.run(4.5, world=False, poses=False)
    assert all(d.flight()["end"] == "landed" and d.flight()["time"] - kill < 6.0 for d in f.drones.values())


def test_an_occluded_body_for_1_s_holds_and_flies_on_for_longer_it_lands():
    f = Flight()
    f.airborne(hold_still)
    f.run(1.0, poses={1, 2}, agent=hold_still)
    assert f.link[0].state == "holding"
    f.run(0.5, agent=hold_still)
    assert f.link[0].state == "flying"
    f.run(radio.POSE_LAND_S + 0.2, poses={1, 2}, agent=hold_still)
    assert f.link[0].state == "landing" and f.link[1].state == "flying"


def test_a_world_stale_for_long_lands_everyone():
    f = Flight()
    f.airborne(hold_still)
    f.run(radio.WORLD_STALE_LAND_S - 0.5, stale=True, agent=lambda t, i, d: Setpoint(i, 0, 0.0, 0.0, 0.0, 1.0, "hover"))
    assert all(link.state == "holding" for link in f.link.values())
    f.run(1.0, stale=True, agent=lambda t, i, d: Setpoint(i, 0, 0.0, 0.0, 0.0, 1.0, "hover"))
    assert all(link.state == "landing" for link in f.link.values())


def test_stop_lands_the_flying_and_keeps_the_grounded_down():
    f = Flight()
    f.airborne(hold_still)
    f.bridge.links[3] = grounded = DroneLink(rb.Robot("cf4", "udp://x", 3, "cf4", (1.0, 1.0)), None, 1.0)
    f.bridge.land_all("test", f.t)
    f.run(4.0)
    assert f.bridge.all_down() and grounded.state == "landed"
    assert all(d.flight()["end"] == "landed" and not d.flight()["locked"] for d in f.drones.values())


def test_a_failing_send_is_counted_a_lost_link_is_final_and_the_others_fly_on(caplog):
    f = Flight()
    f.airborne(hold_still)
    f.link[1].cf.broken = True
    f.run(0.3, agent=hold_still)
    assert f.link[1].send_errors > 0 and f.link[1].state == "flying"
    f.link[1].cf.connection_lost.call("udp://x", "Too many packets lost!\ndetails")
    f.run(0.5, agent=hold_still)
    assert f.link[1].state == "lost" and "link lost (Too many packets lost!)" in caplog.text
    assert f.link[0].state == f.link[2].state == "flying"


def test_unknown_robots_garbage_and_bad_poses_are_dropped_and_counted(caplog):
    f = Flight()
    b = f.bridge
    b.on_setpoint(Setpoint(9, 1, 1.0, 1.0, 0.0, 1.0).pack(), "hunt/agent/9/setpoint", 1.0)
    b.on_setpoint(b"\x00\x01", "hunt/agent/0/setpoint", 1.0)
    b.on_setpoint(Setpoint(1, 1, 1.0, 1.0, 0.0, 1.0).pack(), "hunt/agent/0/setpoint", 1.0)  # agent 1's on agent 0's key
    b.on_poses(b"junk", "hunt/world/poses", 1.0)
    b.on_poses(pack({"schema": "hunt.poses/2", "episode": 1, "tick": 0, "motion": {},
                     "bodies": {"cf1": [1.0, "x"], "cf2": [math.nan] * 7, "cf3_markers": [1e9] * 7}}), "hunt/world/poses", 1.0)
    assert "agent 9" in caplog.text and b.drops.count == 3 and f.link[0].refused == 1  # the bad poses: never decoded
    for link, p in zip(f.link.values(), ([1.0, "x"], [math.nan] * 7, [1e9] * 7)):  # and a link refuses one itself
        link.pose(p, 1.0)
    assert all(link.setpoint is None for link in f.link.values())
    assert [f.link[i].bad_poses for i in range(3)] == [1, 1, 1] and all(d.counts["extpose"] == 0 for d in f.drones.values())


def test_the_world_leaves_a_glitching_body_out_of_its_poses_and_the_others_fly_on():
    frame = {"cf1": ([1.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0], [0.1, 0.0, 0.0, 0.0]), "cf2": ([math.nan] * 7, [0.0] * 4),
             "cf3_markers": ([1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0], [math.nan] * 4)}
    poses = Poses.unpack(Poses.of(4, frame, 7).pack())
    assert sorted(poses.bodies) == ["cf1", "cf3_markers"] and sorted(poses.motion) == ["cf1"] and poses.episode == 7


def test_mocap_poses_go_out_with_extpose_by_body_name():
    f = Flight()
    f.run(0.01)
    assert f.drones[2].counts["extpose"] == 1 and f.link[2].robot.body == "cf3_markers"


def test_the_firmware_watchdog_levels_then_drops_a_drone_nobody_commands():
    d = SimCrazyflie("cf", (1.0, 1.0), start=0.0)
    d.set_param("stabilizer.estimator", 2, 0.0)
    d.armed, d.state, d.z, d.took_off = True, "flying", 1.0, True
    d.xy[2] = 1.0  # flying at 1 m/s
    d._accept(("zdistance", 0.0, -3.0, 0.0, 1.0), 0.0)
    d.advance(0.45)
    assert d.state == "flying" and d.motors
    d.advance(0.6)
    assert d.state == "warning" and d.xy[4] == pytest.approx(0.0, abs=0.3) and d.xy[2] > 0.5  # level: it drifts on
    d.advance(2.1)
    assert d.state == "locked" and d.flight()["end"] == "fall" and d.flight()["time"] == pytest.approx(2.01, abs=0.02)


@pytest.mark.parametrize("notify, then_zero, locked", [(True, False, False), (False, False, True), (True, True, True)])
def test_a_landing_ends_unlocked_only_with_notify_and_no_zero_setpoint_for_2_s(notify, then_zero, locked):
    d = SimCrazyflie("cf", (1.0, 1.0), start=0.0)
    d.armed, d.state, d.took_off = True, "flying", True
    d._accept(("hover", 0.0, 0.0, 0.0, 0.0), 0.0)
    d.advance(0.1)
    d._accept(("stop",), 0.1)
    if notify:
        d.relaxed, d.setpoint_at = True, 0.1
    if then_zero:  # what cflib's close_link sends
        d._accept(("stop",), 0.5)
    d.advance(5.0)
    assert (d.state == "locked") == locked and d.flight()["end"] == "landed"


def test_the_real_cflib_crazyflie_connects_and_takes_the_set_up_over_an_in_process_link():
    import time

    from tests import sim_link

    uri = "sim://cf-test"
    sim_link.DRONES[uri] = drone = SimCrazyflie("cf1", (0.5, 0.5), start=time.monotonic())
    sim_link.register()
    robot = rb.Robot("cf1", uri, 0, "cf1", (0.5, 0.5))
    cf = radio.connect_crazyflie(robot, timeout=5.0)
    try:
        assert cf is not None and radio.configure(cf, robot) is None
        assert {n: drone.params[n][1] for n in radio.FIRMWARE_PARAMS} == pytest.approx(radio.FIRMWARE_PARAMS)
        cf.supervisor.send_arming_request(True)
        cf.commander.send_hover_setpoint(0.0, 0.0, 0.0, 0.3)
        time.sleep(0.05)
        assert drone.armed and drone.counts["hover"] == 1
    finally:
        cf.close_link()


@pytest.mark.parametrize("text, says", [
    ("[arena]\nsize = [4, 4]\n[target]\nbody='t'\n[[robots]]\nname='a'\nuri='radio://0/80/2M/E7'\nid=0\nstart=[9, 1]\n", "outside the arena"),
    ("[arena]\nsize = [4, 4]\n[target]\nbody='t'\n[[robots]]\nname='a'\nuri='bluetooth://x'\nid=0\nstart=[1, 1]\n", "must start with"),
    ("[arena]\nsize = [4, 4]\n[target]\nbody='a'\n[[robots]]\nname='a'\nuri='radio://0/1'\nid=0\nstart=[1, 1]\n", "named twice"),
    ("[arena]\nsize = [4, 4]\n[target]\nbody='t'\n[[robots]]\nname='a'\nuri='radio://0/1'\nid=0\nstart=[1, 1]\n"
     "[[robots]]\nname='b'\nuri='radio://0/2'\nid=0\nstart=[2, 1]\n", "robots[1].id"),
    ("[arena]\nsize = [4, 4]\n[target]\nbody='t'\n[[robots]]\nname='a'\nuri='radio://0/1'\nid=0\nstart=[1, 1]\nspeed=3\n", "robots[0].speed: unknown field"),
    ("[arena\n", "not valid TOML"),
])
def test_bad_robot_configs_are_one_clear_line(tmp_path, text, says):
    f = tmp_path / "r.toml"
    f.write_text(text)
    with pytest.raises(rb.ConfigError) as exc:
        rb.load(f)
    assert says in str(exc.value) and str(f) in str(exc.value) and "\n" not in str(exc.value)


def test_radio_without_a_dongle_or_with_an_unknown_robot_is_one_clear_line():
    import subprocess

    from tests.test_distributed import HUNT, ROOT

    p = subprocess.run(HUNT + ["radio", "--robots", "examples/robots.toml", "--robot", "cf9"], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2 and "no robot named 'cf9'" in p.stderr
    p = subprocess.run(HUNT + ["radio", "--robots", "examples/robots.toml", "--robot", "cf1"], capture_output=True, text=True,
                       cwd=ROOT, timeout=60)
    if p.returncode == 0:
        pytest.skip("a Crazyflie answered: this machine has a radio")
    assert p.returncode == 1 and "no robot could be reached" in p.stderr and "Traceback" not in p.stderr


def test_a_second_bridge_for_a_drone_another_bridge_flies_leaves_it_alone_before_opening_a_link(tmp_path):
    """Two `hunt radio` for one drone (two companion computers given the same robots file) sent it two command
    streams, and one's failsafe landing fought the other's setpoints."""
    endpoint = f"unixsock-stream/{tmp_path}/router.sock"
    tag = prefix()
    r = router(endpoint)
    try:
        first = r.liveliness().declare_token(Keys(tag).alive_radio(0, 5))  # a bridge flies agent 0's drone (cf1)
        p = subprocess.run(HUNT + ["radio", "--robots", str(ROOT / "examples" / "robots.toml"), "--robot", "cf1", "--prefix", tag,
                                   "--mode", "client", "--connect", endpoint, "--no-multicast-scouting"],
                           capture_output=True, text=True, timeout=60, cwd=ROOT)
        first.undeclare()
    finally:
        r.close()
    assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr
    assert "cf1 (agent 0) is flown by another bridge (incarnation 5); this one leaves it alone" in p.stderr
    assert "connects none" in p.stderr and "radio://" not in p.stderr  # no link was opened to it


class _Token:
    def __init__(self, key, live):
        self.key, self.live = key, live
        live.add(key)

    def undeclare(self):
        self.live.discard(self.key)


def test_two_bridges_started_at_once_the_younger_gives_the_drone_up(monkeypatch):
    keys = Keys("hunt")
    live: set = set()
    asked = []

    def tokens(session, key):  # the elder (incarnation 7) shows up between our two looks
        asked.append(key)
        if len(asked) == 2:
            live.add(keys.alive_radio(0, 7))
        return set(live)

    class Session:
        def liveliness(self):
            return self

        def declare_token(self, key):
            return _Token(key, live)

    monkeypatch.setattr(radio, "live_tokens", tokens)
    robots = rb.parse({"arena": {"size": [4, 4]}, "target": {"body": "t"},
                       "robots": [{"name": "a", "uri": "radio://0/80/2M/E7E7E7E701", "id": 0, "start": [1, 1]},
                                  {"name": "b", "uri": "radio://0/80/2M/E7E7E7E702", "id": 1, "start": [2, 1]}]}).robots
    held: list = []
    kept = radio.claim_drones(Session(), keys, robots, 9, held)
    assert [r.name for r in kept] == ["b"]  # agent 0's drone is the elder's; agent 1's is ours
    assert live == {keys.alive_radio(0, 7), keys.alive_radio(1, 9)} and len(held) == 1
