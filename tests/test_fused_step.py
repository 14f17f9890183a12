"""The fused step (issue 13, goals 1 and 3): a device-control step as one compiled call that also runs MuJoCo's
``mj_fullM`` and ``mj_step`` (``kernels.fused_step``) gives bit for bit what the env's separate calls give,
runs where it should, and leaves the model as it found it."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from exo_gym import kernels
from exo_gym.env import ExoEnv
from exo_gym.errors import ParameterError

pytestmark = pytest.mark.skipif(not kernels.HAVE_NUMBA or kernels.native_functions() is None,
                                reason="the fused step needs Numba and MuJoCo's library")


def _separate(env: ExoEnv) -> ExoEnv:
    env._fused = None
    return env


class _Count:
    """Counts the env's calls of kernels.fused_step."""

    def __init__(self, monkeypatch):
        self.n = 0
        real = kernels.fused_step

        def counted(*args):
            self.n += 1
            return real(*args)

        monkeypatch.setattr(kernels, "fused_step", counted)


def _run(env: ExoEnv, steps: int, seed: int = 0, bang_bang: bool = False):
    """Observations, rewards, infos, qpos and ctrl over ``steps`` steps of random actions (bang-bang: +-1 switched
    every few steps), resetting at each episode's end; float32 and float64 actions alternate."""
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed + 7)
    out, rew, infos, state = [obs], [], [], []
    a = np.zeros(env.action_space.shape)
    for k in range(steps):
        if not bang_bang:
            a = rng.uniform(-1.2, 1.2, env.action_space.shape)
        elif k % 3 == 0:
            a = rng.choice([-1.0, 1.0], env.action_space.shape)
        o, r, _, trunc, info = env.step(a.astype(np.float32 if k % 2 else np.float64))
        out.append(o), rew.append(r), infos.append(info)
        state.append(np.concatenate([env.sim.data.qpos, env.sim.data.ctrl, env.sim.data.act, [env.sim.data.time]]))
        if trunc:
            out.append(env.reset()[0])
    return np.array(out), np.array(rew), infos, np.array(state)


@pytest.mark.parametrize("kw", [{}, {"timestep": 0.001}, {"recovery": 1.0, "sensor_noise_deg": 0.5, "sensor_noise_deg_s": 3.0},
                                {"recovery_range": (0.0, 1.0), "task": "step_hold", "task_kwargs": {"duration_s": 1.0}},
                                {"hand": "parametric", "recovery": 0.85}, {"device": "none", "task": "open_close"},
                                {"stiffness": (20000.0,) * 4, "recovery": 0.3}], ids=str)
def test_the_fused_step_gives_bit_for_bit_the_separate_calls_transitions(kw, monkeypatch):
    count = _Count(monkeypatch)
    fused = ExoEnv(**kw)
    assert fused._fused is not None
    a = _run(fused, 260)
    ran = count.n
    b = _run(_separate(ExoEnv(**kw)), 260)
    assert ran >= 200 and count.n == ran  # it ran (recovery 0 episodes take the separate calls), and only there
    for x, y in zip(a[:2] + (a[3],), b[:2] + (b[3],)):
        np.testing.assert_array_equal(x, y)  # observations, rewards, qpos/ctrl/act/time: bit for bit
    assert a[2] == b[2]  # every info, exactly


def test_blow_ups_end_the_episode_the_same_way_on_the_fused_step():
    """Bang-bang actions on a plant made to blow up (20,000 N/m springs at 2 ms, which the env refuses, forced
    here on the built model): the same unstable steps, restarts and states as the separate calls."""
    def plant():
        env = ExoEnv(recovery=1.0, hypertonia=16.0)
        env.sim.model.opt.timestep = 0.004  # past the stable step: MuJoCo resets the state, the env truncates
        env.n_substeps, env.control_dt = 5, 0.02
        return env
    a, b = _run(plant(), 150, bang_bang=True), _run(_separate(plant()), 150, bang_bang=True)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[3], b[3])
    assert [i["unstable"] for i in a[2]] == [i["unstable"] for i in b[2]]
    assert any(i["unstable"] for i in a[2])


@pytest.mark.parametrize("kw", [{"control": "joint"}, {"patient": "passive"}, {"device": "linkage", "task": "open"}], ids=str)
def test_the_fused_step_is_off_where_its_parts_are_not_compiled(kw):
    assert ExoEnv(**kw)._fused is None


@pytest.mark.parametrize("kw", [{"spasticity": 5.0}, {"recovery": 0.0}], ids=str)
def test_steps_the_patients_kernel_declines_take_the_separate_calls(kw, monkeypatch):
    count = _Count(monkeypatch)
    env = ExoEnv(**kw)
    assert env._fused is not None
    a = _run(env, 60)
    assert count.n == 0
    b = _run(_separate(ExoEnv(**kw)), 60)
    np.testing.assert_array_equal(a[3], b[3])


@pytest.mark.parametrize("env_id", ["exo_gym/Sinusoid-v0", "exo_gym/StepHold-v0"])
def test_cmc_with_its_reserves_gives_the_same_rollout_on_the_fused_step(env_id, monkeypatch):
    """CMC in device control sets reserve torques every step (``set_reserves``): they act during that step's
    physics on the fused step too, and are cleared after it, as on the separate calls."""
    import gymnasium as gym

    from exo_gym.controllers import make_controller
    from exo_gym.rollout import rollout

    count = _Count(monkeypatch)
    a = rollout(gym.make(env_id, recovery=0.3), make_controller("cmc"), seed=1)
    assert count.n == a.n and a.reserve is not None and np.abs(a.reserve).max() > 0.0
    env = gym.make(env_id, recovery=0.3)
    _separate(env.unwrapped)
    b = rollout(env, make_controller("cmc"), seed=1)
    assert count.n == a.n
    for name in ("q", "qd", "jrf", "tension", "excitation", "reward", "reserve"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_a_refused_action_leaves_no_reserve_applied(monkeypatch):
    env = ExoEnv(recovery=0.5)
    env.reset(seed=0)
    env.set_reserves(np.full(len(env.last_reserve), 0.02))
    with pytest.raises(ParameterError, match="action"):
        env.step(np.array([np.nan, 0.0, 0.0], dtype=np.float32))
    assert not env.sim.data.qfrc_applied.any()


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_non_finite_action_is_refused_by_name_with_nothing_written(bad, monkeypatch):
    count = _Count(monkeypatch)
    env = ExoEnv(recovery=0.5)
    env.reset(seed=0)
    before = (env.sim.data.ctrl.copy(), env.sim.data.qpos.copy(), env.sim.data.time)
    with pytest.raises(ParameterError, match="action"):
        env.step(np.array([0.1, bad, 0.2], dtype=np.float32))
    assert count.n == 1
    np.testing.assert_array_equal(env.sim.data.ctrl, before[0])
    np.testing.assert_array_equal(env.sim.data.qpos, before[1])
    assert env.sim.data.time == before[2] and env._steps == 0


def test_the_sensor_flag_comes_back_after_each_fused_step():
    env = ExoEnv(recovery=0.5)
    m = env.sim.model
    flags = int(m.opt.disableflags)
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(3, dtype=np.float32))
        assert int(m.opt.disableflags) == flags


def test_the_option_flags_address_points_at_disableflags_and_restores_them():
    import ctypes

    env = ExoEnv()
    m = env.sim.model
    m.opt.disableflags = 16
    at = kernels.option_flags_address(m)
    assert at is not None and int(m.opt.disableflags) == 16
    word = ctypes.c_int32.from_address(at)
    assert word.value == 16
    word.value = 16 | int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    assert int(m.opt.disableflags) == 16 | int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    m.opt.disableflags = 16


def test_the_fused_step_times_the_physics_and_the_patient():
    env = ExoEnv(recovery=0.5)
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.zeros(3, dtype=np.float32))
    assert 0.0 < env.patient_time_s < env.physics_time_s < 1.0
