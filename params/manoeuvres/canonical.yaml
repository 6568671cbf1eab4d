# The canonical manoeuvre (SPEC §10), NED metres, from rest at the origin.
# At time t the named axes move from their current demand to the target:
# with `rate` (m/s) as a ramp, without it as a step.
duration_s: 95.0
setpoints:
  - {t: 0.0,  z: -10.0, rate: 1.0}   # 0-10 s: climb at 1 m/s to 10 m
  - {t: 15.0, x: 5.0}
  - {t: 35.0, y: 5.0}
  - {t: 55.0, x: 0.0}
  - {t: 65.0, y: 0.0}
  - {t: 75.0, z: 0.0, rate: 1.0}     # 75-85 s: descend at 1 m/s to the ground
