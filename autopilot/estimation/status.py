"""What the estimator reports: the ESTIMATOR_STATUS flags, its counters of refused data,
and the snapshot telemetry and the pre-arm checks read (:class:`EstimatorStatus`).

Owns: the flag values (MAVLink's ESTIMATOR_STATUS_FLAGS and the SYS_STATUS AHRS bit),
the counter names and the status snapshot.
Must not: compute a status: the filter (:mod:`autopilot.estimation.ekf`) fills it in.
"""

from __future__ import annotations

from dataclasses import dataclass

# MAVLink ESTIMATOR_STATUS_FLAGS
ESTIMATOR_ATTITUDE = 1
ESTIMATOR_VELOCITY_HORIZ = 2
ESTIMATOR_VELOCITY_VERT = 4
ESTIMATOR_POS_HORIZ_REL = 8
ESTIMATOR_POS_HORIZ_ABS = 16
ESTIMATOR_POS_VERT_ABS = 32
ESTIMATOR_CONST_POS_MODE = 128
ESTIMATOR_PRED_POS_HORIZ_REL = 256
ESTIMATOR_PRED_POS_HORIZ_ABS = 512
ESTIMATOR_GPS_GLITCH = 1024
ESTIMATOR_ACCEL_ERROR = 2048
#: MAVLink MAV_SYS_STATUS_SENSOR AHRS bit (SYS_STATUS onboard_control_sensors_*).
MAV_SYS_STATUS_AHRS = 0x200000

COUNTER_NAMES = (
    "imu_nan", "imu_time_rejected", "imu_gaps",
    "mag_nan", "mag_time_rejected", "mag_rejected",
    "baro_nan", "baro_time_rejected", "baro_rejected",
    "gps_nan", "gps_time_rejected", "gps_quality_rejected",
    "gps_pos_rejected", "gps_vel_rejected", "gps_resets",
    "time_resyncs", "fusions_dropped",
)


@dataclass(frozen=True)
class EstimatorStatus:
    """A snapshot for telemetry and pre-arm checks."""

    time_usec: int
    aligned: bool
    gps_aiding: bool
    converged: bool
    not_converged: tuple          # reasons, e.g. ("yaw std 3.1 deg > 2",)
    flags: int                    # ESTIMATOR_STATUS_FLAGS
    ahrs_healthy: bool            # SYS_STATUS MAV_SYS_STATUS_AHRS health
    vel_ratio: float
    pos_horiz_ratio: float
    pos_vert_ratio: float
    mag_ratio: float
    baro_ratio: float
    #: GPS position fused within ``gps_timeout_s`` and the horizontal position std within
    #: ``converged_position_std_m``: good enough to hold a position
    horizontal_position_ok: bool
    pos_horiz_accuracy: float     # m (1 sigma, the larger horizontal axis)
    pos_vert_accuracy: float      # m
    vel_accuracy: float           # m/s
    tilt_std_deg: float
    yaw_std_deg: float
    gyro_bias: tuple              # rad/s
    accel_bias: tuple             # m/s^2
    baro_offset_m: float
    counters: dict

    def prearm_message(self) -> str | None:
        """``estimator not converged: ...`` or None when converged."""
        if self.converged:
            return None
        return "estimator not converged: " + "; ".join(self.not_converged)
