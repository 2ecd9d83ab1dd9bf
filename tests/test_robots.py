"""Crazyswarm2's crazyflies.yaml wherever a robot config goes: as it is, or with a small hunt file beside it;
a malformed one is one line naming the file and the field."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from tests.test_distributed import HUNT, ROOT
from world import robots as rb
from world.mocap import MocapSource, mock_bodies

YAML = "examples/crazyswarm2/crazyflies.yaml"
HUNT_FILE = "examples/crazyswarm2/hunt.toml"


def test_a_crazyswarm2_file_as_it_is():
    c = rb.load(ROOT / YAML)
    assert [(r.name, r.agent_id, r.body, r.uri) for r in c.robots] == [
        ("cf1", 0, "cf1", "radio://0/80/2M/E7E7E7E701"), ("cf2", 1, "cf2", "radio://0/80/2M/E7E7E7E702"),
        ("cf3", 2, "cf3", "radio://0/80/2M/E7E7E7E703")]  # cf4 is disabled
    assert c.origin == (-2.0, -2.0) and c.arena == (4.0, 4.0)  # centred on the mocap origin
    assert [r.start for r in c.robots] == [(0.5, 0.5), (3.5, 0.5), (2.0, 3.5)]  # in the arena frame
    assert c.target.body == "target" and c.obstacles == () and c.height == 1.0
    s = c.scenario()
    assert len(s.agents) == 3 and s.arena == (4.0, 4.0)


def test_a_hunt_file_beside_it_sets_the_rest():
    c = rb.load(ROOT / HUNT_FILE)
    assert [r.name for r in c.robots] == ["cf1", "cf2", "cf3"]
    assert [o.body for o in c.obstacles] == ["pole1"] and c.ring.radius == 0.8 and c.agent_radius == 0.2


def test_the_arena_origin_moves_the_mocap_frame():
    class Reader:
        def __init__(self, bodies):
            self.bodies = bodies

        def snapshot(self):
            return {n: (np.array(p, float), np.zeros(3), np.zeros(3), np.array([0, 0, 0, 1.0]), 0.0) for n, p in self.bodies.items()}

    c = rb.load(ROOT / YAML)
    bodies = {}
    for part in mock_bodies(c).split(";"):  # the mock backend is told where things are in the mocap frame
        name, values = part.rstrip(")").split("(")
        bodies[name] = [float(v) for v in values.split(",")[:3]]
    assert bodies["cf1"] == [-1.5, -1.5, 1.0] and bodies["target"] == [0.0, 0.0, 1.0]
    w = MocapSource(c, Reader(bodies), clock=lambda: 0.0).state()
    assert w.agent_states[:, 0:2].tolist() == [[0.5, 0.5], [3.5, 0.5], [2.0, 3.5]] and w.target_position.tolist() == [2.0, 2.0]
    assert not w.stale


ROBOT = "  cf1:\n    enabled: true\n    uri: radio://0/80/2M/E7E7E7E701\n    initial_position: [0.0, 0.0, 0.0]\n    type: cf21\n"


@pytest.mark.parametrize("text, field", [
    ("robots: [1, 2\n", "not valid YAML"),
    ("- just\n- a list\n", "expected a mapping at the top"),
    ("robot_types: {}\n", "robots: required field is missing"),
    ("robots: 3\n", "robots: expected a mapping"),
    ("robots:\n  cf1: radio://0/80\n", "robots.cf1: expected a mapping"),
    ("robots:\n  cf1:\n    initial_position: [0, 0, 0]\n", "robots.cf1.uri: required field is missing"),
    ("robots:\n  cf1:\n    uri: bluetooth://x\n    initial_position: [0, 0, 0]\n", "robots.cf1.uri: must start with"),
    ("robots:\n  cf1:\n    uri: radio://0/80\n    initial_position: [0, 0]\n", "robots.cf1.initial_position: expected 3 numbers"),
    ("robots:\n  cf1:\n    uri: radio://0/80\n    initial_position: [0, 'a', 0]\n", "robots.cf1.initial_position: expected 3 numbers"),
    ("robots:\n  cf1:\n    enabled: yes please\n    uri: radio://0/80\n    initial_position: [0, 0, 0]\n", "robots.cf1.enabled: expected true or false"),
    ("robots:\n" + ROBOT + "robot_types:\n  cf2x: {}\n", "robots.cf1.type: 'cf21' is not one of robot_types"),
    ("robots:\n  cf1:\n    enabled: false\n    uri: radio://0/80\n    initial_position: [0, 0, 0]\n", "robots: no robot is enabled"),
    ("robots:\n  cf1:\n    uri: radio://0/80\n    initial_position: [5, 0, 0]\n", "robots.cf1.initial_position: [5.0, 0.0, 0.0] is outside the arena"),
    ("robots:\n" + ROBOT + "  cf2:\n    uri: radio://0/80/2M/E7E7E7E701\n    initial_position: [1, 0, 0]\n", "robots.cf2.uri: 'radio://0/80/2M/E7E7E7E701' is also robots.cf1's"),
    ("robots:\n  target:\n    uri: radio://0/80\n    initial_position: [0, 0, 0]\n", "bodies: rigid body 'target' is named twice"),
])
def test_a_malformed_crazyswarm2_file_is_one_line_naming_the_file_and_field(tmp_path, text, field):
    f = tmp_path / "crazyflies.yaml"
    f.write_text(text)
    with pytest.raises(rb.ConfigError) as exc:
        rb.load(f)
    msg = str(exc.value)
    assert msg.startswith(f"{f}: ") and field in msg and "\n" not in msg, msg


@pytest.mark.parametrize("text, field", [
    ('crazyswarm2 = "missing.yaml"\n[arena]\nsize = [4, 4]\n[target]\nbody = "t"\n', "missing.yaml: cannot read"),
    ('crazyswarm2 = "c.yaml"\n[arena]\nsize = [4, 4]\norigin = [0]\n[target]\nbody = "t"\n', "arena.origin: expected a pair"),
    ('crazyswarm2 = "c.yaml"\n[arena]\nsize = [4, 4]\n[target]\nbody = "t"\n[[robots]]\nname = "a"\n', "robots: the robots come from the crazyswarm2 file"),
    ('crazyswarm2 = "c.yaml"\n[arena]\nsize = [4, 4]\n[target]\nbody = "t"\n', "c.yaml: robots.cf1.initial_position: [-1.0, 0.0, 0.0] is outside the arena"),
])
def test_a_malformed_hunt_file_is_one_line_too(tmp_path, text, field):
    (tmp_path / "c.yaml").write_text("robots:\n" + ROBOT.replace("[0.0, 0.0, 0.0]", "[-1.0, 0.0, 0.0]"))
    f = tmp_path / "hunt.toml"
    f.write_text(text)
    with pytest.raises(rb.ConfigError) as exc:
        rb.load(f)
    assert field in str(exc.value) and "\n" not in str(exc.value), str(exc.value)


def test_hunt_world_and_hunt_radio_take_the_crazyswarm2_file():
    p = subprocess.run(HUNT + ["world", "--source", "mocap", "--mocap-type", "mock", "--robots", YAML, "--check"],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert p.returncode == 0, p.stderr
    assert p.stdout.splitlines() == [f"{b}: at {xyz}, heading 0.0 deg" for b, xyz in (
        ("cf1", "(-1.500, -1.500, 1.000)"), ("cf2", "(1.500, -1.500, 1.000)"), ("cf3", "(0.000, 1.500, 1.000)"), ("target", "(0.000, 0.000, 1.000)"))]
    p = subprocess.run(HUNT + ["radio", "--robots", YAML, "--robot", "cf4"], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert p.returncode == 2 and "no robot named 'cf4'" in p.stderr  # disabled in the file
    p = subprocess.run(HUNT + ["radio", "--robots", YAML, "--robot", "cf1"], capture_output=True, text=True, cwd=ROOT, timeout=60)
    if p.returncode == 0:
        pytest.skip("a Crazyflie answered: this machine has a radio")
    assert p.returncode == 1 and "no robot could be reached" in p.stderr and "Traceback" not in p.stderr
    bad = ROOT / "examples" / "crazyswarm2" / "crazyflies.yaml"
    p = subprocess.run(HUNT + ["radio", "--robots", str(bad) + ".missing"], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "cannot read" in p.stderr
