"""The batched core and plant against the scalar ones: whole closed-loop flights, flight
by flight and period by period."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from autopilot.control.batch_core import BatchedFlightCore
from autopilot.control.core import FlightCore
from octo_common.flight_log import AUTHORITY_CODES
from octo_common.params import load_params
from octo_common.scenario import FaultEvent, load_scenario
from sim_bridge.batch.plant import BatchedPlant
from sim_bridge.plant import OctorotorPlant

#: Each flight's faults (rotor, effectiveness) at FAULT_T: none, the paper's Fig. 4 set,
#: half of two rotors, one rotor, and the pair 1+2, which leaves no hover with yaw held
#: (the flight gives yaw up and is handed over to its scalar core).
FAULT_SETS = [(), ((2, 0.0), (4, 0.0), (6, 0.0), (8, 0.0)), ((1, 0.5), (3, 0.5)),
              ((5, 0.0),), ((1, 0.0), (2, 0.0))]
FAULT_T = 3.0


def fly_both(profile: str, seconds: float, yaw_free: bool = True):
    params = load_params(profile=profile)
    if not yaw_free:
        params = replace(params, controller=replace(
            params.controller, yaw_free=replace(params.controller.yaw_free, enabled=False)))
    period = params.controller.period_s
    reference = load_scenario("paper/r2468").reference
    n = len(FAULT_SETS)
    seeds = [11 + j for j in range(n)]
    vehicle, plant_params = params.plant_vehicle, params.plant
    scalar_plants = [OctorotorPlant(vehicle, plant_params, seed=s) for s in seeds]
    scalar_cores = [FlightCore(params.vehicle, params.controller) for _ in range(n)]
    for pl, core in zip(scalar_plants, scalar_cores):
        core.engage(pl.state, previous_command=pl.omega)
    plant = BatchedPlant(vehicle, plant_params, seeds)
    batch = BatchedFlightCore(params.vehicle, params.controller, n)
    batch.engage(plant.X, previous_command=plant.omega)
    handed: dict = {}
    authorities = set()
    for k in range(int(round(seconds / period))):
        t = k * period
        if abs(t - FAULT_T) < 1e-9:
            for j, faults in enumerate(FAULT_SETS):
                for rotor, w in faults:
                    fault = FaultEvent(t, rotor, "effectiveness", w)
                    plant.apply_fault(j, fault)
                    scalar_plants[j].apply_fault(fault)
        ref = reference.at(t)
        meas = plant.measured_rotor_speeds()
        out = batch.step(plant.X, meas, ref, period)
        cmd = out.omega_cmd.copy()
        for j in np.nonzero(out.yaw_free)[0]:
            if j not in handed:
                handed[j] = batch.scalar_core(j)
                o = handed[j].fly_period(tuple(plant.X[:, j]), tuple(meas[:, j]), ref, period,
                                         tuple(out.w_est[:, j]), batch.handed_over[j])
            else:
                o = handed[j].step(tuple(plant.X[:, j]), tuple(meas[:, j]), ref, period)
            cmd[:, j] = o.omega_cmd
        plant.advance(cmd, period)
        for j, (pl, core) in enumerate(zip(scalar_plants, scalar_cores)):
            o = core.step(pl.state, pl.measured_rotor_speeds(), ref, period)
            if j not in handed:
                assert_allclose(out.omega_cmd[:, j], o.omega_cmd, rtol=0, atol=1e-9)
                assert_allclose(out.nu[:, j], o.nu, rtol=0, atol=1e-9)
                assert_allclose(out.w_est[:, j], o.w_est, rtol=0, atol=1e-12)
                assert AUTHORITY_CODES[o.authority] == out.authority[j]
                assert bool(out.saturated[j]) == o.saturated
                authorities.add(o.authority)
            pl.advance(o.omega_cmd, period)
        for j, pl in enumerate(scalar_plants):
            assert_allclose(plant.X[:, j], pl.state, rtol=0, atol=1e-9, err_msg=f"{t} {j}")
    return plant, batch, handed, scalar_cores, authorities, out


@pytest.mark.parametrize("profile", ["paper", "realistic"])
def test_batched_flights_are_the_scalar_flights(profile):
    """Each flight of a batch within 1e-9 (m, rad, rad/s) of the same flight flown alone,
    at every period, through the climb, the faults, their detection by the FDI and the
    hand-over of a flight that gives yaw up."""
    plant, batch, handed, scalar_cores, authorities, _ = fly_both(profile, 6.0)
    assert list(handed) == [4]                           # 1+2: yaw given up, flown alone
    assert handed[4].mode == "yaw_free" and scalar_cores[4].mode == "yaw_free"
    assert np.min(batch.fdi.w[[1, 3, 5, 7], 1]) < 0.01   # the FDI saw Fig. 4's set fail
    assert batch.fdi.changes[0] == 0                     # and no change in the healthy one
    assert authorities == {"full"}
    # every flight on its climb, behind the 1 m/s ramp (6 m at 6 s) by the prefilter's lag
    assert np.all((-plant.X[2] > 4.5) & (-plant.X[2] < 6.0))


def test_without_yaw_free_flight_the_guard_changes_authority_in_the_batch():
    """With yaw-free flight off, the pair 1+2 stays in the batch: eq. 42's guard gives
    yaw up (authority ``no_yaw``), as the scalar allocator does, to 1e-9."""
    _, _, handed, _, authorities, last = fly_both("paper", 4.0, yaw_free=False)
    assert handed == {} and authorities == {"full", "no_yaw"}
    assert last.authority[4] == AUTHORITY_CODES["no_yaw"]


def test_the_batched_core_refuses_what_it_does_not_fly():
    params = load_params(profile="paper")
    controller = replace(params.controller, allocation=replace(params.controller.allocation,
                                                               method="constrained"))
    with pytest.raises(ValueError, match="pseudo_inverse"):
        BatchedFlightCore(params.vehicle, controller, 2)
