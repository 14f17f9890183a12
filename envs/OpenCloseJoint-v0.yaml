# open/close gesture, joint control of all 7 actuators
# Mirrors exo_gym/registry.py (a test keeps them in sync). Any env kwarg can be added at gymnasium.make().
id: exo_gym/OpenCloseJoint-v0
entry_point: exo_gym.env:ExoFingerEnv
kwargs:
  task: open_close
  control: joint
