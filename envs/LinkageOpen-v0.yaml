# One registered environment: `import exo_gym` reads every envs/*.yaml into the Gymnasium registry.
# Adding an id is adding a file. Any env keyword can still be given to gymnasium.make().
id: exo_gym/LinkageOpen-v0
description: seed 001 linkage device opens the resistant (passive, hypertonic) TH1 hand in 2.5 s; action = servo speed
kwargs:
  task: open
  control: device
  device: linkage
  patient: passive
  recovery: 0.0
  hypertonia: 4.0
  w_jrf: 0.0
# what `exo-gym evaluate` varies per episode when it runs several (its default; --episodes 1: none)
variability:
  task_ranges: {open_s: [2.25, 2.75]}
