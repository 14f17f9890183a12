"""``exo-gym optimize-design CONFIG``: the testbed chooses the exoskeleton (seed 000's future-work study).

Seed 000 (sec. V) proposes "a design optimization study ... with other exoskeleton design parameters including
mechanism structure and dimensions of various links" and "a quantitative metric based on tracking performance,
required exotendon forces, and induced joint reaction forces". This module runs it: every candidate design is
simulated with a controller on the configured tasks and recovery levels, and scored on

* ``tracking``: finger tracking RMSE [deg], the mean over MCP, PIP, DIP;
* ``force``: required device force [N], the episode mean of the summed exotendon (or cable) tensions;
* ``jrf``: induced joint reaction force [N], the RMS over the episode, mean over the three joints;

each the mean over the tasks at one recovery level.

Config (YAML)::

    name: design_opt_small
    device: serial                 # serial | linkage (the tasks' env ids must be of this device)
    tasks: [exo_gym/Sinusoid-v0]   # device-control env ids a candidate is scored on
    env_kwargs: {}                 # fixed env keywords of every task
    controller: cmc                # cmc (default), pid or a shipped agent's folder
    recoveries: [0.15, 0.85]
    seed: 0                        # the episode seed of every rollout
    variables:                     # design variables: [low, high] or {low, high, log}
      k1: {low: 100, high: 3000, log: true}     # N/m
      pulley_radius_m: [0.007, 0.014]
    mode: weighted                 # weighted (one objective) | pareto (tracking vs jrf vs force)
    objectives: {tracking: 1.0, force: 0.2, jrf: 0.5}   # weights (weighted mode; in pareto mode: how
                                   # best_design.yaml picks one design off the front)
    sampler: tpe                   # weighted: tpe | cmaes; pareto: nsga2 | tpe
    population: 8                  # NSGA-II population size
    trials: 40                     # finished trials wanted (rerun with more to extend a study)
    constraints: {max_saturation: 0.1}   # see below

Serial variables: ``k1``..``k4`` [N/m] and the geometry options of :class:`~exo_gym.model.params.ExoParams`
(``pulley_radius_m``, ``standoff_m``, ``guide_offset_m``, ``link_length_frac``); a variable left out keeps the
device's default (seed 000's high spring set, the ExoParams geometry). Linkage variables: ``pulley_radius_m``
and the free entries of the mechanism's R (``R.Ax2`` ... ``R.c2``, in the units of the synthesised design's
JSON: mm for points and line offsets), replacing those of the subject's shipped design.

Weighted objective: per recovery level r, J_r = sum_i w_i m_i,r / m_i,r(reference) / sum_i w_i, with the
reference the device's first baseline design (serial: seed 000's ``high`` spring set; linkage: the shipped
design), so
the reference scores 1 and a design with J < 1 is better on the weighted metric; the study minimises the mean
of J_r over the levels.

Constraints (a candidate that breaks one is infeasible, recorded, never a crash):

* stability: a rollout that blows up (the env's ``unstable``) or a model that does not build or assemble;
* tension/servo limits: the fraction of control steps with a device actuator at >= 99 % of its limit must
  stay <= ``max_saturation`` (default 0.1) at every level;
* a device's own bounds on its ``design_measures``: the linkage's encumbrance, the links' clearance from the
  finger >= ``min_clearance_mm`` (default -10 mm; the shipped TH1 design measures -8 mm;
  :func:`exo_gym.linkage.synthesis.clearance_mm`).

The device declares its design space (``design_variables``, ``design_values``, ``baseline_designs``,
``design_measures``, ``design_constraints``: :mod:`exo_gym.devices.base`); nothing here asks which device it has.

TPE and NSGA-II take the constraints as each trial's Optuna constraint values (``Trial.set_constraint``); CMA-ES, which cannot, sees J + 10 for an
infeasible candidate.

Store and resume: the study lives in ``OUT/study.db`` (SQLite). The parent process alone talks to it
(ask-and-tell); the pool workers or Ray tasks only simulate. A run that is killed leaves its in-flight trials
RUNNING; the next run marks them failed and queues their parameters again, so no finished trial is ever
rerun and none is lost. ``OUT/config.yaml`` and the study record a hash of the config (all but ``name``,
``description`` and ``trials``): a folder made by another config is refused.

Outputs, rewritten after every trial: ``trials.csv`` (one row per trial: state, feasibility, objective(s),
variables, per-level metrics), ``best_design.yaml`` (a design file: ``exo-gym evaluate --env-kwargs
design=OUT/best_design.yaml``), ``baselines.csv``; at the end ``convergence.png``, ``pareto.png`` (pareto mode)
and ``summary.md`` (the optimum against seed 000's low and high spring sets, per level and metric).
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import time
from pathlib import Path

import numpy as np
import yaml

from exo_gym.errors import ParameterError
from exo_gym.experiments.runner import Runner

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


# ---------------------------------------------------------------------------------------------- config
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


# ---------------------------------------------------------------------------------------------- designs
def design_values(device: str, params: dict, env_kwargs: dict | None = None) -> dict:
    """A point of the design space (variable -> value) -> the device's option values (its design file's
    ``values``), by the device's own ``design_values``. Variables left out keep the device defaults."""
    return device_class(device).design_values(dict(params), env_kwargs or {})


# ---------------------------------------------------------------------------------------------- scoring
def score_design(core: dict, params: dict) -> dict:
    """Simulate one candidate (runs in a worker): per recovery level, the metrics averaged over the tasks, and
    whether it is feasible. ``core`` is the config's device, tasks, env_kwargs, controller, recoveries, seed."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import exo_gym  # noqa: F401
    from exo_gym.controllers import make_controller
    from exo_gym.experiments.evaluate import joint_metrics
    from exo_gym.registry import make_env
    from exo_gym.rollout import rollout

    t0 = time.perf_counter()
    values = design_values(core["device"], params, core["env_kwargs"])
    kw = {k: (tuple(v) if k == "stiffness" else v) for k, v in values.items()}
    levels: dict[str, dict] = {}
    out = {"levels": levels, "error": None, "unstable": False, "measures": None}
    try:
        for rec in core["recoveries"]:
            acc = {k: [] for k in (*OBJECTIVES, "saturation", "force_peak")}
            for env_id in core["tasks"]:
                env = make_env(env_id, recovery=rec, **core["env_kwargs"], **_device_kw(core["device"]), **kw)
                try:
                    u = env.unwrapped
                    if out["measures"] is None:
                        out["measures"] = u.device.design_measures(u)
                    ro = rollout(env, make_controller(core["controller"], env), seed=core["seed"])
                    dev = u.layout.device_slice
                    ten = ro.tension[:, dev].clip(min=0.0)
                    lim = np.asarray(u.sim.max_force_n[dev], dtype=float)
                finally:
                    env.close()
                m = joint_metrics(ro)
                unstable = bool(ro.unstable) or not np.all(np.isfinite(ro.q))
                out["unstable"] |= unstable
                acc["tracking"].append(float(np.mean(m["rmse_deg"])))
                acc["jrf"].append(float(np.mean(m["jrf_rms_n"])))
                acc["force"].append(float(ten.sum(axis=1).mean()) if ten.size else 0.0)
                acc["force_peak"].append(float(ten.sum(axis=1).max()) if ten.size else 0.0)
                acc["saturation"].append(float(np.mean(np.any(ten >= SATURATION_FRACTION * lim, axis=1))) if ten.size else 0.0)
            levels[f"{rec:g}"] = {k: (float(np.mean(v)) if k != "saturation" else float(np.max(v))) for k, v in acc.items()}
    except ParameterError as e:  # the candidate does not build (e.g. a linkage that does not assemble)
        out["error"] = str(e)
    except Exception as e:  # noqa: BLE001 - any failure of a candidate is its infeasibility, never the study's end
        out["error"] = f"{type(e).__name__}: {e}"
    out["duration_s"] = time.perf_counter() - t0
    return out


def _device_kw(device: str) -> dict:
    """A user's ``module:Class`` device is passed to the env; a registered one is the task's own."""
    return {"device": device} if ":" in device else {}


def constraints_of(cfg: dict, res: dict) -> dict[str, float]:
    """The constraint values of a scored candidate (each <= 0 when satisfied)."""
    lv = res["levels"]
    sat = max((v["saturation"] for v in lv.values()), default=1.0)
    out = {
        "stable": 1.0 if (res["error"] or res["unstable"] or len(lv) < len(cfg["recoveries"])) else -1.0,
        "saturation": (sat if math.isfinite(sat) else 1.0) - cfg["constraints"]["max_saturation"],
    }
    meas = res.get("measures") or {}
    for key, lo in cfg["constraints"].items():
        if key.startswith("min_"):  # a device's design measure, e.g. the linkage's clearance_mm
            v = meas.get(key.removeprefix("min_"))
            out[key.removeprefix("min_")] = (lo - v) if v is not None and math.isfinite(v) else 1.0
    return out


def weighted_levels(cfg: dict, levels: dict, ref: dict) -> dict[str, float]:
    """J_r per recovery level: the weighted metrics over the reference design's, normalised to 1 for it."""
    w = cfg["objectives"]
    tot = sum(w.values())
    out = {}
    for r, m in levels.items():
        s = 0.0
        for k in OBJECTIVES:
            if w[k]:
                base = ref[r][k]
                s += w[k] * (m[k] / base if base > 0 else (0.0 if m[k] == 0 else math.inf))
        out[r] = s / tot
    return out


def objective_values(cfg: dict, res: dict, ref: dict, feasible: bool) -> list[float]:
    """What the study minimises: [mean J_r] (weighted) or [tracking, jrf, force] means (pareto)."""
    lv = res["levels"]
    if cfg["mode"] == "weighted":
        j = weighted_levels(cfg, lv, ref) if len(lv) == len(ref) else {}
        v = float(np.mean(list(j.values()))) if j else math.nan
        if not math.isfinite(v):
            v = INFEASIBLE_FACTOR
        if not feasible and cfg["sampler"] == "cmaes":
            v += INFEASIBLE_FACTOR  # CMA-ES has no constraints: a penalty
        return [v]
    vals = []
    for k in ("tracking", "jrf", "force"):
        x = float(np.mean([m[k] for m in lv.values()])) if len(lv) == len(ref) else math.nan
        vals.append(x if math.isfinite(x) else INFEASIBLE_FACTOR * float(np.mean([m[k] for m in ref.values()])))
    return vals


# ---------------------------------------------------------------------------------------------- the study
def _core(cfg: dict) -> dict:
    return {k: cfg[k] for k in ("device", "tasks", "env_kwargs", "controller", "recoveries", "seed")}


def _check_before_writing(cfg: dict, config: str | Path) -> None:
    """Build every task env with the default design and the controller once, so a bad env id, env keyword or
    controller is a one-line error before anything is written."""
    import exo_gym  # noqa: F401
    from exo_gym.controllers import make_controller
    from exo_gym.controllers.base import check_actions
    from exo_gym.registry import make_env

    for env_id in cfg["tasks"]:
        try:
            env = make_env(env_id, recovery=cfg["recoveries"][0], **cfg["env_kwargs"], **_device_kw(cfg["device"]))
            try:
                if env.unwrapped.device.name != cfg["device_name"]:
                    raise ParameterError(
                        f"task {env_id!r} runs device={env.unwrapped.device.name!r}, not the config's "
                        f"device={cfg['device_name']!r}"
                    )
                if env.unwrapped.control != "device":
                    raise ParameterError(
                        f"task {env_id!r} is a joint-control env; the study scores device-control envs "
                        "(the patient drives the muscles, the controller the device)"
                    )
                try:
                    check_actions(make_controller(cfg["controller"], env), env)
                except ParameterError:
                    raise
                except Exception as e:  # noqa: BLE001 - the user's controller failing on its first step
                    raise ParameterError(
                        f"controller={cfg['controller']!r} fails on the first step of {env_id!r}: {type(e).__name__}: {e}"
                    ) from None
            finally:
                env.close()
        except ParameterError as e:
            raise ParameterError(f"config={str(config)!r}: {e}") from None


def _distributions(cfg: dict) -> dict:
    from optuna.distributions import FloatDistribution

    return {k: FloatDistribution(b["low"], b["high"], log=b["log"]) for k, b in cfg["variables"].items()}


def _sampler(cfg: dict, seed: int):
    import optuna

    # the constraints reach TPE and NSGA-II as each trial's ``set_constraint`` values (Optuna >= 5)
    if cfg["sampler"] == "tpe":
        return optuna.samplers.TPESampler(seed=seed, n_startup_trials=10, multivariate=True, constant_liar=True)
    if cfg["sampler"] == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, n_startup_trials=5, warn_independent_sampling=False)
    return optuna.samplers.NSGAIISampler(seed=seed, population_size=cfg["population"])


def _open_study(cfg: dict, folder: Path, h: str, create: bool):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = optuna.storages.RDBStorage(
        f"sqlite:///{(folder / 'study.db').resolve()}", engine_kwargs={"connect_args": {"timeout": 30}}
    )
    directions = ["minimize"] if cfg["mode"] == "weighted" else ["minimize"] * 3
    if not create:
        return optuna.load_study(study_name=STUDY_NAME, storage=storage, sampler=_sampler(cfg, cfg["seed"]))
    study = optuna.create_study(
        study_name=STUDY_NAME, storage=storage, directions=directions, sampler=_sampler(cfg, cfg["seed"]), load_if_exists=True
    )
    if study.user_attrs.get("config_hash") is None:
        study.set_user_attr("config_hash", h)
    return study


def _stored_hash(folder: Path) -> str | None:
    """The config hash recorded in ``folder`` (config.yaml, else the study), or None for a fresh folder."""
    p = folder / "config.yaml"
    if p.is_file():
        try:
            return (yaml.safe_load(p.read_text()) or {}).get("config_hash", "?")
        except (yaml.YAMLError, UnicodeDecodeError):
            return "?"
    if (folder / "study.db").is_file():
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        try:
            st = optuna.load_study(study_name=STUDY_NAME, storage=f"sqlite:///{(folder / 'study.db').resolve()}")
            return st.user_attrs.get("config_hash", "?")
        except KeyError:
            return "?"
    return None


def optimize_design(
    config: str | Path,
    out: str | Path | None = None,
    backend: str = "pool",
    workers: int | None = None,
    address: str | None = None,
    trials: int | None = None,
    progress: bool = True,
) -> Path:
    """Run (or resume) a design study; returns its folder."""
    try:
        import optuna  # noqa: F401
    except ImportError:  # pragma: no cover
        raise ParameterError("optimize-design needs optuna: pip install -e .[design]") from None
    cfg = load_design_config(config)
    if trials is not None:
        if isinstance(trials, bool) or not isinstance(trials, int) or not 1 <= trials <= 100_000:
            raise ParameterError(f"trials={trials!r} must be an integer in [1, 100000]")
        cfg["trials"] = trials
    if backend not in ("pool", "ray"):
        raise ParameterError(f"backend={backend!r} is unknown; valid values are 'pool', 'ray'")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 256):
        raise ParameterError(f"workers={workers!r} is out of range; valid range is [1, 256]")
    if address is not None and backend != "ray":
        raise ParameterError(f"address={address!r} applies to backend='ray'; add --backend ray or drop --address")
    if cfg["sampler"] == "cmaes":
        try:
            import cmaes  # noqa: F401
        except ImportError:  # pragma: no cover
            raise ParameterError("sampler='cmaes' needs the cmaes package: pip install -e .[design]") from None
    _check_before_writing(cfg, config)
    h = config_hash(cfg)
    folder = Path(out) if out else Path("runs") / "design_opt" / cfg["name"]
    if folder.is_dir():
        old = _stored_hash(folder)
        if old is not None and old != h:
            raise ParameterError(
                f"out={str(folder)!r} holds a study of another config (hash {old}, this config {h}); "
                "use another --out, or the same config to resume it"
            )
    from exo_gym.fileio import out_dir, output_lock

    folder = out_dir(folder)
    with output_lock(folder):
        return _run(cfg, h, folder, backend, workers, address, progress)


def _run(cfg, h, folder: Path, backend, workers, address, progress) -> Path:
    import sys

    import optuna  # noqa: F401
    from optuna.trial import TrialState

    n_workers = workers or (os.cpu_count() or 1)
    runner = _Runner(backend, n_workers, address)
    fresh = not (folder / "study.db").is_file()
    try:
        # the baselines first: a config whose baseline is unstable is refused before anything is written
        stored = None if fresh else _open_study(cfg, folder, h, create=False).user_attrs.get("baselines")
        baselines = stored or _score_baselines(cfg, runner)
    except BaseException:
        runner.close()
        if fresh and folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()
        raise
    (folder / "config.yaml.tmp").write_text(yaml.safe_dump({**cfg, "config_hash": h}, sort_keys=False))
    os.replace(folder / "config.yaml.tmp", folder / "config.yaml")
    study = _open_study(cfg, folder, h, create=True)
    if study.user_attrs.get("config_hash") != h:
        runner.close()
        raise ParameterError(
            f"out={str(folder)!r}: its study.db holds a study of another config "
            f"(hash {study.user_attrs.get('config_hash')}, this config {h}); use another --out"
        )
    if not study.user_attrs.get("baselines"):
        study.set_user_attr("baselines", baselines)
    # trials a killed run left in flight: their parameters queued again (once: a point that was itself queued
    # again and did not finish is not queued a third time), then marked failed
    stale = study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
    waiting = {t.user_attrs.get("requeued_from") for t in study.get_trials(deepcopy=False, states=(TrialState.WAITING,))}
    requeued = 0
    for t in stale:
        if "requeued_from" not in t.user_attrs and t.number not in waiting:
            study.enqueue_trial(t.params, user_attrs={"requeued_from": t.number})
            requeued += 1
        study.tell(t.number, state=TrialState.FAIL)
    kept = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
    if kept or stale:
        sys.stderr.write(
            f"exo-gym: resuming the study in {folder}: {kept} finished trials kept"
            + (f", {len(stale)} interrupted ({requeued} queued again)" if stale else "")
            + "\n"
        )
    # a resumed run draws on from where the stored trials leave the sampler, not from its first numbers again
    study.sampler = _sampler(cfg, cfg["seed"] + len(study.trials))
    t_start = time.time()
    n_new = 0
    finished = False
    log = _read_json(folder / "runs.json", [])
    log.append({"backend": backend, "workers": n_workers, "new_trials": 0, "wall_s": 0.0, "ended": None})

    def save_log(ended: bool = False) -> None:
        log[-1].update(
            new_trials=n_new, wall_s=round(time.time() - t_start, 2), ended=time.strftime("%Y-%m-%dT%H:%M:%S") if ended else None
        )
        tmp = folder / "runs.json.tmp"
        tmp.write_text(json.dumps(log, indent=1) + "\n")
        os.replace(tmp, folder / "runs.json")

    save_log()
    # a point already scored (the sampler may propose it again) is told its stored result, not simulated again
    seen = {
        _key(t.params): (t.number, t.user_attrs["result"])
        for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        if "result" in t.user_attrs
    }
    try:
        ref = _baselines(cfg, study, folder)
        done = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
        todo = max(cfg["trials"] - done, 0)
        if todo == 0:
            sys.stderr.write(
                f"exo-gym: the study in {folder} already has {done} finished trials (asked: {cfg['trials']}); nothing to run\n"
            )
        bar = None
        if progress and todo:
            from tqdm import tqdm

            bar = tqdm(total=todo, desc=f"optimize-design ({backend})", unit="trial")
        dists = _distributions(cfg)
        core = _core(cfg)
        in_flight: dict = {}
        submitted = 0
        try:
            while submitted < todo or in_flight:
                while submitted < todo and len(in_flight) < n_workers:
                    trial = study.ask(dists)
                    submitted += 1
                    old = seen.get(_key(trial.params))
                    if old is not None:
                        in_flight[_Done(old[1])] = trial
                    else:
                        in_flight[runner.submit(core, trial.params)] = trial
                ready = [f for f in in_flight if isinstance(f, _Done)]
                if ready:
                    fut, res = ready[0], ready[0].result
                else:
                    fut, res = runner.next_done(list(in_flight))
                trial = in_flight.pop(fut)
                if isinstance(fut, _Done):
                    trial.set_user_attr("same_as_trial", seen[_key(trial.params)][0])
                cons = constraints_of(cfg, res)
                feasible = all(c <= 0 for c in cons.values())
                trial.set_user_attr("result", res)
                trial.set_user_attr("constraint", cons)
                trial.set_user_attr("feasible", feasible)
                if cfg["sampler"] != "cmaes":  # CMA-ES cannot use them (it sees the penalty instead)
                    for k, c in cons.items():
                        trial.set_constraint(k, c)
                study.tell(trial, objective_values(cfg, res, ref, feasible))
                seen.setdefault(_key(trial.params), (trial.number, res))
                n_new += 1
                _write_tables(cfg, study, folder, ref)
                save_log()
                if bar is not None:
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
        finished = True
    finally:
        runner.close()
        save_log(ended=finished)
    ref = study.user_attrs.get("baselines")
    if ref:
        _write_tables(cfg, study, folder, ref[next(iter(ref))]["levels"])
        _write_figures(cfg, study, folder)
        _write_summary(cfg, study, folder, log)
    return folder


class _Done:
    """A result already known (a repeated point): stands in for a future."""

    def __init__(self, result: dict):
        self.result = result


def _key(params: dict) -> str:
    return json.dumps({k: float(v) for k, v in params.items()}, sort_keys=True)


def _read_json(p: Path, default):
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return default


def _score_baselines(cfg, runner) -> dict:
    """The device's baseline designs (serial: seed 000's high and low spring sets; linkage: the shipped design)
    scored under the config's controller, tasks and levels; refused if one is not stable."""
    core = _core(cfg)
    designs = device_class(cfg["device"]).baseline_designs or {"default": {}}
    names = list(designs)
    futs = {runner.submit(core, designs[n]): n for n in names}
    stored = {}
    while futs:
        fut, res = runner.next_done(list(futs))
        stored[futs.pop(fut)] = res
    stored = {n: stored[n] for n in names}
    bad = [n for n, r in stored.items() if r["error"] or r["unstable"]]
    if bad:
        raise ParameterError(
            f"baseline design {bad[0]!r} is not stable under controller={cfg['controller']!r} on "
            f"{cfg['tasks']}: {stored[bad[0]]['error'] or 'the rollout blew up'}"
        )
    return stored


def _baselines(cfg, study, folder: Path) -> dict:
    """Write baselines.csv from the study's stored baselines; returns the reference's per-level metrics."""
    stored = study.user_attrs["baselines"]
    ref = stored[next(iter(stored))]["levels"]
    rows = []
    for n, r in stored.items():
        j = weighted_levels(cfg, r["levels"], ref)
        for lv, m in r["levels"].items():
            rows.append(
                {"design": n, "recovery": lv, **{k: m[k] for k in (*OBJECTIVES, "force_peak", "saturation")}, "weighted": j[lv]}
            )
    _write_csv(folder / "baselines.csv", rows)
    return ref


def _write_csv(path: Path, rows: list[dict]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.10g}" if isinstance(v, float) else v) for k, v in r.items()})
    os.replace(tmp, path)


def trial_rows(cfg: dict, study, ref: dict) -> list[dict]:
    """One row per trial of the study (every state)."""
    rows = []
    for t in study.get_trials(deepcopy=False):
        res = t.user_attrs.get("result") or {}
        row = {"trial": t.number, "state": t.state.name, "feasible": t.user_attrs.get("feasible", "")}
        if t.values is not None:
            if cfg["mode"] == "weighted":
                row["objective"] = t.values[0]
            else:
                row.update({"obj_tracking": t.values[0], "obj_jrf": t.values[1], "obj_force": t.values[2]})
        row.update({k: t.params.get(k, "") for k in cfg["variables"]})
        lv = res.get("levels") or {}
        j = weighted_levels(cfg, lv, ref) if len(lv) == len(ref) else {}
        for r, m in lv.items():
            for k in (*OBJECTIVES, "saturation"):
                row[f"{k}@{r}"] = m[k]
            if r in j:
                row[f"weighted@{r}"] = j[r]
        row["error"] = res.get("error") or ("unstable" if res.get("unstable") else "")
        row["duration_s"] = res.get("duration_s", "")
        rows.append(row)
    return rows


def best_trial(cfg: dict, study):
    """The chosen design: the feasible trial with the least weighted objective (pareto mode: the front member
    with the least weighted objective, by the config's weights)."""
    from optuna.trial import TrialState

    ref = study.user_attrs["baselines"]
    ref = ref[next(iter(ref))]["levels"]
    ok = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)) if t.user_attrs.get("feasible")]
    if not ok:
        return None

    def score(t):
        j = weighted_levels(cfg, t.user_attrs["result"]["levels"], ref)
        return float(np.mean(list(j.values())))

    if cfg["mode"] == "pareto":
        front = {t.number for t in pareto_front(ok)}
        ok = [t for t in ok if t.number in front]
    return min(ok, key=score)


def pareto_front(trials) -> list:
    """The non-dominated trials (all objectives minimised)."""
    vals = [np.asarray(t.values) for t in trials]
    out = []
    for i, v in enumerate(vals):
        if not any(np.all(u <= v) and np.any(u < v) for k, u in enumerate(vals) if k != i):
            out.append(trials[i])
    return out


def _write_tables(cfg, study, folder: Path, ref: dict) -> None:
    from exo_gym.devices.design import write_design

    _write_csv(folder / "trials.csv", trial_rows(cfg, study, ref))
    best = best_trial(cfg, study)
    if best is not None:
        vals = design_values(cfg["device"], best.params, cfg["env_kwargs"])
        j = weighted_levels(cfg, best.user_attrs["result"]["levels"], ref)
        write_design(
            folder / "best_design.yaml",
            cfg["device_name"],
            vals,
            header=f"exo-gym optimize-design: trial {best.number} of study {cfg['name']!r} (config hash "
            f"{config_hash(cfg)})\nweighted objective per recovery level (reference = 1): "
            + ", ".join(f"{r}: {v:.4f}" for r, v in j.items())
            + f"\nrun it: exo-gym evaluate --env {cfg['tasks'][0]} --env-kwargs design={folder / 'best_design.yaml'}",
        )


def _write_figures(cfg, study, folder: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from optuna.trial import TrialState

    base = study.user_attrs["baselines"]
    ref = base[next(iter(base))]["levels"]
    done = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))]
    if not done:
        return
    feas = [t for t in done if t.user_attrs.get("feasible")]

    def mean_j(t):
        return float(np.mean(list(weighted_levels(cfg, t.user_attrs["result"]["levels"], ref).values())))

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    xs = [t.number for t in feas]
    ys = [mean_j(t) for t in feas]
    ax.scatter(xs, ys, s=14, color="C0", alpha=0.6, label="feasible trial")
    inf = [t.number for t in done if not t.user_attrs.get("feasible")]
    if inf:
        top = max(ys) if ys else 1.0
        ax.scatter(inf, [top] * len(inf), marker="x", color="C3", s=20, label="infeasible trial (at the top)")
    if feas:
        order = np.argsort(xs)
        best = np.minimum.accumulate(np.asarray(ys)[order])
        ax.step(np.asarray(xs)[order], best, where="post", color="k", lw=1.5, label="best so far")
    for i, (n, r) in enumerate(base.items()):
        v = float(np.mean(list(weighted_levels(cfg, r["levels"], ref).values())))
        ax.axhline(v, color=f"C{i + 1}", ls="--", lw=1, label=f"baseline {n}: {v:.3f}")
    ax.set_xlabel("trial")
    ax.set_ylabel(f"weighted objective (reference {next(iter(base))} = 1)")
    ax.set_title(f"{cfg['name']}: convergence ({cfg['sampler']}, {len(done)} trials)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    fig.tight_layout()
    fig.savefig(folder / "convergence.png", dpi=120)
    plt.close(fig)
    if cfg["mode"] != "pareto" and len(feas) < 2:
        return
    # tracking vs JRF, colour = force: the trade-off (pareto mode: the front; weighted mode: the cloud)
    pts = [
        (
            float(np.mean([m["tracking"] for m in t.user_attrs["result"]["levels"].values()])),
            float(np.mean([m["jrf"] for m in t.user_attrs["result"]["levels"].values()])),
            float(np.mean([m["force"] for m in t.user_attrs["result"]["levels"].values()])),
            t,
        )
        for t in feas
    ]
    if not pts:
        return

    def means(t_levels):
        lv = list(t_levels.values())
        return float(np.mean([m["tracking"] for m in lv])), float(np.mean([m["jrf"] for m in lv]))

    front = pareto_front([p[3] for p in pts]) if cfg["mode"] == "pareto" else []
    best = best_trial(cfg, study)
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4.6))
    # left: every feasible trial; right: zoomed on the front (or the best tenth), the baselines and the choice
    if front:
        near = [means(t.user_attrs["result"]["levels"]) for t in front]
    else:
        k = max(len(pts) // 10, 1)
        near = [(p[0], p[1]) for p in sorted(pts, key=lambda p: p[0])[:k]]
    near += [means(r["levels"]) for r in base.values()][-1:]  # the nearest seed design (its last: 'low') in view
    x_hi, y_lo, y_hi = max(x for x, _ in near), min(y for _, y in near), max(y for _, y in near)
    for ax, zoom in zip(axes, (False, True)):
        sc = ax.scatter(
            [p[0] for p in pts],
            [p[1] for p in pts],
            c=[p[2] for p in pts],
            cmap="viridis",
            s=18,
            alpha=0.8,
            label="feasible trial (colour: force)",
        )
        if front:
            f = sorted(means(t.user_attrs["result"]["levels"]) for t in front)
            ax.scatter(
                *zip(*f), facecolors="none", edgecolors="k", s=60, label=f"Pareto front ({len(front)} designs, 3 objectives)"
            )
        for i, (n, r) in enumerate(base.items()):
            ax.scatter(
                *[[v] for v in means(r["levels"])],
                marker="*",
                s=160,
                color=f"C{i + 1}",
                edgecolors="k",
                label=f"baseline design {n}",
            )
        if best is not None:
            ax.scatter(
                *[[v] for v in means(best.user_attrs["result"]["levels"])],
                marker="D",
                s=70,
                facecolors="none",
                edgecolors="C3",
                linewidths=2,
                label=f"best_design.yaml (trial {best.number})",
            )
        ax.set_xlabel(LABELS["tracking"] + " (mean over levels)")
        ax.set_ylabel(LABELS["jrf"])
        if zoom:
            pad = 0.08 * (y_hi - y_lo + 1e-9)
            ax.set_xlim(0.0, 1.15 * x_hi)
            ax.set_ylim(y_lo - pad, y_hi + pad)
            ax.set_title("zoom: front and seed designs")
        else:
            ax.set_title("all feasible trials")
    fig.colorbar(sc, ax=axes, label=LABELS["force"] + " (mean over levels)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle(f"{cfg['name']}: tracking vs joint reaction force")
    fig.subplots_adjust(bottom=0.25, top=0.86, wspace=0.3, right=0.78)
    fig.savefig(folder / ("pareto.png" if cfg["mode"] == "pareto" else "tradeoff.png"), dpi=120)
    plt.close(fig)


def _write_summary(cfg, study, folder: Path, log: list[dict]) -> None:
    from optuna.trial import TrialState

    base = study.user_attrs["baselines"]
    ref_name = next(iter(base))
    ref = base[ref_name]["levels"]
    trials = study.get_trials(deepcopy=False)
    done = [t for t in trials if t.state == TrialState.COMPLETE]
    feas = [t for t in done if t.user_attrs.get("feasible")]
    best = best_trial(cfg, study)
    lines = [
        f"# Design study `{cfg['name']}`",
        "",
        f"Device `{cfg['device']}`, controller `{cfg['controller']}`, tasks {', '.join(f'`{t}`' for t in cfg['tasks'])}, "
        f"recovery levels {', '.join(f'{r:g}' for r in cfg['recoveries'])}, episode seed {cfg['seed']}; mode "
        f"`{cfg['mode']}`, sampler `{cfg['sampler']}`; config hash `{config_hash(cfg)}`.",
        "",
        f"Trials: {len(done)} finished ({len(feas)} feasible, {len(done) - len(feas)} infeasible), "
        f"{len([t for t in trials if t.state == TrialState.FAIL])} failed or interrupted (their parameters are queued "
        "again), study in `study.db`.",
        "",
    ]
    tot_new = sum(r["new_trials"] for r in log)
    tot_wall = sum(r["wall_s"] for r in log)
    lines.append("Runs of this study (wall time includes the baselines' first scoring):")
    lines.append("")
    lines.append("| run | backend | workers | new trials | wall [s] | trials/min |")
    lines.append("|---|---|---|---|---|---|")
    for i, r in enumerate(log):
        tpm = 60 * r["new_trials"] / r["wall_s"] if r["wall_s"] > 0 else 0.0
        cut = "" if r.get("ended") else " (killed; up to its last trial)"
        lines.append(f"| {i + 1}{cut} | {r['backend']} | {r['workers']} | {r['new_trials']} | {r['wall_s']:.1f} | {tpm:.1f} |")
    if tot_wall > 0:
        lines += ["", f"All runs: {tot_new} trials in {tot_wall:.1f} s = {60 * tot_new / tot_wall:.1f} trials/min."]
    w = cfg["objectives"]
    lines += [
        "",
        "Weighted objective J = sum_i w_i m_i / m_i("
        + ref_name
        + ") / sum_i w_i per recovery level, weights "
        + ", ".join(f"{k} {v:g}" for k, v in w.items())
        + f"; `{ref_name}` scores 1, lower is better.",
    ]
    if best is None:
        lines += ["", "No feasible design yet."]
    else:
        designs = {
            f"optimum (trial {best.number})": best.user_attrs["result"]["levels"],
            **{n: r["levels"] for n, r in base.items()},
        }
        lines += [
            "",
            "## The optimum against the baselines",
            "",
            "| recovery | design | tracking RMSE [deg] | device force [N] | JRF RMS [N] | saturated steps | J |",
            "|---|---|---|---|---|---|---|",
        ]
        jall = {n: weighted_levels(cfg, lv, ref) for n, lv in designs.items()}
        for r in ref:
            for n, lv in designs.items():
                m = lv[r]
                lines.append(
                    f"| {r} | {n} | {m['tracking']:.3f} | {m['force']:.3f} | {m['jrf']:.3f} | "
                    f"{100 * m['saturation']:.1f} % | {jall[n][r]:.4f} |"
                )
        bname = next(iter(designs))
        lines += [
            "",
            "Change of the optimum against each baseline (negative: the optimum is lower, i.e. better):",
            "",
            "| recovery | against | tracking | force | JRF | J | optimum better on J |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in ref:
            for n in base:
                o, b = designs[bname][r], base[n]["levels"][r]
                pct = {k: 100 * (o[k] - b[k]) / b[k] if b[k] else math.nan for k in OBJECTIVES}
                jo, jb = jall[bname][r], jall[n][r]
                lines.append(
                    f"| {r} | {n} | {pct['tracking']:+.1f} % | {pct['force']:+.1f} % | {pct['jrf']:+.1f} % | "
                    f"{jo - jb:+.4f} | {'yes' if jo < jb else 'no'} |"
                )
        vals = design_values(cfg["device"], best.params, cfg["env_kwargs"])
        shown = {k: v for k, v in vals.items() if isinstance(v, (int, float, list))}
        lines += [
            "",
            "Optimum design (`best_design.yaml`): "
            + ", ".join(f"{k} = {[round(x, 1) for x in v] if isinstance(v, list) else f'{v:.4g}'}" for k, v in shown.items()),
            "",
            f"Run it: `exo-gym evaluate --env {cfg['tasks'][0]} --controller {cfg['controller']} "
            f"--env-kwargs design={folder / 'best_design.yaml'}`",
        ]
        if cfg["mode"] == "pareto":
            front = pareto_front(feas)
            lines += [
                "",
                f"## Pareto front ({len(front)} of {len(feas)} feasible designs; objectives: mean tracking, JRF, "
                "force over the levels)",
                "",
            ]
            for n, r in base.items():
                lv = r["levels"].values()
                v = np.array([np.mean([m[k] for m in lv]) for k in ("tracking", "jrf", "force")])
                dom = [t.number for t in front if np.all(np.asarray(t.values) <= v) and np.any(np.asarray(t.values) < v)]
                lines.append(
                    f"- `{n}` (tracking {v[0]:.3f} deg, JRF {v[1]:.3f} N, force {v[2]:.3f} N): "
                    + (
                        f"dominated by {len(dom)} front designs (trials {', '.join(map(str, dom[:12]))}"
                        f"{' ...' if len(dom) > 12 else ''})"
                        if dom
                        else "not dominated by any design found"
                    )
                )
            lines += ["", "![Pareto](pareto.png)"]
        elif (folder / "tradeoff.png").is_file():
            lines += ["", "![trade-off](tradeoff.png)"]
    lines += [
        "",
        "![convergence](convergence.png)",
        "",
        f"Watch a long run: `optuna-dashboard sqlite:///{(folder / 'study.db').resolve()}` (pip install optuna-dashboard; "
        "it serves on 127.0.0.1:8080).",
        "",
    ]
    from exo_gym.provenance import provenance_md

    lines += provenance_md(config_hash=config_hash(cfg))
    (folder / "summary.md").write_text("\n".join(lines))


# ---------------------------------------------------------------------------------------------- workers
def _failed(e: BaseException) -> dict:
    """The result of a candidate whose worker failed (an infeasible trial, with the reason)."""
    return {
        "levels": {},
        "error": f"worker failed: {type(e).__name__}: {e}",
        "unstable": False,
        "measures": None,
        "duration_s": 0.0,
    }


class _Runner(Runner):
    """Runs ``score_design`` on a spawn process pool or as Ray tasks (:class:`~exo_gym.experiments.runner.Runner`);
    the parent only asks and tells. A worker that fails gives its trial a failed result (:func:`_failed`)."""

    def __init__(self, backend: str, workers: int, address: str | None):
        super().__init__(score_design, backend, workers, address)

    def submit(self, core: dict, params: dict):
        return super().submit(core, dict(params))

    def next_done(self, futs: list):
        """(future, result) of the first of ``futs`` to finish."""
        f = self.first_done(futs)
        try:
            return f, self.result(f)
        except Exception as e:  # noqa: BLE001 - e.g. a worker killed by a crash in native code
            return f, _failed(e)
