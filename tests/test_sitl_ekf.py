"""Flying on the EKF through both processes (profile realistic_ekf): octo-sim sends PX4's
HIL_SENSOR / HIL_GPS, octo-autopilot estimates its state from them.  Lockstep, where
timing is not what is tested.  Each flight starts with the estimator converging from
rest (about 20 s of simulated time).

- the lockstep flight is the in-process one (``octo-sim offline``): the same samples in
  the same order, the same arming period, the same estimate to the log's 10 digits;
- a GPS loss in hover, injected with pymavlink: arming refused until the estimator has
  converged (and said so), the GPS health honest before, after convergence and after the
  loss, the vehicle holding its altitude and descending to land, landed and disarmed
  within 3 m of where the GPS was lost.

MAVSDK's view of the same (health, the failure plugin) is in tests/test_mavsdk_ekf.py;
the whole-flight figures in benchmarks/estimation_over_the_wire.py.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest
from conftest import free_udp_ports, start_autopilot, start_sim
from pymavlink.dialects.v20 import ardupilotmega as M
from test_flight_modes import Ground
from test_inject import OFF, inject
from test_sitl import free_port_offset

from octo_common import modes
from octo_common.flight_log import ESTIMATE_COLUMNS, STATE_COLUMNS, read_csv_log
from octo_common.mavlink_udp import MavlinkUdp
from octo_common.params import load_params
from octo_common.scenario import load_scenario
from sim_bridge.offline import fly

SHORT_FAULT_EKF = """description: "climb to 2 m; rotors 2, 4, 6, 8 fail at 2 s"
duration_s: 4.0
setpoints:
  - {t: 0.0, z: -2.0, rate: 2.0}
profile: realistic_ekf
seed: 1
faults:
  - {t: 2.0, rotors: [2, 4, 6, 8], effectiveness: 0.0}
"""
#: The simulator's line for a sensor failure by command: when, and where the vehicle was.
SENSOR_FAILURE = re.compile(r"sensor failure by command t=([0-9.]+) s: gps off "
                            r"\(vehicle at N (-?[0-9.]+) E (-?[0-9.]+) D (-?[0-9.]+) m\)")
GPS_BIT = M.MAV_SYS_STATUS_SENSOR_GPS
GPS = 4                                  # FAILURE_UNIT_SENSOR_GPS


def test_lockstep_on_the_ekf_flies_the_in_process_flight(tmp_path):
    scenario = tmp_path / "short_ekf.yaml"
    scenario.write_text(SHORT_FAULT_EKF)
    out = subprocess.run([sys.executable, "-m", "sim_bridge.sitl", "--scenario", str(scenario),
                          "--lockstep", "--speedup", "max", "--no-twin", "--quiet",
                          "--tlog-dir", "", "--port-offset", str(free_port_offset()),
                          "--log", str(tmp_path / "a.csv"), "--json", str(tmp_path / "m.json")],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    a = read_csv_log(tmp_path / "a.csv")
    flight = fly(load_scenario(str(scenario)), load_params(profile="realistic_ekf"))
    b = flight.log
    # the same arming period: the simulator's clock at arming is the in-process alignment
    start = re.search(r"the flight starts at t=([0-9.]+) s", out.stdout)
    assert start and float(start.group(1)) == pytest.approx(flight.alignment.seconds,
                                                            abs=0.0015)
    assert len(a["t"]) == len(b["t"]) == 1600
    np.testing.assert_allclose(a["t"], b["t"], atol=1e-9)
    # the estimate flown on and the commands: equal to the log's 10 significant digits
    for c in ESTIMATE_COLUMNS + tuple(f"omega_cmd{i}" for i in range(1, 9)) \
            + tuple(f"w_est{i}" for i in range(1, 9)):
        np.testing.assert_allclose(a[c], b[c], rtol=1e-9, atol=1e-9, err_msg=c)
    # the ground truth: ODOMETRY's float32
    for c in STATE_COLUMNS:
        np.testing.assert_allclose(a[c], b[c], rtol=1e-6, atol=1e-6, err_msg=c)
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["lost"] is False and m["profile"] == "realistic_ekf"
    assert m["estimation"]["att_max_deg"] < 3.0
    assert [f["latency_s"] is not None for f in m["fdi_latency_s"]] == [True] * 4


@pytest.fixture
def ekf_vehicle(procs, tmp_path):
    """octo-sim and octo-autopilot in lockstep on realistic_ekf, resting on the ground, and
    a pymavlink ground station on the GCS link."""
    sim_port, gcs_local, gcs_remote = free_udp_ports(3)
    link = MavlinkUdp(("127.0.0.1", gcs_remote), ("127.0.0.1", gcs_local), 255, 190)
    sim = start_sim(procs, sim_port, "--profile", "realistic_ekf", "--lockstep", "--speedup",
                    "max")
    log = tmp_path / "fc.csv"
    fc = start_autopilot(procs, sim_port, gcs_local, gcs_remote, "--profile", "realistic_ekf",
                         "--lockstep", "--log", str(log), "--stats-json",
                         str(tmp_path / "stats.json"), "--tlog-dir", "")
    assert fc.wait_for("simulator link up", 15.0), fc.output()
    link.autopilot = fc
    g = Ground(link)
    g.sim, g.fc, g.log = sim, fc, log
    yield g
    link.close()


def test_a_gps_loss_in_hover_lands_within_3_m_of_where_it_was_lost(ekf_vehicle):
    g = ekf_vehicle
    g.wait(lambda g: "SYS_STATUS" in g.latest, 10.0, "a SYS_STATUS")
    # not converged yet: no GPS position vouched for, and arming is refused, saying why
    assert not g.latest["SYS_STATUS"].onboard_control_sensors_health & GPS_BIT
    assert g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_DENIED
    g.wait(lambda g: any(t.startswith("arming refused: estimator not converged")
                         for t in g.texts()), 5.0, "the refusal said")
    # converged: the GPS health bit, a 3D fix, the estimator's status, the IMU
    g.wait(lambda g: g.latest["SYS_STATUS"].onboard_control_sensors_health & GPS_BIT,
           240.0, "the estimator converged")
    assert g.latest["GPS_RAW_INT"].fix_type == 3
    assert g.latest["GPS_RAW_INT"].satellites_visible == 10
    assert g.latest["ESTIMATOR_STATUS"].flags & M.ESTIMATOR_POS_HORIZ_ABS
    assert g.latest["HIGHRES_IMU"].zacc == pytest.approx(-9.8, abs=0.3)
    assert g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert g.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                     math.nan) == M.MAV_RESULT_ACCEPTED
    g.wait(lambda g: g.mode() == modes.LOITER and g.height() > 2.3, 120.0, "at 2.5 m")
    # the GPS goes off
    assert inject(g, OFF, 0, unit=GPS) == [M.MAV_RESULT_IN_PROGRESS, M.MAV_RESULT_ACCEPTED]
    lost = g.sim.wait_for("sensor failure by command", 5.0) and \
        SENSOR_FAILURE.search(g.sim.output())
    assert lost, g.sim.output()
    north, east = float(lost.group(2)), float(lost.group(3))
    g.wait(lambda g: any(t.startswith("GPS lost: descending to land") for t in g.texts()),
           30.0, "the GPS loss said")
    g.wait(lambda g: not g.latest["SYS_STATUS"].onboard_control_sensors_health & GPS_BIT
           and g.latest["GPS_RAW_INT"].fix_type == M.GPS_FIX_TYPE_NO_GPS, 30.0,
           "the GPS reported lost")
    # the mode is the HEARTBEAT's (1 Hz of wall time): the STATUSTEXT and the faster
    # streams above can come before the first HEARTBEAT that says LAND
    g.wait(lambda g: g.mode() == modes.LAND, 3.0, "LAND in the HEARTBEAT")
    g.wait(lambda g: not g.armed(), 180.0, "landed and disarmed")
    # EXTENDED_SYS_STATE streams at 1 Hz of wall time, apart from the HEARTBEAT that
    # said disarmed: the next one says on the ground
    g.wait(lambda g: g.landed_state() == M.MAV_LANDED_STATE_ON_GROUND, 5.0,
           "on the ground in EXTENDED_SYS_STATE")
    assert any(t == "landed" for t in g.texts())
    g.fc.stop()
    log = read_csv_log(g.log)
    x, y, z = log["x"][-1], log["y"][-1], log["z"][-1]            # the ground truth
    assert z > -0.05                                               # on the ground
    drift = math.hypot(x - north, y - east)
    print(f"GPS lost at N {north:.3f} E {east:.3f}; landed at N {x:.3f} E {y:.3f}: "
          f"{drift:.3f} m")
    assert drift <= 3.0
    stats = json.loads((g.log.parent / "stats.json").read_text())
    assert stats["estimator"]["counters"]["gps_nan"] == 0
