algo: ppo
env: exo_gym/OpenClose-v0
timesteps: 100000
physics_timestep_s: 0.001  # trained at 1 ms (the default physics step until issue 13 made it 2 ms)
n_envs: 4
seed: 1
env_kwargs:
  observation: state  # the full state (analysis tier): trained before the device observation existed
  recovery_range:
  - 0.0
  - 1.0
  w_track: 10.0
  w_effort: 0.05
  w_jrf: 0.005
  weakness_range:
  - 0.0
  - 0.2
  hypertonia_range:
  - 1.0
  - 1.5
  task_ranges:
    open_s:
    - 2.0
    - 3.0
    close_s:
    - 2.0
    - 3.0
    hold_s:
    - 0.3
    - 0.7
    closed_deg:
    - - 50
      - 70
    - - 70
      - 90
    - - 40
      - 60
  init_noise_deg: 2.0
  sensor_noise_deg: 0.1
  sensor_noise_deg_s: 2.0
  hand: mobl
normalize: true
hyperparams:
  policy: MlpPolicy
  n_steps: 1024
  batch_size: 512
  n_epochs: 5
  learning_rate: 5.0e-05
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.1
  ent_coef: 0.0
  policy_kwargs:
    net_arch:
    - 64
    - 64
    log_std_init: -2.0
eval_freq: 10000
checkpoint_freq: 10000
eval_episodes: 6
residual:
  base: cmc_oracle  # "cmc" when it was trained: the CMC on the plant (now cmc_oracle)
  scale: 0.25
