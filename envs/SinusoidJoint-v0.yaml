# One registered environment: `import exo_gym` reads every envs/*.yaml into the Gymnasium registry.
# Adding an id is adding a file. Any env keyword can still be given to gymnasium.make().
id: exo_gym/SinusoidJoint-v0
description: sinusoid, joint control of all 7 actuators (seed 000 virtual experiment)
kwargs:
  task: sinusoid
  control: joint
  device: serial
# what `exo-gym evaluate` varies per episode when it runs several (its default; --episodes 1: none)
variability:
  init_noise_deg: 2.0
  task_ranges: {freq_hz: [0.4, 0.6]}
