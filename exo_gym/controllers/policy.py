"""A trained stable-baselines3 agent behind the Controller protocol.

``PolicyController(path)`` takes a model ``.zip`` or a run/agent directory (then ``best_model.zip`` with
``best_vecnormalize.pkl``, else ``model.zip`` with ``vecnormalize.pkl``). The observation is normalised
with the saved VecNormalize statistics exactly as during training, and the deterministic action is
returned. Loading a zip or a pickle executes code from the file: load only files you trust (the CLI only
loads paths the user names).
"""

from __future__ import annotations

import pickle
import re
import warnings
import zipfile
from pathlib import Path

import numpy as np

from exo_gym.errors import ParameterError, check_range
from exo_gym.model.params import MAX_TIMESTEP_S, MIN_TIMESTEP_S

_ALGOS = ("ppo", "sac", "td3")


_STATS = {"best_model.zip": "best_vecnormalize.pkl", "model.zip": "vecnormalize.pkl"}


def _stats_for(zip_path: Path) -> Path | None:
    """The VecNormalize statistics saved with this model, or None if the run was not normalised; refuses a
    normalised run whose matching statistics are missing (other statistics would silently mislead it)."""
    m = re.fullmatch(r"rl_model_(\d+)_steps\.zip", zip_path.name)
    name = f"rl_model_vecnormalize_{m.group(1)}_steps.pkl" if m else _STATS.get(zip_path.name, "vecnormalize.pkl")
    cand = zip_path.parent / name
    if cand.is_file():
        return cand
    run = zip_path.parent.parent if m else zip_path.parent
    if any(run.glob("*vecnormalize*.pkl")) or any((run / "checkpoints").glob("*vecnormalize*.pkl")):
        raise ParameterError(f"controller={str(zip_path)!r}: its normalisation statistics {name!r} are missing")
    return None


def _resolve(path: Path) -> tuple[Path, Path | None]:
    if path.is_dir():
        for model in ("best_model.zip", "model.zip"):
            if (path / model).is_file():
                return path / model, _stats_for(path / model)
        raise ParameterError(f"controller={str(path)!r} is a folder without best_model.zip or model.zip")
    if path.suffix == ".zip" and path.is_file():
        return path, _stats_for(path)
    raise ParameterError(f"controller={str(path)!r} is neither a known controller name nor a model .zip / run folder")


def run_config(zip_path: Path) -> dict:
    """The ``config.yaml`` of the run (or shipped agent) a model zip belongs to ({} if there is none)."""
    import yaml

    folders = [zip_path.parent] + ([zip_path.parent.parent] if zip_path.parent.name == "checkpoints" else [])
    for folder in folders:
        f = folder / "config.yaml"
        if f.is_file():
            try:
                cfg = yaml.safe_load(f.read_text())
            except (yaml.YAMLError, UnicodeDecodeError, OSError):
                return {}
            return cfg if isinstance(cfg, dict) else {}
    return {}


def agent_spaces(path: str | Path) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(observation shape, action shape) of a saved agent, read from its zip's metadata (no torch, no load)."""
    import json

    z, _ = _resolve(Path(path))
    try:
        with zipfile.ZipFile(z) as f:
            data = json.loads(f.read("data"))
        return tuple(data["observation_space"]["_shape"]), tuple(data["action_space"]["_shape"])
    except (zipfile.BadZipFile, KeyError, OSError, ValueError, TypeError) as e:
        raise ParameterError(f"controller={str(z)!r}: its spaces cannot be read from the zip ({e})") from None


def _algo_of(zip_path: Path) -> str:
    """The SB3 class stored in the zip's metadata (``data`` holds the policy class path)."""
    try:
        with zipfile.ZipFile(zip_path) as z:
            data = z.read("data").decode("utf-8", "replace")
    except (zipfile.BadZipFile, KeyError, OSError) as e:
        raise ParameterError(f"controller={str(zip_path)!r} is not a stable-baselines3 model zip ({e})") from None
    for algo in _ALGOS:
        if f"stable_baselines3.{algo}." in data:
            return algo
    return "ppo" if "ActorCriticPolicy" in data else "sac"


class PolicyController:
    """Deterministic actions of a trained agent, with its observation normalisation."""

    def __init__(self, path: str | Path):
        import stable_baselines3 as sb3

        self.zip, stats = _resolve(Path(path))
        algo = _algo_of(self.zip)
        cls = {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[algo]
        self.model = cls.load(str(self.zip), device="cpu")
        self.vecnorm = None
        if stats is not None:
            try:
                with open(stats, "rb") as f:
                    self.vecnorm = pickle.load(f)
            except (pickle.UnpicklingError, EOFError, AttributeError, ImportError, IndexError, ValueError, TypeError) as e:
                raise ParameterError(
                    f"controller={str(path)!r}: its statistics file {str(stats)!r} is not a VecNormalize "
                    f"pickle ({type(e).__name__}: {str(e)[:80]})"
                ) from None
        p = Path(path)
        self.name = p.name if p.is_dir() else p.parent.name or p.stem
        self.algo = algo
        #: the base controller and correction scale of a residual agent (exo_gym.residual), else None
        self.residual = None
        cfg = run_config(self.zip)
        #: the physics step [s] it was trained at (its config's ``physics_timestep_s``; None: not recorded)
        self.trained_timestep_s = None
        if cfg.get("physics_timestep_s") is not None:
            try:
                self.trained_timestep_s = check_range(
                    "physics_timestep_s", cfg["physics_timestep_s"], MIN_TIMESTEP_S, MAX_TIMESTEP_S
                )
            except ParameterError as e:
                raise ParameterError(f"controller={str(path)!r}: its config.yaml has {e}") from None
        self._warned: set[float] = set()
        env_kw = cfg.get("env_kwargs") if isinstance(cfg.get("env_kwargs"), dict) else {}
        legacy = "observation" not in env_kw  # trained before the two tiers: on the full state, over the oracle CMC
        #: the observation it was trained on ("state": an analysis agent, it reads the plant; "device": deployable)
        self.observation = env_kw.get("observation", "state")
        if self.observation not in ("device", "state"):
            raise ParameterError(
                f"controller={str(path)!r}: its config.yaml has observation={self.observation!r}; valid: 'device', 'state'"
            )
        spec = cfg.get("residual")
        if spec is not None:
            from exo_gym.residual import Residual, check_residual

            if legacy and isinstance(spec, dict) and spec.get("base") == "cmc":
                spec = {**spec, "base": "cmc_oracle"}  # "cmc" was the oracle then
            spec = check_residual(spec)
            self.residual = Residual(spec["base"], spec["scale"])
        #: deployable only when trained on the device's observation (over a deployable base, which Residual checks)
        self.tier = "deployable" if self.observation == "device" else "analysis"
        self._own_obs = False  # (set at reset: an analysis agent on an env that observes the device)

    def reset(self, env) -> None:
        dt = float(env.unwrapped.timestep_s)
        if self.trained_timestep_s is not None and abs(self.trained_timestep_s - dt) > 1e-12 and dt not in self._warned:
            self._warned.add(dt)  # once per controller and step
            warnings.warn(
                f"controller={self.name!r} was trained at a {self.trained_timestep_s * 1e3:g} ms physics step; "
                f"this env steps at {dt * 1e3:g} ms (same control period: it runs, on slightly other dynamics)",
                stacklevel=2,
            )
        obs_shape = self.model.observation_space.shape
        act_shape = self.model.action_space.shape
        # an analysis agent computes its full-state observation itself where the env observes the device
        self._own_obs = self.tier == "analysis" and getattr(env.unwrapped, "observation_kind", "state") != "state"
        env_obs = tuple(env.unwrapped.observation_shape("state")) if self._own_obs else tuple(env.observation_space.shape)
        if self.residual is not None:  # it also observes its base's action
            env_obs = (env_obs[0] + act_shape[0],)
            self.residual.reset(env)
        if tuple(obs_shape) != env_obs:
            raise ParameterError(
                f"controller={str(self.zip)!r} expects observations of shape {obs_shape}, but the env gives "
                f"{env_obs}: it was trained on another environment"
            )
        if tuple(act_shape) != tuple(env.action_space.shape):
            raise ParameterError(
                f"controller={str(self.zip)!r} outputs actions of shape {act_shape}, but the env takes "
                f"{env.action_space.shape}: it was trained with another device or control mode"
            )

    def act(self, obs: np.ndarray, env) -> np.ndarray:
        o = env.unwrapped.state_observation() if self._own_obs else np.asarray(obs, dtype=np.float32)
        a_base = None
        if self.residual is not None:
            a_base = self.residual.base_action(o, env)
            o = self.residual.observe(o, a_base)
        if self.vecnorm is not None:
            o = self.vecnorm.normalize_obs(o[None])[0]
        a, _ = self.model.predict(o, deterministic=True)
        a = np.asarray(a, dtype=np.float32)
        return a if a_base is None else self.residual.combine(a_base, a)
