"""Eq. 2 (seed 000 §III-C2) independent of the hand: the targets, the residuals and their Jacobian on top of a
problem's ``model_arms_at``, and the interior-point solve (:func:`optimize_muscle`) with its result.

Both hands' path problems build on it: :class:`exo_gym.fidelity.optimize.PathProblem` (the parametric hand)
and :class:`exo_gym.fidelity.mobl_paths.MoblPathProblem` (MoBL-ARMS). It knows neither hand, so both modules
import it and neither imports the other's problem at module level (the method and its numbers:
:mod:`exo_gym.fidelity.optimize`'s docstring).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import NonlinearConstraint, minimize
from threadpoolctl import threadpool_limits

#: Central-difference step for the residual Jacobian [mm] [OWN]: the wrap geometry is smooth; at 1e-4 mm
#: the truncation error (~h^2) and round-off (~1e-12 m / h) are both below 1e-6 mm.
FD_STEP_MM = 1e-4


@dataclass
class Target:
    """Moment arms [mm, magnitude] to match at a grid of joint angles [deg]."""

    theta_deg: np.ndarray
    arm_mm: np.ndarray


class Eq2:
    """Eq. 2 on top of a problem's ``model_arms_at(joint, theta_deg, x)`` and ``targets``: residuals, their
    central-difference Jacobian, the objective. Shared by both hands' path problems."""

    targets: dict

    def residuals(self, x: np.ndarray) -> np.ndarray:
        return np.concatenate([self.model_arms_at(j, t.theta_deg, x) - t.arm_mm for j, t in self.targets.items()])

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        cols = []
        for k in range(len(x)):
            e = np.zeros(len(x))
            e[k] = FD_STEP_MM
            cols.append((self.residuals(x + e) - self.residuals(x - e)) / (2 * FD_STEP_MM))
        return np.array(cols).T

    def objective(self, x: np.ndarray) -> float:
        """Eq. 2 [mm^2]."""
        r = self.residuals(x)
        return float(r @ r)


@dataclass
class MuscleResult:
    muscle: str
    x0: np.ndarray
    x: np.ndarray
    j0: float
    j: float
    rmse0: dict[str, float]
    rmse: dict[str, float]
    nit: int
    n_evals: int
    message: str
    lower: np.ndarray = field(repr=False, default=None)
    upper: np.ndarray = field(repr=False, default=None)
    layout: list = field(repr=False, default_factory=list)
    #: how far the solver's own x left the bounds [mm] (before the final clip) and the final x's worst
    #: wrap-constraint violation [mm]
    raw_bound_violation: float = 0.0
    constraint_violation: float = 0.0


def _rmse_per_joint(prob, x: np.ndarray) -> dict[str, float]:
    return {j: float(np.sqrt(np.mean((prob.model_arms_at(j, t.theta_deg, x) - t.arm_mm) ** 2))) for j, t in prob.targets.items()}


def optimize_muscle(prob, maxiter: int = 200) -> MuscleResult:
    """Minimise eq. 2 with trust-constr (interior point: bounds + wrap-validity constraints) for a
    :class:`~exo_gym.fidelity.optimize.PathProblem` (parametric hand) or a :class:`~exo_gym.fidelity.mobl_paths.MoblPathProblem`."""
    cache: dict = {}

    def fun(x):
        key = x.tobytes()
        if cache.get("key") != key:
            r = prob.residuals(x)
            Jr = prob.jacobian(x)
            cache.update(key=key, r=r, Jr=Jr)
        r, Jr = cache["r"], cache["Jr"]
        return float(r @ r), 2.0 * Jr.T @ r

    def hess(x):
        fun(x)
        return 2.0 * cache["Jr"].T @ cache["Jr"]

    x0 = prob.x0.copy()
    j0 = prob.objective(x0)
    rmse0 = _rmse_per_joint(prob, x0)
    lb = prob.clearance_lower_bounds()
    keep = np.isfinite(lb)

    def violation(x) -> float:  # worst wrap-constraint violation [mm] (0 when feasible)
        return float(max(0.0, np.max(lb[keep] - prob.clearances(x)[keep]))) if keep.any() else 0.0

    n = len(x0)  # the clearances are near-linear in the offsets: a zero Hessian, a finite-difference Jacobian
    cons = (
        [
            NonlinearConstraint(
                lambda x: prob.clearances(x)[keep], lb[keep], np.inf, jac="2-point", hess=lambda x, v: np.zeros((n, n))
            )
        ]
        if keep.any()
        else []
    )
    # the interior point's QR factorisations are of ~100-400 rows: BLAS threads only contend (measured: 14 s
    # instead of 1 s on 2 busy cores), so one thread
    with threadpool_limits(limits=1, user_api="blas"):
        res = minimize(
            fun,
            x0,
            method="trust-constr",
            jac=True,
            hess=hess,
            bounds=prob.bounds,
            constraints=cons,
            options={"maxiter": maxiter, "gtol": 1e-10, "xtol": 1e-10, "verbose": 0},
        )
    raw = np.asarray(res.x, float)
    bound_violation = float(max(0.0, np.max(prob.bounds.lb - raw), np.max(raw - prob.bounds.ub)))
    x = np.clip(raw, prob.bounds.lb, prob.bounds.ub)  # removes interior-point round-off only (checked below)
    j, message = prob.objective(x), str(res.message)
    if bound_violation > 1e-6 or violation(x) > 1e-6:  # never return a path the builder would reject
        message = (
            f"infeasible result (bounds off by {bound_violation:.2g} mm, wrap constraints by "
            f"{violation(x):.2g} mm): kept the initial path; {message}"
        )
        x, j = x0, j0
    elif prob.acceptable(x) is not None:  # e.g. a MoBL path that gained a moment-arm jump
        message = f"refused ({prob.acceptable(x)}): kept the initial path; {message}"
        x, j = x0, j0
    elif j > j0:  # never return something worse than the start
        x, j, message = x0, j0, f"no improvement: kept the initial path; {message}"
    return MuscleResult(
        prob.muscle,
        x0,
        x,
        j0,
        j,
        rmse0,
        _rmse_per_joint(prob, x),
        int(res.nit),
        prob.n_evals,
        message,
        prob.bounds.lb,
        prob.bounds.ub,
        list(prob.layout),
        bound_violation,
        violation(x),
    )
