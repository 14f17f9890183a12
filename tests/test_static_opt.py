"""The allocation QP: optimality against an independent solver and the KKT conditions."""

from __future__ import annotations

import numpy as np
from scipy.optimize import lsq_linear

from exo_gym.static_opt import WarmBoxLsq, box_lsq, box_qp


def _kkt_ok(A, b, x, lo, hi, lam, tol=1e-6):
    grad = 2 * (A.T @ (A @ x - b) + lam * x)
    free = (x > lo + 1e-8) & (x < hi - 1e-8)
    scale = 1 + np.abs(grad).max()
    return (
        np.all(x >= lo - 1e-12)
        and np.all(x <= hi + 1e-12)
        and np.all(np.abs(grad[free]) <= tol * scale)
        and np.all(grad[(x <= lo + 1e-8) & ~free] >= -tol * scale)
        and np.all(grad[(x >= hi - 1e-8) & ~free] <= tol * scale)
    )


def test_box_lsq_matches_scipy_and_satisfies_kkt():
    rng = np.random.default_rng(0)
    for _ in range(500):
        n, m = rng.integers(2, 8, size=2)
        A = rng.normal(size=(m, n))
        b = 3 * rng.normal(size=m)
        lo = -rng.random(n) * (rng.random() < 0.5)
        hi = lo + rng.random(n) * 2 + 0.01
        lam = 10 ** rng.uniform(-6, -1)
        x = box_lsq(A, b, lo, hi, lam)
        ref = lsq_linear(
            np.vstack([A, np.sqrt(lam) * np.eye(n)]), np.concatenate([b, np.zeros(n)]), bounds=(lo, hi), method="bvls", tol=1e-12
        ).x
        f = lambda z: np.sum((A @ z - b) ** 2) + lam * np.sum(z * z)  # noqa: E731
        assert f(x) <= f(ref) + 1e-9
        assert _kkt_ok(A, b, x, lo, hi, lam)
        # the independent primal active-set implementation agrees
        assert np.allclose(box_qp(A.T @ A + lam * np.eye(n), A.T @ b, lo, hi), x, atol=1e-6)


def test_warm_start_gives_the_same_answer_as_cold():
    rng = np.random.default_rng(3)
    w = WarmBoxLsq()
    A = rng.normal(size=(3, 4))
    for _ in range(300):
        A = A + 0.05 * rng.normal(size=A.shape)
        b = rng.normal(size=3)
        lo, hi = np.zeros(4), np.full(4, 0.6)
        assert np.allclose(w(A, b, lo, hi, 1e-4), box_lsq(A, b, lo, hi, 1e-4), atol=1e-9)


def test_fixed_variables_lo_equal_hi():
    # e.g. the muscles at recovery 0 (u_max = 0): bounds coincide; both solvers must keep them fixed
    rng = np.random.default_rng(5)
    for _ in range(300):
        n, m = rng.integers(3, 9), rng.integers(2, 8)
        A = rng.normal(size=(m, n)) * 10 ** rng.uniform(0, 3, size=n)
        b = 3 * rng.normal(size=m)
        lo = -rng.random(n)
        hi = lo + rng.random(n) + 0.01
        fixed = rng.random(n) < 0.4
        hi[fixed] = lo[fixed]
        lam = 1e-3
        H = A.T @ A + lam * np.eye(n)
        x = box_lsq(A, b, lo, hi, lam)
        xo = box_qp(H, A.T @ b, lo, hi)
        f = lambda z: np.sum((A @ z - b) ** 2) + lam * np.sum(z * z)  # noqa: E731
        assert np.all(x[fixed] == lo[fixed]) and np.all(xo[fixed] == lo[fixed])
        assert abs(f(x) - f(xo)) <= 1e-8 * (1 + f(x))
