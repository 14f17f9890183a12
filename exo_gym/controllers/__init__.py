"""Controllers behind one protocol: ``reset(env)`` then ``act(obs, env) -> action``."""

from exo_gym.controllers.base import CONTROLLERS, Controller, make_controller

__all__ = ["CONTROLLERS", "Controller", "make_controller"]
