"""ONNX export of trained actors (checked with onnxruntime against SB3) and the Optuna tuner."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import yaml

import exo_gym  # noqa: F401
from exo_gym.controllers import make_controller
from exo_gym.errors import ParameterError
from exo_gym.experiments.train import train

pytest.importorskip("onnxruntime")


def _recorded_observations(run, env_id, n=1000, **env_kw):
    """Observations the agent meets on its own rollouts (as the policy sees them), then its SB3 actions."""
    from exo_gym.residual import ResidualWrapper

    ctrl = make_controller(str(run))
    env = gym.make(env_id, **{"observation": ctrl.observation, **env_kw})  # the observation it was trained on
    if ctrl.residual is not None:
        env = ResidualWrapper(env, ctrl.residual.base_name, ctrl.residual.scale)
    obs_list = []
    seed = 0
    while len(obs_list) < n:
        obs, _ = env.reset(seed=seed)
        seed += 1
        done = False
        while not done and len(obs_list) < n:
            obs_list.append(obs)
            o = ctrl.vecnorm.normalize_obs(obs[None])[0] if ctrl.vecnorm is not None else obs
            a, _ = ctrl.model.predict(o, deterministic=True)
            obs, _, term, trunc, _ = env.step(a)
            done = term or trunc
    obs = np.array(obs_list, dtype=np.float32)
    o = ctrl.vecnorm.normalize_obs(obs) if ctrl.vecnorm is not None else obs
    expected, _ = ctrl.model.predict(o, deterministic=True)
    return obs, expected


@pytest.mark.parametrize("algo, residual", [("ppo", "cmc"), ("td3", "none")])
def test_onnx_actor_matches_sb3(tmp_path, algo, residual):
    from exo_gym.export import export_onnx, onnx_actions

    cfg = tmp_path / "cfg.yaml"
    hp = {"policy": "MlpPolicy", "n_envs": 1, "normalize": True, "policy_kwargs": {"net_arch": [32, 32]}}
    if algo == "ppo":
        hp |= {"n_steps": 256, "batch_size": 64, "n_epochs": 2}
    else:
        hp |= {"learning_starts": 100, "buffer_size": 2000, "batch_size": 64}
    cfg.write_text(yaml.safe_dump({"default": hp}))
    run = tmp_path / algo
    train(
        algo=algo,
        env_id="exo_gym/Sinusoid-v0",
        timesteps=300,
        seed=2,
        out=run,
        config=cfg,
        eval_freq=300,
        checkpoint_freq=300,
        eval_episodes=1,
        progress=False,
        command="test",
        residual=residual,
    )
    # trained on the env's default observation, the device's view (over the deployable cmc): a deployable agent
    assert make_controller(str(run)).tier == "deployable"
    obs, expected = _recorded_observations(run, "exo_gym/Sinusoid-v0", recovery=0.4)
    out = export_onnx(run, tmp_path / "actor.onnx")
    got = onnx_actions(out, obs)
    assert got.shape == expected.shape == (1000, 3)
    np.testing.assert_allclose(got, expected, atol=1e-5)
    import onnx

    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert meta["algo"] == algo and meta["env"] == "exo_gym/Sinusoid-v0"
    assert (meta.get("residual_base") == "cmc") == (residual == "cmc")


def test_export_refuses_bad_paths(tmp_path):
    from exo_gym.export import export_onnx

    with pytest.raises(ParameterError, match="neither a known controller"):
        export_onnx(tmp_path / "nothing.zip", tmp_path / "a.onnx")


def test_tune_study_resumes_and_writes_a_usable_config(tmp_path):
    pytest.importorskip("optuna")
    import optuna

    from exo_gym.experiments.train import algo_class, check_hyperparams, load_hyperparams
    from exo_gym.experiments.tune import tune

    kw = dict(
        algo="ppo",
        env_id="exo_gym/SinusoidJoint-v0",
        timesteps=128,
        n_evaluations=1,
        eval_episodes=1,
        out=tmp_path,
        progress=False,
    )
    tune(trials=2, **kw)
    study = optuna.load_study(study_name="ppo_SinusoidJoint-v0", storage=f"sqlite:///{tmp_path / 'study.db'}")
    assert len(study.trials) == 2
    tune(trials=2, **kw)  # nothing left to do: resumed, no new trial
    tune(trials=3, **kw)  # one more
    study = optuna.load_study(study_name="ppo_SinusoidJoint-v0", storage=f"sqlite:///{tmp_path / 'study.db'}")
    assert len(study.trials) == 3
    hp = load_hyperparams("ppo", "exo_gym/SinusoidJoint-v0", tmp_path / "best.yaml")
    assert hp["learning_rate"] == study.best_trial.params["learning_rate"]
    hp.pop("env_kwargs", None)
    for k in ("n_envs", "n_timesteps", "normalize"):
        hp.pop(k, None)
    check_hyperparams(algo_class("ppo"), {k: v for k, v in hp.items()})
    with pytest.raises(ParameterError, match="backend='gpu'"):
        tune(trials=1, backend="gpu", **{k: v for k, v in kw.items()})
