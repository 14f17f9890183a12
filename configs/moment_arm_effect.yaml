name: moment_arm_effect
description: >
  Seed 000 Step 3 (model fidelity) feeding its virtual experiment: the sinusoid (eq. 1) under CMC and PID in
  joint control on the MoBL-ARMS finger, with MoBL's own muscle paths and with FDP's and FDS's sites moved to
  the default moment-arm data (configs/muscle_paths/mobl_ketchum1978.yaml, written by
  `exo-gym optimize-moment-arms`). Compare tracking, joint reaction forces and muscle forces (actuators.csv)
  at 15 % and 85 % recovery. (The parametric hand's optimised paths: configs/muscle_paths/ketchum1978.yaml,
  with hand: parametric.)
env: exo_gym/SinusoidJoint-v0
env_kwargs:
  timestep: 0.001  # the physics step of this study's figures in the README (the envs' default is 2 ms since issue 13)
controllers: [cmc_oracle, pid]
recoveries: [0.15, 0.85]
episodes: 1
seed: 0
variants:
  initial: {}
  optimised: {muscle_paths: muscle_paths/mobl_ketchum1978.yaml}   # relative to this file
