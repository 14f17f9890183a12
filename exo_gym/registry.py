"""The registered environments: variants are parameters, not subclasses.

Every id lives in the Gymnasium registry under the namespace ``exo_gym``; ``envs/<Name>-v0.yaml``
mirrors this table (a test keeps the two in sync).
"""

from __future__ import annotations

import inspect

import gymnasium as gym

ENV_SPECS: dict[str, dict] = {
    "exo_gym/Sinusoid-v0": {"task": "sinusoid", "control": "device"},
    "exo_gym/OpenClose-v0": {"task": "open_close", "control": "device"},
    "exo_gym/StepHold-v0": {"task": "step_hold", "control": "device"},
    "exo_gym/SinusoidJoint-v0": {"task": "sinusoid", "control": "joint"},
    "exo_gym/OpenCloseJoint-v0": {"task": "open_close", "control": "joint"},
    "exo_gym/StepHoldJoint-v0": {"task": "step_hold", "control": "joint"},
}

DESCRIPTIONS = {
    "exo_gym/Sinusoid-v0": "seed 000 eq. 1 sinusoidal flexion-extension, device control (TFD, TFP, TE)",
    "exo_gym/OpenClose-v0": "seed 001 opening (2.5 s) and closing gesture, device control",
    "exo_gym/StepHold-v0": "step-and-hold for overshoot/settling, device control",
    "exo_gym/SinusoidJoint-v0": "sinusoid, joint control of all 7 actuators (seed 000 virtual experiment)",
    "exo_gym/OpenCloseJoint-v0": "open/close gesture, joint control of all 7 actuators",
    "exo_gym/StepHoldJoint-v0": "step-and-hold, joint control of all 7 actuators",
}


def register_all() -> None:
    for env_id, kwargs in ENV_SPECS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="exo_gym.env:ExoFingerEnv", kwargs=dict(kwargs))


def env_kwargs() -> dict[str, object]:
    """Keyword arguments every environment accepts, with defaults."""
    from exo_gym.env import ExoFingerEnv

    sig = inspect.signature(ExoFingerEnv.__init__)
    return {k: p.default for k, p in sig.parameters.items() if k != "self"}
