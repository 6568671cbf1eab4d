# The paper's plant: no motor lag, ideal rotor-speed measurement, gusts on, and
# no ground (the paper's model has none: the manoeuvre ends hovering at z = 0).
description: "paper reproduction: no motor lag, noiseless rotor speeds, gusts on, no ground"
vehicle:
  motor_time_constant_s: 0.0
plant:
  ground: false
  rotor_speed_noise_std_rad_s: 0.0
  gusts: {enabled: true}
