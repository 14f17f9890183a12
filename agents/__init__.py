"""The shipped agents (zip + VecNormalize statistics + card), installed as the package data ``exo_gym.agents``."""
