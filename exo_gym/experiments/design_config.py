"""``exo-gym optimize-design``'s config: its keys, objectives and constraints, how a config file is read and
checked (one error per bad value, naming it), its hash (what a study folder is keyed on) and a candidate's design
values. The study itself is :mod:`exo_gym.experiments.optimize_design`."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

from exo_gym.errors import ParameterError

KEYS = {
    "name",
    "description",
    "device",
    "tasks",
    "env_kwargs",
    "controller",
    "recoveries",
    "seed",
    "variables",
    "mode",
    "objectives",
    "sampler",
    "population",
    "trials",
    "constraints",
}


#: config keys that do not change what a trial computes (left out of the config hash)
UNHASHED = ("name", "description", "trials")


OBJECTIVES = ("tracking", "force", "jrf")


UNITS = {"tracking": "deg", "force": "N", "jrf": "N"}


LABELS = {"tracking": "tracking RMSE [deg]", "force": "device force [N]", "jrf": "joint reaction force RMS [N]"}


SAMPLERS = {"weighted": ("tpe", "cmaes"), "pareto": ("nsga2", "tpe")}


#: constraints every study has (a device adds its own ``design_constraints``, e.g. the linkage's clearance)
CONSTRAINTS = {"max_saturation": 0.1}


#: the Optuna study's name inside OUT/study.db (fixed: the folder is the study; a renamed config resumes it)
STUDY_NAME = "design"


#: a device actuator counts as saturated at this fraction of its tension limit
SATURATION_FRACTION = 0.99


#: objective given to an infeasible candidate whose metrics are not finite (a multiple of the reference)
INFEASIBLE_FACTOR = 10.0


def device_class(name: str):
    """The registered device class ``name`` (or ``module:Class``) that declares design variables."""
    import exo_gym  # noqa: F401  (registers the devices)
    from exo_gym.devices.base import DEVICES, load_device_class

    cls = load_device_class(name) if isinstance(name, str) and ":" in name else DEVICES.get(name)
    if cls is None:
        raise ParameterError(f"device={name!r} is unknown; valid values are {', '.join(map(repr, DEVICES))}")
    if not cls.design_variables():
        have = [n for n, c in DEVICES.items() if c.design_variables()]
        raise ParameterError(
            f"device={name!r} declares no design variables; devices with a design space: {', '.join(map(repr, have))}"
        )
    return cls


def load_design_config(path: str | Path) -> dict:
    """Read and validate an optimize-design config: every error names the file, the key and the valid values,
    before anything is written."""
    from exo_gym.errors import check_range
    from exo_gym.experiments.experiment import read_mapping

    cfg = read_mapping(path, KEYS)
    where = f"config={str(path)!r}"
    name = cfg.setdefault("name", Path(path).stem)
    if not isinstance(name, str) or not name or "/" in name or name.startswith("."):
        raise ParameterError(f"{where}: 'name' must be a plain folder name, got {name!r}")
    dev = cfg.get("device", "serial")
    try:
        cls = device_class(dev)
    except ParameterError as e:
        raise ParameterError(f"{where}: {e}") from None
    cfg["device"] = dev
    tasks = cfg.get("tasks")
    if isinstance(tasks, str):
        tasks = [tasks]
    if not isinstance(tasks, list) or not tasks or not all(isinstance(t, str) for t in tasks) or len(set(tasks)) != len(tasks):
        raise ParameterError(f"{where}: 'tasks' must be a non-empty list of distinct env ids, got {tasks!r}")
    cfg["tasks"] = tasks
    kw = cfg.get("env_kwargs") or {}
    if not isinstance(kw, dict):
        raise ParameterError(f"{where}: 'env_kwargs' must be a mapping, got {kw!r}")
    bad = sorted({"recovery", "design", "device"} & set(kw))
    if bad:
        raise ParameterError(
            f"{where}: env_kwargs {bad[0]!r} is set by the study itself ('recoveries', the candidate design, 'device'); remove it"
        )
    cfg["env_kwargs"] = kw
    ctrl = cfg.setdefault("controller", "cmc")
    if not isinstance(ctrl, str):
        raise ParameterError(f"{where}: 'controller' must be a controller name or an agent path, got {ctrl!r}")
    recs = cfg.get("recoveries", [0.15, 0.85])
    if (
        not isinstance(recs, list)
        or not recs
        or not all(isinstance(r, (int, float)) and not isinstance(r, bool) for r in recs)
        or len({f"{float(r):g}" for r in recs}) != len(recs)
    ):
        raise ParameterError(
            f"{where}: 'recoveries' must be a non-empty list of distinct levels in [0, 1] (distinct "
            f"when printed with 6 digits), got {recs!r}"
        )
    cfg["recoveries"] = [float(check_range("recovery", r, 0.0, 1.0)) for r in recs]
    seed = cfg.setdefault("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**31:
        raise ParameterError(f"{where}: 'seed' must be an integer in [0, 2**31), got {seed!r}")
    cfg["variables"] = _check_variables(cfg.get("variables"), dev, cls.design_variables(), where)
    cfg["device_name"] = cls.name
    lows = {k: b["low"] for k, b in cfg["variables"].items()}
    set_by_design = set(cls.design_values(lows, kw))
    for b in cls.baseline_designs.values():
        set_by_design |= set(cls.design_values(dict(b), kw))
    clash = sorted(set_by_design & set(kw))
    if clash:
        raise ParameterError(
            f"{where}: env_kwargs {clash[0]!r} is set by every candidate design (the variables or "
            "the baselines); remove it from env_kwargs"
        )
    if any(not k.startswith("min_") for k in cls.design_constraints):
        raise ParameterError(
            f"device={dev!r} declares design_constraints {sorted(cls.design_constraints)}; each must be "
            "min_<measure> (a lower bound on one of its design_measures)"
        )
    mode = cfg.setdefault("mode", "weighted")
    if mode not in SAMPLERS:
        raise ParameterError(f"{where}: mode={mode!r} is unknown; valid values are {', '.join(map(repr, SAMPLERS))}")
    sampler = cfg.setdefault("sampler", SAMPLERS[mode][0])
    if sampler not in SAMPLERS[mode]:
        raise ParameterError(
            f"{where}: sampler={sampler!r} does not apply to mode={mode!r}; valid values are "
            f"{', '.join(map(repr, SAMPLERS[mode]))}"
        )
    w = cfg.get("objectives", {"tracking": 1.0, "force": 0.2, "jrf": 0.5})
    if not isinstance(w, dict) or set(w) - set(OBJECTIVES):
        raise ParameterError(f"{where}: 'objectives' must map {', '.join(OBJECTIVES)} to weights >= 0, got {w!r}")
    weights = {}
    for k in OBJECTIVES:
        v = w.get(k, 0.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ParameterError(f"{where}: objectives.{k}={v!r} must be a finite weight >= 0")
        weights[k] = float(v)
    if sum(weights.values()) <= 0:
        raise ParameterError(f"{where}: objectives={w!r} are all zero; give at least one a weight > 0")
    cfg["objectives"] = weights
    pop = cfg.setdefault("population", 8)
    if isinstance(pop, bool) or not isinstance(pop, int) or not 2 <= pop <= 1000:
        raise ParameterError(f"{where}: population={pop!r} must be an integer in [2, 1000]")
    trials = cfg.setdefault("trials", 20)
    if isinstance(trials, bool) or not isinstance(trials, int) or not 1 <= trials <= 100_000:
        raise ParameterError(f"{where}: trials={trials!r} must be an integer in [1, 100000]")
    cons = cfg.get("constraints") or {}
    full = {**CONSTRAINTS, **cls.design_constraints}
    if not isinstance(cons, dict) or set(cons) - set(full):
        raise ParameterError(f"{where}: 'constraints' may set {', '.join(full)} for device={dev!r}, got {cons!r}")
    for k, v in cons.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ParameterError(f"{where}: constraints.{k}={v!r} must be a number")
        full[k] = float(v)
    check_range("constraints.max_saturation", full["max_saturation"], 0.0, 1.0)
    cfg["constraints"] = full
    return cfg


def _check_variables(v, device: str, valid: dict, where: str) -> dict[str, dict]:
    if not isinstance(v, dict) or not v:
        raise ParameterError(
            f"{where}: 'variables' must map design variables to [low, high] bounds; valid variables "
            f"of device={device!r}: {', '.join(valid)}"
        )
    out = {}
    for name, b in v.items():
        if name not in valid:
            raise ParameterError(
                f"{where}: variable {name!r} is unknown for device={device!r}; valid variables are {', '.join(valid)}"
            )
        if isinstance(b, (list, tuple)) and len(b) == 2:
            b = {"low": b[0], "high": b[1]}
        if not isinstance(b, dict) or set(b) - {"low", "high", "log"} or not {"low", "high"} <= set(b):
            raise ParameterError(f"{where}: variable {name!r} must be [low, high] or {{low, high, log}}, got {b!r}")
        lo, hi, log = b["low"], b["high"], b.get("log", False)
        for k, x in (("low", lo), ("high", hi)):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise ParameterError(f"{where}: variables.{name}.{k}={x!r} must be a finite number")
        if not lo < hi:
            raise ParameterError(f"{where}: variables.{name} has low={lo!r} >= high={hi!r}; give low < high")
        vlo, vhi = valid[name]
        if lo < vlo or hi > vhi:
            raise ParameterError(f"{where}: variables.{name}=[{lo!r}, {hi!r}] leaves its valid range [{vlo:g}, {vhi:g}]")
        if not isinstance(log, bool) or (log and lo <= 0):
            raise ParameterError(f"{where}: variables.{name}.log={log!r} must be true or false (true needs low > 0)")
        out[name] = {"low": float(lo), "high": float(hi), "log": log}
    return out


def config_hash(cfg: dict) -> str:
    """A hash of everything that defines what a trial computes (not its name, description or trial count; a
    ``file.py:Class`` controller's file contents are included)."""
    keep = {k: v for k, v in sorted(cfg.items()) if k not in UNHASHED}
    ctrl = str(cfg.get("controller", ""))
    if ".py:" in ctrl and Path(ctrl.rpartition(":")[0]).is_file():
        keep["controller_file_sha256"] = hashlib.sha256(Path(ctrl.rpartition(":")[0]).read_bytes()).hexdigest()
    return hashlib.sha256(json.dumps(keep, sort_keys=True, default=str).encode()).hexdigest()[:16]


def design_values(device: str, params: dict, env_kwargs: dict | None = None) -> dict:
    """A point of the design space (variable -> value) -> the device's option values (its design file's
    ``values``), by the device's own ``design_values``. Variables left out keep the device defaults."""
    return device_class(device).design_values(dict(params), env_kwargs or {})
