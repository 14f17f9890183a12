# PPO hyper-parameters (RL Baselines3 Zoo style): `default`, then per-env-id blocks on top; CLI flags win.
# Sinusoid: reward weights raised over the env defaults (effort 0.05 -> 0.3, JRF 0.01 -> 0.2) because with
# the defaults PPO learns to co-contract TFD against TE (JRF ~50 N RMS vs ~16 N for PID, measured at 90k steps);
# with (0.1, 0.05) it still reached ~33 N after 600k steps, with (0.3, 0.2) ~20 N (PID: 16-20 N).
default:
  policy: MlpPolicy
  n_timesteps: 200000
  n_envs: 4
  n_steps: 512          # x 4 envs = 2048 samples per update (about 5 episodes of 400 steps)
  batch_size: 256
  n_epochs: 10
  learning_rate: 3.0e-4
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  normalize: true
  policy_kwargs: {net_arch: [64, 64], log_std_init: -1.0}
# Small, careful PPO updates for residual policies: with the default block's (lr 3e-4, 10 epochs of 256,
# clip 0.2) the residual over CMC drifted away from its base (sinusoid, fixed evaluation episodes: return
# -138.5 at the start, -152.2 after 100k steps); with these it improved on it (measured, README).
_small_steps: &small_steps {learning_rate: 5.0e-5, n_steps: 1024, batch_size: 512, n_epochs: 5, clip_range: 0.1}
# The shipped agents' recipe (agents/*/README.md), an analysis recipe: on the full-state observation
# (observation: state) and, on the serial device, over seed 000's CMC on the plant (cmc_oracle; "cmc" when they
# were trained). A deployable recipe (observation: device, base pid or cmc) is the learning issue's. A residual over
# CMC (pid on the linkage, which CMC cannot drive) on episodes that vary in patient, reference, start posture and sensor noise (exo_gym.variability).
# Reward weights for the residual: tracking x10, effort 0.05, JRF 0.005. With the plain-PPO weights (effort 0.3,
# JRF 0.2) the JRF term is ~5x the tracking term at CMC's ~1 deg error, and a 66k-step residual traded tracking
# for load (sinusoid, recovery 0.85: RMSE 0.82 -> 1.93 deg, JRF 35 -> 30 N; measured). CMC's JRF is already
# 0.5-0.8x PID's on these tasks, inside the 1.1x bound. Exploration std e^-2 (x scale 0.25 = 0.034 of the
# action range): with e^-1 the exploration noise alone moved the finger by more than CMC's ~1 deg error, and
# 70k steps only got back to CMC's return on the fixed evaluation episodes (measured).
exo_gym/Sinusoid-v0:
  n_timesteps: 100000
  residual: {base: cmc_oracle, scale: 0.25}
  policy_kwargs: {net_arch: [64, 64], log_std_init: -2.0}
  <<: *small_steps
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
exo_gym/OpenClose-v0:
  n_timesteps: 100000
  residual: {base: cmc_oracle, scale: 0.25}
  policy_kwargs: {net_arch: [64, 64], log_std_init: -2.0}
  <<: *small_steps
  env_kwargs:
    observation: state
    recovery_range: [0.0, 1.0]
    w_track: 10.0
    w_effort: 0.05
    w_jrf: 0.005
    weakness_range: [0.0, 0.2]
    hypertonia_range: [1.0, 1.5]
    task_ranges: {open_s: [2.0, 3.0], close_s: [2.0, 3.0], hold_s: [0.3, 0.7], closed_deg: [[50, 70], [70, 90], [40, 60]]}
    init_noise_deg: 2.0
    sensor_noise_deg: 0.1
    sensor_noise_deg_s: 2.0
exo_gym/StepHold-v0:
  n_timesteps: 100000
  residual: {base: cmc_oracle, scale: 0.25}
  policy_kwargs: {net_arch: [64, 64], log_std_init: -2.0}
  <<: *small_steps
  env_kwargs:
    observation: state
    recovery_range: [0.0, 1.0]
    w_track: 10.0
    w_effort: 0.05
    w_jrf: 0.005
    weakness_range: [0.0, 0.2]
    hypertonia_range: [1.0, 1.5]
    task_ranges: {t_step: [0.3, 0.7], target_deg: [[35, 55], [45, 75], [30, 50]]}
    init_noise_deg: 2.0
    sensor_noise_deg: 0.1
    sensor_noise_deg_s: 2.0
# The linkage's opening: the default block's larger steps. With the small ones a 60k-step run stayed at its
# start (return -118.4 -> -118.1) although a constant correction of -0.25 alone gains 9 % (-109.8 -> -99.6;
# measured), and the servo's PID leaves little to spoil.
exo_gym/LinkageOpen-v0:
  n_timesteps: 60000
  residual: {base: pid, scale: 0.25}
  env_kwargs:
    observation: state
    hypertonia_range: [2.0, 6.0]
    task_ranges: {open_s: [2.0, 3.0]}
    sensor_noise_deg: 0.1
    sensor_noise_deg_s: 2.0
exo_gym/LinkageClose-v0:
  n_timesteps: 60000
  residual: {base: pid, scale: 0.25}
  policy_kwargs: {net_arch: [64, 64], log_std_init: -2.0}
  <<: *small_steps
  env_kwargs:
    observation: state
    recovery_range: [0.0, 1.0]
    task_ranges: {close_s: [2.0, 3.0]}
    sensor_noise_deg: 0.1
    sensor_noise_deg_s: 2.0
