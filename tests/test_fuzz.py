"""A bounded, seeded fuzz campaign (issue 16): env kwargs, actions and CLI flags drawn from valid and invalid
values, and (issue 30) the CLI's file arguments given missing, wrong-kind and list-shaped files. Every outcome
must be a success or a ``ParameterError`` (the CLI: exit 0 or 2 with one line), never another exception. ~50 s
on one core."""

from __future__ import annotations

import math
import os
import random
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import exo_gym  # noqa: F401
from exo_gym.cli import main
from exo_gym.errors import ParameterError

BAD = [None, True, "x", "0.5", -1, 0, 1e9, math.nan, math.inf, -math.inf, [], [1, 2], {"a": 1}, 1j, b"\xff"]
GOOD = {
    "recovery": [0.0, 0.5, 1.0],
    "weakness": [0.0, 0.3],
    "hypertonia": [1.0, 4.0],
    "spasticity": [0.0, 2.0],
    "stiffness": ["low", "high", (500.0, 500.0, 500.0, 500.0)],
    "subject": ["TH1", "TH2"],
    "finger": ["index"],
    "hand": ["mobl", "parametric"],
    "patient": ["voluntary", "passive"],
    "control_dt": [0.01, 0.02],
    "timestep": [0.001, 0.0005],
    "w_track": [1.0],
    "w_effort": [0.05],
    "w_jrf": [0.0],
    "width": [64],
    "height": [48],
    "preview_s": [(0.05,), ()],
    "device": ["serial", "none"],
    "muscles": [None],
}


def _value(rng: random.Random, key: str):
    return rng.choice(BAD) if rng.random() < 0.5 else rng.choice(GOOD[key])


def test_env_kwargs_fuzz_gives_an_env_or_a_parameter_error():
    rng = random.Random(0)
    made = refused = 0
    for _ in range(200):
        keys = rng.sample(sorted(GOOD), rng.randint(1, 3))
        kw = {k: _value(rng, k) for k in keys}
        try:
            env = gym.make("exo_gym/Sinusoid-v0", task_kwargs={"duration_s": 0.05}, **kw)
        except ParameterError:
            refused += 1
            continue
        except Exception as e:  # noqa: BLE001 - the point: nothing but ParameterError may escape
            pytest.fail(f"{kw!r} raised {type(e).__name__}: {e}")
        env.reset(seed=0)
        env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        env.close()
        made += 1
    assert made > 20 and refused > 60  # the campaign exercised both outcomes


def test_action_fuzz_gives_a_step_or_a_parameter_error():
    rng = np.random.default_rng(1)
    env = gym.make("exo_gym/Sinusoid-v0", task_kwargs={"duration_s": 0.3}).unwrapped
    env.reset(seed=0)
    candidates = [
        lambda: rng.uniform(-3, 3, 3),
        lambda: rng.uniform(-1, 1, rng.integers(0, 6)),
        lambda: np.full(3, np.nan),
        lambda: np.array([1j, 0, 0]),
        lambda: ["a", 1, 2],
        lambda: [[1, 2], [3]],
        lambda: None,
        lambda: rng.integers(-2, 3, 3),
        lambda: np.full(3, np.inf),
        lambda: rng.uniform(-1, 1, (3, 1)),
    ]
    stepped = 0
    for _ in range(400):
        a = candidates[rng.integers(len(candidates))]()
        try:
            *_, trunc, _ = env.step(a)
            stepped += 1
            if trunc:
                env.reset(seed=0)
        except ParameterError:
            pass
        except Exception as e:  # noqa: BLE001
            pytest.fail(f"action {a!r} raised {type(e).__name__}: {e}")
    assert stepped > 10


FLAGS = {
    "evaluate": [
        "--recovery",
        "--episodes",
        "--seed",
        "--hand",
        "--muscles",
        "--device",
        "--stiffness",
        "--subject",
        "--finger",
        "--env",
        "--controller",
    ],
    "sweep": ["--workers", "--backend", "--address"],
    "compare-devices": ["--seed", "--subject", "--finger"],
}
VALUES = ["-1", "0", "abc", "nan", "1e9", "0.5", "mobl", "wings", "TH3", "thumb", "exo_gym/Nope-v0", "", "low,2,3"]


def test_cli_flag_fuzz_exits_0_or_2_in_one_line(tmp_path, capsys):
    rng = random.Random(2)
    for i in range(40):
        cmd = rng.choice(sorted(FLAGS))
        argv = [cmd] + (["configs/sweep_design.yaml"] if cmd == "sweep" else [])
        for flag in rng.sample(FLAGS[cmd], rng.randint(1, 2)):
            argv += [flag, rng.choice(VALUES)]
        argv += ["--out", str(tmp_path / f"o{i}")] + (["--no-progress"] if cmd != "compare-devices" else [])
        if cmd == "evaluate":
            argv += ["--controller", "none", "--recovery", "0.5", "--episodes", "1"]
        try:
            rc = main(argv)
        except SystemExit as e:  # argparse: a value of the wrong type for an int/float flag
            rc = e.code
        except Exception as e:  # noqa: BLE001
            pytest.fail(f"{argv!r} raised {type(e).__name__}: {e}")
        err = capsys.readouterr().err
        assert rc in (0, 2), (argv, rc, err)
        if rc == 2:
            lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("usage:")]
            assert len(lines) <= 2 and "Traceback" not in err, (argv, err)


# ------------------------------------------------------------------ CLI file cases (issue 30)


def _file_cases(tmp, create: bool = True):
    """(id, argv) pairs: every file argument of the evaluate/experiment/sweep/design/moment-arm/synthesis/train
    commands given a missing path, a folder where a file is expected, a file where a folder is expected, a
    folder under a regular file (unwritable even for root), an empty or non-UTF-8 file and YAML/JSON lists
    where mappings are expected."""
    a_file, a_dir, lst_yaml = tmp / "a_file.txt", tmp / "a_dir", tmp / "list.yaml"
    scalar_yaml, empty, binary, lst_json = tmp / "scalar.yaml", tmp / "empty.yaml", tmp / "binary.yaml", tmp / "list.json"
    if create:
        a_file.write_text("x\n")
        a_dir.mkdir(exist_ok=True)
        lst_yaml.write_text("- 1\n- 2\n")
        scalar_yaml.write_text("just text\n")
        empty.write_text("")
        binary.write_bytes(b"\xff\xfe\x00bad")
        lst_json.write_text("[1, 2]")
    missing = tmp / "missing" / "nothing.yaml"
    under_file = a_file / "sub"  # a folder below a regular file: no one, root included, can create it
    inputs = {
        "missing": missing,
        "folder": a_dir,
        "list": lst_yaml,
        "scalar": scalar_yaml,
        "empty": empty,
        "binary": binary,
        "under-file": under_file / "x.yaml",
    }
    outs = {"file": a_file, "under-file": under_file}
    cfg_cmds = {
        "sweep": (["sweep"], ["--no-progress"], "configs/sweep_design.yaml"),
        "experiment": (["experiment"], [], "configs/recovery_whatif.yaml"),
        "optimize-design": (["optimize-design"], ["--no-progress"], "configs/design_opt_small.yaml"),
    }
    cases = []
    for cmd, (head, tail, good) in cfg_cmds.items():
        for k, v in inputs.items():
            cases.append((f"{cmd}-config-{k}", [*head, v, "--out", tmp / f"o_{cmd}_{k}", *tail]))
        for k, v in outs.items():
            cases.append((f"{cmd}-out-{k}", [*head, good, "--out", v, *tail]))
    short = ["--controller", "none", "--recovery", "0.5", "--episodes", "1", "--no-progress"]
    short += ["--env-kwargs", "task_kwargs={duration_s: 0.05}"]
    for k, v in {**inputs, "json-list": lst_json}.items():
        cases.append((f"evaluate-muscle-paths-{k}", ["evaluate", *short, "--muscle-paths", v, "--out", tmp / "o_ev"]))
        cases.append((f"optimize-moment-arms-fits-{k}", ["optimize-moment-arms", "--fits", v, "--out", tmp / "o_oma"]))
        cases.append((f"fit-moment-arms-data-{k}", ["fit-moment-arms", v, "--out", tmp / "o_fma"]))
        cases.append((f"train-config-{k}", ["train", "--config", v, "--timesteps", "64", "--out", tmp / "o_tr", "--no-progress"]))
    for k, v in outs.items():
        cases.append((f"evaluate-out-{k}", ["evaluate", *short, "--out", v]))
        cases.append((f"synthesize-out-{k}", ["synthesize", "--samples", "5", "--maxiter", "1", "--out", v]))
        cases.append((f"fit-moment-arms-out-{k}", ["fit-moment-arms", "exo_gym/data/moment_arms.csv", "--out", v]))
    return cases


@pytest.mark.parametrize("case", [c for c, _ in _file_cases(Path("ids"), create=False)])
def test_cli_file_fuzz_exits_0_or_2_in_one_line(case, tmp_path, capsys):
    argv = [str(a) for a in dict(_file_cases(tmp_path))[case]]
    try:
        rc = main(argv)
    except SystemExit as e:
        rc = e.code
    except Exception as e:  # noqa: BLE001
        pytest.fail(f"{argv!r} raised {type(e).__name__}: {e}")
    err = capsys.readouterr().err
    assert rc in (0, 2), (argv, rc, err)
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("usage:")]
    if rc == 2:
        assert len(lines) == 1 and "Traceback" not in err, (argv, err)
    if case.endswith("-folder"):  # a folder where a file is expected is said to be one
        assert rc == 2 and "is a folder, not a file" in err, (argv, err)
    if case.endswith("-out-file") or case.endswith("-out-under-file"):
        assert rc == 2 and "cannot be written" in err, (argv, err)


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root ignores a folder's permissions")
def test_cli_read_only_out_folder_is_one_line(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        for argv in (
            ["evaluate", "--controller", "none", "--recovery", "0.5", "--episodes", "1", "--no-progress"],
            ["synthesize", "--samples", "5", "--maxiter", "1"],
        ):
            rc = main([*argv, "--out", str(ro / "sub")])
            err = capsys.readouterr().err
            assert rc == 2 and "cannot be written" in err and len(err.strip().splitlines()) == 1, err
    finally:
        ro.chmod(0o755)
