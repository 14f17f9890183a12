"""Compiled kernels (Numba) for what runs every control step outside MuJoCo: the voluntary patient's
torque demand, muscle gains and its bounded least squares, in one call.

Numba is a dependency; where it cannot be imported :data:`HAVE_NUMBA` is False and
:class:`exo_gym.patient.VoluntaryPatient` runs its numpy path, which gives the same excitations to 1e-9
(``tests/test_kernels.py``). The kernels are compiled on first use (~30 s on the 2-core VM, all of them) and cached next
to this file (``cache=True``: later processes load them in well under a second); they release the GIL
(``nogil=True``) while they run.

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
    _jit = numba.njit(cache=True, nogil=True)
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False

    def _jit(f):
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


@_jit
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


@_jit
def _scales(length, lengthrange, acc0, prm):
    """(L, L0, F0): normalised length, optimal fibre length [m] and peak force [N] of ``prm``."""
    L0 = (lengthrange[1] - lengthrange[0]) / max(_MINVAL, prm[1] - prm[0])
    L = prm[0] + (length - lengthrange[0]) / max(_MINVAL, L0)
    F0 = prm[2] if prm[2] >= 0.0 else prm[3] / max(_MINVAL, acc0)
    return L, L0, F0


@_jit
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


@_jit
def _normal_equations(A, w, c, scale, H, f):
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


@_jit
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


@_jit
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


@_jit
def box_qp(H, f, lo, hi, x):
    """min 1/2 x'Hx + f'x s.t. lo <= x <= hi for a symmetric positive definite H (a handful of variables):
    a primal active-set method from the clipped unconstrained solution, exact at termination (the KKT
    conditions to round-off). Writes the solution into ``x`` and returns the number of iterations."""
    return box_qp_from(H, f, lo, hi, x, np.zeros(f.shape[0], dtype=np.int64))


@_jit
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


@_jit
def patient_excitation(
    M,
    qpos,
    qvel,
    qfrc_bias,
    ten_J,
    act_length,
    act_velocity,
    lengthrange,
    acc0,
    gainprm,
    biasprm,
    plan_q,
    plan_qd,
    plan_qdd,
    ff,
    k,
    dof,
    qadr,
    act_ids,
    jmap,
    prm,
    out,
):
    """The voluntary patient's excitations (:meth:`exo_gym.patient.VoluntaryPatient.excitation`) at control
    step ``k`` of its plan (rows of ``plan_q``, ``plan_qd``, ``plan_qdd`` and of the feed-forward ``ff``) into
    ``out``; ``prm`` = (kp, kd, lam, u_max):

        tau* = M q''_ref + ff + c(q, q') + kp (q_ref - q) + kd (q'_ref - q'),
        min_u ||A u - (tau* + J' bias)||^2 + lam mean(A^2) ||u||^2,  0 <= u <= u_max,  A = -J' diag(gain),

    with M the full mass matrix (``mj_fullM``), J the muscle tendons' Jacobian rows at the finger dofs (MuJoCo's
    sparse ``ten_J``, entries located by :func:`jacobian_map`) and (gain, bias) :func:`muscle_tension` at the
    current lengths and velocities. Returns the QP's iteration count."""
    kp, kd, lam, umax = prm[0], prm[1], prm[2], prm[3]
    nj = dof.shape[0]
    nm = act_ids.shape[0]
    tau = np.empty(nj)
    for i in range(nj):
        s = 0.0
        for j in range(nj):
            s += M[dof[i], dof[j]] * plan_qdd[k, j]
        tau[i] = s + ff[k, i] + qfrc_bias[dof[i]] + kp * (plan_q[k, i] - qpos[qadr[i]]) + kd * (plan_qd[k, i] - qvel[dof[i]])
    A = np.empty((nj, nm))
    rhs = tau.copy()
    ss = 0.0
    for m in range(nm):
        a = act_ids[m]
        gain, bias = muscle_tension(act_length[a], act_velocity[a], lengthrange[a], acc0[a], gainprm[a], biasprm[a])
        for i in range(nj):
            p = jmap[m, i]
            jt = ten_J[p] if p >= 0 else 0.0
            A[i, m] = -jt * gain
            rhs[i] += jt * bias
            ss += A[i, m] * A[i, m]
    ridge = lam * (ss / (nj * nm) + 1e-12)
    H = np.empty((nm, nm))
    f = np.empty(nm)
    _normal_equations(A, np.ones(nj), -rhs, 1.0, H, f)
    lo = np.zeros(nm)
    hi = np.full(nm, umax)
    for r in range(nm):
        H[r, r] += ridge
    return box_qp(H, f, lo, hi, out)


@_jit
def cmc_allocate(
    qacc0, B, a_now, target, W, D, umax, tau_act, tau_deact, is_muscle, T, r_lo, r_hi, x, a_lo, a_hi, u, qacc_pred, state
):
    """The CMC controller's step 3-4 (:mod:`exo_gym.controllers.cmc_qp`) after its affine map: the activations
    reachable within the look-ahead ``T`` (capped at ``umax``), the QP

        min  sum_i D_i x_i^2 + sum_k W_k (q''_k(x) - target_k)^2,  q''(x) = qacc0 + B (x - [a_now, 0]),
        s.t. [a_lo, r_lo] <= x <= [a_hi, r_hi]

    (x: activations, then reserves) by :func:`box_qp_from` the active set ``state`` (the last step's: the
    bounds that held then mostly hold now), the excitations ``u`` that drive each activation to its optimum in
    ``T`` (before the reflex correction and the clip) and the predicted accelerations. Writes x, a_lo, a_hi, u,
    qacc_pred and state; returns the QP's iteration count."""
    nv, nx = B.shape
    na = a_now.shape[0]
    e_up = np.empty(na)
    e_dn = np.empty(na)
    lo = np.empty(nx)
    hi = np.empty(nx)
    for i in range(na):
        scale = 0.5 + 1.5 * min(max(a_now[i], 0.0), 1.0) if is_muscle[i] else 1.0
        e_up[i] = np.exp(-T / (tau_act[i] * scale))
        e_dn[i] = np.exp(-T * scale / tau_deact[i])
        h = max(umax[i] - (umax[i] - a_now[i]) * e_up[i], 0.0)
        if a_now[i] > umax[i]:
            h = max(a_now[i] * e_dn[i], umax[i])
        a_hi[i] = h
        a_lo[i] = min(a_now[i] * e_dn[i], h)
        lo[i], hi[i] = a_lo[i], h
    for j in range(nx - na):
        lo[na + j], hi[na + j] = r_lo[j], r_hi[j]
    c = np.empty(nv)  # residual at x = 0
    for k in range(nv):
        s = qacc0[k] - target[k]
        for i in range(na):
            s -= B[k, i] * a_now[i]
        c[k] = s
    H = np.empty((nx, nx))
    f = np.empty(nx)
    _normal_equations(B, W, c, 2.0, H, f)
    for r in range(nx):
        H[r, r] += 2.0 * D[r]
    it = box_qp_from(H, f, lo, hi, x, state)
    for i in range(na):
        e = e_up[i] if x[i] > a_now[i] else e_dn[i]
        u[i] = (x[i] - a_now[i] * e) / (1.0 - e)
    for k in range(nv):
        s = qacc0[k]
        for r in range(nx):
            s += B[k, r] * (x[r] - (a_now[r] if r < na else 0.0))
        qacc_pred[k] = s
    return it


@_jit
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


#: the layout of :func:`observe_reward`'s integer parameters: (state count, actuator-block count, offset of the
#: joint reaction force sensors, offset of qvel, nv), then the state's offsets, then the actuator forces' offsets
OBS_HEADER = 5
#: :func:`observe_reward`'s float parameters: the envelope's bounds (q lo, hi per finger joint), its speed
#: bound, then the actuator blocks' scales
OBS_FLOATS = 7


@_jit
def observe_reward(D, R, k, I, F, recovery, S):
    """The environment's observation at control step ``k`` (:meth:`exo_gym.env.ExoEnv._observe_and_reward`'s
    Python path, the same float32 values) from ``D``, a view of MjData's buffer (:func:`arena`): the finger and
    device state, row k of the reference block ``R``, the device's actuator blocks (force x scale), ``recovery``.
    Into ``S``: the finger's errors q - q_ref (3), their mean square, the mean joint reaction force [N] (norm of
    each of the three force sensors), max |qvel| and 1.0 if the finger is outside its envelope (else 0.0)."""
    ns, na, jrf, qv, nv = I[0], I[1], I[2], I[3], I[4]
    nref = R.shape[1]
    obs = np.empty(ns + nref + na + 1, dtype=np.float32)
    for i in range(ns):
        obs[i] = D[I[OBS_HEADER + i]]
    for j in range(nref):
        obs[ns + j] = R[k, j]
    for j in range(na):
        obs[ns + nref + j] = D[I[OBS_HEADER + ns + j]] * F[OBS_FLOATS + j]
    obs[ns + nref + na] = recovery
    e2 = 0.0
    outside = 0.0
    for i in range(3):
        q = D[I[OBS_HEADER + i]]
        e = q - R[k, i]
        S[i] = e
        e2 += e * e
        qd = D[I[OBS_HEADER + 3 + i]]
        if not (F[2 * i] <= q <= F[2 * i + 1] and -F[6] <= qd <= F[6]):
            outside = 1.0
    S[3] = e2 / 3.0
    f = 0.0
    for j in range(3):
        a = jrf + 3 * j
        f += np.sqrt(D[a] * D[a] + D[a + 1] * D[a + 1] + D[a + 2] * D[a + 2])
    S[4] = f / 3.0
    vmax = 0.0
    for i in range(nv):
        v = abs(D[qv + i])
        if v > vmax or v != v:  # a NaN counts as infinitely fast (the env's instability check)
            vmax = v if v == v else np.inf
    S[5] = vmax
    S[6] = outside
    return obs


#: :func:`patient_drive`'s integer header: MjData offsets (qpos, qvel, qfrc_bias, ten_J, actuator_length,
#: actuator_velocity, ctrl), MjModel offsets (actuator_lengthrange, actuator_acc0, actuator_gainprm,
#: actuator_biasprm), then nq, nv, nJ (ten_J's size), nu, the parameter row's length, finger dofs nj and
#: muscles nm; then dof (nj), qpos addresses (nj), the muscles' actuator ids (nm) and the Jacobian map (nm x nj,
#: :func:`jacobian_map`)
DRIVE_HEADER = 18


@_jit
def patient_drive(M, D, Mo, P, k, I, prm, out):
    """:func:`patient_excitation` with MuJoCo's arrays as two buffer views (``D`` of MjData, ``Mo`` of MjModel,
    :func:`arena`) and the plan packed as ``P`` = (q, q', q'', feed-forward) x steps x joints: eight arguments
    instead of twenty-two; the excitations go into ``out`` and straight into ``ctrl`` at the muscles' actuators.
    Returns the QP's iteration count (< 0: it did not terminate, and ``ctrl`` is left as it was)."""
    h = DRIVE_HEADER
    nq, nv, nJ, nu, npr, nj, nm = I[11], I[12], I[13], I[14], I[15], I[16], I[17]
    qpos = D[I[0] : I[0] + nq]
    qvel = D[I[1] : I[1] + nv]
    qfrc_bias = D[I[2] : I[2] + nv]
    ten_J = D[I[3] : I[3] + nJ]
    act_length = D[I[4] : I[4] + nu]
    act_velocity = D[I[5] : I[5] + nu]
    lengthrange = Mo[I[7] : I[7] + 2 * nu].reshape((nu, 2))
    acc0 = Mo[I[8] : I[8] + nu]
    gainprm = Mo[I[9] : I[9] + npr * nu].reshape((nu, npr))
    biasprm = Mo[I[10] : I[10] + npr * nu].reshape((nu, npr))
    dof = I[h : h + nj]
    qadr = I[h + nj : h + 2 * nj]
    act_ids = I[h + 2 * nj : h + 2 * nj + nm]
    jmap = I[h + 2 * nj + nm : h + 2 * nj + nm + nm * nj].reshape((nm, nj))
    it = patient_excitation(
        M,
        qpos,
        qvel,
        qfrc_bias,
        ten_J,
        act_length,
        act_velocity,
        lengthrange,
        acc0,
        gainprm,
        biasprm,
        P[0],
        P[1],
        P[2],
        P[3],
        k,
        dof,
        qadr,
        act_ids,
        jmap,
        prm,
        out,
    )
    if it >= 0:
        for m in range(nm):
            D[I[6] + act_ids[m]] = out[m]
    return it


@_jit
def _finite(a) -> bool:
    """Whether every entry of ``a`` is a finite number."""
    for i in range(a.shape[0]):
        x = float(a[i])
        if x != x or x == np.inf or x == -np.inf:
            return False
    return True


@_jit
def apply_action(a, D, ctrl_at):
    """Device control's action ``a`` (clipped to [-1, 1]) as excitations (a + 1) / 2 into ``D`` (a view of
    MjData's buffer, :func:`arena`) at the offsets ``ctrl_at`` of the device's actuators in ``ctrl``
    (:meth:`exo_gym.devices.Device.apply`); returns their mean square (the effort term,
    :func:`exo_gym.devices.mean_square`), or -1.0, having written nothing, if ``a`` holds a NaN or an infinity."""
    if not _finite(a):
        return -1.0
    s = 0.0
    n = ctrl_at.shape[0]
    for i in range(n):
        u = 0.5 * min(max(float(a[i]), -1.0), 1.0) + 0.5
        D[ctrl_at[i]] = u
        s += u * u
    return s / n if n else 0.0


#: :func:`record_row`'s integer header: counts (finger joints, device link joints, actuators), MjData offsets
#: (qpos, qvel, ctrl, act, sensordata, site_xmat, actuator_force), na; then the finger's qpos addresses and
#: dofs, the links' qpos addresses, the joint reaction force sensors' addresses and their joint-centre sites,
#: the actuators (muscles, then the device's)
RECORD_HEADER = 11


@_jit
def record_row(D, I, k, Q, QD, QE, F, TEN, U, ACT):
    """Row ``k`` of a rollout's time series (:func:`exo_gym.rollout.rollout`) from ``D``, a view of MjData's
    buffer (:func:`arena`), for a device whose actuators MuJoCo models in full (:class:`exo_gym.sim.DeviceState`):
    finger angles and velocities, link angles, the joint reaction forces in the world frame (each sensor's
    local force rotated by its joint-centre site's frame), actuator tensions (-force) and excitations (ctrl),
    activations."""
    nf, nl, nu = I[0], I[1], I[2]
    o_qpos, o_qvel, o_ctrl, o_act, o_sens, o_xmat, o_force, na = I[3], I[4], I[5], I[6], I[7], I[8], I[9], I[10]
    p = RECORD_HEADER
    for i in range(nf):
        Q[k, i] = D[o_qpos + I[p + i]]
        QD[k, i] = D[o_qvel + I[p + nf + i]]
    p += 2 * nf
    for i in range(nl):
        QE[k, i] = D[o_qpos + I[p + i]]
    p += nl
    for j in range(nf):
        a = o_sens + I[p + j]
        x = o_xmat + 9 * I[p + nf + j]
        for r in range(3):
            s = 0.0
            for c in range(3):
                s += D[x + 3 * r + c] * D[a + c]
            F[k, j, r] = s
    p += 2 * nf
    for i in range(nu):
        TEN[k, i] = -D[o_force + I[p + i]]
        U[k, i] = D[o_ctrl + I[p + i]]
    for i in range(na):
        ACT[k, i] = D[o_act + i]


@_jit
def apply_joint(a, D, ctrl_at, vel_at, L0, umax, spasticity, threshold):
    """Joint control's action ``a`` (clipped to [-1, 1]) into ``ctrl`` (offsets ``ctrl_at`` in ``D``, a view
    of MjData's buffer, every actuator in order): the muscles (the first ``L0.shape[0]``) get
    min(u_max (a + 1) / 2, u_max) plus the stretch reflex spasticity max(v / L0 - threshold, 0) (v their
    lengthening velocities, at ``vel_at``), clipped to [0, 1]; the device's actuators (a + 1) / 2, as
    :meth:`exo_gym.env.ExoEnv.begin_step`'s Python path. Returns the mean square of what went to ``ctrl``
    (the effort term), or -1.0, having written nothing, if ``a`` holds a NaN or an infinity."""
    if not _finite(a):
        return -1.0
    nm = L0.shape[0]
    n = ctrl_at.shape[0]
    s = 0.0
    for i in range(n):
        x = min(max(float(a[i]), -1.0), 1.0)
        if i < nm:
            r = spasticity * max(D[vel_at[i]] / L0[i] - threshold, 0.0) if spasticity != 0.0 else 0.0
            u = min(max(min(umax * 0.5 * (x + 1.0), umax) + r, 0.0), 1.0)
        else:
            u = 0.5 * (x + 1.0)
        D[ctrl_at[i]] = u
        s += u * u
    return s / n if n else 0.0


#: :func:`cmc_rhs` / :func:`cmc_control`'s integer header: MjData offsets (qpos, qvel, qacc, act,
#: actuator_length, actuator_velocity), MjModel offsets (actuator_lengthrange, actuator_acc0, actuator_gainprm,
#: actuator_biasprm), nu, the parameter row's length, joint control (1) or not (0), na, nr, nv; then the
#: controlled actuators (na), whether each is a muscle (na), their activation addresses (na), the finger's
#: qpos addresses and dofs (3 each), the device links' qpos addresses and dofs (L each, L = (nr - 3))
CMC_HEADER = 16


@_jit
def cmc_rhs(D, Mo, I, mom, rhs):
    """The CMC controller's actuator columns of its affine map before M^-1 (:meth:`exo_gym.controllers.cmc_qp.
    CMCController.affine_map`): row r of ``rhs`` = the moment row of controlled actuator r (``mom``, dense, from
    ``mju_sparse2dense``) x its force per unit activation: the tension limit ``gainprm[:, 0]`` of an exotendon, in
    joint control minus each muscle's F0 FL FV (:func:`muscle_tension` at the current state)."""
    npr, joint, na = I[11], I[12], I[13]
    h = CMC_HEADER
    for r in range(na):
        a = I[h + r]
        g = Mo[I[8] + a * npr]
        if joint == 1 and I[h + na + r] == 1:
            lr = Mo[I[6] + 2 * a : I[6] + 2 * a + 2]
            gp = Mo[I[8] + a * npr : I[8] + (a + 1) * npr]
            bp = Mo[I[9] + a * npr : I[9] + (a + 1) * npr]
            g = -muscle_tension(D[I[4] + a], D[I[5] + a], lr, Mo[I[7] + a], gp, bp)[0]
        for c in range(mom.shape[1]):
            rhs[r, c] = mom[a, c] * g
    return 0


@_jit
def cmc_control(D, I, P, cols, R, k, ierr, state, O, action, imp):
    """The rest of the CMC controller's step after ``mj_solveM`` turned ``rhs`` into ``cols`` (= (M^-1 rhs')',
    no joint limit engaged): the desired accelerations at reference row ``k`` of ``R`` = (q, q', q'') x steps x
    joints with the integral term ``ierr`` (in/out), the allocation (:func:`cmc_allocate`, warm-started from the
    active set ``state``), the reflex correction and the clip of the excitations, and the env's action for them
    (``action``, float32: :meth:`exo_gym.env.ExoEnv.action_from_excitations`). ``P`` = (kp, kv, ki, i_max, dt, T,
    then W (nv), D (nx), u_max (na), tau_act, tau_deact (na), r_lo, r_hi (nr), the muscles' optimal
    lengths (nm)); ``imp`` = (u_max, spasticity, reflex threshold, reflex-aware) now. Into ``O``: x (nx), a_lo, a_hi, u (na),
    qacc_pred, target (nv), saturated (1). Returns the QP's iteration count (<= 0: not terminated, nothing
    decided)."""
    h = CMC_HEADER
    joint, na, nr, nv = I[12], I[13], I[14], I[15]
    nx = na + nr
    nl = nr - 3
    act_ids = I[h : h + na]
    is_muscle = I[h + na : h + 2 * na]
    actadr = I[h + 2 * na : h + 3 * na]
    p = h + 3 * na
    qpos_fin, dof_fin = I[p : p + 3], I[p + 3 : p + 6]
    qpos_exo, dof_exo = I[p + 6 : p + 6 + nl], I[p + 6 + nl : p + 6 + 2 * nl]
    kp, kv, ki, i_max, dt, T, aware = P[0], P[1], P[2], P[3], P[4], P[5], imp[3]
    q = 6
    W = P[q : q + nv]
    Dw = P[q + nv : q + nv + nx]
    umax = P[q + nv + nx : q + nv + nx + na]
    tau_act = P[q + nv + nx + na : q + nv + nx + 2 * na]
    tau_deact = P[q + nv + nx + 2 * na : q + nv + nx + 3 * na]
    r_lo = P[q + nv + nx + 3 * na : q + nv + nx + 3 * na + nr]
    r_hi = P[q + nv + nx + 3 * na + nr : q + nv + nx + 3 * na + 2 * nr]
    L0 = P[q + nv + nx + 3 * na + 2 * nr :]
    x, a_lo, a_hi, u = O[0:nx], O[nx : nx + na], O[nx + na : nx + 2 * na], O[nx + 2 * na : nx + 3 * na]
    qacc_pred = O[nx + 3 * na : nx + 3 * na + nv]
    target = O[nx + 3 * na + nv : nx + 3 * na + 2 * nv]
    # desired accelerations (CMC's PD law, the integral term in device control)
    for i in range(nv):
        target[i] = 0.0
    for j in range(3):
        e = R[0, k, j] - D[I[0] + qpos_fin[j]]
        if ki != 0.0:
            ierr[j] = min(max(ierr[j] + e * dt, -i_max), i_max)
        target[dof_fin[j]] = R[2, k, j] + kv * (R[1, k, j] - D[I[1] + dof_fin[j]]) + kp * e + ki * ierr[j]
    for j in range(nl):
        target[dof_exo[j]] = -kv * D[I[1] + dof_exo[j]] - kp * D[I[0] + qpos_exo[j]]
    qacc0 = D[I[2] : I[2] + nv]
    a_now = np.empty(na)
    for r in range(na):
        a_now[r] = D[I[3] + actadr[r]]
    B = np.empty((nv, nx))
    for r in range(nx):
        for c in range(nv):
            B[c, r] = cols[r, c]
    it = cmc_allocate(
        qacc0, B, a_now, target, W, Dw, umax, tau_act, tau_deact, is_muscle, T, r_lo, r_hi, x, a_lo, a_hi, u, qacc_pred, state
    )
    if it <= 0:
        return it
    spas, thr = imp[1], imp[2]
    m = 0
    sat = 0.0
    for r in range(na):
        if joint == 1 and aware != 0.0 and is_muscle[r] == 1:  # the stretch reflex the env will add
            if spas != 0.0:
                u[r] -= spas * max(D[I[5] + act_ids[r]] / L0[m] - thr, 0.0)
            m += 1
        u[r] = min(max(u[r], 0.0), umax[r])
        if x[r] >= a_hi[r] - 1e-9 and a_hi[r] > a_lo[r] + 1e-9:
            sat = 1.0
    O[nx + 3 * na + 2 * nv] = sat
    # the action (device control: 2u - 1; joint control: the muscles' 2u / u_max - 1, all clipped to [-1, 1])
    for r in range(na):
        if joint == 1:
            if is_muscle[r] == 1:
                a = 2.0 * u[r] / imp[0] - 1.0 if imp[0] > 0 else -1.0
            else:
                a = 2.0 * u[r] - 1.0
            action[r] = min(max(a, -1.0), 1.0)
        else:
            action[r] = 2.0 * u[r] - 1.0
    return it


@_jit
def capture_row(D, Di, I, k, pos, quat, pts, adrs, nums):
    """Row ``k`` of a Rerun capture (:class:`exo_gym.viz.rerun_log.Capture`): the bodies' positions and
    quaternions, every tendon path point (float32) and each tendon's start and count in them, from views of
    MjData's buffer (``D`` float64: xpos, xquat, wrap_xpos; ``Di`` int32: ten_wrapadr, ten_wrapnum, :func:`arena`).
    ``I`` = their offsets (5), then the body ids."""
    nb = pos.shape[1]
    npt = pts.shape[1]
    nt = adrs.shape[1]
    for j in range(nb):
        b = I[5 + j]
        for c in range(3):
            pos[k, j, c] = D[I[0] + 3 * b + c]
        for c in range(4):
            quat[k, j, c] = D[I[1] + 4 * b + c]
    for p in range(npt):
        for c in range(3):
            pts[k, p, c] = D[I[2] + 3 * p + c]
    for t in range(nt):
        adrs[k, t] = Di[I[3] + t]
        nums[k, t] = Di[I[4] + t]
