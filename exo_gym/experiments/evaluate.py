"""``exo-gym evaluate``: controllers x recovery levels under one protocol -> metrics.csv, actuators.csv.

Each (controller, recovery) cell runs ``episodes`` episodes (seeds ``seed .. seed + episodes - 1``); the
rows are the means over episodes. A device that declares its own metrics (``metrics_file``, e.g. the
linkage's ``linkage.csv``) gets them per cell too, from each episode and the same episode on the bare hand
(``device="none"``, controller ``none``). Rows are appended and flushed as each cell finishes, so an interrupted
run keeps every finished cell.
"""

from __future__ import annotations

import contextlib
import csv
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from exo_gym import metrics as M
from exo_gym.controllers import make_controller
from exo_gym.controllers.base import ZeroController, check_actions
from exo_gym.errors import ParameterError, check_int, check_range
from exo_gym.fileio import output_lock
from exo_gym.model.params import JOINTS
from exo_gym.registry import check_env_id, make_env
from exo_gym.rollout import Rollout, rollout

#: metrics that also get the half-width of their 95 % confidence interval over episodes (``<key>_ci95``,
#: Student's t on the episodes' values; NaN with one episode)
CI_KEYS = ("rmse_deg", "max_error_deg", "overshoot_pct", "jrf_rms_n", "jrf_peak_n")
METRIC_COLUMNS = (
    "controller",
    "recovery",
    "joint",
    "rmse_deg",
    "max_error_deg",
    "overshoot_pct",
    "steady_state_error_deg",
    "rise_time_s",
    "settling_time_s",
    "jrf_peak_n",
    "jrf_rms_n",
    "exo_rms_deg",
    "reserve_rms_nm",
    "reserve_peak_nm",
    "exo_reserve_rms_nm",
    "episodes",
    "unstable",
    "outside_envelope",
    *(k + "_ci95" for k in CI_KEYS),
)
ACTUATOR_COLUMNS = ("controller", "recovery", "actuator", "force_mean_n", "force_peak_n", "excitation_mean", "episodes")


_JOINT_KEYS = (
    "rmse_deg",
    "max_error_deg",
    "steady_state_error_deg",
    "jrf_peak_n",
    "jrf_rms_n",
    "exo_rms_deg",
    "overshoot_pct",
    "rise_time_s",
    "settling_time_s",
    "reserve_rms_nm",
    "reserve_peak_nm",
    "exo_reserve_rms_nm",
)


def joint_metrics(ro: Rollout) -> dict[str, np.ndarray]:
    """Per-joint metrics of one rollout (arrays of length 3); nan when it is too short (blew up at once)."""
    if ro.n < 2:
        return {k: np.full(3, np.nan) for k in _JOINT_KEYS}
    out = {
        "rmse_deg": M.rmse_deg(ro.q, ro.q_ref),
        "max_error_deg": M.max_error_deg(ro.q, ro.q_ref),
        "steady_state_error_deg": M.steady_state_error_deg(ro.t, ro.q, ro.q_ref, window_s=0.5),
        "jrf_peak_n": M.force_peak_n(ro.jrf),
        "jrf_rms_n": M.force_rms_n(ro.jrf),
    }
    nj = ro.q.shape[1]
    # one device link per finger joint (serial: the exo links; linkage: hinges A, C, E); nan otherwise (none)
    out["exo_rms_deg"] = np.degrees(np.sqrt(np.mean(ro.q_exo**2, axis=0))) if ro.q_exo.shape[1] == nj else np.full(nj, np.nan)
    res = ro.reserve if ro.reserve is not None else np.zeros((ro.n, nj))  # finger joints, then the device's links
    out["reserve_rms_nm"] = np.sqrt(np.mean(res[:, :nj] ** 2, axis=0))
    out["reserve_peak_nm"] = np.abs(res[:, :nj]).max(axis=0)
    out["exo_reserve_rms_nm"] = np.sqrt(np.mean(res[:, nj:] ** 2, axis=0)) if res.shape[1] == 2 * nj else np.full(nj, np.nan)
    if ro.is_step:
        out.update(step_response_metrics(ro))
    else:
        out["overshoot_pct"] = M.tracking_overshoot_pct(ro.q, ro.q_ref)
        out["rise_time_s"] = np.full(3, np.nan)
        out["settling_time_s"] = np.full(3, np.nan)
    return out


def step_response_metrics(ro: Rollout) -> dict[str, np.ndarray]:
    """Overshoot, 10-90 % rise time and 2 % settling time of the reference's jump, per joint.

    Row ``jump`` is the first sample whose reference is the target; its state was still produced under
    the old reference (the controller sees the target from that instant on), so the response starts
    there: t0 = t[jump], y0 = q[jump], settling counted from t0. nan when the record holds no jump or
    fewer than 3 samples after it (e.g. an episode that blew up before the step).
    """
    nan = {k: np.full(3, np.nan) for k in ("overshoot_pct", "rise_time_s", "settling_time_s")}
    moved = np.any(np.abs(ro.q_ref - ro.q_ref[0]) > 1e-12, axis=1)
    if not moved.any():
        return nan
    jump = int(np.argmax(moved))
    if ro.n - jump < 3:
        return nan
    sm = M.step_metrics(ro.t[jump:], ro.q[jump:], ro.q_ref[-1], ro.q[jump])
    return {
        "overshoot_pct": sm["overshoot_pct"],
        "rise_time_s": sm["rise_time_s"],
        "settling_time_s": sm["settling_time_s"] - ro.t[jump],
    }


def actuator_metrics(ro: Rollout) -> dict[str, np.ndarray]:
    """Per-actuator mean/peak tension and mean excitation of one rollout."""
    if ro.n < 1:
        return {k: np.full(len(ro.actuators), np.nan) for k in ("force_mean_n", "force_peak_n", "excitation_mean")}
    return M.actuator_stats(np.maximum(ro.tension, 0.0), np.clip(ro.excitation, 0.0, 1.0))


@dataclass
class EvalResult:
    metrics: list[dict]
    actuators: list[dict]
    rollouts: dict[tuple[str, float], Rollout]
    device: list[dict] = field(default_factory=list)  # the device's own metrics per (controller, recovery), if any
    device_file: str | None = None  # where they were written (e.g. linkage.csv)
    device_text: str = ""  # the device's own summary of them (its ``format_metrics``)
    muscles: tuple[str, ...] = ()  # the env's muscles (the rest of ``actuators`` are the device's)


#: the env keywords that make episodes differ by seed (exo_gym.variability)
VARIABILITY_KEYS = (
    "weakness_range",
    "hypertonia_range",
    "spasticity_range",
    "task_ranges",
    "init_noise_deg",
    "sensor_noise_deg",
    "sensor_noise_deg_s",
)


def evaluation_kwargs(env_id: str, env_kwargs: dict, episodes: int, nominal: bool = False) -> dict:
    """The env kwargs ``exo-gym evaluate`` runs: with several episodes per cell, the id's registered
    ``variability`` (envs/*.yaml) under the caller's kwargs, unless the caller set any variability itself or
    asked for the ``nominal`` env; with one episode, the caller's kwargs alone."""
    from exo_gym.registry import EVAL_VARIABILITY

    kw = dict(env_kwargs or {})
    if nominal or episodes <= 1 or any(k in kw for k in VARIABILITY_KEYS):
        return kw
    return {**EVAL_VARIABILITY.get(env_id, {}), **kw}


def ci95(values) -> float:
    """Half-width of the 95 % confidence interval of the mean of ``values`` (Student's t, n - 1 degrees of
    freedom; NaNs dropped); NaN for fewer than two values."""
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
    if len(v) < 2:
        return float("nan")
    from scipy.stats import t

    return float(t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / math.sqrt(len(v)))


def csv_row(row: dict) -> dict:
    """A result row with floats written to 6 significant digits (every CSV exo-gym writes)."""
    return {k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()}


class _CsvFile:
    """A results CSV that grows a cell at a time and is always whole on disk: :meth:`stage` writes all its rows
    to a temporary file, :meth:`commit` renames that over it (an interrupted or killed run leaves the cells
    finished so far, a reader never sees half a row, and an earlier run's file stays untouched until this
    run has a cell)."""

    def __init__(self, path: Path, columns: tuple[str, ...]):
        self.path, self.columns = Path(path), columns
        self.tmp = self.path.with_name(self.path.name + ".tmp")
        self.rows: list[dict] = []
        self.tmp.touch()  # an unwritable folder is an error now, before any rollout
        self.tmp.unlink()

    def stage(self, rows: list[dict]) -> None:
        self.rows.extend(csv_row(r) for r in rows)
        with open(self.tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.columns, extrasaction="ignore")
            w.writeheader()
            w.writerows(self.rows)

    def commit(self) -> None:
        os.replace(self.tmp, self.path)


def evaluate(
    env_id: str = "exo_gym/Sinusoid-v0",
    controllers: tuple = ("pid", "none"),
    recoveries: tuple[float, ...] = (0.0, 0.15, 0.5, 0.85),
    episodes: int = 1,
    seed: int = 0,
    out: str | Path | None = None,
    env_kwargs: dict | None = None,
    progress: bool = True,
) -> EvalResult:
    """Run every controller at every recovery level; write CSVs to ``out`` if given."""
    episodes, seed = check_int("episodes", episodes, 1), check_int("seed", seed, 0)
    if not controllers:
        raise ParameterError("controllers=() is empty; give at least one controller")
    recoveries = tuple(check_range("recovery", r, 0.0, 1.0) for r in recoveries)
    if not recoveries:
        raise ParameterError("recoveries=() is empty; give at least one recovery level in [0, 1]")
    if env_kwargs and ("recovery" in env_kwargs or "recovery_range" in env_kwargs):
        raise ParameterError("env_kwargs must not set the recovery: it is the evaluation's own axis (recoveries)")
    import exo_gym  # noqa: F401  (registers the envs)

    check_env_id(env_id)
    kw = dict(env_kwargs or {})
    probe = make_env(env_id, recovery=recoveries[0], **kw)  # validates the env kwargs ...
    ctrls = [make_controller(c, probe) for c in controllers]  # ... and every controller before anything runs
    for c in ctrls:
        check_actions(c, probe)  # a controller that cannot drive this env (or returns the wrong shape) says so now
    dev = probe.unwrapped.device
    muscles = probe.unwrapped.layout.muscles
    probe.close()
    dev_file = dev.metrics_file
    # the same episode on the bare hand, for device metrics that compare against it
    bare_kw = {k: v for k, v in kw.items() if k not in dev.options} | {"device": "none"}
    writers = None
    lock = contextlib.ExitStack()
    if out is not None:
        outp = Path(out)
        lock.enter_context(output_lock(outp))  # re-entered if the CLI holds it already
        try:
            outp.mkdir(parents=True, exist_ok=True)
            writers = (_CsvFile(outp / "metrics.csv", METRIC_COLUMNS), _CsvFile(outp / "actuators.csv", ACTUATOR_COLUMNS))
            if dev_file:
                writers += (_CsvFile(outp / dev_file, dev.metric_columns),)
        except OSError as e:
            lock.close()
            raise ParameterError(f"out={str(out)!r} cannot be written: {e.strerror or e}") from None
    cells = [(c, r) for c in ctrls for r in recoveries]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(cells) * episodes, desc="evaluate", unit="ep", file=sys.stderr, leave=False)
    res = EvalResult([], [], {}, device_file=dev_file, muscles=muscles)
    try:
        for ctrl, r in cells:
            env = make_env(env_id, recovery=r, **kw)
            jm, am, dm, unstable, outside = [], [], [], 0, 0
            bare = make_env(env_id, recovery=r, **bare_kw) if dev_file else None
            for ep in range(episodes):
                ro = rollout(env, ctrl, seed=seed + ep)
                if dev_file:
                    ro0 = rollout(bare, ZeroController(), seed=seed + ep)
                    dm.append(env.unwrapped.device.episode_metrics(env.unwrapped, ro, ro0))
                jm.append(joint_metrics(ro))
                am.append(actuator_metrics(ro))
                unstable += int(ro.unstable)
                outside += int(ro.outside_envelope)
                if ep == 0:
                    res.rollouts[(ctrl.name, r)] = ro
                if bar is not None:
                    bar.update(1)
            env.close()
            rows = []
            for j, joint in enumerate(JOINTS):
                row = {
                    "controller": ctrl.name,
                    "recovery": r,
                    "joint": joint,
                    "episodes": episodes,
                    "unstable": unstable,
                    "outside_envelope": outside,
                }
                for key in jm[0]:
                    row[key] = (
                        float(np.nanmean([m[key][j] for m in jm])) if not all(math.isnan(m[key][j]) for m in jm) else float("nan")
                    )
                for key in CI_KEYS:
                    row[key + "_ci95"] = ci95([m[key][j] for m in jm])
                rows.append(row)
            arows = []
            for a, name in enumerate(ro.actuators):  # the env's actuators: muscles, then the device's
                row = {"controller": ctrl.name, "recovery": r, "actuator": name, "episodes": episodes}
                for key in am[0]:
                    vals = [m[key][a] for m in am if np.isfinite(m[key][a])]
                    row[key] = float(np.mean(vals)) if vals else float("nan")
                arows.append(row)
            res.metrics.extend(rows)
            res.actuators.extend(arows)
            drows = []
            if dm:
                drows = [
                    {
                        "controller": ctrl.name,
                        "recovery": r,
                        "episodes": episodes,
                        **{k: float(np.mean([d[k] for d in dm])) for k in dm[0]},
                    }
                ]
                res.device.extend(drows)
            if writers:  # every file staged first, then the renames: the set on disk stays one run's
                for w, new in zip(writers, (rows, arows, drows)):
                    w.stage(new)
                for w in writers:
                    w.commit()
        if res.device:
            res.device_text = dev.format_metrics(res.device)
    finally:
        if bar is not None:
            bar.close()
        lock.close()
    return res


def format_table(rows: list[dict]) -> str:
    """A fixed-width text table of the per-joint metrics; with several episodes per cell, RMSE and JRF RMS are
    shown as mean +/- the half-width of their 95 % confidence interval."""
    cw = max([10] + [len(str(r["controller"])) for r in rows])
    with_ci = any(np.isfinite(r.get("rmse_deg_ci95", float("nan"))) for r in rows)

    def pm(key, w, d):
        if not with_ci:
            return lambda r: f"{r[key]:>{w}.{d}f}"
        return lambda r: f"{r[key]:.{d}f}±{r.get(key + '_ci95', float('nan')):.{d}f}".rjust(w)

    wr, wj = (13, 13) if with_ci else (8, 9)
    cols = [
        lambda r: f"{r['controller']:<{cw}}",
        lambda r: f"{r['recovery']:>8.2f}",
        lambda r: f"{r['joint']:>5}",
        pm("rmse_deg", wr, 2),
        lambda r: f"{r['max_error_deg']:>9.2f}",
        lambda r: f"{r['overshoot_pct']:>9.1f}",
        lambda r: f"{r['jrf_peak_n']:>10.2f}",
        pm("jrf_rms_n", wj, 2),
        lambda r: f"{r['exo_rms_deg']:>8.2f}",
        lambda r: f"{r['unstable']:>8d}",
    ]
    heads = [
        "controller",
        "recovery",
        "joint",
        "RMSE deg",
        "max err",
        "overshoot%",
        "JRF peak N",
        "JRF rms N",
        "exo deg",
        "unstable",
    ]
    widths = [cw, 8, 5, wr, 9, 9, 10, wj, 8, 8]
    lines = ["  ".join(h.rjust(w) if i else h.ljust(w) for i, (h, w) in enumerate(zip(heads, widths)))]
    for r in rows:
        lines.append("  ".join(f(r) for f in cols))
    if with_ci:
        lines.append(f"(± : 95 % confidence interval of the mean over {rows[0]['episodes']} episodes, seeds from --seed on)")
    return "\n".join(lines)


def format_actuators(rows: list[dict]) -> str:
    """Mean tension per actuator, one line per (controller, recovery)."""
    by: dict[tuple, dict] = {}
    names: list[str] = []
    for r in rows:
        by.setdefault((r["controller"], r["recovery"]), {})[r["actuator"]] = r["force_mean_n"]
        if r["actuator"] not in names:
            names.append(r["actuator"])
    cw = max([10] + [len(str(c)) for c, _ in by])
    head = f"{'controller':<{cw}}  recovery  " + "  ".join(f"{a:>6}" for a in names) + "   (mean tension, N)"
    lines = [head]
    for (c, rec), d in by.items():
        lines.append(f"{c:<{cw}}  {rec:8.2f}  " + "  ".join(f"{d.get(a, float('nan')):6.2f}" for a in names))
    return "\n".join(lines)
