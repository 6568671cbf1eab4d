# The paper's plant with a model error the controller does not know:
# mass +20 %, inertias +30 % (the controller keeps the nominal values).
description: "paper profile, plant mass +20 % and inertias +30 %"
vehicle:
  motor_time_constant_s: 0.0
plant:
  ground: false
  rotor_speed_noise_std_rad_s: 0.0
  gusts: {enabled: true}
  model_error: {mass_scale: 1.2, inertia_scale: 1.3}
