"""Closed form vs MuJoCo: the simulated chain against eq. 3-12 over the whole alpha_2 range
(``exo-gym linkage-check``)."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from exo_gym.errors import ParameterError
from exo_gym.fileio import out_dir
from exo_gym.linkage.build import LinkageParams, build_linkage_model, mechanism_points, set_mechanism_state
from exo_gym.linkage.mechanism import Linkage
from exo_gym.model.params import FingerParams

#: Points compared (all of the mechanism's: F, on body 4, is the only one that sees guide 2).
CHECKED = "ABCDEF"


def chain_deviation(
    lk: Linkage,
    finger: FingerParams | None = None,
    n_steps: int = 1500,
    every: int = 25,
    closed_deg=None,
    kp: float = 5.0,
    kd: float = 0.05,
    disable: tuple[str, ...] = (),
) -> dict[str, np.ndarray]:
    """Drive alpha_2 from the closed to the open hand (minimum jerk over ``n_steps - 200`` steps of 1 ms,
    then held) by a PD torque at pivot A [kp N m/rad, kd N m s/rad]; the finger, if given, starts at
    ``closed_deg`` and is passive (it loads the chain through the bushings). Returns per sample the
    simulated alpha_2 [rad] and the deviation of each of A-F from the closed form at that alpha_2 [m]. F is
    what sees guide 2 and body 4's angle alpha_4 (eq. 7, 9): A, C, D ride on body 2 and B, E depend on guide 1
    only, so a check of A-E alone passes with guide 2 switched off. ``disable``: names of equality
    constraints to switch off (a diagnostic; the tests use it to show the check is not blind)."""
    if int(n_steps) != n_steps or not 300 <= n_steps <= 10**6:
        raise ParameterError(f"n_steps={n_steps!r} must be an integer in [300, 1000000]")
    lb = build_linkage_model(LinkageParams(linkage=lk), finger)
    m, d = lb.model, mujoco.MjData(lb.model)
    for name in disable:  # diagnostic: switch a guide's equality off to see what the check detects
        d.eq_active[m.equality(name).id] = 0
    a_open, a_closed = lk.alpha2_range_rad
    set_mechanism_state(m, d, lb.device, a_closed)
    if finger is not None:
        from exo_gym.linkage.synthesis import LINKAGE_CLOSED_DEG

        for jn, v in zip(("mcp", "pip", "dip"), closed_deg or LINKAGE_CLOSED_DEG):
            d.qpos[m.joint(jn).qposadr[0]] = math.radians(v)
    mujoco.mj_forward(m, d)
    jA = m.joint("lk_A")
    alpha, dev = [], []
    for k in range(int(n_steps)):
        s = min(1.0, k / (n_steps - 200))
        ref = a_closed + (a_open - a_closed) * (10 * s**3 - 15 * s**4 + 6 * s**5)
        d.qfrc_applied[jA.dofadr[0]] = kp * (ref - d.qpos[jA.qposadr[0]]) - kd * d.qvel[jA.dofadr[0]]
        mujoco.mj_step(m, d)
        if k % every == 0:
            mujoco.mj_kinematics(m, d)
            a2 = float(d.qpos[jA.qposadr[0]])
            P, want = mechanism_points(m, d), lk.points_in_finger_frame([a2])
            alpha.append(a2)
            dev.append([np.linalg.norm(P[c] - want[c][0]) for c in CHECKED])
    return {"alpha2": np.array(alpha), "deviation": np.array(dev)}


def run_check(subject: str = "TH1", finger: str = "index", out=None) -> dict:
    """Both checks (chain alone, chain on the passive finger) for the shipped design; writes
    ``linkage_check_<S>_<F>.png`` and ``.csv`` to ``out`` if given. Returns max deviations [mm]."""
    from exo_gym.linkage.shipped import designed_linkage

    lk = designed_linkage(subject, finger)
    res = {"chain": chain_deviation(lk, None), "on finger": chain_deviation(lk, FingerParams(subject=subject, finger=finger))}
    summary = {k: float(v["deviation"][:, :5].max() * 1e3) for k, v in res.items()}  # A-E [mm]
    summary.update({f"{k} (F)": float(v["deviation"][:, 5].max() * 1e3) for k, v in res.items()})
    if out is not None:
        outp = out_dir(out)
        tag = f"{subject}_{finger}"
        with open(outp / f"linkage_check_{tag}.csv", "w") as f:
            f.write("case,alpha2_deg," + ",".join(f"dev_{c}_mm" for c in CHECKED) + "\n")
            for k, v in res.items():
                for a, row in zip(v["alpha2"], v["deviation"]):
                    f.write(f"{k},{math.degrees(a):.4f}," + ",".join(f"{x * 1e3:.6g}" for x in row) + "\n")
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
        for ax, (k, v) in zip(axes, res.items()):
            for i, c in enumerate(CHECKED):
                exact = float(v["deviation"][:, i].max()) * 1e3 < 1e-9  # coincides with the others on the floor: say so
                ax.semilogy(
                    np.degrees(v["alpha2"]),
                    np.maximum(v["deviation"][:, i] * 1e3, 1e-9),
                    ".-",
                    label=f"{c} (0: drawn at 1e-9)" if exact else c,
                )
            ax.axhline(0.1, color="k", ls="--", lw=1, label="0.1 mm")
            # the largest deviation plotted (every checked point, F included), then A-E's
            ax.set_title(f"{k}: max {float(v['deviation'][:, : len(CHECKED)].max()) * 1e3:.2g} mm (A-E {summary[k]:.2g} mm)")
            ax.set_xlabel("alpha_2 [deg]")
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("|MuJoCo - closed form| [mm]")
        axes[-1].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0))  # beside the axes, off the data
        fig.suptitle(f"{subject} {finger}: simulated chain vs eq. 3-12")
        fig.tight_layout()
        fig.savefig(outp / f"linkage_check_{tag}.png", dpi=100)
        plt.close(fig)
    return summary
