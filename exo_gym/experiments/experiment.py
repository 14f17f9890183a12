"""``exo-gym experiment CONFIG``: a paper reproduction from a YAML in ``configs/``.

A config names an environment, controllers, recovery levels and named *variants* (env kwargs on top of
``env_kwargs``); every variant runs ``evaluate`` and the rows are gathered, with a leading ``variant``
column, in ``OUT/metrics.csv`` and ``OUT/actuators.csv`` (written as each variant finishes), next to a
copy of the config and a ``summary.md``. Schema::

    name: stiffness_study
    description: free text
    env: exo_gym/SinusoidJoint-v0
    controllers: [cmc]
    recoveries: [0.15]
    episodes: 1          # optional
    seed: 0              # optional
    env_kwargs: {}       # optional, shared by all variants
    variants:            # optional; default a single variant "base"
      low: {stiffness: low}
      high: {stiffness: high}
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import yaml

from exo_gym.errors import ParameterError
from exo_gym.experiments.evaluate import ACTUATOR_COLUMNS, METRIC_COLUMNS, csv_row, evaluate
from exo_gym.fileio import mark_partial, read_yaml
from exo_gym.model.paths import relative_to_config

KEYS = {"name", "description", "env", "controllers", "recoveries", "episodes", "seed", "env_kwargs", "variants"}


def read_mapping(path: str | Path, keys: set[str]) -> dict:
    """A YAML config file as a dict whose keys are all in ``keys`` (errors name the file)."""
    cfg = read_yaml(path, "config", "see configs/ for examples")
    if not isinstance(cfg, dict):
        raise ParameterError(f"config={str(path)!r} must be a mapping with keys {sorted(keys)}")
    unknown = set(cfg) - keys
    if unknown:
        raise ParameterError(f"config={str(path)!r} has unknown keys {sorted(unknown)}; valid keys are {sorted(keys)}")
    return cfg


def load_config(path: str | Path) -> dict:
    """Read and validate an experiment config (clear errors naming the file and the key)."""
    p = Path(path)
    cfg = read_mapping(path, KEYS)
    for key in ("env", "controllers", "recoveries"):
        if key not in cfg:
            raise ParameterError(f"config={str(path)!r} misses the key {key!r}")
    where = f"config={str(path)!r}"
    if not isinstance(cfg["env"], str):
        raise ParameterError(f"{where}: 'env' must be an environment id string, got {cfg['env']!r}")
    if (
        not isinstance(cfg["controllers"], list)
        or not cfg["controllers"]
        or not all(isinstance(c, str) for c in cfg["controllers"])
    ):
        raise ParameterError(f"{where}: 'controllers' must be a non-empty list of names, got {cfg['controllers']!r}")
    if (
        not isinstance(cfg["recoveries"], list)
        or not cfg["recoveries"]
        or not all(isinstance(r, (int, float)) and not isinstance(r, bool) for r in cfg["recoveries"])
    ):
        raise ParameterError(f"{where}: 'recoveries' must be a non-empty list of numbers in [0, 1], got {cfg['recoveries']!r}")
    for key in ("episodes", "seed"):
        if key in cfg and (not isinstance(cfg[key], int) or isinstance(cfg[key], bool)):
            raise ParameterError(f"{where}: {key!r} must be an integer, got {cfg[key]!r}")
    env_kwargs = cfg.get("env_kwargs") or {}
    variants = cfg.get("variants") or {"base": {}}
    if not isinstance(env_kwargs, dict):
        raise ParameterError(f"{where}: 'env_kwargs' must be a mapping of env kwargs, got {env_kwargs!r}")
    if not isinstance(variants, dict) or not all(isinstance(v, dict) for v in variants.values()):
        raise ParameterError(f"{where}: 'variants' must map names to env kwargs")
    for vname, kw in [("env_kwargs", env_kwargs)] + list(variants.items()):
        if "recovery" in kw or "recovery_range" in kw:
            raise ParameterError(f"{where}: {vname!r} sets the recovery level; use the top-level 'recoveries' list")
    name = cfg.setdefault("name", p.stem)
    if not isinstance(name, str) or not name or any(ch in name for ch in "/\\") or name.startswith("."):
        raise ParameterError(f"{where}: 'name' must be a plain folder name, got {name!r}")
    base = p.resolve().parent
    cfg["env_kwargs"] = relative_to_config(env_kwargs, base)
    cfg["variants"] = {k: relative_to_config(v, base) for k, v in variants.items()}
    return cfg


def run_experiment(path: str | Path, out: str | Path | None = None, progress: bool = True) -> dict:
    """Run every variant; returns {"metrics": rows, "actuators": rows, "out": Path}."""
    cfg = load_config(path)
    # build every variant's env once before writing anything: a bad variant fails fast, nothing is overwritten
    import gymnasium as gym

    import exo_gym  # noqa: F401
    from exo_gym.controllers import make_controller
    from exo_gym.registry import make_env

    for c in cfg["controllers"]:
        make_controller(c)
    for vname, vkw in cfg["variants"].items():
        try:
            make_env(cfg["env"], recovery=float(cfg["recoveries"][0]), **{**cfg["env_kwargs"], **vkw}).close()
        except ParameterError as e:
            raise ParameterError(f"config={str(path)!r}, variant {vname!r}: {e}") from None
        except gym.error.Error as e:
            raise ParameterError(f"config={str(path)!r}: env={cfg['env']!r}: {e}") from None
    from exo_gym.fileio import output_lock

    outp = Path(Path("runs") / cfg["name"] if out is None else out)
    with output_lock(outp):  # a second run into the folder is refused, not interleaved (creates the folder)
        return _run_locked(cfg, path, outp, progress)


#: an experiment's summary until the run has finished: its CSVs are the variants finished so far
PARTIAL_SUMMARY = """# partial results: this run is in progress or was interrupted

An `exo-gym experiment` run (pid {pid}) of config {config} is writing this folder: metrics.csv and actuators.csv
hold the variants it has finished so far; the summary and the figures are written when it finishes. An earlier
run's summary and figures were removed when this run started.
"""


def _run_locked(cfg: dict, path, outp: Path, progress: bool) -> dict:
    import os

    try:
        # an earlier run's summary and figures: not this one's
        mark_partial(outp, ("variants.png", "force_distribution.png"), PARTIAL_SUMMARY.format(pid=os.getpid(), config=str(path)))
        (outp / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
        fm = open(outp / "metrics.csv", "w", newline="")
        fa = open(outp / "actuators.csv", "w", newline="")
    except OSError as e:
        raise ParameterError(f"out={str(outp)!r} cannot be written: {e.strerror or e}") from None
    wm = csv.DictWriter(fm, fieldnames=("variant",) + METRIC_COLUMNS, extrasaction="ignore")
    wa = csv.DictWriter(fa, fieldnames=("variant",) + ACTUATOR_COLUMNS, extrasaction="ignore")
    wm.writeheader()
    wa.writeheader()
    rows_m, rows_a = [], []
    try:
        for vname, vkw in cfg["variants"].items():
            kw = dict(cfg.get("env_kwargs") or {})
            kw.update(vkw)
            res = evaluate(
                env_id=cfg["env"],
                controllers=tuple(cfg["controllers"]),
                recoveries=tuple(cfg["recoveries"]),
                episodes=int(cfg.get("episodes", 1)),
                seed=int(cfg.get("seed", 0)),
                out=None,
                env_kwargs=kw,
                progress=progress,
            )
            for r in res.metrics:
                r = {"variant": vname, **r}
                rows_m.append(r)
                wm.writerow(csv_row(r))
            for r in res.actuators:
                r = {"variant": vname, **r}
                rows_a.append(r)
                wa.writerow(csv_row(r))
            fm.flush()
            fa.flush()
    finally:
        fm.close()
        fa.close()
    summary = summarize(rows_m, rows_a)
    pngs = experiment_figures(rows_m, rows_a, outp, cfg["name"])
    from exo_gym.provenance import provenance_md

    figs = "".join(f"![{p.stem}]({p.name})\n\n" for p in pngs)
    (outp / "summary.md").write_text(
        f"# {cfg['name']}\n\n{cfg.get('description', '')}\n\n```\n{summary}\n```\n\n{figs}"
        + "\n".join(provenance_md(config=str(path)))
        + "\n"
    )
    return {"metrics": rows_m, "actuators": rows_a, "out": outp, "summary": summary, "config": cfg}


def summarize(rows_m: list[dict], rows_a: list[dict]) -> str:
    """One line per (variant, controller, recovery): means over joints, force split muscles/exotendons."""
    keys = []
    for r in rows_m:
        k = (r["variant"], r["controller"], r["recovery"])
        if k not in keys:
            keys.append(k)
    cw = max([5] + [len(str(k[1])) for k in keys])
    tiers = {r["controller"]: r.get("tier", "") for r in rows_m}
    head = (
        f"{'variant':<10} {'ctrl':<{cw}} {'tier':>10} {'recov':>5}  {'RMSE deg':>8} {'exo deg':>7} {'JRF rms N':>9} {'JRF peak N':>10}"
        f"  {'muscles N':>9} {'exotend N':>9} {'reserve mNm':>11}"
    )
    lines = [
        head,
        "(RMSE, exo-link angle RMS, JRF: means over MCP/PIP/DIP; forces: sums of mean tensions;"
        " reserve: the largest per-joint RMS)",
    ]
    for k in keys:
        jm = [r for r in rows_m if (r["variant"], r["controller"], r["recovery"]) == k]
        am = {r["actuator"]: r for r in rows_a if (r["variant"], r["controller"], r["recovery"]) == k}
        mus = sum(am[a]["force_mean_n"] for a in ("FDP", "FDS", "EDC", "EIP"))
        exo = sum(am[a]["force_mean_n"] for a in ("TFD", "TFP", "TE"))
        mean = lambda key: float(np.mean([r[key] for r in jm]))  # noqa: E731
        lines.append(
            f"{k[0]:<10} {k[1]:<{cw}} {tiers.get(k[1], ''):>10} {k[2]:5.2f}  {mean('rmse_deg'):8.2f} {mean('exo_rms_deg'):7.2f} {mean('jrf_rms_n'):9.2f}"
            f" {mean('jrf_peak_n'):10.2f}  {mus:9.2f} {exo:9.2f} {1e3 * max(r['reserve_rms_nm'] for r in jm):11.2f}"
        )
    return "\n".join(lines)


def experiment_figures(rows_m: list[dict], rows_a: list[dict], outp: Path, name: str) -> list[Path]:
    """The paper's figures from an experiment's rows: with several variants (seed 000 Figs. 8-9, the spring sets)
    ``variants.png``: RMSE, exo-link angle RMS and JRF RMS per joint, one bar per variant and controller; with
    several recovery levels (Fig. 10) ``force_distribution.png``: each actuator's mean tension against the
    recovery level, finger muscles solid and exotendons dashed, with the two sums. Legends sit outside the axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = []
    variants = list(dict.fromkeys(r["variant"] for r in rows_m))
    ctrls = list(dict.fromkeys(r["controller"] for r in rows_m))
    recs = sorted({float(r["recovery"]) for r in rows_m})
    joints = list(dict.fromkeys(r["joint"] for r in rows_m))
    if len(variants) > 1:
        fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
        keys = [(v, c) for v in variants for c in ctrls]
        width = 0.8 / len(keys)
        r0 = recs[0]
        for ax, (key, label) in zip(
            axes, (("rmse_deg", "finger RMSE [deg]"), ("exo_rms_deg", "exo-link angle RMS [deg]"), ("jrf_rms_n", "JRF RMS [N]"))
        ):
            for i, (v, c) in enumerate(keys):
                vals = [
                    next(
                        (
                            float(r[key])
                            for r in rows_m
                            if (r["variant"], r["controller"], r["joint"]) == (v, c, j) and float(r["recovery"]) == r0
                        ),
                        np.nan,
                    )
                    for j in joints
                ]
                ax.bar(np.arange(len(joints)) + (i - (len(keys) - 1) / 2) * width, vals, width, label=f"{v} / {c}")
            ax.set_xticks(range(len(joints)), [j.upper() for j in joints])
            ax.set_title(label)
        axes[-1].legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, title="variant / controller")
        fig.suptitle(f"{name}: recovery {r0:g}" + (f" (of {len(recs)} levels)" if len(recs) > 1 else ""))
        fig.tight_layout()
        out.append(outp / "variants.png")
        fig.savefig(out[-1], dpi=110)
        plt.close(fig)
    if len(recs) > 1:
        acts = list(dict.fromkeys(r["actuator"] for r in rows_a))
        from exo_gym.model.params import EXOTENDONS

        fig, axes = plt.subplots(1, len(variants) * len(ctrls), figsize=(6.5 * len(variants) * len(ctrls), 4.0), squeeze=False)
        for ax, (v, c) in zip(axes[0], [(v, c) for v in variants for c in ctrls]):

            def series(a):
                return [
                    next(
                        (
                            float(r["force_mean_n"])
                            for r in rows_a
                            if (r["variant"], r["controller"], r["actuator"]) == (v, c, a) and float(r["recovery"]) == rec
                        ),
                        np.nan,
                    )
                    for rec in recs
                ]

            mus = np.zeros(len(recs))
            exo = np.zeros(len(recs))
            for i, a in enumerate(acts):
                y = np.asarray(series(a))
                is_exo = a in EXOTENDONS
                ax.plot(recs, y, ls="--" if is_exo else "-", marker="o", ms=3, lw=1.2, color=f"C{i % 10}", label=a)
                if is_exo:
                    exo += np.nan_to_num(y)
                else:
                    mus += np.nan_to_num(y)
            ax.plot(recs, mus, color="k", lw=2.2, label="finger muscles (sum)")
            ax.plot(recs, exo, color="k", lw=2.2, ls="--", label="exotendons (sum)")
            ax.set_xlabel("recovery level (cap u_max on finger-muscle excitation)")
            ax.set_ylabel("mean tension [N]")
            ax.set_title(f"{v} / {c}")
        axes[0, -1].legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)
        fig.suptitle(f"{name}: force distribution against recovery (seed 000 Fig. 10)")
        fig.tight_layout()
        out.append(outp / "force_distribution.png")
        fig.savefig(out[-1], dpi=110)
        plt.close(fig)
    return out
