"""The batch runner against the in-process runner, flight by flight: every logged
column of every row, the loss and the metrics."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose

from octo_common.flight_log import COLUMNS
from octo_common.metrics import flight_metrics
from octo_common.params import load_params
from octo_common.scenario import FaultEvent, load_scenario
from sim_bridge.batch.runner import fly_batch, fly_batch_metrics
from sim_bridge.offline import fly

#: The paper's Fig. 4 set, half of 1 and 3 then rotor 5 (staggered), a stuck rotor, the
#: pair 1+2 (yaw given up: handed to its scalar core), rotors 1-4 (lost: no hover), and
#: no fault at all (the twin).
FAULTS = [
    [FaultEvent(4.0, r, "effectiveness", 0.0) for r in (2, 4, 6, 8)],
    [FaultEvent(3.0, 1, "effectiveness", 0.5), FaultEvent(3.0, 3, "effectiveness", 0.5),
     FaultEvent(5.0, 5, "effectiveness", 0.0)],
    [FaultEvent(4.0, 7, "stuck", 0.0)],
    [FaultEvent(4.0, r, "effectiveness", 0.0) for r in (1, 2)],
    [FaultEvent(4.0, r, "effectiveness", 0.0) for r in (1, 2, 3, 4)],
    [],
]


def scenarios(duration: float):
    base = dataclasses.replace(load_scenario("paper/r2468"), duration_s=duration)
    return [dataclasses.replace(base, name=f"batch{j}", faults=tuple(f), seed=40 + j)
            for j, f in enumerate(FAULTS)]


_logged: dict = {}


def logged_batch(profile: str) -> list:
    """The six flights flown as one batch with their logs (flown once per profile: two
    tests read them)."""
    if profile not in _logged:
        flights = scenarios(9.0)
        _logged[profile] = fly_batch(flights, [load_params(profile=profile)] * len(flights))
    return _logged[profile]


@pytest.mark.xdist_group("batch_runner_logged")
@pytest.mark.parametrize("profile", ["paper", "realistic"])
def test_each_flight_of_a_batch_is_the_flight_flown_alone(profile):
    params = load_params(profile=profile)
    flights = scenarios(9.0)
    batch = logged_batch(profile)
    modes = set()
    alone_flights = [fly(s, params) for s in flights]
    for s, b, alone in zip(flights, batch, alone_flights):
        assert b.steps == alone.steps and (b.loss is None) == (alone.loss is None), s.name
        if alone.loss is not None:
            assert b.loss == alone.loss
        for c in COLUMNS:
            # the states to 1e-9 (m, rad, m/s, rad/s); the rest to 1e-9 too, but nu4 of a
            # yaw-free flight: the yaw moment a hover leaves (the hover test's solution,
            # unused by eq. 42 without its yaw row) moves by 1e-6 N m / Izz with 1e-18
            # changes of the estimate
            tol = 1e-5 if c == "nu4" else 1e-9
            assert_allclose(b.log[c], alone.log[c], rtol=0, atol=tol, err_msg=f"{s.name} {c}")
        assert_allclose(b.final_state, alone.final_state, rtol=0, atol=1e-9)
        modes.update(np.unique(b.log["mode"]).tolist())
    twin_b, twin_alone = batch[-1], alone_flights[-1]
    for s, b, alone in zip(flights[:-1], batch[:-1], alone_flights[:-1]):
        m_b = flight_metrics(b, params, twin_b)
        m_alone = flight_metrics(alone, params, twin_alone)
        for key in ("lost", "lost_reason", "fdi_latency_s", "allocation_authority_s",
                    "saturated_s"):
            assert m_b[key] == m_alone[key], (s.name, key)
        alarms_b, alarms_alone = m_b["fdi_false_alarms"], m_alone["fdi_false_alarms"]
        assert alarms_b == pytest.approx(alarms_alone, abs=1e-12), s.name
        for key in ("max_dpos_m", "max_datt_deg", "rms_track_pos_m", "max_omega"):
            assert m_b[key] == pytest.approx(m_alone[key], abs=1e-9), (s.name, key)
    assert modes == {0.0, 1.0}                      # a flight flew yaw-free
    assert batch[4].loss is not None                # and one was lost
    assert min(batch[0].log["w_est2"]) < 0.01       # the FDI saw Fig. 4's set fail


@pytest.mark.xdist_group("batch_runner_logged")
@pytest.mark.parametrize("profile", ["paper", "realistic"])
def test_streamed_metrics_are_the_metrics_of_the_logs(profile):
    """fly_batch_metrics (no logs kept) against flight_metrics on the logs fly_batch
    keeps, for every flight against the twin in its batch."""
    params = load_params(profile=profile)
    flights = scenarios(9.0)
    twin = len(flights) - 1
    twins = [twin] * twin + [None]
    streamed = fly_batch_metrics(flights, [params] * len(flights), twins)
    logged = logged_batch(profile)
    for j, (s, m) in enumerate(zip(flights, streamed)):
        expected = flight_metrics(logged[j], params, logged[twin] if twins[j] is not None
                                  else None)
        assert m.keys() == expected.keys(), s.name
        for key, value in expected.items():
            if key in ("rms_track_pos_m", "max_dpos_m", "max_datt_deg") and value is not None:
                assert m[key] == pytest.approx(value, rel=1e-12, abs=1e-15), (s.name, key)
            elif key == "twin":
                for k, v in value.items():
                    if k == "rms_track_pos_m":
                        assert m[key][k] == pytest.approx(v, rel=1e-12), s.name
                    else:
                        assert m[key][k] == v, (s.name, k)
            else:
                assert m[key] == value, (s.name, key)
    assert streamed[4]["lost"] and streamed[0]["fdi_latency_s"][0]["latency_s"] is not None


def test_what_a_batch_does_not_fly_is_refused():
    ekf = load_params(profile="realistic_ekf")
    flights = scenarios(1.0)[:2]
    with pytest.raises(ValueError, match="estimator"):
        fly_batch(flights, [ekf, ekf])
    paper = load_params(profile="paper")
    other = dataclasses.replace(flights[1], setpoints=flights[1].setpoints[:1])
    with pytest.raises(ValueError, match="manoeuvre"):
        fly_batch([flights[0], other], [paper, paper])


def test_a_flight_does_not_depend_on_the_batch_it_is_flown_in():
    """The same flight alone, among six, and among the six repeated with other seeds
    (sizes 1, 6, 12): bit for bit the same log (so a campaign's rows do not depend on
    how its flights were batched: locally or on a cluster, resumed or not)."""
    params = load_params(profile="realistic")
    flights = scenarios(3.0)
    more = flights + [dataclasses.replace(s, seed=s.seed + 100) for s in flights]
    alone = fly_batch(flights[1:2], [params])[0]
    for batch in (flights, more):
        flown = fly_batch(batch, [params] * len(batch))[1]
        for c in COLUMNS:
            assert np.array_equal(flown.log[c], alone.log[c]), c
