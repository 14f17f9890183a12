name: stiffness_study
description: >
  Seed 000 Figs. 8-9: the paper's low (250/275/500/600 N/m) vs high (800/900/1000/1100 N/m) exoskeleton
  spring sets on the sinusoidal flexion-extension (its eq. 1), CMC in joint control (all seven actuators,
  finger muscles capped at the recovery level: a pathological finger). Compare finger tracking (RMSE),
  exo-link angle fluctuation (exo deg) and joint reaction forces (JRF).
env: exo_gym/SinusoidJoint-v0
env_kwargs:
  timestep: 0.001  # the physics step of this study's figures in the README (the envs' default is 2 ms since issue 13)
controllers: [cmc_oracle, pid]
recoveries: [0.15]
episodes: 1
seed: 0
variants:
  low: {stiffness: low}
  high: {stiffness: high}
