# First-order motor lag and noisy rotor-speed measurements, gusts on.
description: "30 ms motor lag, 1 rad/s rotor-speed noise, gusts on"
vehicle:
  motor_time_constant_s: 0.030
plant:
  rotor_speed_noise_std_rad_s: 1.0
  gusts: {enabled: true}
