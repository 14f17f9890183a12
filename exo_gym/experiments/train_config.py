"""``exo-gym train``'s algorithms and hyper-parameters: RL Zoo-style YAML files per algorithm (``configs/train/``),
read per env id, and checked (one error per bad value, naming it and its range) before anything is built."""

from __future__ import annotations

from pathlib import Path

from exo_gym.errors import ParameterError, check_range
from exo_gym.fileio import package_dir, read_yaml

ALGOS = ("ppo", "sac", "td3")


CONFIG_DIR = package_dir("exo_gym.configs") / "train"  # configs/train in the source tree, package data in a wheel


def algo_class(algo: str):
    """The Stable-Baselines3 class of ``algo`` (one of :data:`ALGOS`)."""
    import stable_baselines3 as sb3

    return {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[algo]


def load_hyperparams(algo: str, env_id: str, config: str | Path | None = None) -> dict:
    """Defaults for ``algo`` from configs/train/<algo>.yaml (or ``config``), env-specific block on top."""
    if algo not in ALGOS:
        raise ParameterError(f"algo={algo!r} is unknown; valid values are {', '.join(map(repr, ALGOS))}")
    path = Path(config) if config else CONFIG_DIR / f"{algo}.yaml"
    data = read_yaml(path, "config")
    if data is None and config:  # an empty file given on purpose is a mistake, not "all defaults"
        raise ParameterError(
            f"config={str(path)!r} is empty; give a 'default' block of hyper-parameters "
            f"(e.g. configs/train/{algo}.yaml) or leave --config out"
        )
    data = data or {}
    if not isinstance(data, dict):
        raise ParameterError(f"config={str(path)!r} must map 'default' and env ids to hyper-parameters")
    for key in ("default", env_id):
        block = data.get(key)
        if block is not None and not isinstance(block, dict):
            raise ParameterError(
                f"config={str(path)!r}: its {key!r} block must map hyper-parameter names to values, not a {type(block).__name__}"
            )
    hp = dict(data.get("default") or {})
    hp.update(data.get(env_id) or {})
    ek = hp.get("env_kwargs")
    if ek is not None and not isinstance(ek, dict):
        raise ParameterError(
            f"env_kwargs={ek!r} in config={str(path)!r} must map env keyword names to values, not a {type(ek).__name__}"
        )
    return hp


#: Numeric hyper-parameters checked before anything is written: (kind, lo, hi) [OWN]: sanity ranges that hold
#: every value SB3 accepts in practice (rates and coefficients in [0, 1] or [0, 10], counts >= 1).
_HP_RANGES = {
    "learning_rate": (float, 0.0, 1.0),
    "n_steps": (int, 1, 10**7),
    "batch_size": (int, 1, 10**7),
    "n_epochs": (int, 1, 10**4),
    "gamma": (float, 0.0, 1.0),
    "gae_lambda": (float, 0.0, 1.0),
    "clip_range": (float, 0.0, 10.0),
    "ent_coef": (float, 0.0, 10.0),
    "vf_coef": (float, 0.0, 10.0),
    "max_grad_norm": (float, 0.0, 1e6),
    "buffer_size": (int, 1, 10**9),
    "learning_starts": (int, 0, 10**9),
    "tau": (float, 0.0, 1.0),
    "train_freq": (int, 1, 10**7),
    "gradient_steps": (int, -1, 10**6),
}


def check_hyperparams(algo_cls, hp: dict) -> None:
    """Refuse, by name, hyper-parameters the algorithm does not take, values of the wrong type or range, and an
    unknown policy; before any folder or file is made."""
    import inspect

    params = inspect.signature(algo_cls.__init__).parameters
    valid = sorted(
        k
        for k in params
        if k not in ("self", "env", "policy", "seed", "device", "tensorboard_log", "verbose", "_init_setup_model")
    )
    for k, v in hp.items():
        if k == "policy":
            if v not in getattr(algo_cls, "policy_aliases", {}):
                raise ParameterError(
                    f"policy={v!r} is unknown to {algo_cls.__name__}; valid values are "
                    + ", ".join(map(repr, getattr(algo_cls, "policy_aliases", {})))
                )
            continue
        if k not in params:
            raise ParameterError(f"hyper-parameter {k}={v!r} is not one {algo_cls.__name__} takes; valid: {', '.join(valid)}")
        if k in _HP_RANGES:
            kind, lo, hi = _HP_RANGES[k]
            if kind is int and (isinstance(v, bool) or not isinstance(v, int)):
                raise ParameterError(f"{k}={v!r} must be an integer in [{lo}, {hi}]")
            check_range(k, v, lo, hi)
        if k == "policy_kwargs" and not isinstance(v, dict):
            raise ParameterError(f"policy_kwargs={v!r} must be a mapping")
        if k == "policy_kwargs" and "net_arch" in v:
            check_net_arch(v["net_arch"], algo_cls.__name__)


def check_net_arch(v, algo_name: str = "PPO") -> None:
    """``net_arch``: a list of positive layer widths, or SB3's dict form of one list per network
    (``{pi: [...], vf: [...]}`` for PPO, ``{pi: [...], qf: [...]}`` for SAC/TD3)."""
    keys = ("pi", "vf") if algo_name == "PPO" else ("pi", "qf")
    form = f"a list of positive integers (layer widths, e.g. [64, 64]) or {{{keys[0]}: [...], {keys[1]}: [...]}}"

    def widths(x) -> bool:
        return isinstance(x, list) and all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in x)

    if isinstance(v, dict):
        bad = sorted(set(map(str, v)) - set(keys))
        if bad or not v or not all(widths(x) for x in v.values()):
            raise ParameterError(
                f"net_arch={v!r} must be {form}" + (f" ({bad[0]!r} is not a key {algo_name} takes)" if bad else "")
            )
    elif not widths(v):
        raise ParameterError(f"net_arch={v!r} must be {form}")


def whole_number(name: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not float(v).is_integer():
        raise ParameterError(f"{name}={v!r} must be a whole number")
    return int(v)
