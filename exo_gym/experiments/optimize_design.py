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

import json
import os
import time
from pathlib import Path

import yaml

from exo_gym.errors import ParameterError
from exo_gym.experiments.design_config import (  # noqa: F401  (re-exported: the study's public names in one place)
    CONSTRAINTS,
    KEYS,
    LABELS,
    OBJECTIVES,
    SAMPLERS,
    STUDY_NAME,
    UNITS,
    config_hash,
    design_values,
    device_class,
    load_design_config,
)
from exo_gym.experiments.design_report import (  # noqa: F401
    best_trial,
    pareto_front,
    trial_rows,
    write_csv,
    write_figures,
    write_summary,
    write_tables,
)
from exo_gym.experiments.design_scoring import constraints_of, device_kw, objective_values, score_design, weighted_levels  # noqa: F401
from exo_gym.experiments.runner import Runner
from exo_gym.fileio import write_text_atomic

# ---------------------------------------------------------------------------------------------- config


# ---------------------------------------------------------------------------------------------- designs


# ---------------------------------------------------------------------------------------------- scoring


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
            env = make_env(env_id, recovery=cfg["recoveries"][0], **cfg["env_kwargs"], **device_kw(cfg["device"]))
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
    from exo_gym.fileio import output_lock

    with output_lock(folder):  # creates the folder; a run refused before it writes leaves none behind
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
        raise
    write_text_atomic(folder / "config.yaml", yaml.safe_dump({**cfg, "config_hash": h}, sort_keys=False))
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
        write_text_atomic(folder / "runs.json", json.dumps(log, indent=1) + "\n")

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
                write_tables(cfg, study, folder, ref)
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
        write_tables(cfg, study, folder, ref[next(iter(ref))]["levels"])
        write_figures(cfg, study, folder)
        write_summary(cfg, study, folder, log)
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
    write_csv(folder / "baselines.csv", rows)
    return ref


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
