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
    if not spec.strip():  # Path('') is '.', the current folder: never an agent the user named
        raise _unknown(spec)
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
    raise _unknown(spec)


def _unknown(spec: str) -> ParameterError:
    return ParameterError(
        f"controller={spec!r} is unknown; valid values are {', '.join(map(repr, CONTROLLERS))}, a trained agent (.zip or "
        "run folder) or your own class as module:Class / file.py:Class"
    )


def check_controller_spec(spec) -> None:
    """Refuse, by name and before any env is built, a spec that :func:`make_controller` could never resolve: an
    empty or unknown name, an agent path that does not exist. (Whether a controller can drive a given env is for
    :func:`make_controller` and :func:`exo_gym.controllers.base.check_actions` to say.)"""
    if not isinstance(spec, str) or spec in CONTROLLERS:
        return
    if not spec.strip():
        raise _unknown(spec)
    p = Path(spec)
    if ":" in spec and not (p and p.exists()) and spec.rsplit(":", 1)[1]:
        return
    if p is not None and (p.suffix == ".zip" or p.is_dir()):
        if not p.exists():
            raise ParameterError(f"controller={spec!r} does not exist")
        return
    raise _unknown(spec)
