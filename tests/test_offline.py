"""In-process flights of the paper's scenarios: the acceptance figures of the core.

The full 95 s flights are marked ``slow``; they are part of the CI run.  The four fault
flights of a profile and its fault-free twin are flown once, side by side on the
machine's CPUs (the tests that read them share one pytest-xdist worker, so that they are
not flown again in another).
"""

import json
import os
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from octo_common.flight_log import REQUIRED_COLUMNS, read_csv_log
from octo_common.metrics import flight_metrics
from octo_common.params import load_params
from octo_common.scenario import load_scenario
from sim_bridge.offline import fly

FAULT_SCENARIOS = ["paper/r2468", "paper/r1467", "paper/r1357_staggered",
                   "paper/r2468_half_r13"]
_twins: dict = {}
_flights: dict = {}


def params_for(profile):
    return load_params(profile=profile)


def _twin_key(scenario, params):
    return (params.profile.name, scenario.seed, scenario.duration_s)


def _fly_named(name: str, profile: str, twin: bool):
    scenario = load_scenario(name)
    return fly(scenario.fault_free_twin() if twin else scenario, params_for(profile))


def _fly_profile(profile: str) -> None:
    """The four fault flights of a profile and their twins, flown side by side on the
    machine's CPUs (each flight alone, as octo-sim offline flies it)."""
    params = params_for(profile)
    jobs = [(name, False) for name in FAULT_SCENARIOS]
    twins = {}
    for name in FAULT_SCENARIOS:
        key = _twin_key(load_scenario(name), params)
        if key not in _twins and key not in twins:
            twins[key] = name
    jobs += [(name, True) for name in twins.values()]
    workers = min(len(jobs), len(os.sched_getaffinity(0)))
    with ProcessPoolExecutor(max_workers=workers) as pool:
        done = list(pool.map(_fly_named, [n for n, _ in jobs], [profile] * len(jobs),
                             [t for _, t in jobs]))
    for (name, twin), flight in zip(jobs, done):
        if twin:
            _twins[_twin_key(load_scenario(name), params)] = flight
        else:
            _flights[(name, profile)] = flight


def twin_of(scenario, params):
    key = _twin_key(scenario, params)
    if key not in _twins:
        _twins[key] = fly(scenario.fault_free_twin(), params)
    return _twins[key]


def fly_with_twin(name, profile):
    params = params_for(profile)
    scenario = load_scenario(name)
    if (name, profile) not in _flights:
        _fly_profile(profile)
    flight = _flights[(name, profile)]
    return flight_metrics(flight, params, twin_of(scenario, params)), flight


def test_shortened_fault_flight_matches_its_twin(paper_params):
    scenario = load_scenario("paper/r2468")
    flight = fly(scenario, paper_params, duration_s=25.0)
    twin = fly(scenario.fault_free_twin(), paper_params, duration_s=25.0)
    m = flight_metrics(flight, paper_params, twin)
    assert not m["lost"]
    assert m["max_dpos_m"] <= 0.01 and m["max_datt_deg"] <= 0.1
    assert [f["latency_s"] for f in m["fdi_latency_s"]] == [0.0025] * 4
    # the failed rotors stop, the others carry the load
    log = flight.log
    after = log["t"] > 20.01
    for rotor in (2, 4, 6, 8):
        assert np.all(log[f"omega{rotor}"][after] == 0.0)
    assert np.min(log["omega1"][after]) > 250.0


def test_same_seed_same_flight_other_seed_other_gusts(paper_params):
    scenario = load_scenario("paper/fault_free")
    a = fly(scenario, paper_params, duration_s=3.0)
    b = fly(scenario, paper_params, duration_s=3.0)
    c = fly(scenario, paper_params, seed=2, duration_s=3.0)
    assert np.array_equal(a.log["phi"], b.log["phi"])
    assert not np.array_equal(a.log["phi"], c.log["phi"])


def test_losing_a_pair_is_flown_yaw_free_and_lands(paper_params):
    """Beyond the paper: rotors 1 and 2 together leave no hover with zero yaw moment
    (SPEC §13).  The core gives up yaw, spins about its thrust axis, flies the rest of
    the manoeuvre and lands near the origin; no command is ever NaN or negative.
    (Before yaw-free flight the guard gave up yaw and the vehicle was lost.)"""
    flight = fly(load_scenario("beyond/r12"), paper_params)
    m = flight_metrics(flight, paper_params)
    cmd = np.column_stack([flight.log[f"omega_cmd{i}"] for i in range(1, 9)])
    assert np.all(np.isfinite(cmd)) and np.all(cmd >= 0.0) and np.all(cmd <= 600.0)
    assert m["allocation_authority_s"].get("no_yaw", 0.0) > 19.0
    assert m["lost"] is False
    assert np.count_nonzero(flight.log["mode"] == 1) * 0.0025 > 74.0
    assert np.linalg.norm(m["final_pos"]) < 2.0


@pytest.mark.slow
@pytest.mark.xdist_group("offline_profiles")
def test_fault_free_paper_flight_lands_near_the_origin(paper_params):
    scenario = load_scenario("paper/fault_free")
    m = flight_metrics(twin_of(scenario, paper_params), paper_params)
    assert not m["lost"]
    assert np.linalg.norm(m["final_pos"]) <= 0.1
    assert m["max_dpos_m"] is None and m["max_omega"] <= 600.0
    assert m["fdi_false_alarms"]["episodes"] == 0


@pytest.mark.slow
@pytest.mark.xdist_group("offline_profiles")
@pytest.mark.parametrize("name", FAULT_SCENARIOS)
def test_paper_profile_no_visible_change(name):
    m, _ = fly_with_twin(name, "paper")
    assert not m["lost"]
    assert m["max_dpos_m"] <= 0.01
    assert m["max_datt_deg"] <= 0.1
    assert m["max_omega"] <= 600.0
    assert all(f["latency_s"] is not None and f["latency_s"] <= 0.05 for f in m["fdi_latency_s"])


@pytest.mark.slow
@pytest.mark.xdist_group("offline_profiles")
@pytest.mark.parametrize("name", FAULT_SCENARIOS)
def test_realistic_profile_within_bounds(name):
    m, _ = fly_with_twin(name, "realistic")
    assert not m["lost"]
    assert m["max_dpos_m"] <= 0.05
    assert m["max_datt_deg"] <= 2.0
    assert m["fdi_false_alarms"]["episodes"] == 0
    assert m["twin"]["fdi_false_alarms"]["episodes"] == 0


@pytest.mark.slow
@pytest.mark.xdist_group("offline_profiles")
@pytest.mark.parametrize("name", FAULT_SCENARIOS)
def test_model_error_mass_and_inertia(name):
    """Plant mass +20 %, inertias +30 %; the controller keeps the nominal values."""
    m, _ = fly_with_twin(name, "paper_model_error")
    assert not m["lost"]
    assert m["max_dpos_m"] <= 0.01 and m["max_datt_deg"] <= 0.1


def test_cli_writes_json_log_and_figures(tmp_path):
    pytest.importorskip("matplotlib")
    log_path, plot_dir = tmp_path / "a.csv", tmp_path / "fig"
    out = subprocess.run(
        [sys.executable, "-m", "sim_bridge.cli", "offline", "paper/r1467", "--duration", "21",
         "--json", "-", "--log", str(log_path), "--plot", str(plot_dir)],
        capture_output=True, text=True, check=True)
    result = json.loads(out.stdout)
    assert result["rtf_includes_twin"] is True and result["rtf"] > 0
    assert result["duration_s"] == 21.0 and result["max_dpos_m"] < 0.01
    header = log_path.read_text().splitlines()[0].split(",")
    assert tuple(header[: len(REQUIRED_COLUMNS)]) == REQUIRED_COLUMNS
    log = read_csv_log(log_path)
    assert len(log["t"]) == 21 * 400
    assert {p.name for p in plot_dir.iterdir()} >= {"states.png", "rotor_speeds.png",
                                                    "effectiveness.png", "deviation.png"}
