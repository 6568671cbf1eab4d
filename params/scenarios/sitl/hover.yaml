# A short SITL check: climb to 2 m at 1 m/s and hold.
description: "climb to 2 m and hover"
duration_s: 10.0
setpoints:
  - {t: 0.0, z: -2.0, rate: 1.0}
profile: paper
seed: 1
faults: []
