"""The simulator link's messages: one place for their conventions and scaling.

Controller -> simulator, ``HIL_ACTUATOR_CONTROLS``:

- ``controls[0..7]``: rotor-speed commands divided by the vehicle's
  ``rotor_speed_max_rad_s`` (so 0..1; 1 = 600 rad/s); ``controls[8..15]`` = 0;
- ``mode``: ``MAV_MODE_FLAG_SAFETY_ARMED`` when armed (the simulator spins the
  rotors only then);
- ``flags``: bit 0 (``HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP``) in lockstep;
- ``time_usec``: the simulation time of the state these controls answer.

Simulator -> controller, one datagram per state holding, with the same ``time_usec``
(simulation time):

- ``HIL_STATE_QUATERNION``: the **ground truth** (as PX4's ``simulator_mavlink`` takes
  it: ``*_groundtruth``): attitude, body rates, position as lat/lon/alt around the home
  of ``params/sitl.yaml``, NED velocity (cm/s), body specific force (mG);
- ``ODOMETRY``: the same ground truth at full single precision: local NED position and
  velocity (``frame_id = child_frame_id = MAV_FRAME_LOCAL_NED``), attitude
  quaternion, body rates.  With the estimator ``truth`` the controller flies on this
  one when present, and on ``HIL_STATE_QUATERNION`` alone otherwise; with ``ekf`` the
  truth goes only to its logs and metrics;
- ``ESC_TELEMETRY_1_TO_4`` and ``ESC_TELEMETRY_5_TO_8``: the measured rotor
  speeds as ``rpm`` (integer rpm, 0.105 rad/s resolution), as ESCs report them;
- with a sensor profile (estimator ``ekf``), after those: the sensor samples delivered
  since the previous state, in their order (:func:`sensor_fields`), as PX4's
  simulators send them: one ``HIL_SENSOR`` per instant (an IMU sample, and the
  magnetometer and barometer samples of the same time stamp; ``fields_updated`` says
  which parts are new, ``id`` 0), one ``HIL_GPS`` per GPS sample (``id`` 0; its
  ``time_usec`` is when it is delivered, the receiver's latency after the instant it
  describes).  :func:`decode_sensor_fields` gives the samples back
  (:mod:`octo_common.sensor_samples`).  The IMU, magnetometer and barometer values
  travel as float32, the GPS as the message's integers.

Pure functions: no sockets here.

Owns: the simulator link's message conventions, both directions.
Must not: open a socket or decide what a state means.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from octo_common import mavlink_codec as codec
from octo_common.attitude import euler_to_quaternion, quaternion_to_euler
from octo_common.sensor_samples import (
    ABS_PRESSURE_BIT,
    ACCEL_BITS,
    GYRO_BITS,
    MAG_BITS,
    PRESSURE_ALT_BIT,
    TEMPERATURE_BIT,
    BaroSample,
    GpsSample,
    ImuSample,
    MagSample,
    fields_updated,
)

N_ROTORS = 8
RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)
LOCKSTEP_FLAG = 1                      # HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
ARMED_FLAG = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
EARTH_RADIUS_M = 6378137.0
G_TO_MILLI_G = 1000.0 / 9.80665
_FLOAT32X8 = struct.Struct("<8f")


# ------------------------------------------------------------------ geodesy

@dataclass(frozen=True)
class Home:
    lat_deg: float
    lon_deg: float
    alt_m: float


def ned_to_global(home: Home, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Local NED (m) around ``home`` to latitude, longitude (deg) and altitude AMSL (m);
    an equirectangular projection, exact enough over the few km a SITL flight spans."""
    lat = home.lat_deg + math.degrees(x / EARTH_RADIUS_M)
    lon = home.lon_deg + math.degrees(y / (EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg))))
    return lat, lon, home.alt_m - z


def global_to_ned(home: Home, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
    x = math.radians(lat - home.lat_deg) * EARTH_RADIUS_M
    y = math.radians(lon - home.lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg))
    return x, y, home.alt_m - alt


# ------------------------------------------------------------- controls

@dataclass(frozen=True)
class ActuatorCommand:
    time_usec: int
    omega_cmd: tuple          # rad/s
    armed: bool
    lockstep: bool


def actuator_controls_fields(time_usec: int, omega_cmd, omega_max: float, armed: bool,
                             lockstep: bool) -> dict:
    controls = [min(max(w / omega_max, 0.0), 1.0) for w in omega_cmd] + [0.0] * (16 - N_ROTORS)
    return {"time_usec": int(time_usec), "controls": controls,
            "mode": ARMED_FLAG if armed else 0, "flags": LOCKSTEP_FLAG if lockstep else 0}


def actuator_controls_message(time_usec: int, omega_cmd, omega_max: float, armed: bool,
                              lockstep: bool):
    """The same as a pymavlink message object (for pymavlink peers and tests)."""
    return codec.HIL_ACTUATOR_CONTROLS.cls(
        **actuator_controls_fields(time_usec, omega_cmd, omega_max, armed, lockstep))


def actuator_controls_frame(writer: codec.Mavlink2Writer, time_usec: int, omega_cmd,
                            omega_max: float, armed: bool, lockstep: bool) -> bytes:
    return writer.frame(codec.HIL_ACTUATOR_CONTROLS, **actuator_controls_fields(
        time_usec, omega_cmd, omega_max, armed, lockstep))


def commands_as_transmitted(omega_cmd, omega_max: float) -> tuple:
    """Rotor-speed commands (rad/s) as the simulator decodes them from
    HIL_ACTUATOR_CONTROLS: normalised, clipped to 0..1 and carried as float32, exactly."""
    controls = actuator_controls_fields(0, omega_cmd, omega_max, False, False)["controls"]
    return tuple(c * omega_max for c in _FLOAT32X8.unpack(_FLOAT32X8.pack(*controls[:N_ROTORS])))


def decode_actuator_fields(fields, omega_max: float) -> ActuatorCommand | None:
    """The command in HIL_ACTUATOR_CONTROLS fields, or None if its values are unusable
    (non-finite or outside 0..1)."""
    controls = fields["controls"][:N_ROTORS]
    if not all(0.0 <= c <= 1.0 for c in controls):        # also refuses NaN
        return None
    return ActuatorCommand(int(fields["time_usec"]), tuple(c * omega_max for c in controls),
                           bool(fields["mode"] & ARMED_FLAG), bool(fields["flags"] & LOCKSTEP_FLAG))


def decode_actuator_controls(msg, omega_max: float) -> ActuatorCommand | None:
    """:func:`decode_actuator_fields` for a pymavlink message object."""
    return decode_actuator_fields(msg.to_dict(), omega_max)


# ---------------------------------------------------------------- state

@dataclass(frozen=True)
class StateSample:
    """One simulator state as the controller sees it."""

    time_usec: int
    state: tuple              # [x y z phi theta psi vx vy vz p q r]
    omega: tuple | None       # measured rotor speeds (rad/s), None if not reported
    lat_deg: float
    lon_deg: float
    alt_m: float
    specific_force: tuple     # body FRD, m/s^2


def state_fields(time_usec: int, state, omega_measured, specific_force_body, home: Home):
    """The messages of one state datagram as (codec, fields) pairs (module docstring)."""
    x, y, z, phi, theta, psi, vx, vy, vz, p, q, r = state
    quat = euler_to_quaternion(phi, theta, psi)
    lat, lon, alt = ned_to_global(home, x, y, z)
    fx, fy, fz = specific_force_body

    def cm_s(v):
        return int(max(-32767, min(32767, round(v * 100.0))))

    def milli_g(a):
        return int(max(-32767, min(32767, round(a * G_TO_MILLI_G))))

    t = int(time_usec)
    hsq = {"time_usec": t, "attitude_quaternion": quat, "rollspeed": p, "pitchspeed": q,
           "yawspeed": r, "lat": int(round(lat * 1e7)), "lon": int(round(lon * 1e7)),
           "alt": int(round(alt * 1000.0)), "vx": cm_s(vx), "vy": cm_s(vy), "vz": cm_s(vz),
           "ind_airspeed": 0, "true_airspeed": 0,
           "xacc": milli_g(fx), "yacc": milli_g(fy), "zacc": milli_g(fz)}
    cov = [math.nan] + [0.0] * 20
    odo = {"time_usec": t, "frame_id": mavlink.MAV_FRAME_LOCAL_NED,
           "child_frame_id": mavlink.MAV_FRAME_LOCAL_NED, "x": x, "y": y, "z": z, "q": quat,
           "vx": vx, "vy": vy, "vz": vz, "rollspeed": p, "pitchspeed": q, "yawspeed": r,
           "pose_covariance": cov, "velocity_covariance": cov, "reset_counter": 0,
           "estimator_type": mavlink.MAV_ESTIMATOR_TYPE_NAIVE, "quality": 100}
    rpm = [esc_rpm(w) for w in omega_measured]
    zeros = [0, 0, 0, 0]

    def esc(speeds):
        return {"temperature": zeros, "voltage": zeros, "current": zeros,
                "totalcurrent": zeros, "rpm": speeds, "count": zeros}

    return [(codec.HIL_STATE_QUATERNION, hsq), (codec.ODOMETRY, odo),
            (codec.ESC_TELEMETRY_1_TO_4, esc(rpm[:4])), (codec.ESC_TELEMETRY_5_TO_8, esc(rpm[4:]))]


def esc_rpm(omega_rad_s: float) -> int:
    """A rotor speed as ESC_TELEMETRY's ``rpm`` carries it (whole rpm, 0..65535)."""
    return int(max(0, min(65535, round(omega_rad_s * RPM_PER_RAD_S))))


def rotor_speeds_as_transmitted(omega) -> tuple:
    """Measured rotor speeds (rad/s) as the controller decodes them from the ESC
    telemetry: whole rpm, exactly."""
    return tuple(esc_rpm(w) / RPM_PER_RAD_S for w in omega)


def state_datagram(writer: codec.Mavlink2Writer, time_usec: int, state, omega_measured,
                   specific_force_body, home: Home, sensors=()) -> bytes:
    """One state datagram, framed by ``writer`` (``sensors``: the samples it carries)."""
    pairs = state_fields(time_usec, state, omega_measured, specific_force_body, home)
    if sensors:
        pairs += sensor_fields(sensors)
    return b"".join(writer.frame(c, **f) for c, f in pairs)


def state_messages(time_usec: int, state, omega_measured, specific_force_body, home: Home):
    """The same as pymavlink message objects (for pymavlink peers and tests)."""
    return [c.cls(**f) for c, f in
            state_fields(time_usec, state, omega_measured, specific_force_body, home)]


def _finite(values) -> bool:
    return all(math.isfinite(v) for v in values)


def _unit(quat) -> bool:
    return _finite(quat) and abs(math.sqrt(sum(v * v for v in quat)) - 1.0) <= 1e-3


def decode_state(messages, home: Home) -> StateSample | None:
    """:func:`decode_state_fields` for pymavlink message objects of one datagram."""
    return decode_state_fields({m.get_msgId(): m.to_dict() for m in messages}, home)


def decode_state_fields(by_id: dict, home: Home) -> StateSample | None:
    """Assemble a :class:`StateSample` from one datagram's messages (fields by message id).

    Needs a HIL_STATE_QUATERNION; an ODOMETRY with the same ``time_usec`` supplies the
    precise local state.  Returns None when nothing usable is there (missing message,
    non-finite values, a non-unit quaternion)."""
    hsq = by_id.get(codec.HIL_STATE_QUATERNION.id)
    if hsq is None:
        return None
    quat = tuple(hsq["attitude_quaternion"])
    rates = (hsq["rollspeed"], hsq["pitchspeed"], hsq["yawspeed"])
    if not _unit(quat) or not _finite(rates):
        return None
    lat, lon, alt = hsq["lat"] * 1e-7, hsq["lon"] * 1e-7, hsq["alt"] * 1e-3
    odo = by_id.get(codec.ODOMETRY.id)
    if odo is not None and odo["time_usec"] == hsq["time_usec"] \
            and odo["frame_id"] == mavlink.MAV_FRAME_LOCAL_NED \
            and _finite((odo["x"], odo["y"], odo["z"], odo["vx"], odo["vy"], odo["vz"])):
        x, y, z, vx, vy, vz = odo["x"], odo["y"], odo["z"], odo["vx"], odo["vy"], odo["vz"]
        if _unit(odo["q"]):
            quat = tuple(odo["q"])
        odo_rates = (odo["rollspeed"], odo["pitchspeed"], odo["yawspeed"])
        if _finite(odo_rates):
            rates = odo_rates
    else:
        x, y, z = global_to_ned(home, lat, lon, alt)
        vx, vy, vz = hsq["vx"] * 0.01, hsq["vy"] * 0.01, hsq["vz"] * 0.01
    phi, theta, psi = quaternion_to_euler(*quat)
    omega = None
    esc1 = by_id.get(codec.ESC_TELEMETRY_1_TO_4.id)
    esc2 = by_id.get(codec.ESC_TELEMETRY_5_TO_8.id)
    if esc1 is not None and esc2 is not None:
        omega = tuple(v / RPM_PER_RAD_S for v in (*esc1["rpm"], *esc2["rpm"]))
    accel = (hsq["xacc"] / G_TO_MILLI_G, hsq["yacc"] / G_TO_MILLI_G, hsq["zacc"] / G_TO_MILLI_G)
    return StateSample(int(hsq["time_usec"]), (x, y, z, phi, theta, psi, vx, vy, vz, *rates),
                       omega, lat, lon, alt, accel)


# --------------------------------------------------------------- sensors

_FLOAT32_MAX = 3.4028234663852886e38
#: The order of the parts of one HIL_SENSOR as they are decoded.
_SENSOR_RANK = {ImuSample: 0, MagSample: 1, BaroSample: 2}
_GPS_LIMITS = {"fix_type": (0, 255), "lat": (-2**31, 2**31 - 1), "lon": (-2**31, 2**31 - 1),
               "alt": (-2**31, 2**31 - 1), "eph": (0, 65535), "epv": (0, 65535),
               "vel": (0, 65535), "vn": (-32768, 32767), "ve": (-32768, 32767),
               "vd": (-32768, 32767), "cog": (0, 65535), "satellites_visible": (0, 255),
               "yaw": (0, 65535)}


def _f32(value: float) -> float:
    """A float32 field's value: a finite value beyond float32's range becomes an infinity
    (which packs; NaN stays NaN)."""
    if value != value or abs(value) <= _FLOAT32_MAX:
        return value
    return math.copysign(math.inf, value)


def _hil_sensor(parts: list) -> dict:
    imu = mag = baro = None
    for part in parts:
        if isinstance(part, ImuSample):
            imu = part
        elif isinstance(part, MagSample):
            mag = part
        else:
            baro = part
    t = parts[0].time_usec
    z = 0.0
    fields = {
        "time_usec": int(t),
        "xacc": _f32(imu.xacc) if imu else z, "yacc": _f32(imu.yacc) if imu else z,
        "zacc": _f32(imu.zacc) if imu else z, "xgyro": _f32(imu.xgyro) if imu else z,
        "ygyro": _f32(imu.ygyro) if imu else z, "zgyro": _f32(imu.zgyro) if imu else z,
        "xmag": _f32(mag.xmag) if mag else z, "ymag": _f32(mag.ymag) if mag else z,
        "zmag": _f32(mag.zmag) if mag else z,
        "abs_pressure": _f32(baro.abs_pressure) if baro else z, "diff_pressure": z,
        "pressure_alt": _f32(baro.pressure_alt) if baro else z,
        "temperature": _f32(baro.temperature) if baro else z,
        "fields_updated": fields_updated(imu, mag, baro), "id": 0}
    return fields


def _hil_gps(sample: GpsSample) -> dict:
    """HIL_GPS fields: the sample rounded to the message's integers and held within each
    field's range (a garbage value must still pack)."""
    fields = {"time_usec": int(sample.time_usec), "id": 0}
    for name, (lo, hi) in _GPS_LIMITS.items():
        value = getattr(sample, name)
        if value != value:                         # NaN: nothing known
            value = 65535 if name in ("eph", "epv", "cog") else 0
        value = min(max(round(value), lo), hi)
        fields[name] = value
    fields["cog"] = fields["cog"] % 36000 if fields["cog"] != 65535 else 65535
    return fields


def sensor_fields(samples) -> list:
    """The sensor messages of a list of samples, as (codec, fields) pairs in their order:
    consecutive IMU, magnetometer and barometer samples of one time stamp share one
    ``HIL_SENSOR`` (in that order: a part that would come out of order starts another
    message), each GPS sample is a ``HIL_GPS``."""
    out = []
    group: list = []

    def flush():
        if group:
            out.append((codec.HIL_SENSOR, _hil_sensor(group)))
            group.clear()

    for sample in samples:
        if isinstance(sample, GpsSample):
            flush()
            out.append((codec.HIL_GPS, _hil_gps(sample)))
            continue
        rank = _SENSOR_RANK[type(sample)]
        if group and (group[0].time_usec != sample.time_usec
                      or _SENSOR_RANK[type(group[-1])] >= rank):
            flush()
        group.append(sample)
    flush()
    return out


def decode_sensor_fields(msgid: int, fields) -> list | None:
    """The samples one HIL_SENSOR or HIL_GPS carries (fields by name), in the order
    :func:`sensor_fields` packed them; None for a message that is not a sensor message
    of instance 0 or whose ``fields_updated`` names only part of a triad.  Values are
    passed on as they came (a NaN is the estimator's to refuse and count)."""
    if fields.get("id", 0) != 0:
        return None
    t = int(fields["time_usec"])
    if msgid == codec.HIL_GPS.id:
        f = fields
        return [GpsSample(t, f["fix_type"], f["lat"], f["lon"], f["alt"], f["eph"], f["epv"],
                          f["vel"], f["vn"], f["ve"], f["vd"], f["cog"],
                          f["satellites_visible"], f["yaw"])]
    if msgid != codec.HIL_SENSOR.id:
        return None
    bits = fields["fields_updated"]
    out = []
    accel, gyro = bits & ACCEL_BITS, bits & GYRO_BITS
    if accel or gyro:
        if accel != ACCEL_BITS or gyro != GYRO_BITS:
            return None
        out.append(ImuSample(t, fields["xacc"], fields["yacc"], fields["zacc"],
                             fields["xgyro"], fields["ygyro"], fields["zgyro"]))
    mag = bits & MAG_BITS
    if mag:
        if mag != MAG_BITS:
            return None
        out.append(MagSample(t, fields["xmag"], fields["ymag"], fields["zmag"]))
    if bits & ABS_PRESSURE_BIT:
        out.append(BaroSample(
            t, fields["abs_pressure"],
            fields["pressure_alt"] if bits & PRESSURE_ALT_BIT else math.nan,
            fields["temperature"] if bits & TEMPERATURE_BIT else math.nan))
    return out or None


def as_transmitted(samples) -> list:
    """The samples as the controller receives them over the link: packed into their
    messages and decoded again (float32 values, GPS integers), exactly."""
    out = []
    for c, fields in sensor_fields(samples):
        decoded = decode_sensor_fields(c.id, c.unpack(c.pack(**fields)))
        if decoded:
            out.extend(decoded)
    return out
