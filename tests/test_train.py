"""Training from the CLI with SB3: round trip, resume, the policy controller, the shipped agent."""

from __future__ import annotations

import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import exo_gym  # noqa: F401
from exo_gym.controllers import make_controller
from exo_gym.errors import ParameterError
from exo_gym.experiments.evaluate import evaluate
from exo_gym.experiments.train import latest_checkpoint, train
from exo_gym.rollout import rollout

from conftest import run_cli


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("run")
    run = base / "ppo_tiny"
    cfg = base / "ppo_small.yaml"  # PPO's default block alone (the Sinusoid recipe collects 2 x 1024 steps per update)
    cfg.write_text(yaml.safe_dump({"default": {"policy": "MlpPolicy", "n_steps": 512, "batch_size": 256, "n_epochs": 10}}))
    train(
        algo="ppo",
        env_id="exo_gym/Sinusoid-v0",
        timesteps=1024,
        n_envs=2,
        seed=3,
        recovery_range=(0.1, 0.9),
        config=cfg,
        out=run,
        eval_freq=512,
        checkpoint_freq=512,
        eval_episodes=1,
        progress=False,
        command="test",
        muscle_paths="configs/muscle_paths/ketchum1978.yaml",
        hand="parametric",
        residual="none",
    )
    return run


def test_train_writes_the_zoo_layout(tiny_run):
    for name in (
        "model.zip",
        "best_model.zip",
        "vecnormalize.pkl",
        "best_vecnormalize.pkl",
        "evaluations.npz",
        "config.yaml",
        "command.txt",
    ):
        assert (tiny_run / name).is_file(), name
    assert (tiny_run / "tb").is_dir() and any((tiny_run / "monitor").iterdir())
    cfg = yaml.safe_load((tiny_run / "config.yaml").read_text())
    mp = Path(cfg["env_kwargs"]["muscle_paths"])  # --muscle-paths reaches the run, as an absolute path
    assert mp.is_absolute() and mp.samefile("configs/muscle_paths/ketchum1978.yaml")
    assert cfg["env_kwargs"]["recovery_range"] == [0.1, 0.9] and cfg["timesteps"] == 1024
    assert cfg["env_kwargs"]["hand"] == "parametric"  # the hand is recorded (the default could change)
    assert cfg["physics_timestep_s"] == 0.002  # and the physics step it trained at (the device's default)
    ev = np.load(tiny_run / "evaluations.npz")
    assert ev["timesteps"].tolist() == [0, 512, 1024]  # evaluated before learning, then every 512 steps
    _, _, steps = latest_checkpoint(tiny_run)
    assert steps == 1024


def test_round_trip_train_save_load_evaluate(tiny_run):
    import warnings

    ctrl = make_controller(str(tiny_run))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # trained at the step it runs at: no warning
        ro = rollout(gym.make("exo_gym/Sinusoid-v0", recovery=0.5, hand="parametric"), ctrl, seed=0)
    assert ro.n == 400 and np.all(np.isfinite(ro.q))
    with pytest.warns(UserWarning, match="trained at a 2 ms physics step; this env steps at 1 ms"):
        rollout(gym.make("exo_gym/Sinusoid-v0", recovery=0.5, hand="parametric", timestep=0.001), ctrl, seed=0)
    ro = rollout(gym.make("exo_gym/Sinusoid-v0", recovery=0.5), ctrl, seed=0)
    # deterministic: the same actions twice
    ro2 = rollout(gym.make("exo_gym/Sinusoid-v0", recovery=0.5), make_controller(str(tiny_run)), seed=0)
    assert np.array_equal(ro.excitation, ro2.excitation)
    res = evaluate(controllers=(str(tiny_run / "model.zip"), "pid"), recoveries=(0.5,), progress=False)
    assert {r["controller"] for r in res.metrics} == {tiny_run.name, "pid"}


def test_policy_normalises_with_the_saved_statistics(tiny_run):
    ctrl = make_controller(str(tiny_run))
    with open(tiny_run / "best_vecnormalize.pkl", "rb") as f:
        vn = pickle.load(f)
    obs = np.linspace(-1, 1, ctrl.model.observation_space.shape[0]).astype(np.float32)
    expected, _ = ctrl.model.predict(vn.normalize_obs(obs[None])[0], deterministic=True)
    assert np.allclose(ctrl.act(obs, None), expected)


def test_resume_continues_steps_and_reuses_normalisation(tiny_run, tmp_path):
    import shutil

    run = tmp_path / "resumed"
    shutil.copytree(tiny_run, run)
    with open(run / "vecnormalize.pkl", "rb") as f:
        before = pickle.load(f).obs_rms.count
    train(resume=run, timesteps=1024, progress=False, command="test resume")  # RL Zoo: 1024 more
    from stable_baselines3 import PPO

    m = PPO.load(str(run / "model.zip"), device="cpu")
    assert m.num_timesteps == 2048  # continued from the 1024-step checkpoint, not restarted
    with open(run / "vecnormalize.pkl", "rb") as f:
        after = pickle.load(f).obs_rms.count
    assert after > before  # statistics carried over and updated, not re-initialised
    assert after == pytest.approx(before + 1024, abs=4)
    assert (run / "command.txt").read_text().count("\n") == 2
    ev = np.load(run / "evaluations.npz")  # the evaluation history before the resume is kept
    assert ev["timesteps"].tolist()[:3] == [0, 512, 1024] and ev["timesteps"].max() == 2048


def test_checkpoint_zip_loads_with_its_own_statistics(tiny_run):
    ck = tiny_run / "checkpoints" / "rl_model_512_steps.zip"
    ctrl = make_controller(str(ck))
    with open(tiny_run / "checkpoints" / "rl_model_vecnormalize_512_steps.pkl", "rb") as f:
        vn = pickle.load(f)
    obs = np.linspace(-1, 1, ctrl.model.observation_space.shape[0]).astype(np.float32)
    expected, _ = ctrl.model.predict(vn.normalize_obs(obs[None])[0], deterministic=True)
    assert np.allclose(ctrl.act(obs, None), expected)


def test_policy_refuses_a_mismatched_env(tiny_run):
    ctrl = make_controller(str(tiny_run))
    env = gym.make("exo_gym/SinusoidJoint-v0").unwrapped
    with pytest.raises(ParameterError, match=r"outputs actions of shape \(3,\).*takes \(10,\)"):
        ctrl.reset(env)
    env2 = gym.make("exo_gym/Sinusoid-v0", preview_s=(0.05,)).unwrapped
    with pytest.raises(ParameterError, match=r"expects observations of shape \(18,\).*\(15,\)"):
        ctrl.reset(env2)


def test_bad_training_input_is_a_clear_cli_error(tmp_path):
    for argv, needle in (
        (["--algo", "a2c"], "algo='a2c'"),
        (["--recovery", "2"], "recovery=2.0"),
        (["--n-envs", "0"], "n_envs=0"),
        (["--resume", str(tmp_path)], "not a run directory"),
        (["--eval-freq", "-5"], "eval_freq=-5"),
    ):
        p = run_cli(["train", *argv, "--out", str(tmp_path / "x")])
        assert p.returncode == 2 and needle in p.stderr and "Traceback" not in p.stderr, (argv, p.stderr)


SHIPPED = sorted(c.parent for c in (Path(__file__).resolve().parents[1] / "agents").glob("*/config.yaml"))


@pytest.mark.parametrize("agent", SHIPPED, ids=[a.name for a in SHIPPED])
def test_shipped_agents_load_and_run(agent):
    cfg = yaml.safe_load((agent / "config.yaml").read_text())
    ctrl = make_controller(str(agent))
    env = gym.make(cfg["env"])
    ro = rollout(env, ctrl, seed=0, max_steps=150)
    assert ro.n == 150 and not ro.unstable and np.all(np.isfinite(ro.q))
    assert (ctrl.residual is not None) == bool(cfg.get("residual"))
    card = (agent / "README.md").read_text()
    assert cfg["env"] in card and "learning_curve.png" in card and (agent / "learning_curve.png").is_file()
    assert sum(f.stat().st_size for f in agent.glob("*.zip")) < 1_000_000


def _monitor_recoveries(run: Path) -> list[list[float]]:
    """Per env, the recovery level of each finished episode, in order (Monitor's info keyword)."""
    import csv

    out = []
    for f in sorted((run / "monitor").glob("*.monitor.csv")):
        rows = [r for r in csv.reader(f.read_text().splitlines()[1:]) if r and r[0] != "r"]
        out.append([round(float(r[-1]), 9) for r in rows])
    return out


def test_resume_continues_the_random_streams_instead_of_replaying_patients(tiny_run, tmp_path):
    """Issue 16 item 8: --resume re-seeded the envs, so the resumed episodes repeated the first recovery levels."""
    import shutil

    run = tmp_path / "resumed_rng"
    shutil.copytree(tiny_run, run)
    assert (run / "checkpoints" / "rl_model_rng_1024_steps.json").is_file() and (run / "rng.json").is_file()
    first = _monitor_recoveries(run)
    train(resume=run, timesteps=1024, progress=False, command="test resume rng")
    after = _monitor_recoveries(run)
    for env_first, env_all in zip(first, after):
        new = env_all[len(env_first) :]
        assert new, "the resumed run finished no episode"
        assert new[: len(env_first)] != env_first[: len(new)]  # not the same patients again


def test_rng_streams_round_trip():
    from exo_gym.experiments.train import make_vec, restore_rng, save_rng

    a = make_vec("exo_gym/Sinusoid-v0", 2, 5, {"recovery_range": (0.0, 1.0)}, None)
    a.reset()
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "rng.json"
        save_rng(a, p)
        expected = [g.uniform() for g in a.get_attr("np_random")]
        b = make_vec("exo_gym/Sinusoid-v0", 2, None, {"recovery_range": (0.0, 1.0)}, None)
        assert restore_rng(b, p)
        assert [g.uniform() for g in b.get_attr("np_random")] == expected
        p.write_text("not json")
        assert not restore_rng(b, p)


def test_n_seeds_trains_each_seed_and_plots_the_band(tmp_path):
    from exo_gym.experiments.card import learning_curves
    from exo_gym.experiments.train import train_seeds

    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(
        yaml.safe_dump(
            {
                "default": {
                    "policy": "MlpPolicy",
                    "n_envs": 1,
                    "n_steps": 128,
                    "batch_size": 64,
                    "n_epochs": 1,
                    "policy_kwargs": {"net_arch": [16]},
                }
            }
        )
    )
    folder, png = train_seeds(
        n_seeds=2,
        seed=4,
        algo="ppo",
        env_id="exo_gym/SinusoidJoint-v0",
        timesteps=256,
        out=tmp_path / "k",
        config=cfg,
        eval_freq=128,
        checkpoint_freq=128,
        eval_episodes=1,
        progress=False,
        command="t",
    )
    assert png.is_file() and png.stat().st_size > 5000
    seeds = [yaml.safe_load((folder / f"seed_{s}" / "config.yaml").read_text())["seed"] for s in (4, 5)]
    assert seeds == [4, 5]
    c = learning_curves([folder / "seed_4", folder / "seed_5"], tmp_path / "c.png")
    Y = c["per_seed"]
    assert not np.array_equal(Y[0], Y[1])  # different seeds, different runs
    # the band is Student's t (1 d.o.f., 12.706) times the standard error of the two runs
    np.testing.assert_allclose(c["ci95"], 12.7062047 * np.abs(Y[0] - Y[1]) / 2, rtol=1e-6)
    mtime = (folder / "seed_4" / "model.zip").stat().st_mtime
    train_seeds(
        n_seeds=2,
        seed=4,
        algo="ppo",
        env_id="exo_gym/SinusoidJoint-v0",
        timesteps=256,
        out=tmp_path / "k",
        config=cfg,
        eval_freq=128,
        checkpoint_freq=128,
        eval_episodes=1,
        progress=False,
        command="t",
    )
    assert (folder / "seed_4" / "model.zip").stat().st_mtime == mtime  # a finished seed is not trained again


@pytest.mark.parametrize("bad", ["fast", -0.002, 0.5])
def test_a_bad_physics_step_in_an_agents_config_is_one_clear_error(tiny_run, tmp_path, bad):
    import shutil

    run = tmp_path / "agent"
    shutil.copytree(tiny_run, run)
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    cfg["physics_timestep_s"] = bad
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    with pytest.raises(ParameterError, match=r"config.yaml has physics_timestep_s=.*valid range is"):
        make_controller(str(run))
