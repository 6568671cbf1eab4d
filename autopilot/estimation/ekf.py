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
sensor); optical flow and external vision; EKF2's delayed time horizon (below).

Prediction on every IMU sample: the quaternion is rotated by the bias-corrected
angular rate, velocity integrates the rotated bias-corrected specific force plus
gravity, position the mean velocity; the covariance with the first-order transition
matrix and PX4's noise conventions (``EKF2_GYR_NOISE`` etc. as per-step std times
dt).

Fusion, sequential scalar updates (no matrix inverse):

- GPS position and velocity.  The GPS delivers data ``gps_delay_s`` old.  PX4 runs its
  filter on a delayed time horizon with an output predictor to bring it to the
  present; that doubles the state work.  Here one filter runs at the present and keeps
  a buffer of its past positions and velocities: the innovation is the measurement
  minus the buffered estimate at the measurement's time (with every correction made
  since then added to it), and the correction is applied to the present state.  This
  neglects how the error moved over the 0.12 s delay (errors here evolve over
  seconds), at the cost of one buffer look-up.
- barometric height, ``-z + offset``;
- magnetometer (``mag_fusion``): ``3axis`` (the default) fuses the three field
  components against the known Earth field rotated into the body; the field's
  direction tells the tilt as well as the heading, which separates a tilt from a
  horizontal accelerometer bias about the axes the field is not along.  ``heading``
  fuses the tilt-compensated heading alone (EKF2's yaw fusion).  The 100 Hz samples
  are averaged and the mean fused at 20 Hz.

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

This module must not read files, clocks or sockets, nor know where its samples come
from (a simulator or a link): it takes typed samples and returns numbers.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from autopilot.estimation.params import EkfParams
from autopilot.estimation.rotations import (
    inverse3,
    quat_multiply_rotvec,
    quat_to_rotation,
    tilt_compensated_heading,
    wrap,
)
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
from octo_common.attitude import euler_to_quaternion, quaternion_to_euler
from octo_common.hil import Home, global_to_ned
from octo_common.sensor_samples import (
    FIX_3D,
    UNKNOWN_ACCURACY,
    BaroSample,
    GpsSample,
    ImuSample,
    MagSample,
    all_finite,
)

N_STATES = 16
TH, VEL, POS, BG, BA, BB = 0, 3, 6, 9, 12, 15

_EYE3 = np.eye(3)
#: A GPS glitch or an IMU error stays flagged this long after the last one (s).
FLAG_HOLD_S = 1.0

class Ekf:
    """The filter.  ``gravity`` is the vehicle's g (m/s^2); ``origin`` the geodetic
    origin of the local NED frame (None: the first usable GPS position, as PX4)."""

    def __init__(self, params: EkfParams, gravity: float, origin: Home | None = None):
        self.params = params
        self.g = float(gravity)
        self.origin = origin
        p = params
        dec, inc = math.radians(p.mag_declination_deg), math.radians(p.mag_inclination_deg)
        self._field_ned = (p.mag_strength_gauss * math.cos(inc) * math.cos(dec),
                           p.mag_strength_gauss * math.cos(inc) * math.sin(dec),
                           p.mag_strength_gauss * math.sin(inc))
        # nominal state
        self.q = [1.0, 0.0, 0.0, 0.0]
        self.v = [0.0, 0.0, 0.0]
        self.pos = [0.0, 0.0, 0.0]
        self.bg = [0.0, 0.0, 0.0]
        self.ba = [0.0, 0.0, 0.0]
        self.baro_offset = 0.0
        self.P = np.zeros((N_STATES, N_STATES))
        self._phi = np.eye(N_STATES)
        idx = [(0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)]
        idx += [(VEL + i, TH + j) for i in range(3) for j in range(3)]
        idx += [(VEL + i, BA + j) for i in range(3) for j in range(3)]
        self._phi_idx = np.array([i * N_STATES + j for i, j in idx])
        self._q_matrix = np.zeros((N_STATES, N_STATES))
        self._phi_dt = None
        self._q_diag = np.zeros(N_STATES)
        self._rates = (0.0, 0.0, 0.0)
        self._rate_filter_hz = p.rate_filter_hz
        # time
        jump = round(p.max_time_jump_s * 1e6)
        self._guards = {k: TimeGuard(jump) for k in ("imu", "mag", "baro", "gps")}
        self.time_usec = 0
        # alignment
        self.aligned = False
        self._acc_sum = [0.0, 0.0, 0.0]
        self._acc_n = 0
        self._last_mag: tuple | None = None
        self._mag_sum = [0.0, 0.0, 0.0]
        self._mag_n = 0
        self._mag_fused_us: int | None = None
        self._last_baro_h: float | None = None
        # GPS aiding
        self.gps_aiding = False
        self._gps_last_fused_us: int | None = None     # GPS velocity or position
        self._gps_pos_fused_us: int | None = None      # GPS position (or a reset to it)
        self._gps_good_since_us: int | None = None
        self._gps_rejected_since_us: int | None = None
        self._gps_glitch_us: int | None = None
        self._imu_error_us: int | None = None
        self._history: deque = deque(maxlen=512)
        self._corr_p = [0.0, 0.0, 0.0]       # every position correction so far, summed
        self._corr_v = [0.0, 0.0, 0.0]
        # innovations and test ratios (latest)
        self.innovations = {"vel": (0.0, 0.0, 0.0), "pos": (0.0, 0.0, 0.0), "baro": 0.0,
                            "heading": 0.0}
        self.test_ratios = {"vel": 0.0, "pos_horiz": 0.0, "pos_vert": 0.0, "baro": 0.0,
                            "heading": 0.0}
        self.counters = dict.fromkeys(COUNTER_NAMES, 0)
        # accepted fusions, by measurement
        self.fused = {"mag": 0, "baro": 0, "gps_vel": 0, "gps_pos": 0}
        self._dx = np.zeros(N_STATES)
        self._updates = 0
        self._slot_used = False
        self._deferred: deque = deque(maxlen=16)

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
            self.counters[f"{kind}_time_rejected"] += 1
            return False
        ok, resync = self._guards[kind].accept(t)
        if resync:
            self.counters["time_resyncs"] += 1
        if not ok:
            self.counters[f"{kind}_time_rejected"] += 1
        return ok

    def handle_imu(self, s: ImuSample) -> bool:
        if not all_finite(s[1:]) or not all_finite((s.time_usec,)):
            self.counters["imu_nan"] += 1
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
            self.counters["imu_gaps"] += 1
            dt = self.params.imu_max_dt_s
        self.time_usec = s.time_usec
        self._predict(s, dt)
        # one fusion per IMU period: a waiting baro or GPS job first, else the magnetometer
        self._slot_used = False
        if self._deferred:
            self._slot_used = True
            self._deferred.popleft()()
        elif self._mag_n and (self._mag_fused_us is None or s.time_usec - self._mag_fused_us
                              >= round(self.params.mag_fusion_period_s * 1e6) - 1):
            self._slot_used = True
            n = self._mag_n
            mean = (self._mag_sum[0] / n, self._mag_sum[1] / n, self._mag_sum[2] / n)
            self._mag_sum = [0.0, 0.0, 0.0]
            self._mag_n = 0
            self._mag_fused_us = s.time_usec
            self._fuse_mag(mean)
        return True

    # ============================================================ alignment

    def _schedule(self, job) -> None:
        """Run a fusion now if this IMU period has not had one, else after a later IMU
        sample (one fusion per period bounds the filter's cost per control period; a
        job waits at most a few periods, and a GPS job looks its state up by the
        measurement's time, so the wait does not bias it)."""
        if self._slot_used:
            if len(self._deferred) == self._deferred.maxlen:
                self.counters["fusions_dropped"] += 1
            self._deferred.append(job)
        else:
            self._slot_used = True
            job()

    def _align_step(self, s: ImuSample) -> None:
        a = self._acc_sum
        a[0] += s.xacc
        a[1] += s.yacc
        a[2] += s.zacc
        self._acc_n += 1
        self._rates = (s.xgyro, s.ygyro, s.zgyro)
        if self._acc_n < self.params.align_samples or self._last_mag is None:
            return
        fx, fy, fz = (v / self._acc_n for v in a)
        phi = math.atan2(-fy, -fz)
        theta = math.atan2(fx, math.hypot(fy, fz))
        psi = self._mag_heading(self._last_mag, phi, theta)
        self.q = list(euler_to_quaternion(phi, theta, psi))
        p = self.params
        var = np.zeros(N_STATES)
        var[TH:TH + 2] = math.radians(p.initial_tilt_std_deg) ** 2
        var[TH + 2] = math.radians(p.initial_yaw_std_deg) ** 2
        var[VEL:VEL + 3] = p.initial_velocity_std_m_s ** 2
        var[POS:POS + 3] = p.initial_position_std_m ** 2
        var[BG:BG + 3] = p.initial_gyro_bias_std_rad_s ** 2
        var[BA:BA + 3] = p.initial_accel_bias_std_m_s2 ** 2
        var[BB] = p.initial_baro_bias_std_m ** 2
        self.P = np.diag(var)
        if self._last_baro_h is not None:
            self.pos[2] = -self._last_baro_h
        self.aligned = True

    def _mag_heading(self, mag: tuple, phi: float, theta: float) -> float:
        return wrap(tilt_compensated_heading(*mag, phi, theta)
                     + math.radians(self.params.mag_declination_deg))

    # ============================================================ prediction

    def _predict(self, s: ImuSample, dt: float) -> None:
        if dt <= 0.0:
            return
        bg, ba = self.bg, self.ba
        wx, wy, wz = s.xgyro - bg[0], s.ygyro - bg[1], s.zgyro - bg[2]
        ax, ay, az = s.xacc - ba[0], s.yacc - ba[1], s.zacc - ba[2]
        self._update_rates(wx, wy, wz, dt)
        R = quat_to_rotation(*self.q)
        # velocity and position (trapezoidal position)
        an = R[0][0] * ax + R[0][1] * ay + R[0][2] * az
        ae = R[1][0] * ax + R[1][1] * ay + R[1][2] * az
        ad = R[2][0] * ax + R[2][1] * ay + R[2][2] * az + self.g
        v, p = self.v, self.pos
        v0 = (v[0], v[1], v[2])
        v[0] += an * dt
        v[1] += ae * dt
        v[2] += ad * dt
        p[0] += 0.5 * (v0[0] + v[0]) * dt
        p[1] += 0.5 * (v0[1] + v[1]) * dt
        p[2] += 0.5 * (v0[2] + v[2]) * dt
        self.q = quat_multiply_rotvec(self.q, wx * dt, wy * dt, wz * dt)
        # covariance: P <- Phi P Phi^T + Q.  The entries of Phi that change every step
        # (-[w x] dt, -R [a x] dt, -R dt) go in with one indexed assignment.
        if dt != self._phi_dt:
            self._set_constant_blocks(dt)
        wxd, wyd, wzd = wx * dt, wy * dt, wz * dt
        r0, r1, r2 = R
        m = -dt
        # -R [a x] dt: column j of R [a x] is R (e_j x a)... written out per element
        self._phi.flat[self._phi_idx] = (
            wzd, -wyd, -wzd, wxd, wyd, -wxd,
            m * (r0[1] * az - r0[2] * ay), m * (r0[2] * ax - r0[0] * az),
            m * (r0[0] * ay - r0[1] * ax),
            m * (r1[1] * az - r1[2] * ay), m * (r1[2] * ax - r1[0] * az),
            m * (r1[0] * ay - r1[1] * ax),
            m * (r2[1] * az - r2[2] * ay), m * (r2[2] * ax - r2[0] * az),
            m * (r2[0] * ay - r2[1] * ax),
            m * r0[0], m * r0[1], m * r0[2], m * r1[0], m * r1[1], m * r1[2],
            m * r2[0], m * r2[1], m * r2[2])
        Phi = self._phi
        P = Phi @ self.P @ Phi.T
        P += self._q_matrix
        self.P = P
        cp, cv = self._corr_p, self._corr_v
        self._history.append((self.time_usec, p[0] - cp[0], p[1] - cp[1], p[2] - cp[2],
                              v[0] - cv[0], v[1] - cv[1], v[2] - cv[2]))

    def _set_constant_blocks(self, dt: float) -> None:
        Phi = self._phi
        for i in range(3):
            Phi[TH + i, BG + i] = -dt
            Phi[POS + i, VEL + i] = dt
        p = self.params
        q = self._q_diag
        q[TH:TH + 3] = (p.gyro_noise_rad_s * dt) ** 2
        q[VEL:VEL + 3] = (p.accel_noise_m_s2 * dt) ** 2
        q[POS:POS + 3] = 0.0
        q[BG:BG + 3] = (p.gyro_bias_noise_rad_s2 * dt) ** 2
        q[BA:BA + 3] = (p.accel_bias_noise_m_s3 * dt) ** 2
        q[BB] = p.baro_bias_noise_m_s ** 2 * dt
        self._q_matrix = np.diag(q)
        self._phi_dt = dt

    def _update_rates(self, wx: float, wy: float, wz: float, dt: float) -> None:
        fc = self._rate_filter_hz
        if fc <= 0.0:
            self._rates = (wx, wy, wz)
            return
        k = 1.0 - math.exp(-2.0 * math.pi * fc * dt)
        r = self._rates
        self._rates = (r[0] + k * (wx - r[0]), r[1] + k * (wy - r[1]), r[2] + k * (wz - r[2]))

    # =============================================================== fusion

    def _fuse(self, h: dict, innovation: float, variance: float) -> None:
        """One scalar measurement with sparse row ``h`` ({state index: coefficient}),
        accumulated into ``self._dx`` (innovation taken relative to it)."""
        P = self.P
        items = tuple(h.items())
        j0, c0 = items[0]
        ph = P[:, j0] * c0
        for j, c in items[1:]:
            ph += P[:, j] * c
        s = variance
        y = innovation
        dx = self._dx
        for j, c in items:
            s += c * ph.item(j)
            y -= c * dx.item(j)
        k = ph * (1.0 / s)
        dx += k * y
        P -= np.outer(k, ph)

    def _fuse_block(self, lo: int, H: np.ndarray, innovation: np.ndarray,
                    variance: np.ndarray) -> None:
        """A vector measurement whose rows ``H`` act on the states ``lo .. lo + H.shape[1]``
        (one update: ``K = P H^T (H P H^T + R)^-1``), accumulated into ``self._dx``."""
        hi = lo + H.shape[1]
        P = self.P
        pht = P[:, lo:hi] @ H.T
        S = H @ pht[lo:hi]
        S.flat[::S.shape[0] + 1] += variance
        K = pht @ inverse3(S) if S.shape[0] == 3 else pht @ np.linalg.inv(S)
        y = innovation - H @ self._dx[lo:hi]
        self._dx += K @ y
        P -= K @ pht.T

    def _test_ratio(self, h: dict, innovation: float, variance: float, gate: float) -> float:
        P = self.P
        s = variance
        for i, ci in h.items():
            for j, cj in h.items():
                s += ci * cj * P.item(i, j)
        return innovation * innovation / (gate * gate * s)

    def _inject(self) -> None:
        """Add the accumulated error-state correction to the nominal state."""
        dx = self._dx.tolist()
        self.q = quat_multiply_rotvec(self.q, dx[0], dx[1], dx[2])
        v, pos, bg, ba, cv, cp = self.v, self.pos, self.bg, self.ba, self._corr_v, self._corr_p
        for i in range(3):
            v[i] += dx[VEL + i]
            pos[i] += dx[POS + i]
            bg[i] += dx[BG + i]
            ba[i] += dx[BA + i]
            cv[i] += dx[VEL + i]
            cp[i] += dx[POS + i]
        self.baro_offset += dx[BB]
        self._dx.fill(0.0)
        self._updates += 1
        if self._updates % 16 == 0:          # keep P symmetric with positive variances
            P = self.P
            P += P.T
            P *= 0.5
            d = P.reshape(-1)[::N_STATES + 1]
            np.maximum(d, 1e-12, out=d)

    # ------------------------------------------------------------------ mag

    def handle_mag(self, s: MagSample) -> bool:
        if not all_finite(s[1:]) or not all_finite((s.time_usec,)):
            self.counters["mag_nan"] += 1
            return False
        if not self._time_ok("mag", s.time_usec):
            return False
        self._last_mag = (s.xmag, s.ymag, s.zmag)
        if self.aligned:        # averaged, fused in the next IMU period (handle_imu)
            m = self._mag_sum
            m[0] += s.xmag
            m[1] += s.ymag
            m[2] += s.zmag
            self._mag_n += 1
        return True

    def _fuse_mag(self, mag: tuple) -> bool:
        if self.params.mag_fusion == "3axis":
            return self._fuse_mag_3axis(mag)
        phi, theta, psi = quaternion_to_euler(*self.q)
        measured = self._mag_heading(mag, phi, theta)
        innovation = wrap(measured - psi)
        ct = math.cos(theta)
        if abs(ct) < 0.1:
            return False                     # heading undefined near vertical
        h = {TH + 1: math.sin(phi) / ct, TH + 2: math.cos(phi) / ct}
        var = self.params.heading_noise_rad ** 2
        ratio = self._test_ratio(h, innovation, var, self.params.heading_gate)
        self.innovations["heading"] = innovation
        self.test_ratios["heading"] = ratio
        if ratio > 1.0:
            self.counters["mag_rejected"] += 1
            return False
        self._fuse(h, innovation, var)
        self._inject()
        self.fused["mag"] += 1
        return True

    def _fuse_mag_3axis(self, mag: tuple) -> bool:
        """The body-frame field against the Earth field rotated into the body:
        ``m_b = R^T m_ned``, ``d m_b / d theta = [m_b x]`` (body-frame attitude error)."""
        R = quat_to_rotation(*self.q)
        f = self._field_ned
        pred = [R[0][i] * f[0] + R[1][i] * f[1] + R[2][i] * f[2] for i in range(3)]
        mx, my, mz = pred
        rows = ({TH + 1: -mz, TH + 2: my}, {TH: mz, TH + 2: -mx}, {TH: -my, TH + 1: mx})
        var = self.params.mag_noise_gauss ** 2
        innov = [mag[i] - pred[i] for i in range(3)]
        ratios = [self._test_ratio(rows[i], innov[i], var, self.params.mag_gate)
                  for i in range(3)]
        self.innovations["heading"] = innov
        self.test_ratios["heading"] = max(ratios)
        if max(ratios) > 1.0:
            self.counters["mag_rejected"] += 1
            return False
        H = np.array(((0.0, -mz, my), (mz, 0.0, -mx), (-my, mx, 0.0)))
        self._fuse_block(TH, H, np.array(innov), np.full(3, var))
        self._inject()
        self.fused["mag"] += 1
        return True

    # ----------------------------------------------------------------- baro

    def handle_baro(self, s: BaroSample) -> bool:
        if not all_finite(s[1:]) or not all_finite((s.time_usec,)):
            self.counters["baro_nan"] += 1
            return False
        if not self._time_ok("baro", s.time_usec):
            return False
        # height above the origin (AMSL until a GPS gives the origin, when none was given)
        height = s.pressure_alt - (self.origin.alt_m if self.origin is not None else 0.0)
        self._last_baro_h = height
        if not self.aligned:
            return True
        self._schedule(lambda: self._fuse_baro(height))
        return True

    def _fuse_baro(self, height: float) -> None:
        innovation = height - (-self.pos[2] + self.baro_offset)
        h = {POS + 2: -1.0, BB: 1.0}
        var = self.params.baro_noise_m ** 2
        ratio = self._test_ratio(h, innovation, var, self.params.baro_gate)
        self.innovations["baro"] = innovation
        self.test_ratios["baro"] = ratio
        if ratio > 1.0:
            self.counters["baro_rejected"] += 1
            return
        self._fuse(h, innovation, var)
        self._inject()
        self.fused["baro"] += 1

    # ------------------------------------------------------------------ GPS

    def handle_gps(self, s: GpsSample) -> bool:
        if not all_finite(s[1:]) or not all_finite((s.time_usec,)):
            self.counters["gps_nan"] += 1
            return False
        if not self._time_ok("gps", s.time_usec):
            return False
        p = self.params
        if (s.fix_type < FIX_3D or s.satellites_visible < p.gps_min_satellites
                or s.eph == UNKNOWN_ACCURACY or s.eph * 0.01 > p.gps_max_eph_m
                or s.epv * 0.01 > p.gps_max_epv_m or not -900_000_000 <= s.lat <= 900_000_000
                or not -1_800_000_000 <= s.lon <= 1_800_000_000):
            self.counters["gps_quality_rejected"] += 1
            return False
        if not self.aligned:
            return False
        t = s.time_usec
        if self.origin is None:
            self.origin = Home(s.lat * 1e-7, s.lon * 1e-7, s.alt * 1e-3)
            if self._last_baro_h is not None:
                self._last_baro_h -= self.origin.alt_m
        north, east, down = global_to_ned(self.origin, s.lat * 1e-7, s.lon * 1e-7, s.alt * 1e-3)
        vel = (s.vn * 0.01, s.ve * 0.01, s.vd * 0.01)
        if self._gps_good_since_us is None:
            self._gps_good_since_us = t
        if not self.gps_aiding:
            self._start_gps_aiding(t, (north, east, down), vel)
            return True
        sigma_p = p.gps_pos_noise_m
        sigma_pv = p.gps_pos_noise_m * p.gps_vertical_scale
        if p.use_gps_accuracy:
            sigma_p = max(sigma_p, s.eph * 0.01)
            sigma_pv = max(sigma_pv, s.epv * 0.01)
        var_p = (sigma_p * sigma_p, sigma_p * sigma_p, sigma_pv * sigma_pv)
        t_meas = t - round(p.gps_delay_s * 1e6)
        self._schedule(lambda: self._fuse_gps_velocity(t, t_meas, vel))
        self._schedule(lambda: self._fuse_gps_position(t, t_meas, (north, east, down), vel,
                                                       var_p))
        return True

    def _fuse_gps_velocity(self, t: int, t_meas: int, vel: tuple) -> None:
        p = self.params
        past = self._past_state(t_meas)
        innov = tuple(vel[i] - past[3 + i] for i in range(3))
        var = p.gps_vel_noise_m_s ** 2
        P = self.P
        gate2 = p.gps_vel_gate ** 2
        ratio = max(innov[i] ** 2 / (gate2 * (P.item(VEL + i, VEL + i) + var)) for i in range(3))
        self.innovations["vel"] = innov
        self.test_ratios["vel"] = ratio
        if ratio > 1.0:
            self.counters["gps_vel_rejected"] += 1
            return
        self._fuse_block(VEL, _EYE3, np.array(innov), np.full(3, var))
        self._inject()
        self.fused["gps_vel"] += 1
        self._gps_last_fused_us = t

    def _fuse_gps_position(self, t: int, t_meas: int, ned: tuple, vel: tuple,
                           var: tuple) -> None:
        p = self.params
        past = self._past_state(t_meas)
        innov = (ned[0] - past[0], ned[1] - past[1], ned[2] - past[2])
        P = self.P
        gate2 = p.gps_pos_gate ** 2
        ratios = [innov[i] ** 2 / (gate2 * (P.item(POS + i, POS + i) + var[i]))
                  for i in range(3)]
        self.innovations["pos"] = innov
        self.test_ratios["pos_horiz"] = max(ratios[0], ratios[1])
        self.test_ratios["pos_vert"] = ratios[2]
        if max(ratios) <= 1.0:
            self._fuse_block(POS, _EYE3, np.array(innov), np.array(var))
            self._inject()
            self.fused["gps_pos"] += 1
            self._gps_last_fused_us = t
            self._gps_pos_fused_us = t
            self._gps_rejected_since_us = None
            return
        self.counters["gps_pos_rejected"] += 1
        self._gps_glitch_us = t
        self._gps_good_since_us = None
        if self._gps_rejected_since_us is None:
            self._gps_rejected_since_us = t
        elif (t - self._gps_rejected_since_us) * 1e-6 >= p.gps_reset_timeout_s:
            self._reset_to_gps(t, ned, vel)
            self.counters["gps_resets"] += 1

    def _past_state(self, t_usec: int) -> tuple:
        """The buffered estimate nearest ``t_usec`` (position, velocity), with every
        correction made since then added."""
        entry = None
        for item in reversed(self._history):
            entry = item
            if item[0] <= t_usec:
                break
        if entry is None:
            return (*self.pos, *self.v)
        cp, cv = self._corr_p, self._corr_v
        return (entry[1] + cp[0], entry[2] + cp[1], entry[3] + cp[2],
                entry[4] + cv[0], entry[5] + cv[1], entry[6] + cv[2])

    def _start_gps_aiding(self, t: int, ned: tuple, vel: tuple) -> None:
        self._reset_to_gps(t, ned, vel)
        if self._last_baro_h is not None:
            self.baro_offset = self._last_baro_h + self.pos[2]
        self.gps_aiding = True

    def _reset_to_gps(self, t: int, ned: tuple, vel: tuple) -> None:
        """Set position and velocity to the GPS's (moved on by the delay at the present
        velocity) and their variances to the GPS's."""
        delay = self.params.gps_delay_s
        for i in range(3):
            new_p = ned[i] + vel[i] * delay
            self._corr_p[i] += new_p - self.pos[i]
            self._corr_v[i] += vel[i] - self.v[i]
            self.pos[i] = new_p
            self.v[i] = vel[i]
        P = self.P
        for block, std in ((POS, self.params.gps_pos_noise_m),
                           (VEL, self.params.gps_vel_noise_m_s)):
            P[block:block + 3, :] = 0.0
            P[:, block:block + 3] = 0.0
            for i in range(3):
                P[block + i, block + i] = std * std
        self._gps_last_fused_us = t
        self._gps_pos_fused_us = t
        self._gps_rejected_since_us = None

    # =============================================================== output

    def output(self) -> tuple:
        """``(x, y, z, phi, theta, psi, vx, vy, vz, p, q, r)`` at the last IMU sample."""
        phi, theta, psi = quaternion_to_euler(*self.q)
        return (self.pos[0], self.pos[1], self.pos[2], phi, theta, psi,
                self.v[0], self.v[1], self.v[2], *self._rates)

    def horizontal_position_ok(self) -> bool:
        """The GPS position fused within ``gps_timeout_s`` and the horizontal position std
        within ``converged_position_std_m``, the attitude aligned and the state finite:
        good enough to hold a position (cheap: for every control period; the same as
        :attr:`EstimatorStatus.horizontal_position_ok`)."""
        p = self.params
        t = self._gps_pos_fused_us
        if not self.aligned or t is None or (self.time_usec - t) * 1e-6 > p.gps_timeout_s:
            return False
        P = self.P
        if max(P.item(POS, POS), P.item(POS + 1, POS + 1)) > p.converged_position_std_m ** 2:
            return False
        return all(math.isfinite(v) for v in self.output())

    def _std(self, i: int) -> float:
        return math.sqrt(max(0.0, float(self.P[i, i])))

    def status(self) -> EstimatorStatus:
        p = self.params
        now = self.time_usec
        tilt = math.degrees(max(self._std(TH), self._std(TH + 1)))
        yaw = math.degrees(self._std(TH + 2))
        vel_acc = max(self._std(VEL + i) for i in range(3))
        pos_h = max(self._std(POS), self._std(POS + 1))
        pos_v = self._std(POS + 2)
        gb = max(self._std(BG + i) for i in range(3))
        gps_fresh = (self._gps_last_fused_us is not None
                     and (now - self._gps_last_fused_us) * 1e-6 <= p.gps_timeout_s)
        pos_fresh = (self._gps_pos_fused_us is not None
                     and (now - self._gps_pos_fused_us) * 1e-6 <= p.gps_timeout_s)
        gps_good_for = (0.0 if self._gps_good_since_us is None
                        else (now - self._gps_good_since_us) * 1e-6)
        reasons = []
        if not self.aligned:
            reasons.append("attitude not aligned")
        else:
            for name in ("vel", "pos_horiz", "pos_vert", "baro", "heading"):
                ratio = self.test_ratios[name]
                if ratio > p.prearm_max_test_ratio:
                    reasons.append(f"{name} test ratio {ratio:.2f} > "
                                   f"{p.prearm_max_test_ratio:g}")
            if gb > p.converged_gyro_bias_std_rad_s:
                reasons.append(f"gyro bias std {gb:.4f} rad/s > "
                               f"{p.converged_gyro_bias_std_rad_s:g}")
        if not self.gps_aiding or not gps_fresh:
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
        if self._gps_glitch_us is not None and (now - self._gps_glitch_us) * 1e-6 <= FLAG_HOLD_S:
            flags |= ESTIMATOR_GPS_GLITCH
        if self._imu_error_us is not None and (now - self._imu_error_us) * 1e-6 <= FLAG_HOLD_S:
            flags |= ESTIMATOR_ACCEL_ERROR
        return EstimatorStatus(
            time_usec=now, aligned=self.aligned, gps_aiding=self.gps_aiding and gps_fresh,
            converged=not reasons, not_converged=tuple(reasons), flags=flags,
            ahrs_healthy=attitude_ok,
            vel_ratio=self.test_ratios["vel"], pos_horiz_ratio=self.test_ratios["pos_horiz"],
            pos_vert_ratio=max(self.test_ratios["pos_vert"], self.test_ratios["baro"]),
            mag_ratio=self.test_ratios["heading"], baro_ratio=self.test_ratios["baro"],
            horizontal_position_ok=self.horizontal_position_ok(),
            pos_horiz_accuracy=pos_h,
            pos_vert_accuracy=pos_v, vel_accuracy=vel_acc, tilt_std_deg=tilt, yaw_std_deg=yaw,
            gyro_bias=tuple(self.bg), accel_bias=tuple(self.ba),
            baro_offset_m=self.baro_offset, counters=dict(self.counters))
