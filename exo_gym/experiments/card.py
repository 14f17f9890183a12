"""Package training runs (the same recipe over several seeds) as a shipped agent with its card.

    python -m exo_gym.experiments.card OUT_AGENT RUN [RUN ...] [--episodes N]

Copies the chosen run's ``best_model.zip`` + ``best_vecnormalize.pkl`` + ``config.yaml`` + ``evaluations.npz``
into the agent folder (the run whose best evaluation return is highest), plots the learning curves of all runs
(mean over seeds with its 95 % confidence band, :func:`learning_curves`), evaluates the agent next to PID and
CMC at recoveries 0, 0.15, 0.5, 0.85 and 1 on (a) the registered env as published (deterministic, one episode)
and (b) held-out episodes of the training distribution (seeds from ``HELD_OUT_SEED``, never used in training,
``--episodes`` per cell, mean +/- 95 % CI), and writes ``README.md`` with the commands, seeds, wall times, both
tables and the goal check of issue 14 (mean RMSE <= CMC's and PID's, JRF RMS <= 1.1 x PID's, per recovery).
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import numpy as np
import yaml

RECOVERIES = (0.0, 0.15, 0.5, 0.85, 1.0)
HELD_OUT_SEED = 50_000  # training envs use seed..seed+n_envs-1, its evaluation env seed + 10_000
JRF_FACTOR = 1.1  # issue 14's bound: JRF RMS <= 1.1 x PID's


def learning_curves(runs: list[Path], png: Path, title: str = "", relative: bool = False) -> dict:
    """Mean evaluation return over seeds vs environment steps, with the 95 % CI band of the mean (Student's t
    over seeds at each evaluation point the runs share); each seed's curve thin. Returns the arrays plotted.

    ``relative``: each seed's return minus its return before learning. Each seed evaluates on its own fixed
    episodes (seed + 10,000), so absolute returns of different seeds differ by their patients; the gain over
    the start does not (for a residual policy the start is its base controller)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.stats import t as student

    curves = []
    for r in runs:
        ev = np.load(Path(r) / "evaluations.npz")
        y = ev["results"].mean(axis=1)
        curves.append((ev["timesteps"], y - y[0] if relative else y))
    n = min(len(c[0]) for c in curves)
    steps = curves[0][0][:n]
    Y = np.array([c[1][:n] for c in curves])
    mean = Y.mean(axis=0)
    half = student.ppf(0.975, len(Y) - 1) * Y.std(axis=0, ddof=1) / np.sqrt(len(Y)) if len(Y) > 1 else np.zeros(n)
    fig, ax = plt.subplots(figsize=(6.4, 3.4), dpi=120)
    for i, (s, y) in enumerate(curves):
        ax.plot(s, y, lw=0.7, alpha=0.5, label=f"seed run {i + 1}" if len(curves) <= 5 else None)
    ax.plot(steps, mean, "k-", lw=1.8, label=f"mean of {len(Y)} seeds")
    ax.fill_between(steps, mean - half, mean + half, color="k", alpha=0.15, label="95 % CI of the mean")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("eval return - return at step 0" if relative else "mean evaluation return")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7)  # beside the axes, off the data
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png)
    plt.close(fig)
    return {"steps": steps, "mean": mean, "ci95": half, "per_seed": Y}


def _mean_over_joints(rows, ctrl, rec, key):
    return float(np.mean([r[key] for r in rows if r["controller"] == ctrl and r["recovery"] == rec]))


def goal_check(rows: list[dict], agent: str, has_cmc: bool) -> list[str]:
    """One line per recovery level: the agent's mean RMSE against CMC's and PID's, its JRF RMS against PID's."""
    lines = []
    for rec in sorted({r["recovery"] for r in rows}):
        a = _mean_over_joints(rows, agent, rec, "rmse_deg")
        p = _mean_over_joints(rows, "pid", rec, "rmse_deg")
        ja = _mean_over_joints(rows, agent, rec, "jrf_rms_n")
        jp = _mean_over_joints(rows, "pid", rec, "jrf_rms_n")
        parts = [f"recovery {rec:.2f}: RMSE {a:.2f} deg vs PID {p:.2f}"]
        best = p
        if has_cmc:
            c = _mean_over_joints(rows, "cmc", rec, "rmse_deg")
            parts.append(f"CMC {c:.2f}")
            best = min(p, c)
        ok, ok_j = a <= best, ja <= JRF_FACTOR * jp
        parts.append(f"JRF RMS {ja:.1f} N vs PID {jp:.1f} N ({ja / jp:.2f}x)")
        short = ([f"RMSE {a - best:+.2f} deg over the best classical controller"] if not ok else []) + (
            [f"JRF {ja / jp:.2f}x PID's > {JRF_FACTOR}x"] if not ok_j else []
        )
        verdict = "meets the goal" if not short else "short: " + ", ".join(short)
        lines.append("; ".join(parts) + f" -- {verdict}")
    return lines


def _train_wall(run: Path) -> str:
    f = run / "train_log.txt"
    if not f.is_file():
        return "?"
    total = 0.0
    steps = "?"
    for line in f.read_text().split("\n"):
        if "wall_s=" in line:
            steps = line.split()[0].split("=")[1]
            total += float(line.split("wall_s=")[1])
    return f"{steps} steps in {total / 60:.1f} min"


def make_card(
    out: str | Path, runs: list[str | Path], episodes: int = 5, progress: bool = False, recoveries: tuple[float, ...] = RECOVERIES
) -> str:
    from exo_gym.controllers import make_controller
    from exo_gym.experiments.evaluate import evaluate, format_table
    from exo_gym.registry import make_env

    out = Path(out)
    runs = [Path(r) for r in runs]

    def gain(r):  # best return over the run's own start (seeds evaluate on different episodes)
        y = np.load(r / "evaluations.npz")["results"].mean(axis=1)
        return float(np.max(y) - y[0])

    best = max(runs, key=gain)
    out.mkdir(parents=True, exist_ok=True)
    for name in ("best_model.zip", "best_vecnormalize.pkl", "config.yaml", "evaluations.npz"):
        shutil.copy2(best / name, out / name)
    cfg = yaml.safe_load((best / "config.yaml").read_text())
    env_id, residual = cfg["env"], cfg.get("residual")
    recipe = f"{cfg['algo'].upper()}" + (
        f" residual over {residual['base'].upper()} (scale {residual['scale']:g})" if residual else ""
    )
    curves = learning_curves(runs, out / "learning_curve.png", f"{recipe} on {env_id}, {len(runs)} seeds", relative=True)
    probe = make_env(env_id).unwrapped
    ctrls = []
    for c in ("pid", "cmc"):
        try:
            make_controller(c, probe).reset(probe)
            ctrls.append(c)
        except Exception:  # noqa: BLE001 - the linkage takes no CMC
            pass
    probe.close()
    agent = out.name
    # nominal: the registered env as published; held out: the training distribution (recovery is the axis)
    nominal = evaluate(env_id=env_id, controllers=(*ctrls, str(out)), recoveries=recoveries, episodes=1, progress=progress)
    train_kw = {k: v for k, v in cfg["env_kwargs"].items() if k not in ("recovery", "recovery_range")}
    held = evaluate(
        env_id=env_id,
        controllers=(*ctrls, str(out)),
        recoveries=recoveries,
        episodes=episodes,
        seed=HELD_OUT_SEED,
        env_kwargs=train_kw,
        progress=progress,
    )
    has_cmc = "cmc" in ctrls
    walls = "; ".join(f"seed {yaml.safe_load((r / 'config.yaml').read_text())['seed']}: {_train_wall(r)}" for r in runs)
    commands = "\n".join(
        f"    {(r / 'command.txt').read_text().strip().splitlines()[0]}" for r in runs if (r / "command.txt").is_file()
    )
    ev = np.load(best / "evaluations.npz")
    best_i = int(np.argmax(ev["results"].mean(axis=1)))
    final = curves["mean"][-1], curves["ci95"][-1]
    text = f"""# Shipped agent `{agent}`: {recipe} on `{env_id}`

* Recipe: `configs/train/{cfg["algo"]}.yaml`, block `{env_id}` (resolved copy: `config.yaml`). Training env kwargs:
  `{ {k: v for k, v in cfg["env_kwargs"].items()} }`.
* Trained {len(runs)} seeds on the 2-core development machine (DummyVecEnv, {cfg["n_envs"]} envs, 1 torch thread,
  VecNormalize), wall time: {walls}.
* Commands:

{commands}

* Shipped: the best evaluation of seed {cfg["seed"]} (at {int(ev["timesteps"][best_i])} steps{" = before learning: the base controller within 1 % of the scale" if best_i == 0 else ""}): `best_model.zip`,
  `best_vecnormalize.pkl`. Loading them runs pickle code: load only agents you trust.
* Use: `exo-gym evaluate --env {env_id}` (in its defaults) or `--controller agents/{agent}`; export:
  `exo-gym export agents/{agent} --onnx {agent}.onnx`.

![learning curves]({"learning_curve.png"})

Learning curves: each seed's evaluation return on its own 6 fixed episodes (seed + 10,000) minus its return
before learning (for a residual policy: its base controller's); final gain, mean over seeds:
{final[0]:+.1f} +/- {final[1]:.1f} (95 % CI); per seed, best gain {", ".join(f"{gain(r):+.1f}" for r in runs)}.
The shipped model is the run with the largest best gain, at its best evaluation.

## Against PID and CMC, the env as registered (deterministic, seed 0)

```
{format_table([dict(r, controller="agent" if r["controller"] == agent else r["controller"]) for r in nominal.metrics])}
```

{chr(10).join("* " + v for v in goal_check(nominal.metrics, agent, has_cmc))}

## Held-out episodes of the training distribution ({episodes} per cell, seeds {HELD_OUT_SEED}+)

```
{format_table([dict(r, controller="agent" if r["controller"] == agent else r["controller"]) for r in held.metrics])}
```

{chr(10).join("* " + v for v in goal_check(held.metrics, agent, has_cmc))}

Reproduce this card: `python -m exo_gym.experiments.card agents/{agent} {" ".join(str(r) for r in runs)} --episodes {episodes}`
"""
    (out / "README.md").write_text(text)
    import json

    def summary(rows):
        recs = sorted({r["recovery"] for r in rows})
        return {
            f"{rec:g}": {
                c: {
                    "rmse_deg": _mean_over_joints(rows, agent if c == "agent" else c, rec, "rmse_deg"),
                    "jrf_rms_n": _mean_over_joints(rows, agent if c == "agent" else c, rec, "jrf_rms_n"),
                }
                for c in ("agent", *ctrls)
            }
            for rec in recs
        }

    (out / "card.json").write_text(
        json.dumps(
            {
                "env": env_id,
                "recipe": recipe,
                "seeds": len(runs),
                "nominal": summary(nominal.metrics),
                "held_out": summary(held.metrics),
                "held_out_episodes": episodes,
            },
            indent=1,
        )
    )
    return text


def main(argv=None) -> None:  # pragma: no cover - a maintainer's tool
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("out")
    p.add_argument("runs", nargs="+")
    p.add_argument("--episodes", type=int, default=5)
    a = p.parse_args(argv)
    print(make_card(a.out, a.runs, a.episodes, progress=True))


if __name__ == "__main__":  # pragma: no cover
    main()


def compare_runs(runs: dict[str, Path], budget: int, env_id: str = "exo_gym/Sinusoid-v0", progress: bool = False) -> str:
    """A markdown table comparing runs of one env at an equal step budget: the best mean return on the fixed
    evaluation episodes within ``budget`` steps, the return before learning, the training wall time, and the
    nominal env's mean RMSE / JRF RMS over joints and recoveries of the run's model at that budget (its
    ``best_model.zip`` if it trained ``budget`` steps, else its checkpoint at ``budget``)."""
    import tempfile

    from exo_gym.experiments.evaluate import evaluate

    lines = [
        f"| recipe | best eval return <= {budget // 1000}k steps | return at step 0 | wall time | mean RMSE deg | mean JRF RMS N |",
        "|---|---|---|---|---|---|",
    ]
    for label, run in runs.items():
        run = Path(run)
        if not (run / "evaluations.npz").is_file():
            lines.append(f"| {label} | not run | | | | |")
            continue
        ev = np.load(run / "evaluations.npz")
        keep = ev["timesteps"] <= budget
        r = ev["results"][keep].mean(axis=1)
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        if cfg["timesteps"] <= budget:
            model_dir = run
        else:  # the checkpoint at the budget, with its statistics, as an agent folder of its own
            model_dir = Path(tempfile.mkdtemp()) / run.name
            model_dir.mkdir()
            shutil.copy2(run / "checkpoints" / f"rl_model_{budget}_steps.zip", model_dir / "model.zip")
            shutil.copy2(run / "checkpoints" / f"rl_model_vecnormalize_{budget}_steps.pkl", model_dir / "vecnormalize.pkl")
            shutil.copy2(run / "config.yaml", model_dir / "config.yaml")
        res = evaluate(env_id=env_id, controllers=(str(model_dir),), recoveries=RECOVERIES, progress=progress)
        rm = np.mean([x["rmse_deg"] for x in res.metrics])
        jr = np.mean([x["jrf_rms_n"] for x in res.metrics])
        wall = _train_wall(run)
        lines.append(
            f"| {label} | {r.max():.1f} (at {int(ev['timesteps'][keep][np.argmax(r)])}) | {r[0]:.1f} | {wall} | {rm:.2f} | {jr:.1f} |"
        )
    return "\n".join(lines)
