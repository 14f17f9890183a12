"""Small box-constrained least squares, the allocation step shared by the patient model and the PID.

    minimise  ||A x - b||^2 + lam ||x||^2    subject to  lo <= x <= hi

solved exactly by a primal active-set method (Lawson-Hanson style, with lower and upper bounds). For the
3-7 variables used here it converges in a handful of iterations; the result satisfies the KKT conditions
to round-off (``tests/test_static_opt.py`` compares with ``scipy.optimize.lsq_linear``).
"""

from __future__ import annotations

import numpy as np


def box_lsq(A: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray, lam: float = 0.0, max_iter: int = 50) -> np.ndarray:
    """Solve min ||A x - b||^2 + lam ||x||^2 s.t. lo <= x <= hi (lo <= hi elementwise)."""
    H = A.T @ A
    if lam:
        H = H + lam * np.eye(H.shape[0])
    g = A.T @ b
    return box_qp(H, g, np.asarray(lo, float), np.asarray(hi, float), max_iter)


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
        release = (at_lo & (grad < -1e-12)) | (at_hi & (grad > 1e-12))
        if not release.any():
            return x
        score = np.where(release, np.abs(grad), -1.0)
        k = int(np.argmax(score))
        free[k] = True
    return np.clip(x, lo, hi)


class WarmBoxLsq:
    """``box_lsq`` that first tries the previous call's active set (one linear solve when it still holds,
    as it does between consecutive control steps), falling back to the full active-set method."""

    def __init__(self) -> None:
        self._state: np.ndarray | None = None  # -1 at lower bound, +1 at upper, 0 free

    def __call__(self, A: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray, lam: float = 0.0) -> np.ndarray:
        H = A.T @ A
        n = H.shape[0]
        H.flat[:: n + 1] += lam
        g = A.T @ b
        st = self._state
        if st is not None and st.shape[0] == n:
            free = st == 0
            x = np.where(st < 0, lo, hi)
            if free.any():
                Hf = H[free][:, free]
                x[free] = np.linalg.solve(Hf, g[free] - H[free][:, ~free] @ x[~free])
            grad = H @ x - g
            if (
                np.all(x[free] >= lo[free]) and np.all(x[free] <= hi[free])
                and np.all(grad[st < 0] >= -1e-12) and np.all(grad[st > 0] <= 1e-12)
            ):
                return x
        x = box_qp(H, g, lo, hi)
        st = np.zeros(n, dtype=np.int8)
        st[x <= lo + 1e-12] = -1
        st[x >= hi - 1e-12] = 1
        st[(st != 0) & (lo == hi)] = -1
        self._state = st
        return x
