"""The compiled step (issue 13, goal 3): the action, the patient's excitations and the observation with its
reward terms, each in one compiled call on views of MuJoCo's buffers, give exactly what the Python path gives."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from exo_gym import kernels
from exo_gym.env import ExoEnv, observe_reward
from exo_gym.errors import ParameterError

pytestmark = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="Numba is not installed (the Python path runs)")


def _python_path(env: ExoEnv) -> ExoEnv:
    env._compiled = env._compiled_apply = None
    env._drives = False
    return env


def _episode(env: ExoEnv, steps: int, seed: int = 0):
    """Observations, rewards, infos and ctrl of ``steps`` steps of random actions, a third of them outside
    [-1, 1] (clipped), in float32 and float64."""
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed + 1)
    out, rew, infos, ctrl = [obs], [], [], []
    for k in range(steps):
        a = rng.uniform(-1.5, 1.5, env.action_space.shape).astype(np.float32 if k % 2 else np.float64)
        o, r, _, trunc, info = env.step(a)
        out.append(o), rew.append(r), infos.append(info), ctrl.append(env.sim.data.ctrl.copy())
        if trunc:
            break
    return np.array(out), np.array(rew), infos, np.array(ctrl)


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"device": "none"},
        {"control": "joint"},
        {"control": "joint", "spasticity": 10.0, "recovery": 0.7},
        {"hand": "parametric", "recovery": 0.85},
        {"task": "step_hold", "recovery": 0.0},
        {"spasticity": 20.0, "recovery": 1.0},
        {"sensor_noise_deg": 1.0, "sensor_noise_deg_s": 5.0, "observation": "state"},
        {"observation": "state"},
        {"patient": "passive"},
    ],
    ids=str,
)
def test_the_compiled_step_gives_exactly_the_python_paths_transitions(kw):
    fast = ExoEnv(**kw)
    assert fast._compiled is not None
    assert fast._compiled_apply is not None
    a, b = _episode(fast, 150), _episode(_python_path(ExoEnv(**kw)), 150)
    assert len(a[1]) == 150
    np.testing.assert_array_equal(a[0], b[0])  # observations, bit for bit
    np.testing.assert_array_equal(a[3], b[3])  # every actuator's ctrl
    np.testing.assert_allclose(a[1], b[1], rtol=1e-13, atol=0)  # rewards (the effort summed in another order)
    for x, y in zip(a[2], b[2]):
        assert x.keys() == y.keys()
        for key in x:
            assert x[key] == pytest.approx(y[key], rel=1e-13, abs=0), key


def test_devices_with_their_own_observe_or_apply_take_the_python_path():
    link = ExoEnv(device="linkage", task="open")
    assert link._compiled is None and link._compiled_apply is None
    # a device of one's own with the base observe and apply (tests/glove_device.py) is compiled, and equal
    kw = {"device": "tests/glove_device.py:DorsalSpringGlove", "hand": "parametric"}
    glove = ExoEnv(**kw)
    assert glove._compiled is not None and glove._compiled_apply is not None
    a, b = _episode(glove, 60), _episode(_python_path(ExoEnv(**kw)), 60)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[3], b[3])


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_action_is_refused_with_nothing_written(bad):
    env = ExoEnv()
    env.reset(seed=0)
    env.step(np.zeros(3, dtype=np.float32))
    before, t = env.sim.data.ctrl.copy(), env.sim.data.time
    with pytest.raises(ParameterError, match="non-finite values; valid range is"):
        env.step(np.array([0.2, bad, 0.1], dtype=np.float32))
    np.testing.assert_array_equal(env.sim.data.ctrl, before)
    assert env.sim.data.time == t


def test_a_step_after_the_episode_ended_is_refused_on_the_compiled_path_too():
    env = ExoEnv(task_kwargs={"duration_s": 0.02})
    env.reset(seed=0)
    for _ in range(2):
        env.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(ParameterError, match="after the episode ended"):
        env.step(np.zeros(3, dtype=np.float32))


def test_an_arena_is_a_live_view_of_mujocos_arrays():
    env = ExoEnv()
    d = env.sim.data
    names = ("qpos", "qvel", "ctrl", "sensordata", "actuator_force", "ten_J")
    D, off = kernels.arena(d, names)
    mujoco.mj_step(env.sim.model, d, nstep=3)
    for n in names:
        a = getattr(d, n).ravel()
        np.testing.assert_array_equal(D[off[n] : off[n] + a.size], a)
    D[off["ctrl"] + 1] = 0.25  # writes land in MuJoCo's array
    assert d.ctrl[1] == 0.25
    Mo, om = kernels.arena(env.sim.model, ("actuator_gainprm", "actuator_lengthrange"))
    np.testing.assert_array_equal(
        Mo[om["actuator_lengthrange"] : om["actuator_lengthrange"] + 2 * env.sim.model.nu].reshape(-1, 2),
        env.sim.model.actuator_lengthrange,
    )


def test_the_observation_kernel_flags_a_nan_velocity_as_unstable():
    env = ExoEnv()
    env.reset(seed=0)
    D, I, F, S = env._compiled
    env.sim.data.qvel[2] = np.nan
    observe_reward(D, env._ref_arr, 0, I, F, 0.5, S)
    assert S[5] == np.inf


@pytest.mark.parametrize(
    "env_id, kw, controller",
    [
        ("exo_gym/Sinusoid-v0", {}, "cmc"),
        ("exo_gym/SinusoidJoint-v0", {"spasticity": 5.0}, "cmc_oracle"),
        ("exo_gym/StepHold-v0", {"device": "none"}, "none"),
    ],
    ids=str,
)
def test_a_rollout_recorded_in_one_compiled_call_per_step_equals_the_python_accessors(env_id, kw, controller, monkeypatch):
    import gymnasium as gym

    import exo_gym.rollout as R
    from exo_gym.controllers import make_controller

    env = gym.make(env_id, recovery=0.5, **kw)
    assert R._compiled_recorder(env.unwrapped) is not None
    fast = R.rollout(env, make_controller(controller), seed=0)
    monkeypatch.setattr(R, "_compiled_recorder", lambda base: None)
    slow = R.rollout(env, make_controller(controller), seed=0)
    assert fast.n == slow.n == env.unwrapped._n_steps
    for f in ("t", "q", "qd", "q_ref", "q_exo", "tension", "excitation", "reward", "reserve", "activation"):
        np.testing.assert_array_equal(getattr(fast, f), getattr(slow, f), err_msg=f)
    # the joint reaction forces' rotation sums its three products in another order than numpy's einsum
    np.testing.assert_allclose(fast.jrf, slow.jrf, rtol=0, atol=1e-12)
    assert np.abs(fast.jrf).max() > 1.0  # and they are there


def test_the_linkage_records_through_its_own_accessors():
    import gymnasium as gym

    import exo_gym.rollout as R

    assert R._compiled_recorder(gym.make("exo_gym/LinkageOpen-v0").unwrapped) is None


def test_a_non_finite_action_in_joint_control_is_refused_with_nothing_written():
    env = ExoEnv(control="joint", spasticity=5.0)
    env.reset(seed=0)
    a = np.zeros(env.action_space.shape, dtype=np.float64)
    env.step(a)
    before = env.sim.data.ctrl.copy()
    a[4] = np.inf
    with pytest.raises(ParameterError, match="non-finite values; valid range is"):
        env.step(a)
    np.testing.assert_array_equal(env.sim.data.ctrl, before)


@pytest.mark.parametrize("dtype", ["<f2", ">f8", ">f4", np.longdouble, np.int64])
def test_actions_of_other_dtypes_step_as_on_the_python_path(dtype):
    fast, slow = ExoEnv(), _python_path(ExoEnv())
    for env in (fast, slow):
        env.reset(seed=0)
    for k in range(5):
        a = (np.array([0.5, -0.25, 1.0]) * (k % 2)).astype(dtype)
        np.testing.assert_array_equal(fast.step(a)[0], slow.step(a)[0])


def test_a_patched_or_overridden_excitation_is_what_the_env_uses(monkeypatch):
    import exo_gym.env as E
    from exo_gym.patient import VoluntaryPatient

    env = ExoEnv(recovery=1.0)
    env.reset(seed=0)
    calls = []
    orig = env.patient.excitation
    env.patient.excitation = lambda ref, k=None: calls.append(k) or orig(ref, k)  # patched on the instance
    env.step(np.zeros(3, dtype=np.float32))
    assert calls == [0]

    class Mine(VoluntaryPatient):  # a subclass with its own excitation
        def excitation(self, ref, k=None):
            return np.full(self._nm, 0.125)

    monkeypatch.setitem(E.PATIENTS, "voluntary", Mine)
    env = ExoEnv(recovery=1.0)
    env.reset(seed=0)
    env.step(np.zeros(3, dtype=np.float32))
    assert not env.patient.drive(0)  # drive declines: the subclass's excitation decides
    np.testing.assert_array_equal(env.sim.data.ctrl[env.sim.idx.act_muscle], 0.125)


def test_the_switch_turns_every_compiled_step_off(monkeypatch):
    import gymnasium as gym

    import exo_gym.rollout as R
    from exo_gym.controllers import make_controller

    monkeypatch.setenv(kernels.SWITCH, "1")
    env = ExoEnv()
    assert env._compiled is None and env._compiled_apply is None and not env.patient.compiled
    assert R._compiled_recorder(env) is None
    c = make_controller("cmc_oracle")
    c.reset(gym.make("exo_gym/Sinusoid-v0").unwrapped)
    assert c._fast is None and not c.compiled


@pytest.mark.parametrize("env_id, controller", [("exo_gym/Sinusoid-v0", "pid"), ("exo_gym/LinkageOpen-v0", "none")])
def test_the_rerun_capture_in_one_compiled_call_equals_the_numpy_copies(env_id, controller):
    import gymnasium as gym

    from exo_gym.controllers import make_controller
    from exo_gym.rollout import rollout
    from exo_gym.viz.rerun_log import Capture

    env = gym.make(env_id)
    fast, slow = Capture.for_sim(env.unwrapped.sim), Capture.for_sim(env.unwrapped.sim)
    slow._kernel_inputs = lambda d: None
    for cap in (fast, slow):
        rollout(env, make_controller(controller), seed=0, on_step=cap)
    assert fast._kernel is not None and slow._kernel is None and fast.n == slow.n == env.unwrapped._n_steps
    for j in range(5):  # positions, quaternions, path points (float32), each tendon's start and count
        np.testing.assert_array_equal(fast._part(j), slow._part(j))
    assert np.abs(fast.pos).max() > 0.01 and fast._part(4).sum() > 0


@pytest.mark.parametrize(
    "spec, why",
    [
        (([0, 1, 2, 3, 4, 10**6], [(7, -0.1), (8, -0.1), (9, -0.1)]), "indices in"),
        (([0, 1, 2, 3, 4, 5], [(7, -0.1), (8, float("nan")), (9, -0.1)]), "finite scale"),
        (([0, 1, 2], [(7, -0.1), (8, -0.1), (9, -0.1)]), "expected 6 indices"),
        (([0, 1, 2, 3, 4, 5], [(7, -0.1), (99, -0.1), (9, -0.1)]), "actuator in"),
        ("garbage", "expected \\(state indices"),
    ],
    ids=str,
)
def test_a_devices_bad_observe_spec_is_one_clear_error(spec, why, monkeypatch):
    from exo_gym.devices.serial import SerialDevice

    monkeypatch.setattr(SerialDevice, "observe_spec", lambda self, env: spec)
    with pytest.raises(ParameterError, match=f"SerialDevice.observe_spec returned .*{why}"):
        ExoEnv()
