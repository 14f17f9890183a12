algo: ppo
env: exo_gym/LinkageOpen-v0
timesteps: 60000
physics_timestep_s: 0.001  # trained at 1 ms (the default physics step until issue 13 made it 2 ms)
n_envs: 4
seed: 0
env_kwargs:
  observation: state  # the full state (analysis tier): trained before the device observation existed
  hypertonia_range:
  - 2.0
  - 6.0
  task_ranges:
    open_s:
    - 2.0
    - 3.0
  sensor_noise_deg: 0.1
  sensor_noise_deg_s: 2.0
  hand: mobl
normalize: true
hyperparams:
  policy: MlpPolicy
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  learning_rate: 0.0003
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs:
    net_arch:
    - 64
    - 64
    log_std_init: -1.0
eval_freq: 6000
checkpoint_freq: 6000
eval_episodes: 6
residual:
  base: pid
  scale: 0.25
