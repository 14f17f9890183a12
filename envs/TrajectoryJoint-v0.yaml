# One registered environment: `import exo_gym` reads every envs/*.yaml into the Gymnasium registry.
# Adding an id is adding a file. Any env keyword can still be given to gymnasium.make().
id: exo_gym/TrajectoryJoint-v0
description: "follow recorded joint angles (motion=PATH: OpenSim .mot/.sto or CSV), joint control (all actuators, seed 000's CMC setting)"
kwargs:
  task: trajectory
  control: joint
  device: serial
