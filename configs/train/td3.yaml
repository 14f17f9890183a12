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
exo_gym/Sinusoid-v0:
  env_kwargs: {recovery_range: [0.0, 1.0]}
