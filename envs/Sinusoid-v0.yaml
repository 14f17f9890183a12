# One registered environment: `import exo_gym` reads every envs/*.yaml into the Gymnasium registry.
# Adding an id is adding a file. Any env keyword can still be given to gymnasium.make().
id: exo_gym/Sinusoid-v0
description: seed 000 eq. 1 sinusoidal flexion-extension, device control (TFD, TFP, TE)
kwargs:
  task: sinusoid
  control: device
  device: serial
