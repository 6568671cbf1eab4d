"""``octo-gcs fly`` and ``octo-gcs plot`` against the real processes: a short fault
scenario flown over the wire with its twin (the paper's 95 s ones fly the same way:
``python benchmarks/fly_over_the_wire.py``)."""

import json
import subprocess
import sys

import pytest
from conftest import free_udp_ports, start_autopilot, start_sim

SCENARIO = """\
description: "climb 1 m, move 1 m north, rotors 2 and 4 fail at 4 s"
duration_s: 8.0
setpoints:
  - {t: 0.5, z: -1.0, rate: 1.0}
  - {t: 3.0, x: 1.0, rate: 0.5}
profile: paper
seed: 1
faults:
  - {t: 4.0, rotors: [2, 4], effectiveness: 0.0}
"""


def test_fly_a_fault_scenario_with_its_twin_then_plot_the_vehicle_tlog(procs, tmp_path):
    pytest.importorskip("matplotlib")
    scenario = tmp_path / "short.yaml"
    scenario.write_text(SCENARIO)
    sim_port, local, remote = free_udp_ports(3)
    start_sim(procs, sim_port, "--profile", "paper")
    fc = start_autopilot(procs, sim_port, local, remote, "--profile", "paper",
                         "--tlog-dir", str(tmp_path / "logs"))
    assert fc.wait_for("simulator link up", 10.0), fc.output()
    out = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "--connect",
                          f"udpin:127.0.0.1:{remote}", "fly", str(scenario), "--twin",
                          "--log", str(tmp_path / "fly.csv"), "--tlog",
                          str(tmp_path / "ground.tlog")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr + fc.output()
    result = json.loads(out.stdout)
    print(f"over the wire: max dpos {result['max_dpos_m']:.2e} m, "
          f"max datt {result['max_datt_deg']:.3f} deg, FDI latency "
          f"{[f['latency_s'] for f in result['fdi_latency_s']]} s")
    assert result["lost"] is False and result["twin"]["lost"] is False
    # the vehicle wrote one tlog per flight (the faulty one first, then its twin)
    tlogs = sorted((tmp_path / "logs").glob("*.tlog"))
    assert len(tlogs) == 2
    stalls = [missed_periods(t) for t in tlogs]
    if stalls == [0, 0]:
        assert result["max_dpos_m"] <= 0.05 and result["max_datt_deg"] <= 1.0
    else:
        # a loop that missed periods flew open-loop meanwhile (the machine did not run
        # it): the twin comparison then measures the machine, which the benchmark
        # reports (benchmarks/fly_over_the_wire.py); here only that nothing was lost
        print(f"the loop missed {stalls} periods in the flight and its twin: deviation "
              f"bound not checked")
    assert all(f["latency_s"] is not None and f["latency_s"] <= 0.05
               for f in result["fdi_latency_s"])
    assert result["fdi_false_alarms"]["episodes"] == 0
    assert "rotor 2 failed" in fc.output() and "rotor 4 failed" in fc.output()
    assert (tmp_path / "fly.csv").stat().st_size > 0
    assert (tmp_path / "ground.tlog").stat().st_size > 0
    # plot the faulty flight's tlog against its twin's
    plot = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "plot", str(tlogs[0]),
                           "--twin", str(tlogs[1]), "--out", str(tmp_path / "fig")],
                          capture_output=True, text=True, timeout=120)
    assert plot.returncode == 0, plot.stderr
    assert {"states.png", "rotor_speeds.png", "effectiveness.png", "deviation.png"} <= {
        p.name for p in (tmp_path / "fig").iterdir()}


def test_fly_refuses_a_bad_scenario_before_touching_the_vehicle(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("duration_s: -1\n")
    out = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "--timeout", "1", "fly",
                          str(bad)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "bad.yaml" in out.stderr


def missed_periods(tlog) -> int:
    """Control periods the vehicle's loop missed during a flight: the growth of its
    ``MISSED`` statistic (NAMED_VALUE_FLOAT, 1 Hz) over the flight's telemetry log."""
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    values = []
    while True:
        m = log.recv_match(type="NAMED_VALUE_FLOAT")
        if m is None:
            break
        if m.name == "MISSED":
            values.append(m.value)
    assert values, f"no MISSED statistic in {tlog}"
    return int(values[-1] - values[0])
