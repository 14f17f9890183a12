"""Seeded variability (exo_gym.variability), the evaluation's confidence intervals and --env-kwargs."""

import math

import gymnasium as gym
import numpy as np
import pytest

import exo_gym  # noqa: F401
from exo_gym.errors import ParameterError
from exo_gym.experiments.evaluate import ci95, evaluate
from exo_gym.tasks import ROM_DEG

VARIED = dict(
    task_ranges={"freq_hz": (0.3, 0.7), "amplitude_deg": [(20, 30), (30, 35)]},
    init_noise_deg=2.0,
    sensor_noise_deg=0.3,
    sensor_noise_deg_s=5.0,
    observation="state",
    weakness_range=(0.0, 0.3),
    hypertonia_range=(1.0, 2.0),
    spasticity_range=(0.0, 1.0),
)


def _episode(seed, n=30, **kw):
    env = gym.make("exo_gym/Sinusoid-v0", **kw)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for _ in range(n):
        obs, *_ = env.step(np.zeros(3))
        out.append(obs)
    u = env.unwrapped
    return np.array(out), u.task, u.impairment, u.sim.joint_angles()


def test_same_seed_same_episode_different_seeds_differ():
    a, ta, ia, qa = _episode(0, **VARIED)
    b, tb, ib, qb = _episode(0, **VARIED)
    c, tc, ic, qc = _episode(1, **VARIED)
    assert np.array_equal(a, b) and ta == tb and ia == ib and np.array_equal(qa, qb)
    assert ta != tc and ia != ic and not np.allclose(qa, qc)
    # every draw inside its range
    for t, i in ((ta, ia), (tc, ic)):
        assert 0.3 <= t.freq_hz <= 0.7 and 20 <= t.amplitude_deg[0] <= 30 and 30 <= t.amplitude_deg[1] <= 35
        assert 0 <= i.weakness <= 0.3 and 1 <= i.hypertonia <= 2 and 0 <= i.spasticity <= 1


def test_defaults_are_deterministic_across_seeds():
    """Off by default: the published figures do not move with the seed."""
    a = _episode(0, observation="state")[0]
    b = _episode(123, observation="state")[0]
    assert np.array_equal(a, b)
    # the device's view: its sensors' noise is seeded by the episode's seed (same seed, same readings)
    assert np.array_equal(_episode(5)[0], _episode(5)[0]) and not np.array_equal(_episode(5)[0], _episode(6)[0])


def test_reference_follows_the_drawn_task():
    env = gym.make("exo_gym/OpenClose-v0", task_ranges={"open_s": (2.0, 3.0), "close_s": (2.0, 2.0)})
    u = env.unwrapped
    durations = set()
    for s in range(3):
        env.reset(seed=s)
        assert u._n_steps == round(u.task.duration_s / u.control_dt)
        ref = u.task.reference(np.arange(u._n_steps + 1) * u.control_dt)
        np.testing.assert_array_equal(u.ref_q[: u._n_steps + 1], ref.q)
        durations.add(u.task.duration_s)
        n = 0
        trunc = False
        while not trunc:
            *_, trunc, _ = env.step(u.passive_action())
            n += 1
        assert n == u._n_steps  # the episode is as long as its drawn gesture
    assert len(durations) == 3


def test_initial_noise_is_clipped_to_the_range_of_motion_and_has_its_spread():
    env = gym.make("exo_gym/StepHold-v0", init_noise_deg=5.0)
    u = env.unwrapped
    d = []
    for s in range(40):
        env.reset(seed=s)
        q = u.sim.joint_angles()
        lo, hi = np.radians(np.array(ROM_DEG)).T
        assert np.all(q >= lo - 1e-12) and np.all(q <= hi + 1e-12)
        d.append(np.degrees(q - u.task.initial_state()[0]))
    sd = np.std(np.array(d), axis=0)
    assert np.all((sd > 3.5) & (sd < 6.5)), sd


def test_sensor_noise_is_on_the_observation_only():
    env = gym.make("exo_gym/Sinusoid-v0", sensor_noise_deg=1.0, sensor_noise_deg_s=10.0, observation="state")
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    errs = []
    for _ in range(200):
        obs, r, *_, info = env.step(np.zeros(3))
        true = np.concatenate([u.sim.joint_angles(), u.sim.joint_velocities()])
        errs.append(obs[:6] - true)
        # the reward uses the true state
        e = true[:3] - u.ref_q[u._steps]
        assert math.isclose(info["tracking_error_deg"], math.degrees(math.sqrt(np.mean(e**2))), rel_tol=1e-9)
    sd = np.degrees(np.std(np.array(errs), axis=0))
    assert np.all(np.abs(sd[:3] - 1.0) < 0.25) and np.all(np.abs(sd[3:] - 10.0) < 2.5), sd


@pytest.mark.parametrize(
    "kw, words",
    [
        (dict(task_ranges={"amplitude_deg": [(20, 65), (30, 35)]}), "range of motion"),  # MCP 30 - 65 < -30 at one corner
        (dict(task_ranges={"offset_deg": [(30, 30), (10, 40)]}), "range of motion"),
        (dict(weakness_range=(0.5, 0.2)), "weakness_range[1]"),
        (dict(hypertonia_range=(0.5, 2)), "hypertonia_range[0]"),
        (dict(task_ranges={"foo": (1, 2)}), "foo"),
        (dict(task_ranges={"freq_hz": 3}), "freq_hz"),
        (dict(task_ranges=[1, 2]), "task_ranges"),
        (dict(init_noise_deg=-1), "init_noise_deg"),
        (dict(sensor_noise_deg="a"), "sensor_noise_deg"),
    ],
)
def test_bad_variability_is_refused_by_name(kw, words):
    with pytest.raises(ParameterError, match=words.replace("[", r"\[").replace("]", r"\]")):
        gym.make("exo_gym/Sinusoid-v0", **kw)


def test_linkage_refuses_initial_noise():
    with pytest.raises(ParameterError, match="init_noise_deg"):
        gym.make("exo_gym/LinkageOpen-v0", init_noise_deg=1.0)


def test_ci95_matches_student_t():
    v = [1.0, 2.0, 3.0, 4.0]
    # t_{0.975, 3} = 3.182446305
    assert math.isclose(ci95(v), 3.182446305 * np.std(v, ddof=1) / 2.0, rel_tol=1e-8)
    assert math.isnan(ci95([1.0])) and math.isnan(ci95([1.0, float("nan")]))


def test_evaluate_reports_spread_over_seeds(tmp_path):
    import csv

    res = evaluate(
        "exo_gym/Sinusoid-v0",
        controllers=("pid",),
        recoveries=(0.5,),
        episodes=3,
        seed=7,
        env_kwargs={"task_ranges": {"freq_hz": (0.3, 0.7)}, "init_noise_deg": 2.0},
        out=tmp_path,
        progress=False,
    )
    rows = list(csv.DictReader(open(tmp_path / "metrics.csv")))
    assert {r["joint"] for r in rows} == {"mcp", "pip", "dip"}
    for r in rows:
        assert float(r["rmse_deg_ci95"]) > 0 and float(r["jrf_rms_n_ci95"]) > 0 and r["episodes"] == "3"
    from exo_gym.experiments.evaluate import format_table

    assert "±" in format_table(res.metrics)


def test_cli_env_kwargs(tmp_path, capsys):
    from exo_gym.cli import main

    rc = main(
        [
            "evaluate",
            "--controller",
            "none",
            "--recovery",
            "0.5",
            "--episodes",
            "2",
            "--no-progress",
            "--out",
            str(tmp_path),
            "--env-kwargs",
            "task_ranges={freq_hz: [0.3, 0.7]}",
            "init_noise_deg=1.5",
        ]
    )
    assert rc == 0 and "±" in capsys.readouterr().out
    assert main(["evaluate", "--controller", "none", "--out", str(tmp_path), "--env-kwargs", "noequals"]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err
    assert main(["evaluate", "--controller", "none", "--out", str(tmp_path), "--hand", "mobl", "--env-kwargs", "hand=mobl"]) == 2
    assert "twice" in capsys.readouterr().err
