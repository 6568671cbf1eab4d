"""Navigation (autopilot.navigator): the segment profile, and whole flights of each mode
in process on the realistic plant (ground, motor lag, rotor-speed noise), no network."""

import math
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from autopilot.control.core import FlightCore
from autopilot.flight_phases import IN_AIR, ON_GROUND, Segment, leg_speed
from autopilot.mission import MissionItem
from autopilot.navigator import Navigator, OffboardSetpoint, nav_params_from
from autopilot.parameters import ParameterTable
from octo_common import hil, modes
from octo_common.params import load_params
from octo_common.sitl_config import load_sitl
from sim_bridge.plant import OctorotorPlant

#: the navigation parameters at their defaults (params/mavlink_parameters.yaml)
DEFAULT_NAV = nav_params_from(ParameterTable(load_params(), load_sitl()))
M_FRAME_REL = 6          # MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
WAYPOINT, TAKEOFF, LAND, RTL, LOITER_TIME, CHANGE_SPEED = 16, 22, 21, 20, 19, 178


# ------------------------------------------------------------------ segments
def test_segment_trapezoid_reaches_the_end_at_rest_with_the_speed_and_accel_limits():
    seg = Segment((0, 0, 0), (10, 0, 0), t0=1.0, v_max=2.0, accel=1.0)
    # 2 s to reach 2 m/s (2 m), 3 s at 2 m/s (6 m), 2 s braking (2 m)
    assert seg.duration == pytest.approx(7.0)
    pos, vel, acc, over = seg.at(1.0 + 1.0)
    assert_allclose(pos, (0.5, 0, 0)); assert_allclose(vel, (1.0, 0, 0))
    assert_allclose(acc, (1.0, 0, 0)); assert not over
    pos, vel, acc, over = seg.at(1.0 + 4.0)
    assert_allclose(pos, (6.0, 0, 0)); assert_allclose(vel, (2.0, 0, 0)); assert_allclose(acc, 0)
    pos, vel, acc, over = seg.at(1.0 + 6.0)
    assert_allclose(pos, (9.5, 0, 0)); assert_allclose(vel, (1.0, 0, 0))
    assert_allclose(acc, (-1.0, 0, 0))
    pos, vel, acc, over = seg.at(100.0)
    assert_allclose(pos, (10, 0, 0)); assert_allclose(vel, 0); assert over


def test_short_segment_is_a_triangle_and_a_zero_segment_is_over_at_once():
    seg = Segment((0, 0, 0), (0, 2, 0), t0=0.0, v_max=5.0, accel=1.0)
    assert seg.duration == pytest.approx(2 * math.sqrt(2.0))
    _, vel, _, _ = seg.at(math.sqrt(2.0))
    assert_allclose(vel, (0, math.sqrt(2.0), 0))
    still = Segment((1, 2, 3), (1, 2, 3), t0=0.0, v_max=5.0, accel=1.0)
    pos, vel, _, over = still.at(0.0)
    assert over and pos == (1, 2, 3) and vel == (0, 0, 0)


def test_braking_from_speed_stops_at_the_stopping_distance():
    seg = Segment((0, 0, 0), (4, 0, 0), t0=0.0, v_max=4.0, accel=2.0, v0=4.0)
    assert seg.duration == pytest.approx(2.0)
    _, vel, acc, _ = seg.at(0.0 + 1e-9)
    assert vel[0] == pytest.approx(4.0) and acc[0] == pytest.approx(-2.0)


def test_leg_speed_respects_the_horizontal_and_vertical_limits():
    p = replace(DEFAULT_NAV, cruise_speed=5.0, climb_speed=3.0, descent_speed=1.0)
    assert leg_speed((1, 0, 0), p) == pytest.approx(5.0)
    assert leg_speed((0, 0, -1), p) == pytest.approx(3.0)
    assert leg_speed((0, 0, 1), p) == pytest.approx(1.0)
    diag = (math.sqrt(0.5), 0, math.sqrt(0.5))          # 45 deg down: descent binds
    assert leg_speed(diag, p) == pytest.approx(math.sqrt(2.0))


# ---------------------------------------------------------------- flights
class Flight:
    """The core, the navigator and the plant in one loop, as the flight controller runs
    them: motors stopped while the navigator returns no demand, the core engaged
    bumplessly when it starts flying again."""

    def __init__(self, profile="realistic", params=None, start_on_ground=True, **nav):
        self.params = load_params(profile=profile)
        sitl = load_sitl()
        self.origin = hil.Home(sitl.home_lat_deg, sitl.home_lon_deg, sitl.home_alt_m)
        self.period = self.params.controller.period_s
        self.plant = OctorotorPlant(self.params.plant_vehicle, self.params.plant, seed=3,
                                    initial_rotor_speed=0.0 if start_on_ground else None)
        self.core = FlightCore(self.params.vehicle, self.params.controller)
        self.nav = Navigator(replace(DEFAULT_NAV, **nav), self.origin)
        self.t = 0.0
        self.armed = False
        self.idle = True
        self.events = []
        self.rows = []

    @property
    def x(self):
        return self.plant.state

    def arm(self):
        self.nav.arm(self.t, self.x, rotors_stopped=max(self.plant.omega) < 1.0)
        self.armed = True

    def run(self, seconds, until=None):
        end = self.t + seconds
        while self.t < end - 1e-9:
            x = self.x
            ref = None
            if self.armed:
                ref, events = self.nav.step(self.t, x)
                for e in events:
                    self.events.append((self.t, e))
                    if e.kind == "disarm":
                        self.nav.disarm()
                        self.armed = False
            if ref is None or not self.armed:
                cmd = (0.0,) * 8
                self.idle = True
            else:
                if self.idle:
                    self.core.engage(x, previous_command=self.plant.omega)
                    self.idle = False
                cmd = self.core.step(x, self.plant.measured_rotor_speeds(), ref,
                                     self.period).omega_cmd
            self.rows.append((self.t, *x[:3], *(ref and (ref.x, ref.y, ref.z) or (np.nan,) * 3),
                              math.degrees(math.hypot(x[3], x[4]))))
            self.plant.advance(cmd, self.period)
            self.t += self.period
            if until is not None and until(self):
                return True
        return False

    def kinds(self, kind):
        return [(t, e) for t, e in self.events if e.kind == kind]

    def item(self, seq, north, east, alt, command=WAYPOINT, p1=0.0, p2=0.0, p4=math.nan):
        if north is None:
            lat = lon = 0
        else:
            lat_deg, lon_deg, _ = hil.ned_to_global(self.origin, north, east, 0.0)
            lat, lon = int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7))
        return MissionItem(seq, M_FRAME_REL, command, 1, p1, p2, 0.0, p4, lat, lon, alt)


def test_armed_on_the_ground_the_motors_stay_stopped_and_it_disarms_without_takeoff():
    f = Flight(disarm_preflight_s=3.0)
    f.arm()
    assert f.nav.landed_state == ON_GROUND
    f.run(2.0)
    assert max(f.plant.omega) == 0.0 and f.armed
    f.run(1.5)
    assert not f.armed and f.kinds("disarm")[0][1].text == "no takeoff"


def test_takeoff_climbs_to_the_altitude_and_switches_to_hold():
    f = Flight(takeoff_alt=3.0)
    f.arm()
    assert f.nav.takeoff(f.t, f.x) is None
    f.run(8.0)
    assert f.nav.mode == modes.LOITER
    assert f.nav.landed_state == IN_AIR
    assert f.x[2] == pytest.approx(-3.0, abs=0.05)
    assert math.hypot(f.x[0], f.x[1]) < 0.1
    assert [e.value for _, e in f.kinds("mode")] == [modes.TAKEOFF, modes.LOITER]
    t0 = f.t
    f.run(5.0)                       # and holds
    rows = np.array([r for r in f.rows if r[0] >= t0])
    assert np.abs(rows[:, 3] + 3.0).max() < 0.05


def test_takeoff_is_refused_disarmed_or_too_low():
    f = Flight()
    assert f.nav.takeoff(f.t, f.x) == "not armed"
    f.arm()
    assert "above home" in f.nav.takeoff(f.t, f.x, z=-0.2)


def test_a_four_waypoint_mission_reaches_every_item_in_order_then_lands_and_disarms():
    f = Flight(cruise_speed=3.0)
    f.arm()
    items = (f.item(0, None, None, 3.0, TAKEOFF),
             f.item(1, 8.0, 0.0, 3.0, p2=0.5),
             f.item(2, 8.0, 8.0, 4.0, p1=1.0),
             f.item(3, 0.0, 8.0, 4.0, CHANGE_SPEED, p2=1.5),
             f.item(4, 0.0, 8.0, 3.0),
             f.item(5, None, None, 0.0, LAND))
    f.nav.set_mission(items, f.t, f.x)
    assert f.nav.start_mission(f.t, f.x) is None
    landed = f.run(80.0, until=lambda fl: not fl.armed)
    assert landed, f.events
    assert [e.value for _, e in f.kinds("reached")] == [0, 1, 2, 3, 4, 5]
    assert [e.value for _, e in f.kinds("current")] == [0, 1, 2, 3, 4, 5]
    assert f.kinds("landed") and f.kinds("disarm")[0][1].text == "landed"
    assert_allclose(f.x[:3], (0.0, 8.0, 0.0), atol=0.3)
    reached = {e.value: t for t, e in f.kinds("reached")}
    assert reached[3] == pytest.approx(reached[2] + 1.0, abs=0.01)    # hold time of item 2
    rows = np.array(f.rows)
    assert rows[:, 7].max() < 30.0                 # within the tilt limit all the way


def test_mission_started_on_the_ground_without_takeoff_item_takes_off_first():
    f = Flight(takeoff_alt=2.0)
    f.arm()
    f.nav.set_mission((f.item(0, 3.0, 0.0, 2.0),), f.t, f.x)
    f.nav.start_mission(f.t, f.x)
    f.run(20.0, until=lambda fl: fl.kinds("mission_complete"))
    assert f.kinds("mission_complete")
    assert f.nav.mode == modes.LOITER and f.nav.landed_state == IN_AIR
    f.run(5.0)                                       # holds where the mission ended
    assert_allclose(f.x[:3], (3.0, 0.0, -2.0), atol=0.2)


def test_rtl_climbs_to_the_return_altitude_flies_home_and_lands():
    f = Flight(rtl_alt=5.0, takeoff_alt=2.0)
    f.arm()
    f.nav.takeoff(f.t, f.x)
    f.run(5.0)
    f.nav.reposition(f.t, f.x, (6.0, -4.0, None))
    f.run(8.0)
    assert_allclose(f.x[:2], (6.0, -4.0), atol=0.2)
    assert f.nav.set_mode(modes.RTL, f.t, f.x) is None
    f.run(40.0, until=lambda fl: not fl.armed)
    rows = np.array(f.rows)
    assert rows[:, 3].min() < -4.8                   # went up to about 5 m
    assert not f.armed
    assert_allclose(f.x[:3], (0.0, 0.0, 0.0), atol=0.3)


def test_altctl_holds_altitude_and_damps_horizontal_motion():
    f = Flight(takeoff_alt=2.0)
    f.arm()
    f.nav.takeoff(f.t, f.x)
    f.run(5.0)
    f.nav.reposition(f.t, f.x, (20.0, 0.0, None))
    f.run(3.0)                                       # moving north
    assert f.x[6] > 1.0
    f.nav.set_mode(modes.ALTCTL, f.t, f.x)
    f.run(6.0)
    assert abs(f.x[6]) < 0.1 and abs(f.x[7]) < 0.1
    assert f.x[2] == pytest.approx(-2.0, abs=0.1)


def test_offboard_needs_a_stream_follows_velocity_and_fails_safe_when_it_stops():
    f = Flight(takeoff_alt=2.0, offboard_loss_s=0.5, offboard_loss_action=4)
    f.arm()
    f.nav.takeoff(f.t, f.x)
    f.run(5.0)
    assert f.nav.set_mode(modes.OFFBOARD, f.t, f.x) == "no offboard setpoint stream"
    for _ in range(40):                              # 1 m/s east for 4 s, streamed at 10 Hz
        f.nav.set_offboard(OffboardSetpoint(f.t, velocity=(0.0, 1.0, 0.0)))
        if f.nav.mode != modes.OFFBOARD:
            assert f.nav.set_mode(modes.OFFBOARD, f.t, f.x) is None
        f.run(0.1)
    assert f.x[7] == pytest.approx(1.0, abs=0.15)
    assert f.x[1] > 3.0
    f.run(1.0)                                       # the stream stops: land
    assert f.nav.mode == modes.LAND
    assert any("offboard setpoints lost" in e.text for _, e in f.events)
    f.run(15.0, until=lambda fl: not fl.armed)
    assert not f.armed and f.x[2] == pytest.approx(0.0, abs=0.05)


def test_offboard_position_setpoints_are_followed():
    f = Flight(takeoff_alt=2.0)
    f.arm()
    f.nav.takeoff(f.t, f.x)
    f.run(5.0)
    target = (2.0, 1.0, -3.0)
    # a step: the paper's PD (kp 1 deg/m, kd 7 deg/(m/s)) closes it with a slow pole of
    # about 0.17 rad/s, so it takes a while
    for _ in range(300):
        f.nav.set_offboard(OffboardSetpoint(f.t, position=target, yaw=0.5))
        if f.nav.mode != modes.OFFBOARD:
            f.nav.set_mode(modes.OFFBOARD, f.t, f.x)
        f.run(0.1)
    assert_allclose(f.x[:3], target, atol=0.1)
    assert f.x[5] == pytest.approx(0.5, abs=0.02)


def test_new_mission_while_flying_one_holds_and_a_set_current_jumps():
    f = Flight(takeoff_alt=2.0)
    f.arm()
    f.nav.set_mission((f.item(0, 5.0, 0.0, 2.0), f.item(1, 5.0, 5.0, 2.0)), f.t, f.x)
    f.nav.start_mission(f.t, f.x)
    f.run(4.0)
    f.nav.set_mission((f.item(0, 0.0, 0.0, 2.0),), f.t, f.x)
    assert f.nav.mode == modes.LOITER
    f.nav.set_mission((f.item(0, 5.0, 0.0, 2.0), f.item(1, 0.0, 5.0, 2.0)), f.t, f.x)
    f.nav.set_mode(modes.MISSION, f.t, f.x)
    assert f.nav.set_mission_current(1, f.t, f.x)
    f.run(20.0, until=lambda fl: fl.kinds("mission_complete"))
    assert [e.value for _, e in f.kinds("reached")] == [1]
    f.run(5.0)
    assert_allclose(f.x[:3], (0.0, 5.0, -2.0), atol=0.2)


def test_mission_mode_without_a_mission_is_refused():
    f = Flight()
    assert f.nav.set_mode(modes.MISSION, f.t, f.x) == "no mission uploaded"
    assert f.nav.start_mission(f.t, f.x) == "no mission uploaded"


def test_armed_in_the_air_it_holds_where_it_is():
    f = Flight(profile="paper", start_on_ground=False)
    f.arm()
    assert f.nav.landed_state == IN_AIR
    f.run(3.0)
    assert np.abs(np.array(f.x[:3])).max() < 0.02


def test_a_rotor_restored_after_a_total_failure_is_seen_again_and_used():
    """A rotor judged failed gets no share of the allocation; it is still spun at the FDI's
    probe speed, so that its coming back shows in its measured speed."""
    f = Flight(profile="paper", start_on_ground=False)
    f.arm()
    f.run(1.0)
    f.plant.set_effectiveness(3, 0.0)
    f.run(1.0)
    w = f.core.fdi.w
    assert w[2] <= 0.05 and min(w[:2] + w[3:]) > 0.95
    probe = f.params.controller.fdi.probe_speed_rad_s
    assert f.core.step(f.x, None, f.nav.step(f.t, f.x)[0], f.period).omega_cmd[2] == \
        pytest.approx(probe)
    f.plant.restore(3)
    f.run(0.5)
    assert f.core.fdi.w[2] > 0.95
    assert np.abs(np.array(f.x[:3])).max() < 0.05


def test_all_rotors_stopped_for_a_moment_then_back_is_flown_through():
    """The ESCs stop every motor (as after 0.1 s without commands): the FDI reads eight
    failed rotors, and when the motors run again the probe lets it see them come back."""
    f = Flight(profile="paper", start_on_ground=False)
    f.arm()
    f.run(1.0)
    for rotor in range(1, 9):
        f.plant.set_effectiveness(rotor, 0.0)
    f.run(0.15)
    assert max(f.core.fdi.w) <= 0.05
    for rotor in range(1, 9):
        f.plant.restore(rotor)
    f.run(3.0)
    assert min(f.core.fdi.w) > 0.95
    assert f.nav.landed_state == IN_AIR and abs(f.x[2]) < 1.0
