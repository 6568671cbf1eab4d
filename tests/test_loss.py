"""Loss of the vehicle: the per-period criterion and how the in-process runner ends a
lost flight (octo_common/loss.py, sim_bridge/offline.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from octo_common import metrics
from octo_common.loss import LossMonitor, loss_of_vehicle, tilt_deg
from octo_common.metrics import flight_metrics
from octo_common.params import LimitParams
from octo_common.scenario import FaultEvent, Scenario, SetpointChange
from sim_bridge.offline import fly

LIMITS = LimitParams(lost_tilt_deg=60.0, lost_altitude_error_m=5.0)


def state(z=-10.0, phi=0.0, theta=0.0):
    return (0.0, 0.0, z, phi, theta, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_within_the_limits_is_not_lost():
    assert loss_of_vehicle(1.0, state(), -10.0, LIMITS) is None
    assert loss_of_vehicle(1.0, state(z=-14.9, phi=0.5), -10.0, LIMITS) is None


def test_tilt_altitude_and_non_finite():
    # 45 deg of roll and 45 of pitch tilt the thrust axis by 60 deg: at the limit, not over
    assert tilt_deg(math.radians(45), math.radians(45)) == pytest.approx(60.0, abs=1e-9)
    loss = loss_of_vehicle(3.0, state(phi=math.radians(61)), -10.0, LIMITS)
    assert loss.kind == "tilt" and loss.reason.startswith("tilt 61.0 deg > 60 at t=3.000")
    loss = loss_of_vehicle(4.0, state(z=-4.0), -10.0, LIMITS)
    assert loss.kind == "altitude error" and "6.00 m > 5" in loss.reason
    loss = loss_of_vehicle(5.0, state(z=math.nan), -10.0, LIMITS)
    assert loss.kind == "not finite"


def test_monitor_latches_the_first_loss():
    monitor = LossMonitor(LIMITS)
    assert monitor.check(0.0, state(), -10.0) is None and not monitor.lost
    first = monitor.check(1.0, state(z=-3.0), -10.0)
    assert monitor.lost and first.t == 1.0
    assert monitor.check(2.0, state(phi=2.0), -10.0) is first


def test_agrees_with_the_log_criterion_row_for_row():
    rng = np.random.default_rng(2)
    n = 400
    log = {"t": np.arange(n) * 0.01, "phi": rng.normal(0, 0.7, n), "theta": rng.normal(0, 0.7, n),
           "z": rng.normal(-10, 3, n), "z_ref": np.full(n, -10.0)}
    lost, reason, t = metrics.loss_of_vehicle(log, 60.0, 5.0)
    monitor = LossMonitor(LIMITS)
    for k in range(n):
        s = (0.0, 0.0, log["z"][k], log["phi"][k], log["theta"][k]) + (0.0,) * 7
        if monitor.check(log["t"][k], s, log["z_ref"][k]):
            break
    assert lost and monitor.lost
    assert monitor.loss.t == t and monitor.loss.reason == reason


def no_hover_scenario(duration=3.0):
    """Hovering at 10 m when rotors 1-4 fail: no hover is left (SPEC §13)."""
    return Scenario("test/r1234", None, "rotors 1-4 fail", duration, "paper", 1,
                    (SetpointChange(0.0, {"z": -10.0}),),
                    tuple(FaultEvent(0.5, r, "effectiveness", 0.0) for r in (1, 2, 3, 4)),
                    initial_position=(0.0, 0.0, -10.0))


def test_without_a_ground_the_flight_ends_at_the_loss(paper_params):
    flight = fly(no_hover_scenario(), paper_params)
    assert flight.lost and flight.loss.kind == "tilt"
    assert flight.log["t"][-1] == pytest.approx(flight.loss.t)
    assert flight.steps < 3.0 * 400
    m = flight_metrics(flight, paper_params)
    assert m["lost"] is True and m["lost_reason"] == flight.loss.reason
    assert m["impact_speed_mps"] is None
    assert all(np.all(np.isfinite(flight.log[c])) for c in flight.log)


def test_with_a_ground_the_vehicle_falls_hits_and_stays(paper_params):
    params = dataclasses.replace(paper_params,
                                 plant=dataclasses.replace(paper_params.plant, ground=True))
    flight = fly(no_hover_scenario(duration=6.0), params)
    assert flight.lost
    log = flight.log
    after = log["t"] > flight.loss.t + 1e-9
    # flight termination: every motor commanded off after the loss
    cmd = np.column_stack([log[f"omega_cmd{i}"] for i in range(1, 9)])
    assert np.all(cmd[after] == 0.0)
    assert flight.final_state[2] == 0.0                        # on the ground
    assert flight.impact_speed is not None
    # it fell (about) the 10 m: v^2 ~ 2 g h, no faster than a free fall from rest
    assert 8.0 < flight.impact_speed < math.sqrt(2 * 9.8 * 10.0) + 3.0
    assert log["t"][-1] < 6.0 - 0.5                              # ended at the impact
    m = flight_metrics(flight, params)
    assert m["lost"] is True and m["impact_speed_mps"] == flight.impact_speed


def test_the_ground_contact_notice_reads_back():
    """The simulator's line and what octo-sitl reads from its output: the last contact."""
    from octo_common.loss import ground_contact_notice, ground_contact_speed

    lines = ["armed", "[sim] " + ground_contact_notice(0.41, 3.0), "noise",
             ground_contact_notice(5.2345, 7.25), "ground contact at garbage"]
    assert ground_contact_speed(lines) == pytest.approx(5.2345, abs=5e-4)
    assert ground_contact_speed(["nothing here"]) is None
