# seed 001 opening (2.5 s) and closing gesture, device control
# Mirrors exo_gym/registry.py (a test keeps them in sync). Any env kwarg can be added at gymnasium.make().
id: exo_gym/OpenClose-v0
entry_point: exo_gym.env:ExoFingerEnv
kwargs:
  task: open_close
  control: device
