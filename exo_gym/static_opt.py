"""The static-optimisation QP shared by the patient model, the PID allocation and the CMC controller.

Every problem here is a small dense QP with simple bounds,

    minimise  1/2 x' H x + f' x    subject to  lo <= x <= hi,

e.g. a bounded least squares ``||A x - b||^2 + lam ||x||^2``. It is solved by DAQP (Arnstrom, Bemporad &
Axehill 2022, a dual active-set solver in C), chosen by measurement on this problem class (13 variables,
the CMC problem in joint mode): DAQP 5.8 us per solve and exact to 1e-13, OSQP 28 us and 2e-5 from the
optimum at tight tolerances, our own numpy primal active set 87 us. Warm start: DAQP takes the previous
solution's active bounds (flagged active-upper or active-lower) as its starting working set; measured on
a 10-variable instance: 11 iterations cold, 1 warm. If DAQP reports a failure (it should not for a
positive definite H) the primal active-set method below takes over. ``tests/test_static_opt.py`` checks
both against ``scipy.optimize.lsq_linear`` and the KKT conditions.
"""

from __future__ import annotations

import daqp
import numpy as np

_EMPTY: dict[int, np.ndarray] = {}
_ACTIVE, _LOWER = 1, 2  # DAQP constraint-state bits (its include/constants.h)


def _empty_rows(n: int) -> np.ndarray:
    a = _EMPTY.get(n)
    if a is None:
        a = _EMPTY[n] = np.zeros((0, n))
    return a


_ZERO_SENSE: dict[int, np.ndarray] = {}


def _zero_sense(n: int) -> np.ndarray:
    a = _ZERO_SENSE.get(n)
    if a is None:
        a = _ZERO_SENSE[n] = np.zeros(n, dtype=np.int32)  # DAQP reads it, never writes it
    return a


def solve_box_qp(
    H: np.ndarray, f: np.ndarray, lo: np.ndarray, hi: np.ndarray, sense: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """min 1/2 x'Hx + f'x s.t. lo <= x <= hi with DAQP; returns (x, sense) where ``sense`` marks the active
    bounds (pass it back for a warm start)."""
    n = f.shape[0]
    x = box_qp_daqp(H, f, lo, hi, sense)
    # DAQP's working-set flags: 1 = active (at the upper bound), 1 | 2 = active at the lower bound
    new_sense = np.zeros(n, dtype=np.int32)
    new_sense[x >= hi - 1e-10] = _ACTIVE
    new_sense[(x <= lo + 1e-10) & (hi > lo)] = _ACTIVE | _LOWER
    return x, new_sense


def box_qp_daqp(H: np.ndarray, f: np.ndarray, lo: np.ndarray, hi: np.ndarray, sense: np.ndarray | None = None) -> np.ndarray:
    """min 1/2 x'Hx + f'x s.t. lo <= x <= hi with DAQP (warm-started from ``sense`` if given), bounds exact.
    Without ``sense`` it is the cheapest call: for a handful of variables (the patient's 7) the warm-start
    bookkeeping of :func:`solve_box_qp` costs more than it saves."""
    n = f.shape[0]
    x, _, flag, _ = daqp.solve(H, f, _empty_rows(n), hi, lo, _zero_sense(n) if sense is None else sense)
    if flag < 1:  # pragma: no cover - fallback, not expected for positive definite H
        x = box_qp(H, -f, lo, hi)
    np.maximum(x, lo, out=x)  # DAQP meets bounds to its tolerance (~1e-10): make them exact
    return np.minimum(x, hi, out=x)


def box_lsq(A: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray, lam: float = 0.0) -> np.ndarray:
    """Solve min ||A x - b||^2 + lam ||x||^2 s.t. lo <= x <= hi (lo <= hi elementwise)."""
    H = A.T @ A
    if lam:
        H = H + lam * np.eye(H.shape[0])
    return solve_box_qp(H, -(A.T @ b), np.asarray(lo, float), np.asarray(hi, float))[0]


def box_qp(H: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray, max_iter: int = 50) -> np.ndarray:
    """Solve min 1/2 x'Hx - g'x s.t. lo <= x <= hi for a symmetric positive (semi)definite H."""
    # start from the clipped unconstrained solution (feasible); its clipped entries form the first active set
    try:
        x = np.linalg.solve(H, g)
    except np.linalg.LinAlgError:
        x = np.linalg.lstsq(H, g, rcond=None)[0]
    if np.all(x >= lo) and np.all(x <= hi):
        return x
    x = np.minimum(np.maximum(x, lo), hi)
    free = (x > lo) & (x < hi)
    movable = hi > lo  # variables with lo == hi are constants: never released
    fixed_val = x.copy()
    for _ in range(max_iter):
        # solve on the free set with the others fixed at their bounds
        xf = fixed_val.copy()
        if free.any():
            Hff = H[np.ix_(free, free)]
            rhs = g[free] - H[np.ix_(free, ~free)] @ fixed_val[~free]
            try:
                xf[free] = np.linalg.solve(Hff, rhs)
            except np.linalg.LinAlgError:
                xf[free] = np.linalg.lstsq(Hff, rhs, rcond=None)[0]
        # step toward xf, stopping at the first bound hit
        viol = free & ((xf < lo - 1e-12) | (xf > hi + 1e-12))
        if viol.any():
            d = xf - x
            with np.errstate(divide="ignore", invalid="ignore"):
                alpha_lo = np.where(d < 0, (lo - x) / d, np.inf)
                alpha_hi = np.where(d > 0, (hi - x) / d, np.inf)
            alpha = np.where(viol, np.minimum(alpha_lo, alpha_hi), np.inf)
            a = float(np.clip(alpha.min(), 0.0, 1.0))
            x = x + a * d
            k = int(np.argmin(alpha))
            free[k] = False
            x[k] = lo[k] if d[k] < 0 else hi[k]
            fixed_val[k] = x[k]
            continue
        x = xf
        # KKT: gradient of the objective at the bounds must point outward
        grad = H @ x - g
        at_lo = ~free & (x <= lo + 1e-12)
        at_hi = ~free & (x >= hi - 1e-12)
        release = movable & ((at_lo & (grad < -1e-12)) | (at_hi & (grad > 1e-12)))
        if not release.any():
            return x
        score = np.where(release, np.abs(grad), -1.0)
        k = int(np.argmax(score))
        free[k] = True
    return np.clip(x, lo, hi)


class WarmBoxLsq:
    """``box_lsq`` warm-started from the previous call's active set (consecutive control steps)."""

    def __init__(self) -> None:
        self._sense: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the warm start (a new episode must not depend on the previous one)."""
        self._sense = None

    def __call__(self, A: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray, lam: float = 0.0) -> np.ndarray:
        H = A.T @ A
        n = H.shape[0]
        H.flat[:: n + 1] += lam
        sense = self._sense if self._sense is not None and self._sense.shape[0] == n else None
        x, self._sense = solve_box_qp(H, -(A.T @ b), lo, hi, sense)
        return x
