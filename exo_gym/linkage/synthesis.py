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

from dataclasses import dataclass

import numpy as np

from exo_gym.errors import ParameterError, check_range, check_vector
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
