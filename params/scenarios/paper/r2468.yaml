# Paper Fig. 4: rotors 2, 4, 6, 8 fail totally at 20 s.
description: "rotors 2, 4, 6, 8 fail at 20 s"
manoeuvre: canonical
profile: paper
seed: 1
faults:
  - {t: 20.0, rotors: [2, 4, 6, 8], effectiveness: 0.0}
