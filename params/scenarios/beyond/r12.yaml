# Beyond the paper (SPEC §10): rotors 1 and 2 fail together at 20 s.  They are
# the only rotors with a positive pitch arm, so B2 W^2 B2^T is singular and the
# pseudo-inverse allocation cannot hold the vehicle: a test of the guard.
description: "rotors 1 and 2 fail at 20 s (singular allocation)"
manoeuvre: canonical
profile: paper
seed: 1
faults:
  - {t: 20.0, rotors: [1, 2], effectiveness: 0.0}
