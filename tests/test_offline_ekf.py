"""Flying on the EKF in process (profile realistic_ekf): a short fault flight and its
fault-free twin against the same pair flown on the truth (profile realistic), with the
acceptance bounds of the estimator; the truth path is left as it was.

The whole-flight figures (95 s, every paper scenario) are in
benchmarks/estimation_error.py; here rotors 2, 4, 6, 8 fail at 12 s, in hover after
the climb, and the flight ends at 15 s.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from octo_common.flight_log import COLUMNS, ESTIMATE_COLUMNS, read_csv_log
from octo_common.metrics import attitude_error_deg, flight_metrics
from octo_common.params import load_params
from octo_common.scenario import FaultEvent, load_scenario
from sim_bridge.cli import _write_log
from sim_bridge.offline import fly

#: the tests share the module's flights: one pytest-xdist worker runs them all
pytestmark = pytest.mark.xdist_group("test_offline_ekf")

FAULT_T = 12.0
DURATION = 15.0


def short_fault_scenario():
    base = load_scenario("paper/r2468")
    faults = tuple(FaultEvent(FAULT_T, r, "effectiveness", 0.0) for r in (2, 4, 6, 8))
    return dataclasses.replace(base, name="r2468_at_12s", faults=faults, duration_s=DURATION)


@pytest.fixture(scope="module")
def flights():
    scenario = short_fault_scenario()
    out = {}
    for profile in ("realistic_ekf", "realistic"):
        params = load_params(profile=profile)
        flight = fly(scenario, params)
        twin = fly(scenario.fault_free_twin(), params)
        out[profile] = (params, flight, twin, flight_metrics(flight, params, twin))
    return out


def test_estimation_error_within_bounds_through_the_failure(flights):
    _, _, _, m = flights["realistic_ekf"]
    assert not m["lost"]
    e = m["estimation"]
    assert e["prearm"] is None and e["alignment_s"] < 60.0
    assert e["att_rms_deg"] <= 0.5 and e["att_max_deg"] <= 3.0
    assert e["vel_rms_m_s"] <= 0.2
    assert e["pos_horiz_rms_m"] <= 0.5 and e["pos_vert_rms_m"] <= 0.3


def test_no_attitude_jump_at_the_failure(flights):
    """The accelerometer sees the jolt of four rotors stopping; the estimate follows the
    truth through it."""
    _, flight, _, _ = flights["realistic_ekf"]
    log = flight.log
    window = (log["t"] >= FAULT_T - 0.5) & (log["t"] <= FAULT_T + 1.5)
    err = attitude_error_deg(log)
    assert np.max(err[window]) - np.min(err[window]) < 0.3


def test_deviation_from_twin_within_three_times_the_truths(flights):
    ekf, truth = flights["realistic_ekf"][3], flights["realistic"][3]
    assert not ekf["lost"] and not ekf["twin"]["lost"]
    assert ekf["max_dpos_m"] <= 3.0 * truth["max_dpos_m"]
    assert ekf["max_datt_deg"] <= 3.0 * truth["max_datt_deg"]


def test_no_false_fdi_alarm_in_the_twin(flights):
    _, _, _, m = flights["realistic_ekf"]
    assert m["twin"]["fdi_false_alarms"]["episodes"] == 0
    assert [f["latency_s"] is not None for f in m["fdi_latency_s"]] == [True] * 4


def test_logs_carry_estimate_and_truth(flights, tmp_path):
    _, flight, _, _ = flights["realistic_ekf"]
    assert set(flight.log) == set(COLUMNS + ESTIMATE_COLUMNS)
    _, truth_flight, _, m = flights["realistic"]
    assert set(truth_flight.log) == set(COLUMNS) and "estimation" not in m
    path = tmp_path / "log.csv"
    _write_log(flight, path)
    log = read_csv_log(path)
    assert list(log)[: len(COLUMNS)] == list(COLUMNS)
    assert list(log)[len(COLUMNS):] == list(ESTIMATE_COLUMNS)
