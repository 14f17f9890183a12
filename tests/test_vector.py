"""The native vector env (issue 13, goal 7): Gymnasium's vector API, NEXT_STEP autoreset, and per plant the
same transitions as single envs with the same seeds."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import exo_gym  # noqa: F401
from exo_gym.errors import ParameterError
from exo_gym.vector import ExoVectorEnv


@pytest.mark.parametrize(
    "env_id,kw",
    [
        ("exo_gym/Sinusoid-v0", {"recovery_range": (0.1, 0.9)}),
        ("exo_gym/SinusoidJoint-v0", {"recovery": 0.5, "hand": "parametric"}),
    ],
)
def test_each_plant_steps_as_a_single_env_with_its_seed_across_autoresets(env_id, kw):
    n, steps = 3, 14  # 5-step episodes: two autoresets per plant
    kw = dict(kw, task_kwargs={"duration_s": 0.05})
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    assert isinstance(venv, ExoVectorEnv) and isinstance(venv, gym.vector.VectorEnv)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    singles = [gym.make(env_id, **kw) for _ in range(n)]
    rng = np.random.default_rng(0)
    obs, _ = venv.reset(seed=7)
    expect = [s.reset(seed=7 + i)[0] for i, s in enumerate(singles)]
    assert np.array_equal(obs, np.stack(expect))
    done = np.zeros(n, dtype=bool)
    resets = 0
    for _ in range(steps):
        a = rng.uniform(-1, 1, venv.action_space.shape).astype(np.float32)
        obs, rew, term, trunc, info = venv.step(a)
        for i, s in enumerate(singles):
            if done[i]:  # NEXT_STEP: this call reset the plant, ignoring its action
                o, _ = s.reset()
                r, te, tr = 0.0, False, False
                resets += 1
            else:
                o, r, te, tr, _ = s.step(a[i])
            assert np.array_equal(obs[i], o) and rew[i] == r and term[i] == te and trunc[i] == tr
        done = term | trunc
    assert resets == 2 * n
    assert set(info) >= {"reward_tracking", "_reward_tracking", "jrf_mean_n"}
    venv.close()


def test_vector_env_refuses_bad_input_by_name():
    with pytest.raises(ParameterError, match="num_envs=0"):
        ExoVectorEnv(num_envs=0)
    for bad in (0, -1, "2", 2.5, True):
        with pytest.raises(ParameterError, match="threads="):
            ExoVectorEnv(num_envs=2, threads=bad)
    venv = ExoVectorEnv(num_envs=2, recovery=0.5)
    venv.reset(seed=0)
    with pytest.raises(ParameterError, match=r"actions have shape \(3,\)"):
        venv.step(np.zeros(3))
    with pytest.raises(ParameterError, match="seed="):
        venv.reset(seed=[1, 2, 3])
    venv.close()


def test_sb3_threaded_vec_env_equals_dummy_vec_env():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    from exo_gym.vector import threaded_vec_env_cls

    kw = {"recovery_range": (0.1, 0.9), "task_kwargs": {"duration_s": 0.05}}
    a = make_vec_env("exo_gym/Sinusoid-v0", n_envs=3, seed=4, env_kwargs=kw, vec_env_cls=threaded_vec_env_cls())
    b = make_vec_env("exo_gym/Sinusoid-v0", n_envs=3, seed=4, env_kwargs=kw, vec_env_cls=DummyVecEnv)
    assert np.array_equal(a.reset(), b.reset())
    rng = np.random.default_rng(1)
    ends = 0
    for _ in range(12):
        act = rng.uniform(-1, 1, (3, 3)).astype(np.float32)
        oa, ra, da, ia = a.step(act)
        ob, rb, db, ib = b.step(act)
        assert np.array_equal(oa, ob) and np.array_equal(ra, rb) and np.array_equal(da, db)
        for x, y in zip(ia, ib):
            if "terminal_observation" in y:
                ends += 1
                assert np.array_equal(x["terminal_observation"], y["terminal_observation"])
    assert ends == 6
    a.close()
    b.close()


def test_a_bad_action_is_refused_before_any_plant_steps():
    venv = ExoVectorEnv(num_envs=2, recovery=0.5)
    venv.reset(seed=0)
    a = np.zeros((2, 3), dtype=np.float32)
    a[1, 0] = np.nan
    with pytest.raises(ParameterError, match="finite"):
        venv.step(a)
    assert [e._steps for e in venv.envs] == [0, 0]  # nobody moved
    with pytest.raises(ParameterError, match="max_episode_steps"):
        gym.make_vec("exo_gym/Sinusoid-v0", num_envs=2, vectorization_mode="vector_entry_point", max_episode_steps=10)
    venv.close()


def test_sb3_threaded_adapter_refuses_bad_threads():
    from exo_gym.vector import threaded_vec_env_cls

    with pytest.raises(ParameterError, match="threads='x'"):
        threaded_vec_env_cls()([lambda: gym.make("exo_gym/Sinusoid-v0")], threads="x")


def test_threads_change_nothing_but_speed_and_worker_errors_surface():
    """The plants' fused steps (or, where a plant has none, their physics between the Python phases) run in
    threads: one thread or two, the same transitions bit for bit (also at a 2 ms step); an exception in a
    worker's physics reaches the caller (a patched ``advance`` takes the separate calls)."""
    out = []
    for threads in (1, 2):
        venv = ExoVectorEnv(num_envs=4, threads=threads, timestep=0.002, recovery=0.5, task_kwargs={"duration_s": 0.2})
        obs, _ = venv.reset(seed=3)
        rng = np.random.default_rng(1)
        traj = [obs]
        for _ in range(25):  # past the 20-step episodes: autoresets included
            traj.append(venv.step(rng.uniform(-1, 1, venv.action_space.shape))[0])
        out.append(np.stack(traj))
        venv.close()
    assert np.array_equal(out[0], out[1])
    venv = ExoVectorEnv(num_envs=2, threads=2)
    venv.reset(seed=0)

    def boom(env, n):
        raise RuntimeError("physics failed")

    venv.envs[1].device.advance = boom
    with pytest.raises(RuntimeError, match="physics failed"):
        venv.step(np.zeros(venv.action_space.shape))
    venv.close()


def test_batched_infos_equal_gymnasiums():
    """The fast info batching builds what Gymnasium's ``_add_info`` builds, key by key (values, dtypes, masks)."""
    venv = ExoVectorEnv(num_envs=3, recovery=0.5, task_kwargs={"duration_s": 0.05})
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(7):  # through the autoreset (mixed key sets there)
        *_, info = venv.step(rng.uniform(-1, 1, venv.action_space.shape))
        item = lambda x: x.item() if isinstance(x, np.generic) else x  # noqa: E731 - the env's values are Python scalars
        per = [{k: item(v[i]) for k, v in info.items() if not k.startswith("_") and info["_" + k][i]} for i in range(3)]
        ref: dict = {}
        for i, inf in enumerate(per):
            ref = venv._add_info(ref, inf, i)
        assert ref.keys() == info.keys()
        for k in ref:
            assert ref[k].dtype == info[k].dtype, k
            assert all(np.array_equal(np.asarray(a), np.asarray(b)) for a, b in zip(ref[k], info[k])), k
    venv.close()
