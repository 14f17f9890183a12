"""Residual policies: a learned, bounded correction on top of a classical controller (Johannink et al. 2019,
"Residual reinforcement learning for robot control"; Silver et al. 2018).

The env action is ``clip(a_base + scale * clip(a_policy, -1, 1), -1, 1)``, where ``a_base`` is what the base
controller (``pid`` or ``cmc``; the env's own entry for the name first, as ``make_controller`` picks it) commands
for the current observation. The policy observes the env's observation followed by ``a_base`` (it sees what it corrects).
A policy that outputs 0 is exactly its base controller, which is where training starts: SB3's PPO initialises
its action head with gain 0.01, so the first deterministic actions are within 1 % of ``scale`` of 0.

The same composition runs in training (:class:`ResidualWrapper`, applied by ``exo-gym train --residual``) and
in evaluation (:class:`exo_gym.controllers.policy.PolicyController` reads ``residual`` from the run's
``config.yaml``), and calls the base controller exactly once per step in both, so a trained residual agent
behaves in ``evaluate``/``sweep``/``view`` as it did in training.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from exo_gym.controllers.base import controller_input, tier_of
from exo_gym.controllers.registry import named_factory
from exo_gym.errors import ParameterError, check_range

#: the bases ``exo-gym train --residual`` offers (any controller name works from Python)
BASES = ("pid", "cmc", "cmc_oracle")
DEFAULT_SCALE = 0.25  # [OWN] a quarter of the action range: +/-0.125 of a tendon's excitation around the base


def check_residual(spec) -> dict | None:
    """``None`` or {"base": name, "scale": s} with a known base and 0 < s <= 2."""
    if spec is None:
        return None
    if not isinstance(spec, dict) or "base" not in spec:
        raise ParameterError(
            f"residual={spec!r} must be a mapping with 'base' (one of {', '.join(BASES)}) and optionally 'scale'"
        )
    unknown = sorted(set(spec) - {"base", "scale"})
    if unknown:
        raise ParameterError(f"residual has an unknown key {unknown[0]!r}; valid keys: 'base', 'scale'")
    base = spec["base"]
    if base not in BASES:
        raise ParameterError(f"residual base={base!r} is unknown; valid values are {', '.join(map(repr, BASES))}")
    return {"base": base, "scale": check_range("residual scale", spec.get("scale", DEFAULT_SCALE), 0.0, 2.0, lo_open=True)}


class Residual:
    """A base controller and the scale of the correction added to it."""

    def __init__(self, base: str, scale: float = DEFAULT_SCALE):
        spec = check_residual({"base": base, "scale": scale})
        self.base_name, self.scale = spec["base"], spec["scale"]
        self.base = None

    def reset(self, env) -> None:
        """Build and reset the base for ``env``: the env itself (then the base gets its own tier's input) or a
        deployable controller's device view (then the base must be deployable too)."""
        from exo_gym.view import DeviceView

        env = env.unwrapped
        self.base = named_factory(self.base_name, env)()  # a name of BASES: always known
        if isinstance(env, DeviceView):
            if tier_of(self.base, env) == "analysis":
                raise ParameterError(
                    f"residual base={self.base_name!r} is an analysis (oracle) controller; a deployable agent's base must be "
                    "deployable ('pid' or 'cmc')"
                )
            self._target = env
        else:
            self._target = controller_input(self.base, env)
        self.base.reset(self._target)

    def base_action(self, obs: np.ndarray, env) -> np.ndarray:
        return np.asarray(self.base.act(obs, self._target), dtype=np.float32)

    def combine(self, a_base: np.ndarray, a_policy: np.ndarray) -> np.ndarray:
        # np.minimum/np.maximum: the same as np.clip, without its Python wrapper (this runs every training step)
        return np.minimum(np.maximum(a_base + self.scale * np.minimum(np.maximum(a_policy, -1.0), 1.0), -1.0), 1.0).astype(
            np.float32
        )

    @staticmethod
    def observe(obs: np.ndarray, a_base: np.ndarray) -> np.ndarray:
        return np.concatenate([np.asarray(obs, dtype=np.float32), a_base]).astype(np.float32)


class ResidualWrapper(gym.Wrapper):
    """The env as a residual policy sees it: observation + base action in, correction out."""

    def __init__(self, env: gym.Env, base: str = "cmc", scale: float = DEFAULT_SCALE):
        super().__init__(env)
        self.residual = Residual(base, scale)
        u = env.unwrapped
        if (
            getattr(u, "observation_kind", "state") == "device"
            and tier_of(named_factory(self.residual.base_name, u)(), u) == "analysis"
        ):
            raise ParameterError(
                f"residual base={base!r} is an analysis (oracle) controller: it reads the plant, so an agent on the device's "
                "observation (observation='device', the deployable tier) may not build on it; use base 'pid' or 'cmc', or "
                "train an analysis agent with env_kwargs observation='state'"
            )
        n = env.action_space.shape[0]
        lo = np.concatenate([env.observation_space.low, -np.ones(n)]).astype(np.float32)
        hi = np.concatenate([env.observation_space.high, np.ones(n)]).astype(np.float32)
        self.observation_space = gym.spaces.Box(lo, hi, dtype=np.float32)
        self._a_base = np.zeros(n, dtype=np.float32)

    def reset(self, **kw):
        obs, info = self.env.reset(**kw)
        self.residual.reset(self.env)
        self._a_base = self.residual.base_action(obs, self.env)
        return self.residual.observe(obs, self._a_base), info

    def step(self, action):
        a = np.asarray(action, dtype=np.float32)
        if a.shape != self.action_space.shape or not np.all(np.isfinite(a)):
            raise ParameterError(f"action={a.tolist()!r} must be {self.action_space.shape[0]} finite numbers in [-1, 1]")
        applied = self.residual.combine(self._a_base, a)
        obs, reward, terminated, truncated, info = self.env.step(applied)
        info["base_action"] = self._a_base
        info["applied_action"] = applied
        self._a_base = self.residual.base_action(obs, self.env)
        return self.residual.observe(obs, self._a_base), reward, terminated, truncated, info
