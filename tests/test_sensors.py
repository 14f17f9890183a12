"""The deployable tier's parts: the sensor model on analytic signals, the env's device observation and EMG, the
device's view refusing the plant, the estimators, and the deployable controllers against the oracle."""

from __future__ import annotations

import math
import re

import gymnasium as gym
import numpy as np
import pytest

import exo_gym  # noqa: F401
from exo_gym.controllers.cmc_deployable import DeployableCMC
from exo_gym.controllers.pid import PIDController
from exo_gym.errors import ParameterError
from exo_gym.estimation import AlphaBetaFilter, alpha_beta_gains
from exo_gym.sensors import SensorSpec, SensorSuite, configure
from exo_gym.view import DeviceView, TierError

CLEAN = {
    "link_angle": {"noise_sd": 0.0, "resolution": 0.0},
    "tendon_tension": {"noise_sd": 0.0, "resolution": 0.0, "latency_steps": 0, "rate_hz": 1000.0},
}


def _suite(**kw) -> SensorSuite:
    return SensorSuite((SensorSpec("s", 2, "u", "test", **kw),), control_dt=0.01)


# ---------------------------------------------------------------- the sensor model


def test_bias_and_quantisation_on_a_constant():
    s = _suite(bias=0.3, resolution=0.25)
    x = np.array([1.1, -2.0])
    r = s.reset(x)
    # x + bias = (1.4, -1.7) rounded to the 0.25 grid
    np.testing.assert_allclose(r, [1.5, -1.75])
    for _ in range(5):
        r = s.update(x)
    np.testing.assert_allclose(r, [1.5, -1.75])
    assert np.all(np.abs(r - (x + 0.3)) <= 0.125 + 1e-12)


def test_latency_delays_a_ramp_by_exactly_its_steps():
    s = _suite(latency_steps=3)
    s.reset(np.zeros(2))
    out = [s.update(np.array([k, 2.0 * k])).copy() for k in range(1, 20)]
    for k, r in enumerate(out, start=1):
        lag = max(k - 3, 0)  # before the first sample reaches it, the reading is the first sample (0)
        np.testing.assert_allclose(r, [lag, 2.0 * lag])


def test_an_80_hz_sensor_read_at_100_hz_holds_one_sample_in_five():
    s = _suite(rate_hz=80.0)
    s.reset(np.zeros(2))
    vals = [s.update(np.full(2, float(k)))[0] for k in range(1, 101)]
    assert len(set(vals) - {0.0}) == 80  # 80 new samples in 1 s (the first step still holds the start's)
    assert sum(1 for a, b in zip(vals, vals[1:]) if a == b) == 19  # one step in five repeats its sample


def test_noise_has_its_sd_and_is_seeded():
    s = _suite(noise_sd=0.2)
    s.seed(7)
    s.reset(np.zeros(2))
    a = np.array([s.update(np.zeros(2)).copy() for _ in range(4000)])
    assert abs(a.std() - 0.2) < 0.01 and abs(a.mean()) < 0.01
    s.seed(7)
    s.reset(np.zeros(2))
    b = np.array([s.update(np.zeros(2)).copy() for _ in range(4000)])
    np.testing.assert_array_equal(a, b)
    s.seed(8)
    s.reset(np.zeros(2))
    assert not np.array_equal(a[:10], np.array([s.update(np.zeros(2)).copy() for _ in range(10)]))


@pytest.mark.parametrize(
    "overrides, words",
    [
        ({"gyro": {"noise_sd": 1.0}}, r"sensors\['gyro'\] is not a sensor of this env; its sensors: s"),
        ({"s": {"gain": 1.0}}, r"sensors\['s'\] has no field 'gain'; valid fields: noise_sd"),
        ({"s": {"noise_sd": -1.0}}, r"sensors\['s'\]\['noise_sd'\]=-1.0 is out of range; valid range is \[0, 1000\]"),
        ({"s": {"latency_steps": 51}}, r"sensors\['s'\]\['latency_steps'\]=51 is out of range; valid range is \[0, 50\]"),
        ({"s": {"latency_steps": 1.5}}, r"latency_steps"),
        ({"s": {"rate_hz": 0.0}}, r"rate_hz"),
        ({"s": 3}, r"must be a mapping of field -> value, or False"),
        ("loud", r"sensors='loud' must be a mapping"),
    ],
)
def test_bad_sensor_settings_are_refused_by_name(overrides, words):
    with pytest.raises(ParameterError, match=words):
        configure((SensorSpec("s", 1, "u", "test"),), overrides)


def test_a_sensor_can_be_removed_and_changed():
    specs = (SensorSpec("a", 1, "u", "x"), SensorSpec("b", 2, "u", "y", noise_sd=1.0))
    out = configure(specs, {"a": False, "b": {"noise_sd": 0.5, "latency_steps": 2}})
    assert [s.name for s in out] == ["b"] and out[0].noise_sd == 0.5 and out[0].latency_steps == 2


# ---------------------------------------------------------------- the env's device observation


def test_the_device_observation_is_the_sensors_and_the_reference():
    env = gym.make("exo_gym/Sinusoid-v0", recovery=0.3, sensors=CLEAN).unwrapped
    obs, _ = env.reset(seed=0)
    assert list(env.observation_structure) == ["link_angle", "tendon_tension", "q_ref", "qd_ref", "q_ref_preview"]
    for k in range(30):
        obs, *_ = env.step(np.array([0.6, -0.4, 0.2], dtype=np.float32))
        d, i = env.sim.data, env.sim.idx
        q, e = d.qpos[i.qpos_fin], d.qpos[i.qpos_exo]
        # the encoders read the chain of links: q_i + q_exo,i - q_exo,i-1 (exact without noise and quantisation)
        np.testing.assert_allclose(obs[0:3], (q + e - np.r_[0.0, e[:2]]).astype(np.float32), atol=1e-6)
        np.testing.assert_allclose(obs[3:6], -d.actuator_force[i.act_exo], rtol=1e-5, atol=1e-5)  # tensions [N]
        np.testing.assert_allclose(obs[6:], env._ref_arr[k + 1], atol=1e-6)
    assert env.observation_space.shape == obs.shape == (18,)


def test_emg_envelopes_follow_the_activations_and_bad_muscles_are_refused():
    env = gym.make(
        "exo_gym/Sinusoid-v0", recovery=0.8, emg_muscles=["FDP", "EDC"], sensors={"emg": {"noise_sd": 0.0, "latency_steps": 0}}
    )
    u = env.unwrapped
    env.reset(seed=0)
    m = u.sim.model
    for _ in range(40):
        env.step(np.zeros(3, dtype=np.float32))
        act = [u.sim.data.act[m.actuator_actadr[m.actuator(n).id]] for n in ("FDP", "EDC")]
        np.testing.assert_allclose(u.device_view.reading("emg"), act, atol=1e-12)
    assert max(act) > 0.01  # the patient moves: the envelopes are not trivially zero
    with pytest.raises(ParameterError, match=r"emg_muscles=\['FDX'\]: 'FDX' is not one of this hand's muscles"):
        gym.make("exo_gym/Sinusoid-v0", emg_muscles=["FDX"])
    with pytest.raises(ParameterError, match="emg_muscles='FDP' must be a list"):
        gym.make("exo_gym/Sinusoid-v0", emg_muscles="FDP")


def test_state_noise_belongs_to_the_state_observation():
    with pytest.raises(ParameterError, match="sensor_noise_deg=0.5.*apply to observation='state'"):
        gym.make("exo_gym/Sinusoid-v0", sensor_noise_deg=0.5)
    with pytest.raises(ParameterError, match="observation='full'.*'device', 'state'"):
        gym.make("exo_gym/Sinusoid-v0", observation="full")


def test_the_cli_refuses_a_bad_sensor_in_one_line(tmp_path):
    from conftest import run_cli

    p = run_cli(
        [
            "evaluate", "--controller", "none", "--recovery", "0.5", "--episodes", "1", "--no-progress",
            "--out", str(tmp_path / "o"), "--env-kwargs", "sensors={'link_angle': {'latency_steps': 99}}",
        ]
    )  # fmt: skip
    assert p.returncode == 2 and p.stderr.count("\n") == 1, p.stderr
    assert "sensors['link_angle']['latency_steps']=99 is out of range" in p.stderr


# ---------------------------------------------------------------- the device's view


def test_the_view_refuses_the_plant_naming_the_tier():
    env = gym.make("exo_gym/Sinusoid-v0").unwrapped
    env.reset(seed=0)
    v = env.device_view
    assert isinstance(v, DeviceView) and v.tier == "deployable"
    for name in ("sim", "patient", "impairment", "set_reserves", "u_max", "layout"):
        with pytest.raises(TierError, match=f"'{name}' is plant state: a deployable controller sees only the device's view"):
            getattr(v, name)
    with pytest.raises(TierError, match="'device.state' is plant state.*tier = 'analysis'"):
        v.device.state  # noqa: B018
    with pytest.raises(TierError, match="read-only"):
        v.sim = env.sim
    assert not hasattr(v, "joint_angles")  # an AttributeError: getattr(view, x, default) still works
    # what it does offer
    assert set(v.readings) == {"link_angle", "tendon_tension"} and v.time == 0.0 and v.control_dt == 0.01
    np.testing.assert_array_equal(v.reference.q, env.ref_q[0])
    assert v.nominal.sim is not env.sim and v.nominal.sim.data is not env.sim.data
    assert v.device.actuator_names == ("TFD", "TFP", "TE") and len(v.nominal.max_tension_n) == 3


def test_a_users_controller_is_deployable_unless_it_says_so():
    from exo_gym.controllers.base import controller_input, tier_of

    class Mine:
        name = "mine"

        def reset(self, env):
            pass

        def act(self, obs, env):
            return env.passive_action()

    class Oracle(Mine):
        tier = "analysis"

    env = gym.make("exo_gym/Sinusoid-v0")
    env.reset(seed=0)
    assert tier_of(Mine()) == "deployable" and isinstance(controller_input(Mine(), env), DeviceView)
    assert tier_of(Oracle()) == "analysis" and controller_input(Oracle(), env) is env.unwrapped
    assert tier_of(Mine(), gym.make("exo_gym/SinusoidJoint-v0")) == "analysis"  # joint control drives the muscles
    bad = Mine()
    bad.tier = "oracle"
    with pytest.raises(ParameterError, match="tier='oracle'; valid: 'deployable', 'analysis'"):
        tier_of(bad)


# ---------------------------------------------------------------- estimation


def test_alpha_beta_tracks_a_ramp_without_steady_error_and_extrapolates_the_latency():
    a, b = alpha_beta_gains(math.radians(0.05), 20.0, 0.01)
    assert 0 < a < 1 and 0 < b < 4 - 2 * a  # inside the filter's stability region
    f = AlphaBetaFilter(0.01, math.radians(0.05), latency_steps=2)
    f.reset([0.0])
    v = 0.7  # rad/s
    for k in range(1, 300):
        x, xd = f.update([v * 0.01 * (k - 2)])  # the reading is 2 steps old
    assert xd[0] == pytest.approx(v, rel=1e-6)  # a constant velocity is tracked exactly (a type-2 loop)
    assert x[0] == pytest.approx(v * 0.01 * 299 - v * 0.01 * 0, abs=1e-9)  # extrapolated to now: t = 2.99 s


def test_the_observer_follows_the_finger_and_the_deployable_cmc_meets_the_reserve_free_oracle():
    """With clean sensors and the patient model right (recovery estimate = the true recovery), the deployable cmc
    on its nominal model does what the oracle does without reserves (the same QP): a test that the observer and
    the internal model are right. Measured (Sinusoid-v0, recovery 0.15, seed 0, 2 s): RMSE 0.00-0.05 deg apart."""
    from exo_gym.controllers.cmc_deployable import DeployableCMC
    from exo_gym.controllers.cmc_qp import CMCController
    from exo_gym.rollout import rollout

    kw = dict(recovery=0.15, sensors=CLEAN, task_kwargs={"duration_s": 2.0})
    ctrl = DeployableCMC(recovery_estimate=0.15)
    env = gym.make("exo_gym/Sinusoid-v0", **kw)
    errs = []

    orig = ctrl.act

    def act(obs, view):
        a = orig(obs, view)
        errs.append(ctrl.observer.finger_state[0] - env.unwrapped.sim.joint_angles())
        return a

    ctrl.act = act
    ro = rollout(env, ctrl, seed=0)
    assert np.degrees(np.sqrt(np.mean(np.array(errs[1:]) ** 2, axis=0))).max() < 0.2  # the observer's estimate
    oracle = rollout(gym.make("exo_gym/Sinusoid-v0", **kw), CMCController(r_max_fin=0.0, r_max_exo=0.0), seed=0)
    rm = lambda r: np.degrees(np.sqrt(np.mean((r.q - r.q_ref) ** 2, axis=0)))  # noqa: E731
    np.testing.assert_allclose(rm(ro), rm(oracle), atol=0.3)
    assert np.all(ro.reserve == 0.0)  # a device has no reserves


def test_the_deployable_controllers_beat_the_passive_device_where_the_patient_cannot_move():
    from exo_gym.controllers import make_controller
    from exo_gym.experiments.evaluate import joint_metrics
    from exo_gym.rollout import rollout

    env = gym.make("exo_gym/Sinusoid-v0", recovery=0.0, task_kwargs={"duration_s": 2.0})
    none = joint_metrics(rollout(env, make_controller("none", env), seed=0))["rmse_deg"]
    for c in ("pid", "cmc"):
        m = joint_metrics(rollout(env, make_controller(c, env), seed=0))["rmse_deg"]
        assert m.mean() < 0.8 * none.mean(), (c, m, none)


def test_the_serial_devices_fast_paths_equal_the_general_ones():
    """The strap tensions and the link encoders, computed from plain indices every step, equal the Sim's general
    accessors (every tendon's tension; the chain of link angles from qpos) along a driven episode."""
    env = gym.make("exo_gym/Sinusoid-v0", recovery=0.3).unwrapped
    env.reset(seed=0)
    dev, sim = env.device, env.sim
    rng = np.random.default_rng(0)
    for _ in range(60):
        env.step(rng.uniform(-1, 1, 3).astype(np.float32))
        np.testing.assert_allclose(dev.interaction_forces_n(sim), sim.tendon_tensions()[dev._straps], rtol=1e-12, atol=1e-12)
        q, e = sim.joint_angles(), sim.exo_angles()
        np.testing.assert_allclose(dev.kinematic_finger_angles(env), q + e - np.r_[0.0, e[:2]], atol=1e-9)
        np.testing.assert_allclose(dev.sensor_values(env)[3:], sim.actuator_tensions()[-3:], rtol=1e-12)
    assert np.abs(dev.interaction_forces_n(sim)).max() > 0.01  # the straps do carry load here


def test_a_removed_sensor_leaves_the_others_reading_their_own_channels():
    env = gym.make("exo_gym/Sinusoid-v0", sensors={"link_angle": False, "tendon_tension": CLEAN["tendon_tension"]}).unwrapped
    obs, _ = env.reset(seed=0)
    assert list(env.observation_structure)[0] == "tendon_tension" and obs.shape == (15,)
    for _ in range(20):
        obs, *_ = env.step(np.array([1.0, -1.0, -1.0], dtype=np.float32))
    np.testing.assert_allclose(obs[:3], env.sim.actuator_tensions()[-3:], rtol=1e-5)
    assert obs[0] > 1.0  # TFD pulls
    with pytest.raises(ParameterError, match="has no link_angle sensor"):
        from exo_gym.controllers import make_controller
        from exo_gym.rollout import rollout

        rollout(env, make_controller("pid", env), seed=0)


@pytest.mark.parametrize("kw", [{}, {"emg_muscles": ["FDS", "EIP"]}, {"sensors": {"link_angle": False}}], ids=str)
def test_the_compiled_sensor_step_equals_the_devices_sensor_values(kw):
    """The readings from the device's sensor map in one compiled call equal those from its ``sensor_values``, bit for
    bit, noise, quantisation, rates and latency included (the same seed)."""
    fast = gym.make("exo_gym/Sinusoid-v0", recovery=0.6, **kw).unwrapped
    slow = gym.make("exo_gym/Sinusoid-v0", recovery=0.6, **kw).unwrapped
    slow._sense_map = None
    assert fast._sense_map is not None or not exo_gym.kernels.enabled()
    a_obs, _ = fast.reset(seed=3)
    b_obs, _ = slow.reset(seed=3)
    rng = np.random.default_rng(1)
    for _ in range(50):
        a = rng.uniform(-1, 1, 3).astype(np.float32)
        a_obs, *_ = fast.step(a)
        b_obs, *_ = slow.step(a)
        np.testing.assert_array_equal(a_obs, b_obs)


@pytest.mark.parametrize(
    "make, words",
    [
        (
            lambda: DeployableCMC(recovery_estimate=1.5),
            "recovery_estimate=1.5",
        ),
        (
            lambda: DeployableCMC(observer_beta=-1.0),
            "observer_beta=-1.0",
        ),
        (
            lambda: DeployableCMC(patient="robot"),
            "patient='robot'",
        ),
        (
            lambda: DeployableCMC(r_max_fin=1.0),
            "no reserve torques",
        ),
        (lambda: PIDController(observer_alpha=0.0), "observer_alpha=0.0"),
        (
            lambda: PIDController(recovery_estimate=float("nan")),
            "recovery_estimate",
        ),
        (lambda: gym.make("exo_gym/Sinusoid-v0", nominal_subject="TH9"), "nominal_subject='TH9'"),
        (lambda: gym.make("exo_gym/Sinusoid-v0", nominal_subject=3), "nominal_subject=3"),
    ],
    ids=["recovery_estimate", "observer_beta", "patient", "reserves", "observer_alpha", "nan", "subject", "subject_type"],
)
def test_the_deployable_tiers_settings_are_refused_by_name(make, words):
    with pytest.raises(ParameterError, match=re.escape(words)):
        make()
