"""``exo-gym compare-devices``: seed 000's serial-spring device against seed 001's linkage on the same finger,
subject and gesture.

Both gestures of the linkage envs (postures 45/60/40 <-> 0/5/3 deg, 2.5 s + 0.5 s hold):

* **open**: the device opens a passive, hypertonic hand (recovery 0, hypertonia 4; seed 001 sec. 3.3);
* **close**: the patient closes the hand (voluntary, recovery 1) while wearing the device.

Devices (one :class:`exo_gym.env.ExoEnv`, tasks ``open`` / ``close``): ``serial`` (seed 000: exo links,
springs k1..k4 'high', exotendons TFD/TFP/TE); ``linkage`` (seed 001); ``bare`` = ``device="none"``, the
finger with no device. Controllers: ``pid`` (joint PID + exotendon allocation on the serial device; spool
PID, opening on the reference / following on closing, on the linkage) and ``none`` (device worn, not
commanded: zero exotendon tension; linkage cable paid out slack).

Columns (per row: device x gesture x controller):

* tracking: RMSE and max error [deg] (means over MCP/PIP/DIP), and the dorsal phalanx points' deviation
  from the reference gesture [mm] (mean, max);
* JRF: peak [N] (max over joints) and RMS [N] (mean over joints);
* interaction: forces between device and phalanges [N] (serial: the strap springs k2, k3, k4; linkage: the
  two bushings), peak and RMS of the per-step maximum over the couplings;
* effort: device actuator tension [N] (serial: sum of the three exotendons; linkage: the cable) mean and
  peak, and the most loaded actuator's peak as % of its own limit;
* transparency: deviation of the dorsal phalanx points from the bare finger doing the same gesture with the
  same patient [mm] (mean, max), for the closing gesture (the patient moves, the device should not
  disturb). Opening, the bare passive hand does not move, so there is none ("-"); the seed judges the
  opening against the reference, which is the track columns.
"""

from __future__ import annotations

import csv
import math

import numpy as np

from exo_gym.controllers import make_controller
from exo_gym.env import ExoEnv
from exo_gym.errors import ParameterError
from exo_gym.fileio import out_dir
from exo_gym.linkage import metrics as LM
from exo_gym.rollout import rollout

GESTURES = {
    "open": {"patient": "passive", "recovery": 0.0, "hypertonia": 4.0},
    "close": {"patient": "voluntary", "recovery": 1.0, "hypertonia": 1.0},
}
COLUMNS = (
    "device",
    "gesture",
    "controller",
    "rmse_deg",
    "max_error_deg",
    "track_mean_mm",
    "track_max_mm",
    "jrf_peak_n",
    "jrf_rms_n",
    "interaction_peak_n",
    "interaction_rms_n",
    "effort_mean_n",
    "effort_peak_n",
    "effort_peak_pct_limit",
    "transparency_mean_mm",
    "transparency_max_mm",
    "unstable",
)


def _env(device: str, gesture: str, subject: str, finger: str) -> ExoEnv:
    return ExoEnv(task=gesture, control="device", device=device, subject=subject, finger=finger, **GESTURES[gesture])


def _run(env, ctrl, seed):
    """One episode: the rollout, the largest device-on-phalanx force per step (the device's
    ``interaction_forces_n``: serial straps k2-k4, linkage bushings; 0 without a device), the device
    actuators' tensions and their limits."""
    F: list[float] = []

    def on_step(sim):
        f = env.device.interaction_forces_n(sim)
        F.append(float(np.max(f)) if f.size else 0.0)

    ro = rollout(env, ctrl, seed=seed, on_step=on_step)
    return ro, np.array(F), ro.tension[:, env.layout.device_slice], np.asarray(env.max_tension_n, dtype=float)


def _row(device, gesture, cname, ro, F, ten, limit, q_bare, fp) -> dict:
    e = np.degrees(ro.q - ro.q_ref)
    tr_ref = LM.transparency_mm(ro.q, ro.q_ref, fp.lengths, fp.radii)
    tr_bare = LM.gesture_transparency_mm(gesture, ro.q, q_bare, fp.lengths, fp.radii)
    jrf = np.linalg.norm(ro.jrf, axis=2)
    ten = np.asarray(ten, dtype=float).reshape(len(ten), -1)  # (steps, actuators)
    lim = np.atleast_1d(np.asarray(limit, dtype=float))
    total = ten.sum(axis=1)
    # the most loaded actuator against its own limit (a sum over tendons would hide one saturating)
    pct = max(0.0, float(100.0 * np.max(ten.max(axis=0, initial=0.0) / lim))) if ten.size and np.all(lim > 0) else 0.0
    return {
        "device": device,
        "gesture": gesture,
        "controller": cname,
        "rmse_deg": float(np.sqrt(np.mean(e**2, axis=0)).mean()),
        "max_error_deg": float(np.abs(e).max(axis=0).mean()),
        "track_mean_mm": tr_ref["mean_mm"],
        "track_max_mm": tr_ref["max_mm"],
        "jrf_peak_n": float(jrf.max()),
        "jrf_rms_n": float(np.sqrt(np.mean(jrf**2, axis=0)).mean()),
        "interaction_peak_n": float(F.max(initial=0.0)),
        "interaction_rms_n": float(np.sqrt(np.mean(F**2))) if F.size else 0.0,
        "effort_mean_n": float(np.mean(total)) if total.size else 0.0,
        "effort_peak_n": float(np.max(total, initial=0.0)),
        "effort_peak_pct_limit": pct,
        "transparency_mean_mm": tr_bare["mean_mm"],
        "transparency_max_mm": tr_bare["max_mm"],
        "unstable": int(ro.unstable),
    }


def compare_devices(
    subject: str = "TH1", finger: str = "index", seed: int = 0, out=None, gestures=("open", "close"), controllers=("pid", "none")
) -> list[dict]:
    """Run every (device, gesture, controller) cell; write ``compare_devices.csv`` and ``.md`` to ``out``."""
    for g in gestures:
        if g not in GESTURES:
            raise ParameterError(f"gesture={g!r} is unknown; valid values are 'open', 'close'")
    for c in controllers:
        if c not in ("pid", "none"):
            raise ParameterError(f"controller={c!r} is not compared; valid values are 'pid', 'none'")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParameterError(f"seed={seed!r} must be an integer >= 0")
    rows = []
    for g in gestures:
        bare = _env("none", g, subject, finger)
        ro_b, F_b, ten_b, lim_b = _run(bare, make_controller("none", bare), seed)
        fp = bare.sim.built.params.finger
        rows.append(_row("bare", g, "-", ro_b, F_b, ten_b, lim_b, ro_b.q, fp))
        for c in controllers:
            for device in ("serial", "linkage"):
                env = _env(device, g, subject, finger)
                ro, F, ten, lim = _run(env, make_controller(c, env), seed)
                rows.append(_row(device, g, c, ro, F, ten, lim, ro_b.q, fp))
    if out is not None:
        outp = out_dir(out)
        with open(outp / "compare_devices.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=COLUMNS)
            w.writeheader()
            for r in rows:
                w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
        (outp / "compare_devices.md").write_text(
            f"# Serial-spring (seed 000) vs linkage (seed 001): {subject} {finger}, seed {seed}\n\n"
            + format_markdown(rows)
            + "\n"
        )
    return rows


def format_markdown(rows: list[dict]) -> str:
    head = (
        "| device | gesture | ctrl | RMSE deg | max err deg | track mm mean/max | JRF peak N | JRF rms N | "
        "interaction peak/rms N | effort mean/peak N (max % of a limit) | transparency mm mean/max |"
    )
    lines = [head, "|" + "---|" * 11]
    for r in rows:
        tr = "-" if math.isnan(r["transparency_mean_mm"]) else f"{r['transparency_mean_mm']:.1f} / {r['transparency_max_mm']:.1f}"
        lines.append(
            f"| {r['device']} | {r['gesture']} | {r['controller']} | {r['rmse_deg']:.2f} | {r['max_error_deg']:.2f} | "
            f"{r['track_mean_mm']:.1f} / {r['track_max_mm']:.1f} | {r['jrf_peak_n']:.1f} | {r['jrf_rms_n']:.1f} | "
            f"{r['interaction_peak_n']:.1f} / {r['interaction_rms_n']:.1f} | {r['effort_mean_n']:.1f} / {r['effort_peak_n']:.1f} "
            f"({r['effort_peak_pct_limit']:.0f} %) | {tr} |"
        )
    return "\n".join(lines)
