# One registered environment: `import exo_gym` reads every envs/*.yaml into the Gymnasium registry.
# Adding an id is adding a file. Any env keyword can still be given to gymnasium.make().
id: exo_gym/OpenClose-v0
description: seed 001 opening (2.5 s) and closing gesture, device control
kwargs:
  task: open_close
  control: device
  device: serial
# what `exo-gym evaluate` varies per episode when it runs several (its default; --episodes 1: none)
variability:
  init_noise_deg: 2.0
  task_ranges: {open_s: [2.25, 2.75], close_s: [2.25, 2.75]}
