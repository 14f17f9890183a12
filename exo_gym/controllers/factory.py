"""``make_controller``: a controller from a name, a trained agent's path, a user's class, or an object.

The top of :mod:`exo_gym.controllers`: it imports the registry of named controllers
(:mod:`exo_gym.controllers.registry`) and, for a path, the trained-agent controller
(:mod:`exo_gym.controllers.policy`); no controller module imports it.
"""

from __future__ import annotations

from pathlib import Path

from exo_gym.controllers.base import Controller, as_controller, load_controller
from exo_gym.controllers.registry import CONTROLLERS, named_factory
from exo_gym.errors import ParameterError


def make_controller(spec, env=None, **kw) -> Controller:
    """A controller by name (``pid``, ``cmc``, ``none``), the path of a trained agent (a model ``.zip`` or
    a run/agent folder; loading it runs pickle code, so only paths the user names are loaded), a user's class
    as ``module:Class`` or ``path/file.py:Class``, or a controller object (returned as it is). With ``env``,
    the env's own entry for the name comes first (its device's controller, e.g. the linkage's ``pid``)."""
    if not isinstance(spec, str):
        if kw:
            raise ParameterError(f"controller={spec!r} is already built; keyword arguments {sorted(kw)} do not apply")
        return as_controller(spec)
    factory = named_factory(spec, env)
    if factory is not None:
        return factory(**kw)
    p = Path(spec)
    if ":" in spec and not p.exists():
        return load_controller(spec, **kw)
    if p.suffix == ".zip" or p.is_dir():
        if not p.exists():
            raise ParameterError(f"controller={spec!r} does not exist")
        from exo_gym.controllers.policy import PolicyController

        return PolicyController(p)
    raise ParameterError(
        f"controller={spec!r} is unknown; valid values are {', '.join(map(repr, CONTROLLERS))}, a trained agent (.zip or "
        "run folder) or your own class as module:Class / file.py:Class"
    )
