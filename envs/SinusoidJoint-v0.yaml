# One registered environment: `import exo_gym` reads every envs/*.yaml into the Gymnasium registry.
# Adding an id is adding a file. Any env keyword can still be given to gymnasium.make().
id: exo_gym/SinusoidJoint-v0
description: sinusoid, joint control of all 7 actuators (seed 000 virtual experiment)
kwargs:
  task: sinusoid
  control: joint
  device: serial
