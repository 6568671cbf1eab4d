# Paper Fig. 6: rotors 1, 3, 5, 7 fail totally at 20, 30, 40 and 50 s.
description: "rotors 1, 3, 5, 7 fail at 20, 30, 40, 50 s"
manoeuvre: canonical
profile: paper
seed: 1
faults:
  - {t: 20.0, rotors: [1], effectiveness: 0.0}
  - {t: 30.0, rotors: [3], effectiveness: 0.0}
  - {t: 40.0, rotors: [5], effectiveness: 0.0}
  - {t: 50.0, rotors: [7], effectiveness: 0.0}
