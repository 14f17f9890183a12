# One registered environment: `import exo_gym` reads every envs/*.yaml into the Gymnasium registry.
# Adding an id is adding a file. Any env keyword can still be given to gymnasium.make().
id: exo_gym/LinkageClose-v0
description: 'seed 001 linkage device: the patient closes the hand in 2.5 s, the device follows; action = servo speed'
kwargs:
  task: close
  control: device
  device: linkage
  patient: voluntary
  recovery: 1.0
  hypertonia: 1.0
  w_jrf: 0.0
# what `exo-gym evaluate` varies per episode when it runs several (its default; --episodes 1: none)
variability:
  task_ranges: {close_s: [2.25, 2.75]}
