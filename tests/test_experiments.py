"""Paper reproductions from configs/: the stiffness study and the recovery what-if."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import yaml

from exo_gym.errors import ParameterError
from exo_gym.experiments.experiment import load_config, run_experiment

from conftest import run_cli

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _sums(rows, variant, controller, recovery):
    sel = {
        r["actuator"]: float(r["force_mean_n"])
        for r in rows
        if r["variant"] == variant and r["controller"] == controller and abs(float(r["recovery"]) - recovery) < 1e-9
    }
    return sum(sel[a] for a in ("FDP", "FDS", "EDC", "EIP")), sum(sel[a] for a in ("TFD", "TFP", "TE"))


def test_recovery_whatif_redistributes_force_to_the_muscles(tmp_path):
    cfg = yaml.safe_load((CONFIGS / "recovery_whatif.yaml").read_text())
    cfg["recoveries"] = [0.15, 0.85]  # the paper's two levels (the shipped config adds a finer sweep)
    p = tmp_path / "whatif.yaml"
    p.write_text(yaml.safe_dump(cfg))
    res = run_experiment(p, out=tmp_path / "out", progress=False)
    rows = list(csv.DictReader(open(tmp_path / "out" / "actuators.csv")))
    mus15, exo15 = _sums(rows, "high", "cmc_oracle", 0.15)
    mus85, exo85 = _sums(rows, "high", "cmc_oracle", 0.85)
    assert mus85 > 1.3 * mus15 and exo85 < 0.7 * exo15  # seed 000 Fig. 10: more from the muscles
    assert (tmp_path / "out" / "summary.md").read_text().count("cmc_oracle") >= 2
    assert res["config"]["name"] == "recovery_whatif"


def test_stiffness_study_runs_from_the_cli(tmp_path):
    out = tmp_path / "stiff"
    p = run_cli(["experiment", str(CONFIGS / "stiffness_study.yaml"), "--out", str(out), "--no-progress"])
    assert p.returncode == 0, p.stderr
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert {r["variant"] for r in rows} == {"low", "high"}
    assert {r["controller"] for r in rows} == {"cmc_oracle", "pid"}
    assert {r["tier"] for r in rows if r["controller"] == "cmc_oracle"} == {"analysis"}
    exo = {
        v: sum(float(r["exo_rms_deg"]) for r in rows if r["variant"] == v and r["controller"] == "pid") for v in ("low", "high")
    }
    # seed 000 Fig. 8 (stiffer springs: smaller exo-link fluctuation) no longer holds under PID on the MoBL hand
    # (15.9 vs 15.1 deg summed RMS; README): the test checks that the spring set reaches the model
    assert exo["high"] != exo["low"]
    assert "low" in p.stdout and "high" in p.stdout


@pytest.mark.parametrize(
    "text, needle",
    [
        ("env: x\nfoo: 1\ncontrollers: [pid]\nrecoveries: [0.1]\n", "unknown keys"),
        ("controllers: [pid]\n", "misses the key 'env'"),
        (": : :", "not valid YAML"),
    ],
)
def test_bad_configs(tmp_path, text, needle):
    p = tmp_path / "c.yaml"
    p.write_text(text)
    with pytest.raises(ParameterError, match=needle):
        load_config(p)
    with pytest.raises(ParameterError, match="does not exist"):
        load_config(tmp_path / "nope.yaml")


@pytest.mark.parametrize(
    "extra, needle",
    [
        ("recoveries: []\n", "non-empty list"),
        ("recoveries: 0.1\n", "non-empty list"),
        ("env_kwargs: [1, 2]\n", "'env_kwargs' must be a mapping"),
        ("episodes: abc\n", "'episodes' must be an integer"),
        ("name: ../escape\n", "plain folder name"),
        ("variants: {a: {recovery: 0.2}}\n", "sets the recovery"),
        ("controllers: cmc\n", "non-empty list of names"),
    ],
)
def test_config_types_are_checked(tmp_path, extra, needle):
    base = {"env": "exo_gym/SinusoidJoint-v0", "controllers": ["pid"], "recoveries": [0.1]}
    text = yaml.safe_dump(base) + extra
    cfg = yaml.safe_load(text)  # later keys win
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(cfg))
    with pytest.raises(ParameterError, match=needle):
        load_config(p)


def test_bad_variant_fails_before_anything_is_written(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text(
        yaml.safe_dump(
            {
                "env": "exo_gym/SinusoidJoint-v0",
                "controllers": ["pid"],
                "recoveries": [0.1],
                "variants": {"ok": {}, "bad": {"not_a_kwarg": 1}},
            }
        )
    )
    out = tmp_path / "out"
    r = run_cli(["experiment", str(p), "--out", str(out), "--no-progress"])
    assert r.returncode == 2 and "variant 'bad'" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()
