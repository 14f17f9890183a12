name: recovery_whatif
description: >
  Seed 000 Fig. 10: improving rehabilitation simulated by raising the cap u_max on finger-muscle
  excitation (15 % vs 85 %, plus a finer sweep), CMC in joint control on the sinusoid with the high spring
  set. The force distribution between finger muscles (FDP, FDS, EDC, EIP) and exotendons (TFD, TFP, TE)
  is in actuators.csv; summary.md sums it per recovery level.
env: exo_gym/SinusoidJoint-v0
env_kwargs:
  timestep: 0.001  # the physics step of this study's figures in the README (the envs' default is 2 ms since issue 13)
controllers: [cmc_oracle]
recoveries: [0.0, 0.05, 0.1, 0.15, 0.25, 0.35, 0.5, 0.65, 0.85, 1.0]
episodes: 1
seed: 0
variants:
  high: {stiffness: high}
