"""The ground station's telemetry messages, built from a snapshot of the vehicle.

Pure builders (no sockets, clocks or state): each takes a :class:`VehicleSnapshot` and
returns one pymavlink message object, with the units, scalings and saturations of
MAVLink's ``common.xml`` (``ardupilotmega`` for ESC_TELEMETRY_*).  Whatever the
snapshot holds, a builder never raises and never puts NaN (or a value out of range)
into an integer field: an integer field with an "unknown" value in ``common.xml``
(``UINT16_MAX``, ``-1``, ...) gets it, other integer fields get 0, and float fields
carry NaN for "unknown".  A latitude/longitude that cannot be computed is sent as
0/0, which QGroundControl and MAVSDK read as "no position" (they ignore 0/0).

Where the values come from:

- the state (``state``: NED position, ZYX Euler angles, NED velocity, body rates) is
  the one the vehicle flies on: the estimator's (:mod:`autopilot.estimator`).  ATTITUDE,
  ATTITUDE_QUATERNION, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, VFR_HUD are built from
  it, so with ``estimator: ekf`` they are the EKF's estimate, as on a real vehicle
  (LOCAL_POSITION_NED only while the EKF holds the horizontal position, as PX4's);
- with ``estimator: truth`` (no simulated sensors) the simulator's state stands for the
  gyro, accelerometer, heading (magnetometer) and position (GPS) of a real vehicle; they
  are healthy in SYS_STATUS only while that state arrives and is finite (``link_ok``);
  there is no barometer (SYS_STATUS claims no ``ABSOLUTE_PRESSURE`` sensor), GPS_RAW_INT
  is made from the state, ESTIMATOR_STATUS and HIGHRES_IMU are not sent;
- with ``estimator: ekf`` the snapshot carries the estimator's status (``estimator``) and
  its sensor report (``sensors``): SYS_STATUS has the barometer, and each sensor's health
  bit says that it delivers finite samples (gyro, accelerometer) and that the estimator
  believes it (magnetometer and barometer: their innovation test passes; GPS: the GPS
  position is fused and good enough to hold a position, which is false until the
  estimator has converged and after a GPS loss); the AHRS bit is the estimator's
  attitude.  ESTIMATOR_STATUS carries its flags, test ratios and accuracies; GPS_RAW_INT
  the receiver's last fix (fix type, position, speed, satellites, its accuracies in
  ``h_acc`` / ``v_acc``; ``eph`` / ``epv`` are dilutions of precision, which the
  receiver does not report: unknown), ``GPS_FIX_TYPE_NO_GPS`` when it has stopped
  delivering; HIGHRES_IMU the last IMU, magnetometer and barometer samples;
- the local frame's origin is ``home`` (the ``params/sitl.yaml`` home, see
  :func:`octo_common.hil.ned_to_global`), and the home position is ``home_ned`` in it;
- the battery is :mod:`autopilot.battery`'s pack and monitor.

:func:`timesync_reply` answers a TIMESYNC request.  The default stream rates are in
``params/sitl.yaml`` (``telemetry_hz``).

Owns: how each telemetry message is built from a snapshot.
Must not: decide when to send (the streams do) or read the vehicle's modules.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.battery import BatteryState
from autopilot.estimation.status import EstimatorStatus
from autopilot.estimator import SensorReport
from octo_common.hil import N_ROTORS, RPM_PER_RAD_S, Home, euler_to_quaternion, ned_to_global

UINT8_MAX = 0xFF
UINT16_MAX = 0xFFFF
INT16_MAX = 0x7FFF
INT32_MIN, INT32_MAX = -(2 ** 31), 2 ** 31 - 1
UINT32_MAX = 2 ** 32 - 1
INT64_MIN, INT64_MAX = -(2 ** 63), 2 ** 63 - 1
UINT64_MAX = 2 ** 64 - 1
FLOAT32_MAX = 3.4028234663852886e38
NAN = math.nan

#: GPS_RAW_INT while the position arrives: a 3D fix with a good constellation.
GPS_SATELLITES = 12
GPS_HDOP = 0.8
GPS_VDOP = 1.2
#: GPS_RAW_INT accuracies (the extension fields): the state is the simulator's truth,
#: so these are the resolution of the fields that carry it (degE7 ~ 1 cm, cm/s).
GPS_H_ACC_MM = 10
GPS_V_ACC_MM = 10
GPS_VEL_ACC_MM_S = 10
#: Below this ground speed the course over ground is unknown (GPS_RAW_INT.cog).
COURSE_MIN_SPEED_M_S = 0.1
#: A multirotor that is not a VTOL reports MAV_VTOL_STATE_UNDEFINED (common.xml; PX4 too).
VTOL_STATE = mavlink.MAV_VTOL_STATE_UNDEFINED
#: SERVO_OUTPUT_RAW pulse widths of command 0 and 1.
PWM_MIN_US = 1000
PWM_MAX_US = 2000
BATTERY_ID = 0

# Sensors claimed in SYS_STATUS (all of them come from the simulator's state).
SENSOR_GYRO = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
SENSOR_ACCEL = mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
SENSOR_MAG = mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
SENSOR_GPS = mavlink.MAV_SYS_STATUS_SENSOR_GPS
SENSOR_AHRS = mavlink.MAV_SYS_STATUS_AHRS
SENSOR_BATTERY = mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
SENSOR_PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK
SENSOR_BARO = mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
SENSORS_PRESENT = (SENSOR_GYRO | SENSOR_ACCEL | SENSOR_MAG | SENSOR_GPS | SENSOR_AHRS
                   | SENSOR_PREARM)

_BATTERY_UNHEALTHY = {mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL,
                      mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY,
                      mavlink.MAV_BATTERY_CHARGE_STATE_FAILED,
                      mavlink.MAV_BATTERY_CHARGE_STATE_UNHEALTHY}
_LANDED_STATES = {mavlink.MAV_LANDED_STATE_UNDEFINED, mavlink.MAV_LANDED_STATE_ON_GROUND,
                  mavlink.MAV_LANDED_STATE_IN_AIR, mavlink.MAV_LANDED_STATE_TAKEOFF,
                  mavlink.MAV_LANDED_STATE_LANDING}


# ------------------------------------------------------------------ scalars

def _float(value) -> float:
    """A float, NaN if ``value`` is not a number."""
    if isinstance(value, bool):
        return float(value)
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):
        return NAN


def _finite(*values) -> bool:
    return all(math.isfinite(v) for v in values)


def _f32(value) -> float:
    """For a float field: NaN stays NaN, and a finite value too large for float32 (which
    would not pack) becomes an infinity of its sign."""
    v = _float(value)
    if math.isfinite(v) and abs(v) > FLOAT32_MAX:
        return math.copysign(math.inf, v)
    return v


def _int(value, lo: int, hi: int, invalid: int = 0) -> int:
    """For an integer field: rounded and saturated to ``[lo, hi]``; ``invalid`` when
    ``value`` is not a finite number."""
    v = _float(value)
    if not math.isfinite(v):
        return invalid
    return int(min(max(round(v), lo), hi))


def _wrap(value, modulus: int) -> int:
    """A counter that wraps (time_boot_ms in uint32 and the like); 0 if unusable."""
    if isinstance(value, int) and not isinstance(value, bool):
        return value % modulus
    v = _float(value)
    return int(v) % modulus if math.isfinite(v) else 0


def _angle_pi(value: float) -> float:
    """An angle in [-pi, pi] (NaN stays NaN)."""
    return math.remainder(value, 2.0 * math.pi) if math.isfinite(value) else value


def _heading_deg(angle_rad: float) -> float:
    """An angle as degrees in [0, 360), NaN when unknown."""
    deg = math.degrees(angle_rad) % 360.0 if math.isfinite(angle_rad) else NAN
    return deg if math.isfinite(deg) else NAN


def _cdeg(angle_rad: float) -> int:
    """An angle as centidegrees 0..35999, UINT16_MAX when unknown."""
    deg = _heading_deg(angle_rad)
    return UINT16_MAX if math.isnan(deg) else round(deg * 100.0) % 36000


def _degE7(value_deg: float) -> int:
    return _int(value_deg * 1e7, INT32_MIN, INT32_MAX)


def _mm(value_m: float) -> int:
    return _int(value_m * 1000.0, INT32_MIN, INT32_MAX)


def _cm_s(value_m_s: float) -> int:
    return _int(value_m_s * 100.0, -32767, 32767)


def _quaternion(phi: float, theta: float, psi: float) -> tuple:
    if not _finite(phi, theta, psi):
        return (NAN, NAN, NAN, NAN)
    return euler_to_quaternion(phi, theta, psi)


# ------------------------------------------------------------------ snapshot

def _floats(values, n: int, name: str) -> tuple:
    try:
        out = tuple(_float(v) for v in values)
    except TypeError:
        raise ValueError(f"{name}: expected {n} numbers, got {values!r}") from None
    if len(out) != n:
        raise ValueError(f"{name}: expected {n} numbers, got {len(out)}")
    return out


@dataclass(frozen=True)
class VehicleSnapshot:
    """What the telemetry builders need, taken once per send.  Sequences are stored as
    tuples of floats (an unusable entry becomes NaN); wrong lengths are refused."""

    time_boot_ms: int            # ms since the flight controller started
    time_usec: int               # us, the time of ``state``
    state: tuple                 # x y z (NED, m), roll pitch yaw (rad), vx vy vz (NED, m/s),
    #                              p q r (body, rad/s)
    omega_cmd: tuple             # the 8 rotor-speed commands (rad/s)
    omega_max: float             # rotor_speed_max_rad_s: command 1.0
    home: Home                   # lat/lon/alt of the local NED origin
    home_ned: tuple = (0.0, 0.0, 0.0)   # the home position in the local frame (m)
    omega_measured: tuple | None = None  # the ESCs' rotor speeds (rad/s), None: not reported
    armed: bool = False
    custom_mode: int = 0         # PX4 layout, main_mode << 16 | sub_mode << 24
    system_status: int = mavlink.MAV_STATE_STANDBY
    landed_state: int = mavlink.MAV_LANDED_STATE_UNDEFINED
    link_ok: bool = False        # the simulator's state arrives and is valid
    battery: BatteryState | None = None
    battery_charge_state: int = mavlink.MAV_BATTERY_CHARGE_STATE_UNDEFINED  # BatteryMonitor.level
    throttle: float = 0.0        # 0..1
    prearm_ok: bool = False      # the pre-arm checks pass
    home_yaw: float = NAN        # heading at the home position (rad), NaN: unknown
    takeoff_height_m: float = NAN  # climb of the takeoff above home (m), NaN: unknown
    load: float = 0.0            # busy fraction of the main loop (0..1), SYS_STATUS.load
    estimator: EstimatorStatus | None = None   # the EKF's status (None: flying the truth)
    sensors: SensorReport | None = None        # the sensors' health and last samples

    def __post_init__(self):
        if not isinstance(self.home, Home):
            raise TypeError(f"home: expected an octo_common.hil.Home, got {self.home!r}")
        put = object.__setattr__
        put(self, "state", _floats(self.state, 12, "state"))
        put(self, "omega_cmd", _floats(self.omega_cmd, N_ROTORS, "omega_cmd"))
        if self.omega_measured is not None:
            put(self, "omega_measured", _floats(self.omega_measured, N_ROTORS,
                                                "omega_measured"))
        put(self, "home_ned", _floats(self.home_ned, 3, "home_ned"))
        for name in ("omega_max", "throttle", "home_yaw", "takeoff_height_m", "load"):
            put(self, name, _float(getattr(self, name)))

    @property
    def position(self) -> tuple:
        return self.state[0:3]

    @property
    def euler(self) -> tuple:
        return self.state[3:6]

    @property
    def velocity(self) -> tuple:
        return self.state[6:9]

    @property
    def rates(self) -> tuple:
        return self.state[9:12]

    @property
    def groundspeed(self) -> float:
        vx, vy, _ = self.velocity
        return math.hypot(vx, vy) if _finite(vx, vy) else NAN

    @property
    def controls(self) -> tuple:
        """The rotor commands normalised to 0..1 (NaN where unknown)."""
        m = self.omega_max
        if not (math.isfinite(m) and m > 0.0):
            return (NAN,) * N_ROTORS
        return tuple(min(max(w / m, 0.0), 1.0) if math.isfinite(w) else NAN
                     for w in self.omega_cmd)


# ------------------------------------------------------------------ builders

def heartbeat(s: VehicleSnapshot):
    """HEARTBEAT: an octorotor under a PX4 identity (SPEC §11)."""
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if s.armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_OCTOROTOR, mavlink.MAV_AUTOPILOT_PX4, base,
        _int(s.custom_mode, 0, UINT32_MAX), _int(s.system_status, 0, UINT8_MAX), 3)


def _estimator_health(s: VehicleSnapshot) -> int:
    r = s.sensors
    health = 0
    if s.link_ok and r is not None:
        for ok, bit in ((r.gyro_ok, SENSOR_GYRO), (r.accel_ok, SENSOR_ACCEL),
                        (r.mag_ok, SENSOR_MAG), (r.baro_ok, SENSOR_BARO),
                        (r.gps_ok, SENSOR_GPS), (r.ahrs_ok, SENSOR_AHRS)):
            if ok:
                health |= bit
    return health


def _sensor_health(s: VehicleSnapshot) -> int:
    phi, theta, psi = s.euler
    health = 0
    if s.sensors is not None:
        health = _estimator_health(s)
    elif s.link_ok:
        if _finite(*s.rates):
            health |= SENSOR_GYRO
        if _finite(phi, theta, *s.velocity):
            health |= SENSOR_ACCEL
        if math.isfinite(psi):
            health |= SENSOR_MAG
        if _finite(*s.position, *s.velocity):
            health |= SENSOR_GPS
        if _finite(*s.state):
            health |= SENSOR_AHRS
    if s.prearm_ok or s.armed:               # "always healthy when armed" (common.xml)
        health |= SENSOR_PREARM
    b = s.battery
    if b is not None and math.isfinite(_float(b.remaining)) \
            and s.battery_charge_state not in _BATTERY_UNHEALTHY:
        health |= SENSOR_BATTERY
    return health


def sys_status(s: VehicleSnapshot):
    """SYS_STATUS: the sensors the simulator's state stands for, the pre-arm checks and
    (when modelled) the battery; the extended bit-fields are not used (0, and
    ``MAV_SYS_STATUS_EXTENSION_USED`` is not set)."""
    present = SENSORS_PRESENT | (SENSOR_BATTERY if s.battery is not None else 0)
    if s.sensors is not None:
        present |= SENSOR_BARO
    health = _sensor_health(s) & present
    voltage, current, remaining = _battery_basics(s.battery)
    return mavlink.MAVLink_sys_status_message(
        present, present, health, _int(s.load * 1000.0, 0, 1000),
        voltage, current, remaining, 0, 0, 0, 0, 0, 0,
        onboard_control_sensors_present_extended=0,
        onboard_control_sensors_enabled_extended=0,
        onboard_control_sensors_health_extended=0)


def _battery_basics(b: BatteryState | None) -> tuple:
    """(voltage mV, current cA, remaining %) with common.xml's "not sent" values."""
    if b is None:
        return UINT16_MAX, -1, -1
    return (_int(_float(b.voltage_v) * 1000.0, 0, UINT16_MAX - 1, UINT16_MAX),
            _int(_float(b.current_a) * 100.0, 0, 32767, -1),
            _int(_float(b.remaining) * 100.0, 0, 100, -1))


def attitude(s: VehicleSnapshot):
    """ATTITUDE: roll, pitch, yaw (yaw in [-pi, pi]) and the body rates."""
    phi, theta, psi = s.euler
    p, q, r = s.rates
    return mavlink.MAVLink_attitude_message(
        _wrap(s.time_boot_ms, 2 ** 32), _f32(phi), _f32(theta), _f32(_angle_pi(psi)),
        _f32(p), _f32(q), _f32(r))


def attitude_quaternion(s: VehicleSnapshot):
    """ATTITUDE_QUATERNION: body-to-NED (w, x, y, z); no display offset (1, 0, 0, 0)."""
    w, x, y, z = _quaternion(*s.euler)
    p, q, r = s.rates
    return mavlink.MAVLink_attitude_quaternion_message(
        _wrap(s.time_boot_ms, 2 ** 32), _f32(w), _f32(x), _f32(y), _f32(z),
        _f32(p), _f32(q), _f32(r), repr_offset_q=[1.0, 0.0, 0.0, 0.0])


def local_position_ned(s: VehicleSnapshot):
    """LOCAL_POSITION_NED: position and velocity in the local frame (origin ``home``).
    On the EKF only while it holds the horizontal position (None otherwise: before it
    has converged, after a GPS loss), as PX4 sends it only while ``xy_valid &&
    v_xy_valid``; MAVSDK takes any LOCAL_POSITION_NED for ``is_local_position_ok``."""
    if s.sensors is not None and not s.sensors.gps_ok:
        return None
    x, y, z = s.position
    vx, vy, vz = s.velocity
    return mavlink.MAVLink_local_position_ned_message(
        _wrap(s.time_boot_ms, 2 ** 32), _f32(x), _f32(y), _f32(z), _f32(vx), _f32(vy),
        _f32(vz))


def _global(home: Home, x: float, y: float, z: float) -> tuple:
    """(lat degE7, lon degE7, alt mm AMSL) of a local position; 0/0 (no position) and
    altitude 0 where it cannot be computed."""
    lat = lon = 0
    alt = 0
    if _finite(x, y):
        la, lo, _ = ned_to_global(home, x, y, 0.0)
        lat, lon = _degE7(la), _degE7(lo)
    if math.isfinite(z):
        alt = _mm(home.alt_m - z)
    return lat, lon, alt


def global_position_int(s: VehicleSnapshot):
    """GLOBAL_POSITION_INT: lat/lon (degE7), altitude AMSL and above home (mm), NED
    velocity (cm/s), heading (cdeg 0..35999, UINT16_MAX unknown)."""
    x, y, z = s.position
    vx, vy, vz = s.velocity
    lat, lon, alt = _global(s.home, x, y, z)
    relative = _mm(s.home_ned[2] - z)
    return mavlink.MAVLink_global_position_int_message(
        _wrap(s.time_boot_ms, 2 ** 32), lat, lon, alt, relative,
        _cm_s(vx), _cm_s(vy), _cm_s(vz), _cdeg(s.euler[2]))


def _gps_raw_from_sample(s: VehicleSnapshot):
    g = s.sensors.gps
    t = _int(s.time_usec, 0, UINT64_MAX)
    if g is None or not (s.link_ok and s.sensors.gps_fresh):
        return mavlink.MAVLink_gps_raw_int_message(
            t, mavlink.GPS_FIX_TYPE_NO_GPS, 0, 0, 0, UINT16_MAX, UINT16_MAX, UINT16_MAX,
            UINT16_MAX, UINT8_MAX)
    known = _float(g.eph) < UINT16_MAX
    cog = _int(g.cog, 0, 35999, UINT16_MAX) if _float(g.vel) >= COURSE_MIN_SPEED_M_S * 100 \
        else UINT16_MAX
    return mavlink.MAVLink_gps_raw_int_message(
        _int(g.time_usec, 0, UINT64_MAX), _int(g.fix_type, 0, UINT8_MAX),
        _int(g.lat, INT32_MIN, INT32_MAX), _int(g.lon, INT32_MIN, INT32_MAX),
        _int(g.alt, INT32_MIN, INT32_MAX),
        UINT16_MAX, UINT16_MAX,                 # HDOP, VDOP: not reported by the receiver
        _int(g.vel, 0, UINT16_MAX - 1, UINT16_MAX), cog,
        _int(g.satellites_visible, 0, UINT8_MAX - 1, UINT8_MAX),
        alt_ellipsoid=0,
        h_acc=_int(_float(g.eph) * 10.0, 0, UINT32_MAX) if known else 0,     # cm -> mm
        v_acc=_int(_float(g.epv) * 10.0, 0, UINT32_MAX) if _float(g.epv) < UINT16_MAX else 0,
        vel_acc=0, hdg_acc=0, yaw=0)


def gps_raw_int(s: VehicleSnapshot):
    """GPS_RAW_INT.  Flying on the EKF: the receiver's last fix (module docstring).  On
    the truth: a 3D fix with 12 satellites while the simulator's state arrives and its
    position is finite; otherwise ``GPS_FIX_TYPE_NO_GPS`` with nothing known."""
    if s.sensors is not None:
        return _gps_raw_from_sample(s)
    x, y, z = s.position
    vx, vy, _ = s.velocity
    if not (s.link_ok and _finite(x, y, z, vx, vy)):
        return mavlink.MAVLink_gps_raw_int_message(
            _int(s.time_usec, 0, UINT64_MAX), mavlink.GPS_FIX_TYPE_NO_GPS, 0, 0, 0,
            UINT16_MAX, UINT16_MAX, UINT16_MAX, UINT16_MAX, UINT8_MAX)
    lat, lon, alt = _global(s.home, x, y, z)
    speed = math.hypot(vx, vy)
    cog = _cdeg(math.atan2(vy, vx)) if speed >= COURSE_MIN_SPEED_M_S else UINT16_MAX
    return mavlink.MAVLink_gps_raw_int_message(
        _int(s.time_usec, 0, UINT64_MAX), mavlink.GPS_FIX_TYPE_3D_FIX, lat, lon, alt,
        round(GPS_HDOP * 100), round(GPS_VDOP * 100),
        _int(speed * 100.0, 0, UINT16_MAX - 1, UINT16_MAX),
        cog, GPS_SATELLITES,
        alt_ellipsoid=0,            # the geoid separation is not modelled: not provided
        h_acc=GPS_H_ACC_MM, v_acc=GPS_V_ACC_MM, vel_acc=GPS_VEL_ACC_MM_S,
        hdg_acc=0, yaw=0)           # no GPS heading


def estimator_status(s: VehicleSnapshot):
    """ESTIMATOR_STATUS (flying on the EKF; None on the truth): the flags
    (``ESTIMATOR_STATUS_FLAGS``), the innovation test ratios (velocity, horizontal and
    vertical position, magnetometer; no height-above-ground or airspeed: 0) and the
    horizontal and vertical position accuracies (m, 1 sigma)."""
    e = s.estimator
    if e is None:
        return None
    flags = _int(e.flags, 0, UINT16_MAX) if s.link_ok else 0
    return mavlink.MAVLink_estimator_status_message(
        _int(e.time_usec, 0, UINT64_MAX), flags, _f32(e.vel_ratio), _f32(e.pos_horiz_ratio),
        _f32(e.pos_vert_ratio), _f32(e.mag_ratio), 0.0, 0.0, _f32(e.pos_horiz_accuracy),
        _f32(e.pos_vert_accuracy))


def highres_imu(s: VehicleSnapshot):
    """HIGHRES_IMU (flying on the EKF; None on the truth): the last IMU (m/s^2, rad/s),
    magnetometer (gauss) and barometer (hPa, m, degC) samples, ``fields_updated``
    naming those whose sensor still delivers."""
    r = s.sensors
    if r is None:
        return None
    imu, mag, baro = r.imu, r.mag, r.baro
    bits = 0
    if imu is not None and (r.gyro_ok or r.accel_ok):
        bits |= 0b111111
    if mag is not None and r.mag_ok:
        bits |= 0b111 << 6
    if baro is not None and r.baro_ok:
        bits |= (1 << 9) | (1 << 11) | (1 << 12)
    nan3 = (NAN, NAN, NAN)
    acc = imu[1:4] if imu is not None else nan3
    gyr = imu[4:7] if imu is not None else nan3
    m = mag[1:4] if mag is not None else nan3
    pressure, alt, temp = baro[1:4] if baro is not None else nan3
    t = imu.time_usec if imu is not None else s.time_usec
    return mavlink.MAVLink_highres_imu_message(
        _int(t, 0, UINT64_MAX), *(_f32(v) for v in (*acc, *gyr, *m)), _f32(pressure), 0.0,
        _f32(alt), _f32(temp), bits, id=0)


def home_position(s: VehicleSnapshot):
    """HOME_POSITION: ``home_ned`` in the local and the global frame.

    ``q`` is the heading at home (``home_yaw``) over level ground (the simulator's
    ground is the plane z = 0), NaN in all four when the heading is unknown (as
    common.xml asks when no accurate quaternion can be given).  The approach vector
    ends where a vertical takeoff from home ends, ``takeoff_height_m`` above it (a
    multicopter sets it from its takeoff path); NaN when unknown."""
    hx, hy, hz = s.home_ned
    lat, lon, alt = _global(s.home, hx, hy, hz)
    q = _quaternion(0.0, 0.0, s.home_yaw)
    h = s.takeoff_height_m
    approach = (hx, hy, hz - h) if math.isfinite(h) else (NAN, NAN, NAN)
    return mavlink.MAVLink_home_position_message(
        lat, lon, alt, _f32(hx), _f32(hy), _f32(hz), [_f32(v) for v in q],
        *(_f32(v) for v in approach), time_usec=_int(s.time_usec, 0, UINT64_MAX))


def extended_sys_state(s: VehicleSnapshot):
    """EXTENDED_SYS_STATE: not a VTOL (``MAV_VTOL_STATE_UNDEFINED``) and the landed state."""
    landed = _int(s.landed_state, 0, UINT8_MAX, mavlink.MAV_LANDED_STATE_UNDEFINED)
    if landed not in _LANDED_STATES:
        landed = mavlink.MAV_LANDED_STATE_UNDEFINED
    return mavlink.MAVLink_extended_sys_state_message(VTOL_STATE, landed)


def vfr_hud(s: VehicleSnapshot):
    """VFR_HUD: airspeed = ground speed (still air), heading (deg 0..359), throttle (%),
    altitude AMSL (m), climb rate (m/s).  Unknown heading and throttle read 0 (their
    fields have no "unknown" value)."""
    ground = s.groundspeed
    deg = _heading_deg(s.euler[2])
    heading = 0 if math.isnan(deg) else round(deg) % 360
    z, vz = s.position[2], s.velocity[2]
    return mavlink.MAVLink_vfr_hud_message(
        _f32(ground), _f32(ground), heading, _int(s.throttle * 100.0, 0, 100),
        _f32(s.home.alt_m - z), _f32(-vz))


def battery_status(s: VehicleSnapshot):
    """BATTERY_STATUS of battery 0: cell voltages (UINT16_MAX beyond the cell count; cells
    11-14 in ``voltages_ext``, 0 beyond the count), current (cA), consumed charge (mAh)
    and energy (hJ), remaining (%), time to empty at the present power (s, 0 unknown)
    and the monitor's charge state.  Temperature is not modelled (INT16_MAX)."""
    b = s.battery
    voltages = [UINT16_MAX] * 10
    voltages_ext = [0] * 4
    if b is None:
        current, consumed, energy, remaining, time_left = -1, -1, -1, -1, 0
    else:
        for i, v in enumerate(b.cell_voltages_v[:14]):
            mv = _float(v) * 1000.0
            if i < 10:
                voltages[i] = _int(mv, 0, UINT16_MAX - 1, UINT16_MAX)
            else:
                voltages_ext[i - 10] = _int(mv, 1, UINT16_MAX, 0)
        _, current, remaining = _battery_basics(b)
        consumed = _int(b.consumed_mah, 0, INT32_MAX, -1)
        energy = _int(_float(b.consumed_energy_j) / 100.0, 0, INT32_MAX, -1)
        time_left = _int(b.time_remaining_s, 1, INT32_MAX, 0)
    return mavlink.MAVLink_battery_status_message(
        BATTERY_ID, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO,
        INT16_MAX, voltages, current, consumed, energy, remaining,
        time_remaining=time_left, charge_state=_int(s.battery_charge_state, 0, UINT8_MAX),
        voltages_ext=voltages_ext, mode=mavlink.MAV_BATTERY_MODE_UNKNOWN, fault_bitmask=0)


def actuator_output_status(s: VehicleSnapshot):
    """ACTUATOR_OUTPUT_STATUS: the 8 rotor commands normalised to 0..1 (1 =
    ``omega_max``), outputs 1-8 active, the other 24 zero (unused)."""
    values = [_f32(u) for u in s.controls] + [0.0] * (32 - N_ROTORS)
    return mavlink.MAVLink_actuator_output_status_message(
        _int(s.time_usec, 0, UINT64_MAX), (1 << N_ROTORS) - 1, values)


def servo_output_raw(s: VehicleSnapshot):
    """SERVO_OUTPUT_RAW port 0 (MAIN): the rotor commands as 1000..2000 us; an unknown
    command is 0 (no pulse)."""
    pwm = [_int(PWM_MIN_US + (PWM_MAX_US - PWM_MIN_US) * u, PWM_MIN_US, PWM_MAX_US, 0)
           for u in s.controls]
    return mavlink.MAVLink_servo_output_raw_message(_wrap(s.time_usec, 2 ** 32), 0, *pwm)


def _esc_fields(s: VehicleSnapshot, first: int) -> dict:
    """ESC_TELEMETRY fields of rotors ``first``..``first + 3``: rpm from the measured
    speeds (0 when not reported), the pack voltage (cV) and each rotor's share of the
    pack current (cA, in proportion to its speed cubed, as the pack model draws it).
    Temperature and total current are not modelled (0); ``count`` is 0."""
    omega = s.omega_measured or (NAN,) * N_ROTORS
    speeds = [abs(w) if math.isfinite(w) else 0.0 for w in omega]
    rpm = [_int(w * RPM_PER_RAD_S, 0, UINT16_MAX) for w in speeds[first:first + 4]]
    volts = [0] * 4
    amps = [0] * 4
    b = s.battery
    if b is not None and s.omega_measured is not None:
        cubes = sum(w * w * w for w in speeds)     # inf, not OverflowError, if huge
        cv = _int(_float(b.voltage_v) * 100.0, 0, UINT16_MAX)
        volts = [cv] * 4
        if cubes > 0.0:
            amps = [_int(_float(b.current_a) * (w * w * w) / cubes * 100.0, 0, UINT16_MAX)
                    for w in speeds[first:first + 4]]
    zeros = [0] * 4
    return {"temperature": zeros, "voltage": volts, "current": amps, "totalcurrent": zeros,
            "rpm": rpm, "count": zeros}


def esc_telemetry_1_to_4(s: VehicleSnapshot):
    """ESC_TELEMETRY_1_TO_4 (ardupilotmega): rotors 1-4 (see :func:`_esc_fields`)."""
    return mavlink.MAVLink_esc_telemetry_1_to_4_message(**_esc_fields(s, 0))


def esc_telemetry_5_to_8(s: VehicleSnapshot):
    """ESC_TELEMETRY_5_TO_8 (ardupilotmega): rotors 5-8."""
    return mavlink.MAVLink_esc_telemetry_5_to_8_message(**_esc_fields(s, 4))


#: Every builder by message name (one message each; ESTIMATOR_STATUS and HIGHRES_IMU
#: give None when the vehicle flies on the truth: not sent then).
BUILDERS: Mapping[str, Callable[[VehicleSnapshot], object]] = MappingProxyType({
    "HEARTBEAT": heartbeat,
    "SYS_STATUS": sys_status,
    "ATTITUDE": attitude,
    "ATTITUDE_QUATERNION": attitude_quaternion,
    "LOCAL_POSITION_NED": local_position_ned,
    "GLOBAL_POSITION_INT": global_position_int,
    "GPS_RAW_INT": gps_raw_int,
    "ESTIMATOR_STATUS": estimator_status,
    "HIGHRES_IMU": highres_imu,
    "HOME_POSITION": home_position,
    "EXTENDED_SYS_STATE": extended_sys_state,
    "VFR_HUD": vfr_hud,
    "BATTERY_STATUS": battery_status,
    "ACTUATOR_OUTPUT_STATUS": actuator_output_status,
    "SERVO_OUTPUT_RAW": servo_output_raw,
    "ESC_TELEMETRY_1_TO_4": esc_telemetry_1_to_4,
    "ESC_TELEMETRY_5_TO_8": esc_telemetry_5_to_8,
})


# ------------------------------------------------------------------ timesync

def timesync_reply(msg, now_ns: int, system_id: int | None = None,
                   component_id: int | None = None):
    """The answer to a TIMESYNC request, or None.

    A request has ``tc1 == 0``; the answer carries ``tc1`` = our time (ns; never 0, so
    that it cannot read as a request) and ``ts1`` echoed.  A TIMESYNC with ``tc1 != 0``
    is someone's answer: no reply.  With a pymavlink whose TIMESYNC has the
    ``target_system`` / ``target_component`` extension (common.xml after 2.4.50's), the
    answer is addressed to the requester, and a request addressed to another system or
    component (``system_id``, ``component_id``: ours; 0 in the request means anyone)
    gets no answer."""
    if msg is None or getattr(msg, "get_type", lambda: None)() != "TIMESYNC":
        return None
    tc1 = getattr(msg, "tc1", None)
    ts1 = getattr(msg, "ts1", None)
    if tc1 != 0 or not isinstance(ts1, int):
        return None
    target_system = getattr(msg, "target_system", 0) or 0
    target_component = getattr(msg, "target_component", 0) or 0
    if system_id is not None and target_system not in (0, system_id):
        return None
    if component_id is not None and target_component not in (0, component_id):
        return None
    ours = _int(now_ns, INT64_MIN, INT64_MAX, 0) or 1
    cls = mavlink.MAVLink_timesync_message
    fields = {"tc1": ours, "ts1": min(max(ts1, INT64_MIN), INT64_MAX)}
    if "target_system" in cls.fieldnames:
        fields["target_system"] = msg.get_srcSystem()
        fields["target_component"] = msg.get_srcComponent()
    return cls(**fields)

