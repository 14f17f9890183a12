# seed 000 eq. 1 sinusoidal flexion-extension, device control (TFD, TFP, TE)
# Mirrors exo_gym/registry.py (a test keeps them in sync). Any env kwarg can be added at gymnasium.make().
id: exo_gym/Sinusoid-v0
entry_point: exo_gym.env:ExoFingerEnv
kwargs:
  task: sinusoid
  control: device
