"""Nothing lost, nothing silently wrong: sweeps keyed on their whole config, partial lines dropped, output
folders locked against a second run, bad input refused before anything is written, Ctrl-C in train exits 130."""

from __future__ import annotations

import csv
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from exo_gym.cli import main
from exo_gym.errors import ParameterError
from exo_gym.experiments.sweep import run_sweep
from exo_gym.fileio import output_lock

from conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]


def _sweep_cfg(tmp_path: Path, env: str = "exo_gym/Sinusoid-v0", recoveries=(0.5,), name="s") -> Path:
    p = tmp_path / f"{name}_{env.split('/')[-1]}.yaml"
    p.write_text(
        f"name: {name}\nenv: {env}\ncontrollers: [none]\nrecoveries: {list(recoveries)}\n"
        "env_kwargs: {task_kwargs: {duration_s: 0.6}}\n"
    )
    return p


def _rows(path: Path) -> list[list[str]]:
    with open(path, newline="") as f:
        return list(csv.reader(f))


def test_a_sweep_refuses_a_folder_made_by_another_config_and_resumes_its_own(tmp_path):
    out = tmp_path / "out"
    res = run_sweep(_sweep_cfg(tmp_path), out=out, progress=False)
    before = res.read_bytes()
    with pytest.raises(ParameterError, match="holds the results of another sweep config"):
        run_sweep(_sweep_cfg(tmp_path, env="exo_gym/StepHold-v0"), out=out, progress=False)
    assert res.read_bytes() == before  # untouched, and config.yaml still names the first env
    assert "exo_gym/Sinusoid-v0" in (out / "config.yaml").read_text()
    run_sweep(_sweep_cfg(tmp_path), out=out, progress=False)  # the same config: resumes, nothing to add
    assert res.read_bytes() == before


def test_a_resumed_sweep_drops_a_cut_last_line_and_reruns_its_cell(tmp_path):
    out = tmp_path / "out"
    cfg = _sweep_cfg(tmp_path, recoveries=(0.2, 0.6))
    res = run_sweep(cfg, out=out, progress=False)
    full = _rows(res)
    assert len(full) == 1 + 2 * 3
    raw = res.read_bytes()
    for cut in (25, 2):  # a kill in the middle of the last row, and one that took only its line end
        res.write_bytes(raw[: len(raw) - cut])
        run_sweep(cfg, out=out, progress=False)
        again = _rows(res)
        assert res.read_bytes().endswith(b"\n")
        assert all(len(r) == len(full[0]) for r in again)  # no row glued onto another
        assert sorted(map(tuple, again[1:])) == sorted(map(tuple, full[1:]))  # the cut cell ran again, the same


def test_bad_sweep_flags_write_nothing(tmp_path):
    out = tmp_path / "never"
    for flags, needle in (
        (["--workers", "-1"], "workers=-1 is out of range"),
        (["--workers", "0"], "workers=0 is out of range"),
        (["--address", "ray://x:1"], "address='ray://x:1' applies to backend='ray'"),
    ):
        r = run_cli(["sweep", str(_sweep_cfg(tmp_path)), "--out", str(out), *flags, "--no-progress"], cwd=ROOT)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.returncode == 2 and len(lines) == 1 and needle in lines[0], r.stderr
        assert not out.exists()


def test_a_second_run_into_a_locked_folder_is_refused_by_name(tmp_path):
    out = tmp_path / "busy"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from exo_gym.fileio import output_lock\n"
            f"with output_lock({str(out)!r}):\n    print('held', flush=True); time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        for argv in (
            ["evaluate", "--episodes", "1", "--controller", "none", "--recovery", "0.5", "--out", str(out), "--no-progress"],
            ["sweep", str(_sweep_cfg(tmp_path)), "--out", str(out), "--no-progress"],
        ):
            r = run_cli([*argv], cwd=ROOT)
            assert r.returncode == 2 and f"is in use by another exo-gym run (pid {holder.pid})" in r.stderr, r.stderr
            assert not (out / "metrics.csv").exists() and not (out / "results.csv").exists()
    finally:
        holder.kill()
        holder.wait()
    with output_lock(out):  # released with its process
        with output_lock(out):  # and re-entrant within one
            pass


def test_ctrl_c_in_train_saves_the_model_and_exits_130(tmp_path, monkeypatch, capsys):
    from stable_baselines3 import PPO

    def interrupted(self, *a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(PPO, "learn", interrupted)
    out = tmp_path / "run"
    rc = main(["train", "--algo", "ppo", "--timesteps", "64", "--n-envs", "1", "--out", str(out), "--no-progress"])
    assert rc == 130
    assert (out / "model.zip").is_file() and (out / "config.yaml").is_file()
    assert "interrupted" in capsys.readouterr().err
    start = time.perf_counter()
    with output_lock(out):  # the run released its folder
        assert time.perf_counter() - start < 1.0


@pytest.mark.parametrize(
    "kw, needle",
    [
        ({"recovery": True}, "recovery=True is not a number"),
        ({"recovery": "0.5"}, "recovery='0.5' is not a number"),
        ({"stiffness": 800}, "stiffness=800 must be 'high', 'low' or four values"),
        ({"stiffness": None}, "stiffness=None must be"),
        ({"width": float("nan")}, "width=nan must be an integer"),
        ({"height": float("inf")}, "height=inf must be an integer"),
        ({"width": "a"}, "width='a' must be an integer"),
    ],
)
def test_env_inputs_of_the_wrong_kind_are_refused_by_name(kw, needle):
    import gymnasium as gym

    with pytest.raises(ParameterError, match=needle):
        gym.make("exo_gym/Sinusoid-v0", **kw)


def test_actions_of_the_wrong_kind_and_a_step_after_the_end_are_refused():
    import gymnasium as gym
    import numpy as np

    env = gym.make("exo_gym/Sinusoid-v0", task_kwargs={"duration_s": 0.05}).unwrapped
    env.reset(seed=0)
    for bad in (np.array([1j, 0, 0]), np.array(["a", "b", "c"]), [[1], [1, 2], [3]]):
        with pytest.raises(ParameterError, match="must be real numbers, shape"):
            env.step(bad)
    env.step(np.array([1, 0, 0]))  # integers are real numbers
    for _ in range(4):
        env.step(np.zeros(3))
    with pytest.raises(ParameterError, match=r"step\(\) after the episode ended .* call reset\(\)"):
        env.step(np.zeros(3))
    env.reset(seed=0)
    env.step(np.zeros(3))  # and a reset starts the next one


def test_compare_devices_refuses_a_negative_seed(tmp_path):
    r = run_cli(["compare-devices", "--seed", "-1", "--out", str(tmp_path / "c")], cwd=ROOT)
    assert r.returncode == 2 and "seed=-1 must be an integer >= 0" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize(
    "block, needle",
    [
        ("learning_rate: abc", "learning_rate='abc' is not a number"),
        ("n_steps: 0", "n_steps=0 is out of range"),
        ("policy: BogusPolicy", "policy='BogusPolicy' is unknown to PPO"),
        ("n_envs: abc", "n_envs='abc' must be a whole number"),
        ("n_epochs: [1, 2]", "n_epochs=[1, 2] must be an integer"),
        ("bogus_param: 1", "hyper-parameter bogus_param=1 is not one PPO takes"),
    ],
)
def test_bad_train_configs_are_refused_before_anything_is_written(tmp_path, block, needle):
    cfg = tmp_path / "ppo.yaml"
    cfg.write_text("default:\n  policy: MlpPolicy\n  n_steps: 64\n  batch_size: 32\nexo_gym/Sinusoid-v0:\n  " + block + "\n")
    out = tmp_path / "run"
    r = run_cli(["train", "--config", str(cfg), "--timesteps", "64", "--out", str(out), "--no-progress"], cwd=ROOT)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and needle in lines[0], r.stderr
    assert not out.exists()


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = next(ln for ln in Path(f"/proc/{pid}/status").read_text().splitlines() if ln.startswith("State:"))
    except (OSError, StopIteration):
        return False
    return "Z" not in state.split()[1]  # a zombie has exited (only its entry waits to be reaped)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_sweep_workers_die_with_a_killed_main_process(tmp_path):
    import signal

    cfg = tmp_path / "long.yaml"
    cfg.write_text("name: long\nenv: exo_gym/Sinusoid-v0\ncontrollers: [none]\nrecoveries: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]\n")
    p = subprocess.Popen(
        [sys.executable, "-m", "exo_gym", "sweep", str(cfg), "--out", str(tmp_path / "o"), "--workers", "2", "--no-progress"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.time() + 60
        kids: list[int] = []
        while time.time() < deadline and len(kids) < 2:  # the two workers (and the resource tracker) are up
            time.sleep(0.2)
            kids = _children(p.pid)
        assert len(kids) >= 2, kids
        time.sleep(1.0)
        p.send_signal(signal.SIGKILL)
        p.wait()
        deadline = time.time() + 15
        while time.time() < deadline and any(_alive(k) for k in kids):
            time.sleep(0.2)
        assert not any(_alive(k) for k in kids), [k for k in kids if _alive(k)]
    finally:
        if p.poll() is None:
            p.kill()


def test_resume_falls_back_to_the_newest_intact_checkpoint(tmp_path, capsys):
    from exo_gym.experiments.train import latest_checkpoint, train

    run = tmp_path / "run"
    train(
        algo="ppo",
        env_id="exo_gym/Sinusoid-v0",
        timesteps=256,
        n_envs=1,
        seed=1,
        out=run,
        eval_freq=10**6,
        checkpoint_freq=64,
        eval_episodes=1,
        progress=False,
        command="test",
        config=_tiny_ppo(tmp_path),
    )
    newest, _, steps = latest_checkpoint(run)
    assert steps == 256
    newest.write_bytes(newest.read_bytes()[:200])  # cut short by a kill
    (run / "model.zip").unlink()  # and no final save either
    p, _, s = latest_checkpoint(run)
    assert s == 192 and "rl_model_256_steps.zip is damaged" in capsys.readouterr().err
    train(resume=run, timesteps=128, progress=False)  # resumes from 192 and trains 128 more (RL Zoo)
    assert latest_checkpoint(run)[2] == 320


def _tiny_ppo(tmp_path: Path) -> Path:
    p = tmp_path / "ppo_tiny.yaml"
    p.write_text("default:\n  policy: MlpPolicy\n  n_steps: 64\n  batch_size: 32\n  n_epochs: 1\n")
    return p


def test_binary_files_and_garbage_agents_are_one_line_errors(tmp_path):
    import shutil

    blob = bytes(range(256)) * 4  # not UTF-8 text, not YAML, not a pickle
    for name in ("bin.yaml", "bin.csv"):
        (tmp_path / name).write_bytes(blob)
    agent = tmp_path / "agent"
    agent.mkdir()
    shutil.copy(sorted((ROOT / "agents").glob("*/best_model.zip"))[0], agent)
    (agent / "best_vecnormalize.pkl").write_bytes(blob)
    y, c = str(tmp_path / "bin.yaml"), str(tmp_path / "bin.csv")
    out = str(tmp_path / "o")
    cases = [
        (["experiment", y], "is not a UTF-8 text file"),
        (["sweep", y], "is not a UTF-8 text file"),
        (["train", "--config", y, "--timesteps", "64", "--out", out], "is not a UTF-8 text file"),
        (["fit-moment-arms", c, "--out", out], "is not a UTF-8 text file"),
        (["evaluate", "--muscle-paths", y, "--out", out], "is not a UTF-8 text file"),
        (["evaluate", "--controller", str(agent), "--recovery", "0.5", "--out", out], "is not a VecNormalize pickle"),
        (["view", "--open", y], "is not a Rerun recording"),
    ]
    for argv, needle in cases:
        r = run_cli([*argv], cwd=ROOT)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.returncode == 2 and len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr, (argv, r.stderr)


def test_unwritable_outputs_are_refused_before_any_work(tmp_path):
    cases = [
        (["view", "--controller", "none", "--recovery", "0.5", "--save", str(tmp_path)], "is a directory; give a file name"),
        (
            ["view", "--controller", "none", "--recovery", "0.5", "--save", "/proc/x/a.rrd"],
            "save='/proc/x/a.rrd' cannot be written",
        ),
        (["train", "--timesteps", "64", "--out", "/proc/x"], "out='/proc/x' cannot be written"),
        (["hand-check", "--out", "/proc/x"], "out='/proc/x' cannot be written"),
        (["evaluate", "--controller", "none", "--recovery", "0.5", "--out", str(ROOT / "README.md" / "x")], "cannot be written"),
    ]
    for argv, needle in cases:
        r = run_cli([*argv], cwd=ROOT)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.returncode == 2 and len(lines) == 1 and needle in lines[0], (argv, r.stderr)


def test_linkage_bushings_the_step_cannot_hold_are_refused_by_their_user_names():
    import gymnasium as gym

    for kw, needle in (
        (
            {"coupling_stiffness": 2e4, "coupling_damping": 0.0},
            r"coupling_stiffness=20000.0 is out of range; valid range is \[1, 8000\]",
        ),
        ({"coupling_stiffness": -1.0}, "coupling_stiffness=-1.0 is out of range"),
        ({"coupling_damping": -1.0}, "coupling_damping=-1.0 is out of range"),
    ):
        with pytest.raises(ParameterError, match=needle):
            gym.make("exo_gym/LinkageOpen-v0", **kw)


def test_mujoco_warnings_become_python_warnings_not_a_log_file_in_the_working_folder(tmp_path, monkeypatch, capfd):
    """MuJoCo's warning is read from its counters after the step and warned from Python (MuJoCo's handler only
    stores the text): the divergence terminates the episode, nothing goes to stdout or ./MUJOCO_LOG.TXT, and
    under ``-W error`` it is an exception, not an abort inside MuJoCo's callback."""
    import warnings

    import gymnasium as gym
    import mujoco

    from exo_gym.errors import MuJoCoWarning

    monkeypatch.chdir(tmp_path)
    env = gym.make("exo_gym/Sinusoid-v0").unwrapped
    env.reset(seed=0)
    d = env.sim.data
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        mujoco.mj_step(env.sim.model, d)  # a healthy step warns of nothing
        assert not caught
        d.qvel[:] = 1e30  # a blow-up MuJoCo warns about
        obs, _, terminated, truncated, info = env.step(env.action_space.sample())
    assert terminated and not truncated and info["unstable"] and np.all(np.isfinite(obs))
    assert any(
        issubclass(w.category, MuJoCoWarning) and "unstable" in str(w.message) and "BADQVEL" in str(w.message) for w in caught
    ), [str(w.message) for w in caught]
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert "unstable" not in capfd.readouterr().out
    env.reset(seed=0)
    d.qvel[:] = 1e30
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(MuJoCoWarning, match="unstable"):
            env.step(env.action_space.sample())


def test_an_empty_train_config_is_refused_not_read_as_all_defaults(tmp_path):
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    out = tmp_path / "t"
    r = run_cli(["train", "--config", str(empty), "--timesteps", "64", "--out", str(out)], cwd=ROOT)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "is empty" in lines[0] and not out.exists(), r.stderr


def test_evaluate_csvs_are_replaced_whole_never_truncated(tmp_path, monkeypatch):
    """A rerun keeps the earlier metrics.csv until its own first cell is done, and each write is a rename of a
    complete file (a reader or a kill never sees half a row)."""
    from exo_gym.experiments import evaluate as ev

    out = tmp_path / "o"
    ev.evaluate(
        controllers=("none",), recoveries=(0.5,), out=out, progress=False, env_kwargs={"task_kwargs": {"duration_s": 0.05}}
    )
    before = (out / "metrics.csv").read_text()
    assert before.count("\n") == 4  # header + 3 joints
    seen = []
    real = ev.rollout

    def spy(env, ctrl, seed=0, **kw):  # at the start of every rollout of the rerun, the file on disk
        seen.append((out / "metrics.csv").read_text())
        return real(env, ctrl, seed=seed, **kw)

    monkeypatch.setattr(ev, "rollout", spy)
    ev.evaluate(
        controllers=("none", "pid"), recoveries=(0.5,), out=out, progress=False, env_kwargs={"task_kwargs": {"duration_s": 0.05}}
    )
    assert seen[0] == before  # the first cell of the rerun runs with the old file intact
    assert all(s.count("\n") in (4, 7) for s in seen)  # always whole cells
    assert (out / "metrics.csv").read_text().count("\n") == 7 and not list(out.glob("*.tmp"))
