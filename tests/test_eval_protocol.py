"""The fair-comparison protocol of ``exo-gym evaluate`` (issue 29): tiers on every row, the reserve check, held-out
patients from a seeded population, interaction forces and misalignment."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from exo_gym import metrics as M
from exo_gym.errors import ParameterError
from exo_gym.experiments.evaluate import check_reserves, evaluate, format_actuators, format_table
from exo_gym.population import SPLIT_OFFSET, SPLIT_SIZE, Population, get_population, patient_env_kwargs
from exo_gym.variability import IMPAIRMENT_RANGES

from conftest import run_cli

SHORT = {"task_kwargs": {"duration_s": 0.3}}


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# ---------------------------------------------------------------- tiers


def test_tier_column_in_every_csv_and_the_table(tmp_path):
    res = evaluate(controllers=("pid", "none", "cmc_oracle"), recoveries=(0.5,), out=tmp_path, env_kwargs=SHORT, progress=False)
    for name in ("metrics.csv", "actuators.csv"):
        tiers = {r["controller"]: r["tier"] for r in _rows(tmp_path / name)}
        assert tiers == {"pid": "deployable", "none": "deployable", "cmc_oracle": "analysis"}, name
    table = format_table(res.metrics)
    lines = table.splitlines()
    head = next(i for i, ln in enumerate(lines) if "analysis (oracle) reference" in ln)
    assert all(ln.startswith(("pid", "none")) for ln in lines[1:head])  # deployable rows first
    assert all(ln.startswith("cmc_oracle") for ln in lines[head + 1 : head + 4])
    assert "analysis (oracle) reference" in format_actuators(res.actuators)
    assert res.tiers == {"pid": "deployable", "none": "deployable", "cmc_oracle": "analysis"}


def test_linkage_csv_has_the_tier(tmp_path):
    evaluate(
        env_id="exo_gym/LinkageOpen-v0",
        controllers=("none",),
        recoveries=(0.5,),
        out=tmp_path,
        env_kwargs={"task_kwargs": {"open_s": 0.3, "hold_s": 0.1}},
        progress=False,
    )
    rows = _rows(tmp_path / "linkage.csv")
    assert rows and rows[0]["tier"] == "deployable" and "patients" in rows[0]


def test_reserves_in_a_deployable_row_are_refused():
    row = {"controller": "mine", "tier": "deployable", "joint": "mcp", "recovery": 0.5, "reserve_rms_nm": 0.0}
    check_reserves(row)  # no reserves: fine
    check_reserves({**row, "tier": "analysis", "reserve_rms_nm": 1.0})  # an oracle may
    with pytest.raises(ParameterError, match="controller='mine' is deployable but applied reserve torques"):
        check_reserves({**row, "exo_reserve_rms_nm": 0.01})
    check_reserves({**row, "reserve_rms_nm": math.nan})


class _Cheater:
    """Claims to be deployable but tries to apply reserve torques."""

    name = "cheater"

    def reset(self, env):
        pass

    def act(self, obs, env):
        env.set_reserves(np.full(6, 0.01))
        return env.passive_action()


def test_a_deployable_controller_cannot_apply_reserves(tmp_path):
    from exo_gym.view import TierError

    with pytest.raises(TierError, match="'set_reserves' is plant state: a deployable controller sees only the device's view"):
        evaluate(controllers=(_Cheater(),), recoveries=(0.5,), out=tmp_path, env_kwargs=SHORT, progress=False)
    assert not (tmp_path / "metrics.csv").exists()  # no row was written


def test_tier_deployable_refuses_the_oracle():
    with pytest.raises(ParameterError, match="controller='cmc_oracle' is an analysis \\(oracle\\) controller; --tier deployable"):
        evaluate(controllers=("pid", "cmc_oracle"), recoveries=(0.5,), env_kwargs=SHORT, progress=False, tier="deployable")


# ---------------------------------------------------------------- population


def test_population_splits_are_disjoint_deterministic_and_in_range():
    pop = Population()
    train = {pop.patient_seed("train", i) for i in range(200)} | {pop.patient_seed("train", SPLIT_SIZE - 1)}
    tune = {pop.patient_seed("tune", i) for i in range(200)} | {pop.patient_seed("tune", SPLIT_SIZE - 1)}
    ev = {pop.patient_seed("eval", i) for i in range(200)} | {pop.patient_seed("eval", SPLIT_SIZE - 1)}
    assert not (train & ev) and not (tune & ev) and not (train & tune)
    assert pop.patient_seed("eval", 3) == SPLIT_OFFSET["eval"] + 3
    assert pop.patient("eval", 7) == Population().patient("eval", 7)  # the same patient every time
    assert pop.patient("eval", 7) != pop.patient("eval", 8)
    assert Population(seed=1).patient("eval", 7) != pop.patient("eval", 7)
    pts = pop.patients("eval", 200)
    for k in ("weakness", "hypertonia", "spasticity"):
        lo, hi = getattr(pop, k)
        assert IMPAIRMENT_RANGES[k][0] <= lo and hi <= IMPAIRMENT_RANGES[k][1]
        assert all(lo <= getattr(p, k) <= hi for p in pts)
    assert {p.subject for p in pts} == {"TH1", "TH2"}
    assert set(patient_env_kwargs(0)) == {"subject", "weakness", "hypertonia", "spasticity"}
    assert Population(recovery=(0.1, 0.9)).patient("train", 0).env_kwargs(recovery=True)["recovery"] <= 0.9


@pytest.mark.parametrize(
    "make, needle",
    [
        (lambda: Population().patient_seed("eval", SPLIT_SIZE), f"patient={SPLIT_SIZE} is out of range"),
        (lambda: Population().patient_seed("test", 0), "split='test'"),
        (lambda: Population().patient("eval", -1), "patient=-1"),
        (lambda: Population(weakness=(0.0, 1.5)), "weakness="),
        (lambda: Population(hypertonia=(3.0, 1.0)), "hypertonia="),
        (lambda: Population(subjects=("TH9",)), "subjects="),
        (lambda: get_population("nope"), "population='nope'"),
    ],
)
def test_population_refuses_bad_input_by_name(make, needle):
    with pytest.raises(ParameterError, match=needle.replace("(", "\\(").replace(")", "\\)")):
        make()


def test_evaluate_with_patients_records_them(tmp_path):
    res = evaluate(controllers=("none",), recoveries=(0.5,), out=tmp_path, env_kwargs=SHORT, progress=False, patients=2)
    rows = _rows(tmp_path / "metrics.csv")
    assert {r["patients"] for r in rows} == {"2"} and {r["patient_split"] for r in rows} == {"eval"}
    for k in ("rmse_deg_ci95", "jrf_rms_n_ci95", "interaction_peak_n_ci95", "interaction_rms_n_ci95"):
        assert all(math.isfinite(float(r[k])) for r in rows), k  # a CI over the two patients
    assert {r["patients"] for r in _rows(tmp_path / "actuators.csv")} == {"2"}
    doc = json.loads((tmp_path / "population.json").read_text())
    assert doc["patient_split"] == "eval" and [p["seed"] for p in doc["patient"]] == [
        SPLIT_OFFSET["eval"],
        SPLIT_OFFSET["eval"] + 1,
    ]
    assert [p["seed"] for p in res.patients] == [p["seed"] for p in doc["patient"]]
    assert "held-out patients" in format_table(res.metrics)


def test_evaluate_patients_refuses_bad_input():
    with pytest.raises(ParameterError, match="patients=-1"):
        evaluate(controllers=("none",), recoveries=(0.5,), patients=-1, progress=False)
    with pytest.raises(ParameterError, match="population='nope'"):
        evaluate(controllers=("none",), recoveries=(0.5,), patients=1, population="nope", progress=False)
    with pytest.raises(ParameterError, match="weakness=0.2, which the patients draw"):
        evaluate(controllers=("none",), recoveries=(0.5,), patients=1, env_kwargs={"weakness": 0.2}, progress=False)


def test_patients_of_another_hand_keep_the_nominal_subject(tmp_path):
    evaluate(controllers=("none",), recoveries=(0.5,), out=tmp_path, env_kwargs=SHORT, progress=False, patients=4)
    assert {p["subject"] for p in json.loads((tmp_path / "population.json").read_text())["patient"]} == {"TH1", "TH2"}


# ---------------------------------------------------------------- interaction


def test_interaction_metrics_on_analytic_signals():
    t = np.linspace(0, 1, 1001)
    f = np.stack([3.0 * np.sin(2 * np.pi * t), -5.0 * np.ones_like(t)], axis=1)  # (T, 2)
    assert M.interaction_peak_n(f) == pytest.approx(5.0)  # |F| of the signed strap
    # mean of sin^2 over whole periods is 1/2: RMS over both attachments = sqrt((9/2 + 25) / 2)
    assert M.interaction_rms_n(f[:-1]) == pytest.approx(math.sqrt((4.5 + 25.0) / 2), rel=1e-3)
    assert math.isnan(M.interaction_peak_n(np.zeros((10, 0)))) and math.isnan(M.interaction_rms_n(np.zeros((10, 0))))
    with pytest.raises(ValueError, match="f: expected shape \\(T, K\\)"):
        M.interaction_peak_n(np.zeros(10))


def test_misalignment_is_zero_when_the_device_kinematics_is_the_truth():
    t = np.linspace(0, 2, 201)[:, None]
    q = np.radians(30.0) * np.sin(2 * np.pi * t + np.arange(3))
    assert np.allclose(M.misalignment_rms_deg(q, q), 0.0)
    # a constant 2 deg offset at PIP only: RMS 2 deg there
    off = q + np.radians([0.0, 2.0, 0.0])
    assert np.allclose(M.misalignment_rms_deg(off, q), [0.0, 2.0, 0.0])
    nan = np.full_like(q, np.nan)  # device none: no kinematics
    assert np.all(np.isnan(M.misalignment_rms_deg(nan, q)))


def test_rollout_records_interaction_and_misalignment():
    from exo_gym.controllers import make_controller
    from exo_gym.registry import make_env
    from exo_gym.rollout import rollout

    env = make_env("exo_gym/Sinusoid-v0", recovery=0.5, **SHORT)
    ro = rollout(env, make_controller("pid", env), seed=0)
    assert ro.interaction.shape == (ro.n, 3) and np.all(np.isfinite(ro.interaction))  # the serial's straps k2-k4
    assert ro.misalignment.shape == (ro.n, 3) and np.all(np.isfinite(ro.misalignment))
    bare = make_env("exo_gym/Sinusoid-v0", recovery=0.5, device="none", **SHORT)
    ro0 = rollout(bare, make_controller("none", bare), seed=0)
    assert ro0.interaction.shape == (ro0.n, 0) and np.all(np.isnan(ro0.misalignment))


def test_interaction_columns_nan_without_a_device(tmp_path):
    evaluate(controllers=("none",), recoveries=(0.5,), out=tmp_path, env_kwargs={**SHORT, "device": "none"}, progress=False)
    for r in _rows(tmp_path / "metrics.csv"):
        assert r["interaction_peak_n"] == "nan" and r["misalignment_rms_deg"] == "nan"


# ---------------------------------------------------------------- CLI


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--patients", "-1"], "patients=-1"),
        (["--population", "nope"], "population='nope'"),
        (["--tier", "deployable", "--controller", "pid", "--controller", "cmc_oracle"], "controller='cmc_oracle' is an analysis"),
        (["--tier", "bogus"], "--tier"),
    ],
)
def test_cli_bad_protocol_input_exits_2(argv, needle, tmp_path):
    p = run_cli(["evaluate", *argv, "--out", str(tmp_path / "o")])
    assert p.returncode == 2 and p.stderr.startswith("exo-gym: error: ") and p.stderr.count("\n") == 1, p.stderr
    assert needle in p.stderr
    assert not (tmp_path / "o").exists()


def test_report_marks_the_oracle_and_plots_the_interaction(tmp_path):
    from exo_gym.experiments.report import evaluate_report

    res = evaluate(controllers=("cmc_oracle", "pid"), recoveries=(0.5,), env_kwargs=SHORT, progress=False, patients=2)
    pngs = evaluate_report(res, tmp_path)
    assert (tmp_path / "interaction.png") in pngs and (tmp_path / "interaction.png").stat().st_size > 0
    md = (tmp_path / "summary.md").read_text()
    assert "not a controller a device could run" in md and "cmc_oracle (analysis: oracle)" in md
    assert "held-out patients" in md and "interaction peak [N]" in md
    # the deployable row comes first in the summary's interaction table although the oracle was given first
    assert md.index("| pid |") < md.index("| cmc_oracle (analysis: oracle) |")


def test_the_default_comparison_is_deployable_first_then_the_labelled_references():
    from exo_gym.commands import evaluate_defaults
    from exo_gym.controllers import make_controller
    from exo_gym.experiments.evaluate import controller_tier
    from exo_gym.registry import make_env

    ctrls, notes = evaluate_defaults("exo_gym/Sinusoid-v0")
    assert ctrls[:2] == ("pid", "cmc") and "none" in ctrls and "cmc_oracle" in ctrls
    env = make_env("exo_gym/Sinusoid-v0", **SHORT)
    tiers = [controller_tier(make_controller(c, env), env) for c in ctrls]
    n_dep = tiers.count("deployable")
    assert n_dep >= 3 and tiers == ["deployable"] * n_dep + ["analysis"] * (len(ctrls) - n_dep)  # deployable first
    # the shipped agent (full state, over the oracle) is a labelled reference, and the note says so
    assert any("ppo_residual_sinusoid" in c for c in ctrls[n_dep:])
    assert notes and all("analysis agent" in n for n in notes)


def test_a_residual_agent_takes_its_tier_from_its_training():
    from exo_gym.commands import AGENTS_DIR, agent_base_tier, agent_tier
    from exo_gym.controllers import make_controller
    from exo_gym.experiments.evaluate import controller_tier
    from exo_gym.registry import make_env

    agent = AGENTS_DIR / "ppo_residual_sinusoid"  # trained on the full state, residual over the oracle CMC
    env = make_env("exo_gym/Sinusoid-v0", **SHORT)
    assert agent_base_tier(str(agent)) == "analysis" and agent_tier(str(agent)) == "analysis"
    assert controller_tier(make_controller(str(agent), env), env) == "analysis"
    lk = AGENTS_DIR / "ppo_residual_linkage_open"  # over the deployable linkage pid, but on the full state
    assert agent_base_tier(str(lk)) == "deployable" and agent_tier(str(lk)) == "analysis"
