"""The exo-gym command: evaluate writes the contract CSVs; bad input is one line and exit 2."""

from __future__ import annotations

import csv
import subprocess
import sys

import pytest

from exo_gym.cli import main

from conftest import run_cli

METRIC_COLS = {"controller", "recovery", "joint", "rmse_deg", "max_error_deg", "overshoot_pct", "jrf_peak_n", "jrf_rms_n"}
ACT_COLS = {"controller", "recovery", "actuator", "force_mean_n", "force_peak_n", "excitation_mean"}


@pytest.mark.smoke
def test_evaluate_writes_contract_csvs(tmp_path, capsys):
    rc = main(
        [
            "evaluate",
            "--episodes",
            "1",
            "--controller",
            "pid",
            "--controller",
            "none",
            "--recovery",
            "0.15",
            "--recovery",
            "0.85",
            "--out",
            str(tmp_path),
            "--no-progress",
        ]
    )
    assert rc == 0
    rows = list(csv.DictReader(open(tmp_path / "metrics.csv")))
    assert METRIC_COLS <= set(rows[0])
    assert len(rows) == 2 * 2 * 3
    assert {r["joint"] for r in rows} == {"mcp", "pip", "dip"}
    arows = list(csv.DictReader(open(tmp_path / "actuators.csv")))
    assert ACT_COLS <= set(arows[0])
    assert {r["actuator"] for r in arows} == {"FDS", "FDP", "EDC", "EIP", "RI", "LU", "UI", "TFD", "TFP", "TE"}
    assert len(arows) == 2 * 2 * 10
    # the printed table carries the same numbers as the CSV
    out = capsys.readouterr().out
    first = rows[0]
    assert f"{float(first['rmse_deg']):.2f}" in out


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["evaluate", "--recovery", "1.5"], "recovery=1.5"),
        (["evaluate", "--controller", "mpc"], "controller='mpc'"),
        (["evaluate", "--env", "exo_gym/Nope-v0"], "env='exo_gym/Nope-v0'"),
        (["evaluate", "--stiffness", "1,2,-3,4"], "stiffness[2]"),
        (["evaluate", "--subject", "TH7"], "subject='TH7'"),
        (["evaluate", "--recovery", "abc"], "invalid float value"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, needle, tmp_path):
    p = run_cli([*argv, "--out", str(tmp_path)])
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith("exo-gym: error:") and needle in lines[0]
    assert "Traceback" not in p.stderr


def test_envs_lists_every_registered_env(capsys):
    assert main(["envs"]) == 0
    out = capsys.readouterr().out
    for name in ("Sinusoid-v0", "OpenClose-v0", "StepHold-v0", "SinusoidJoint-v0"):
        assert f"exo_gym/{name}" in out
    assert "recovery" in out and "stiffness" in out


def test_help_is_fast_and_lazy():
    # the CLI front end must not load the physics engine (or anything heavy) before a command needs it
    code = "import sys, exo_gym.cli; exo_gym.cli._parser(); print(sorted(m for m in ('mujoco', 'scipy', 'torch') if m in sys.modules))"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.stdout.strip() == "[]", p.stdout + p.stderr


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["evaluate", "--seed", "-1"], "seed=-1"),
        (["evaluate", "--episodes", "0"], "episodes=0"),
        (["bench", "--steps", "0"], "steps=0"),
        (["bench", "--myosuite-python", "/no/such/python"], "myosuite_python='/no/such/python' is not an executable"),
        (["bench", "--myosuite-python", "README.md"], "myosuite_python='README.md' is not an executable"),
    ],
)
def test_more_bad_input(argv, needle, tmp_path):
    p = run_cli([*argv] + (["--out", str(tmp_path / "o")] if argv[0] == "evaluate" else []))
    assert p.returncode == 2 and needle in p.stderr and "Traceback" not in p.stderr


def test_unwritable_out_is_a_clear_error(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    p = run_cli(["evaluate", "--out", str(f), "--recovery", "0.5"])
    assert p.returncode == 2 and "cannot be written" in p.stderr and "Traceback" not in p.stderr


def _agents_for(env_id):
    import yaml

    from exo_gym.commands import AGENTS_DIR

    return [str(c.parent) for c in sorted(AGENTS_DIR.glob("*/config.yaml")) if yaml.safe_load(c.read_text()).get("env") == env_id]


def test_default_controllers_include_cmc_and_the_shipped_agent():
    from exo_gym.commands import default_controllers

    d = default_controllers("exo_gym/Sinusoid-v0")
    assert d[:2] == ("pid", "cmc") and d[-2:] == ("none", "cmc_oracle")
    mine = _agents_for("exo_gym/Sinusoid-v0")
    assert all(a in d for a in mine)
    assert not set(mine) & set(default_controllers("exo_gym/SinusoidJoint-v0"))  # trained on another env
    # same id and spaces, another hand than it was trained on: not offered (the obs/action shapes are equal)
    assert not set(mine) & set(default_controllers("exo_gym/Sinusoid-v0", {"hand": "parametric"}))
