"""Package a training run as a small shipped agent with its card (``python -m exo_gym.experiments.card``).

Copies ``best_model.zip`` + ``best_vecnormalize.pkl`` + ``config.yaml`` + ``evaluations.npz`` of a run into
an agent folder, plots the learning curve, evaluates the agent next to PID on the training env at the
recovery levels of seed 000 (15 %, 85 %), and writes ``README.md`` with the training command, seed, wall
time, the table and the plot.

    python -m exo_gym.experiments.card runs/ppo/Sinusoid-v0_ship agents/ppo_sinusoid
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import yaml


def learning_curve(run: Path, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ev = np.load(run / "evaluations.npz")
    t, r = ev["timesteps"], ev["results"]
    fig, ax = plt.subplots(figsize=(6, 3.2), dpi=120)
    ax.plot(t, r.mean(axis=1), "o-", label="mean eval return")
    ax.fill_between(t, r.min(axis=1), r.max(axis=1), alpha=0.25, label="min-max over eval episodes")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("episode return")
    ax.set_title("PPO on exo_gym/Sinusoid-v0, recovery ~ U(0, 1)")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)


def make_card(run: str | Path, out: str | Path) -> str:
    from exo_gym.experiments.evaluate import evaluate, format_table

    run, out = Path(run), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for name in ("best_model.zip", "best_vecnormalize.pkl", "config.yaml", "evaluations.npz"):
        shutil.copy2(run / name, out / name)
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    learning_curve(run, out / "learning_curve.png")
    res = evaluate(env_id=cfg["env"], controllers=("pid", str(out)), recoveries=(0.15, 0.85), progress=False)
    rows = [dict(r, controller="ppo" if r["controller"] == out.name else r["controller"]) for r in res.metrics]
    table = format_table(rows)
    by = {(r["controller"], r["recovery"], r["joint"]): r for r in rows}
    verdict = []
    for rec in (0.15, 0.85):
        ppo = np.mean([by[("ppo", rec, j)]["rmse_deg"] for j in ("mcp", "pip", "dip")])
        pid = np.mean([by[("pid", rec, j)]["rmse_deg"] for j in ("mcp", "pip", "dip")])
        jp = np.mean([by[("ppo", rec, j)]["jrf_rms_n"] for j in ("mcp", "pip", "dip")])
        jq = np.mean([by[("pid", rec, j)]["jrf_rms_n"] for j in ("mcp", "pip", "dip")])
        verdict.append(f"recovery {rec:.2f}: mean RMSE PPO {ppo:.2f} deg vs PID {pid:.2f} deg; mean JRF RMS PPO {jp:.1f} N vs PID {jq:.1f} N")
    log = (run / "train_log.txt").read_text().strip().splitlines()[-1] if (run / "train_log.txt").is_file() else "?"
    command = (run / "command.txt").read_text().strip() if (run / "command.txt").is_file() else "?"
    ev = np.load(run / "evaluations.npz")
    best_i = int(np.argmax(ev["results"].mean(axis=1)))
    text = f"""# Shipped agent: PPO, device-control sinusoid, recovery randomised over [0, 1]

* Training command: `{command}`
* Seed {cfg['seed']}, {cfg['n_envs']} envs in a DummyVecEnv, 1 torch thread, VecNormalize (obs + reward),
  hyper-parameters `configs/train/ppo.yaml` (resolved copy: `config.yaml`).
* Training on the 2-core development machine: {log.replace('steps=', '').replace(' wall_s=', ' env steps in ')} s.
* Files: `best_model.zip` (best evaluation, at {int(ev['timesteps'][best_i])} steps) and its
  `best_vecnormalize.pkl`; `evaluations.npz` (SB3 EvalCallback log). Loading them runs pickle code: load
  only agents you trust.
* Use: `exo-gym evaluate --controller agents/ppo_sinusoid` (it is also in `exo-gym evaluate`'s defaults).

![learning curve](learning_curve.png)

Evaluation (`python -m exo_gym.experiments.card {run} {out}`; sinusoid, TH1 index, high springs, seed 0):

```
{table}
```

{chr(10).join('* ' + v for v in verdict)}
"""
    (out / "README.md").write_text(text)
    return text


if __name__ == "__main__":  # pragma: no cover
    print(make_card(sys.argv[1], sys.argv[2]))
