"""Sweeps: resume after an interruption, Ray vs the process pool, and the reports' plots."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from exo_gym.errors import ParameterError
from exo_gym.experiments.sweep import cells, load_sweep, run_sweep, sorted_rows

TINY = {
    "name": "tiny",
    "env": "exo_gym/Sinusoid-v0",
    "controllers": ["pid", "none"],
    "recoveries": [0.15, 0.85],
    "seeds": [0],
    "grid": {"stiffness": ["low", "high"]},
}


@pytest.fixture
def tiny(tmp_path):
    p = tmp_path / "tiny.yaml"
    p.write_text(yaml.safe_dump(TINY))
    return p


def _png_ok(path: Path) -> bool:
    import matplotlib.image as mpimg

    img = mpimg.imread(path)
    return path.stat().st_size > 5000 and img.std() > 0.01


def test_interrupted_sweep_resumes_to_the_same_results(tiny, tmp_path):
    full = run_sweep(tiny, out=tmp_path / "full", workers=2, progress=False)
    part = tmp_path / "part"
    run_sweep(tiny, out=part, workers=2, progress=False, max_cells=3)  # stopped after 3 of 8 cells
    res = part / "results.csv"
    lines = res.read_text().splitlines(keepends=True)
    res.write_text("".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])  # killed mid-write
    run_sweep(tiny, out=part, workers=2, progress=False)  # run again: completes the rest
    a, b = sorted_rows(full), sorted_rows(res)
    assert len(a) == len(cells(load_sweep(tiny))) * 3 == len(b)
    assert a == b


@pytest.mark.slow  # starts a local Ray (15-55 s); the process pool is tested in the fast tier
def test_ray_backend_gives_the_pool_results(tiny, tmp_path):
    pytest.importorskip("ray")
    pool = run_sweep(tiny, out=tmp_path / "pool", workers=2, progress=False)
    ray = run_sweep(tiny, out=tmp_path / "ray", backend="ray", progress=False)
    assert sorted_rows(pool) == sorted_rows(ray)


def test_sweep_cli_writes_plots(tiny, tmp_path):
    out = tmp_path / "cli"
    p = subprocess.run(
        [sys.executable, "-m", "exo_gym", "sweep", str(tiny), "--out", str(out), "--no-progress"], capture_output=True, text=True
    )
    assert p.returncode == 0, p.stderr
    assert _png_ok(out / "sweep_stiffness.png") and (out / "summary.md").read_text().count("png") == 1


def test_evaluate_writes_summary_and_plots(tmp_path):
    out = tmp_path / "ev"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "exo_gym",
            "evaluate",
            "--episodes",
            "1",
            "--controller",
            "pid",
            "--recovery",
            "0.15",
            "--recovery",
            "0.85",
            "--out",
            str(out),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stderr
    for name in ("tracking.png", "jrf.png", "forces.png"):
        assert _png_ok(out / name), name
    assert "tracking.png" in (out / "summary.md").read_text()


@pytest.mark.parametrize(
    "patch, needle",
    [
        ({"grid": {"stiffness": "low"}}, "'grid' must map"),
        ({"seeds": [-1]}, "'seeds'"),
        ({"grid": {"recovery": [0.1]}}, "recoveries"),
        ({"controllers": []}, "'controllers'"),
        ({"recoveries": [0.5, 0.5]}, "duplicate"),
        ({"recoveries": [0.5, 2.0]}, "recovery=2.0"),
        ({"grid": {"stiffness": ["low", "low"]}}, "duplicate"),
    ],
)
def test_bad_sweep_configs(tmp_path, patch, needle):
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump({**TINY, **patch}))
    with pytest.raises(ParameterError, match=needle):
        load_sweep(p)


def test_sweep_refuses_another_sweeps_results_and_unknown_envs(tiny, tmp_path):
    out = tmp_path / "o"
    run_sweep(tiny, out=out, workers=2, progress=False, max_cells=1)
    other = tmp_path / "other.yaml"
    other.write_text(yaml.safe_dump({**TINY, "grid": {"subject": ["TH1", "TH2"]}}))
    with pytest.raises(ParameterError, match="another sweep"):
        run_sweep(other, out=out, progress=False)
    bad = tmp_path / "bad_env.yaml"
    bad.write_text(yaml.safe_dump({**TINY, "env": "exo_gym/Nope-v0"}))
    with pytest.raises(ParameterError, match="env='exo_gym/Nope-v0' is unknown"):
        run_sweep(bad, out=tmp_path / "b", progress=False)


def test_a_sweep_folder_from_an_older_version_is_named_as_such(tiny, tmp_path):
    """Same config, other columns (a results.csv written before a column was added): the message says so."""
    from exo_gym.experiments.sweep import _columns, fingerprint

    cfg = load_sweep(tiny)
    out = tmp_path / "o"
    out.mkdir()
    (out / "config.yaml").write_text(yaml.safe_dump({**cfg, "fingerprint": fingerprint(cfg)}, sort_keys=False))
    (out / "results.csv").write_text(",".join(c for c in _columns(cfg) if c != "outside_envelope") + "\n")
    with pytest.raises(ParameterError, match="older exo_gym"):
        run_sweep(tiny, out=out, workers=1, progress=False)
