"""The registered environments, one YAML file per id (installed as the package data ``exo_gym.envs``)."""
