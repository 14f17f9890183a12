"""The Controller protocol and the controller registry.

A controller is reset with the (unwrapped) environment it will drive and is then asked, once per
control step, for an action in the env's action space. Model-based controllers read the state through
``env.sim`` (named accessors, ``env.layout``) and the reference through ``env.current_reference()``;
learned controllers use ``obs``.

Controllers are chosen by capability, not by device: ``make_controller(name, env)`` takes the env's own
entry for ``name`` when its device brings one (``env.controller_entries()``, e.g. the linkage's speed PID
for ``pid``), else the generic controller, which checks in ``reset`` that the env offers what it needs
(e.g. PID's and CMC's allocations need device actuators with ``tendon_actuation``).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from exo_gym.errors import ParameterError
from exo_gym.fileio import load_object


@runtime_checkable
class Controller(Protocol):
    name: str

    def reset(self, env) -> None: ...

    def act(self, obs: np.ndarray, env) -> np.ndarray: ...


class ZeroController:
    """The passive device: whatever the env's device commands when passive (``env.passive_action()``: zero
    tension on every exotendon; the linkage slackens its cable, then holds the servo)."""

    name = "none"

    def reset(self, env) -> None:
        del env

    def act(self, obs, env) -> np.ndarray:
        del obs
        return env.passive_action()


def _pid(**kw):
    from exo_gym.controllers.pid import PIDController

    return PIDController(**kw)


def _cmc(**kw):
    from exo_gym.controllers.cmc_qp import CMCController

    return CMCController(**kw)


CONTROLLERS = {"pid": _pid, "cmc": _cmc, "none": lambda **kw: ZeroController(**kw)}


def load_controller(spec: str, **kw) -> Controller:
    """A user's controller from ``module:Class`` or ``path/file.py:Class``: the class is instantiated with
    ``kw`` (none from the CLI) and must have ``reset(env)`` and ``act(obs, env)``; its ``name`` (default: the
    class name) labels its rows."""
    obj = load_object(spec, "controller")
    if isinstance(obj, type) or (callable(obj) and not _is_controller(obj)):  # a class or a factory
        try:
            obj = obj(**kw)
        except TypeError as e:
            raise ParameterError(f"controller={spec!r} cannot be built with {kw or 'no arguments'} ({e})") from None
    return as_controller(obj, spec)


def _is_controller(obj) -> bool:
    return callable(getattr(obj, "reset", None)) and callable(getattr(obj, "act", None))


def as_controller(obj, label: str | None = None) -> Controller:
    """``obj`` checked to be a controller (``reset(env)``, ``act(obs, env)``); it gets a ``name`` if it has none."""
    if isinstance(obj, type) or not _is_controller(obj):
        raise ParameterError(f"controller={label or obj!r} is not a controller: it needs the methods reset(env) and "
                             "act(obs, env) (README: 'Your own controller')")
    if not isinstance(getattr(obj, "name", None), str):
        try:
            obj.name = type(obj).__name__
        except AttributeError:
            raise ParameterError(f"controller={label or obj!r} has no str `name` and cannot be given one") from None
    return obj


def check_actions(ctrl: Controller, env) -> None:
    """Run ``ctrl`` for one step of ``env`` (reset first) and refuse it, naming it, when its action does not fit
    the env's action space (shape, finite values)."""
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    ctrl.reset(u)
    a = np.asarray(ctrl.act(obs, u), dtype=float)
    shape = u.action_space.shape
    if a.shape != shape:
        raise ParameterError(f"controller={ctrl.name!r} returns actions of shape {a.shape}, but this env's action "
                             f"space is {shape} (in [-1, 1]); see `exo-gym envs` for the layout")
    if not np.all(np.isfinite(a)):
        raise ParameterError(f"controller={ctrl.name!r} returned a non-finite action {a.tolist()}")


def make_controller(spec, env=None, **kw) -> Controller:
    """A controller by name (``pid``, ``cmc``, ``none``), the path of a trained agent (a model ``.zip`` or
    a run/agent folder; loading it runs pickle code, so only paths the user names are loaded), a user's class
    as ``module:Class`` or ``path/file.py:Class``, or a controller object (returned as it is). With ``env``,
    the env's own entry for the name comes first (its device's controller, e.g. the linkage's ``pid``)."""
    if not isinstance(spec, str):
        if kw:
            raise ParameterError(f"controller={spec!r} is already built; keyword arguments {sorted(kw)} do not apply")
        return as_controller(spec)
    if env is not None:
        own = env.unwrapped.controller_entries()
        if spec in own:
            return own[spec](**kw)
    if spec in CONTROLLERS:
        return CONTROLLERS[spec](**kw)
    from pathlib import Path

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


def require_tendon_actuation(name: str, env) -> None:
    """Refuse an env whose commanded actuators are not all tendons with tension = limit x activation (what
    an allocation over moment arms needs): in device control, a device without ``tendon_actuation``."""
    dev = env.device
    if env.control == "device" and not (dev.tendon_actuation and dev.actuator_names):
        ok = ["none"] + list(env.controller_entries())  # the generic allocators (pid, cmc) all need this capability
        raise ParameterError(
            f"controller={name!r} allocates joint torques to tendon actuators; device={dev.name!r} in control='device' has "
            f"{'none' if not dev.actuator_names else 'actuators of another kind (' + ', '.join(dev.actuator_names) + ')'}; "
            f"valid here: {', '.join(sorted(set(ok) - {name}))}" + (" (or control='joint')" if "joint" in dev.controls else ""))


def check_controller_spec(spec) -> None:
    """Refuse, by name and before any env is built, a controller spec that :func:`make_controller` could never
    resolve: an empty or unknown name, an agent path that does not exist. (Whether a controller can drive a given
    env is for :func:`make_controller` and :func:`check_actions` to say.)"""
    if not isinstance(spec, str):
        return
    from pathlib import Path

    p = Path(spec) if spec else None
    if spec in CONTROLLERS or (":" in spec and not (p and p.exists()) and spec.rsplit(":", 1)[1]):
        return
    if p is not None and (p.suffix == ".zip" or p.is_dir()):
        if not p.exists():
            raise ParameterError(f"controller={spec!r} does not exist")
        return
    raise ParameterError(
        f"controller={spec!r} is unknown; valid values are {', '.join(map(repr, CONTROLLERS))}, a trained agent (.zip or "
        "run folder) or your own class as module:Class / file.py:Class"
    )
