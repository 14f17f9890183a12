"""The controllers known by name (``pid``, ``cmc``, ``none``) and the lookup that prefers the env's own.

It imports the concrete controllers (each when first built, so ``import exo_gym.controllers`` stays light) and
nothing that builds controllers from paths or user classes (:mod:`exo_gym.controllers.factory`), so a
controller that wraps another by name (:class:`exo_gym.residual.Residual`) can use it without a cycle.
"""

from __future__ import annotations

from exo_gym.controllers.base import ZeroController


def _pid(**kw):
    from exo_gym.controllers.pid import PIDController

    return PIDController(**kw)


def _cmc(**kw):
    from exo_gym.controllers.cmc_deployable import DeployableCMC

    return DeployableCMC(**kw)


def _cmc_oracle(**kw):
    from exo_gym.controllers.cmc_qp import CMCController

    return CMCController(**kw)


#: the named controllers: ``pid`` (deployable: sensed angles), ``cmc`` (deployable: its own nominal model, no
#: reserves), ``none`` (the passive device), ``cmc_oracle`` (analysis: seed 000's CMC on the plant, with reserves)
CONTROLLERS = {"pid": _pid, "cmc": _cmc, "none": lambda **kw: ZeroController(**kw), "cmc_oracle": _cmc_oracle}


def named_factory(name: str, env=None):
    """The factory (``**kw -> controller``) of the controller ``name``: with ``env``, the env's own entry first
    (its device's controller, ``env.controller_entries()``, e.g. the linkage's ``pid``), else the generic one in
    :data:`CONTROLLERS`; None when neither knows the name."""
    if env is not None:
        own = env.unwrapped.controller_entries()
        if name in own:
            return own[name]
        if name == "cmc" and getattr(env.unwrapped, "control", "device") == "joint":
            # joint control drives the patient's muscles (seed 000's virtual experiment): no device to deploy, so
            # ``cmc`` there is seed 000's CMC itself (an analysis controller, labelled cmc_oracle)
            return CONTROLLERS["cmc_oracle"]
    return CONTROLLERS.get(name)
