"""The estimator's parameters (``params/estimator.yaml``), read once and typed.

``source`` says what the controller flies on: ``truth`` (the simulator's true state)
or ``ekf`` (:mod:`autopilot.estimation.ekf` on the simulated sensors); a profile
overrides it with its ``estimator`` key.  Errors are one-line
:class:`autopilot.config.ConfigError` s naming the file and the key.

This module owns the parameter types and their parsing only.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from octo_common.config_files import ConfigError, Section, read_yaml
from octo_common.params import ESTIMATOR_SOURCES, Params

MAG_FUSION_MODES = ("heading", "3axis")


@dataclass(frozen=True)
class EkfParams:
    gyro_noise_rad_s: float
    accel_noise_m_s2: float
    gyro_bias_noise_rad_s2: float
    accel_bias_noise_m_s3: float
    baro_bias_noise_m_s: float
    gps_pos_noise_m: float
    gps_vel_noise_m_s: float
    use_gps_accuracy: bool
    gps_vertical_scale: float
    baro_noise_m: float
    heading_noise_rad: float
    mag_noise_gauss: float
    gps_pos_gate: float
    gps_vel_gate: float
    baro_gate: float
    heading_gate: float
    mag_gate: float
    gps_delay_s: float
    imu_max_dt_s: float
    max_time_jump_s: float
    gps_min_satellites: int
    gps_max_eph_m: float
    gps_max_epv_m: float
    gps_timeout_s: float
    gps_reset_timeout_s: float
    mag_fusion: str
    mag_fusion_period_s: float
    mag_declination_deg: float
    mag_inclination_deg: float
    mag_strength_gauss: float
    initial_tilt_std_deg: float
    initial_yaw_std_deg: float
    initial_velocity_std_m_s: float
    initial_position_std_m: float
    initial_gyro_bias_std_rad_s: float
    initial_accel_bias_std_m_s2: float
    initial_baro_bias_std_m: float
    align_samples: int
    prearm_max_test_ratio: float
    converged_velocity_std_m_s: float
    converged_position_std_m: float
    converged_gyro_bias_std_rad_s: float
    gps_min_fused_s: float
    rate_filter_hz: float
    output_tau_pos_s: float
    output_tau_vel_s: float


@dataclass(frozen=True)
class EstimatorParams:
    source: str                  # "truth" or "ekf"
    ekf: EkfParams


_POSITIVE = dict(lo=0.0, lo_open=True)


def parse_ekf(sec: Section) -> EkfParams:
    n = sec.number
    ekf = EkfParams(
        gyro_noise_rad_s=n("gyro_noise_rad_s", **_POSITIVE),
        accel_noise_m_s2=n("accel_noise_m_s2", **_POSITIVE),
        gyro_bias_noise_rad_s2=n("gyro_bias_noise_rad_s2", lo=0.0),
        accel_bias_noise_m_s3=n("accel_bias_noise_m_s3", lo=0.0),
        baro_bias_noise_m_s=n("baro_bias_noise_m_s", lo=0.0),
        gps_pos_noise_m=n("gps_pos_noise_m", **_POSITIVE),
        gps_vel_noise_m_s=n("gps_vel_noise_m_s", **_POSITIVE),
        use_gps_accuracy=sec.boolean("use_gps_accuracy"),
        gps_vertical_scale=n("gps_vertical_scale", **_POSITIVE),
        baro_noise_m=n("baro_noise_m", **_POSITIVE),
        heading_noise_rad=n("heading_noise_rad", **_POSITIVE),
        mag_noise_gauss=n("mag_noise_gauss", **_POSITIVE),
        gps_pos_gate=n("gps_pos_gate", lo=1.0),
        gps_vel_gate=n("gps_vel_gate", lo=1.0),
        baro_gate=n("baro_gate", lo=1.0),
        heading_gate=n("heading_gate", lo=1.0),
        mag_gate=n("mag_gate", lo=1.0),
        gps_delay_s=n("gps_delay_s", lo=0.0, hi=1.0),
        imu_max_dt_s=n("imu_max_dt_s", lo=0.0, lo_open=True, hi=1.0),
        max_time_jump_s=n("max_time_jump_s", lo=0.0, lo_open=True),
        gps_min_satellites=sec.integer("gps_min_satellites", lo=0, hi=255),
        gps_max_eph_m=n("gps_max_eph_m", **_POSITIVE),
        gps_max_epv_m=n("gps_max_epv_m", **_POSITIVE),
        gps_timeout_s=n("gps_timeout_s", **_POSITIVE),
        gps_reset_timeout_s=n("gps_reset_timeout_s", lo=0.0, lo_open=True),
        mag_fusion=sec.string("mag_fusion", choices=MAG_FUSION_MODES),
        mag_fusion_period_s=n("mag_fusion_period_s", lo=0.0, hi=1.0),
        mag_declination_deg=n("mag_declination_deg", lo=-180.0, hi=180.0),
        mag_inclination_deg=n("mag_inclination_deg", lo=-90.0, hi=90.0),
        mag_strength_gauss=n("mag_strength_gauss", lo=0.0, lo_open=True, hi=2.0),
        initial_tilt_std_deg=n("initial_tilt_std_deg", **_POSITIVE),
        initial_yaw_std_deg=n("initial_yaw_std_deg", **_POSITIVE),
        initial_velocity_std_m_s=n("initial_velocity_std_m_s", **_POSITIVE),
        initial_position_std_m=n("initial_position_std_m", **_POSITIVE),
        initial_gyro_bias_std_rad_s=n("initial_gyro_bias_std_rad_s", **_POSITIVE),
        initial_accel_bias_std_m_s2=n("initial_accel_bias_std_m_s2", **_POSITIVE),
        initial_baro_bias_std_m=n("initial_baro_bias_std_m", **_POSITIVE),
        align_samples=sec.integer("align_samples", lo=1, hi=10000),
        prearm_max_test_ratio=n("prearm_max_test_ratio", **_POSITIVE),
        converged_velocity_std_m_s=n("converged_velocity_std_m_s", **_POSITIVE),
        converged_position_std_m=n("converged_position_std_m", **_POSITIVE),
        converged_gyro_bias_std_rad_s=n("converged_gyro_bias_std_rad_s", **_POSITIVE),
        gps_min_fused_s=n("gps_min_fused_s", lo=0.0),
        rate_filter_hz=n("rate_filter_hz", lo=0.0),
        output_tau_pos_s=n("output_tau_pos_s", lo=0.0, hi=10.0),
        output_tau_vel_s=n("output_tau_vel_s", lo=0.0, hi=10.0),
    )
    sec.finish()
    return ekf


def parse_estimator(data: Mapping, file: str | Path) -> EstimatorParams:
    sec = Section(data, file)
    source = sec.string("source", choices=ESTIMATOR_SOURCES)
    ekf = parse_ekf(sec.section("ekf"))
    sec.finish()
    return EstimatorParams(source, ekf)


def load_estimator_params(params: Params) -> EstimatorParams:
    """``estimator.yaml`` of the parameter directory, with the profile's source choice."""
    path = Path(params.source) / "estimator.yaml"
    est = parse_estimator(read_yaml(path), path)
    choice = params.profile.extensions.get("estimator", est.source)
    if choice not in ESTIMATOR_SOURCES:
        raise ConfigError(params.profile.file or params.profile.name, "estimator",
                          f"must be one of {', '.join(ESTIMATOR_SOURCES)}, got {choice!r}")
    return EstimatorParams(choice, est.ekf)
