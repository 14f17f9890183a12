"""Experiment configs (paper reproductions, sweeps, training, design optimisation), installed as the package data
``exo_gym.configs``."""
