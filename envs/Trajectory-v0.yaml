# One registered environment: `import exo_gym` reads every envs/*.yaml into the Gymnasium registry.
# Adding an id is adding a file. Any env keyword can still be given to gymnasium.make().
id: exo_gym/Trajectory-v0
description: "follow recorded joint angles (motion=PATH: OpenSim .mot/.sto or CSV; default a synthetic grasp-release), device control (TFD, TFP, TE)"
kwargs:
  task: trajectory
  control: device
  device: serial
