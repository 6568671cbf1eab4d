# Paper Fig. 5: rotors 1, 4, 6, 7 fail totally at 20 s.
description: "rotors 1, 4, 6, 7 fail at 20 s"
manoeuvre: canonical
profile: paper
seed: 1
faults:
  - {t: 20.0, rotors: [1, 4, 6, 7], effectiveness: 0.0}
