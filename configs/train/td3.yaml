default:
  policy: MlpPolicy
  n_timesteps: 100000
  n_envs: 1
  learning_rate: 1.0e-3
  buffer_size: 200000
  batch_size: 256
  learning_starts: 2000
  gamma: 0.98
  train_freq: 1
  gradient_steps: 1
  normalize: true
  policy_kwargs: {net_arch: [64, 64]}
# the same env and residual as PPO's recipe (configs/train/ppo.yaml), for the comparison in
# agents/ppo_residual_sinusoid/README.md
exo_gym/Sinusoid-v0:
  residual: {base: cmc_oracle, scale: 0.25}
  env_kwargs:
    observation: state
    recovery_range: [0.0, 1.0]
    w_track: 10.0
    w_effort: 0.05
    w_jrf: 0.005
    weakness_range: [0.0, 0.2]
    hypertonia_range: [1.0, 1.5]
    task_ranges: {freq_hz: [0.3, 0.7], amplitude_deg: [[20, 30], [30, 38]], offset_deg: [[25, 35], [38, 45]]}
    init_noise_deg: 2.0
    sensor_noise_deg: 0.1
    sensor_noise_deg_s: 2.0
