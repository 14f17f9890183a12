"""The Controller protocol and what every controller module shares (it imports no concrete controller).

A controller is reset with the (unwrapped) environment it will drive and is then asked, once per
control step, for an action in the env's action space. Model-based controllers read the state through
``env.sim`` (named accessors, ``env.layout``) and the reference through ``env.current_reference()``;
learned controllers use ``obs``.

Controllers are chosen by capability, not by device: ``make_controller(name, env)``
(:mod:`exo_gym.controllers.factory`) takes the env's own entry for ``name`` when its device brings one
(``env.controller_entries()``, e.g. the linkage's speed PID for ``pid``), else the generic controller of
:mod:`exo_gym.controllers.registry`, which checks in ``reset`` that the env offers what it needs (e.g. PID's
and CMC's allocations need device actuators with ``tendon_actuation``, :func:`require_tendon_actuation`).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from exo_gym.errors import ParameterError
from exo_gym.fileio import load_object

#: the two tiers of controller (README "Two tiers"): a *deployable* controller sees only the device's view
#: (:class:`exo_gym.view.DeviceView`: sensor readings, the reference, the time, the device's nominal parameters and
#: a nominal model); an *analysis* controller (an oracle: seed 000's CMC with reserves) gets the env itself, the
#: plant's true state included, and every table, CSV row and plot marks it as such.
TIERS = ("deployable", "analysis")


def tier_of(ctrl) -> str:
    """A controller's tier: its ``tier`` attribute, ``"deployable"`` when it declares none (a user's class is
    deployable unless it says ``tier = "analysis"``). Anything else is refused by name."""
    t = getattr(ctrl, "tier", "deployable")
    if t not in TIERS:
        raise ParameterError(f"controller {getattr(ctrl, 'name', ctrl)!r} has tier={t!r}; valid: {', '.join(map(repr, TIERS))}")
    return t


def controller_input(ctrl, env):
    """What ``ctrl.reset`` and ``ctrl.act`` get: the env's :class:`~exo_gym.view.DeviceView` for a deployable
    controller, the (unwrapped) env itself for an analysis one."""
    base = env.unwrapped
    return base if tier_of(ctrl) == "analysis" else base.device_view


@runtime_checkable
class Controller(Protocol):
    name: str

    def reset(self, env) -> None: ...

    def act(self, obs: np.ndarray, env) -> np.ndarray: ...


class ZeroController:
    """The passive device: whatever the env's device commands when passive (``env.passive_action()``: zero
    tension on every exotendon; the linkage slackens its cable, then holds the servo)."""

    name = "none"
    tier = "deployable"

    def reset(self, env) -> None:
        del env

    def act(self, obs, env) -> np.ndarray:
        del obs
        return env.passive_action()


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
        raise ParameterError(
            f"controller={label or obj!r} is not a controller: it needs the methods reset(env) and "
            "act(obs, env) (README: 'Your own controller')"
        )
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
        raise ParameterError(
            f"controller={ctrl.name!r} returns actions of shape {a.shape}, but this env's action "
            f"space is {shape} (in [-1, 1]); see `exo-gym envs` for the layout"
        )
    if not np.all(np.isfinite(a)):
        raise ParameterError(f"controller={ctrl.name!r} returned a non-finite action {a.tolist()}")


def require_tendon_actuation(name: str, env) -> None:
    """Refuse an env whose commanded actuators are not all tendons with tension = limit x activation (what
    an allocation over moment arms needs): in device control, a device without ``tendon_actuation``."""
    dev = env.device
    if env.control == "device" and not (dev.tendon_actuation and dev.actuator_names):
        ok = ["none"] + list(env.controller_entries())  # the generic allocators (pid, cmc) all need this capability
        raise ParameterError(
            f"controller={name!r} allocates joint torques to tendon actuators; device={dev.name!r} in control='device' has "
            f"{'none' if not dev.actuator_names else 'actuators of another kind (' + ', '.join(dev.actuator_names) + ')'}; "
            f"valid here: {', '.join(sorted(set(ok) - {name}))}" + (" (or control='joint')" if "joint" in dev.controls else "")
        )
