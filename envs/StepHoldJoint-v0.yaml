# One registered environment: `import exo_gym` reads every envs/*.yaml into the Gymnasium registry.
# Adding an id is adding a file. Any env keyword can still be given to gymnasium.make().
id: exo_gym/StepHoldJoint-v0
description: step-and-hold, joint control of all 7 actuators
kwargs:
  task: step_hold
  control: joint
  device: serial
