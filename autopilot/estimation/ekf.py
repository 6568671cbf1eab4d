"""An error-state extended Kalman filter for the octorotor: attitude, velocity, position
and sensor biases from the IMU, GPS, barometer and magnetometer.

Pure computation: no clocks, sockets, threads or globals.  The caller hands each
sample (:mod:`octo_common.sensor_samples`) with its time stamp, in time order, to
:meth:`Ekf.handle`; :meth:`Ekf.output` is the state the controller flies on, the
12-vector ``[x y z phi theta psi vx vy vz p q r]`` (NED, ZYX Euler, FRD rates) of the
truth it replaces.

States, after PX4's EKF2 as far as they serve here (nominal / error state):

- attitude quaternion body -> NED (error: a rotation vector in the body frame, 3),
- NED velocity (3) and NED position (3),
- gyro bias (rad/s; EKF2 keeps the same as a delta-angle bias) (3),
- accelerometer bias (m/s^2; EKF2: delta-velocity bias) (3),
- barometer offset (m): EKF2 estimates it apart, in its height-sensor bias
  estimator; here it is the 16th error state.

Left out, and why: the Earth and body magnetic field states of EKF2's 3-axis fusion
(6 states): the simulated magnetometer is calibrated (no hard iron) and the site's
field is known (``mag_declination_deg`` etc., what EKF2 looks up in its WMM tables),
so the field is fused against that known vector instead; wind (no airspeed or drag
fusion: the plant has no aerodynamic drag); terrain and range finder (no such
sensor); optical flow and external vision; EKF2's delayed time horizon (:mod:`.gps_fusion`
says what stands in for it).

The parts, one module each: :mod:`.error_state` (the nominal state, the covariance, the
IMU prediction and the measurement updates), :mod:`.gps_fusion` (the fix, the origin,
the delay buffer, the GPS's fusions and timers), :mod:`.baro_fusion`,
:mod:`.mag_fusion` and :mod:`.output_smoothing` (the position and velocity handed on,
each fusion's correction fed in over ``output_tau_*_s`` as EKF2's output predictor
does).  This module composes them: it takes the samples, refuses the bad
ones, aligns the attitude, schedules the fusions and reports the status.

At most one fusion runs per IMU sample (control period): a baro or GPS fusion that
finds the period taken waits, in order, for the next ones (GPS velocity and position
are two fusions; the magnetometer mean takes a free period).  That bounds the cost of
the costliest control period; the wait is a few milliseconds, and a GPS fusion looks
its past state up by the measurement's own time.

Every fusion has an innovation gate (N-sigma test ratio, ``innovation^2 / (gate^2 S)``
as EKF2's ``*_GATE``); rejections are counted.  A sample with a NaN or infinite field,
a time stamp not after the last one of its sensor (or far in its future), or a GPS
without a usable fix is refused and counted; nothing raises.  A GPS position that is
rejected for ``gps_reset_timeout_s`` in a row resets the position to the GPS (a jump
that stays).

Status: :meth:`Ekf.status` gives the flags an autopilot turns into ESTIMATOR_STATUS
``flags`` (MAVLink ``ESTIMATOR_STATUS_FLAGS``), the SYS_STATUS AHRS health bit and
pre-arm refusals (``estimator not converged: ...``), with the test ratios, the
accuracies and the counters.

The body rates handed on are the last gyro reading minus the estimated bias,
unfiltered by default (``rate_filter_hz`` 0): the IMU noise on them (0.004 rad/s at
400 Hz) is far below what moves the sliding-mode controller, and a filter would add
phase lag to the inner loop.

Owns: the sample intake (finite values, time guards), the alignment, the fusion
schedule and the status.
Must not: read files, clocks or sockets, nor know where its samples come from (a
simulator or a link): it takes typed samples and returns numbers.
"""



from __future__ import annotations

import math
from collections import deque

import numpy as np

from autopilot.estimation.baro_fusion import BaroFusion
from autopilot.estimation.error_state import BA, BB, BG, N_STATES, POS, TH, VEL, ErrorState
from autopilot.estimation.gps_fusion import GpsFusion
from autopilot.estimation.mag_fusion import MagFusion
from autopilot.estimation.output_smoothing import OutputSmoothing
from autopilot.estimation.params import EkfParams
from autopilot.estimation.status import (
    COUNTER_NAMES,
    ESTIMATOR_ACCEL_ERROR,
    ESTIMATOR_ATTITUDE,
    ESTIMATOR_CONST_POS_MODE,
    ESTIMATOR_GPS_GLITCH,
    ESTIMATOR_POS_HORIZ_ABS,
    ESTIMATOR_POS_HORIZ_REL,
    ESTIMATOR_POS_VERT_ABS,
    ESTIMATOR_PRED_POS_HORIZ_ABS,
    ESTIMATOR_PRED_POS_HORIZ_REL,
    ESTIMATOR_VELOCITY_HORIZ,
    ESTIMATOR_VELOCITY_VERT,
    EstimatorStatus,
)
from autopilot.estimation.time_guard import TimeGuard
from octo_common.attitude import euler_to_quaternion
from octo_common.hil import Home
from octo_common.sensor_samples import (
    BaroSample,
    GpsSample,
    ImuSample,
    MagSample,
    all_finite,
)

#: A GPS glitch or an IMU error stays flagged this long after the last one (s).
FLAG_HOLD_S = 1.0
#: The counters this module keeps (the fusions count their own rejections).
_INTAKE_COUNTERS = ("imu_nan", "imu_time_rejected", "imu_gaps", "mag_nan",
                    "mag_time_rejected", "baro_nan", "baro_time_rejected", "gps_nan",
                    "gps_time_rejected", "gps_quality_rejected", "time_resyncs",
                    "fusions_dropped")


class Ekf:
    """The filter.  ``gravity`` is the vehicle's g (m/s^2); ``origin`` the geodetic
    origin of the local NED frame (None: the first usable GPS position, as PX4)."""

    def __init__(self, params: EkfParams, gravity: float, origin: Home | None = None):
        self.params = params
        self.state = ErrorState(params, gravity)
        self.gps = GpsFusion(params, origin)
        self.baro = BaroFusion(params)
        self.mag = MagFusion(params)
        self.smoothing = OutputSmoothing(params.output_tau_pos_s, params.output_tau_vel_s)
        # time
        jump = round(params.max_time_jump_s * 1e6)
        self._guards = {k: TimeGuard(jump) for k in ("imu", "mag", "baro", "gps")}
        self.time_usec = 0
        # alignment
        self.aligned = False
        self._acc_sum = [0.0, 0.0, 0.0]
        self._acc_n = 0
        self._last_mag: tuple | None = None
        self._imu_error_us: int | None = None
        self._intake = dict.fromkeys(_INTAKE_COUNTERS, 0)
        # one fusion per IMU period
        self._slot_used = False
        self._deferred: deque = deque(maxlen=16)

    @property
    def origin(self) -> Home | None:
        return self.gps.origin

    @property
    def counters(self) -> dict:
        """Every counter of :data:`COUNTER_NAMES`: refused samples and rejected fusions."""
        counts = {**self._intake, **self.gps.counts, "mag_rejected": self.mag.rejected,
                  "baro_rejected": self.baro.rejected}
        return {name: counts[name] for name in COUNTER_NAMES}

    @property
    def fused(self) -> dict:
        """The accepted fusions, by measurement."""
        return {"mag": self.mag.fused, "baro": self.baro.fused, **self.gps.fused}

    def last_sample_time(self, kind: str) -> int | None:
        """The time stamp of the last sample of ``kind`` (imu, mag, baro, gps) taken."""
        return self._guards[kind].last

    # ================================================================ input

    def handle(self, sample) -> bool:
        """Take one sample of any kind; True when it was used."""
        if isinstance(sample, ImuSample):
            return self.handle_imu(sample)
        if isinstance(sample, MagSample):
            return self.handle_mag(sample)
        if isinstance(sample, BaroSample):
            return self.handle_baro(sample)
        if isinstance(sample, GpsSample):
            return self.handle_gps(sample)
        raise TypeError(f"not a sensor sample: {type(sample).__name__}")

    def _time_ok(self, kind: str, t) -> bool:
        try:
            t = int(t)
        except (TypeError, ValueError, OverflowError):
            self._intake[f"{kind}_time_rejected"] += 1
            return False
        ok, resync = self._guards[kind].accept(t)
        if resync:
            self._intake["time_resyncs"] += 1
        if not ok:
            self._intake[f"{kind}_time_rejected"] += 1
        return ok

    def _finite(self, kind: str, s) -> bool:
        if all_finite(s[1:]) and all_finite((s.time_usec,)):
            return True
        self._intake[f"{kind}_nan"] += 1
        return False

    def handle_imu(self, s: ImuSample) -> bool:
        if not self._finite("imu", s):
            self._imu_error_us = self.time_usec
            return False
        last = self._guards["imu"].last
        if not self._time_ok("imu", s.time_usec):
            return False
        if not self.aligned:
            self.time_usec = s.time_usec
            self._align_step(s)
            return True
        dt = (s.time_usec - last) * 1e-6 if last is not None else 0.0
        if dt > self.params.imu_max_dt_s:
            self._intake["imu_gaps"] += 1
            dt = self.params.imu_max_dt_s
        self.time_usec = s.time_usec
        self.smoothing.advance(self.state, dt)
        self.state.predict(s, dt)
        if dt > 0.0:
            self.gps.record(self.time_usec, self.state)
        # one fusion per IMU period: a waiting baro or GPS job first, else the magnetometer
        self._slot_used = False
        if self._deferred:
            self._slot_used = True
            self._deferred.popleft()()
        elif self.mag.due(s.time_usec):
            self._slot_used = True
            self.mag.fuse_mean(self.state, s.time_usec)
        return True

    def _schedule(self, job) -> None:
        """Run a fusion now if this IMU period has not had one, else after a later IMU
        sample (one fusion per period bounds the filter's cost per control period; a
        job waits at most a few periods, and a GPS job looks its state up by the
        measurement's time, so the wait does not bias it)."""
        if self._slot_used:
            if len(self._deferred) == self._deferred.maxlen:
                self._intake["fusions_dropped"] += 1
            self._deferred.append(job)
        else:
            self._slot_used = True
            job()

    # ============================================================ alignment

    def _align_step(self, s: ImuSample) -> None:
        a = self._acc_sum
        a[0] += s.xacc
        a[1] += s.yacc
        a[2] += s.zacc
        self._acc_n += 1
        self.state.hold_rates(s.xgyro, s.ygyro, s.zgyro)
        if self._acc_n < self.params.align_samples or self._last_mag is None:
            return
        fx, fy, fz = (v / self._acc_n for v in a)
        phi = math.atan2(-fy, -fz)
        theta = math.atan2(fx, math.hypot(fy, fz))
        psi = self.mag.heading(self._last_mag, phi, theta)
        p = self.params
        var = np.zeros(N_STATES)
        var[TH:TH + 2] = math.radians(p.initial_tilt_std_deg) ** 2
        var[TH + 2] = math.radians(p.initial_yaw_std_deg) ** 2
        var[VEL:VEL + 3] = p.initial_velocity_std_m_s ** 2
        var[POS:POS + 3] = p.initial_position_std_m ** 2
        var[BG:BG + 3] = p.initial_gyro_bias_std_rad_s ** 2
        var[BA:BA + 3] = p.initial_accel_bias_std_m_s2 ** 2
        var[BB] = p.initial_baro_bias_std_m ** 2
        h = self.baro.last_height
        self.state.initialise(euler_to_quaternion(phi, theta, psi), var,
                              None if h is None else -h)
        self.aligned = True

    # ============================================================ the sensors

    def handle_mag(self, s: MagSample) -> bool:
        if not self._finite("mag", s) or not self._time_ok("mag", s.time_usec):
            return False
        self._last_mag = (s.xmag, s.ymag, s.zmag)
        if self.aligned:        # averaged, fused in a later IMU period (handle_imu)
            self.mag.add(self._last_mag, self.state.q)
        return True

    def handle_baro(self, s: BaroSample) -> bool:
        if not self._finite("baro", s) or not self._time_ok("baro", s.time_usec):
            return False
        origin = self.gps.origin
        height = self.baro.height(s.pressure_alt, origin.alt_m if origin is not None else 0.0)
        if not self.aligned:
            return True
        self._schedule(lambda: self.baro.fuse(self.state, height))
        return True

    def handle_gps(self, s: GpsSample) -> bool:
        if not self._finite("gps", s) or not self._time_ok("gps", s.time_usec):
            return False
        gps = self.gps
        if not gps.usable(s):
            self._intake["gps_quality_rejected"] += 1
            return False
        if not self.aligned:
            return False
        if gps.take_origin(s):
            self.baro.origin_moved(gps.origin.alt_m)
        m = gps.measurement(s)
        if not gps.aiding:
            gps.start_aiding(self.state, m)
            h = self.baro.last_height
            if h is not None:
                self.state.baro_offset = h + self.state.pos[2]
            return True
        self._schedule(lambda: gps.fuse_velocity(self.state, m))
        self._schedule(lambda: gps.fuse_position(self.state, m))
        return True

    # =============================================================== output

    def output(self) -> tuple:
        """``(x, y, z, phi, theta, psi, vx, vy, vz, p, q, r)`` at the last IMU sample, the
        position and velocity through :mod:`.output_smoothing`."""
        return self.smoothing.apply(self.state.output(), self.state)

    def horizontal_position_ok(self) -> bool:
        """The GPS position fused within ``gps_timeout_s`` and the horizontal position std
        within ``converged_position_std_m``, the attitude aligned and the state finite:
        good enough to hold a position (cheap: for every control period; the same as
        :attr:`EstimatorStatus.horizontal_position_ok`)."""
        p = self.params
        t = self.gps.position_fused_us
        if not self.aligned or t is None or (self.time_usec - t) * 1e-6 > p.gps_timeout_s:
            return False
        state = self.state
        if (max(state.variance(POS), state.variance(POS + 1))
                > p.converged_position_std_m ** 2):
            return False
        return all(math.isfinite(v) for v in self.output())

    def status(self) -> EstimatorStatus:
        p = self.params
        now = self.time_usec
        state, gps = self.state, self.gps
        std = state.std
        tilt = math.degrees(max(std(TH), std(TH + 1)))
        yaw = math.degrees(std(TH + 2))
        vel_acc = max(std(VEL + i) for i in range(3))
        pos_h = max(std(POS), std(POS + 1))
        pos_v = std(POS + 2)
        gb = max(std(BG + i) for i in range(3))
        gps_fresh = gps.fresh(now, gps.last_fused_us)
        pos_fresh = gps.fresh(now, gps.position_fused_us)
        gps_good_for = (0.0 if gps.good_since_us is None
                        else (now - gps.good_since_us) * 1e-6)
        ratios = {**gps.test_ratios, "baro": self.baro.test_ratio,
                  "heading": self.mag.test_ratio}
        reasons = []
        if not self.aligned:
            reasons.append("attitude not aligned")
        else:
            for name in ("vel", "pos_horiz", "pos_vert", "baro", "heading"):
                ratio = ratios[name]
                if ratio > p.prearm_max_test_ratio:
                    reasons.append(f"{name} test ratio {ratio:.2f} > "
                                   f"{p.prearm_max_test_ratio:g}")
            if gb > p.converged_gyro_bias_std_rad_s:
                reasons.append(f"gyro bias std {gb:.4f} rad/s > "
                               f"{p.converged_gyro_bias_std_rad_s:g}")
        if not gps.aiding or not gps_fresh:
            reasons.append("no GPS")
        else:
            if gps_good_for < p.gps_min_fused_s:
                reasons.append(f"GPS good for {gps_good_for:.1f} s < {p.gps_min_fused_s:g}")
            if vel_acc > p.converged_velocity_std_m_s:
                reasons.append(f"velocity std {vel_acc:.2f} m/s > "
                               f"{p.converged_velocity_std_m_s:g}")
            if pos_h > p.converged_position_std_m:
                reasons.append(f"position std {pos_h:.2f} m > {p.converged_position_std_m:g}")
        finite = all(math.isfinite(v) for v in self.output())
        if not finite:
            reasons.append("state not finite")
        attitude_ok = self.aligned and finite
        flags = 0
        if attitude_ok:
            flags |= ESTIMATOR_ATTITUDE
            if gps_fresh:
                flags |= ESTIMATOR_VELOCITY_HORIZ | ESTIMATOR_VELOCITY_VERT
            if pos_fresh:
                flags |= (ESTIMATOR_POS_HORIZ_REL | ESTIMATOR_POS_HORIZ_ABS
                          | ESTIMATOR_PRED_POS_HORIZ_REL | ESTIMATOR_PRED_POS_HORIZ_ABS)
            if not gps_fresh:
                flags |= ESTIMATOR_CONST_POS_MODE
            flags |= ESTIMATOR_POS_VERT_ABS
        if gps.glitch_us is not None and (now - gps.glitch_us) * 1e-6 <= FLAG_HOLD_S:
            flags |= ESTIMATOR_GPS_GLITCH
        if self._imu_error_us is not None and (now - self._imu_error_us) * 1e-6 <= FLAG_HOLD_S:
            flags |= ESTIMATOR_ACCEL_ERROR
        return EstimatorStatus(
            time_usec=now, aligned=self.aligned, gps_aiding=gps.aiding and gps_fresh,
            converged=not reasons, not_converged=tuple(reasons), flags=flags,
            ahrs_healthy=attitude_ok,
            vel_ratio=ratios["vel"], pos_horiz_ratio=ratios["pos_horiz"],
            pos_vert_ratio=max(ratios["pos_vert"], ratios["baro"]),
            mag_ratio=ratios["heading"], baro_ratio=ratios["baro"],
            horizontal_position_ok=self.horizontal_position_ok(),
            pos_horiz_accuracy=pos_h,
            pos_vert_accuracy=pos_v, vel_accuracy=vel_acc, tilt_std_deg=tilt, yaw_std_deg=yaw,
            gyro_bias=tuple(state.bg), accel_bias=tuple(state.ba),
            baro_offset_m=state.baro_offset, counters=self.counters)
