"""Controllers behind one protocol: ``reset(env)`` then ``act(obs, env) -> action``.

Inside the package, imports go one way: :mod:`~exo_gym.controllers.base` (the protocol, shared checks) <-
:mod:`~exo_gym.controllers.pid`, :mod:`~exo_gym.controllers.cmc_qp` <- :mod:`~exo_gym.controllers.registry`
(the named ones) <- :mod:`exo_gym.residual` <- :mod:`~exo_gym.controllers.policy` <-
:mod:`~exo_gym.controllers.factory` (``make_controller``).
"""

from exo_gym.controllers.base import Controller
from exo_gym.controllers.factory import make_controller
from exo_gym.controllers.registry import CONTROLLERS

__all__ = ["CONTROLLERS", "Controller", "make_controller"]
