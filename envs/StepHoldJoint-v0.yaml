# One registered environment: `import exo_gym` reads every envs/*.yaml into the Gymnasium registry.
# Adding an id is adding a file. Any env keyword can still be given to gymnasium.make().
id: exo_gym/StepHoldJoint-v0
description: step-and-hold, joint control of all 7 actuators
kwargs:
  task: step_hold
  control: joint
  device: serial
# what `exo-gym evaluate` varies per episode when it runs several (its default; --episodes 1: none)
variability:
  init_noise_deg: 2.0
  task_ranges: {target_deg: [[40, 50], [55, 65], [35, 45]]}
