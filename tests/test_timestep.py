"""The physics step (issue 13, goal 4): 2 ms is the largest step accepted, and it holds under bang-bang
exploration on every task, impairment extreme and spring set within the bounds the devices declare
(``Device.max_timestep_s``); beyond them the env refuses it by name. What the 2 ms step moves (the README's
Benchmark section): the demo table's figures by a few per cent."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from test_robustness import bang_bang

import exo_gym  # noqa: F401
from exo_gym.controllers import make_controller
from exo_gym.devices.serial import MAX_SPRING_2MS_N_M
from exo_gym.errors import ParameterError
from exo_gym.metrics import rmse_deg
from exo_gym.model.params import MAX_TIMESTEP_S, ExoParams
from exo_gym.rollout import rollout


def test_two_ms_is_accepted_and_steps_five_substeps():
    env = gym.make("exo_gym/Sinusoid-v0", timestep=0.002).unwrapped
    assert MAX_TIMESTEP_S == 0.002 and env.n_substeps == 5 and env.sim.model.opt.timestep == 0.002
    env.reset(seed=0)
    env.step(np.zeros(3, dtype=np.float32))
    assert env.sim.data.time == pytest.approx(0.01)


@pytest.mark.parametrize(
    "kw, limit",
    [
        ({"device": "linkage", "task": "open"}, 0.001),
        ({"stiffness": [2 * MAX_SPRING_2MS_N_M] * 4}, 0.001),
        ({"stiffness": [MAX_SPRING_2MS_N_M] * 4}, 0.002),
        ({"device": "none"}, 0.002),
    ],
)
def test_the_device_bounds_the_step(kw, limit):
    from exo_gym.env import ExoEnv

    if limit < 0.002:
        with pytest.raises(ParameterError, match=f"timestep=0.002 is too large.*valid range is \\[0.0001, {limit:g}\\]"):
            ExoEnv(timestep=0.002, **kw)
    else:
        ExoEnv(timestep=0.002, **kw)


def test_exo_stops_have_their_own_damping():
    """The pivots' stops: the finger's limit stiffness, ``ExoParams.stop_damping`` (MuJoCo's direct solref is
    in acceleration units: torque units x inverse inertia)."""
    env = gym.make("exo_gym/Sinusoid-v0").unwrapped
    m = env.sim.model
    for j in env.sim.idx.dof_exo:
        jid = int(m.dof_jntid[j])
        assert m.jnt_solref[jid, 1] == pytest.approx(-ExoParams().stop_damping * m.dof_invweight0[j], rel=1e-9)
        assert m.jnt_solref[jid, 0] == pytest.approx(-env.sim.built.params.finger.limit_stiffness * m.dof_invweight0[j], rel=1e-9)


def test_bang_bang_holds_at_two_ms():
    """Every one of these episodes blew up at 2 ms before the exo stops got their own damping."""
    assert bang_bang("exo_gym/Sinusoid-v0", 2, seed=1, timestep=0.002) == []


@pytest.mark.slow
@pytest.mark.parametrize(
    "env_id",
    ["exo_gym/Sinusoid-v0", "exo_gym/OpenClose-v0", "exo_gym/StepHold-v0", "exo_gym/StepHoldJoint-v0", "exo_gym/Trajectory-v0"],
)
@pytest.mark.parametrize(
    "kw",
    [
        {"recovery": 1.0},
        {"hypertonia": 50.0},
        {"spasticity": 20.0},
        {"stiffness": "low"},
        {"stiffness": [MAX_SPRING_2MS_N_M] * 4},
        {"hand": "parametric"},
    ],
    ids=str,
)
def test_bang_bang_campaign_at_two_ms(env_id, kw):
    if "Joint" in env_id and "stiffness" in kw and kw["stiffness"] != "low":
        pytest.skip("the springs are the same model under joint control")
    assert bang_bang(env_id, 4, seed=1, timestep=0.002, **kw) == []


def test_two_ms_tracks_like_one_ms():
    """Accuracy, not only stability: PID on the sinusoid at recovery 0.5 tracks within 0.1 deg RMS of the 1 ms
    figure at every joint, and the state stays close along the episode."""
    out = {}
    for ts in (0.001, 0.002):
        ro = rollout(gym.make("exo_gym/Sinusoid-v0", recovery=0.5, timestep=ts), make_controller("pid"), seed=0)
        out[ts] = (rmse_deg(ro.q, ro.q_ref), ro.q)
    assert np.all(np.abs(out[0.001][0] - out[0.002][0]) < 0.1), (out[0.001][0], out[0.002][0])
    assert np.degrees(np.abs(out[0.001][1] - out[0.002][1])).max() < 1.0
    assert mujoco.mjtIntegrator.mjINT_IMPLICITFAST == gym.make("exo_gym/Sinusoid-v0").unwrapped.sim.model.opt.integrator


def test_a_device_of_your_own_defaults_to_one_ms():
    """Only the devices measured at 2 ms declare it: a new Device subclass gets the 1 ms every figure here uses."""
    from exo_gym.devices.base import Device

    class Mine(Device):
        name = "mine_for_the_timestep_test"

    assert Mine().max_timestep_s() == 0.001 and Device().max_timestep_s() == 0.002


def test_the_default_step_is_the_devices_largest_that_divides_the_control_period():
    from exo_gym.env import ExoEnv

    assert ExoEnv().sim.model.opt.timestep == 0.002
    assert ExoEnv(device="none").sim.model.opt.timestep == 0.002
    assert ExoEnv(stiffness=(20000.0,) * 4).sim.model.opt.timestep == 0.001  # past MAX_SPRING_2MS_N_M
    assert ExoEnv(device="linkage", task="open").sim.model.opt.timestep == 0.001
    env = ExoEnv(control_dt=0.005, preview_s=(0.05,))
    assert env.sim.model.opt.timestep == pytest.approx(0.005 / 3) and env.n_substeps == 3
    for bad in ("fast", -0.01, float("nan"), True):
        with pytest.raises(ParameterError, match="control_dt"):
            ExoEnv(control_dt=bad)
