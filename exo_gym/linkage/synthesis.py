"""Mechanism synthesis (seed 001 sec. 4.2, eq. 13-19): fit R to desired phalanx trajectories.

Problem (eq. 18-19), solved with scipy's ``minimize(method="trust-constr")`` (Byrd-Omojokun trust-region
SQP / interior point, the seed's ref. [37]) with gradients:

    min_R  F(R) = sum_i ||q_des(t_i) - q_sim(alpha_2(t_i), R)||_2^2            (eq. 15)
    s.t.   L_b <= R <= U_b                                                      (eq. 18)
           |q_des(t_i) - q_sim(alpha_2(t_i), R)|_k <= C   for every i, k        (eq. 16: the max of the inf-norm)
           C_y(alpha_2(t_i), R) - h(C_x(alpha_2(t_i), R)) <= 0   for every i     (eq. 17/19)
           min_i disc_k(alpha_2(t_i), R) >= disc_min, k = 1, 2  [added: the mechanism assembles at every
           sample with a margin, which keeps the closed form defined while the optimiser moves]

with q_des = (x_inter, y_inter, x_dist, y_dist) (eq. 13) and q_sim = (E_x, E_y, F_x, F_y) (eq. 14). The
constraints are written per sample (7 N rows): the seed's max/min forms are the same feasible set, but a
max has a gradient that jumps when the worst sample changes, and with it the max-error constraint C did
not hold when it bound (C = 5 mm ended at 7.2 mm). With BLAS on one thread the per-row form costs little
(the 7 s of QR per 100 iterations first measured here came from BLAS threads contending on 2 cores).

Gradients: the residuals are differentiated by forward differences of the (vectorised) closed form, one
evaluation per variable; F's gradient is 2 J^T r and its Hessian the Gauss-Newton 2 J^T J. Each guide's
(a, b, c) is homogeneous, so R has two gauge directions along which F is flat; the Gauss-Newton Hessian is
singular there, which trust-constr's projected CG tolerates, and the bounds keep the coefficients finite.
Optional per-sample ``weights`` of eq. 15 (:func:`endpoint_weights`) are ours; the default is the seed's.

alpha_2(t): seed 001 measures alpha_2(t) with MoCap on the prototype (eq. 13). Without the prototype we
take alpha_2 linear in the gesture's progress s(t) in [0, 1] (s = 0 open, s = 1 closed; for the
minimum-jerk gesture s is the minimum-jerk blend) between alpha_2,open and alpha_2,closed, and fit those
two angles together with R (18 unknowns) [OWN]. With explicit alpha_2 samples only R is fitted (that is
what the recovery test does).

Variables are scaled: lengths in mm, line normals unitless, line offsets in mm, angles in rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from exo_gym.errors import ParameterError, check_choice, check_range, check_vector
from exo_gym.fileio import out_dir
from exo_gym.linkage.mechanism import R_NAMES, Linkage, check_R, solve_raw
from exo_gym.tasks import GRASP_CLOSED_DEG, GRASP_OPEN_DEG

#: R -> design units: lengths in mm, (a, b) unitless, c in mm.
R_SCALE = np.array([1e-3] * 10 + [1.0, 1.0, 1e-3, 1.0, 1.0, 1e-3])


@dataclass(frozen=True)
class Encumbrance:
    """The encumbrance limit y = h(x) for pin C (eq. 17), in frame <1> (origin A, y dorsal) [m].

    Fig. 12 (the seed's h) is not in the seed text. We use a parabola [OWN]: ``height_m`` above A at A's
    abscissa, falling by ``drop_m`` at ``drop_at_m`` distal of A (the device must stay lower over the
    finger than over the hand back). Default: 25 mm above A, i.e. with A 20 mm above the MCP axis and the
    hand back ~8 mm above it, C stays within ~37 mm of the skin: the seed's 4 cm vertical encumbrance
    (sec. 1; Table 5 total height 4.2 cm for the TH1 index).
    """

    height_m: float = 0.025
    drop_m: float = 0.010
    drop_at_m: float = 0.060

    def __post_init__(self) -> None:
        check_range("height_m", self.height_m, -0.1, 0.2)
        check_range("drop_m", self.drop_m, 0.0, 0.2)
        check_range("drop_at_m", self.drop_at_m, 1e-3, 0.5)

    def h(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        return self.height_m - self.drop_m * (x / self.drop_at_m) ** 2

    def margin(self, C: np.ndarray) -> np.ndarray:
        """h(C_x) - C_y [m] per sample (>= 0 satisfies eq. 17)."""
        return self.h(C[:, 0]) - C[:, 1]


@dataclass(frozen=True)
class Desired:
    """Desired trajectories in frame <1> [m]: intermediate (E) and distal (F) points, (N, 2) each, and
    the gesture's progress s (N,) in [0, 1] (0 open, 1 closed), or explicit alpha_2 samples [rad]."""

    inter: np.ndarray
    dist: np.ndarray
    progress: np.ndarray | None = None
    alpha2: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("inter", "dist"):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.ndim != 2 or a.shape[1] != 2 or not np.all(np.isfinite(a)):
                raise ParameterError(f"{name} has shape {a.shape}; expected finite (N, 2) points in m")
        if len(self.inter) != len(self.dist) or len(self.inter) < 3:
            raise ParameterError(f"inter and dist must have the same length >= 3 (got {len(self.inter)}, {len(self.dist)})")
        if (self.progress is None) == (self.alpha2 is None):
            raise ParameterError("give exactly one of progress (s in [0, 1]) or alpha2 (rad) per sample")

    @property
    def q_des(self) -> np.ndarray:
        """eq. 13 stacked: (N, 4) = x_inter, y_inter, x_dist, y_dist."""
        return np.column_stack([self.inter, self.dist])


#: Closed and open hand of the linkage's gesture [deg] (MCP, PIP, DIP): seed 001's grasp gesture
#: (``exo_gym.tasks.GRASP_CLOSED_DEG``, where the choice is explained).
LINKAGE_CLOSED_DEG = GRASP_CLOSED_DEG
LINKAGE_OPEN_DEG = GRASP_OPEN_DEG


def desired_from_gesture(
    subject: str = "TH1",
    finger: str = "index",
    gesture: str = "open",
    n: int = 41,
    mount_m=(-0.020, 0.020),
    virtual: bool = True,
    closed_deg=LINKAGE_CLOSED_DEG,
    open_deg=LINKAGE_OPEN_DEG,
) -> Desired:
    """Desired trajectories for ``subject``'s finger from seed 001's gesture, in <1> of a mechanism whose
    pivot A is at ``mount_m`` (model plane, MCP origin).

    With ``virtual`` (default) the joint trajectory is TH2's (the gesture of
    :func:`~exo_gym.linkage.kinematics.gesture_joint_trajectory`), passed through TH2's eq. 1/eq. 2 and
    applied to ``subject``'s lengths (seed 001's virtual gesture, sec. 3.4); otherwise it is applied to
    ``subject`` directly. The tracked points are the dorsal skin points at the middle of the intermediate
    and distal phalanges (midpoint + radius along the dorsal normal, Tables 1-2) [OWN: the coupling cuffs
    sit on the back of the phalanges; seed 001 places its phalanx markers "in the middle points"].
    """
    from exo_gym.linkage.kinematics import (
        finger_lengths,
        finger_radii,
        gesture_joint_trajectory,
        phalanx_points,
        virtual_gesture,
    )

    theta, _ = gesture_joint_trajectory(gesture, n, closed_deg=closed_deg, open_deg=open_deg)
    L = finger_lengths(subject, finger)
    r = finger_radii(subject, finger)
    if virtual:
        theta, _ = virtual_gesture(theta, finger_lengths("TH2", finger), L)
    pts = phalanx_points(theta, L, dorsal_offsets=r)
    m = np.asarray(check_vector("mount_m", mount_m, 2, -0.2, 0.2))
    th_c, _ = gesture_joint_trajectory("open", 2, closed_deg=closed_deg, open_deg=open_deg)
    closed, opened = th_c[0], th_c[-1]
    d = closed - opened
    s = (theta - opened) @ d / (d @ d)
    return Desired(inter=pts.dorsal[1] - m, dist=pts.dorsal[2] - m, progress=np.clip(s, 0.0, 1.0))


@dataclass
class SynthesisResult:
    R: np.ndarray  # fitted R [m]
    alpha2: np.ndarray  # alpha_2 per sample [rad]
    alpha2_range: tuple[float, float]  # (open, closed) [rad]
    mean_error_mm: float  # mean Euclidean error of E and F over the samples
    max_error_mm: float  # max Euclidean error
    max_abs_component_mm: float  # eq. 16's max inf-norm
    encumbrance_margin_mm: float  # min_i h(C_x) - C_y (>= 0: eq. 17 holds)
    initial_mean_error_mm: float
    initial_max_error_mm: float
    success: bool
    message: str
    n_iter: int
    q_sim: np.ndarray  # (N, 4)
    q_des: np.ndarray  # (N, 4)
    #: names of the fitted variables that end on a bound L_b / U_b (the bounds, not the data, limit them)
    at_bounds: tuple[str, ...] = ()


def endpoint_weights(n: int, weight: float) -> np.ndarray | None:
    """Weights of eq. 15 that count the first and last sample (closed and open hand) ``weight`` times
    [an option of ours, not the seed's: the device holds the hand at those poses]; None for weight 1."""
    w = check_range("endpoint_weight", weight, 1.0, 1e4)
    if w == 1.0:
        return None
    out = np.ones(int(n))
    out[[0, -1]] = w
    return out


def errors_mm(q_des: np.ndarray, q_sim: np.ndarray) -> tuple[float, float, float]:
    """Mean and max Euclidean point error over E and F, and the max |component|, in mm."""
    e = (q_sim - q_des).reshape(len(q_des), 2, 2)
    d = np.linalg.norm(e, axis=2) * 1e3
    return float(d.mean()), float(d.max()), float(np.abs(e).max() * 1e3)


class _Problem:
    """Residuals, constraints and their forward-difference Jacobians for one synthesis, cached per x."""

    def __init__(
        self,
        des: Desired,
        R0,
        branch,
        alpha2_range0,
        enc: Encumbrance,
        free: np.ndarray,
        disc_min: float,
        weights: np.ndarray | None = None,
    ):
        self.des = des
        n = len(des.q_des)
        w = np.ones(n) if weights is None else np.asarray(weights, dtype=float)
        self._sqrt_w = np.repeat(np.sqrt(w), 4) * 1e3  # per residual component, and m -> mm
        self.q_des = des.q_des
        self.branch = branch
        self.enc = enc
        self.fit_alpha = des.alpha2 is None
        self.base = np.concatenate([np.asarray(R0) / R_SCALE, np.asarray(alpha2_range0, dtype=float)])
        self.free = free  # indices of the free variables in the full (18,) vector
        self.disc_min = disc_min
        self._cache_x = None
        self._h = 1e-6

    def full(self, z: np.ndarray) -> np.ndarray:
        x = self.base.copy()
        x[self.free] = z
        return x

    def alpha2(self, x: np.ndarray) -> np.ndarray:
        if self.fit_alpha:
            return x[16] + (x[17] - x[16]) * self.des.progress
        return np.asarray(self.des.alpha2, dtype=float)

    def outputs(self, z: np.ndarray) -> np.ndarray:
        """All outputs stacked: residuals (4N, m), encumbrance g = C_y - h (N, m), discriminants (2N, m^2)."""
        x = self.full(z)
        R = x[:16] * R_SCALE
        st = solve_raw(self.alpha2(x), R, self.branch)
        p = st.points
        q_sim = np.column_stack([p["E"], p["F"]])
        res = (q_sim - self.q_des).ravel()
        g = -self.enc.margin(p["C"])
        return np.concatenate([res, g, st.disc.ravel()])

    def _eval(self, z: np.ndarray) -> None:
        if self._cache_x is not None and np.array_equal(z, self._cache_x):
            return
        y0 = self.outputs(z)
        J = np.empty((len(y0), len(z)))
        for k in range(len(z)):
            zk = z.copy()
            step = self._h * max(1.0, abs(z[k]))
            zk[k] += step
            J[:, k] = (self.outputs(zk) - y0) / step
        self._cache_x = z.copy()
        self._y, self._J = y0, J

    def split(self, y):
        n = len(self.q_des)
        return y[: 4 * n], y[4 * n : 5 * n], y[5 * n :]

    # objective in mm^2 (scaled for conditioning)
    def f(self, z):
        """eq. 15 in mm^2 (with per-sample weights, 1 by default)."""
        self._eval(z)
        r = self.split(self._y)[0] * self._sqrt_w
        return float(r @ r)

    def grad(self, z):
        self._eval(z)
        r = self.split(self._y)[0] * self._sqrt_w
        Jr = self.split(self._J)[0] * self._sqrt_w[:, None]
        return 2.0 * Jr.T @ r

    def hess(self, z):
        """Gauss-Newton: 2 J^T J."""
        self._eval(z)
        Jr = self.split(self._J)[0] * self._sqrt_w[:, None]
        return 2.0 * Jr.T @ Jr

    def cons(self, z):
        """Per sample i (eq. 16, 19 and the assembly margin): the 4 residual components [mm], C_y - h(C_x)
        [mm] and both discriminants [mm^2], stacked (7N rows)."""
        self._eval(z)
        return self._y * self._row_scale

    def cons_jac(self, z):
        """Their Jacobian: the rows of the cached forward-difference output Jacobian (exact for this model)."""
        self._eval(z)
        return self._J * self._row_scale[:, None]

    @property
    def _row_scale(self) -> np.ndarray:
        n = len(self.q_des)
        return np.concatenate([np.full(4 * n, 1e3), np.full(n, 1e3), np.full(2 * n, 1e6)])


def default_bounds(
    R0, alpha2_range0, length_mm: float = 15.0, normal: float = 0.5, offset_mm: float = 20.0, angle_rad: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """L_b, U_b in design units around an initial design [OWN]: point coordinates +/- ``length_mm``, line
    normal components +/- ``normal``, line offsets +/- ``offset_mm``, alpha_2 ends +/- ``angle_rad``. Wide
    enough to reshape the mechanism, narrow enough to keep it the same assembly mode and the size of the
    seed's Tables 3-4."""
    x0 = np.concatenate([np.asarray(R0) / R_SCALE, np.asarray(alpha2_range0, dtype=float)])
    w = np.array([length_mm] * 10 + [normal, normal, offset_mm, normal, normal, offset_mm] + [angle_rad] * 2)
    return x0 - w, x0 + w


def synthesize(
    des: Desired,
    linkage: Linkage,
    max_error_m: float = 0.010,
    enc: Encumbrance | None = None,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
    free=None,
    maxiter: int = 400,
    disc_min_m2: float = 25e-6,
    weights=None,
) -> SynthesisResult:
    """Fit ``linkage.R`` (and alpha_2's range when ``des`` gives progress) to ``des`` (eq. 15-19).

    ``max_error_m`` is eq. 16's C [m]; ``enc`` the encumbrance curve h of eq. 17; ``bounds`` (L_b, U_b) in
    design units over the 18 variables (R then alpha_2 open/closed; :func:`default_bounds` if None);
    ``free`` the indices of the variables to fit (default: all 16 of R, plus the 2 alpha_2 ends when fitted);
    ``weights`` (N,) per-sample weights of eq. 15 (default: all 1, the seed's objective; see
    :func:`endpoint_weights`); ``disc_min_m2`` the assembly margin: the squared half-chord of both circle-guide intersections, default (5 mm)^2 [OWN: a near-tangent intersection is a dead point, where the closed form is ill-conditioned and a real guide would jam].
    """
    from scipy.optimize import Bounds, NonlinearConstraint, minimize

    R0 = check_R(linkage.R)
    enc = enc or Encumbrance()
    C = check_range("max_error_m", max_error_m, 1e-6, 0.1)
    if int(maxiter) != maxiter or not 1 <= maxiter <= 100000:
        raise ParameterError(f"maxiter={maxiter!r} must be an integer in [1, 100000]")
    fit_alpha = des.alpha2 is None
    if free is None:
        free = np.arange(18 if fit_alpha else 16)
    free = np.asarray(free, dtype=int)
    if free.size == 0 or free.min() < 0 or free.max() >= (18 if fit_alpha else 16) or len(set(free.tolist())) != free.size:
        raise ParameterError(f"free={free.tolist()!r} must be distinct indices in [0, {17 if fit_alpha else 15}]")
    if weights is not None:
        weights = np.asarray(check_vector("weights", weights, len(des.q_des), 0.0, 1e6))
        if weights.sum() <= 0:
            raise ParameterError("weights must not all be 0; valid: non-negative numbers, at least one > 0")
    prob = _Problem(des, R0, linkage.branch, linkage.alpha2_range_rad, enc, free, disc_min_m2, weights)
    lb, ub = bounds if bounds is not None else default_bounds(R0, linkage.alpha2_range_rad)
    lb, ub = np.asarray(lb, dtype=float), np.asarray(ub, dtype=float)
    if lb.shape != (18,) or ub.shape != (18,) or np.any(lb > ub):
        raise ParameterError("bounds must be two (18,) arrays (R in design units, then alpha_2 open/closed) with L_b <= U_b")
    z0 = prob.base[free]
    z0 = np.clip(z0, lb[free], ub[free])
    n = len(des.q_des)
    cmm = C * 1e3
    lo = np.concatenate([np.full(4 * n, -cmm), np.full(n, -np.inf), np.full(2 * n, disc_min_m2 * 1e6)])
    hi = np.concatenate([np.full(4 * n, cmm), np.zeros(n), np.full(2 * n, np.inf)])
    con = NonlinearConstraint(prob.cons, lo, hi, jac=prob.cons_jac, hess=lambda z, v: np.zeros((len(z), len(z))))
    out0 = prob.outputs(z0)
    e0 = errors_mm(des.q_des, out0[: 4 * n].reshape(n, 4) + des.q_des)
    import warnings

    from threadpoolctl import threadpool_limits

    # BLAS on one thread: the interior point's QR factorisations are small and only contend with threads.
    with warnings.catch_warnings(), threadpool_limits(limits=1, user_api="blas"):
        warnings.simplefilter("ignore")  # trust-constr warns about the delta_grad == 0 of a GN Hessian
        sol = minimize(
            prob.f,
            z0,
            jac=prob.grad,
            hess=prob.hess,
            method="trust-constr",
            bounds=Bounds(lb[free], ub[free]),
            constraints=[con],
            options={"maxiter": int(maxiter), "gtol": 1e-10, "xtol": 1e-10, "verbose": 0},
        )
    z, nit = np.clip(sol.x, lb[free], ub[free]), int(sol.nit)
    x = prob.full(z)
    R = x[:16] * R_SCALE
    a2 = prob.alpha2(x)
    st = solve_raw(a2, R, linkage.branch)
    q_sim = np.column_stack([st.points["E"], st.points["F"]])
    mean_e, max_e, max_c = errors_mm(des.q_des, q_sim)
    margin = float(enc.margin(st.points["C"]).min() * 1e3)
    rng = (float(x[16]), float(x[17])) if fit_alpha else (float(a2.min()), float(a2.max()))
    ok = bool(np.all(st.disc >= 0.0)) and margin >= -1e-6 and max_c <= cmm + 1e-6
    names = R_NAMES + ("alpha2_open", "alpha2_closed")
    width = ub[free] - lb[free]
    tol = 1e-4 * width  # the interior point stops ~1e-6..1e-5 of the width inside an active bound [measured]
    on_bound = (np.abs(z - lb[free]) <= tol) | (np.abs(z - ub[free]) <= tol)
    at_bounds = tuple(names[i] for i in free[on_bound])
    return SynthesisResult(
        R=R,
        alpha2=a2,
        alpha2_range=rng,
        mean_error_mm=mean_e,
        max_error_mm=max_e,
        max_abs_component_mm=max_c,
        encumbrance_margin_mm=margin,
        initial_mean_error_mm=e0[0],
        initial_max_error_mm=e0[1],
        success=ok,
        message=str(sol.message),
        n_iter=nit,
        q_sim=q_sim,
        q_des=des.q_des,
        at_bounds=at_bounds,
    )


def r_as_dict(R) -> dict[str, float]:
    """R as {name: value} with lengths in mm (for reports)."""
    return {k: float(v / s) for k, v, s in zip(R_NAMES, np.asarray(R), R_SCALE)}


# ---------------------------------------------------------------------------------------------- designs
#: Indices of the variables that the table mapping leaves open (guide 2's offset c2 and the alpha_2 range
#: at the open and closed hand); see :func:`exo_gym.linkage.mechanism.table_R`.
TABLE_FREE = (15, 16, 17)
#: Initial alpha_2 range for the table designs [rad] [OWN]: the open/closed angles where the table
#: mechanism's E is nearest the gesture's end points (found on a 5 deg grid).
TABLE_ALPHA2_START = (math.radians(-15.0), math.radians(-55.0))
DESIGN_DIR = __import__("pathlib").Path(__file__).with_name("designs")


def table_linkage(subject: str = "TH1", finger: str = "index", n: int = 41) -> Linkage:
    """The mechanism of seed 001 Tables 3-4 (mapping in :func:`~exo_gym.linkage.mechanism.table_R`), with
    the entries the tables leave open (c2, alpha_2 range) fitted to ``subject``'s gesture (eq. 15, every
    other entry held; max-error constraint relaxed to 50 mm)."""
    from exo_gym.linkage.mechanism import DEFAULT_BRANCH, DEFAULT_MOUNT_M, table_R

    R = table_R(subject, finger)
    lk = Linkage(
        R=tuple(R),
        branch=DEFAULT_BRANCH,
        mount_m=DEFAULT_MOUNT_M,
        alpha2_range_rad=TABLE_ALPHA2_START,
        name=f"table_{subject}_{finger}",
    )
    des = desired_from_gesture(subject, finger, mount_m=lk.mount_m, n=n)
    res = synthesize(des, lk, max_error_m=0.05, free=list(TABLE_FREE), maxiter=300)
    return Linkage(
        R=tuple(res.R),
        branch=lk.branch,
        mount_m=lk.mount_m,
        alpha2_range_rad=res.alpha2_range,
        cable_exit_m=lk.cable_exit_m,
        cable_anchor4_m=lk.cable_anchor4_m,
        name=lk.name,
    )


def linkage_to_dict(lk: Linkage) -> dict:
    """JSON-friendly description (lengths in mm, angles in deg), readable by :func:`linkage_from_dict`."""
    return {
        "name": lk.name,
        "R": r_as_dict(lk.R),
        "R_units": "mm for points and line offsets c1, c2; a, b unitless (frames as in exo_gym.linkage.mechanism)",
        "branch": list(lk.branch),
        "mount_mm": [v * 1e3 for v in lk.mount_m],
        "alpha2_open_closed_deg": [math.degrees(v) for v in lk.alpha2_range_rad],
        "cable_exit_mm": [v * 1e3 for v in lk.cable_exit_m],
        "cable_anchor4_mm": [v * 1e3 for v in lk.cable_anchor4_m],
    }


def linkage_from_dict(d: dict) -> Linkage:
    """Inverse of :func:`linkage_to_dict` (validated)."""
    try:
        R = [d["R"][k] * s for k, s in zip(R_NAMES, R_SCALE)]
        return Linkage(
            R=tuple(R),
            branch=tuple(d["branch"]),
            mount_m=tuple(v * 1e-3 for v in d["mount_mm"]),
            alpha2_range_rad=tuple(math.radians(v) for v in d["alpha2_open_closed_deg"]),
            cable_exit_m=tuple(v * 1e-3 for v in d["cable_exit_mm"]),
            cable_anchor4_m=tuple(v * 1e-3 for v in d["cable_anchor4_mm"]),
            name=str(d.get("name", "custom")),
        )
    except (KeyError, TypeError) as e:
        raise ParameterError(f"linkage description is missing or has a bad field: {e}") from None


def designed_linkage(subject: str = "TH1", finger: str = "index") -> Linkage:
    """The synthesised mechanism shipped in ``exo_gym/linkage/designs/linkage_<subject>_<finger>.json``
    (written by ``exo-gym synthesize --subject S --finger F --out exo_gym/linkage/designs``)."""
    import json

    from exo_gym.model.params import FINGERS, SUBJECTS

    check_choice("subject", subject, SUBJECTS)
    check_choice("finger", finger, FINGERS)
    path = DESIGN_DIR / f"linkage_{subject}_{finger}.json"
    if not path.is_file():
        have = sorted(p.stem.removeprefix("linkage_") for p in DESIGN_DIR.glob("linkage_*.json"))
        raise ParameterError(
            f"no synthesised design for subject={subject!r}, finger={finger!r}; valid: {', '.join(have)} "
            f"(or write one with `exo-gym synthesize --subject {subject} --finger {finger} "
            f"--out {DESIGN_DIR}`)"
        )
    return linkage_from_dict(json.loads(path.read_text()))


#: Links checked for clearance: the pin-to-pin segments of bodies 2 and 3 (body 4 sits on the intermediate
#: phalanx by design, and E on its skin), against the metacarpal and the proximal phalanx.
CLEARANCE_LINKS = (("A", "C"), ("C", "D"), ("A", "D"), ("B", "C"), ("C", "E"), ("B", "E"))


def clearance_mm(lk: Linkage, subject: str, finger: str, n: int = 41) -> float:
    """Smallest distance [mm] over the gesture between the straight pin-to-pin links of bodies 2 and 3 and
    the skin of the metacarpal (a 70 mm capsule behind the MCP, radius 1.1 r1, as the model's) and of the
    proximal phalanx (radius r1); negative = the straight link passes through the finger. The real parts
    can be shaped around the finger (seed 001 Fig. 18); this measures how much they would have to be."""
    from exo_gym.linkage.kinematics import (
        finger_lengths,
        finger_radii,
        gesture_joint_trajectory,
        phalanx_points,
        segment_distance,
        virtual_gesture,
    )

    theta, _ = gesture_joint_trajectory("open", n, closed_deg=LINKAGE_CLOSED_DEG, open_deg=LINKAGE_OPEN_DEG)
    L, r = finger_lengths(subject, finger), finger_radii(subject, finger)
    if subject != "TH2":
        theta, _ = virtual_gesture(theta, finger_lengths("TH2", finger), L)
    fp = phalanx_points(theta, L)
    a = lk.alpha2_range_rad
    s = (theta - theta[-1]) @ (theta[0] - theta[-1]) / ((theta[0] - theta[-1]) @ (theta[0] - theta[-1]))
    st = solve_raw(a[0] + (a[1] - a[0]) * s, lk.R, lk.branch)
    P = {k: v + np.asarray(lk.mount_m) for k, v in st.points.items()}
    meta = (np.tile([-0.070 * sum(L) / 0.093, 0.0], (n, 1)), np.tile([-1.1 * r[0], 0.0], (n, 1)), 1.1 * r[0])
    prox = (fp.mcp, fp.pip, r[0])
    worst = np.inf
    for p0, p1 in CLEARANCE_LINKS:
        for c0, c1, rad in (meta, prox):
            worst = min(worst, float((segment_distance(P[p0], P[p1], c0, c1) - rad).min()))
    return worst * 1e3


def run_synthesis(
    subject: str = "TH1",
    finger: str = "index",
    out=None,
    n: int = 41,
    max_error_m: float = 0.010,
    maxiter: int = 600,
    enc: Encumbrance | None = None,
    endpoint_weight: float = 1.0,
    bounds_scale: float = 1.0,
    pulley_radius_m: float | None = None,
) -> tuple[Linkage, SynthesisResult, dict]:
    """``exo-gym synthesize``: table design -> full synthesis (all 16 R entries + alpha_2 range) on the
    subject's (virtual) opening gesture. Writes ``linkage_<S>_<F>.json``, ``synthesis_<S>_<F>.md`` and
    ``synthesis_<S>_<F>.png`` to ``out`` if given. Returns the design, the result and the report dict."""
    if int(n) != n or not 5 <= n <= 2000:
        raise ParameterError(f"n={n!r} must be an integer in [5, 2000]")
    start = table_linkage(subject, finger)
    des = desired_from_gesture(subject, finger, mount_m=start.mount_m, n=int(n))
    enc = enc or Encumbrance()
    k = check_range("bounds_scale", bounds_scale, 0.1, 10.0)
    bounds = default_bounds(
        start.R, start.alpha2_range_rad, length_mm=15.0 * k, normal=min(0.5 * k, 1.0), offset_mm=20.0 * k, angle_rad=1.0 * k
    )
    res = synthesize(
        des,
        start,
        max_error_m=max_error_m,
        enc=enc,
        maxiter=maxiter,
        bounds=bounds,
        weights=endpoint_weights(len(des.q_des), endpoint_weight),
    )
    lk = Linkage(
        R=tuple(res.R),
        branch=start.branch,
        mount_m=start.mount_m,
        alpha2_range_rad=res.alpha2_range,
        cable_exit_m=start.cable_exit_m,
        cable_anchor4_m=start.cable_anchor4_m,
        name=f"synth_{subject}_{finger}",
    )
    from exo_gym.linkage.build import ServoParams

    servo = ServoParams() if pulley_radius_m is None else ServoParams(pulley_radius_m=pulley_radius_m)
    a2 = lk.alpha2_range_rad
    travel = float(abs(lk.cable_length(a2[1])[0] - lk.cable_length(a2[0])[0]))
    table_err = errors_mm(des.q_des, _q_sim(start, des))
    P = lk.points_in_finger_frame(lk.grid(41))
    open_x = [P[k][0, 0] for k in "ABCDEF"]
    size = {
        "pin_length_open_mm": (max(open_x) - min(open_x)) * 1e3,
        "pin_height_max_mm": max(float(P[k][:, 1].max()) for k in "ABCDEF") * 1e3,
    }
    report = {
        "subject": subject,
        "finger": finger,
        "samples": int(n),
        "endpoint_weight": float(endpoint_weight),
        "gesture": "virtual opening (TH2 joint trajectory on the subject's hand)" if subject != "TH2" else "opening",
        "table_design": {"mean_error_mm": table_err[0], "max_error_mm": table_err[1]},
        "synthesised": {
            "mean_error_mm": res.mean_error_mm,
            "max_error_mm": res.max_error_mm,
            "max_abs_component_mm": res.max_abs_component_mm,
            "max_error_constraint_C_mm": max_error_m * 1e3,
            "encumbrance_margin_mm": res.encumbrance_margin_mm,
            "cable_travel_mm": travel * 1e3,
            "pulley_travel_mm": servo.max_travel_m * 1e3,
            "feasible": bool(res.success and travel <= servo.max_travel_m),
            "iterations": res.n_iter,
            "optimizer_message": res.message,
            "bounds_scale": float(bounds_scale),
            "at_bounds": list(res.at_bounds),
        },
        "alpha2_open_closed_deg": [math.degrees(v) for v in res.alpha2_range],
        # outline check against seed 001 Tables 5-6 (total [length, height] of the real parts: TH1 index
        # 12 x 4.2 cm, TH2 index 11.6 x 4.0 cm, part outlines included): the pins' extent along the hand at the
        # open pose, and the highest pin above the metacarpal axis over the gesture
        **size,
        "clearance_mm": clearance_mm(lk, subject, finger),
    }
    if travel > servo.max_travel_m:  # the servo could not reel the cable in: refused, nothing written
        raise ParameterError(
            f"the synthesised {subject} {finger} design needs {travel * 1e3:.1f} mm of cable travel, more "
            f"than the servo's pulley reels in ({servo.max_travel_m * 1e3:.1f} mm = "
            f"{math.degrees(servo.rotation_rad):.0f} deg x {servo.pulley_radius_m * 1e3:g} mm); valid: "
            f"--pulley-radius-mm >= {travel / servo.rotation_rad * 1e3:.2f}"
        )
    if out is not None:
        _write_outputs(out, lk, start, res, report, enc)
    return lk, res, report


def _q_sim(lk: Linkage, des: Desired) -> np.ndarray:
    a = lk.alpha2_range_rad
    st = solve_raw(a[0] + (a[1] - a[0]) * des.progress, lk.R, lk.branch)
    return np.column_stack([st.points["E"], st.points["F"]])


def _write_outputs(out, lk: Linkage, start: Linkage, res: SynthesisResult, report: dict, enc: Encumbrance) -> None:
    import json

    outp = out_dir(out)
    tag = f"{report['subject']}_{report['finger']}"
    (outp / f"linkage_{tag}.json").write_text(json.dumps(linkage_to_dict(lk), indent=2) + "\n")
    s = report["synthesised"]
    t = report["table_design"]
    lines = [
        f"# Mechanism synthesis: {report['subject']} {report['finger']} finger",
        "",
        f"Desired: {report['gesture']}, {report['samples']} samples; dorsal skin points at the middle of the intermediate (E) and distal (F) phalanges.",
        "",
        "| design | mean error mm | max error mm |",
        "|---|---|---|",
        f"| Tables 3-4 (c2, alpha_2 range fitted) | {t['mean_error_mm']:.2f} | {t['max_error_mm']:.2f} |",
        f"| synthesised (eq. 15-19, trust-constr) | {s['mean_error_mm']:.2f} | {s['max_error_mm']:.2f} |",
        "",
        f"Max |component| error {s['max_abs_component_mm']:.2f} mm (constraint C = {s['max_error_constraint_C_mm']:.1f} mm); "
        f"encumbrance margin min(h(C_x) - C_y) = {s['encumbrance_margin_mm']:.2f} mm; cable travel "
        f"{s['cable_travel_mm']:.1f} mm of the pulley's {s['pulley_travel_mm']:.1f} mm; feasible: {s['feasible']}; "
        f"{s['iterations']} iterations ({s['optimizer_message']}). On a bound L_b / U_b "
        f"(bounds x {s['bounds_scale']:g}): {', '.join(s['at_bounds']) or 'none'}"
        + (
            " - the bounds, not the data, limit the fit (`exo-gym synthesize --bounds-scale` widens them)."
            if s["at_bounds"]
            else "."
        ),
        f"alpha_2 open / closed: {report['alpha2_open_closed_deg'][0]:.2f} / {report['alpha2_open_closed_deg'][1]:.2f} deg.",
        f"Size: the pins span {report['pin_length_open_mm']:.0f} mm along the hand at the open pose and rise at most "
        f"{report['pin_height_max_mm']:.0f} mm above the metacarpal axis (seed 001 Tables 5-6, whole parts: TH1 index "
        f"120 x 42 mm, TH2 index 116 x 40 mm). Clearance of the straight pin-to-pin links of bodies 2-3 from the "
        f"metacarpal and proximal-phalanx skin: {report['clearance_mm']:.1f} mm (negative: a straight link would pass "
        f"through the finger; the real parts must be shaped around it).",
        "",
        "R (mm; a, b unitless):",
        "",
        "| entry | table | synthesised |",
        "|---|---|---|",
    ]
    rt, rs = r_as_dict(start.R), r_as_dict(lk.R)
    lines += [f"| {k} | {rt[k]:.3f} | {rs[k]:.3f} |" for k in R_NAMES]
    (outp / f"synthesis_{tag}.md").write_text("\n".join(lines) + "\n")
    (outp / f"synthesis_{tag}.json").write_text(json.dumps(report, indent=2) + "\n")
    _plot(outp / f"synthesis_{tag}.png", lk, start, res, enc, report)


def _plot(path, lk: Linkage, start: Linkage, res: SynthesisResult, enc: Encumbrance, report: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = np.asarray(lk.mount_m) * 1e3
    fig, ax = plt.subplots(figsize=(8, 6))
    qd, qs = res.q_des * 1e3, res.q_sim * 1e3
    ax.plot([], [], "-", color="tan", lw=6, alpha=0.35, label="finger (desired gesture), 3 instants")
    ax.plot(qd[:, 0] + m[0], qd[:, 1] + m[1], "g-", lw=3, alpha=0.5, label="desired intermediate (dorsal midpoint)")
    ax.plot(qd[:, 2] + m[0], qd[:, 3] + m[1], "b-", lw=3, alpha=0.5, label="desired distal (dorsal midpoint)")
    ax.plot(qs[:, 0] + m[0], qs[:, 1] + m[1], "g--", label="mechanism E")
    ax.plot(qs[:, 2] + m[0], qs[:, 3] + m[1], "b--", label="mechanism F")
    st = solve_raw(res.alpha2, lk.R, lk.branch)
    # the finger (the desired gesture) at the same three instants, for context
    from exo_gym.linkage.kinematics import finger_lengths, finger_radii, gesture_joint_trajectory, phalanx_points, virtual_gesture

    subj, fing = report["subject"], report["finger"]
    theta, _ = gesture_joint_trajectory("open", len(res.alpha2), closed_deg=LINKAGE_CLOSED_DEG, open_deg=LINKAGE_OPEN_DEG)
    if subj != "TH2":
        theta, _ = virtual_gesture(theta, finger_lengths("TH2", fing), finger_lengths(subj, fing))
    fpts = phalanx_points(theta, finger_lengths(subj, fing))
    r = finger_radii(subj, fing)
    for k in (0, len(res.alpha2) // 2, len(res.alpha2) - 1):
        chain = np.array([fpts.mcp[k], fpts.pip[k], fpts.dip[k], fpts.tip[k]]) * 1e3
        ax.plot(chain[:, 0], chain[:, 1], "-", color="tan", lw=r[1] * 1e3 * 1.2, alpha=0.35, solid_capstyle="round", zorder=0)
    for k in (0, len(res.alpha2) // 2, len(res.alpha2) - 1):  # three poses of the linkage
        P = {n: st.points[n][k] * 1e3 + m for n in "ABCDEF"}
        for a, b, c in (
            ("A", "C", "orange"),
            ("C", "D", "orange"),
            ("B", "C", "red"),
            ("C", "E", "red"),
            ("E", "D", "green"),
            ("E", "F", "green"),
        ):
            ax.plot([P[a][0], P[b][0]], [P[a][1], P[b][1]], "-", color=c, lw=1.5, alpha=0.8)
        for n, p in P.items():
            ax.plot(*p, "ko", ms=3)
            if k == 0:
                ax.annotate(n, p, textcoords="offset points", xytext=(3, 3), fontsize=8)
    C = st.points["C"] * 1e3
    ax.plot(C[:, 0] + m[0], C[:, 1] + m[1], "r:", label="pin C")
    xs = np.linspace(C[:, 0].min() - 10, C[:, 0].max() + 10, 50)
    ax.plot(xs + m[0], enc.h(xs * 1e-3) * 1e3 + m[1], "k-.", lw=1, label="encumbrance limit h (C below)")
    s = report["synthesised"]
    ax.set_title(
        f"{report['subject']} {report['finger']}: mean {s['mean_error_mm']:.2f} mm, max {s['max_error_mm']:.2f} mm "
        f"(table design {report['table_design']['mean_error_mm']:.1f} / {report['table_design']['max_error_mm']:.1f} mm)"
    )
    ax.set_xlabel("x [mm] (MCP at 0, distal +)")
    ax.set_ylabel("z [mm] (dorsal +)")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
