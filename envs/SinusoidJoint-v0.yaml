# sinusoid, joint control of all 7 actuators (seed 000 virtual experiment)
# Mirrors exo_gym/registry.py (a test keeps them in sync). Any env kwarg can be added at gymnasium.make().
id: exo_gym/SinusoidJoint-v0
entry_point: exo_gym.env:ExoFingerEnv
kwargs:
  task: sinusoid
  control: joint
