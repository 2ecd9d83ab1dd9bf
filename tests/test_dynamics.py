import math

import numpy as np
from scipy.integrate import solve_ivp

from agent import dynamics
from agent.messages import Setpoint
from world.wire import MessageError
import pytest


def test_zero_order_hold_matches_integration():
    a, b = dynamics.continuous_model()
    x0 = np.array([1.0, -2.0, 0.5, 0.3, -0.2, 0.1])
    u = np.array([0.7, -1.1])
    sol = solve_ivp(lambda t, x: a @ x + b @ u, (0, 0.1), x0, rtol=1e-11, atol=1e-12)
    assert np.allclose(dynamics.step(x0, u), sol.y[:, -1], atol=1e-9)


def test_model_is_eq_3():
    a, b = dynamics.continuous_model()
    assert a[4, 4] == a[5, 5] == -5.5759 and b[4, 0] == b[5, 1] == 5.5759
    assert a[0, 2] == a[1, 3] == a[2, 4] == a[3, 5] == 1


@pytest.mark.parametrize("yaw", [0.0, 30.0, -120.0])
def test_setpoint_conversion_round_trips(yaw):
    u = np.array([0.8, -1.3])
    roll, pitch, clamped = dynamics.acceleration_to_setpoint(u, yaw)
    assert not clamped
    assert np.allclose(dynamics.setpoint_to_acceleration(roll, pitch, yaw), u)


def test_setpoint_follows_eq_1_and_clamps():
    roll, pitch, _ = dynamics.acceleration_to_setpoint(np.array([dynamics.G * 0.1, 0.0]))
    assert math.isclose(pitch, math.degrees(0.1)) and roll == 0.0
    roll, pitch, _ = dynamics.acceleration_to_setpoint(np.array([0.0, dynamics.G * 0.1]))
    assert math.isclose(roll, -math.degrees(0.1))
    roll, pitch, clamped = dynamics.acceleration_to_setpoint(np.array([50.0, -50.0]))
    assert clamped and math.hypot(roll, pitch) == pytest.approx(dynamics.MAX_TILT_DEG) and roll == pytest.approx(pitch)


@pytest.mark.parametrize("yaw", [0.0, 30.0, -75.0])
def test_the_combined_tilt_is_clamped_to_the_limit_direction_kept(yaw):
    # each axis within 15 deg but the drone tilted 17 deg: the braking of a drone estimated at 2.4 m/s
    a_max = dynamics.max_acceleration()
    u = np.array([-2.4, 0.9]) * 1.4
    roll, pitch, clamped = dynamics.acceleration_to_setpoint(u, yaw)
    assert clamped and math.hypot(roll, pitch) == pytest.approx(dynamics.MAX_TILT_DEG, abs=1e-9)
    sent = dynamics.setpoint_to_acceleration(roll, pitch, yaw)
    assert np.allclose(sent, u * a_max / np.hypot(*u))
    edge = a_max * np.array([math.cos(0.7), math.sin(0.7)])  # the limit itself passes unclamped, to the bit
    roll, pitch, clamped = dynamics.acceleration_to_setpoint(edge)
    assert not clamped and (pitch, roll) == (math.degrees(edge[0] / dynamics.G), -math.degrees(edge[1] / dynamics.G))


def test_setpoint_message_round_trip_and_garbage():
    sp = Setpoint(3, 17, 1.5, -2.0, 0.0, 1.0, "plan")
    assert Setpoint.unpack(sp.pack()) == sp
    for bad in (b"\x00\xff garbage", b"\x93\x01\x02\x03", Setpoint(1, 1, float("nan"), 0, 0, 1).pack()):
        with pytest.raises(MessageError):
            Setpoint.unpack(bad)
