name: design_opt_small
description: >
  Seed 000's future-work study, small: the serial device's springs k1..k4 and exotendon guide offset chosen by TPE for
  CMC-driven tracking of the sinusoid (seed 000 eq. 1) at recovery 0.15 and 0.85, on the weighted sum of tracking
  RMSE, exotendon force and joint reaction force (seed 000 sec. V), against seed 000's low and high spring sets.
  About 3 min on 2 cores.
device: serial
tasks: [exo_gym/Sinusoid-v0]
env_kwargs:
  timestep: 0.001  # the physics step of this study's figures in the README (the envs' default is 2 ms since issue 13)
controller: cmc_oracle
recoveries: [0.15, 0.85]
seed: 0
variables:
  k1: {low: 100, high: 3000, log: true}   # N/m; seed 000's sets: 250 (low) .. 800 (high)
  k2: {low: 100, high: 3000, log: true}
  k3: {low: 100, high: 3000, log: true}
  k4: {low: 100, high: 3000, log: true}
  guide_offset_m: [0.001, 0.008]          # m; every exotendon's moment arm = phalanx radius (+ stand-off) + this
mode: weighted
objectives: {tracking: 1.0, force: 0.2, jrf: 0.5}
sampler: tpe
trials: 40
constraints: {max_saturation: 0.1}
