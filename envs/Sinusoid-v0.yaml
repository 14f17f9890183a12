# One registered environment: `import exo_gym` reads every envs/*.yaml into the Gymnasium registry.
# Adding an id is adding a file. Any env keyword can still be given to gymnasium.make().
id: exo_gym/Sinusoid-v0
description: seed 000 eq. 1 sinusoidal flexion-extension, device control (TFD, TFP, TE)
kwargs:
  task: sinusoid
  control: device
  device: serial
# what `exo-gym evaluate` varies per episode when it runs several (its default; --episodes 1: none)
variability:
  init_noise_deg: 2.0
  task_ranges: {freq_hz: [0.4, 0.6]}
