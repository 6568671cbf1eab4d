"""The EKF (autopilot/estimation/ekf.py) on the simulated sensors: alignment and
convergence from rest, bias estimation, a known trajectory, and bad data (a 100 m GPS
jump, NaN fields, time going backwards) refused, counted and survived."""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from autopilot.estimation import ekf as E
from autopilot.estimation import status as S
from autopilot.estimation.params import load_estimator_params
from octo_common.hil import Home
from octo_common.params import load_params
from octo_common.sensor_samples import BaroSample, GpsSample, ImuSample, MagSample
from sim_bridge.sensor_params import load_sensor_params
from sim_bridge.sensors import SensorSuite, TruthSample, rotation_body_to_ned

G = 9.8
HOME = Home(47.397742, 8.545594, 488.0)
PERIOD = 0.0025


def rest(_t: float) -> TruthSample:
    return TruthSample((0.0,) * 12, (0.0, 0.0, -G))


def feed(ekf, suite, t0: float, seconds: float, truth=rest, mutate=None) -> float:
    """Run sensors and filter over ``seconds`` from ``t0``; ``mutate(sample)`` may replace
    a sample (None drops it).  Returns the end time."""
    n = round(seconds / PERIOD)
    for k in range(n):
        t = t0 + k * PERIOD
        for s in suite.sample(t, truth(t)):
            if mutate is not None:
                s = mutate(s)
                if s is None:
                    continue
            ekf.handle(s)
    return t0 + n * PERIOD


@pytest.fixture(scope="module")
def setup():
    params = load_params(profile="realistic_ekf")
    sensors = load_sensor_params(params)
    est = load_estimator_params(params).ekf
    return sensors, est


def new_filter(setup, seed=1, sensors=None):
    sensor_params, est = setup
    suite = SensorSuite(sensors or sensor_params, HOME, seed=seed)
    return E.Ekf(est, G, origin=HOME), suite


@pytest.fixture(scope="module")
def converged(setup):
    """A filter that has rested with the realistic sensors until it converged."""
    ekf, suite = new_filter(setup)
    before = ekf.status()
    t = 0.0
    for _ in range(60):
        t = feed(ekf, suite, t, 1.0)
        if ekf.status().converged:
            break
    return ekf, suite, t, before


def test_prearm_refuses_before_alignment(converged):
    _, _, _, before = converged
    assert not before.converged
    assert before.prearm_message().startswith("estimator not converged: attitude not aligned")
    assert before.flags == 0 and not before.ahrs_healthy


def test_converges_from_rest_and_estimates_the_gyro_bias(converged):
    ekf, suite, t, _ = converged
    status = ekf.status()
    assert status.converged, status.not_converged
    assert t < 40.0
    out = ekf.output()
    assert_allclose(out[0:3], (0.0, 0.0, 0.0), atol=0.1)
    assert max(abs(a) for a in out[3:6]) < math.radians(0.5)
    assert_allclose(out[6:9], (0.0, 0.0, 0.0), atol=0.05)
    # the gyro's turn-on bias (0.5 deg/s sigma) and drift, estimated
    assert_allclose(status.gyro_bias, suite.gyro.total_bias, atol=5e-4)
    # the vertical accelerometer bias is observable through the height
    assert_allclose(status.accel_bias[2], suite.accel.total_bias[2], atol=0.02)
    # the output rates are the gyro minus the estimated bias
    assert max(abs(r) for r in out[9:12]) < 0.02
    flags = status.flags
    for bit in (S.ESTIMATOR_ATTITUDE, S.ESTIMATOR_VELOCITY_HORIZ, S.ESTIMATOR_POS_HORIZ_ABS,
                S.ESTIMATOR_POS_VERT_ABS):
        assert flags & bit
    assert not flags & (S.ESTIMATOR_GPS_GLITCH | S.ESTIMATOR_CONST_POS_MODE)
    assert status.ahrs_healthy and status.prearm_message() is None
    assert status.pos_horiz_accuracy < 1.0 and status.vel_accuracy < 0.3
    assert not any(status.counters.values())


def _bump(amplitude: float, w: float, tau: float) -> tuple:
    """``amplitude (1 - cos w tau)^2`` and its first two derivatives (all zero at 0)."""
    c, s = math.cos(w * tau), math.sin(w * tau)
    return (amplitude * (1.0 - c) ** 2, amplitude * 2.0 * (1.0 - c) * w * s,
            amplitude * 2.0 * w * w * (s * s + (1.0 - c) * c))


def _attitude(tau: float) -> tuple:
    """Euler angles with the body z axis along the needed thrust, and its size."""
    _, _, ax = _bump(4.0, 0.4, tau)
    _, _, az = _bump(-3.0, 0.3, tau)
    psi = _bump(math.radians(30.0), 0.25, tau)[0]
    f = (ax, 0.0, az - G)                       # specific force, NED
    norm = math.sqrt(sum(c * c for c in f))
    b3 = tuple(-c / norm for c in f)
    c, s = math.cos(psi), math.sin(psi)
    cx, cy, cz = c * b3[0] + s * b3[1], -s * b3[0] + c * b3[1], b3[2]
    return math.asin(-cy), math.atan2(cx, cz), psi, norm


def smooth_trajectory(t: float, t_start: float) -> TruthSample:
    """At rest until ``t_start``, then a smooth manoeuvre: x and z on (1 - cos)^2 (zero
    velocity and acceleration at the start), yaw on the same; attitude aligned with the
    needed thrust, body rates and specific force consistent with it."""
    tau = max(0.0, t - t_start)
    x, vx, _ = _bump(4.0, 0.4, tau)
    z, vz, _ = _bump(-3.0, 0.3, tau)
    phi, theta, psi, fz = _attitude(tau)
    h = 1e-5
    a_m, a_p = _attitude(max(0.0, tau - h)), _attitude(tau + h)
    span = tau + h - max(0.0, tau - h)
    dphi, dth, dpsi = ((a_p[i] - a_m[i]) / span for i in range(3))
    p = dphi - dpsi * math.sin(theta)
    q = dth * math.cos(phi) + dpsi * math.sin(phi) * math.cos(theta)
    r = -dth * math.sin(phi) + dpsi * math.cos(phi) * math.cos(theta)
    return TruthSample((x, 0.0, z, phi, theta, psi, vx, 0.0, vz, p, q, r), (0.0, 0.0, -fz))


def test_tracks_a_known_trajectory(converged):
    ekf, suite, t, _ = copy.deepcopy(converged)
    start = t
    errors = []
    for _ in range(12):                     # 12 s of manoeuvre
        t = feed(ekf, suite, t, 1.0, truth=lambda tt: smooth_trajectory(tt, start))
        truth = smooth_trajectory(t - PERIOD, start).state
        out = ekf.output()
        r_est = np.array(rotation_body_to_ned(*out[3:6]))
        r_true = np.array(rotation_body_to_ned(*truth[3:6]))
        angle = math.degrees(math.acos(min(1.0, (np.trace(r_est.T @ r_true) - 1.0) / 2.0)))
        errors.append((angle, math.dist(out[0:3], truth[0:3]), math.dist(out[6:9], truth[6:9]),
                       truth[0]))
    errors = np.array(errors)
    assert errors[:, 3].max() > 10.0         # it did move (x to 16 m, yaw to 120 deg)
    assert errors[:, 0].max() < 1.0          # deg
    assert errors[:, 1].max() < 0.3          # m
    assert errors[:, 2].max() < 0.15         # m/s
    assert not any(ekf.status().counters.values())


def resting_imu(ekf, suite, t: float) -> None:
    """One noiseless IMU sample at rest at time ``t``, with the suite's biases."""
    ab, gb = suite.accel.total_bias, suite.gyro.total_bias
    ekf.handle(ImuSample(round(t * 1e6), ab[0], ab[1], -G + ab[2], *gb))


def shifted_north(sample: GpsSample, metres: float) -> GpsSample:
    return sample._replace(lat=sample.lat + round(metres / 6378137.0 * 180.0 / math.pi * 1e7))


def test_rejects_a_100_m_gps_jump_and_counts_it(converged):
    ekf, suite, t, _ = copy.deepcopy(converged)
    jumped = []

    def jump_once(s):
        if isinstance(s, GpsSample) and not jumped:
            jumped.append(s)
            return shifted_north(s, 100.0)
        return s

    t = feed(ekf, suite, t, 0.2, mutate=jump_once)
    assert jumped
    status = ekf.status()
    assert status.counters["gps_pos_rejected"] == 1
    assert status.flags & S.ESTIMATOR_GPS_GLITCH
    assert abs(ekf.output()[0]) < 0.1
    # the test ratio the jump scored (a 100 m innovation against a metre of uncertainty),
    # once the fusions waiting for a free control period have run
    again = shifted_north(jumped[0]._replace(time_usec=ekf.last_sample_time("gps") + 1000), 100.0)
    assert ekf.handle(again)
    for _ in range(3):
        resting_imu(ekf, suite, t)
        t += PERIOD
    assert ekf.status().pos_horiz_ratio > 100.0
    assert ekf.status().counters["gps_pos_rejected"] == 2
    fused = ekf.fused["gps_pos"]
    t = feed(ekf, suite, t, 2.0)
    assert ekf.fused["gps_pos"] >= fused + 19
    assert ekf.status().counters["gps_pos_rejected"] == 2
    assert abs(ekf.output()[0]) < 0.1


def test_a_gps_jump_that_stays_resets_the_position(converged):
    ekf, suite, t, _ = copy.deepcopy(converged)
    def north(s):
        return shifted_north(s, 100.0) if isinstance(s, GpsSample) else s

    end = t + 7.0
    while ekf.status().counters["gps_resets"] == 0 and t < end:
        t = feed(ekf, suite, t, 0.05, mutate=north)
    # a reset is handed on as it is, not fed in over output_tau_pos_s
    assert ekf.state.output()[0] > 99.0
    assert abs(ekf.output()[0] - ekf.state.output()[0]) < 0.1
    feed(ekf, suite, t, end - t, mutate=north)
    status = ekf.status()
    assert status.counters["gps_resets"] == 1
    assert status.counters["gps_pos_rejected"] >= 45
    assert_allclose(ekf.output()[0], 100.0, atol=0.5)


def _fly_with_gps_shifted(ekf, suite, t: float, metres: float, seconds: float) -> np.ndarray:
    """Rest with every GPS sample ``metres`` north of the truth; per control period the
    filter's north position and the one handed on."""
    rows = []
    for k in range(round(seconds / PERIOD)):
        tk = t + k * PERIOD
        for s in suite.sample(tk, rest(tk)):
            ekf.handle(shifted_north(s, metres) if isinstance(s, GpsSample) else s)
        rows.append((ekf.state.output()[0], ekf.output()[0]))
    return np.array(rows)


def test_a_gps_correction_reaches_the_output_over_its_time_constant(converged):
    """EKF2's output predictor (EKF2_TAU_POS): a fusion moves the filter's position in
    one step; the position handed on takes the step in over ``output_tau_pos_s``."""
    ekf, suite, t, _ = copy.deepcopy(converged)
    tau = ekf.params.output_tau_pos_s
    assert tau == 0.25
    rows = _fly_with_gps_shifted(ekf, suite, t, 0.5, 4.0)
    filter_x, out_x = rows.T
    step_filter = np.max(np.abs(np.diff(filter_x)))
    step_out = np.max(np.abs(np.diff(out_x)))
    print(f"largest change in a control period: filter {step_filter * 1e3:.1f} mm, "
          f"handed on {step_out * 1e3:.2f} mm")
    assert step_filter > 0.01                       # the fusions step the filter
    assert step_out < 0.1 * step_filter             # the output ramps
    # a step reaches the output as 1 - exp(-t / tau): after 4 s the two agree to within
    # what the last fusions' steps leave pending (each a few mm, decaying over tau)
    assert abs(out_x[-1] - filter_x[-1]) < 2.0 * step_filter
    assert out_x[-1] > 0.2                          # and both went most of the way north


def test_with_no_time_constant_the_output_is_the_filter_state(setup):
    sensors, est = setup
    ekf, suite = new_filter((sensors, dataclasses.replace(est, output_tau_pos_s=0.0,
                                                          output_tau_vel_s=0.0)))
    t = feed(ekf, suite, 0.0, 25.0)
    rows = _fly_with_gps_shifted(ekf, suite, t, 0.5, 1.0)
    assert_allclose(rows[:, 1], rows[:, 0], rtol=0.0, atol=0.0)
    assert ekf.output() == ekf.state.output()


def test_nan_fields_are_refused_and_counted(converged):
    ekf, suite, t, _ = copy.deepcopy(converged)
    nan = float("nan")

    def poison(s):
        if isinstance(s, ImuSample) and s.time_usec % 100_000 == 0:
            return s._replace(yacc=nan)
        if isinstance(s, MagSample) and s.time_usec % 100_000 == 0:
            return s._replace(zmag=float("inf"))
        if isinstance(s, BaroSample) and s.time_usec % 100_000 == 0:
            return s._replace(pressure_alt=nan)
        if isinstance(s, GpsSample):
            return s._replace(vn=nan)
        return s

    feed(ekf, suite, t, 1.0, mutate=poison)
    c = ekf.status().counters
    assert c["imu_nan"] == 10 and c["mag_nan"] == 10 and c["baro_nan"] == 10
    assert c["gps_nan"] == 10
    out = ekf.output()
    assert all(math.isfinite(v) for v in out)
    assert max(abs(a) for a in out[3:6]) < math.radians(0.5) and abs(out[0]) < 0.1
    assert ekf.status().flags & S.ESTIMATOR_ACCEL_ERROR


def test_time_going_backwards_is_refused_and_counted(converged):
    ekf, suite, t, _ = copy.deepcopy(converged)
    last = ekf.time_usec
    assert not ekf.handle(ImuSample(last - 10_000, 0.0, 0.0, -G, 0.0, 0.0, 0.0))
    assert not ekf.handle(ImuSample(last, 0.0, 0.0, -G, 0.0, 0.0, 0.0))
    gps_last = ekf.last_sample_time("gps")
    old = GpsSample(gps_last - 100_000, 3, 473977420, 85455940, 488000, 90, 178, 0, 0, 0, 0, 0,
                    10)
    assert not ekf.handle(old)
    # a stamp far in the future is refused too (it would stall every later sample)
    assert not ekf.handle(ImuSample(last + 10**12, 0.0, 0.0, -G, 0.0, 0.0, 0.0))
    c = ekf.status().counters
    assert c["imu_time_rejected"] == 3 and c["gps_time_rejected"] == 1
    assert ekf.time_usec == last
    feed(ekf, suite, t, 1.0)                 # and it carries on
    assert ekf.status().converged and ekf.status().counters["imu_time_rejected"] == 3


def test_a_new_time_base_is_taken_after_agreeing_samples(converged):
    ekf, _, _, _ = copy.deepcopy(converged)
    base = ekf.time_usec + 10**9
    accepted = [ekf.handle(ImuSample(base + k * 2500, 0.0, 0.0, -G, 0.0, 0.0, 0.0))
                for k in range(6)]
    assert accepted == [False] * 4 + [True, True]
    assert ekf.status().counters["time_resyncs"] == 1


def test_not_a_sample_raises_type_error(converged):
    with pytest.raises(TypeError):
        converged[0].handle((1, 2, 3))


def test_flag_values_are_mavlinks():
    from pymavlink.dialects.v20 import common as mavlink
    assert S.ESTIMATOR_ATTITUDE == mavlink.ESTIMATOR_ATTITUDE
    assert S.ESTIMATOR_POS_HORIZ_ABS == mavlink.ESTIMATOR_POS_HORIZ_ABS
    assert S.ESTIMATOR_CONST_POS_MODE == mavlink.ESTIMATOR_CONST_POS_MODE
    assert S.ESTIMATOR_GPS_GLITCH == mavlink.ESTIMATOR_GPS_GLITCH
    assert S.ESTIMATOR_ACCEL_ERROR == mavlink.ESTIMATOR_ACCEL_ERROR
    assert S.MAV_SYS_STATUS_AHRS == mavlink.MAV_SYS_STATUS_AHRS


def test_heading_fusion_also_aligns(setup):
    sensors, est = setup
    ekf = E.Ekf(dataclasses.replace(est, mag_fusion="heading"), G, origin=HOME)
    suite = SensorSuite(sensors, HOME, seed=2)
    feed(ekf, suite, 0.0, 8.0)
    assert ekf.aligned and ekf.fused["mag"] > 100
    # the heading error within three of the filter's own standard deviations
    assert math.degrees(abs(ekf.output()[5])) < 3.0 * ekf.status().yaw_std_deg


def test_profile_chooses_the_estimator(tmp_path):
    from octo_common.config_files import ConfigError
    assert load_estimator_params(load_params(profile="realistic")).source == "truth"
    assert load_estimator_params(load_params(profile="paper")).source == "truth"
    assert load_estimator_params(load_params(profile="realistic_ekf")).source == "ekf"
    profile = tmp_path / "mine.yaml"
    profile.write_text("estimator: kalman\n")
    with pytest.raises(ConfigError, match="estimator: must be one of truth, ekf"):
        load_estimator_params(load_params(profile=str(profile)))


def test_gps_loss_is_flagged_and_gps_return_is_taken(converged):
    from sim_bridge.sensors import FAILURE_OFF, FAILURE_OK, UNIT_GPS
    ekf, suite, t, _ = copy.deepcopy(converged)
    suite.inject(UNIT_GPS, FAILURE_OFF)
    t = feed(ekf, suite, t, 2.0)
    status = ekf.status()
    assert not status.gps_aiding and "no GPS" in status.prearm_message()
    assert status.flags & S.ESTIMATOR_CONST_POS_MODE
    assert not status.flags & (S.ESTIMATOR_POS_HORIZ_ABS | S.ESTIMATOR_VELOCITY_HORIZ)
    assert status.flags & S.ESTIMATOR_ATTITUDE and status.ahrs_healthy
    suite.inject(UNIT_GPS, FAILURE_OK)
    fused = ekf.fused["gps_pos"]
    feed(ekf, suite, t, 1.0)
    assert ekf.fused["gps_pos"] > fused and ekf.status().gps_aiding
    assert abs(ekf.output()[0]) < 0.2


def spinning_in_place(rate: float, start: float):
    """Level, at rest in position, yawing at ``rate`` rad/s from ``start``: a yaw-free
    hover (docs/yaw_free_flight.md spins at about 23 rad/s)."""
    def truth(t: float) -> TruthSample:
        psi = math.remainder(rate * (t - start), 2.0 * math.pi)
        return TruthSample((0.0, 0.0, 0.0, 0.0, 0.0, psi, 0.0, 0.0, 0.0, 0.0, 0.0, rate),
                           (0.0, 0.0, -G))
    return truth


def spinning_up(rate: float, start: float, ramp_s: float):
    """Level, at rest in position, the yaw rate rising from 0 at ``start`` to ``rate``
    over ``ramp_s`` and held: a yaw-free hover's spin-up."""
    def truth(t: float) -> TruthSample:
        u = min(max(t - start, 0.0), ramp_s)
        psi = 0.5 * rate / ramp_s * u * u + rate * max(t - start - ramp_s, 0.0)
        r = rate * u / ramp_s
        return TruthSample((0.0, 0.0, 0.0, 0.0, 0.0, math.remainder(psi, 2.0 * math.pi),
                            0.0, 0.0, 0.0, 0.0, 0.0, r), (0.0, 0.0, -G))
    return truth


def test_a_spin_up_leaves_no_heading_error(setup):
    """The attitude turns by the gyro's mean over each IMU step: turned by the last
    sample alone, a spin-up to 23.3 rad/s in 1 s left the heading 1.5 deg ahead (half a
    step of the final rate), with exact sensors."""
    sensors, est = setup
    ekf, suite = new_filter((sensors.ideal(), est))
    t = feed(ekf, suite, 0.0, 25.0)
    truth = spinning_up(23.3, t, 1.0)
    errors = []
    for _ in range(8):
        t = feed(ekf, suite, t, 0.25, truth=truth)
        psi_true = truth(t - PERIOD).state[5]
        errors.append(math.degrees(abs(math.remainder(ekf.output()[5] - psi_true,
                                                       2.0 * math.pi))))
    assert max(errors) < 0.05, errors


def tilt_error_deg(out: tuple, truth: tuple) -> float:
    """The angle between the estimated and the true body z axis (deg)."""
    z_est = np.array(rotation_body_to_ned(*out[3:6]))[:, 2]
    z_true = np.array(rotation_body_to_ned(*truth[3:6]))[:, 2]
    return math.degrees(math.acos(min(1.0, float(z_est @ z_true))))


def test_a_fast_spin_does_not_tilt_the_estimate(converged):
    """While the vehicle spins at 23 rad/s the magnetometer samples of one fusion mean
    are up to 50 ms (66 deg of yaw) apart: the mean must be taken in one frame and
    fused against the attitude it belongs to, or the field's horizontal part, lagging
    and shortened, is read as a tilt and the position estimate drifts after it."""
    ekf, suite, t, _ = copy.deepcopy(converged)
    truth = spinning_in_place(23.3, t)
    tilts, dpos = [], []
    for _ in range(10):
        t = feed(ekf, suite, t, 1.0, truth=truth)
        out = ekf.output()
        tilts.append(tilt_error_deg(out, truth(t - PERIOD).state))
        dpos.append(math.hypot(out[0], out[1]))
    assert max(tilts) < 0.3, tilts    # at rest this filter is 0.2-0.27 deg off (its accel bias)
    assert max(dpos) < 0.2, dpos
    assert ekf.status().counters["mag_rejected"] == 0
