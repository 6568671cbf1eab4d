"""The offline runner's sensor -> estimator chain: simulated sensors read the plant, the
EKF turns their samples into the state the controller flies on.

:func:`estimation_for` builds it for a flight when ``estimator.yaml`` (or the profile)
says ``ekf``, and returns None for ``truth``.  Before the flight the vehicle rests
while the sensors and the estimator run (:meth:`OnboardEstimation.align`), as an
autopilot waits for its estimator before it arms; the sensor clock runs from the
start of that alignment, the flight's from the end of it.

This is the sequence of a lockstep flight through both processes: the estimator's
status is looked at after every control period's samples, and the flight starts in the
period in which it first says converged (the controller arms on that state and flies
its first period on it); the samples reach the estimator as the simulator link carries
them (:func:`octo_common.hil.as_transmitted`: float32 IMU, magnetometer and barometer
values, the GPS in its message's integers).

This module wires existing parts together: no sensor model, no filter math, no I/O
beyond reading the parameter files once.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from autopilot.estimation.ekf import Ekf
from autopilot.estimation.params import EstimatorParams, load_estimator_params
from autopilot.estimation.status import EstimatorStatus
from octo_common.hil import Home, as_transmitted
from octo_common.params import Params
from octo_common.sitl_config import load_sitl
from sim_bridge.sensor_params import SensorParams, load_sensor_params
from sim_bridge.sensors import SensorSuite, truth_of

#: The longest pre-flight alignment before the flight starts unconverged (s).
MAX_ALIGNMENT_S = 60.0


@dataclass
class AlignmentResult:
    seconds: float
    status: EstimatorStatus


class OnboardEstimation:
    def __init__(self, params: Params, seed: int, sensors: SensorParams,
                 estimator: EstimatorParams, home: Home):
        self.sensors = SensorSuite(sensors, home, seed)
        self.ekf = Ekf(estimator.ekf, params.vehicle.g, origin=home)
        self.period_s = params.controller.period_s
        self.offset_s = 0.0
        self.samples = 0
        self.alignment: AlignmentResult | None = None
        self._fed_k: int | None = None        # the last sensor period fed
        self.offset_k = 0

    def _feed(self, k: int, plant) -> None:
        """The samples of sensor period ``k`` (time ``k * period``), once."""
        if self._fed_k is not None and k <= self._fed_k:
            return
        self._fed_k = k
        for sample in as_transmitted(self.sensors.sample(k * self.period_s, truth_of(plant))):
            self.ekf.handle(sample)
            self.samples += 1

    def align(self, plant, max_s: float = MAX_ALIGNMENT_S) -> AlignmentResult:
        """Run the sensors on the resting plant (not advanced) until the estimator has
        converged (looked at after every period) or ``max_s`` has passed; the flight's
        time 0 is the period it converged in."""
        limit = max(1, round(max_s / self.period_s))
        k = 0
        while True:
            self._feed(k, plant)
            if self.ekf.status().converged or k + 1 >= limit:
                break
            k += 1
        self.offset_k = k
        self.offset_s = k * self.period_s
        self.alignment = AlignmentResult(self.offset_s, self.ekf.status())
        return self.alignment

    def step(self, t: float, plant) -> tuple:
        """Feed what the sensors deliver at flight time ``t`` and return the estimate."""
        self._feed(self.offset_k + round(t / self.period_s), plant)
        return self.ekf.output()


def estimation_for(params: Params, seed: int) -> OnboardEstimation | None:
    """The chain for a flight with these parameters, or None when it flies on truth."""
    estimator = load_estimator_params(params)
    if estimator.source != "ekf":
        return None
    sitl = load_sitl(params.source)
    home = Home(sitl.home_lat_deg, sitl.home_lon_deg, sitl.home_alt_m)
    sensors = load_sensor_params(params)
    # The estimator is configured for the receiver it is given, as a PX4 user sets
    # EKF2_GPS_DELAY for theirs (the ideal sensors have no latency).
    estimator = dataclasses.replace(
        estimator, ekf=dataclasses.replace(estimator.ekf, gps_delay_s=sensors.gps.latency_s))
    return OnboardEstimation(params, seed, sensors, estimator, home)
