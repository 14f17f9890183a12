"""Issue 30 (Reliability III): the files a training run writes survive a kill, a resume keeps the uninterrupted
run's schedule, and bad train/export/tune inputs are one-line errors (exit 2)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import yaml

import exo_gym  # noqa: F401
from exo_gym.errors import ParameterError
from exo_gym.experiments import train as train_mod
from exo_gym.experiments.train import latest_checkpoint, train

from conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]


class _Killed(BaseException):
    """Stands for SIGKILL: not an Exception, so nothing in the trainer catches it."""


def _cfg(tmp_path: Path) -> Path:
    p = tmp_path / "ppo_tiny.yaml"  # rollouts of 64 steps x 2 envs = 128 steps
    p.write_text(yaml.safe_dump({"default": {"policy": "MlpPolicy", "n_steps": 64, "batch_size": 64, "n_epochs": 1}}))
    return p


def _train(run: Path, cfg: Path, ck: int = 128, **kw):
    return train(
        algo="ppo",
        env_id="exo_gym/Sinusoid-v0",
        timesteps=512,
        n_envs=2,
        seed=2,
        config=cfg,
        out=run,
        eval_freq=128,
        checkpoint_freq=ck,
        eval_episodes=1,
        progress=False,
        command="test",
        **kw,
    )


def _kill_at(monkeypatch, steps: int):
    """Make the run 'die' at ``steps``; afterwards remove what only a clean exit writes (a SIGKILL runs no
    finally block)."""
    make = train_mod._domain_eval_callback_cls

    def patched():
        cls = make()

        class Dying(cls):
            def _on_step(self):
                if self.num_timesteps >= steps:
                    raise _Killed
                return super()._on_step()

        return Dying

    monkeypatch.setattr(train_mod, "_domain_eval_callback_cls", patched)


def _as_if_sigkilled(run: Path):
    for name in ("model.zip", "vecnormalize.pkl", "rng.json", "train_log.txt"):
        (run / name).unlink(missing_ok=True)


def _steps(run: Path) -> int:
    from stable_baselines3 import PPO

    return int(PPO.load(str(run / "model.zip"), device="cpu").num_timesteps)


@pytest.fixture(scope="module")
def whole_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("whole")
    run = base / "run"
    _train(run, _cfg(base), ck=192)
    return run


def test_an_uninterrupted_run_evaluates_every_eval_freq(whole_run):
    assert _steps(whole_run) == 512
    assert np.load(whole_run / "evaluations.npz")["timesteps"].tolist() == [0, 128, 256, 384, 512]


def test_resume_from_a_mid_rollout_checkpoint_keeps_the_schedule(whole_run, tmp_path, monkeypatch):
    """Issue 30 item 2: a run killed after its checkpoint at 192 (mid-rollout) ended at 576, evaluating at 320 ..."""
    run = tmp_path / "run"
    _kill_at(monkeypatch, 224)
    with pytest.raises(_Killed):
        _train(run, _cfg(tmp_path), ck=192)
    monkeypatch.undo()
    _as_if_sigkilled(run)
    assert latest_checkpoint(run)[2] == 192
    train(resume=run, progress=False, command="resume")
    assert _steps(run) == _steps(whole_run) == 512
    ts = np.load(run / "evaluations.npz")["timesteps"].tolist()
    assert ts == np.load(whole_run / "evaluations.npz")["timesteps"].tolist()
    ck = sorted(p.name for p in (run / "checkpoints").glob("rl_model_*_steps.zip"))
    assert ck == sorted(p.name for p in (whole_run / "checkpoints").glob("rl_model_*_steps.zip"))


def test_resume_after_ctrl_c_mid_rollout_keeps_the_schedule(whole_run, tmp_path, monkeypatch):
    """Ctrl-C saves model.zip mid-rollout (at 288): the resume continues from that rollout's start (256)."""
    run = tmp_path / "run"
    make = train_mod._domain_eval_callback_cls

    def patched():
        class Interrupted(make()):
            def _on_step(self):
                if self.num_timesteps >= 288:
                    raise KeyboardInterrupt
                return super()._on_step()

        return Interrupted

    monkeypatch.setattr(train_mod, "_domain_eval_callback_cls", patched)
    with pytest.raises(KeyboardInterrupt):
        _train(run, _cfg(tmp_path), ck=192)
    monkeypatch.undo()
    assert _steps(run) == 288
    train(resume=run, progress=False, command="resume")
    assert _steps(run) == 512
    assert np.load(run / "evaluations.npz")["timesteps"].tolist() == [0, 128, 256, 384, 512]


def test_the_evaluation_due_at_the_checkpoint_runs_after_resume(tmp_path, monkeypatch):
    """Issue 30 item 2: killed after the checkpoint at 256 but before its evaluation was logged."""
    run = tmp_path / "run"
    _kill_at(monkeypatch, 300)
    with pytest.raises(_Killed):
        _train(run, _cfg(tmp_path))
    monkeypatch.undo()
    _as_if_sigkilled(run)
    assert latest_checkpoint(run)[2] == 256
    ev = dict(np.load(run / "evaluations.npz"))
    assert ev["timesteps"].tolist() == [0, 128, 256]
    np.savez(run / "evaluations.npz", **{k: v[:2] for k, v in ev.items()})  # the evaluation at 256 never logged
    train(resume=run, progress=False, command="resume")
    assert _steps(run) == 512
    assert np.load(run / "evaluations.npz")["timesteps"].tolist() == [0, 128, 256, 384, 512]


def test_atomic_path_leaves_the_old_file_on_a_failed_write(tmp_path):
    from exo_gym.fileio import atomic_path

    p = tmp_path / "model.zip"
    p.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_path(p) as tmp:
        tmp.write_bytes(b"par")
        raise RuntimeError("killed mid-write")
    assert p.read_bytes() == b"old" and os.listdir(tmp_path) == ["model.zip"]


def test_a_torn_write_never_reaches_the_run_files(whole_run, tmp_path, monkeypatch):
    """Issue 30 item 1: SB3 wrote evaluations.npz (and the model zips) in place; a kill mid-write left 0 bytes."""
    import shutil

    from stable_baselines3.common.base_class import BaseAlgorithm

    run = tmp_path / "run"
    shutil.copytree(whole_run, run)
    evals = (run / "evaluations.npz").read_bytes()

    def torn(path, *a, **k):  # the first bytes, then the process dies
        Path(str(path) + ("" if str(path).endswith(".npz") else ".npz")).write_bytes(b"PK\x03")
        raise _Killed

    monkeypatch.setattr(np, "savez", torn)
    with pytest.raises(_Killed):
        train(resume=run, timesteps=128, progress=False, command="resume")  # dies writing the evaluation at 640
    monkeypatch.undo()
    assert (run / "evaluations.npz").read_bytes() == evals  # the old log, whole
    assert not [p.name for p in run.rglob(".*")]  # and no temporary file left behind

    def torn_save(self, path, *a, **k):
        Path(path).write_bytes(b"PK\x03")
        raise _Killed

    monkeypatch.setattr(BaseAlgorithm, "save", torn_save)
    with pytest.raises(_Killed):
        _train(tmp_path / "new", _cfg(tmp_path))  # dies writing best_model.zip after its first evaluation
    monkeypatch.undo()
    assert not list((tmp_path / "new").rglob("*.zip"))  # no half-written zip under a model's name
    from exo_gym.experiments.train_runs import damaged

    for z in run.rglob("*.zip"):
        assert damaged(z, None) is None, z


def test_resume_with_an_empty_evaluations_file_is_a_one_line_error(whole_run, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(whole_run, run)
    (run / "evaluations.npz").write_bytes(b"")
    (run / "model.zip").unlink()
    config_before = (run / "config.yaml").read_text()
    with pytest.raises(ParameterError, match=r"evaluations\.npz.*(empty|damaged)"):
        train(resume=run, progress=False)
    assert (run / "config.yaml").read_text() == config_before  # refused before anything is written
    r = run_cli(["train", "--resume", str(run), "--no-progress"])
    assert r.returncode == 2 and "evaluations.npz" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


# item 3 and 4: tracebacks and unclear errors become one line naming the parameter (exit 2)


def _one_line_error(r, *needles):
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    for n in needles:
        assert n in r.stderr, (n, r.stderr)


@pytest.mark.parametrize(
    "text, needles",
    [
        ("default:\n  - 1\n  - 2\n", ("'default' block", "list")),
        ("default: {}\nexo_gym/Sinusoid-v0: [1]\n", ("'exo_gym/Sinusoid-v0' block", "list")),
        ("default:\n  env_kwargs: [1, 2]\n", ("env_kwargs=[1, 2]", "list")),
        ("default:\n  policy_kwargs:\n    net_arch: wide\n", ("net_arch='wide'", "positive integers")),
        ("default:\n  policy_kwargs:\n    net_arch: [64, 0]\n", ("net_arch=[64, 0]",)),
        ("default:\n  policy_kwargs:\n    net_arch: {pi: [64], qf: [64]}\n", ("net_arch=", "'qf'")),
    ],
)
def test_bad_train_configs_are_one_line_errors(tmp_path, text, needles):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text)
    out = tmp_path / "o"
    r = run_cli(["train", "--config", cfg, "--timesteps", "64", "--out", out, "--no-progress"])
    _one_line_error(r, *needles)
    assert not out.exists()  # refused before anything is written


def test_net_arch_forms_sb3_takes_are_accepted():
    from stable_baselines3 import PPO, SAC

    from exo_gym.experiments.train_config import check_hyperparams

    check_hyperparams(PPO, {"policy_kwargs": {"net_arch": [64, 64]}})
    check_hyperparams(PPO, {"policy_kwargs": {"net_arch": {"pi": [32], "vf": [64, 64]}}})
    check_hyperparams(SAC, {"policy_kwargs": {"net_arch": {"pi": [32], "qf": [64]}}})


AGENT = ROOT / "agents" / "ppo_residual_linkage_close"


def test_export_into_a_missing_or_unwritable_place_is_a_one_line_error(tmp_path):
    pytest.importorskip("onnx")
    (tmp_path / "afile").write_text("x")
    (tmp_path / "taken.onnx").mkdir()  # a folder where the file should go: the final move fails (OSError)
    for onnx, needle in (
        (tmp_path / "missing" / "a.onnx", "does not exist"),
        (tmp_path / "afile" / "a.onnx", "is not a folder"),
        (tmp_path / "taken.onnx", "cannot be written"),
    ):
        r = run_cli(["export", AGENT, "--onnx", onnx])
        _one_line_error(r, f"onnx={str(onnx)!r}", needle)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "taken.onnx"]  # no temporary file left


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a 0o500 folder; the file-as-folder cases cover root")
def test_export_and_tune_into_a_read_only_folder_are_one_line_errors(tmp_path):
    pytest.importorskip("onnx")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        _one_line_error(run_cli(["export", AGENT, "--onnx", ro / "a.onnx"]), "onnx=", "cannot be written")
        _one_line_error(run_cli(["tune", "--out", ro / "t", "--trials", "1", "--timesteps", "100"]), "out=", "cannot be written")
        _one_line_error(run_cli(["tune", "--out", ro, "--trials", "1", "--timesteps", "100"]), "out=", "cannot be written")
    finally:
        ro.chmod(0o700)


def test_tune_out_where_a_file_stands_is_a_one_line_error(tmp_path):
    pytest.importorskip("optuna")
    f = tmp_path / "afile"
    f.write_text("x")
    for out in (f, f / "study"):
        r = run_cli(["tune", "--out", out, "--trials", "1", "--timesteps", "100", "--no-progress"])
        _one_line_error(r, f"out={str(out)!r}", "cannot be written")
