"""The shared compiled numerics (Numba): the :func:`jit` decorator and its switch (``EXO_GYM_NO_NUMBA``), MuJoCo's
muscle curves, the bounded least squares (box QP) that the patient and CMC solve, and the buffer views
(:func:`arena`) through which a kernel reads MuJoCo's arrays. The kernels that know one module's layout live in
that module: the patient's in :mod:`exo_gym.patient`, CMC's in :mod:`exo_gym.controllers.cmc_qp`, the env's action
and observation in :mod:`exo_gym.env`, the rollout's record in :mod:`exo_gym.rollout`, Rerun's capture in
:mod:`exo_gym.viz.rerun_log`.

Numba is a dependency; where it cannot be imported :data:`HAVE_NUMBA` is False and every caller runs its numpy
path, which gives the same values to 1e-9 or bit for bit (``tests/test_kernels.py``, ``tests/test_compiled_step.py``).
The kernels are compiled on first use (~20-30 s on the 2-core VM, all of them) and cached next to their modules
(``cache=True``: later processes load them in well under a second); they release the GIL (``nogil=True``).

The muscle curves are MuJoCo's muscle model as its documentation defines it (modeling guide, "Muscles": the
length curve FL of lmin, lmax, the velocity curve FV of vmax, fvmax and the passive curve FP of fpmax, with
F0 = force, or scale / acc0 when force < 0); the tests check them against ``mju_muscleGain`` and
``mju_muscleBias`` and against MuJoCo's own actuation stage.
"""

from __future__ import annotations

import os
from contextlib import contextmanager

import numpy as np

try:  # pragma: no cover - which branch runs depends on the install
    import numba

    HAVE_NUMBA = True
    jit = numba.njit(cache=True, nogil=True)
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False

    def jit(f):
        return f


#: MuJoCo's mjMINVAL: the guard of every division in its muscle model
_MINVAL = 1e-15
#: the environment variable that switches every compiled path off (the numpy paths run instead)
SWITCH = "EXO_GYM_NO_NUMBA"
_OFF, _ON = ("1", "true", "yes", "on"), ("", "0", "false", "no", "off")


def enabled() -> bool:
    """Whether the compiled paths run: Numba is installed and ``EXO_GYM_NO_NUMBA`` is unset or false. The
    env and its patient read it when they are built, CMC at each ``reset``, ``rollout`` at each call."""
    v = os.environ.get(SWITCH, "").strip().lower()
    if v not in _OFF + _ON:
        from exo_gym.errors import ParameterError

        raise ParameterError(
            f"{SWITCH}={os.environ[SWITCH]!r} must be one of 1, true, yes, on (the numpy paths) or "
            "0, false, no, off, empty (the compiled kernels)"
        )
    return HAVE_NUMBA and v in _ON


@contextmanager
def numpy_paths():
    """Within it, patients built and CMC controllers reset take the numpy paths (``EXO_GYM_NO_NUMBA=1``);
    the variable is put back after."""
    old = os.environ.get(SWITCH)
    os.environ[SWITCH] = "1"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(SWITCH, None)
        else:
            os.environ[SWITCH] = old


@jit
def _fl(L, lmin, lmax):
    """Normalised active force-length curve FL(L) (1 at L = 1, 0 outside [lmin, lmax])."""
    if L < lmin or L > lmax:
        return 0.0
    a = 0.5 * (lmin + 1.0)
    b = 0.5 * (1.0 + lmax)
    if L <= a:
        x = (L - lmin) / max(_MINVAL, a - lmin)
        return 0.5 * x * x
    if L <= 1.0:
        x = (1.0 - L) / max(_MINVAL, 1.0 - a)
        return 1.0 - 0.5 * x * x
    if L <= b:
        x = (L - 1.0) / max(_MINVAL, b - 1.0)
        return 1.0 - 0.5 * x * x
    x = (lmax - L) / max(_MINVAL, lmax - b)
    return 0.5 * x * x


@jit
def _scales(length, lengthrange, acc0, prm):
    """(L, L0, F0): normalised length, optimal fibre length [m] and peak force [N] of ``prm``."""
    L0 = (lengthrange[1] - lengthrange[0]) / max(_MINVAL, prm[1] - prm[0])
    L = prm[0] + (length - lengthrange[0]) / max(_MINVAL, L0)
    F0 = prm[2] if prm[2] >= 0.0 else prm[3] / max(_MINVAL, acc0)
    return L, L0, F0


@jit
def muscle_tension(length, velocity, lengthrange, acc0, gprm, bprm):
    """(gain, bias) of one MuJoCo muscle as tensions [N] (positive pull): gain = F0 FL FV (its gainprm row),
    bias = F0 FP (its biasprm row), so that its force is -(gain x activation + bias) in MuJoCo's sign. A row:
    (range0, range1, force, scale, lmin, lmax, vmax, fpmax, fvmax)."""
    L, L0, F0 = _scales(length, lengthrange, acc0, gprm)
    lmin, lmax, vmax, fvmax = gprm[4], gprm[5], gprm[6], gprm[8]
    V = velocity / max(_MINVAL, L0 * vmax)
    y = fvmax - 1.0
    if V <= -1.0:
        FV = 0.0
    elif V <= 0.0:
        FV = (V + 1.0) * (V + 1.0)
    elif V <= y:
        FV = fvmax - (y - V) * (y - V) / max(_MINVAL, y)
    else:
        FV = fvmax
    gain = F0 * _fl(L, lmin, lmax) * FV
    L, L0, F0 = _scales(length, lengthrange, acc0, bprm)
    fpmax = bprm[7]
    b = 0.5 * (1.0 + bprm[5])
    if L <= 1.0:
        FP = 0.0
    elif L <= b:
        x = (L - 1.0) / max(_MINVAL, b - 1.0)
        FP = 0.5 * fpmax * x * x  # fpmax / 2 at b, slope continuous
    else:
        x = (L - b) / max(_MINVAL, b - 1.0)
        FP = 0.5 * fpmax * (1.0 + 2.0 * x)
    return gain, F0 * FP


@jit
def normal_equations(A, w, c, scale, H, f):
    """H = scale A' diag(w) A and f = scale A' diag(w) c (A: rows x n): the Hessian and gradient of
    scale / 2 ||diag(w)^(1/2) (A x + c)||^2, into H and f; the caller adds its diagonal terms to H."""
    rows, n = A.shape
    for r in range(n):
        fr = 0.0
        for k in range(rows):
            fr += A[k, r] * w[k] * c[k]
        f[r] = scale * fr
        for cc in range(r + 1):
            h = 0.0
            for k in range(rows):
                h += A[k, r] * w[k] * A[k, cc]
            H[r, cc] = scale * h
            H[cc, r] = scale * h


@jit
def _solve_spd(H, idx, nf, rhs, L, out):
    """out[:nf] = H[idx, idx]^-1 rhs[:nf] by Cholesky (H symmetric positive definite), in the work array L;
    no allocation (LAPACK's call overhead exceeds the arithmetic at these sizes)."""
    for a in range(nf):
        for c in range(a + 1):
            s = H[idx[a], idx[c]]
            for t in range(c):
                s -= L[a, t] * L[c, t]
            if a == c:  # (a floor against round-off only: every caller's H has a positive diagonal term)
                L[a, a] = np.sqrt(max(s, 1e-300))
            else:
                L[a, c] = s / L[c, c]
    for a in range(nf):  # forward: L y = rhs
        s = rhs[a]
        for t in range(a):
            s -= L[a, t] * out[t]
        out[a] = s / L[a, a]
    for a in range(nf - 1, -1, -1):  # back: L' x = y
        s = out[a]
        for t in range(a + 1, nf):
            s -= L[t, a] * out[t]
        out[a] = s / L[a, a]


@jit
def _subspace_minimum(H, f, x, state, free, rhs, L, sol):
    """The minimum of 1/2 x'Hx + f'x over the free variables (``state`` 0) with the others held at their
    values in ``x``: their indices into ``free[:nf]``, their values into ``sol[:nf]``; returns nf."""
    n = f.shape[0]
    nf = 0
    for i in range(n):
        if state[i] == 0:
            free[nf] = i
            nf += 1
    for a in range(nf):
        i = free[a]
        s = -f[i]
        for j in range(n):
            if state[j] != 0:
                s -= H[i, j] * x[j]
        rhs[a] = s
    _solve_spd(H, free, nf, rhs, L, sol)
    return nf


@jit
def box_qp(H, f, lo, hi, x):
    """min 1/2 x'Hx + f'x s.t. lo <= x <= hi for a symmetric positive definite H (a handful of variables):
    a primal active-set method from the clipped unconstrained solution, exact at termination (the KKT
    conditions to round-off). Writes the solution into ``x`` and returns the number of iterations."""
    return box_qp_from(H, f, lo, hi, x, np.zeros(f.shape[0], dtype=np.int64))


@jit
def box_qp_from(H, f, lo, hi, x, state):
    """:func:`box_qp` started from the active set ``state`` (per variable 0 free, -1 at lo, +1 at hi; all 0:
    from the unconstrained solution, as ``box_qp``): the subspace solution with those bounds held, clipped.
    On return ``state`` holds the solution's active set, so the next call of a slowly changing problem (CMC's,
    from one control step to the next) starts where this one ended: the same optimum (H is positive
    definite, so it is unique), in fewer iterations."""
    n = f.shape[0]
    free = np.empty(n, dtype=np.int64)
    rhs = np.empty(n)
    sol = np.empty(n)
    L = np.empty((n, n))
    cand = np.empty(n)
    for i in range(n):
        if state[i] == -1:
            x[i] = lo[i]
        elif state[i] == 1:
            x[i] = hi[i]
    nf = _subspace_minimum(H, f, x, state, free, rhs, L, sol)
    for a in range(nf):
        i = free[a]
        x[i] = sol[a]
        if x[i] <= lo[i]:
            x[i], state[i] = lo[i], -1
        elif x[i] >= hi[i]:
            x[i], state[i] = hi[i], 1
    for it in range(1, 20 * n + 2):
        for i in range(n):
            cand[i] = x[i]
        nf = _subspace_minimum(H, f, x, state, free, rhs, L, sol)
        for a in range(nf):
            cand[free[a]] = sol[a]
        # step towards the candidate as far as the bounds allow; a blocking bound joins the active set
        alpha, block = 1.0, -1
        for a in range(nf):
            i = free[a]
            dx = cand[i] - x[i]
            if cand[i] < lo[i] and dx < 0.0:
                t = (lo[i] - x[i]) / dx
                if t < alpha:
                    alpha, block = t, i
            elif cand[i] > hi[i] and dx > 0.0:
                t = (hi[i] - x[i]) / dx
                if t < alpha:
                    alpha, block = t, i
        for a in range(nf):
            i = free[a]
            x[i] += alpha * (cand[i] - x[i])
        if block >= 0:
            if cand[block] < lo[block]:
                x[block], state[block] = lo[block], -1
            else:
                x[block], state[block] = hi[block], 1
            continue
        # at the subspace minimum: release the bound whose multiplier has the wrong sign, if any
        worst, release, gmax = 0.0, -1, 0.0
        for i in range(n):
            g = f[i]
            for j in range(n):
                g += H[i, j] * x[j]
            gmax = max(gmax, abs(g))
            if state[i] == -1 and g < worst:  # at lo, the objective falls inwards
                worst, release = g, i
            elif state[i] == 1 and -g < worst:
                worst, release = -g, i
        # a multiplier of the wrong sign by more than round-off (relative to the largest gradient entry)
        if release < 0 or worst > -1e-14 * (1.0 + gmax):
            for i in range(n):
                x[i] = min(max(x[i], lo[i]), hi[i])
            return it
        state[release] = 0
    return -1  # pragma: no cover - not expected: an active-set method terminates in finitely many steps


def jacobian_map(ten_rownnz, ten_rowadr, ten_colind, ten_ids, dof) -> np.ndarray:
    """Where each muscle tendon's Jacobian entry at each finger dof sits in MuJoCo's sparse ``ten_J``
    (muscles x dofs; -1: structurally zero), from the model's sparsity pattern (``ten_J_rownnz``, ...)."""
    out = np.full((len(ten_ids), len(dof)), -1, dtype=np.int64)
    for k, t in enumerate(ten_ids):
        for p in range(int(ten_rowadr[t]), int(ten_rowadr[t] + ten_rownnz[t])):
            for i, c in enumerate(dof):
                if int(ten_colind[p]) == int(c):
                    out[k, i] = p
    return out


@jit
def muscle_gains(act_length, act_velocity, lengthrange, acc0, gainprm, biasprm, act_ids, out):
    """dTension/dActivation F0 FL FV [N] of the muscles ``act_ids`` (:func:`muscle_tension`) into ``out``."""
    for m in range(act_ids.shape[0]):
        a = act_ids[m]
        out[m] = muscle_tension(act_length[a], act_velocity[a], lengthrange[a], acc0[a], gainprm[a], biasprm[a])[0]


def arena(obj, names: tuple[str, ...], dtype=np.float64) -> tuple[np.ndarray, dict[str, int]]:
    """One ``dtype`` (float64, or int32 for MuJoCo's integer arrays) view of the stretch of MuJoCo's buffer that
    holds the arrays ``names`` of ``obj`` (an
    ``MjData`` or ``MjModel``: MuJoCo allocates all of their fixed-size arrays in one block, ``nbuffer`` bytes),
    and each array's offset in it [elements] (an empty array, which has no place in the buffer and is never
    read: 0). A compiled kernel then takes one array instead of one per field: Numba's dispatch costs ~0.3 us per
    argument (measured on the 2-core VM: a 9-array call 2.6 us, 6.9 us right after a physics step), as much as
    the arithmetic of a step's observation. The view does not own the memory: whoever holds it must hold ``obj``
    too (the env and the patient hold their Sim)."""
    import ctypes

    empty = {n: 0 for n in names if not getattr(obj, n).size}
    names = tuple(n for n in names if n not in empty)
    arrs = [getattr(obj, n) for n in names]
    addr = [a.__array_interface__["data"][0] for a in arrs]
    lo = min(addr)
    hi = max(p + a.nbytes for p, a in zip(addr, arrs))
    dt = np.dtype(dtype)
    size = dt.itemsize
    ctype = {np.dtype(np.float64): ctypes.c_double, np.dtype(np.int32): ctypes.c_int32}[dt]
    for n, a, p in zip(names, arrs, addr):
        if a.dtype != dt or not a.flags.c_contiguous or (p - lo) % size:  # pragma: no cover - MuJoCo's layout
            raise RuntimeError(f"{type(obj).__name__}.{n} is not a contiguous {dt} array in MuJoCo's buffer")
    if hi - lo > int(obj.nbuffer):  # pragma: no cover - the arrays are not in one block
        raise RuntimeError(f"the arrays {names} of {type(obj).__name__} are not in one buffer")
    view = np.frombuffer((ctype * ((hi - lo) // size)).from_address(lo), dtype=dt)
    return view, {**empty, **{n: (p - lo) // size for n, p in zip(names, addr)}}


@jit
def finite(a) -> bool:
    """Whether every entry of ``a`` is a finite number."""
    for i in range(a.shape[0]):
        x = float(a[i])
        if x != x or x == np.inf or x == -np.inf:
            return False
    return True
