# Paper Fig. 2-3: the canonical manoeuvre without faults.
description: "canonical manoeuvre, no faults"
manoeuvre: canonical
profile: paper
seed: 1
faults: []
