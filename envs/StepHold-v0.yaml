# step-and-hold for overshoot/settling, device control
# Mirrors exo_gym/registry.py (a test keeps them in sync). Any env kwarg can be added at gymnasium.make().
id: exo_gym/StepHold-v0
entry_point: exo_gym.env:ExoFingerEnv
kwargs:
  task: step_hold
  control: device
