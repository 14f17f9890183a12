"""A training run's folder: its name, its checkpoints (the latest usable one, a damaged one refused by name), the
random streams saved beside them, and whether it finished: what ``exo-gym train --resume`` reads back."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import yaml

from exo_gym.errors import ParameterError


def next_run_dir(root: Path, algo: str, env_id: str) -> Path:
    base = root / algo
    name = env_id.split("/")[-1]
    n = 1
    if base.is_dir():
        nums = [int(m.group(1)) for p in base.iterdir() if (m := re.fullmatch(re.escape(name) + r"_(\d+)", p.name))]
        n = max(nums, default=0) + 1
    return base / f"{name}_{n}"


def rng_file(run: Path, steps: int | None) -> Path:
    """Where the training envs' random streams are saved: with the checkpoint of ``steps``, or (None) with the
    final ``model.zip``."""
    return run / "rng.json" if steps is None else run / "checkpoints" / f"rl_model_rng_{steps}_steps.json"


def save_rng(venv, path: Path) -> None:
    """Save every training env's random-number stream (patients, postures: what reset draws)."""
    import json

    states = [g.bit_generator.state for g in venv.get_attr("np_random")]
    from exo_gym.fileio import write_text_atomic

    write_text_atomic(path, json.dumps(states))


def restore_rng(venv, path: Path) -> bool:
    """Continue the envs' random streams saved by :func:`save_rng` (False if there is no usable file)."""
    import json

    import numpy as np

    try:
        states = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    if not isinstance(states, list) or len(states) != venv.num_envs:
        return False
    gens = []
    try:
        for st in states:
            g = np.random.Generator(getattr(np.random, st["bit_generator"])())
            g.bit_generator.state = st
            gens.append(g)
    except (TypeError, KeyError, AttributeError, ValueError):  # a damaged or foreign file: not usable
        return False
    for i, g in enumerate(gens):
        venv.set_attr("np_random", g, indices=[i])
    return True


def latest_checkpoint(run: Path) -> tuple[Path, Path, int]:
    """(model zip, vecnormalize pkl, steps) of the newest checkpoint in ``run/checkpoints``."""
    ck = run / "checkpoints"
    found = []
    for p in ck.glob("rl_model_*_steps.zip") if ck.is_dir() else []:
        m = re.fullmatch(r"rl_model_(\d+)_steps\.zip", p.name)
        vn = ck / f"rl_model_vecnormalize_{m.group(1)}_steps.pkl" if m else None
        if m and vn.is_file():
            found.append((int(m.group(1)), p, vn))
    if not found:
        raise ParameterError(
            f"resume={str(run)!r} has no checkpoint (checkpoints/rl_model_<steps>_steps.zip with its vecnormalize)"
        )
    for steps, p, vn in sorted(found, reverse=True):  # the newest intact one (a kill can cut the newest short)
        why = damaged(p, vn)
        if why is None:
            return p, vn, steps
        sys.stderr.write(f"exo-gym: warning: checkpoint {p.name} is damaged ({why}); trying the one before it\n")
    raise ParameterError(f"resume={str(run)!r}: every checkpoint is damaged; start a new run")


def damaged(zip_path: Path, vn_path: Path | None) -> str | None:
    """Why a checkpoint cannot be loaded (None if it can): its zip and its statistics pickle are read."""
    import pickle
    import zipfile

    try:
        with zipfile.ZipFile(zip_path) as z:
            bad = z.testzip()
            if bad is not None or "data" not in z.namelist():
                return f"zip entry {bad or 'data'} is missing or corrupt"
    except (zipfile.BadZipFile, OSError) as e:
        return str(e)
    if vn_path is not None:
        try:
            with open(vn_path, "rb") as f:
                pickle.load(f)
        except Exception as e:  # noqa: BLE001 - any failure to unpickle means the file is unusable
            return f"{vn_path.name}: {type(e).__name__}"
    return None


def resume_point(run: Path, algo_cls) -> tuple[Path, Path | None, int]:
    """The newest of the last checkpoint and the final/interrupted ``model.zip`` (with its statistics)."""
    zip_path, vn_path, steps = latest_checkpoint(run)
    final = run / "model.zip"
    if final.is_file():
        try:
            n = int(algo_cls.load(str(final), device="cpu").num_timesteps)
        except Exception:  # pragma: no cover - a broken final save: fall back to the checkpoint
            n = -1
        if n > steps:
            vn = run / "vecnormalize.pkl"
            return final, (vn if vn.is_file() else None), n
    return zip_path, vn_path, steps


def rollout_start(model, steps: int, n_envs: int) -> int:
    """The step count where the rollout holding ``steps`` began: what a checkpoint at ``steps`` resumes from.

    SB3 trains only at the end of a rollout (PPO: ``n_steps`` x ``n_envs`` steps; SAC/TD3: ``train_freq`` steps
    per env), so a checkpoint taken mid-rollout holds the weights of the rollout's start; resuming there
    collects the same rollouts as an uninterrupted run and ends at the same step count."""
    if hasattr(model, "n_steps") and not hasattr(model, "train_freq"):  # on-policy (PPO)
        per = int(model.n_steps) * n_envs
    else:
        tf = getattr(model, "train_freq", None)
        unit = getattr(getattr(tf, "unit", None), "value", None)
        if unit != "step":  # episodes: no fixed length, resume where the checkpoint is
            return steps
        per = int(tf.frequency) * n_envs
    return (steps // per) * per if per > 0 else steps


def load_evaluations(run: Path, upto: int) -> dict | None:
    """The EvalCallback history of ``run`` up to step ``upto`` (None without ``evaluations.npz``); a damaged
    file is a one-line error naming it (the training writes it atomically, so only a foreign hand or an older
    version's torn write leaves one)."""
    import zipfile

    import numpy as np

    path = run / "evaluations.npz"
    if not path.is_file():
        return None
    try:
        with np.load(path) as old:
            ts, res, lens = old["timesteps"], old["results"], old["ep_lengths"]
        if not (len(ts) == len(res) == len(lens)):
            raise ValueError("its arrays differ in length")
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as e:
        why = "empty" if path.stat().st_size == 0 else f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else 'unreadable'}"
        raise ParameterError(
            f"resume={str(run)!r}: evaluations.npz={str(path)!r} is damaged ({why}); move it away to resume "
            "without the evaluation history"
        ) from None
    keep = ts <= upto
    return {"timesteps": ts[keep], "results": res[keep], "ep_lengths": lens[keep]}


def run_finished(run: Path) -> bool:
    """Whether ``run`` trained its whole budget (its log's last step count reaches config.yaml's)."""
    try:
        want = int(yaml.safe_load((run / "config.yaml").read_text())["timesteps"])
        last = (run / "train_log.txt").read_text().strip().splitlines()[-1]
        return int(last.split()[0].split("=")[1]) >= want
    except (OSError, ValueError, KeyError, IndexError, TypeError, yaml.YAMLError):
        return False
