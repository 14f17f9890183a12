"""Recorded motion in (the ``trajectory`` task from .mot/.sto/.csv) and OpenSim storage files out (``evaluate
--export-sto``), read back by the ``opensim`` package where it is installed and by the documented format always."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

import exo_gym  # noqa: F401
from exo_gym.cli import main
from exo_gym.errors import ParameterError
from exo_gym.motion import read_motion, read_sto, smooth_derivatives, write_sto
from exo_gym.registry import make_env
from exo_gym.tasks import make_task


def _sine_deg(t):
    return np.column_stack(
        [30 + 20 * np.sin(2 * np.pi * 0.5 * t), 40 + 30 * np.sin(2 * np.pi * 0.5 * t), 25 + 20 * np.sin(2 * np.pi * 0.5 * t)]
    )


def _mot(path: Path, t, q_deg, names=("2mcp_flexion", "2pm_flexion", "2md_flexion"), in_degrees=True) -> Path:
    return write_sto(path, t, dict(zip(names, q_deg.T)), in_degrees=in_degrees)


def test_reads_opensim_and_csv_with_the_column_rule(tmp_path):
    t = np.arange(0, 2.0, 1 / 120)
    q = _sine_deg(t)
    tt, qq = read_motion(_mot(tmp_path / "a.mot", t, q))
    np.testing.assert_allclose(tt, t, atol=1e-12)
    np.testing.assert_allclose(qq, np.radians(q), atol=1e-9)
    # radians in a .sto with inDegrees=no; other names by the rule (mcp / pip / dip)
    _, q2 = read_motion(_mot(tmp_path / "b.sto", t, np.radians(q), names=("MCP", "index_PIP", "dip_angle"), in_degrees=False))
    np.testing.assert_allclose(q2, np.radians(q), atol=1e-9)
    # a CSV in degrees, with an explicit column map and an extra column
    p = tmp_path / "c.csv"
    with open(p, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", "a", "b", "c", "wrist"])
        w.writerows([[ti, *qi, 0.0] for ti, qi in zip(t, q)])
    _, q3 = read_motion(p, columns={"mcp": "a", "pip": "b", "dip": "c"})
    np.testing.assert_allclose(q3, np.radians(q), atol=1e-9)


@pytest.mark.parametrize(
    "case, match",
    [
        ("missing", "no column for the DIP"),
        ("two", "2 columns"),
        ("backwards", "not strictly increasing at rows 3-4"),
        ("nan", "row 3 has a NaN"),
        ("short", "at least 4 are needed"),
        ("rom", "outside the range of motion"),
        ("text", "not a number"),
    ],
)
def test_bad_motion_files_are_refused_by_name(tmp_path, capsys, case, match):
    t = np.arange(0, 1.0, 0.01)
    q = _sine_deg(t)
    p = tmp_path / f"{case}.mot"
    if case == "missing":
        write_sto(p, t, {"2mcp_flexion": q[:, 0], "2pm_flexion": q[:, 1]}, in_degrees=True)
    elif case == "two":
        write_sto(
            p,
            t,
            {"2mcp_flexion": q[:, 0], "3mcp_flexion": q[:, 0], "2pm_flexion": q[:, 1], "2md_flexion": q[:, 2]},
            in_degrees=True,
        )
    elif case == "backwards":
        t2 = t.copy()
        t2[3] = t2[2]
        _mot(p, t2, q)
    elif case == "nan":
        q[2, 1] = np.nan
        _mot(p, t, q)
    elif case == "short":
        _mot(p, t[:3], q[:3])
    elif case == "rom":
        q[5, 0] = 120.0
        _mot(p, t, q)
    else:
        _mot(p, t, q)
        p.write_text(p.read_text().replace("\n0.02\t", "\n0.02x\t"))
    out = tmp_path / "out"
    rc = main(
        [
            "evaluate",
            "--env",
            "exo_gym/Trajectory-v0",
            "--env-kwargs",
            f"motion={p}",
            "--controller",
            "pid",
            "--recovery",
            "0.15",
            "--episodes",
            "1",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and match in err and str(p) in err and err.count("\n") == 1, err
    assert not out.exists()


def test_smoothing_derivative_recovers_analytic_rates():
    dt = 0.01
    t = np.arange(0, 4, dt)
    w = 2 * np.pi * 0.5
    q = np.column_stack([np.sin(w * t)] * 3)
    qd, qdd = smooth_derivatives(q, dt, 0.15)
    inner = slice(10, -10)
    np.testing.assert_allclose(qd[inner, 0], w * np.cos(w * t[inner]), atol=2e-3 * w)
    np.testing.assert_allclose(qdd[inner, 0], -w * w * np.sin(w * t[inner]), atol=2e-2 * w * w)
    # noise: the filter's velocity error is far below a plain difference's
    rng = np.random.default_rng(0)
    qn = q + rng.normal(0, np.radians(0.2), q.shape)
    qd_n, qdd_n = smooth_derivatives(qn, dt, 0.15)
    err_sg = np.abs(qd_n[inner, 0] - w * np.cos(w * t[inner])).mean()
    err_fd = np.abs(np.gradient(qn[:, 0], dt)[inner] - w * np.cos(w * t[inner])).mean()
    assert err_sg < 0.3 * err_fd  # measured: 1.3 % vs 6 % of the peak velocity
    assert np.abs(qdd_n[inner, 0] + w * w * np.sin(w * t[inner])).mean() < 0.15 * w * w


def test_trajectory_task_follows_its_file_at_the_control_rate(tmp_path):
    t = np.arange(0, 2.0 + 1e-9, 1 / 120)
    q = _sine_deg(t)
    task = make_task("trajectory", motion=str(_mot(tmp_path / "m.mot", t, q)))
    assert task.duration_s == pytest.approx(2.0, abs=0.01)
    tc = np.arange(0, 2.0, 0.01)
    ref = task.reference(tc)
    np.testing.assert_allclose(np.degrees(ref.q), _sine_deg(tc), atol=0.02)  # linear interpolation of 120 Hz samples
    w = 2 * np.pi * 0.5
    np.testing.assert_allclose(np.degrees(ref.qd[20:-20, 1]), 30 * w * np.cos(w * tc[20:-20]), rtol=0, atol=0.5)
    # the shipped default motion builds, and the env id runs it in both control modes
    for env_id in ("exo_gym/Trajectory-v0", "exo_gym/TrajectoryJoint-v0"):
        env = make_env(env_id)
        obs, _ = env.reset(seed=0)
        assert np.all(np.isfinite(obs)) and env.unwrapped.task.duration_s > 4
    with pytest.raises(ParameterError, match="applies to task='trajectory'"):
        make_env("exo_gym/Sinusoid-v0", motion=str(tmp_path / "m.mot"))


def test_export_sto_round_trip(tmp_path):
    """A .mot drives the trajectory task; the rollout comes back out as storage files whose states, reference
    and forces equal the rollout's arrays, and whose reference .mot drives the task again."""
    t = np.arange(0, 1.5, 1 / 120)
    mot = _mot(tmp_path / "in.mot", t, _sine_deg(t))
    out = tmp_path / "ev"
    assert (
        main(
            [
                "evaluate",
                "--env",
                "exo_gym/Trajectory-v0",
                "--env-kwargs",
                f"motion={mot}",
                "--controller",
                "pid",
                "--recovery",
                "0.5",
                "--episodes",
                "1",
                "--export-sto",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    sto = out / "sto"
    names = sorted(p.name for p in sto.iterdir())
    assert names == [f"pid_r0.5_{k}" for k in ("controls.sto", "forces.sto", "jrf.sto", "reference.mot", "states.sto")]
    from exo_gym.controllers import make_controller
    from exo_gym.rollout import rollout

    env = make_env("exo_gym/Trajectory-v0", recovery=0.5, motion=str(mot))
    ro = rollout(env, make_controller("pid", env), seed=0)
    head, cols, data = read_sto(sto / "pid_r0.5_states.sto")
    assert head["version"] == "1" and head["inDegrees"] == "no" and int(head["nRows"]) == ro.n
    assert int(head["nColumns"]) == len(cols) == data.shape[1]
    np.testing.assert_allclose(data[:, 0], ro.t, atol=1e-9)
    np.testing.assert_allclose(data[:, cols.index("/jointset/pip/pip_flexion/value")], ro.q[:, 1], rtol=1e-8, atol=1e-12)
    _, fcols, forces = read_sto(sto / "pid_r0.5_forces.sto")
    np.testing.assert_allclose(
        forces[:, fcols.index("TFD")], ro.tension[:, list(ro.actuators).index("TFD")], rtol=1e-8, atol=1e-9
    )
    _, jcols, jrf = read_sto(sto / "pid_r0.5_jrf.sto")
    np.testing.assert_allclose(jrf[:, jcols.index("mcp_fz")], ro.jrf[:, 0, 2], rtol=1e-8, atol=1e-9)
    # the states file and the reference .mot are motion files again (the /value columns; degrees)
    _, q_states = read_motion(sto / "pid_r0.5_states.sto")
    np.testing.assert_allclose(q_states, ro.q, atol=1e-9)
    _, q_ref = read_motion(sto / "pid_r0.5_reference.mot")
    np.testing.assert_allclose(q_ref, ro.q_ref, atol=1e-9)


def test_opensim_reads_our_storage_files(tmp_path):
    osim = pytest.importorskip("opensim", reason="the opensim package (PyPI, test extra) is not installed")
    t = np.arange(0, 0.5, 0.01)
    p = write_sto(tmp_path / "s.sto", t, {"/jointset/mcp/mcp_flexion/value": np.sin(t), "FDP": np.cos(t)})
    table = osim.TimeSeriesTable(str(p))
    assert table.getNumRows() == len(t) and list(table.getColumnLabels()) == ["/jointset/mcp/mcp_flexion/value", "FDP"]
    col = table.getDependentColumn("FDP")
    np.testing.assert_allclose([col[i] for i in range(len(t))], np.cos(t), atol=1e-9)
    st = osim.Storage(str(p))
    assert st.getSize() == len(t) and not st.isInDegrees()
    mot = _mot(tmp_path / "m.mot", t, np.degrees(np.column_stack([t, t, t])) + 10)
    assert osim.Storage(str(mot)).isInDegrees()
