"""The files a design study writes from its trials: ``trials.csv``, ``pareto.csv``, ``best_design.yaml``, the
figures and ``summary.md``."""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import numpy as np

from exo_gym.experiments.design_config import LABELS, OBJECTIVES, config_hash, design_values
from exo_gym.experiments.design_scoring import weighted_levels


def write_csv(path: Path, rows: list[dict]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.10g}" if isinstance(v, float) else v) for k, v in r.items()})
    os.replace(tmp, path)


def trial_rows(cfg: dict, study, ref: dict) -> list[dict]:
    """One row per trial of the study (every state)."""
    rows = []
    for t in study.get_trials(deepcopy=False):
        res = t.user_attrs.get("result") or {}
        row = {"trial": t.number, "state": t.state.name, "feasible": t.user_attrs.get("feasible", "")}
        if t.values is not None:
            if cfg["mode"] == "weighted":
                row["objective"] = t.values[0]
            else:
                row.update({"obj_tracking": t.values[0], "obj_jrf": t.values[1], "obj_force": t.values[2]})
        row.update({k: t.params.get(k, "") for k in cfg["variables"]})
        lv = res.get("levels") or {}
        j = weighted_levels(cfg, lv, ref) if len(lv) == len(ref) else {}
        for r, m in lv.items():
            for k in (*OBJECTIVES, "saturation"):
                row[f"{k}@{r}"] = m[k]
            if r in j:
                row[f"weighted@{r}"] = j[r]
        row["error"] = res.get("error") or ("unstable" if res.get("unstable") else "")
        row["duration_s"] = res.get("duration_s", "")
        rows.append(row)
    return rows


def best_trial(cfg: dict, study):
    """The chosen design: the feasible trial with the least weighted objective (pareto mode: the front member
    with the least weighted objective, by the config's weights)."""
    from optuna.trial import TrialState

    ref = study.user_attrs["baselines"]
    ref = ref[next(iter(ref))]["levels"]
    ok = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)) if t.user_attrs.get("feasible")]
    if not ok:
        return None

    def score(t):
        j = weighted_levels(cfg, t.user_attrs["result"]["levels"], ref)
        return float(np.mean(list(j.values())))

    if cfg["mode"] == "pareto":
        front = {t.number for t in pareto_front(ok)}
        ok = [t for t in ok if t.number in front]
    return min(ok, key=score)


def pareto_front(trials) -> list:
    """The non-dominated trials (all objectives minimised)."""
    vals = [np.asarray(t.values) for t in trials]
    out = []
    for i, v in enumerate(vals):
        if not any(np.all(u <= v) and np.any(u < v) for k, u in enumerate(vals) if k != i):
            out.append(trials[i])
    return out


def write_tables(cfg, study, folder: Path, ref: dict) -> None:
    from exo_gym.devices.design import write_design

    write_csv(folder / "trials.csv", trial_rows(cfg, study, ref))
    best = best_trial(cfg, study)
    if best is not None:
        vals = design_values(cfg["device"], best.params, cfg["env_kwargs"])
        j = weighted_levels(cfg, best.user_attrs["result"]["levels"], ref)
        write_design(
            folder / "best_design.yaml",
            cfg["device_name"],
            vals,
            header=f"exo-gym optimize-design: trial {best.number} of study {cfg['name']!r} (config hash "
            f"{config_hash(cfg)})\nweighted objective per recovery level (reference = 1): "
            + ", ".join(f"{r}: {v:.4f}" for r, v in j.items())
            + f"\nrun it: exo-gym evaluate --env {cfg['tasks'][0]} --env-kwargs design={folder / 'best_design.yaml'}",
        )


def write_figures(cfg, study, folder: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from optuna.trial import TrialState

    base = study.user_attrs["baselines"]
    ref = base[next(iter(base))]["levels"]
    done = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))]
    if not done:
        return
    feas = [t for t in done if t.user_attrs.get("feasible")]

    def mean_j(t):
        return float(np.mean(list(weighted_levels(cfg, t.user_attrs["result"]["levels"], ref).values())))

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    xs = [t.number for t in feas]
    ys = [mean_j(t) for t in feas]
    ax.scatter(xs, ys, s=14, color="C0", alpha=0.6, label="feasible trial")
    inf = [t.number for t in done if not t.user_attrs.get("feasible")]
    if inf:
        top = max(ys) if ys else 1.0
        ax.scatter(inf, [top] * len(inf), marker="x", color="C3", s=20, label="infeasible trial (at the top)")
    if feas:
        order = np.argsort(xs)
        best = np.minimum.accumulate(np.asarray(ys)[order])
        ax.step(np.asarray(xs)[order], best, where="post", color="k", lw=1.5, label="best so far")
    for i, (n, r) in enumerate(base.items()):
        v = float(np.mean(list(weighted_levels(cfg, r["levels"], ref).values())))
        ax.axhline(v, color=f"C{i + 1}", ls="--", lw=1, label=f"baseline {n}: {v:.3f}")
    ax.set_xlabel("trial")
    ax.set_ylabel(f"weighted objective (reference {next(iter(base))} = 1)")
    ax.set_title(f"{cfg['name']}: convergence ({cfg['sampler']}, {len(done)} trials)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    fig.tight_layout()
    fig.savefig(folder / "convergence.png", dpi=120)
    plt.close(fig)
    if cfg["mode"] != "pareto" and len(feas) < 2:
        return
    # tracking vs JRF, colour = force: the trade-off (pareto mode: the front; weighted mode: the cloud)
    pts = [
        (
            float(np.mean([m["tracking"] for m in t.user_attrs["result"]["levels"].values()])),
            float(np.mean([m["jrf"] for m in t.user_attrs["result"]["levels"].values()])),
            float(np.mean([m["force"] for m in t.user_attrs["result"]["levels"].values()])),
            t,
        )
        for t in feas
    ]
    if not pts:
        return

    def means(t_levels):
        lv = list(t_levels.values())
        return float(np.mean([m["tracking"] for m in lv])), float(np.mean([m["jrf"] for m in lv]))

    front = pareto_front([p[3] for p in pts]) if cfg["mode"] == "pareto" else []
    best = best_trial(cfg, study)
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4.6))
    # left: every feasible trial; right: zoomed on the front (or the best tenth), the baselines and the choice
    if front:
        near = [means(t.user_attrs["result"]["levels"]) for t in front]
    else:
        k = max(len(pts) // 10, 1)
        near = [(p[0], p[1]) for p in sorted(pts, key=lambda p: p[0])[:k]]
    near += [means(r["levels"]) for r in base.values()][-1:]  # the nearest seed design (its last: 'low') in view
    x_hi, y_lo, y_hi = max(x for x, _ in near), min(y for _, y in near), max(y for _, y in near)
    for ax, zoom in zip(axes, (False, True)):
        sc = ax.scatter(
            [p[0] for p in pts],
            [p[1] for p in pts],
            c=[p[2] for p in pts],
            cmap="viridis",
            s=18,
            alpha=0.8,
            label="feasible trial (colour: force)",
        )
        if front:
            f = sorted(means(t.user_attrs["result"]["levels"]) for t in front)
            ax.scatter(
                *zip(*f), facecolors="none", edgecolors="k", s=60, label=f"Pareto front ({len(front)} designs, 3 objectives)"
            )
        for i, (n, r) in enumerate(base.items()):
            ax.scatter(
                *[[v] for v in means(r["levels"])],
                marker="*",
                s=160,
                color=f"C{i + 1}",
                edgecolors="k",
                label=f"baseline design {n}",
            )
        if best is not None:
            ax.scatter(
                *[[v] for v in means(best.user_attrs["result"]["levels"])],
                marker="D",
                s=70,
                facecolors="none",
                edgecolors="C3",
                linewidths=2,
                label=f"best_design.yaml (trial {best.number})",
            )
        ax.set_xlabel(LABELS["tracking"] + " (mean over levels)")
        ax.set_ylabel(LABELS["jrf"])
        if zoom:
            pad = 0.08 * (y_hi - y_lo + 1e-9)
            ax.set_xlim(0.0, 1.15 * x_hi)
            ax.set_ylim(y_lo - pad, y_hi + pad)
            ax.set_title("zoom: front and seed designs")
        else:
            ax.set_title("all feasible trials")
    fig.colorbar(sc, ax=axes, label=LABELS["force"] + " (mean over levels)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle(f"{cfg['name']}: tracking vs joint reaction force")
    fig.subplots_adjust(bottom=0.25, top=0.86, wspace=0.3, right=0.78)
    fig.savefig(folder / ("pareto.png" if cfg["mode"] == "pareto" else "tradeoff.png"), dpi=120)
    plt.close(fig)


def write_summary(cfg, study, folder: Path, log: list[dict]) -> None:
    from optuna.trial import TrialState

    base = study.user_attrs["baselines"]
    ref_name = next(iter(base))
    ref = base[ref_name]["levels"]
    trials = study.get_trials(deepcopy=False)
    done = [t for t in trials if t.state == TrialState.COMPLETE]
    feas = [t for t in done if t.user_attrs.get("feasible")]
    best = best_trial(cfg, study)
    lines = [
        f"# Design study `{cfg['name']}`",
        "",
        f"Device `{cfg['device']}`, controller `{cfg['controller']}`, tasks {', '.join(f'`{t}`' for t in cfg['tasks'])}, "
        f"recovery levels {', '.join(f'{r:g}' for r in cfg['recoveries'])}, episode seed {cfg['seed']}; mode "
        f"`{cfg['mode']}`, sampler `{cfg['sampler']}`; config hash `{config_hash(cfg)}`.",
        "",
        f"Trials: {len(done)} finished ({len(feas)} feasible, {len(done) - len(feas)} infeasible), "
        f"{len([t for t in trials if t.state == TrialState.FAIL])} failed or interrupted (their parameters are queued "
        "again), study in `study.db`.",
        "",
    ]
    tot_new = sum(r["new_trials"] for r in log)
    tot_wall = sum(r["wall_s"] for r in log)
    lines.append("Runs of this study (wall time includes the baselines' first scoring):")
    lines.append("")
    lines.append("| run | backend | workers | new trials | wall [s] | trials/min |")
    lines.append("|---|---|---|---|---|---|")
    for i, r in enumerate(log):
        tpm = 60 * r["new_trials"] / r["wall_s"] if r["wall_s"] > 0 else 0.0
        cut = "" if r.get("ended") else " (killed; up to its last trial)"
        lines.append(f"| {i + 1}{cut} | {r['backend']} | {r['workers']} | {r['new_trials']} | {r['wall_s']:.1f} | {tpm:.1f} |")
    if tot_wall > 0:
        lines += ["", f"All runs: {tot_new} trials in {tot_wall:.1f} s = {60 * tot_new / tot_wall:.1f} trials/min."]
    w = cfg["objectives"]
    lines += [
        "",
        "Weighted objective J = sum_i w_i m_i / m_i("
        + ref_name
        + ") / sum_i w_i per recovery level, weights "
        + ", ".join(f"{k} {v:g}" for k, v in w.items())
        + f"; `{ref_name}` scores 1, lower is better.",
    ]
    if best is None:
        lines += ["", "No feasible design yet."]
    else:
        designs = {
            f"optimum (trial {best.number})": best.user_attrs["result"]["levels"],
            **{n: r["levels"] for n, r in base.items()},
        }
        lines += [
            "",
            "## The optimum against the baselines",
            "",
            "| recovery | design | tracking RMSE [deg] | device force [N] | JRF RMS [N] | saturated steps | J |",
            "|---|---|---|---|---|---|---|",
        ]
        jall = {n: weighted_levels(cfg, lv, ref) for n, lv in designs.items()}
        for r in ref:
            for n, lv in designs.items():
                m = lv[r]
                lines.append(
                    f"| {r} | {n} | {m['tracking']:.3f} | {m['force']:.3f} | {m['jrf']:.3f} | "
                    f"{100 * m['saturation']:.1f} % | {jall[n][r]:.4f} |"
                )
        bname = next(iter(designs))
        lines += [
            "",
            "Change of the optimum against each baseline (negative: the optimum is lower, i.e. better):",
            "",
            "| recovery | against | tracking | force | JRF | J | optimum better on J |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in ref:
            for n in base:
                o, b = designs[bname][r], base[n]["levels"][r]
                pct = {k: 100 * (o[k] - b[k]) / b[k] if b[k] else math.nan for k in OBJECTIVES}
                jo, jb = jall[bname][r], jall[n][r]
                lines.append(
                    f"| {r} | {n} | {pct['tracking']:+.1f} % | {pct['force']:+.1f} % | {pct['jrf']:+.1f} % | "
                    f"{jo - jb:+.4f} | {'yes' if jo < jb else 'no'} |"
                )
        vals = design_values(cfg["device"], best.params, cfg["env_kwargs"])
        shown = {k: v for k, v in vals.items() if isinstance(v, (int, float, list))}
        lines += [
            "",
            "Optimum design (`best_design.yaml`): "
            + ", ".join(f"{k} = {[round(x, 1) for x in v] if isinstance(v, list) else f'{v:.4g}'}" for k, v in shown.items()),
            "",
            f"Run it: `exo-gym evaluate --env {cfg['tasks'][0]} --controller {cfg['controller']} "
            f"--env-kwargs design={folder / 'best_design.yaml'}`",
        ]
        if cfg["mode"] == "pareto":
            front = pareto_front(feas)
            lines += [
                "",
                f"## Pareto front ({len(front)} of {len(feas)} feasible designs; objectives: mean tracking, JRF, "
                "force over the levels)",
                "",
            ]
            for n, r in base.items():
                lv = r["levels"].values()
                v = np.array([np.mean([m[k] for m in lv]) for k in ("tracking", "jrf", "force")])
                dom = [t.number for t in front if np.all(np.asarray(t.values) <= v) and np.any(np.asarray(t.values) < v)]
                lines.append(
                    f"- `{n}` (tracking {v[0]:.3f} deg, JRF {v[1]:.3f} N, force {v[2]:.3f} N): "
                    + (
                        f"dominated by {len(dom)} front designs (trials {', '.join(map(str, dom[:12]))}"
                        f"{' ...' if len(dom) > 12 else ''})"
                        if dom
                        else "not dominated by any design found"
                    )
                )
            lines += ["", "![Pareto](pareto.png)"]
        elif (folder / "tradeoff.png").is_file():
            lines += ["", "![trade-off](tradeoff.png)"]
    lines += [
        "",
        "![convergence](convergence.png)",
        "",
        f"Watch a long run: `optuna-dashboard sqlite:///{(folder / 'study.db').resolve()}` (pip install optuna-dashboard; "
        "it serves on 127.0.0.1:8080).",
        "",
    ]
    from exo_gym.provenance import provenance_md

    lines += provenance_md(config_hash=config_hash(cfg))
    (folder / "summary.md").write_text("\n".join(lines))
