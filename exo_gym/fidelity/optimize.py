"""Muscle-path optimisation (seed 000 §III-C2, eq. 2): move sites and wrap cylinders to match fitted moment arms.

For one muscle, X holds the offsets (``exo_gym.model.paths``) of its origin, via and insertion sites
(dx, dz) and wrap cylinders (dx, dz, dr) [mm at the reference finger length]. The objective is eq. 2,

    J(X) = sum_i sum_j [ f_mod(theta_ij, X) - f_exp(theta_ij) ]^2        [mm^2]

over the joints i the muscle spans that have a target and a grid of n angles theta_ij of that joint (the
other joints at 0 deg), subject to X0 - eps <= X <= X0 + eps. f_mod is MuJoCo's moment arm (minus the
tendon Jacobian, ``data.ten_J``, after ``mj_fwdPosition``; flexion positive, compared as a magnitude).
The grid covers the target's measured angles within the model's range of motion (no extrapolation of a
fit). A spanned joint without a target is, by default, held to the initial model's moment arms over its
whole range (``hold_unfitted``): eq. 2 alone would leave it free to drift within the bounds.

The solver is scipy's ``trust-constr`` (the interior-point method it uses when there are inequality
constraints, as seed 000 used MATLAB's interior-point), with the gradient and a Gauss-Newton Hessian
2 J_r^T J_r from central differences of the residuals; wrap-validity constraints (``PathProblem.clearances``)
keep every path on its cylinders over the whole range of motion. Parameters are changed directly in the compiled ``MjModel`` (site_pos, geom_pos,
geom_size), so an evaluation costs one ``mj_fwdPosition`` per grid angle. This is the one place that edits
a compiled model (STYLE.md asks for one way to change a model: the builder): recompiling per evaluation
would cost ~1000x more. The builder stays the source of truth: results are saved as ``PathOffsets`` and
rebuilt through ``build_model``, and the tests check that both give the same moment arms.
"""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import numpy as np
from scipy.optimize import Bounds

from exo_gym.errors import ParameterError, check_range

# eq. 2's hand-independent part (also imported from here, where it was first defined)
from exo_gym.fidelity.eq2 import FD_STEP_MM, Eq2, MuscleResult, Target, optimize_muscle  # noqa: F401
from exo_gym.fidelity.moment_data import CROSSES, Fit, panel_grid
from exo_gym.model.build import build_model
from exo_gym.model.hands.parametric import clearance_lower_bounds, wrap_clearances
from exo_gym.model.params import JOINTS, ModelParams
from exo_gym.model.paths import COORDS, MIN_WRAP_RADIUS_M, PathOffsets, path_elements


def targets_from_fits(
    muscle: str, fits: dict[str, Fit], params: ModelParams, n_grid: int = 19, hold_unfitted: bool = True
) -> dict[str, Target]:
    """Grid targets for ``muscle`` from fitted polynomials; unfitted spanned joints held to the model."""
    n_grid = int(check_range("n_grid", n_grid, 3, 500))
    out: dict[str, Target] = {}
    rom = dict(zip(JOINTS, params.finger.rom_deg))
    init = None
    for j in CROSSES[muscle]:
        f = fits.get(f"{muscle}_{j}")
        lo, hi = rom[j]
        if f is not None:
            a, b = max(f.angle_range_deg[0], lo), min(f.angle_range_deg[1], hi)
            if b < a:
                raise ParameterError(
                    f"fit {muscle} {j}: its angles {f.angle_range_deg} lie outside the model's range {rom[j]} deg"
                )
            th = np.linspace(a, b, n_grid) if b > a else np.array([a])
            out[j] = Target(th, np.asarray(f(th), dtype=float))
        elif hold_unfitted:
            th = np.linspace(lo, hi, n_grid)
            if init is None:
                init = PathProblem(muscle, {}, params)
            out[j] = Target(th, init.model_arms_at(j, th, init.x0))
    return out


def finger_of(params):
    """The ``FingerParams`` of a parametric hand's ``ModelParams`` or of a ``MoblHand``."""
    return getattr(params, "params", params).finger


class PathProblem(Eq2):
    """Eq. 2 for one muscle: residuals, Jacobian, bounds over that muscle's path offsets."""

    def __init__(
        self,
        muscle: str,
        targets: dict[str, Target],
        params: ModelParams | None = None,
        epsilon_mm: float = 2.0,
        free: list[tuple[str, str]] | None = None,
    ):
        params = params or ModelParams()
        self.params = replace(params)  # moment arms are the muscle's; the device is not needed
        mp = {m.name: m for m in self.params.muscles}.get(muscle)
        if mp is None:
            raise ParameterError(f"muscle={muscle!r} is unknown; valid values are {', '.join(CROSSES)}")
        self.muscle, self.mp = muscle, mp
        self.targets = targets
        for j in targets:
            if j not in CROSSES[muscle]:
                raise ParameterError(
                    f"target joint={j!r} is not crossed by {muscle}; valid values are {', '.join(CROSSES[muscle])}"
                )
        self.epsilon_mm = check_range("epsilon_mm", epsilon_mm, 0.0, 10.0, lo_open=True)
        bm = build_model(self.params)
        self.model, self.data = bm.model, mujoco.MjData(bm.model)
        m = self.model
        s = self.params.finger.scale
        self.scale_m = 1e-3 * s  # m per mm of offset
        paths = self.params.paths or PathOffsets()
        # layout: (element, kind, coord index) for every free coordinate
        self.layout: list[tuple[str, str, int]] = []
        x0 = []
        for el, kind in path_elements(mp.insertion):
            cur = paths.get(muscle, el, len(COORDS[kind]))
            for ci, cname in enumerate(COORDS[kind]):
                if free is None or (el, cname) in free:
                    self.layout.append((el, kind, ci))
                    x0.append(cur[ci])
        if not self.layout:
            raise ParameterError(f"free={free!r} selects no coordinate of {muscle}'s path")
        self.x0 = np.array(x0, dtype=float)
        self._site = {el: m.site(f"{muscle}_{el}").id for el, k in path_elements(mp.insertion) if k == "site"}
        self._geom = {el: m.geom(f"{muscle}_{el}").id for el, k in path_elements(mp.insertion) if k == "wrap"}
        self._site_pos0 = m.site_pos.copy()
        self._geom_pos0 = m.geom_pos.copy()
        self._geom_size0 = m.geom_size.copy()
        self._tid = m.tendon(muscle).id
        self._qadr = {j: m.joint(j).qposadr[0] for j in JOINTS}
        self._dof = {j: m.joint(j).dofadr[0] for j in JOINTS}
        self._sign = 1.0 if mp.flexor else -1.0
        self._J = np.zeros((m.ntendon, m.nv))
        eps = self.epsilon_mm
        lo, hi = self.x0 - eps, self.x0 + eps
        for k, (el, kind, ci) in enumerate(self.layout):
            if kind == "wrap" and ci == 2:  # radius stays above MIN_WRAP_RADIUS_M (+ a margin)
                r_now = self._geom_size0[self._geom[el], 0]
                lo[k] = max(lo[k], self.x0[k] + (MIN_WRAP_RADIUS_M * 1.5 - r_now) / self.scale_m)
        self.bounds = Bounds(lo, hi)
        self.n_evals = 0

    # ---- model evaluation -------------------------------------------------------------------------
    def _apply(self, x: np.ndarray) -> None:
        m = self.model
        m.site_pos[:] = self._site_pos0
        m.geom_pos[:] = self._geom_pos0
        m.geom_size[:] = self._geom_size0
        d = (np.asarray(x, float) - self.x0) * self.scale_m
        for k, (el, kind, ci) in enumerate(self.layout):
            if kind == "site":
                m.site_pos[self._site[el], 2 * ci] += d[k]  # ci 0 -> x, 1 -> z
            elif ci < 2:
                m.geom_pos[self._geom[el], 2 * ci] += d[k]
            else:
                m.geom_size[self._geom[el], 0] += d[k]

    def model_arms_at(self, joint: str, theta_deg: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Moment-arm magnitudes [mm] of the muscle about ``joint`` at its angles ``theta_deg``."""
        self._apply(x)
        m, d = self.model, self.data
        out = np.empty(len(theta_deg))
        for i, th in enumerate(theta_deg):
            d.qpos[:] = 0.0
            d.qpos[self._qadr[joint]] = math.radians(th)
            mujoco.mj_fwdPosition(m, d)
            mujoco.mju_sparse2dense(self._J, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
            out[i] = -self._J[self._tid, self._dof[joint]] * 1e3 * self._sign
        self.n_evals += len(theta_deg)
        return out

    def clearance_lower_bounds(self) -> np.ndarray:
        """Smallest wrap-validity margin of each clearance [mm] (``exo_gym.model.hands.parametric``)."""
        return clearance_lower_bounds(self.params, self.muscle)

    def acceptable(self, x: np.ndarray) -> str | None:
        """Why ``x`` is refused beyond bounds and clearances (never, here)."""
        return None

    def clearances(self, x: np.ndarray) -> np.ndarray:
        """Wrap-validity margins [mm] of the path ``x`` (``exo_gym.model.build.wrap_clearances``)."""
        self._apply(x)
        return wrap_clearances(self.model, self.params, self.muscle)

    def offsets(self, x: np.ndarray, base: PathOffsets | None = None) -> PathOffsets:
        """The path offsets of ``x`` for this muscle, on top of ``base`` for the other muscles."""
        base = base if base is not None else (self.params.paths or PathOffsets())
        vals: dict[str, list[float]] = {}
        for el, kind in path_elements(self.mp.insertion):
            vals[el] = list(base.get(self.muscle, el, len(COORDS[kind])))
        for k, (el, kind, ci) in enumerate(self.layout):
            vals[el][ci] = float(round(x[k], 6))
        keep = tuple(e for e in base.entries if e[0] != self.muscle)
        mine = tuple((self.muscle, el, tuple(v)) for el, v in vals.items() if any(abs(c) > 0 for c in v))
        return PathOffsets(keep + mine)


def optimize_paths(
    fits: dict[str, Fit],
    params: ModelParams | None = None,
    epsilon_mm: float = 2.0,
    muscles: list[str] | None = None,
    n_grid: int = 19,
    hold_unfitted: bool = True,
    maxiter: int = 200,
    progress=None,
) -> tuple[PathOffsets, list[MuscleResult]]:
    """Optimise every muscle that has at least one fit (or those named), one at a time (seed 000)."""
    params = params or ModelParams()
    for mus in muscles or ():
        if mus not in CROSSES:
            raise ParameterError(f"muscle={mus!r} is unknown; valid values are {', '.join(CROSSES)}")
    if muscles and len(set(muscles)) != len(muscles):
        raise ParameterError(
            f"muscle={list(muscles)!r} names a muscle twice; each is optimised once within +/- epsilon of its start"
        )
    todo = list(muscles) if muscles else [m for m in CROSSES if any(f.muscle == m for f in fits.values())]
    if not todo:
        raise ParameterError("the fits name no muscle to optimise (need at least one FDP/FDS/EDC/EIP fit)")
    offsets = params.paths or PathOffsets()
    results = []
    for mus in todo:
        if not any(f.muscle == mus for f in fits.values()):
            raise ParameterError(f"muscle={mus!r} has no fitted moment arms in the data")
        targets = targets_from_fits(mus, fits, params, n_grid, hold_unfitted)
        prob = PathProblem(mus, targets, replace(params, paths=offsets), epsilon_mm)
        r = optimize_muscle(prob, maxiter)
        offsets = prob.offsets(r.x, offsets)
        results.append(r)
        if progress is not None:
            progress(r, offsets)  # the offsets so far: callers save them, so an interrupt keeps them
    return offsets, results


def model_moment_arms(params, muscle: str, joint: str, theta_deg) -> np.ndarray:
    """Moment-arm magnitudes [mm] of ``muscle`` about ``joint`` (others at 0 deg) of the model ``params`` (a
    parametric hand's ``ModelParams``, or a ``MoblHand``)."""
    if isinstance(params, ModelParams):
        prob = PathProblem(muscle, {}, params)
    else:
        from exo_gym.fidelity.mobl_paths import MoblPathProblem

        prob = MoblPathProblem(muscle, {}, params)
    return prob.model_arms_at(joint, np.asarray(theta_deg, float), prob.x0)


def _built(params):
    return build_model(replace(params)) if isinstance(params, ModelParams) else build_model(params, None)


def plot_before_after(fits: dict[str, Fit], before: ModelParams, after: ModelParams, path, n: int = 60):
    """Seed 000 Fig. 6: fitted (experimental) vs model moment arms, initial and optimised, per muscle/joint."""
    keys = list(fits)
    plt, fig, axes = panel_grid(len(keys))
    rom = dict(zip(JOINTS, finger_of(before).rom_deg))
    for ax, k in zip(axes.flat, keys):
        f = fits[k]
        th = np.linspace(*rom[f.joint], n)
        lo, hi = f.angle_range_deg
        band = (th >= lo) & (th <= hi)
        ax.plot(th[band], f(th[band]), "k-", lw=2.2, label="fitted data")
        ax.plot(th, model_moment_arms(before, f.muscle, f.joint, th), "C3--", lw=1.4, label="initial model")
        ax.plot(th, model_moment_arms(after, f.muscle, f.joint, th), "C0-", lw=1.4, label="optimised model")
        ax.set_title(f"{f.muscle} at {f.joint.upper()}", fontsize=9)
        ax.set_xlabel("joint flexion (deg)")
        ax.set_ylabel("moment arm (mm)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_paths(before: ModelParams, after: ModelParams, muscles, path, q_deg=(47.0, 40.0, 26.7)):
    """Seed 000 Fig. 7: the paths (sites, wrap cylinders, tendon) before and after, in the sagittal plane."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), sharex=True, sharey=True)
    for ax, params, title in zip(axes, (before, after), ("initial model", "optimised model")):
        bm = _built(params)
        m, d = bm.model, mujoco.MjData(bm.model)
        d.qpos[:] = bm.rest_qpos * 0.0
        d.qpos[[m.joint(j).qposadr[0] for j in JOINTS]] = np.radians(q_deg)
        mujoco.mj_fwdPosition(m, d)
        for b in ("proximal", "middle", "distal"):
            g = m.geom(f"{b}_bone").id
            half = m.geom_size[g, 1]
            ax_ = d.geom_xmat[g].reshape(3, 3)[:, 2]
            c = d.geom_xpos[g]
            p0, p1 = c - half * ax_, c + half * ax_
            ax.plot([p0[0] * 1e3, p1[0] * 1e3], [p0[2] * 1e3, p1[2] * 1e3], "-", color="0.75", lw=10, solid_capstyle="round")
        for i, mus in enumerate(muscles):
            tid = m.tendon(mus).id
            adr, num = m.tendon_adr[tid], m.tendon_num[tid]
            pts = d.wrap_xpos.reshape(-1, 3)[d.ten_wrapadr[tid] : d.ten_wrapadr[tid] + d.ten_wrapnum[tid]]
            ax.plot(pts[:, 0] * 1e3, pts[:, 2] * 1e3, "-", color=f"C{i}", lw=1.2, label=mus)
            for w in range(adr, adr + num):
                if m.wrap_type[w] == mujoco.mjtWrap.mjWRAP_CYLINDER:
                    g = m.wrap_objid[w]
                    ax.add_patch(
                        Circle(
                            (d.geom_xpos[g, 0] * 1e3, d.geom_xpos[g, 2] * 1e3),
                            m.geom_size[g, 0] * 1e3,
                            fill=False,
                            color=f"C{i}",
                            lw=0.8,
                            ls=":",
                        )
                    )
                elif m.wrap_type[w] == mujoco.mjtWrap.mjWRAP_SITE:
                    sid = m.wrap_objid[w]
                    ax.plot(d.site_xpos[sid, 0] * 1e3, d.site_xpos[sid, 2] * 1e3, ".", color=f"C{i}", ms=5)
        ax.set_title(f"{title} (MCP/PIP/DIP {q_deg[0]:g}/{q_deg[1]:g}/{q_deg[2]:g} deg)", fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlabel("x (mm)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("z, dorsal up (mm)")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
