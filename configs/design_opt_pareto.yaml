name: design_opt_pareto
description: >
  Seed 000's future-work study as a multi-objective one: the Pareto front of tracking RMSE vs joint reaction
  force vs exotendon force over the serial device's eight design variables (NSGA-II), CMC on the sinusoid at
  recovery 0.15 and 0.85, with seed 000's low and high spring sets placed against it. The weights pick
  best_design.yaml off the front. About 5 min on 2 cores.
device: serial
tasks: [exo_gym/Sinusoid-v0]
env_kwargs:
  timestep: 0.001  # the physics step of this study's figures in the README (the envs' default is 2 ms since issue 13)
controller: cmc_oracle
recoveries: [0.15, 0.85]
seed: 0
variables:
  k1: {low: 100, high: 3000, log: true}   # N/m; seed 000's sets: 250 (low) / 800 (high)
  k2: {low: 100, high: 3000, log: true}   # 275 / 900
  k3: {low: 100, high: 3000, log: true}   # 500 / 1000
  k4: {low: 100, high: 3000, log: true}   # 600 / 1100
  pulley_radius_m: [0.007, 0.014]         # m; tension limit 27-55 N with the SH-0254 servo (default 10 mm)
  standoff_m: [0.004, 0.015]              # m; dorsal height of the exo bars (default 8 mm): TE's moment arm
  guide_offset_m: [0.001, 0.008]          # m; cable guides beyond the surface (default 3 mm): every exotendon's arm
  link_length_frac: [0.6, 0.95]           # exo link / phalanx length (default 0.9): where the straps attach
mode: pareto
objectives: {tracking: 1.0, force: 0.2, jrf: 0.5}
sampler: nsga2
population: 16
trials: 128
constraints: {max_saturation: 0.1}
