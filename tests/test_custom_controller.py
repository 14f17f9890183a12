"""Bring-your-own controllers: ``module:Class`` / ``file.py:Class`` on the CLI and in configs, objects in the APIs,
and the README's complete example, run as it is printed."""

from __future__ import annotations

import csv
import re
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from exo_gym.cli import main

ROOT = Path(__file__).resolve().parents[1]


def readme_example() -> str:
    text = (ROOT / "README.md").read_text()
    m = re.search(r"<!-- example: custom controller -->\n```python\n(.*?)```", text, re.S)
    assert m, "the README's custom-controller example is missing"
    return m.group(1)


@pytest.fixture
def my_ctl(tmp_path) -> Path:
    p = tmp_path / "my_ctl.py"
    p.write_text(readme_example())
    return p


def _rmse(path: Path) -> dict[str, float]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    out: dict[str, list[float]] = {}
    for r in rows:
        out.setdefault(r["controller"], []).append(float(r["rmse_deg"]))
    return {k: float(np.mean(v)) for k, v in out.items()}


def test_readme_example_runs_from_its_file_in_evaluate(my_ctl, tmp_path):
    """The example is a real controller: at recovery 0 (no voluntary help) it tracks better than the passive
    device, and its rows carry its name."""
    out = tmp_path / "eval"
    rc = main(
        [
            "evaluate",
            "--controller",
            f"{my_ctl}:FlexExtP",
            "--controller",
            "none",
            "--recovery",
            "0",
            "--episodes",
            "1",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert rc == 0
    rmse = _rmse(out / "metrics.csv")
    assert set(rmse) == {"flex_ext_p", "none"}
    assert rmse["flex_ext_p"] < 0.8 * rmse["none"]


def test_controller_objects_and_module_paths_in_the_api(my_ctl, tmp_path, monkeypatch):
    from exo_gym.experiments.evaluate import evaluate

    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop("my_ctl", None)
    import my_ctl as mod

    res_obj = evaluate(controllers=("pid", mod.FlexExtP()), recoveries=(0.15,), progress=False)
    res_mod = evaluate(controllers=("my_ctl:FlexExtP",), recoveries=(0.15,), progress=False)
    a = [r for r in res_obj.metrics if r["controller"] == "flex_ext_p"]
    b = [r for r in res_mod.metrics if r["controller"] == "flex_ext_p"]
    assert len(a) == 3 and [r["rmse_deg"] for r in a] == [r["rmse_deg"] for r in b]  # the same controller, run twice
    assert {r["controller"] for r in res_obj.metrics} == {"pid", "flex_ext_p"}


def test_controller_objects_in_the_sweep_api(my_ctl, tmp_path, monkeypatch):
    """An object goes to the pool's workers pickled; its rows equal the same class run from its file spec."""
    from exo_gym.experiments.sweep import run_sweep

    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop("my_ctl", None)
    import my_ctl as mod

    cfg = tmp_path / "sweep.yaml"
    cfg.write_text(
        yaml.safe_dump(
            {
                "name": "obj",
                "env": "exo_gym/Sinusoid-v0",
                "controllers": ["none"],
                "recoveries": [0.15],
                "env_kwargs": {"task_kwargs": {"duration_s": 1.0}},
            }
        )
    )
    a = run_sweep(cfg, out=tmp_path / "obj", workers=1, progress=False, controllers=[mod.FlexExtP(), "pid"])
    b = run_sweep(cfg, out=tmp_path / "spec", workers=1, progress=False, controllers=[f"{my_ctl}:FlexExtP"])
    ra, rb = (list(csv.DictReader(open(p))) for p in (a, b))
    assert {r["controller"] for r in ra} == {"flex_ext_p", "pid"}
    assert sorted(r["rmse_deg"] for r in ra if r["controller"] == "flex_ext_p") == sorted(r["rmse_deg"] for r in rb)


def test_custom_controller_in_a_sweep(my_ctl, tmp_path):
    from exo_gym.experiments.sweep import run_sweep

    cfg = tmp_path / "sweep.yaml"
    cfg.write_text(
        yaml.safe_dump(
            {
                "name": "own",
                "env": "exo_gym/Sinusoid-v0",
                "controllers": [f"{my_ctl}:FlexExtP"],
                "recoveries": [0.15],
                "env_kwargs": {"task_kwargs": {"duration_s": 1.0}},
            }
        )
    )
    res = run_sweep(cfg, out=tmp_path / "sw", workers=1, progress=False)
    with open(res, newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["controller"] for r in rows] == ["flex_ext_p"] * 3


BAD = {
    "import": ("import not_a_real_package_xyz\n", "cannot import"),
    "not_a_controller": ("class C:\n    name = 'c'\n    def act(self, obs, env):\n        return obs\n", "is not a controller"),
    "shape": (
        "import numpy as np\nclass C:\n    name = 'c'\n    def reset(self, env):\n        pass\n"
        "    def act(self, obs, env):\n        return np.zeros(7)\n",
        "returns actions of shape (7,)",
    ),
    "nan": (
        "import numpy as np\nclass C:\n    name = 'c'\n    def reset(self, env):\n        pass\n"
        "    def act(self, obs, env):\n        return np.full(3, np.nan)\n",
        "non-finite action",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_controllers_are_one_line_and_write_nothing(tmp_path, capsys, case):
    src, match = BAD[case]
    f = tmp_path / "bad_ctl.py"
    f.write_text(src)
    out = tmp_path / "out"
    rc = main(["evaluate", "--controller", f"{f}:C", "--recovery", "0.15", "--episodes", "1", "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and match in err and err.count("\n") == 1, err
    assert not out.exists()


def test_missing_file_and_class_are_named(tmp_path, capsys):
    f = tmp_path / "ok.py"
    f.write_text("class A:\n    pass\n")
    for spec, match in ((f"{tmp_path / 'nope.py'}:C", "does not exist"), (f"{f}:Missing", "has no attribute 'Missing'")):
        assert main(["evaluate", "--controller", spec, "--recovery", "0.15", "--no-progress"]) == 2
        assert match in capsys.readouterr().err


def test_sweep_env_kwargs_on_the_command_line(tmp_path, capsys):
    cfg = tmp_path / "sweep.yaml"
    cfg.write_text(
        yaml.safe_dump(
            {
                "name": "kw",
                "env": "exo_gym/Sinusoid-v0",
                "controllers": ["none"],
                "recoveries": [0.5],
                "grid": {"stiffness": ["low"]},
                "env_kwargs": {"task_kwargs": {"duration_s": 0.5}},
            }
        )
    )
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "a"), "--env-kwargs", "stiffness=high", "--no-progress"]) == 2
    assert "is swept by the config" in capsys.readouterr().err
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "b"), "--workers", "1", "--no-progress"]) == 0
    assert (
        main(["sweep", str(cfg), "--out", str(tmp_path / "c"), "--workers", "1", "--no-progress", "--env-kwargs", "hypertonia=8"])
        == 0
    )
    rows = {k: list(csv.DictReader(open(tmp_path / k / "results.csv"))) for k in "bc"}
    assert [r["rmse_deg"] for r in rows["b"]] != [r["rmse_deg"] for r in rows["c"]]  # the keyword reached the env
    # the same folder with other --env-kwargs is another sweep: refused, not mixed
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "c"), "--workers", "1", "--no-progress"]) == 2
