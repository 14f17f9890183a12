name: design_sweep
description: controllers x recovery levels x the two spring sets of seed 000, device control on the sinusoid
env: exo_gym/Sinusoid-v0
env_kwargs:
  timestep: 0.001  # the physics step of this study's figures in the README (the envs' default is 2 ms since issue 13)
controllers: [pid, cmc_oracle]
recoveries: [0.15, 0.5, 0.85]
seeds: [0]
grid:
  stiffness: [low, high]
