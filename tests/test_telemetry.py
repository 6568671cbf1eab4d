"""The GCS telemetry builders: units, scalings, saturations and health bits of common.xml,
no NaN in an integer field whatever the snapshot holds, TIMESYNC and the stream rates."""

from __future__ import annotations

import dataclasses
import math

import pytest
from numpy.testing import assert_allclose
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import telemetry as tel
from autopilot.battery import BatteryPack, BatteryState
from autopilot.control.effectiveness import hover_speed
from autopilot.parameters import ParameterTable
from octo_common.hil import EARTH_RADIUS_M, RPM_PER_RAD_S, Home, euler_to_quaternion
from octo_common.sitl_config import load_sitl

SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_GPS
           | mavlink.MAV_SYS_STATUS_AHRS)
PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK
BATTERY = mavlink.MAV_SYS_STATUS_SENSOR_BATTERY

INT_RANGES = {"uint8_t": (0, 2 ** 8 - 1), "int8_t": (-2 ** 7, 2 ** 7 - 1),
              "uint16_t": (0, 2 ** 16 - 1), "int16_t": (-2 ** 15, 2 ** 15 - 1),
              "uint32_t": (0, 2 ** 32 - 1), "int32_t": (-2 ** 31, 2 ** 31 - 1),
              "uint64_t": (0, 2 ** 64 - 1), "int64_t": (-2 ** 63, 2 ** 63 - 1)}


@pytest.fixture(scope="module")
def home() -> Home:
    sitl = load_sitl()
    return Home(sitl.home_lat_deg, sitl.home_lon_deg, sitl.home_alt_m)


@pytest.fixture(scope="module")
def w_hover(paper_params) -> float:
    return hover_speed(paper_params.vehicle)


@pytest.fixture(scope="module")
def battery(paper_params, w_hover) -> BatteryState:
    table = ParameterTable(paper_params)
    pack = BatteryPack.for_vehicle(paper_params.vehicle, table.get("SIM_BAT_DRAIN"), 0.0)
    return pack.update([w_hover] * 8, 0.25 * table.get("SIM_BAT_DRAIN"))


@pytest.fixture
def snap(home, w_hover, battery, paper_params) -> tel.VehicleSnapshot:
    return tel.VehicleSnapshot(
        time_boot_ms=123_456, time_usec=120_000_000,
        state=(10.0, -5.0, -20.0, 0.1, -0.05, 1.0, 2.0, -1.0, -0.5, 0.01, -0.02, 0.03),
        omega_cmd=(w_hover,) * 8, omega_max=paper_params.vehicle.omega_max, home=home,
        home_ned=(0.0, 0.0, 0.0), omega_measured=(w_hover,) * 8, armed=True,
        custom_mode=(4 << 16) | (4 << 24), system_status=mavlink.MAV_STATE_ACTIVE,
        landed_state=mavlink.MAV_LANDED_STATE_IN_AIR, link_ok=True, battery=battery,
        battery_charge_state=mavlink.MAV_BATTERY_CHARGE_STATE_OK, throttle=0.42,
        prearm_ok=True, home_yaw=0.5, takeoff_height_m=2.5, load=0.25)


def with_(s, **changes):
    return dataclasses.replace(s, **changes)


def roundtrip(msg):
    """Pack as the vehicle would and decode as a ground station would."""
    buf = msg.pack(mavlink.MAVLink(None, 1, 1))
    return mavlink.MAVLink(None, 255, 190).decode(bytearray(buf))


def assert_integer_fields_sane(msg):
    for name, ftype in zip(msg.fieldnames, msg.fieldtypes):
        if ftype not in INT_RANGES:
            continue
        value = getattr(msg, name)
        lo, hi = INT_RANGES[ftype]
        for v in (value if isinstance(value, (list, tuple)) else [value]):
            assert isinstance(v, int) and not isinstance(v, bool), (msg.get_type(), name, v)
            assert lo <= v <= hi, (msg.get_type(), name, v)


# ------------------------------------------------------------ every message

#: Sent only when the vehicle flies on the EKF (their builders give None on the truth).
EKF_ONLY = ("ESTIMATOR_STATUS", "HIGHRES_IMU")


def ekf_snapshot(snap, bad=None):
    """``snap`` as a vehicle flying on the EKF sees itself: a converged estimator and
    every sensor delivering (``bad``: that value in every number of the estimator's
    status and of the samples)."""
    from autopilot.estimation.status import ESTIMATOR_ATTITUDE, EstimatorStatus
    from autopilot.estimator import SensorReport
    from octo_common.sensor_samples import BaroSample, GpsSample, ImuSample, MagSample

    def v(x):
        return x if bad is None else bad
    t = 120_000_000
    status = EstimatorStatus(
        time_usec=v(t), aligned=True, gps_aiding=True, converged=True, not_converged=(),
        flags=v(ESTIMATOR_ATTITUDE | 0x3E), ahrs_healthy=True, vel_ratio=v(0.1),
        pos_horiz_ratio=v(0.2), pos_vert_ratio=v(0.3), mag_ratio=v(0.4), baro_ratio=v(0.3),
        horizontal_position_ok=True, pos_horiz_accuracy=v(0.4), pos_vert_accuracy=v(0.6),
        vel_accuracy=v(0.1), tilt_std_deg=v(0.2), yaw_std_deg=v(0.5), gyro_bias=(0.0,) * 3,
        accel_bias=(0.0,) * 3, baro_offset_m=v(0.1), counters={})
    report = SensorReport(
        imu=ImuSample(v(t), v(0.1), v(-0.2), v(-9.8), v(0.01), v(0.02), v(-0.03)),
        mag=MagSample(v(t), v(0.2), v(0.01), v(0.43)),
        baro=BaroSample(v(t), v(955.0), v(488.0), v(12.0)),
        gps=GpsSample(v(t - 5000), v(3), v(473977420), v(85455940), v(488000), v(90),
                      v(178), v(223), v(200), v(-100), v(50), v(33300), v(10)),
        gyro_ok=True, accel_ok=True, mag_ok=True, baro_ok=True, gps_ok=True, gps_fresh=True,
        ahrs_ok=True)
    return dataclasses.replace(snap, estimator=status, sensors=report)


@pytest.mark.parametrize("name", list(tel.BUILDERS))
def test_every_message_packs_and_decodes(snap, name):
    if name in EKF_ONLY:
        assert tel.BUILDERS[name](snap) is None       # not on the truth
        snap = ekf_snapshot(snap)
    msg = tel.BUILDERS[name](snap)
    assert msg.get_type() == name
    assert_integer_fields_sane(msg)
    back = roundtrip(msg)
    assert back.get_type() == name
    for field, ftype in zip(msg.fieldnames, msg.fieldtypes):
        if ftype in INT_RANGES:
            assert getattr(back, field) == getattr(msg, field), field


NASTY = [math.nan, math.inf, -math.inf, 1e300, -1e300, 1e39, None, "x"]


@pytest.mark.parametrize("bad", NASTY, ids=repr)
@pytest.mark.parametrize("name", list(tel.BUILDERS))
def test_non_finite_snapshots_never_raise_nor_put_nan_in_integers(snap, home, battery, name, bad):
    nasty_battery = dataclasses.replace(
        battery, remaining=bad, voltage_v=bad, current_a=bad, consumed_mah=bad,
        consumed_energy_j=bad, time_remaining_s=bad, cell_voltages_v=(bad,) * 14,
        power_w=bad)
    s = with_(snap, time_boot_ms=bad, time_usec=bad, state=(bad,) * 12, omega_cmd=(bad,) * 8,
              omega_max=bad, omega_measured=(bad,) * 8, home_ned=(bad,) * 3, throttle=bad,
              home_yaw=bad, takeoff_height_m=bad, load=bad, custom_mode=bad,
              system_status=bad, landed_state=bad, battery_charge_state=bad,
              battery=nasty_battery)
    if name in EKF_ONLY:
        s = ekf_snapshot(s, bad)
    msg = tel.BUILDERS[name](s)
    assert_integer_fields_sane(msg)
    roundtrip(msg)


def test_snapshot_sequences_are_checked_and_stored_as_floats(snap, home):
    assert snap.state == tuple(float(v) for v in snap.state)
    with pytest.raises(ValueError):
        with_(snap, state=(0.0,) * 11)
    with pytest.raises(ValueError):
        with_(snap, omega_cmd=(0.0,) * 4)
    with pytest.raises(ValueError):
        with_(snap, omega_measured=5.0)
    with pytest.raises(TypeError):
        with_(snap, home=None)
    with pytest.raises(dataclasses.FrozenInstanceError):
        snap.armed = False


def test_timestamps_wrap_and_saturate_as_their_fields(snap):
    s = with_(snap, time_boot_ms=2 ** 32 + 7, time_usec=2 ** 32 + 9)
    assert tel.attitude(s).time_boot_ms == 7
    assert tel.servo_output_raw(s).time_usec == 9                  # uint32 in this message
    assert tel.actuator_output_status(s).time_usec == 2 ** 32 + 9  # uint64 in this one


# ------------------------------------------------------------------ status

def test_sys_status_with_a_healthy_link(snap, battery):
    msg = tel.sys_status(snap)
    present = SENSORS | PREARM | BATTERY
    assert msg.onboard_control_sensors_present == present
    assert msg.onboard_control_sensors_enabled == present
    assert msg.onboard_control_sensors_health == present
    assert not present & mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE   # no barometer
    assert not present & mavlink.MAV_SYS_STATUS_EXTENSION_USED
    assert (msg.onboard_control_sensors_present_extended,
            msg.onboard_control_sensors_enabled_extended,
            msg.onboard_control_sensors_health_extended) == (0, 0, 0)
    assert msg.voltage_battery == round(battery.voltage_v * 1000)         # mV
    assert msg.current_battery == round(battery.current_a * 100)          # cA
    assert msg.battery_remaining == 75
    assert msg.load == 250                                                # d%


def test_health_drops_with_the_link_and_for_non_finite_values(snap):
    lost = tel.sys_status(with_(snap, link_ok=False))
    assert lost.onboard_control_sensors_present & SENSORS == SENSORS      # still there ...
    assert lost.onboard_control_sensors_health & SENSORS == 0             # ... not healthy
    assert lost.onboard_control_sensors_health & PREARM                   # unrelated bits stay
    state = list(snap.state)
    state[9] = math.nan                                                   # a rate
    health = tel.sys_status(with_(snap, state=tuple(state))).onboard_control_sensors_health
    assert not health & mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    assert not health & mavlink.MAV_SYS_STATUS_AHRS
    assert health & mavlink.MAV_SYS_STATUS_SENSOR_GPS
    state = list(snap.state)
    state[5] = math.inf                                                   # the heading
    health = tel.sys_status(with_(snap, state=tuple(state))).onboard_control_sensors_health
    assert not health & mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    assert health & mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO


def test_prearm_check_health(snap):
    def health(**kw):
        return tel.sys_status(with_(snap, **kw)).onboard_control_sensors_health & PREARM
    assert health(prearm_ok=True, armed=False)
    assert not health(prearm_ok=False, armed=False)
    assert health(prearm_ok=False, armed=True)           # "always healthy when armed"


def test_battery_health_and_absence(snap):
    critical = tel.sys_status(with_(snap,
                                    battery_charge_state=mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL))
    assert critical.onboard_control_sensors_present & BATTERY
    assert not critical.onboard_control_sensors_health & BATTERY
    low = tel.sys_status(with_(snap, battery_charge_state=mavlink.MAV_BATTERY_CHARGE_STATE_LOW))
    assert low.onboard_control_sensors_health & BATTERY
    none = tel.sys_status(with_(snap, battery=None))
    assert not none.onboard_control_sensors_present & BATTERY
    assert (none.voltage_battery, none.current_battery, none.battery_remaining) == (65535, -1, -1)


def test_heartbeat(snap):
    msg = tel.heartbeat(snap)
    assert (msg.type, msg.autopilot) == (mavlink.MAV_TYPE_OCTOROTOR, mavlink.MAV_AUTOPILOT_PX4)
    assert msg.base_mode == (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                             | mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert msg.custom_mode == snap.custom_mode and msg.system_status == mavlink.MAV_STATE_ACTIVE
    disarmed = tel.heartbeat(with_(snap, armed=False))
    assert not disarmed.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def test_extended_sys_state(snap):
    msg = tel.extended_sys_state(snap)
    assert msg.vtol_state == mavlink.MAV_VTOL_STATE_UNDEFINED        # not a VTOL (common.xml)
    assert msg.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
    assert tel.extended_sys_state(with_(snap, landed_state=99)).landed_state == \
        mavlink.MAV_LANDED_STATE_UNDEFINED


# ---------------------------------------------------------------- attitude

def test_attitude_wraps_yaw_into_plus_minus_pi(snap):
    state = list(snap.state)
    state[5] = 2 * math.pi + 0.25
    msg = tel.attitude(with_(snap, state=tuple(state)))
    assert_allclose([msg.roll, msg.pitch, msg.yaw], [0.1, -0.05, 0.25], atol=1e-12)
    assert_allclose([msg.rollspeed, msg.pitchspeed, msg.yawspeed], [0.01, -0.02, 0.03])
    assert msg.time_boot_ms == 123_456


def test_attitude_quaternion(snap):
    msg = tel.attitude_quaternion(snap)
    assert_allclose([msg.q1, msg.q2, msg.q3, msg.q4], euler_to_quaternion(0.1, -0.05, 1.0))
    assert list(msg.repr_offset_q) == [1.0, 0.0, 0.0, 0.0]


def test_local_position_ned(snap):
    msg = tel.local_position_ned(snap)
    assert [msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz] == [10.0, -5.0, -20.0, 2.0, -1.0, -0.5]


def test_no_local_position_while_the_estimator_holds_none(snap):
    """As PX4's stream (sent only while ``xy_valid && v_xy_valid``): on the EKF,
    LOCAL_POSITION_NED is sent only while the horizontal position is held (MAVSDK reads
    any LOCAL_POSITION_NED as ``is_local_position_ok``), not before convergence nor after
    a GPS loss; on the truth, always."""
    ekf = ekf_snapshot(snap)
    assert tel.local_position_ned(ekf).x == 10.0
    lost = dataclasses.replace(ekf, sensors=dataclasses.replace(ekf.sensors, gps_ok=False))
    assert tel.local_position_ned(lost) is None
    assert tel.local_position_ned(snap) is not None


# ---------------------------------------------------------------- position

def expected_lat_lon(home: Home, north: float, east: float) -> tuple[int, int]:
    lat = home.lat_deg + math.degrees(north / EARTH_RADIUS_M)
    east_radius = EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg))
    lon = home.lon_deg + math.degrees(east / east_radius)
    return round(lat * 1e7), round(lon * 1e7)


def test_global_position_int_of_a_known_offset(snap, home):
    s = with_(snap, home_ned=(3.0, 4.0, -1.5))
    msg = tel.global_position_int(s)
    lat, lon = expected_lat_lon(home, 10.0, -5.0)
    assert (msg.lat, msg.lon) == (lat, lon)
    # 10 m north is 898 degE7 (1.11 cm each), 5 m west 664 at 47.4 deg N (0.75 cm each)
    assert msg.lat - round(home.lat_deg * 1e7) == 898
    assert msg.lon - round(home.lon_deg * 1e7) == -664
    assert msg.alt == round((home.alt_m + 20.0) * 1000)                 # mm AMSL
    assert msg.relative_alt == 18_500                                   # above home, not origin
    assert (msg.vx, msg.vy, msg.vz) == (200, -100, -50)                 # cm/s
    assert msg.hdg == round(math.degrees(1.0) * 100)


@pytest.mark.parametrize("yaw, hdg", [(0.0, 0), (-1e-4, 35999), (math.pi, 18000),
                                      (-math.pi / 2, 27000), (2 * math.pi - 1e-9, 0),
                                      (5 * math.pi, 18000), (math.nan, 65535)])
def test_heading_is_centidegrees_0_to_35999(snap, yaw, hdg):
    state = list(snap.state)
    state[5] = yaw
    assert tel.global_position_int(with_(snap, state=tuple(state))).hdg == hdg


def test_velocities_saturate_in_int16(snap):
    state = list(snap.state)
    state[6:9] = [400.0, -400.0, 327.67]
    msg = tel.global_position_int(with_(snap, state=tuple(state)))
    assert (msg.vx, msg.vy, msg.vz) == (32767, -32767, 32767)


def test_unknown_position_is_sent_as_0_0(snap):
    state = list(snap.state)
    state[0] = math.nan
    msg = tel.global_position_int(with_(snap, state=tuple(state)))
    assert (msg.lat, msg.lon) == (0, 0)                    # QGC and MAVSDK ignore 0/0
    assert msg.alt == round((snap.home.alt_m + 20.0) * 1000)


def test_gps_raw_int_with_and_without_the_link(snap, home):
    msg = tel.gps_raw_int(snap)
    assert msg.fix_type == mavlink.GPS_FIX_TYPE_3D_FIX and msg.satellites_visible == 12
    assert (msg.lat, msg.lon) == expected_lat_lon(home, 10.0, -5.0)
    assert msg.alt == round((home.alt_m + 20.0) * 1000)
    assert (msg.eph, msg.epv) == (80, 120)
    assert msg.vel == round(math.hypot(2.0, -1.0) * 100)
    assert msg.cog == round(math.degrees(math.atan2(-1.0, 2.0)) % 360 * 100)
    assert msg.time_usec == 120_000_000
    lost = tel.gps_raw_int(with_(snap, link_ok=False))
    assert lost.fix_type == mavlink.GPS_FIX_TYPE_NO_GPS
    assert (lost.lat, lost.lon, lost.satellites_visible) == (0, 0, 255)
    assert (lost.eph, lost.epv, lost.vel, lost.cog) == (65535,) * 4


def test_course_over_ground_is_unknown_at_rest(snap):
    state = list(snap.state)
    state[6:8] = [0.01, 0.0]
    msg = tel.gps_raw_int(with_(snap, state=tuple(state)))
    assert msg.cog == 65535 and msg.vel == 1


def test_home_position(snap, home):
    msg = tel.home_position(with_(snap, home_ned=(3.0, 4.0, -1.5)))
    assert (msg.latitude, msg.longitude) == expected_lat_lon(home, 3.0, 4.0)
    assert msg.altitude == round((home.alt_m + 1.5) * 1000)
    assert (msg.x, msg.y, msg.z) == (3.0, 4.0, -1.5)
    assert_allclose(msg.q, euler_to_quaternion(0.0, 0.0, 0.5))      # heading, level ground
    assert (msg.approach_x, msg.approach_y, msg.approach_z) == (3.0, 4.0, -4.0)
    unknown = tel.home_position(with_(snap, home_yaw=math.nan, takeoff_height_m=math.nan))
    assert all(math.isnan(v) for v in unknown.q)                     # common.xml: all NaN
    assert all(math.isnan(v) for v in (unknown.approach_x, unknown.approach_y,
                                       unknown.approach_z))
    at_origin = tel.home_position(snap)
    assert (at_origin.latitude, at_origin.longitude) == (round(home.lat_deg * 1e7),
                                                         round(home.lon_deg * 1e7))


def test_vfr_hud(snap, home):
    msg = tel.vfr_hud(snap)
    assert_allclose([msg.airspeed, msg.groundspeed], [math.hypot(2.0, -1.0)] * 2)
    assert msg.heading == 57                                            # 1 rad
    assert msg.throttle == 42
    assert_allclose(msg.alt, home.alt_m + 20.0)
    assert_allclose(msg.climb, 0.5)
    assert tel.vfr_hud(with_(snap, throttle=1.7)).throttle == 100
    assert tel.vfr_hud(with_(snap, throttle=-0.2)).throttle == 0


# ----------------------------------------------------------------- battery

def test_battery_status(snap, battery):
    msg = tel.battery_status(snap)
    assert (msg.id, msg.battery_function, msg.type) == (
        0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO)
    assert msg.temperature == 32767                                    # INT16_MAX: unknown
    assert list(msg.voltages) == [round(battery.cell_voltages_v[0] * 1000)] * 4 + [65535] * 6
    assert list(msg.voltages_ext) == [0, 0, 0, 0]
    assert msg.current_battery == round(battery.current_a * 100)
    assert msg.current_consumed == round(battery.consumed_mah)
    assert msg.energy_consumed == round(battery.consumed_energy_j / 100)   # hJ
    assert msg.battery_remaining == 75
    assert msg.time_remaining == round(battery.time_remaining_s)
    assert msg.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_OK


def test_battery_status_of_a_14_cell_pack_uses_the_extension(snap, battery):
    cells = tuple(3.0 + 0.1 * i for i in range(14))
    msg = tel.battery_status(with_(snap, battery=dataclasses.replace(battery,
                                                                    cell_voltages_v=cells)))
    assert list(msg.voltages) == [3000 + 100 * i for i in range(10)]
    assert list(msg.voltages_ext) == [4000, 4100, 4200, 4300]
    zero = tel.battery_status(with_(snap, battery=dataclasses.replace(
        battery, cell_voltages_v=(0.0,) * 12)))
    assert list(zero.voltages_ext) == [1, 1, 0, 0]     # a measured 0 is sent as 1 (common.xml)


def test_battery_status_without_a_battery(snap):
    msg = tel.battery_status(with_(snap, battery=None))
    assert list(msg.voltages) == [65535] * 10
    assert (msg.current_battery, msg.current_consumed, msg.energy_consumed,
            msg.battery_remaining, msg.time_remaining) == (-1, -1, -1, -1, 0)


def test_no_power_means_no_time_remaining_estimate(snap, battery):
    idle = dataclasses.replace(battery, power_w=0.0, current_a=0.0, time_remaining_s=math.inf)
    assert tel.battery_status(with_(snap, battery=idle)).time_remaining == 0


# ---------------------------------------------------------------- actuators

def test_actuator_outputs(snap, w_hover):
    omega_cmd = (0.0, 150.0, 300.0, 600.0, 700.0, -10.0, w_hover, math.nan)
    s = with_(snap, omega_cmd=omega_cmd)
    act = tel.actuator_output_status(s)
    assert act.active == 0xFF
    assert_allclose(act.actuator[:7], [0.0, 0.25, 0.5, 1.0, 1.0, 0.0, w_hover / 600.0])
    assert math.isnan(act.actuator[7]) and list(act.actuator[8:]) == [0.0] * 24
    pwm = tel.servo_output_raw(s)
    assert pwm.port == 0
    assert [getattr(pwm, f"servo{i}_raw") for i in range(1, 9)] == [
        1000, 1250, 1500, 2000, 2000, 1000, round(1000 + 1000 * w_hover / 600.0), 0]
    assert [getattr(pwm, f"servo{i}_raw") for i in range(9, 17)] == [0] * 8


def test_esc_telemetry_reports_the_measured_rotor_speeds(snap, w_hover, battery):
    omega = (w_hover, 2 * w_hover, 0.0, 100.0, 300.0, 400.0, 500.0, 1e6)
    s = with_(snap, omega_measured=omega)
    a, b = tel.esc_telemetry_1_to_4(s), tel.esc_telemetry_5_to_8(s)
    rpm = list(a.rpm) + list(b.rpm)
    assert rpm[:7] == [round(w * RPM_PER_RAD_S) for w in omega[:7]]
    assert rpm[0] == 2154 and rpm[7] == 65535                    # saturated
    assert list(a.voltage) == [round(battery.voltage_v * 100)] * 4
    currents = list(a.current) + list(b.current)
    cubes = [w ** 3 for w in omega]
    assert currents == [round(battery.current_a * c / sum(cubes) * 100) for c in cubes]
    assert currents[2] == 0 and currents[7] == round(battery.current_a * 100)   # ~all of it
    even = tel.esc_telemetry_1_to_4(snap)
    assert_allclose(sum(even.current) * 2, battery.current_a * 100, atol=4)  # shares add up
    none = tel.esc_telemetry_5_to_8(with_(snap, omega_measured=None))
    assert list(none.rpm) == [0] * 4 and list(none.current) == [0] * 4


# ----------------------------------------------------------------- timesync

def request(tc1: int, ts1: int, src=(255, 190)):
    msg = mavlink.MAVLink_timesync_message(tc1, ts1)
    roundtripped = mavlink.MAVLink(None, *src).decode(bytearray(
        msg.pack(mavlink.MAVLink(None, *src))))
    return roundtripped


def test_a_timesync_request_is_answered_with_our_time_and_its_echo():
    reply = tel.timesync_reply(request(0, 123_456_789), now_ns=987_654_321_000)
    assert reply.get_type() == "TIMESYNC"
    assert (reply.tc1, reply.ts1) == (987_654_321_000, 123_456_789)
    roundtrip(reply)


def test_a_timesync_answer_is_not_answered():
    assert tel.timesync_reply(request(5, 123), now_ns=10) is None
    assert tel.timesync_reply(mavlink.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 3), 10) is None
    assert tel.timesync_reply(None, 10) is None


def test_our_time_is_never_zero_so_the_reply_never_reads_as_a_request():
    assert tel.timesync_reply(request(0, 1), now_ns=0).tc1 == 1
    assert tel.timesync_reply(request(0, 1), now_ns=math.nan).tc1 == 1


class _TimesyncWithTargets(mavlink.MAVLink_timesync_message):
    """TIMESYNC as newer common.xml has it (target_system, target_component)."""

    fieldnames = ["tc1", "ts1", "target_system", "target_component"]

    def __init__(self, tc1, ts1, target_system=0, target_component=0):
        super().__init__(tc1, ts1)
        self.target_system = target_system
        self.target_component = target_component


def test_newer_timesync_is_addressed_to_the_requester(monkeypatch):
    monkeypatch.setattr(tel.mavlink, "MAVLink_timesync_message", _TimesyncWithTargets)
    reply = tel.timesync_reply(request(0, 42, src=(7, 191)), now_ns=1000)
    assert (reply.tc1, reply.ts1, reply.target_system, reply.target_component) == (1000, 42, 7, 191)


class _Targeted:
    def __init__(self, target_system, target_component):
        self.tc1, self.ts1 = 0, 5
        self.target_system, self.target_component = target_system, target_component

    def get_type(self):
        return "TIMESYNC"

    def get_srcSystem(self):
        return 9

    def get_srcComponent(self):
        return 1


@pytest.mark.parametrize("target, answered", [((0, 0), True), ((1, 0), True), ((1, 1), True),
                                              ((2, 0), False), ((1, 5), False)])
def test_a_request_addressed_elsewhere_is_not_answered(target, answered):
    reply = tel.timesync_reply(_Targeted(*target), now_ns=77, system_id=1, component_id=1)
    assert (reply is not None) == answered


# --------------------------------------------------------------------- rates

def test_every_default_stream_in_sitl_yaml_is_one_the_builders_make():
    from octo_common.sitl_config import load_sitl
    rates = load_sitl().stream_hz
    # MISSION_CURRENT is the mission server's, FDI_ESTIMATES the estimates (NAMED_VALUE_FLOAT)
    assert set(rates) - {"MISSION_CURRENT", "FDI_ESTIMATES"} <= set(tel.BUILDERS)
    assert all(r >= 0.0 for r in rates.values())
    # PX4's normal-mode defaults where the project keeps them
    expect = {"SYS_STATUS": 1.0, "ATTITUDE_QUATERNION": 10.0, "GLOBAL_POSITION_INT": 5.0,
              "GPS_RAW_INT": 5.0, "HOME_POSITION": 0.5, "EXTENDED_SYS_STATE": 1.0,
              "VFR_HUD": 4.0, "BATTERY_STATUS": 0.5, "SERVO_OUTPUT_RAW": 1.0}
    assert {k: rates[k] for k in expect} == expect
