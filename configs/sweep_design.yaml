name: design_sweep
description: controllers x recovery levels x the two spring sets of seed 000, device control on the sinusoid
env: exo_gym/Sinusoid-v0
controllers: [pid, cmc]
recoveries: [0.15, 0.5, 0.85]
seeds: [0]
grid:
  stiffness: [low, high]
