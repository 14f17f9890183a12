# step-and-hold, joint control of all 7 actuators
# Mirrors exo_gym/registry.py (a test keeps them in sync). Any env kwarg can be added at gymnasium.make().
id: exo_gym/StepHoldJoint-v0
entry_point: exo_gym.env:ExoFingerEnv
kwargs:
  task: step_hold
  control: joint
