"""The radio bridge through cflib's real send path: cflib's own Commander, Extpos and Localization build the
CRTP packets; a fake Crazyflie decodes them as the firmware would (../shared/notes/cflib.md)."""

from __future__ import annotations

import struct

import pytest
from cflib.crazyflie.commander import Commander
from cflib.crazyflie.extpos import Extpos
from cflib.crazyflie.localization import Localization

from agent.messages import Setpoint
from tools.radio import LAND_AFTER_S, LAND_S, SILENCE_S, TAKEOFF_S, Bridge, DroneLink
from world import robots as rb
from world.wire import pack

CONFIG = rb.load("examples/robots.toml")


class FakeCrazyflie:
    """What the drone received: ('zdistance', roll, pitch, yaw_rate, z), ('stop',), ('extpose', x, y, z, qx, qy, qz, qw)."""

    class _Platform:
        def get_protocol_version(self):
            return 10

    def __init__(self) -> None:
        self.platform = self._Platform()
        self.received: list[tuple] = []
        self.broken = False
        self.commander = Commander(self)
        self.loc = Localization(self)
        self.extpos = Extpos(self)

    def add_port_callback(self, port, cb) -> None:
        pass

    def send_packet(self, pk) -> None:
        if self.broken:
            raise OSError("radio gone")
        data = bytes(pk.data)
        if pk.port == 7 and pk.channel == 0 and data[0] == 9:
            self.received.append(("zdistance", *struct.unpack("<ffff", data[1:])))
        elif pk.port == 7 and pk.channel == 0 and data[0] == 0:
            self.received.append(("stop",))
        elif pk.port == 6 and data[0] == Localization.EXT_POSE:
            self.received.append(("extpose", *struct.unpack("<fffffff", data[1:])))
        else:
            self.received.append(("other", pk.port, pk.channel, data))


def bridge():
    cfs = {r.agent_id: FakeCrazyflie() for r in CONFIG.robots}
    links = {r.agent_id: DroneLink(r, cfs[r.agent_id], CONFIG.height) for r in CONFIG.robots}
    for link in links.values():
        link.since = 0.0
    return Bridge(CONFIG, links), cfs


def sp(agent, tick, roll, pitch, mode="encircle"):
    return Setpoint(agent, tick, roll, pitch, 0.0, 1.0, mode).pack()


def run(b, t0, t1, feed=None, dt=0.1):
    t = t0
    while t < t1 - 1e-9:
        if feed:
            feed(t)
        b.tick(t)
        t = round(t + dt, 6)
    return t


def test_takes_off_then_forwards_exactly_the_agents_setpoints():
    b, cfs = bridge()
    run(b, 0.0, TAKEOFF_S + 0.05)
    heights = [m[4] for m in cfs[0].received]
    assert heights[0] == 0.0 and heights[-1] == pytest.approx(CONFIG.height) and heights == sorted(heights)
    assert all(m[1] == m[2] == 0.0 for m in cfs[0].received)  # level during the take-off
    cfs[0].received.clear()
    b.on_setpoint(sp(0, 7, 4.25, -3.5), "hunt/agent/0/setpoint", now=2.2)
    b.tick(2.25)
    assert cfs[0].received == [("zdistance", 4.25, -3.5, 0.0, pytest.approx(CONFIG.height))]
    assert b.links[0].state == "flying"


def test_attitude_beyond_the_limit_is_dropped_or_clamped_and_counted():
    b, cfs = bridge()
    run(b, 0.0, TAKEOFF_S + 0.05)
    b.on_setpoint(sp(1, 1, 4.0, -2.0), "hunt/agent/1/setpoint", now=2.2)
    b.on_setpoint(pack(dict(Setpoint(1, 2, 0.0, 0.0, 0.0, 1.0).to_dict(), roll=40.0)), "hunt/agent/1/setpoint",
                  now=2.21)  # beyond the protocol's bounds: never decoded
    b.tick(2.25)
    assert cfs[1].received[-1][1:3] == (4.0, -2.0) and b.drops.count == 1
    b.links[1].max_tilt = 3.0  # a link with a tighter limit clamps what reaches it
    b.on_setpoint(sp(1, 3, 4.0, -2.0), "hunt/agent/1/setpoint", now=2.3)
    b.tick(2.35)
    assert cfs[1].received[-1][1:3] == (3.0, -2.0) and b.links[1].clamped == 1


def test_a_second_incarnation_of_an_agent_is_not_flown_while_the_first_speaks():
    b, cfs = bridge()
    run(b, 0.0, TAKEOFF_S + 0.05)
    first = lambda tick, roll, now: b.on_setpoint(Setpoint(0, tick, roll, 0.0, 0.0, 1.0, "plan", 1, 100).pack(), "hunt/agent/0/setpoint", now=now)
    second = lambda tick, roll, now: b.on_setpoint(Setpoint(0, tick, roll, 0.0, 0.0, 1.0, "plan", 1, 200).pack(), "hunt/agent/0/setpoint", now=now)
    first(1, 2.0, 2.2)
    second(1, 9.0, 2.21)
    b.tick(2.25)
    assert cfs[0].received[-1][1] == 2.0 and b.drops.count == 1
    second(2, 9.0, 2.2 + SILENCE_S + 0.1)  # the first went silent (it died): the new one flies
    b.tick(2.2 + SILENCE_S + 0.15)
    assert cfs[0].received[-1][1] == 9.0


def test_silence_means_hover_then_landing_then_motors_stop():
    b, cfs = bridge()
    run(b, 0.0, TAKEOFF_S + 0.05)
    b.on_setpoint(sp(0, 1, 5.0, 5.0), "hunt/agent/0/setpoint", now=2.1)
    t = run(b, 2.1, 2.1 + SILENCE_S - 0.05)
    assert cfs[0].received[-1][1:3] == (5.0, 5.0)
    t = run(b, t, 2.1 + SILENCE_S + 0.15)
    assert b.links[0].state == "hover" and cfs[0].received[-1][1:3] == (0.0, 0.0)
    assert cfs[0].received[-1][4] == pytest.approx(CONFIG.height)
    t = run(b, t, t + LAND_AFTER_S + 0.2)
    assert b.links[0].state == "landing"
    run(b, t, t + LAND_S + 0.3)
    assert b.links[0].state == "landed" and cfs[0].received[-1] == ("stop",)
    downs = [m[4] for m in cfs[0].received if m[0] == "zdistance"][-int(LAND_S / 0.1):]
    assert downs == sorted(downs, reverse=True)


def test_setpoints_again_after_a_short_silence_fly_on():
    b, cfs = bridge()
    run(b, 0.0, TAKEOFF_S + 0.05)
    b.on_setpoint(sp(2, 1, 1.0, 1.0), "hunt/agent/2/setpoint", now=2.1)
    run(b, 2.1, 3.0)
    assert b.links[2].state == "hover"
    b.on_setpoint(sp(2, 9, -2.0, 3.0), "hunt/agent/2/setpoint", now=3.0)
    b.tick(3.05)
    assert b.links[2].state == "flying" and cfs[2].received[-1][1:3] == (-2.0, 3.0)


def test_ctrl_c_lands_everyone():
    b, cfs = bridge()
    run(b, 0.0, TAKEOFF_S + 0.5)
    b.land_all(now=2.5)
    run(b, 2.5, 2.5 + LAND_S + 0.3)
    assert b.all_down() and all(cf.received[-1] == ("stop",) for cf in cfs.values())


def test_a_lost_link_is_logged_and_the_others_fly_on(caplog):
    b, cfs = bridge()
    run(b, 0.0, 1.0)
    cfs[1].broken = True
    run(b, 1.0, 1.5)
    assert b.links[1].state == "lost" and "link lost" in caplog.text
    n0 = len(cfs[0].received)
    run(b, 1.5, 2.0)
    assert len(cfs[0].received) > n0 and b.links[0].state == "takeoff"


def test_mocap_poses_go_out_with_extpos():
    b, cfs = bridge()
    b.on_poses({"cf3_markers": [1.0, 2.0, 0.5, 0.0, 0.0, 0.0, 1.0], "cf1": [0.5, 0.25, 1.0, 0.0, 0.0, 0.0, 1.0], "x": [1] * 7})
    assert cfs[2].received == [("extpose", 1.0, 2.0, 0.5, 0.0, 0.0, 0.0, 1.0)]  # by body name, not robot name
    assert cfs[0].received == [("extpose", 0.5, 0.25, 1.0, 0.0, 0.0, 0.0, 1.0)]


def test_unknown_robots_and_garbage_are_dropped(caplog):
    b, cfs = bridge()
    b.on_setpoint(sp(9, 1, 1.0, 1.0), "hunt/agent/9/setpoint", now=1.0)
    b.on_setpoint(b"\x00\x01", "hunt/agent/0/setpoint", now=1.0)
    b.on_setpoint(sp(1, 1, 1.0, 1.0), "hunt/agent/0/setpoint", now=1.0)  # agent 1's setpoint on agent 0's key
    assert "agent 9" in caplog.text and b.drops.count == 2
    assert all(link.last is None for link in b.links.values())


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
