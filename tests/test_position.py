"""The x-y PD loop (SPEC §8): signs, heading frame, units, tilt limit."""

import dataclasses
import math

import pytest

from autopilot.control.position import attitude_demand


def test_signs_in_ned_frd(paper_params):
    pos = paper_params.controller.position
    g = paper_params.vehicle.g
    phi, theta = attitude_demand(1.0, 0.0, 0.0, 0.0, 0.0, pos, g)
    assert theta == pytest.approx(-math.radians(1.0)) and phi == 0.0   # nose down to go north
    phi, theta = attitude_demand(0.0, 1.0, 0.0, 0.0, 0.0, pos, g)
    assert phi == pytest.approx(math.radians(1.0)) and theta == 0.0    # right wing down to go east
    phi, theta = attitude_demand(0.0, 0.0, 0.1, 0.0, 0.0, pos, g)
    assert theta == pytest.approx(math.radians(0.7))                   # damping: kd = 7


def test_heading_frame(paper_params):
    pos = paper_params.controller.position
    # facing east, a target to the east is straight ahead
    phi, theta = attitude_demand(0.0, 2.0, 0.0, 0.0, math.pi / 2, pos, 9.8)
    assert theta == pytest.approx(-math.radians(2.0)) and phi == pytest.approx(0.0, abs=1e-12)


def test_acceleration_reading_and_tilt_limit(paper_params):
    pos = dataclasses.replace(paper_params.controller.position, output_unit="accel")
    phi, theta = attitude_demand(0.98, 0.0, 0.0, 0.0, 0.0, pos, 9.8)
    assert theta == pytest.approx(-0.1)
    phi, theta = attitude_demand(1e3, 1e3, 0.0, 0.0, 0.0, paper_params.controller.position, 9.8)
    assert math.hypot(phi, theta) == pytest.approx(math.radians(pos.tilt_limit_deg))
