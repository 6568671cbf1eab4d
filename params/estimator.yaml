# The state the controller flies on (autopilot/estimation/).  A profile overrides the
# source with `estimator: truth` or `estimator: ekf`.
#   truth: the simulator's true state (the paper's setting; no sensors simulated)
#   ekf:   the EKF's estimate from the simulated sensors (params/sensors.yaml)
source: truth

# The EKF (autopilot/estimation/ekf.py).  Names in brackets are the PX4 EKF2
# parameters each value stands for, with PX4's default unless said otherwise.
ekf:
  # ---- process noise
  gyro_noise_rad_s: 0.015            # [EKF2_GYR_NOISE]
  accel_noise_m_s2: 0.35             # [EKF2_ACC_NOISE]
  gyro_bias_noise_rad_s2: 0.001      # [EKF2_GYR_B_NOISE]
  accel_bias_noise_m_s3: 0.003       # [EKF2_ACC_B_NOISE]
  baro_bias_noise_m_s: 0.005         # [EKF2_BARO_BIAS_NSD-like: PX4 0.005 m/s/sqrt(Hz)
                                     #  for its separate baro bias estimator]
  # ---- measurement noise (PX4 uses the larger of these and the receiver's eph/epv)
  gps_pos_noise_m: 0.5               # [EKF2_GPS_P_NOISE]
  gps_vel_noise_m_s: 0.3             # [EKF2_GPS_V_NOISE]
  use_gps_accuracy: true             # noise = max(gps_pos_noise_m, eph) as PX4
  gps_vertical_scale: 1.5            # vertical GPS noise = 1.5 x horizontal (PX4's
                                     # GPS height noise is 1.5 x the horizontal)
  baro_noise_m: 3.5                  # [EKF2_BARO_NOISE]
  heading_noise_rad: 0.3             # [EKF2_HEAD_NOISE] (mag_fusion: heading)
  mag_noise_gauss: 0.05              # [EKF2_MAG_NOISE]  (mag_fusion: 3axis)
  # ---- innovation gates, in standard deviations
  gps_pos_gate: 5.0                  # [EKF2_GPS_P_GATE]
  gps_vel_gate: 5.0                  # [EKF2_GPS_V_GATE]
  baro_gate: 5.0                     # [EKF2_BARO_GATE]
  heading_gate: 2.6                  # [EKF2_HDG_GATE]
  mag_gate: 3.0                      # [EKF2_MAG_GATE]
  # ---- sensor timing
  gps_delay_s: 0.12                  # [EKF2_GPS_DELAY, PX4 0.11]: set to the receiver's
                                     # latency (sensors.yaml gps.latency_s)
  imu_max_dt_s: 0.05                 # a longer IMU gap is predicted over this at most
  # A sample stamped more than this after the last one of its sensor is a time jump:
  # rejected, unless 5 samples in a row agree on the new time (then taken: a re-sync)
  max_time_jump_s: 1.0
  # ---- GPS quality checks before a sample is used
  gps_min_satellites: 6              # [EKF2_REQ_NSATS]
  gps_max_eph_m: 3.0                 # [EKF2_REQ_EPH]
  gps_max_epv_m: 5.0                 # [EKF2_REQ_EPV]
  gps_timeout_s: 1.0                 # no GPS fused this long: horizontal position lost
  # GPS position rejected this long in a row: reset position to the GPS (a jump that
  # stays; PX4 resets after EKF2_NOAID_TOUT-like timeouts, 5 s)
  gps_reset_timeout_s: 5.0
  # ---- magnetometer: `heading` fuses the tilt-compensated heading (EKF2's yaw fusion);
  # `3axis` the three field components against the known Earth field (EKF2's 3-axis
  # fusion, without its field states): the field's direction also tells the tilt,
  # which makes a horizontal accelerometer bias observable without yaw motion.
  mag_fusion: 3axis
  # Magnetometer samples are averaged and the mean fused every this long (20 Hz: a
  # fifth of the cost of fusing each 100 Hz sample, the same information), in a
  # control period that has no baro or GPS fusion to run (one fusion per period)
  mag_fusion_period_s: 0.05
  # The Earth field at the home (PX4 looks it up in its WMM tables at the GPS
  # position; here the values of sensors.yaml earth_field)
  mag_declination_deg: 2.05
  mag_inclination_deg: 63.26
  mag_strength_gauss: 0.4786
  # ---- initial uncertainty (std)
  initial_tilt_std_deg: 2.0
  initial_yaw_std_deg: 10.0
  initial_velocity_std_m_s: 0.5      # [EKF2 initial velocity variance 0.5^2]
  initial_position_std_m: 0.5
  initial_gyro_bias_std_rad_s: 0.01  # [EKF2_GBIAS_INIT 0.1 is for PX4's delta angle
                                     #  form; 0.01 rad/s covers a 0.5 deg/s turn-on bias]
  initial_accel_bias_std_m_s2: 0.2   # [EKF2_ABIAS_INIT]
  initial_baro_bias_std_m: 1.0
  # ---- alignment and convergence (pre-arm: "estimator not converged: ...")
  align_samples: 40                  # IMU samples averaged for the first attitude
  # Largest innovation test ratio (GPS velocity, position, height, magnetometer) for
  # arming [COM_ARM_EKF_VEL, _POS, _HGT, _YAW]
  prearm_max_test_ratio: 0.5
  converged_velocity_std_m_s: 0.3
  converged_position_std_m: 1.0
  converged_gyro_bias_std_rad_s: 0.002
  gps_min_fused_s: 5.0               # GPS fused without a rejection this long
  # ---- the rates given to the controller: gyro minus estimated bias, through a
  # first-order low-pass of this cut-off (0: none)
  rate_filter_hz: 0.0
  # ---- the position and velocity handed on: each fusion's correction fed in over this
  # time constant (0: the filter's state as it is) [EKF2_TAU_POS, EKF2_TAU_VEL]
  output_tau_pos_s: 0.25
  output_tau_vel_s: 0.25
