"""Scoring one candidate design of ``exo-gym optimize-design`` (a worker's job): its rollouts on the configured
tasks and recovery levels, its metrics, constraints and objective values."""

from __future__ import annotations

import math
import os
import time

import numpy as np

from exo_gym.errors import ParameterError
from exo_gym.experiments.design_config import INFEASIBLE_FACTOR, OBJECTIVES, SATURATION_FRACTION, design_values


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
                env = make_env(env_id, recovery=rec, **core["env_kwargs"], **device_kw(core["device"]), **kw)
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


def device_kw(device: str) -> dict:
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
