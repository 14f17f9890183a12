"""Residual policies (exo_gym.residual): composition, training, evaluation; RL Zoo resume semantics."""

from __future__ import annotations

import shutil

import gymnasium as gym
import numpy as np
import pytest
import yaml

import exo_gym  # noqa: F401
from exo_gym.controllers import make_controller
from exo_gym.errors import ParameterError
from exo_gym.experiments.train import train
from exo_gym.residual import Residual, ResidualWrapper, check_residual
from exo_gym.rollout import rollout

from conftest import run_cli


@pytest.mark.parametrize(
    "base, env_id", [("cmc", "exo_gym/Sinusoid-v0"), ("pid", "exo_gym/StepHold-v0"), ("pid", "exo_gym/LinkageOpen-v0")]
)
def test_zero_correction_is_the_base_controller(base, env_id):
    """A residual policy that outputs 0 drives the plant exactly as its base controller does."""
    kw = {} if "Linkage" in env_id else {"recovery": 0.3}
    ref = rollout(gym.make(env_id, **kw), make_controller(base, gym.make(env_id).unwrapped), seed=0, max_steps=80)
    env = ResidualWrapper(gym.make(env_id, **kw), base=base, scale=0.5)
    obs, _ = env.reset(seed=0)
    n_act = env.action_space.shape[0]
    assert obs.shape == (env.env.observation_space.shape[0] + n_act,)
    q = []
    for _ in range(80):
        obs, _, _, trunc, info = env.step(np.zeros(n_act, dtype=np.float32))
        q.append(env.unwrapped.sim.joint_angles())
        np.testing.assert_array_equal(info["applied_action"], info["base_action"])
    np.testing.assert_array_equal(np.array(q), ref.q)


def test_combination_is_bounded_and_scaled():
    r = Residual("pid", 0.25)
    a = r.combine(np.array([0.0, 0.9, -0.95], dtype=np.float32), np.array([1.0, 1.0, -5.0], dtype=np.float32))
    np.testing.assert_allclose(a, [0.25, 1.0, -1.0])


@pytest.mark.parametrize(
    "spec, words",
    [
        ({"base": "lqr"}, "base='lqr'"),
        ({"base": "cmc", "scale": 0}, "scale"),
        ({"base": "cmc", "scale": 3}, "scale"),
        ({"scale": 1}, "base"),
        ({"base": "cmc", "gain": 1}, "gain"),
        ("cmc", "mapping"),
    ],
)
def test_bad_residual_specs(spec, words):
    with pytest.raises(ParameterError, match=words):
        check_residual(spec)


@pytest.fixture(scope="module")
def residual_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("res") / "ppo_res"
    train(
        algo="ppo",
        env_id="exo_gym/Sinusoid-v0",
        timesteps=512,
        n_envs=2,
        seed=1,
        out=run,
        eval_freq=512,
        checkpoint_freq=512,
        eval_episodes=1,
        progress=False,
        command="test",
        residual="cmc",
        env_kwargs={"task_ranges": {"freq_hz": [0.4, 0.6]}},
    )
    return run


def test_residual_run_records_its_base_and_evaluates_as_trained(residual_run):
    cfg = yaml.safe_load((residual_run / "config.yaml").read_text())
    assert cfg["residual"] == {"base": "cmc", "scale": 0.25}
    assert cfg["env_kwargs"]["task_ranges"] == {"freq_hz": [0.4, 0.6]}  # --env-kwargs on top of the config's
    ctrl = make_controller(str(residual_run))
    assert ctrl.residual is not None and ctrl.residual.base_name == "cmc"
    ro = rollout(gym.make("exo_gym/Sinusoid-v0", recovery=0.5), ctrl, seed=0, max_steps=60)
    # the same episode through the training wrapper with the model's own predictions: the same plant trajectory
    assert cfg["env_kwargs"]["observation"] == "state" and ctrl.tier == "analysis"  # the recipe's full-state observation
    env = ResidualWrapper(gym.make("exo_gym/Sinusoid-v0", recovery=0.5, observation="state"), base="cmc", scale=0.25)
    obs, _ = env.reset(seed=0)
    q = []
    for _ in range(60):
        o = ctrl.vecnorm.normalize_obs(obs[None])[0]
        a, _ = ctrl.model.predict(o, deterministic=True)
        obs, *_ = env.step(a)
        q.append(env.unwrapped.sim.joint_angles())
    np.testing.assert_allclose(np.array(q), ro.q, atol=1e-12)
    # early in training the correction is small: close to CMC itself
    cmc = rollout(gym.make("exo_gym/Sinusoid-v0", recovery=0.5), make_controller("cmc"), seed=0, max_steps=60)
    assert np.max(np.abs(ro.q - cmc.q)) < np.radians(3.0)


def test_residual_agent_refuses_a_mismatched_env(residual_run):
    ctrl = make_controller(str(residual_run))
    with pytest.raises(ParameterError, match=r"expects observations of shape \(31,\)"):
        ctrl.reset(gym.make("exo_gym/Sinusoid-v0", preview_s=(0.05,)).unwrapped)


def test_resume_semantics(residual_run, tmp_path):
    run = tmp_path / "r"
    shutil.copytree(residual_run, run)
    with pytest.raises(ParameterError, match="algo='sac' contradicts"):
        train(resume=run, algo="sac", progress=False)
    with pytest.raises(ParameterError, match="env='exo_gym/OpenClose-v0' contradicts"):
        train(resume=run, env_id="exo_gym/OpenClose-v0", progress=False)
    with pytest.raises(ParameterError, match="residual='pid' contradicts"):
        train(resume=run, residual="pid", progress=False)
    with pytest.raises(ParameterError, match="env_kwargs cannot change on resume"):
        train(resume=run, env_kwargs={"init_noise_deg": 1.0}, progress=False)
    with pytest.raises(ParameterError, match="has finished its 512 steps.*--timesteps K"):
        train(resume=run, progress=False)
    from exo_gym.experiments.train import latest_checkpoint

    _, _, at = latest_checkpoint(run)
    train(resume=run, algo="ppo", timesteps=256, progress=False, command="more")  # RL Zoo: 256 more steps
    from stable_baselines3 import PPO

    assert PPO.load(str(run / "model.zip"), device="cpu").num_timesteps >= at + 256
    assert yaml.safe_load((run / "config.yaml").read_text())["timesteps"] == at + 256


def test_card_packages_the_best_run_and_checks_the_goal(residual_run, tmp_path):
    from exo_gym.experiments.card import goal_check, make_card

    text = make_card(tmp_path / "agent", [residual_run], episodes=2, recoveries=(0.5,))
    agent = tmp_path / "agent"
    for f in ("best_model.zip", "best_vecnormalize.pkl", "config.yaml", "evaluations.npz", "learning_curve.png", "README.md"):
        assert (agent / f).is_file(), f
    assert "PPO residual over CMC" in text and "recovery 0.50" in text and "±" in text
    ctrl = make_controller(str(agent))  # the packaged agent runs with its base
    assert ctrl.residual is not None
    rows = [
        {"controller": c, "recovery": 0.5, "joint": j, "rmse_deg": v, "jrf_rms_n": f}
        for c, v, f in (("agent", 1.0, 20.0), ("pid", 2.0, 19.0), ("cmc", 0.9, 10.0))
        for j in ("mcp", "pip", "dip")
    ]
    (line,) = goal_check(rows, "agent", True)
    assert "short: RMSE +0.10 deg" in line and "JRF" not in line.split("short:")[1]
    rows = [dict(r, rmse_deg=0.5) if r["controller"] == "agent" else r for r in rows]
    assert goal_check(rows, "agent", True)[0].endswith("meets the goal")
    rows = [dict(r, jrf_rms_n=25.0) if r["controller"] == "agent" else r for r in rows]
    assert "JRF 1.32x PID's > 1.1x" in goal_check(rows, "agent", True)[0]


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["train", "--residual", "lqr", "--timesteps", "64"], "residual base='lqr'"),
        (["train", "--n-seeds", "0", "--timesteps", "64"], "n_seeds=0"),
        (["train", "--env-kwargs", "init_noise_deg=-3", "--timesteps", "64"], "init_noise_deg=-3"),
        (["export", "agents/ppo_residual_sinusoid", "--onnx", "actor.txt"], "must end in .onnx"),
        (["export", "nowhere.zip", "--onnx", "a.onnx"], "neither a known controller"),
        (["tune", "--trials", "0"], "trials=0"),
        (["tune", "--backend", "gpu"], "backend='gpu'"),
        (["tune", "--algo", "a2c"], "algo='a2c'"),
    ],
)
def test_new_cli_inputs_refuse_garbage_in_one_line(argv, needle, tmp_path):
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    extra = ["--out", str(tmp_path / "o")] if argv[0] in ("train", "tune") else []
    p = run_cli([*argv, *extra], cwd=root)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2 and len(lines) == 1 and needle in lines[0] and "Traceback" not in p.stderr, (argv, p.stderr)
