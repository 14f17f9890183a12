"""``exo-gym fit-moment-arms`` and ``exo-gym optimize-moment-arms`` (seed 000 §III-C, Step 3 of its framework).

fit-moment-arms DATA.csv   ->  OUT/fits.json, OUT/table_I.md, OUT/fits.png        (Table I, Fig. 4)
optimize-moment-arms       ->  OUT/muscle_paths.yaml, OUT/report.md,
                               OUT/before_after.png, OUT/paths.png                 (Figs. 6-7)

``OUT/muscle_paths.yaml`` is what every environment takes as ``muscle_paths=`` (and the CLI as
``--muscle-paths``). It is rewritten after each muscle, so an interrupted run keeps the finished muscles.
"""

from __future__ import annotations

import datetime as _dt
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from exo_gym.errors import ParameterError, check_choice
from exo_gym.fidelity.moment_data import (
    DEFAULT_DATA,
    fit_moment_arms,
    load_fits,
    plot_fits,
    read_moment_arm_csv,
    save_fits,
    table_i,
)
from exo_gym.fidelity.optimize import finger_of, optimize_paths, plot_before_after, plot_paths
from exo_gym.fileio import out_dir
from exo_gym.model.build import build_model
from exo_gym.model.params import JOINTS, FingerParams, ModelParams
from exo_gym.model.paths import load_path_offsets


def _shown(path: str | Path) -> str:
    """A path as the user would type it: relative to the working directory when under it."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def _params(subject: str, finger: str) -> ModelParams:
    return ModelParams(finger=FingerParams(subject=subject, finger=finger))


def fit(data: str | Path, out: str | Path, subject: str = "TH1", finger: str = "index", degree: int = 2) -> dict:
    """Fit the data (normalised to the model finger) and write fits.json, table_I.md and fits.png."""
    params = _params(subject, finger)
    L = sum(params.finger.lengths) * 1e3
    rows = read_moment_arm_csv(data)
    fits = fit_moment_arms(rows, L, dict(zip(JOINTS, params.finger.rom_deg)), degree)
    out = out_dir(out)
    save_fits(fits, out / "fits.json", L, _shown(data))
    unscaled = sum(f.unscaled_rows for f in fits.values())
    lines = [
        f"# Moment-arm fits ({subject} {finger}, model finger length {L:.0f} mm)",
        "",
        f"Data: `{_shown(data)}` ({len(rows)} rows from {len({r.source for r in rows})} sources); "
        f"polynomials of degree {degree} (lower where a fit has too few distinct angles: see 'degree'), "
        f"m(theta) = c0 + c1 theta + c2 theta^2 + ... [mm, theta in deg].",
        "",
        table_i(fits),
        "",
        "| fit | " + " | ".join(f"c{k}" for k in range(degree + 1)) + " | sources |",
        "|---|" + "---|" * (degree + 2),
    ]
    for f in fits.values():
        c = list(f.coeffs) + [0.0] * (degree + 1 - len(f.coeffs))
        lines.append(f"| {f.muscle} {f.joint.upper()} | " + " | ".join(f"{v:.4g}" for v in c) + f" | {', '.join(f.sources)} |")
    if unscaled:
        lines += ["", f"{unscaled} row(s) give no specimen finger length and are used unscaled."]
    if any(not f.posture_reported for f in fits.values()):
        lines += [
            "",
            "Fits marked 'no posture' come from values reported without a joint angle: a constant, taken "
            "to hold over the joint's flexion range in the model (not extrapolated into hyperextension).",
        ]
    (out / "table_I.md").write_text("\n".join(lines) + "\n")
    plot_fits(rows, fits, L, out / "fits.png")
    return {"fits": fits, "table": table_i(fits), "out": out}


def optimize(
    out: str | Path,
    data: str | Path | None = None,
    fits_path: str | Path | None = None,
    subject: str = "TH1",
    finger: str = "index",
    epsilon_mm: float = 2.0,
    muscles: list[str] | None = None,
    n_grid: int = 19,
    hold_unfitted: bool = True,
    progress: bool = True,
    init_paths: str | Path | None = None,
    hand: str = "mobl",
) -> dict:
    """Optimise the muscle paths of ``hand`` ('mobl': MyoHand's sites, ``exo_gym.fidelity.mobl_paths``;
    'parametric': its sites and wrap cylinders) toward the fits; write muscle_paths.yaml, report.md and the two
    figures. ``init_paths`` (a muscle-path file) is the start X0, e.g. an earlier run's file to add muscles to it.
    """
    if data is not None and fits_path is not None:
        raise ParameterError("give either --data or --fits, not both")
    check_choice("hand", hand, ("mobl", "parametric"))
    params = _params(subject, finger)
    if hand == "mobl":
        from exo_gym.model.hands.mobl import MoblHand, MoblParams

        start = load_path_offsets(init_paths) if init_paths is not None else None
        if start is not None and start.hand != "mobl":
            raise ParameterError(
                f"init_paths={str(init_paths)!r} is a hand={start.hand!r} file; hand='mobl' needs a hand: mobl file"
            )
        initial = MoblHand(MoblParams(finger=params.finger))
        params = MoblHand(MoblParams(finger=params.finger, paths=start))
        build_model(params, None)  # the start itself must be a valid path (errors name the file's problem)
    else:
        initial = params
        if init_paths is not None:
            params = replace(params, paths=load_path_offsets(init_paths))
            build_model(params)  # the start itself must be a valid path (errors name the file's problem)
    out = out_dir(out)
    if fits_path is not None:
        fits = load_fits(fits_path, sum(finger_of(initial).lengths) * 1e3)
        source = _shown(fits_path)
    else:
        data = data or DEFAULT_DATA
        fits = fit(data, out, subject, finger)["fits"]
        source = _shown(data)
    fits_used = {k: f for k, f in fits.items() if not muscles or f.muscle in muscles}
    done: list = []
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        n = len(muscles) if muscles else len({f.muscle for f in fits.values()})
        bar = tqdm(total=n, desc="optimising muscle paths", unit="muscle")
    paths_file = out / "muscle_paths.yaml"

    def provenance() -> dict:
        return {
            "command": "exo-gym optimize-moment-arms",
            "hand": hand,
            "fitted_to": source,
            "subject": subject,
            "finger": finger,
            "init_paths": None if init_paths is None else _shown(init_paths),
            "epsilon_mm": epsilon_mm,
            "grid": n_grid,
            "hold_unfitted": hold_unfitted,
            "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "objective_mm2": {r.muscle: {"initial": round(r.j0, 6), "optimised": round(r.j, 6)} for r in done},
        }

    def on_muscle(r, offsets) -> None:  # save after every muscle: an interrupt keeps the finished ones
        done.append(r)
        offsets.save(paths_file, provenance())
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"{r.muscle}: eq.2 {r.j0:.2f} -> {r.j:.2f} mm^2")

    try:
        if hand == "mobl":
            from exo_gym.fidelity.mobl_paths import optimize_mobl_paths

            offsets, results = optimize_mobl_paths(
                fits_used, params, epsilon_mm, muscles, n_grid, hold_unfitted, progress=on_muscle
            )
        else:
            offsets, results = optimize_paths(fits_used, params, epsilon_mm, muscles, n_grid, hold_unfitted, progress=on_muscle)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0  # (muscle_paths.yaml was written after the last muscle)
    if hand == "mobl":
        from exo_gym.model.hands.mobl import MoblHand

        after = MoblHand(replace(params.params, paths=offsets if offsets.entries else None))
    else:
        after = replace(params, paths=offsets)
    plot_before_after(fits_used, initial, after, out / "before_after.png")
    plot_paths(initial, after, [r.muscle for r in results], out / "paths.png")
    report = _report(results, fits_used, epsilon_mm, source, subject, finger, wall, hand)
    (out / "report.md").write_text(report)
    return {"offsets": offsets, "results": results, "report": report, "out": out, "wall_s": wall}


def _report(results, fits, eps, source, subject, finger, wall, hand="parametric") -> str:
    lines = [
        f"# Muscle-path optimisation ({subject} {finger}, hand='{hand}')",
        "",
        f"Targets: `{source}`; bounds X0 +/- {eps:g} mm; seed 000 eq. 2 per muscle, scipy trust-constr "
        f"(interior point). Wall time {wall:.1f} s.",
        "",
        "| muscle | eq. 2 initial (mm^2) | eq. 2 optimised (mm^2) | joint | target | RMSE initial (mm) | RMSE optimised (mm) | within 2 % of a bound | iterations |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        tol = 0.02 * eps  # interior point stops just inside an active bound
        at_bound = int(np.sum((np.abs(r.x - r.lower) < tol) | (np.abs(r.x - r.upper) < tol)))
        for i, (j, v0) in enumerate(r.rmse0.items()):
            kind = "fit" if f"{r.muscle}_{j}" in fits else "held (initial model)"
            head = f"| {r.muscle} | {r.j0:.3f} | {r.j:.3f} |" if i == 0 else "| | | |"
            tail = f" {at_bound}/{len(r.x)} | {r.nit} |" if i == 0 else " | |"
            lines.append(f"{head} {j.upper()} | {kind} | {v0:.3f} | {r.rmse[j]:.3f} |{tail}")
    lines += [
        "",
        "Largest offsets (mm at the reference finger length):"
        if hand == "parametric"
        else "Largest offsets (mm at the subject's size, (dx, dz) of MyoHand's sites in their body frames):",
        "",
    ]
    for r in results:
        k = np.argsort(-np.abs(r.x - r.x0))[:4]
        items = ", ".join(f"{r.layout[i][0]}.{('dx', 'dz', 'dr')[r.layout[i][2]]} {r.x[i] - r.x0[i]:+.2f}" for i in k)
        lines.append(f"- {r.muscle}: {items}" + (f" ({r.message})" if "kept the initial" in r.message else ""))
    return "\n".join(lines) + "\n"


def print_fit_summary(res: dict) -> None:
    print(res["table"])
    print(f"wrote {res['out'] / 'fits.json'}, {res['out'] / 'table_I.md'}, {res['out'] / 'fits.png'}")


def print_optimize_summary(res: dict) -> None:
    print(res["report"])
    out = res["out"]
    print(
        f"wrote {out / 'muscle_paths.yaml'} (use it as --muscle-paths or muscle_paths=), {out / 'report.md'}, "
        f"{out / 'before_after.png'}, {out / 'paths.png'}"
    )


__all__ = ["fit", "optimize"]
