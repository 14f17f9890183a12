"""``exo-gym tune``: hyper-parameter search with Optuna, in RL Baselines3 Zoo's convention.

* TPE sampler, ``MedianPruner(n_startup_trials=5, n_warmup_steps=n_evaluations // 3)``; each trial trains for
  ``--timesteps`` steps and reports its mean evaluation return ``--n-evaluations`` times (the pruner's signal);
  the objective is the last one.
* The study lives in ``OUT/study.db`` (SQLite; ``study_name`` = ``<algo>_<Env>``): a second call with the same
  ``--out`` resumes it (``load_if_exists``), so an interrupted search keeps every finished trial.
* ``OUT/best.yaml`` is rewritten after every trial with the best trial's hyper-parameters, in the layout of
  ``configs/train/<algo>.yaml``: ``exo-gym train --config OUT/best.yaml`` trains with them.
* ``--backend ray`` runs ``--jobs`` trials at a time as Ray tasks sharing the study's storage (``ray`` extra).

The search spaces follow RL Zoo's samplers (``rl_zoo3/hyperparams_opt.py``), narrowed to this problem's scale:
a 10 ms control step, episodes of 300-600 steps, 3-10 actions.
"""

from __future__ import annotations

import sys
from pathlib import Path

import yaml

from exo_gym.errors import ParameterError, check_range
from exo_gym.experiments.train import ALGOS, algo_class, check_hyperparams, load_hyperparams, make_vec
from exo_gym.fileio import write_text_atomic


def sample_params(trial, algo: str) -> dict:
    """One point of the search space (SB3 keyword arguments)."""
    net = trial.suggest_categorical("net_arch", ["tiny", "small", "medium"])
    arch = {"tiny": [32, 32], "small": [64, 64], "medium": [128, 128]}[net]
    gamma = trial.suggest_categorical("gamma", [0.95, 0.98, 0.99, 0.995])
    lr = trial.suggest_float("learning_rate", 1e-5, 3e-3, log=True)
    if algo == "ppo":
        n_steps = trial.suggest_categorical("n_steps", [128, 256, 512, 1024])
        batch = trial.suggest_categorical("batch_size", [64, 128, 256])
        return {
            "learning_rate": lr,
            "gamma": gamma,
            "n_steps": n_steps,
            "batch_size": batch,
            "n_epochs": trial.suggest_categorical("n_epochs", [5, 10, 20]),
            "gae_lambda": trial.suggest_categorical("gae_lambda", [0.9, 0.95, 0.98]),
            "clip_range": trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3]),
            "ent_coef": trial.suggest_float("ent_coef", 1e-8, 1e-2, log=True),
            "policy_kwargs": {"net_arch": arch, "log_std_init": trial.suggest_float("log_std_init", -3.0, 0.0)},
        }
    out = {
        "learning_rate": lr,
        "gamma": gamma,
        "batch_size": trial.suggest_categorical("batch_size", [64, 128, 256]),
        "tau": trial.suggest_categorical("tau", [0.005, 0.01, 0.02]),
        "train_freq": trial.suggest_categorical("train_freq", [1, 4, 8]),
        "learning_starts": trial.suggest_categorical("learning_starts", [500, 1000, 2000]),
        "policy_kwargs": {"net_arch": arch},
    }
    out["gradient_steps"] = out["train_freq"]
    return out


def _objective(algo, env_id, timesteps, n_evaluations, eval_episodes, base, seed):
    def objective(trial):
        import numpy as np
        import optuna
        import torch
        from stable_baselines3.common.callbacks import EvalCallback
        from stable_baselines3.common.vec_env import VecNormalize

        torch.set_num_threads(1)
        hp = dict(base)
        env_kwargs = hp.pop("env_kwargs", {}) or {}
        residual = hp.pop("residual", None)
        hp.pop("residual_scale", None)
        n_envs = hp.pop("n_envs", 1)
        hp.pop("n_timesteps", None)
        normalize = hp.pop("normalize", True)
        policy = hp.pop("policy", "MlpPolicy")
        hp.update(sample_params(trial, algo))
        cls = algo_class(algo)
        check_hyperparams(cls, hp)
        from exo_gym.residual import check_residual

        res = check_residual(residual) if isinstance(residual, dict) else None
        venv = make_vec(env_id, n_envs, seed + trial.number, env_kwargs, None, residual=res)
        eval_env = make_vec(env_id, 1, seed + 10_000, env_kwargs, None, residual=res)
        if normalize:
            venv = VecNormalize(venv, gamma=hp["gamma"])
            eval_env = VecNormalize(eval_env, training=False, norm_reward=False)
        every = max(timesteps // n_evaluations // n_envs, 1)

        class Report(EvalCallback):
            def _on_step(self) -> bool:
                ok = super()._on_step()
                if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
                    self.n_reports += 1
                    trial.report(self.last_mean_reward, self.n_reports)
                    if trial.should_prune():
                        self.pruned = True
                        return False
                return ok

        cb = Report(eval_env, n_eval_episodes=eval_episodes, eval_freq=every, deterministic=True, verbose=0)
        cb.pruned, cb.n_reports = False, 0
        model = cls(policy, venv, seed=seed + trial.number, device="cpu", verbose=0, **hp)
        try:
            model.learn(timesteps, callback=cb)
        finally:
            venv.close()
            eval_env.close()
        if cb.pruned:
            raise optuna.TrialPruned()
        v = float(cb.last_mean_reward)
        return v if np.isfinite(v) else -1e9

    return objective


def _write_best(study, algo: str, env_id: str, base: dict, path: Path) -> None:
    import optuna

    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if not done:
        return

    class Fixed:  # replays the best trial's values through the sampler (the same keywords)
        def __init__(self, params):
            self.params = params

        def __getattr__(self, name):
            return lambda key, *a, **k: self.params[key]

    best = study.best_trial
    hp = sample_params(Fixed(best.params), algo)
    block = {k: v for k, v in base.items() if k not in hp}
    block.update(hp)
    text = (
        f"# exo-gym tune: best of {len(done)} finished trials (trial {best.number}, mean eval return "
        f"{best.value:.2f}); study {study.study_name} in {path.parent / 'study.db'}\n"
    )
    write_text_atomic(path, text + yaml.safe_dump({"default": block, env_id: {}}, sort_keys=False))


def tune(
    algo: str = "ppo",
    env_id: str = "exo_gym/Sinusoid-v0",
    trials: int = 20,
    timesteps: int = 20_000,
    n_evaluations: int = 4,
    eval_episodes: int = 2,
    out: str | Path | None = None,
    backend: str = "local",
    jobs: int = 2,
    seed: int = 0,
    progress: bool = True,
) -> Path:
    """Run (or resume) a study; returns its folder (``study.db``, ``best.yaml``)."""
    try:
        import optuna
    except ImportError:  # pragma: no cover
        raise ParameterError("tune needs optuna: pip install -e .[tune]") from None
    if algo not in ALGOS:
        raise ParameterError(f"algo={algo!r} is unknown; valid values are {', '.join(map(repr, ALGOS))}")
    for name, v, lo in (
        ("trials", trials, 1),
        ("timesteps", timesteps, 100),
        ("n_evaluations", n_evaluations, 1),
        ("eval_episodes", eval_episodes, 1),
        ("jobs", jobs, 1),
    ):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ParameterError(f"{name}={v!r} must be an integer >= {lo}")
    if backend not in ("local", "ray"):
        raise ParameterError(f"backend={backend!r} is unknown; valid values are 'local', 'ray'")
    check_range("seed", seed, 0, 2**31)
    import exo_gym  # noqa: F401
    from exo_gym.registry import check_env_id, make_env

    check_env_id(env_id)
    base = load_hyperparams(algo, env_id)
    make_env(env_id, **(base.get("env_kwargs") or {})).close()
    folder = Path(out) if out is not None else Path("runs") / "tune" / f"{algo}_{env_id.split('/')[-1]}"
    from exo_gym.fileio import out_dir

    out_dir(folder)  # a read-only place, or a file where the folder goes: one line naming --out
    storage = f"sqlite:///{(folder / 'study.db').resolve()}"
    name = f"{algo}_{env_id.split('/')[-1]}"
    sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=5)
    pruner = optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=n_evaluations // 3)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        study_name=name, storage=storage, direction="maximize", sampler=sampler, pruner=pruner, load_if_exists=True
    )
    finished = len([t for t in study.trials if t.state.is_finished()])
    todo = max(trials - finished, 0)
    if todo == 0:
        sys.stderr.write(f"exo-gym: the study in {folder} already has {finished} finished trials (asked: {trials})\n")
    objective = _objective(algo, env_id, timesteps, n_evaluations, eval_episodes, base, seed)
    best_path = folder / "best.yaml"

    def after(st, _trial):
        _write_best(st, algo, env_id, base, best_path)

    if backend == "local":
        study.optimize(objective, n_trials=todo, callbacks=[after], show_progress_bar=progress and todo > 0, catch=(ValueError,))
    else:
        import ray

        ray.init(num_cpus=jobs, include_dashboard=False, ignore_reinit_error=True, log_to_driver=False)

        @ray.remote(num_cpus=1)
        def one(seed_i):
            import optuna as o

            o.logging.set_verbosity(o.logging.WARNING)
            st = o.load_study(
                study_name=name, storage=storage, sampler=o.samplers.TPESampler(seed=seed_i, n_startup_trials=5), pruner=pruner
            )
            st.optimize(objective, n_trials=1, catch=(ValueError,))
            return True

        left = todo
        while left > 0:
            k = min(jobs, left)
            ray.get([one.remote(seed + finished + left - i) for i in range(k)])
            left -= k
            after(optuna.load_study(study_name=name, storage=storage), None)
        ray.shutdown()
    after(study, None)
    return folder
