"""The estimator: the state the flight stack flies on.

With ``estimator: truth`` (``params/estimator.yaml``; every profile but
``realistic_ekf``) that is the simulator's state as it came (:attr:`Estimator.sample` is
the simulator link's sample itself: nothing is computed, nothing changes).  With
``ekf`` the simulator link hands over the sensor samples of each new state datagram
(HIL_SENSOR, HIL_GPS) and :class:`autopilot.estimation.ekf.Ekf` turns them into the
state: :attr:`Estimator.sample` is the simulator's sample with the estimate in place of
the ground truth (the time and the ESC-measured rotor speeds stay; latitude, longitude
and altitude are the estimate's), so that the commander, flight control and the
telemetry all see what a vehicle knows of itself.

It also says what it knows of its sensors: the last sample of each kind, whether each
sensor delivers (fresh and finite) and is believed (the estimator's innovation test
passes), the estimator's status (:meth:`Ekf.status`, cached for one EKF time stamp),
the pre-arm refusal (``estimator not converged: ...``), and whether the horizontal
position is good enough to hold a position: the GPS position fused within the EKF's
``gps_timeout_s`` with a small enough std (:attr:`EstimatorStatus.horizontal_position_ok`),
once the estimator has converged since it started (before that, nothing it says about
the position is trusted; a glitch rejected by its gate does not take it away).

The GPS delay of the filter is ``ekf.gps_delay_s`` of ``estimator.yaml`` (PX4's
``EKF2_GPS_DELAY``): it must match the receiver's latency, as a PX4 user sets it for
theirs (0.12 s, ``sensors.yaml``).

Owns: the EKF, the samples it took, its status, the state the flight stack flies on.
Must not: talk to a link, decide to arm, fly or fail safe (the commander reads it), or
know where the samples come from.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

from autopilot.estimation.ekf import Ekf
from autopilot.estimation.params import EkfParams, load_estimator_params
from autopilot.estimation.status import EstimatorStatus
from octo_common.hil import Home, StateSample, ned_to_global
from octo_common.params import Params
from octo_common.sensor_samples import BaroSample, GpsSample, ImuSample, MagSample

#: A sensor whose last sample is older than this (s, simulation time) is not delivering.
IMU_TIMEOUT_S = 0.1
MAG_TIMEOUT_S = 0.5
BARO_TIMEOUT_S = 0.5
GPS_TIMEOUT_S = 1.0


def _finite(values) -> bool:
    try:
        return all(math.isfinite(v) for v in values)
    except TypeError:
        return False


@dataclass(frozen=True)
class SensorReport:
    """What the estimator knows of its sensors, for the telemetry: the last sample of
    each kind (None: none yet) and each sensor's health (delivering finite samples, and
    for the magnetometer, barometer and GPS believed by the estimator)."""

    imu: ImuSample | None
    mag: MagSample | None
    baro: BaroSample | None
    gps: GpsSample | None
    gyro_ok: bool
    accel_ok: bool
    mag_ok: bool
    baro_ok: bool
    gps_ok: bool                  # the horizontal position is good (GPS fused)
    gps_fresh: bool               # the receiver delivers
    ahrs_ok: bool


class Estimator:
    def __init__(self, params: Params, home: Home,
                 truth: Callable[[], StateSample | None]):
        est = load_estimator_params(params)
        self.source = est.source
        self.ekf_params: EkfParams = est.ekf
        self.home = home
        self.gravity = params.vehicle.g
        self._truth = truth
        self.ekf: Ekf | None = None
        self._sample: StateSample | None = None
        self._status: EstimatorStatus | None = None
        self._last: dict = {}
        self.samples_taken = 0
        self.resets = 0
        self._converged_once = False
        if self.active:
            self.reset()
            self.resets = 0

    @property
    def active(self) -> bool:
        """True when the flight stack flies on the EKF (estimator ``ekf``)."""
        return self.source == "ekf"

    def reset(self) -> None:
        """A new filter (a reboot, a restarted simulator): not aligned, no GPS."""
        self.ekf = Ekf(self.ekf_params, self.gravity, origin=self.home)
        self._sample = None
        self._status = None
        self._last = {}
        self._converged_once = False
        self.resets += 1

    # ----------------------------------------------------------------- input
    def update(self, samples: list) -> None:
        """The sensor samples of the new states (in order), after a new state came."""
        if not self.active:
            return
        ekf = self.ekf
        last = self._last
        for sample in samples:
            ekf.handle(sample)
            last[type(sample)] = sample
        self.samples_taken += len(samples)
        truth = self._truth()
        if truth is None:
            self._sample = None
            return
        x = ekf.output()
        if not _finite(x):
            lat = lon = alt = math.nan
        else:
            lat, lon, alt = ned_to_global(self.home, x[0], x[1], x[2])
        self._sample = dataclasses.replace(truth, state=x, lat_deg=lat, lon_deg=lon,
                                           alt_m=alt)
        self._status = None

    # ---------------------------------------------------------------- output
    @property
    def sample(self) -> StateSample | None:
        """The state to fly on: the simulator's (truth) or the estimate's (ekf)."""
        if not self.active:
            return self._truth()
        if self._truth() is None:
            return None
        return self._sample

    def status(self, max_age_s: float = 0.0) -> EstimatorStatus | None:
        """The EKF's status (None with ``truth``): of its latest sample, or, for the
        telemetry, one at most ``max_age_s`` of estimator time old (a status costs about
        as much as a prediction step)."""
        if not self.active:
            return None
        s = self._status
        if s is None or not 0 <= self.ekf.time_usec - s.time_usec <= max_age_s * 1e6:
            self._status = s = self.ekf.status()
            self._converged_once = self._converged_once or s.converged
        return s

    def prearm_refusal(self) -> str | None:
        """``estimator not converged: ...`` while the EKF has not converged (None: it has,
        or the vehicle flies on the truth)."""
        status = self.status()
        return None if status is None else status.prearm_message()

    def horizontal_position_ok(self) -> bool:
        """The horizontal position is good enough to hold one (always, on the truth)."""
        if not self.active:
            return True
        if not self._converged_once:
            self.status()                    # (converged since? the status says)
        return self._converged_once and self.ekf.horizontal_position_ok()

    def sensor_report(self, max_age_s: float = 0.0) -> SensorReport | None:
        """The sensors' health and last samples for the telemetry (None with ``truth``;
        ``max_age_s``: of the estimator's status, see :meth:`status`)."""
        status = self.status(max_age_s)
        if status is None:
            return None
        truth = self._truth()
        now = truth.time_usec if truth is not None else self.ekf.time_usec
        imu, mag = self._last.get(ImuSample), self._last.get(MagSample)
        baro, gps = self._last.get(BaroSample), self._last.get(GpsSample)

        def fresh(s, timeout):
            return s is not None and 0 <= (now - s.time_usec) * 1e-6 <= timeout

        imu_fresh = fresh(imu, IMU_TIMEOUT_S)
        gate = 1.0
        return SensorReport(
            imu=imu, mag=mag, baro=baro, gps=gps,
            gyro_ok=imu_fresh and _finite(imu[4:7]),
            accel_ok=imu_fresh and _finite(imu[1:4]),
            mag_ok=fresh(mag, MAG_TIMEOUT_S) and _finite(mag[1:]) and status.mag_ratio <= gate,
            baro_ok=(fresh(baro, BARO_TIMEOUT_S) and _finite(baro[1:3])
                     and status.baro_ratio <= gate),
            gps_ok=self.horizontal_position_ok(),
            gps_fresh=fresh(gps, GPS_TIMEOUT_S),
            ahrs_ok=status.ahrs_healthy)

    def stats(self) -> dict:
        """For the statistics JSON: the EKF's counters and fusions."""
        if not self.active:
            return {"source": self.source}
        status = self.status()
        return {"source": self.source, "samples": self.samples_taken, "resets": self.resets,
                "aligned": status.aligned, "converged": status.converged,
                "not_converged": list(status.not_converged), "counters": status.counters,
                "fused": dict(self.ekf.fused)}
