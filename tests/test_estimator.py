"""The estimator module of the flight controller (autopilot/estimator.py) and what feeds it
and reads it: the simulator link's sensor samples over real UDP (bad data among them),
its telemetry, the sensor failures by command, and the position-loss failsafe's phase.
The flights through both processes are in tests/test_sitl_ekf.py."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import telemetry as tel
from autopilot.estimator import Estimator
from autopilot.failure_injection import FailureInjection
from autopilot.flight_phases import IN_AIR, ON_GROUND
from autopilot.navigator import Navigator, nav_params_from
from autopilot.parameters import ParameterTable
from autopilot.simulator_link import SimulatorLink
from octo_common import failures, hil, modes
from octo_common import mavlink_codec as codec
from octo_common.mavlink_udp import MavlinkUdp
from octo_common.params import load_params
from octo_common.sensor_samples import GpsSample, ImuSample
from octo_common.sitl_config import load_sitl
from sim_bridge.sensor_params import load_sensor_params
from sim_bridge.sensors import SensorSuite, TruthSample

SITL = load_sitl()
HOME = hil.Home(SITL.home_lat_deg, SITL.home_lon_deg, SITL.home_alt_m)
EKF = load_params(profile="realistic_ekf")
TRUTH = load_params(profile="realistic")
PERIOD_US = 2500
REST = (0.0,) * 12
HOVER = (225.6,) * 8


class FakeSimulator:
    """Sends state datagrams (with the sensor samples of a suite on a resting vehicle) as
    the simulator does, from the simulator's ids, to a SimulatorLink bound beside it."""

    def __init__(self, lockstep: bool = True, seed: int = 1):
        self.udp = MavlinkUdp(("127.0.0.1", 0), None, SITL.sim_system_id,
                              SITL.sim_component_id)
        self.link = SimulatorLink(self.udp.local[:2], "127.0.0.1", 0, 1, 1,
                                  (SITL.sim_system_id, SITL.sim_component_id), HOME,
                                  EKF.vehicle.omega_max, 0.5, lockstep, sensors=True)
        self.udp.remote = ("127.0.0.1", self.link.local_port)
        self.suite = SensorSuite(load_sensor_params(EKF), HOME, seed)
        self.estimator = Estimator(EKF, HOME, lambda: self.link.sample)
        self.k = 0

    def datagram(self, samples, t_usec=None) -> bytes:
        t = self.k * PERIOD_US if t_usec is None else t_usec
        return hil.state_datagram(self.udp.writer, t, REST, HOVER, (0.0, 0.0, -9.8), HOME,
                                  samples)

    def samples(self):
        return self.suite.sample(self.k * PERIOD_US * 1e-6, TruthSample(REST, (0.0, 0.0, -9.8)))

    def send(self, data: bytes) -> None:
        self.udp.send_bytes(data)

    def step(self, n: int = 1) -> None:
        """``n`` periods: a datagram each, taken by the link and the estimator."""
        for _ in range(n):
            self.send(self.datagram(self.samples()))
            self.k += 1
            self.receive()

    def receive(self, tries: int = 200):
        for _ in range(tries):
            got = self.link.poll()
            if got.fresh or got.link_up:
                if got.fresh:
                    self.estimator.update(self.link.take_samples())
                return got
            time.sleep(0.0005)
        return None

    def close(self):
        self.link.close()
        self.udp.close()


@pytest.fixture
def sim():
    s = FakeSimulator()
    yield s
    s.close()


# ---------------------------------------------------------------- the truth

def test_on_the_truth_the_estimator_is_the_simulator_links_sample():
    sample = hil.StateSample(2500, REST, HOVER, HOME.lat_deg, HOME.lon_deg, HOME.alt_m,
                             (0.0, 0.0, -9.8))
    box = {"s": None}
    est = Estimator(TRUTH, HOME, lambda: box["s"])
    assert not est.active and est.ekf is None and est.sample is None
    box["s"] = sample
    est.update([ImuSample(2500, 0, 0, -9.8, 0, 0, 0)])         # ignored on the truth
    assert est.sample is sample
    assert est.status() is None and est.sensor_report() is None
    assert est.prearm_refusal() is None and est.horizontal_position_ok()


# ------------------------------------------------------- samples on the wire

def test_the_link_hands_the_samples_of_new_states_to_the_estimator(sim):
    sim.step(40)                       # 0.1 s: attitude aligned, no GPS yet
    status = sim.estimator.status()
    assert status.aligned and not status.gps_aiding
    assert sim.estimator.prearm_refusal().startswith("estimator not converged: ")
    assert "no GPS" in sim.estimator.prearm_refusal()
    assert sim.link.counters.sensor_samples == sim.estimator.samples_taken > 40
    est = sim.estimator.sample
    assert est.time_usec == sim.link.sample.time_usec and est.omega == sim.link.sample.omega
    assert est.state != sim.link.sample.state                   # the estimate, not the truth
    assert max(abs(v) for v in est.state[3:6]) < math.radians(2.0)
    # a resend (the same state again) brings no sample twice
    taken = sim.estimator.samples_taken
    sim.send(sim.datagram(sim.suite.sample(0.0, TruthSample(REST, (0, 0, -9.8))),
                          t_usec=(sim.k - 1) * PERIOD_US))
    assert sim.receive() is not None
    assert sim.estimator.samples_taken == taken
    assert sim.estimator.ekf.counters["imu_time_rejected"] == 0


def test_bad_sensor_data_on_the_wire_is_refused_and_counted(sim):
    sim.step(400)                      # 1 s: GPS aiding
    assert sim.estimator.status().gps_aiding
    before = sim.estimator.sample.state
    imu = ImuSample(sim.k * PERIOD_US, math.nan, 0.0, -9.8, 0.0, math.inf, 0.0)
    sim.send(sim.datagram([imu]))                                  # NaN and inf fields
    sim.k += 1
    sim.receive()
    back = ImuSample((sim.k - 10) * PERIOD_US, 0.0, 0.0, -9.8, 0.0, 0.0, 0.0)
    sim.send(sim.datagram([back]))                                 # a time going backwards
    sim.k += 1
    sim.receive()
    jump = GpsSample(sim.k * PERIOD_US, 3, HOME.lat_deg * 1e7 + 9000.0, HOME.lon_deg * 1e7,
                     HOME.alt_m * 1e3, 90.0, 178.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10)   # 100 m N
    sim.send(sim.datagram([jump]))
    sim.k += 1
    sim.receive()
    # a HIL_SENSOR naming only part of a triad, and bytes that are not MAVLink
    partial = dict(hil.sensor_fields([ImuSample(sim.k * PERIOD_US, 0, 0, -9.8, 0, 0, 0)])[0][1])
    partial["fields_updated"] = 0b11
    sim.send(sim.datagram([]) + sim.udp.writer.frame(codec.HIL_SENSOR, **partial))
    sim.k += 1
    sim.receive()
    sim.send(b"\xfd\x10garbage" * 5)
    sim.step(40)
    c = sim.estimator.ekf.counters
    assert c["imu_nan"] == 1 and c["imu_time_rejected"] == 1
    assert c["gps_pos_rejected"] >= 1
    assert sim.link.counters.sensor_invalid == 1
    after = sim.estimator.sample.state
    assert math.dist(before[:3], after[:3]) < 0.5              # not moved by the jump
    assert all(math.isfinite(v) for v in after)
    status = sim.estimator.status()
    assert status.flags & mavlink.ESTIMATOR_GPS_GLITCH


def test_a_wrong_gps_is_rejected_and_the_position_given_up(sim):
    estimator = sim.estimator
    sim.step(400)                      # GPS aiding on the right position
    sim.suite.inject(failures.SENSOR_GPS, failures.WRONG)      # 100 m north (sensors.yaml)
    sim.step(800)
    estimator._converged_once = True      # (converging from rest takes 20 s: not here)
    status = estimator.status()
    assert status.counters["gps_pos_rejected"] >= 5
    assert not status.horizontal_position_ok and not estimator.horizontal_position_ok()
    assert abs(estimator.sample.state[0]) < 1.0                  # not 100 m north
    report = estimator.sensor_report()
    assert not report.gps_ok and report.gps_fresh


def test_real_time_takes_the_samples_of_superseded_datagrams_in_order():
    sim = FakeSimulator(lockstep=False)
    try:
        datagrams = []
        for _ in range(3):
            datagrams.append(sim.datagram(sim.samples()))
            sim.k += 1
        for data in (datagrams[0], datagrams[2], datagrams[1]):     # one reordered
            sim.send(data)
        time.sleep(0.05)
        got = sim.link.poll()
        assert got.fresh and sim.link.sample.time_usec == 2 * PERIOD_US
        samples = sim.link.take_samples()
        imu_times = [s.time_usec for s in samples if isinstance(s, ImuSample)]
        assert imu_times == [0, PERIOD_US, 2 * PERIOD_US]
        assert sim.link.counters.superseded == 2
        sim.send(datagrams[1])                                       # late: nothing
        time.sleep(0.05)
        sim.link.poll()
        assert sim.link.take_samples() == []
    finally:
        sim.close()


# ----------------------------------------------------------------- telemetry

def snapshot(estimator, link_ok=True):
    s = estimator.sample
    return tel.VehicleSnapshot(
        time_boot_ms=1, time_usec=s.time_usec, state=s.state, omega_cmd=(0.0,) * 8,
        omega_max=600.0, home=HOME, link_ok=link_ok, estimator=estimator.status(),
        sensors=estimator.sensor_report())


def test_telemetry_reports_the_estimate_and_honest_health(sim):
    sim.step(400)
    snap = snapshot(sim.estimator)
    msg = tel.sys_status(snap)
    baro = mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    gps = mavlink.MAV_SYS_STATUS_SENSOR_GPS
    assert msg.onboard_control_sensors_present & baro
    health = msg.onboard_control_sensors_health
    for bit in (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO, mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
                mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG, baro, mavlink.MAV_SYS_STATUS_AHRS):
        assert health & bit, bit
    assert not health & gps                         # not converged yet: no position to trust
    att = tel.attitude(snap)
    assert att.roll == pytest.approx(sim.estimator.sample.state[3], abs=1e-6) and att.roll != 0.0
    es = tel.estimator_status(snap)
    assert es.flags & mavlink.ESTIMATOR_ATTITUDE and es.pos_horiz_accuracy > 0.0
    raw = tel.gps_raw_int(snap)
    fix = sim.estimator.sensor_report().gps
    assert raw.fix_type == 3 and raw.satellites_visible == fix.satellites_visible == 10
    assert raw.h_acc == 900 and raw.v_acc == 1780 and raw.eph == 65535
    assert raw.lat == round(fix.lat)
    imu = tel.highres_imu(snap)
    assert imu.zacc == pytest.approx(-9.8, abs=0.1) and imu.fields_updated & 0b111111111
    # once converged (as the estimator says), the GPS bit follows the fused position
    sim.estimator._converged_once = True
    assert tel.sys_status(snapshot(sim.estimator)).onboard_control_sensors_health & gps
    # the GPS stops: no fix after a second, no position
    sim.suite.inject(failures.SENSOR_GPS, failures.OFF)
    sim.step(480)
    snap = snapshot(sim.estimator)
    assert not tel.sys_status(snap).onboard_control_sensors_health & gps
    assert tel.gps_raw_int(snap).fix_type == mavlink.GPS_FIX_TYPE_NO_GPS
    assert not sim.estimator.horizontal_position_ok()
    assert tel.estimator_status(snap).flags & mavlink.ESTIMATOR_CONST_POS_MODE
    # the simulator link lost: nothing healthy
    lost = tel.sys_status(snapshot(sim.estimator, link_ok=False))
    assert not lost.onboard_control_sensors_health & (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
                                                       | mavlink.MAV_SYS_STATUS_AHRS)


# ------------------------------------------------------- failures by command

class Said:
    def __init__(self):
        self.lines = []

    def say(self, text, severity=mavlink.MAV_SEVERITY_INFO, status=None):
        self.lines.append(text)


@pytest.mark.parametrize("sensors", [True, False])
def test_sensor_failures_are_gated_checked_and_forwarded(sensors):
    table = ParameterTable(EKF)
    forwarded = []
    said = Said()
    fi = FailureInjection(said, table, control=None,
                          forward_to_simulator=lambda c, p, ctx: forwarded.append((c, p, ctx))
                          or True, sensors=sensors)
    gps, off = float(failures.SENSOR_GPS), float(failures.OFF)
    table.set("SYS_FAILURE_EN", 0)
    assert fi.inject(gps, off, 0.0, 0.0, {}) == mavlink.MAV_RESULT_DENIED
    table.set("SYS_FAILURE_EN", 1)
    result = fi.inject(gps, off, 0.0, math.nan, {"kind": "inject"})
    if not sensors:
        assert result == mavlink.MAV_RESULT_UNSUPPORTED and not forwarded
        assert "no simulated sensors" in said.lines[-1] or "simulator's state" in said.lines[-1]
        return
    assert result == mavlink.MAV_RESULT_IN_PROGRESS
    command, params, context = forwarded[-1]
    assert command == mavlink.MAV_CMD_INJECT_FAILURE and params[:3] == (gps, off, 0.0)
    assert context["what"] == "gps off" and context["rotors"] == []
    for unit, ftype, instance in ((4, 5, 0), (4, 1, 2), (3, 7, 1)):
        assert fi.inject(float(unit), float(ftype), float(instance), 0.0, {}) == \
            mavlink.MAV_RESULT_DENIED
    for unit in (0, 1, 2, 3):
        assert fi.inject(float(unit), float(failures.STUCK), 1.0, 0.0, {}) == \
            mavlink.MAV_RESULT_IN_PROGRESS
    fi.answered(mavlink.MAV_RESULT_ACCEPTED, 21_500_000, context)
    assert said.lines[-1] == "failure injected: gps off at t=21.500 s"


# ------------------------------------------------ the position-loss failsafe

def test_descend_holds_no_point_lowers_the_altitude_and_lands():
    table = ParameterTable(EKF)
    nav = Navigator(nav_params_from(table), HOME)
    x = [0.0] * 12
    nav.arm(0.0, x, rotors_stopped=True)
    x[2] = -5.0                                   # 5 m up, holding
    nav.set_landed(IN_AIR)
    nav.set_mode(modes.LOITER, 0.0, x)
    nav.step(0.1, x)
    nav.failsafe("descend", 1.0, x, "GPS lost")
    assert nav.mode == modes.LAND
    events, t = [], 1.0
    land_speed = table.get("MPC_LAND_SPEED")
    ref, _ = nav.step(t, x)
    z0 = ref.z
    for _ in range(20):
        t += 0.1
        x[0] += 0.05                              # drifting: the demand follows
        x[6] = 0.5                                # the horizontal speed does not matter
        x[2], x[8] = ref.z, land_speed            # following the altitude demand down
        ref, ev = nav.step(t, x)
        events += ev
    assert ref.x == pytest.approx(x[0]) and ref.vx == 0.0
    assert ref.z - z0 == pytest.approx(2.0 * land_speed, rel=0.01)
    x[2], x[8] = 0.0, 0.0                         # on the ground, still vertically
    for _ in range(30):
        t += 0.1
        ref, ev = nav.step(t, x)
        events += ev
    assert nav.landed_state == ON_GROUND and ref is None
    assert "landed" in [e.kind for e in events]
