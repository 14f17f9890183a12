"""A bounded, seeded fuzz campaign (issue 16): env kwargs, actions and CLI flags drawn from valid and invalid
values. Every outcome must be a success or a ``ParameterError`` (the CLI: exit 0 or 2 with one line), never
another exception. ~40 s on one core."""

from __future__ import annotations

import math
import random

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
