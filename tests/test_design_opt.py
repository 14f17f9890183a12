"""Design files (``design=PATH``) and ``exo-gym optimize-design``: resume, infeasible candidates, the config hash."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml

import exo_gym  # noqa: F401
from exo_gym.cli import main
from exo_gym.devices.design import read_design, write_design
from exo_gym.errors import ParameterError
from exo_gym.experiments.optimize_design import (
    config_hash,
    constraints_of,
    load_design_config,
    optimize_design,
    pareto_front,
    weighted_levels,
)
from exo_gym.registry import make_env

#: one short episode per level (1 s of the sinusoid), so a trial takes ~0.3 s
SMALL = {
    "name": "t",
    "device": "serial",
    "tasks": ["exo_gym/Sinusoid-v0"],
    "env_kwargs": {"task_kwargs": {"duration_s": 1.0}},
    "controller": "cmc",
    "recoveries": [0.5],
    "seed": 0,
    "variables": {"k1": {"low": 100, "high": 2000, "log": True}, "guide_offset_m": [0.002, 0.008]},
    "objectives": {"tracking": 1.0, "force": 0.2, "jrf": 0.5},
    "trials": 3,
}


def _cfg(tmp_path: Path, **over) -> Path:
    p = tmp_path / f"cfg_{len(list(tmp_path.glob('cfg_*.yaml')))}.yaml"
    p.write_text(yaml.safe_dump({**SMALL, **over}))
    return p


def _rows(folder: Path) -> list[dict]:
    with open(folder / "trials.csv", newline="") as f:
        return list(csv.DictReader(f))


# ------------------------------------------------------------------------------------------- design files
def _tfd_mcp_moment_arm(env) -> float:
    """d(length of TFD)/d(q_MCP) by central differences [m] (the MCP moment arm of the flexion exotendon)."""
    u = env.unwrapped
    m, d = u.sim.model, mujoco.MjData(u.sim.model)
    qa = m.jnt_qposadr[m.joint("mcp").id]
    tid = m.tendon("TFD").id
    h, out = 1e-5, []
    for s in (+1, -1):
        d.qpos[:] = m.qpos0
        d.qpos[qa] += s * h
        mujoco.mj_fwdPosition(m, d)
        out.append(d.ten_length[tid])
    return abs(out[0] - out[1]) / (2 * h)


def test_design_file_equals_the_same_options_given_directly(tmp_path):
    vals = {"stiffness": [300.0, 400.0, 700.0, 900.0], "guide_offset_m": 0.005, "link_length_frac": 0.8}
    path = write_design(tmp_path / "d.yaml", "serial", vals, header="a test design")
    assert read_design(path) == ("serial", vals)
    a = make_env("exo_gym/Sinusoid-v0", design=str(path)).unwrapped
    b = make_env("exo_gym/Sinusoid-v0", stiffness=tuple(vals["stiffness"]), guide_offset_m=0.005, link_length_frac=0.8).unwrapped
    c = make_env("exo_gym/Sinusoid-v0").unwrapped

    def k(env, name):
        return float(env.sim.model.tendon_stiffness[env.sim.model.tendon(name).id])

    assert [k(a, n) for n in ("k1", "k2", "k3", "k4")] == [k(b, n) for n in ("k1", "k2", "k3", "k4")] == vals["stiffness"]
    assert k(c, "k1") == 800.0
    np.testing.assert_array_equal(a.sim.model.site_pos, b.sim.model.site_pos)
    assert not np.array_equal(a.sim.model.site_pos, c.sim.model.site_pos)  # the geometry did change
    assert a.device.design_path == str(path)


def test_guide_offset_moves_the_exotendon_moment_arm_by_its_change():
    """TFD wraps a pulley of radius r + guide_offset about the MCP axis: its MCP moment arm grows 1:1."""
    r3 = _tfd_mcp_moment_arm(make_env("exo_gym/Sinusoid-v0", guide_offset_m=0.003))
    r6 = _tfd_mcp_moment_arm(make_env("exo_gym/Sinusoid-v0", guide_offset_m=0.006))
    assert r6 - r3 == pytest.approx(0.003, abs=2e-4)
    assert 0.008 < r3 < 0.02


def test_pulley_radius_sets_the_tension_limit():
    u = make_env("exo_gym/Sinusoid-v0", pulley_radius_m=0.02).unwrapped
    lim = u.sim.max_force_n[u.layout.device_slice]
    np.testing.assert_allclose(lim, 3.9 * 9.80665 / 100 / 0.02)  # SH-0254 stall torque / radius


def test_a_synthesised_linkage_json_runs_as_a_design():
    """design= the JSON `exo-gym synthesize` writes builds the same mechanism as the shipped default."""
    from exo_gym.linkage.shipped import DESIGN_DIR

    path = DESIGN_DIR / "linkage_TH1_index.json"
    a = make_env("exo_gym/LinkageOpen-v0", design=str(path)).unwrapped
    b = make_env("exo_gym/LinkageOpen-v0").unwrapped
    np.testing.assert_array_equal(a.sim.model.body_pos, b.sim.model.body_pos)
    assert read_design(path)[0] == "linkage"


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"design": "/nonexistent.yaml"}, "no such file"),
        ({"design": "DESIGN", "stiffness": "low"}, "given twice"),
        ({"design": "DESIGN", "device": "linkage", "task": "open", "patient": "passive"}, "design of device='serial'"),
    ],
)
def test_bad_design_files_are_refused(tmp_path, kw, match):
    path = write_design(tmp_path / "d.yaml", "serial", {"stiffness": [300.0, 400.0, 700.0, 900.0]})
    kw = {k: (str(path) if v == "DESIGN" else v) for k, v in kw.items()}
    with pytest.raises(ParameterError, match=match):
        make_env("exo_gym/Sinusoid-v0", **kw)
    (tmp_path / "bad.yaml").write_text("device: serial\nvalues: {stifness: low}\n")
    with pytest.raises(ParameterError, match="stifness"):
        make_env("exo_gym/Sinusoid-v0", design=str(tmp_path / "bad.yaml"))


# ------------------------------------------------------------------------------------------- the study
@pytest.mark.parametrize(
    "over, match",
    [
        ({"variables": {"k1": [500, 500]}}, "low=500 >= high=500"),
        ({"variables": {"k9": [1, 2]}}, "variable 'k9' is unknown for device='serial'"),
        ({"variables": {"R.Ax2": [1, 2]}}, "unknown for device='serial'"),
        ({"objectives": {"tracking": 0, "force": 0, "jrf": 0}}, "all zero"),
        ({"mode": "pareto", "sampler": "cmaes"}, "does not apply to mode='pareto'"),
        ({"tasks": ["exo_gym/SinusoidJoint-v0"]}, "joint-control"),
        ({"env_kwargs": {"stiffness": "low"}}, "env_kwargs 'stiffness' is set by every candidate design"),
        ({"recoveries": [0.15, 0.1500001]}, "distinct"),
        ({"recoveries": ["a"]}, "'recoveries' must be"),
        ({"seed": 2**40}, "'seed' must be an integer in [0, 2**31)"),
    ],
)
def test_bad_configs_exit_2_before_anything_is_written(tmp_path, capsys, over, match):
    cfg = _cfg(tmp_path, **over)
    out = tmp_path / "out"
    assert main(["optimize-design", str(cfg), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1
    assert not out.exists()


def test_study_resumes_and_never_reruns_a_finished_trial(tmp_path):
    import optuna

    cfg = _cfg(tmp_path)
    out = tmp_path / "study"
    optimize_design(cfg, out=out, workers=1, progress=False)
    first = _rows(out)
    assert [r["state"] for r in first] == ["COMPLETE"] * 3
    for name in ("best_design.yaml", "baselines.csv", "summary.md", "convergence.png", "config.yaml", "runs.json"):
        assert (out / name).is_file(), name
    # the optimum is a design file every env takes
    best = make_env("exo_gym/Sinusoid-v0", design=str(out / "best_design.yaml")).unwrapped
    k1 = float(best.sim.model.tendon_stiffness[best.sim.model.tendon("k1").id])
    assert any(math.isclose(k1, float(r["k1"]), rel_tol=1e-5) for r in first)
    # a rerun with the same config finds nothing to do; one more trial appends exactly one
    optimize_design(cfg, out=out, workers=1, progress=False)
    assert _rows(out) == first
    # a run killed with a trial in flight leaves it RUNNING: the next run fails it and queues its parameters
    st = optuna.load_study(study_name="design", storage=f"sqlite:///{out / 'study.db'}")
    cut = st.ask(
        {
            "k1": optuna.distributions.FloatDistribution(100, 2000, log=True),
            "guide_offset_m": optuna.distributions.FloatDistribution(0.002, 0.008),
        }
    )
    optimize_design(cfg, out=out, workers=1, progress=False, trials=4)
    rows = _rows(out)
    assert [r["state"] for r in rows] == ["COMPLETE"] * 3 + ["FAIL", "COMPLETE"]
    assert rows[:3] == first  # finished trials untouched
    assert float(rows[4]["k1"]) == pytest.approx(cut.params["k1"], rel=1e-8)  # the interrupted point, run now
    runs = yaml.safe_load((out / "runs.json").read_text())
    assert [r["new_trials"] for r in runs] == [3, 0, 1] and all(r["ended"] for r in runs)
    # the baselines are scored once and compared in the summary
    text = (out / "summary.md").read_text()
    assert "| 0.5 | high |" in text and "| 0.5 | low |" in text and "optimum better on J" in text
    with open(out / "baselines.csv", newline="") as f:
        base = {r["design"]: r for r in csv.DictReader(f)}
    assert float(base["high"]["weighted"]) == pytest.approx(1.0)  # the reference scores 1
    assert float(base["low"]["tracking"]) < float(base["high"]["tracking"])  # seed 000: the stiffer set tracks worse


def test_a_study_folder_of_another_config_is_refused(tmp_path, capsys):
    out = tmp_path / "study"
    optimize_design(_cfg(tmp_path, trials=1), out=out, workers=1, progress=False)
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    other = _cfg(tmp_path, trials=1, recoveries=[0.15])
    assert main(["optimize-design", str(other), "--out", str(out), "--no-progress"]) == 2
    assert "holds a study of another config" in capsys.readouterr().err
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before
    # a renamed config is the same study (the folder is the study): it resumes, nothing is rerun
    renamed = _cfg(tmp_path, trials=1, name="renamed")
    optimize_design(renamed, out=out, workers=1, progress=False)
    assert [r["state"] for r in _rows(out)] == ["COMPLETE"]
    # the trial count and the name are not part of the hash: extending a study is allowed
    assert config_hash(load_design_config(_cfg(tmp_path, trials=9, description="x"))) == config_hash(
        load_design_config(_cfg(tmp_path, trials=1))
    )


def test_infeasible_candidates_are_recorded_not_crashes(tmp_path):
    """A linkage whose R cannot assemble (A moved 20+ mm off the synthesised design) is infeasible."""
    cfg = _cfg(
        tmp_path,
        device="linkage",
        tasks=["exo_gym/LinkageOpen-v0"],
        controller="pid",
        recoveries=[0.0],
        env_kwargs={"task_kwargs": {"open_s": 0.5, "hold_s": 0.1}},
        variables={"R.Ax2": [-70.0, -60.0]},
        trials=2,
        constraints={"min_clearance_mm": -50.0},
    )
    out = tmp_path / "infeasible"
    optimize_design(cfg, out=out, workers=1, progress=False)
    rows = _rows(out)
    assert [r["state"] for r in rows] == ["COMPLETE"] * 2
    assert all(r["feasible"] == "False" and "cannot assemble" in r["error"] for r in rows)
    assert not (out / "best_design.yaml").exists()
    assert "No feasible design yet" in (out / "summary.md").read_text()


def test_constraints_and_the_weighted_objective():
    cfg = load_design_config_dict({**SMALL, "constraints": {"max_saturation": 0.1}})
    ref = {"0.5": {"tracking": 2.0, "force": 4.0, "jrf": 10.0}}
    # the reference scores 1; halving every metric scores 0.5
    assert weighted_levels(cfg, ref, ref)["0.5"] == pytest.approx(1.0)
    half = {"0.5": {k: v / 2 for k, v in ref["0.5"].items()}}
    assert weighted_levels(cfg, half, ref)["0.5"] == pytest.approx(0.5)
    # only tracking weighted: J = tracking ratio
    cfg1 = {**cfg, "objectives": {"tracking": 1.0, "force": 0.0, "jrf": 0.0}}
    assert weighted_levels(cfg1, {"0.5": {"tracking": 3.0, "force": 99.0, "jrf": 99.0}}, ref)["0.5"] == pytest.approx(1.5)
    ok = {"levels": {"0.5": {**ref["0.5"], "saturation": 0.05}}, "error": None, "unstable": False}
    assert all(c <= 0 for c in constraints_of(cfg, ok).values())
    assert constraints_of(cfg, {**ok, "unstable": True})["stable"] > 0
    assert constraints_of(cfg, {**ok, "levels": {"0.5": {**ref["0.5"], "saturation": 0.2}}})["saturation"] > 0
    assert constraints_of(cfg, {"levels": {}, "error": "does not build", "unstable": False})["stable"] > 0


def test_pareto_front_is_the_non_dominated_set():
    class T:
        def __init__(self, n, v):
            self.number, self.values = n, v

    ts = [T(0, [1, 5, 1]), T(1, [2, 2, 2]), T(2, [3, 3, 3]), T(3, [5, 1, 1]), T(4, [2, 2, 2.5])]
    assert sorted(t.number for t in pareto_front(ts)) == [0, 1, 3]


def load_design_config_dict(d: dict) -> dict:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "c.yaml"
        p.write_text(yaml.safe_dump(d))
        return load_design_config(p)


@pytest.mark.slow
def test_shipped_small_config_on_ray(tmp_path):
    """The shipped small config's first trials on local Ray give the same per-trial results as the pool (a
    result depends only on its design)."""
    from exo_gym.experiments.optimize_design import score_design

    cfg = load_design_config("configs/design_opt_small.yaml")
    out = tmp_path / "ray"
    optimize_design("configs/design_opt_small.yaml", out=out, backend="ray", workers=2, trials=2, progress=False)
    rows = _rows(out)
    assert len(rows) == 2
    core = {k: cfg[k] for k in ("device", "tasks", "env_kwargs", "controller", "recoveries", "seed")}
    again = score_design(core, {k: float(rows[0][k]) for k in cfg["variables"]})
    for r in cfg["recoveries"]:
        assert float(rows[0][f"tracking@{r:g}"]) == pytest.approx(again["levels"][f"{r:g}"]["tracking"], rel=1e-4)


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--trials", "0"], "trials=0"),
        (["--workers", "0"], "workers=0"),
        (["--backend", "slurm"], "backend='slurm'"),
        (["--address", "ray://x:1"], "applies to backend='ray'"),
    ],
)
def test_bad_flags_exit_2_before_anything_is_written(tmp_path, capsys, argv, match):
    out = tmp_path / "out"
    assert main(["optimize-design", str(_cfg(tmp_path)), "--out", str(out), "--no-progress", *argv]) == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1
    assert not out.exists()


def test_missing_and_malformed_configs(tmp_path, capsys):
    assert main(["optimize-design", str(tmp_path / "nope.yaml")]) == 2
    assert "does not exist" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("variables: [1, 2\n")
    assert main(["optimize-design", str(bad)]) == 2
    assert "not valid YAML" in capsys.readouterr().err
    bad.write_text(yaml.safe_dump({**SMALL, "colour": "red"}))
    assert main(["optimize-design", str(bad)]) == 2
    assert "unknown keys ['colour']" in capsys.readouterr().err
