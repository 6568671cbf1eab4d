# Paper Fig. 7: rotors 2, 4, 6, 8 at 50 % from 20 s, rotors 1 and 3 fail at 30 s.
description: "rotors 2, 4, 6, 8 at 50 % from 20 s; 1 and 3 fail at 30 s"
manoeuvre: canonical
profile: paper
seed: 1
faults:
  - {t: 20.0, rotors: [2, 4, 6, 8], effectiveness: 0.5}
  - {t: 30.0, rotors: [1, 3], effectiveness: 0.0}
