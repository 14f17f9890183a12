"""Patient models: who drives the finger muscles in device-control environments.

``VoluntaryPatient`` tries to follow the same reference as the device: a joint-space PD with
feed-forward of the reference acceleration and of its own passive and gravity torques,

    tau* = M q''_ref + b q'_ref - tau_passive(q_ref) + g(q) + Kp (q_ref - q) + Kd (q'_ref - q'),

distributed over the hand's muscles by a static optimisation at the current state

    min_u ||R diag(F_gain) u + R F_passive - tau*||^2 + lam ||u||^2,   0 <= u <= u_max = recovery,

(R: muscle moment arms from MuJoCo, F_gain: F0 FL FV at the current fibre length and velocity), plus the
involuntary stretch reflex of :class:`~exo_gym.impairment.Impairment`. With recovery 0 it produces no
voluntary drive; with recovery 1 it tracks on its own. The patient knows its own body, not the device.

Gains [OWN]: Kp = 1.5 N m/rad, Kd = 0.03 N m s/rad at every joint, ~100-270x the passive stiffness at rest.
Measured on the default MoBL hand (``exo-gym hand-check``; ``exo-gym evaluate --controller none --recovery 1``):
alone (``device="none"``) the patient tracks the sinusoid with RMSE 1.15 / 0.84 / 1.91 deg at MCP / PIP / DIP
and overshoots the step by 6.6 / 4.2 / 4.1 % (with the 0.5 s movement plan below); with the serial device
worn but not commanded 3.2 / 2.0 / 2.6 deg at recovery 0.85, its springs adding stiffness the patient does not
compensate. On the parametric hand (four extrinsic muscles, no interossei/lumbricals) the finger cannot flex
the MCP without flexing the PIP: 10.0 / 18.6 / 4.2 deg alone.
"""

from __future__ import annotations

import mujoco
import numpy as np

from exo_gym import kernels
from exo_gym.impairment import Impairment
from exo_gym.kernels import box_qp, jit, muscle_tension, normal_equations
from exo_gym.sim import Sim, fast_index
from exo_gym.static_opt import WarmBoxLsq, box_qp_daqp
from exo_gym.tasks import Reference

#: Duration of a voluntary point-to-point finger movement [s] [OWN]: the patient plans
#: it as a minimum-jerk movement (Flash & Hogan 1985, J Neurosci 5:1688), so it never tries to follow a jump.
#: Measured on the MoBL hand alone (StepHold, recovery 1): MCP overshoot 17 % with 0.4 s, 10 % with 0.5 s, 3 % with 0.6 s.
MOVE_S = 0.5
#: A jump: a sample whose change departs from what its velocities explain (trapezoid rule) by more than this
#: [rad] and by more than half the change itself (a smooth reference, however fast, departs by O(dt^3)).
JUMP_RAD = 1e-3


def _quintic(p0, v0, a0, p1, v1, a1, T, t):
    """Fifth-order polynomial from (p0, v0, a0) at 0 to (p1, v1, a1) at T, evaluated at t (arrays (..., J))."""
    d = p1 - p0 - v0 * T - 0.5 * a0 * T**2
    dv = v1 - v0 - a0 * T
    da = a1 - a0
    c3 = (10 * d - 4 * dv * T + 0.5 * da * T**2) / T**3
    c4 = (-15 * d + 7 * dv * T - da * T**2) / T**4
    c5 = (6 * d - 3 * dv * T + 0.5 * da * T**2) / T**5
    q = p0 + v0 * t + 0.5 * a0 * t**2 + c3 * t**3 + c4 * t**4 + c5 * t**5
    qd = v0 + a0 * t + 3 * c3 * t**2 + 4 * c4 * t**3 + 5 * c5 * t**4
    qdd = a0 + 6 * c3 * t + 12 * c4 * t**2 + 20 * c5 * t**3
    return q, qd, qdd


def find_jumps(q: np.ndarray, qd: np.ndarray, dt: float) -> np.ndarray:
    """Indices k where the reference jumps between samples k and k + 1 (``JUMP_RAD``)."""
    dq = q[1:] - q[:-1]
    miss = np.abs(dq - 0.5 * (qd[1:] + qd[:-1]) * dt)
    return np.flatnonzero(np.any((miss > JUMP_RAD) & (miss > 0.5 * np.abs(dq)), axis=1))


def movement_plan(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, dt: float, move_s: float = MOVE_S):
    """The patient's intended motion for a reference sampled every ``dt`` (arrays (T, J)): the reference itself,
    except that each jump (a step target) becomes a minimum-jerk movement from the intended state before the
    jump to the reference ``move_s`` later, or at the next jump if that comes first (position, velocity and
    acceleration continuous)."""
    q, qd, qdd = q.copy(), qd.copy(), qdd.copy()
    n = len(q)
    k_move = max(int(round(move_s / dt)), 1)
    jumps = find_jumps(q, qd, dt)
    ends = list(jumps[1:]) + [n - 1]
    for k, nxt in zip(jumps, ends):
        e = min(k + k_move, int(nxt), n - 1)
        if e <= k:
            continue
        T = (e - k) * dt
        t = (np.arange(k, e + 1) - k)[:, None] * dt
        q[k : e + 1], qd[k : e + 1], qdd[k : e + 1] = _quintic(q[k], qd[k], qdd[k], q[e], qd[e], qdd[e], T, t)
    return q, qd, qdd


class VoluntaryPatient:
    """Residual voluntary control capped at u_max, plus the stretch reflex. It follows its intended motion
    (:func:`movement_plan`: the reference, with every jump made a minimum-jerk movement).

    Speed: what depends only on the plan (b q'_ref - tau_passive(q_ref), per step) is computed once per
    episode at ``reset``. The rest is one call of the compiled kernel :func:`exo_gym.patient.patient_excitation`
    (torque demand, MuJoCo's muscle curves, an exact active-set QP) after ``mj_fullM``: ~10x cheaper than
    the numpy path, which runs where Numba is missing (muscle gains and passive forces from MuJoCo's actuation
    stage run at activation 0 and 1, :meth:`Sim.muscle_gain_bias`; DAQP cold-started, :func:`box_qp_daqp`).
    Both equal the direct formulation (``excitation_reference``) to 1e-9 (``tests/test_speed.py``,
    ``tests/test_kernels.py``).
    """

    plans = True

    def __init__(self, sim: Sim, impairment: Impairment, kp: float = 1.5, kd: float = 0.03, lam: float = 1e-4):
        self.sim = sim
        self.imp = impairment
        self.kp = kp
        self.kd = kd
        self.lam = lam
        m = sim.model
        i = sim.idx
        self._M = np.zeros((m.nv, m.nv))
        self._J = np.zeros((m.ntendon, m.nv))
        self._lsq = WarmBoxLsq()
        self._muscles = sim.layout.muscle_slice
        self._nm = sim.layout.n_muscles
        self._zeros = np.zeros(self._nm)
        self._dof = fast_index(i.dof_fin)
        self._qpos = fast_index(i.qpos_fin)
        self._Mix = (self._dof, self._dof) if isinstance(self._dof, slice) else np.ix_(i.dof_fin, i.dof_fin)
        ten = fast_index(i.ten_muscle)
        self._Jix = (
            (ten, self._dof) if isinstance(ten, slice) and isinstance(self._dof, slice) else np.ix_(i.ten_muscle, i.dof_fin)
        )
        self._hi = np.zeros(self._nm)
        self._eye = np.eye(self._nm)
        self._ff: np.ndarray | None = None
        #: whether ``excitation`` runs the compiled kernel (:mod:`exo_gym.kernels`; Numba installed and
        #: EXO_GYM_NO_NUMBA unset) or the numpy path; both give the same excitations to 1e-9
        self.compiled = kernels.enabled()
        as_i = lambda ids: np.ascontiguousarray(ids, dtype=np.int64)  # noqa: E731
        d = sim.data
        # MuJoCo's arrays as views, fetched once (the Sim keeps its model and data for life): each attribute
        # access builds a new numpy view, which would cost more than the kernel's arithmetic
        self._views = (
            d.qpos,
            d.qvel,
            d.qfrc_bias,
            d.ten_J,
            d.actuator_length,
            d.actuator_velocity,
            m.actuator_lengthrange,
            m.actuator_acc0,
            m.actuator_gainprm,
            m.actuator_biasprm,
        )
        self._k_idx = (
            as_i(i.dof_fin),
            as_i(i.qpos_fin),
            as_i(i.act_muscle),
            kernels.jacobian_map(m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind, i.ten_muscle, i.dof_fin),
        )
        self._prm = np.array([kp, kd, lam, 0.0], dtype=np.float64)  # (kp, kd, lam, u_max at the call)
        self._out = np.zeros(self._nm)
        self._plan = None
        self._packed_plan: np.ndarray | None = None
        # drive gives excitation's values only where excitation is this class's own (not a subclass's or patched)
        self._own_excitation = type(self).excitation is VoluntaryPatient.excitation
        self._own_drive = type(self).drive is VoluntaryPatient.drive and type(self).drive_args is VoluntaryPatient.drive_args
        # :meth:`drive`'s inputs: MjData's and MjModel's buffers as one view each, every offset and index in one array
        self._D, od = kernels.arena(d, ("qpos", "qvel", "qfrc_bias", "ten_J", "actuator_length", "actuator_velocity", "ctrl"))
        self._Mo, om = kernels.arena(m, ("actuator_lengthrange", "actuator_acc0", "actuator_gainprm", "actuator_biasprm"))
        dof_i, qadr_i, act_i, jmap = self._k_idx
        head = (
            [od[n] for n in ("qpos", "qvel", "qfrc_bias", "ten_J", "actuator_length", "actuator_velocity", "ctrl")]
            + [om[n] for n in ("actuator_lengthrange", "actuator_acc0", "actuator_gainprm", "actuator_biasprm")]
            + [m.nq, m.nv, d.ten_J.size, m.nu, m.actuator_gainprm.shape[1], len(dof_i), self._nm]
        )
        assert len(head) == DRIVE_HEADER
        self._drive_idx = np.concatenate([np.array(head, dtype=np.int64), dof_i, qadr_i, act_i, jmap.ravel()])

    def reset(self, plan: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> None:
        """Start an episode: the plan's per-step feed-forward b q'_ref - tau_passive(q_ref), with the current
        hypertonia, if ``plan`` (q, q', q'' per step) is given; and nothing carried over from the last episode
        (the cross-check's warm start is cleared: same seed, same trajectory)."""
        self._lsq.reset()
        self._ff = None if plan is None else self._feedforward(np.asarray(plan[0], dtype=float), np.asarray(plan[1], dtype=float))
        # the kernel reads the plan's rows itself (C-contiguous float64, as it was compiled for)
        self._plan = None if plan is None else tuple(np.ascontiguousarray(x, dtype=np.float64) for x in plan[:3])
        self._packed_plan = None if plan is None else np.ascontiguousarray(np.stack(self._plan + (self._ff,)), dtype=np.float64)

    def drive(self, k: int) -> bool:
        """Write the excitations of control step ``k`` of the plan straight into ``ctrl`` (the muscles'
        actuators) in one compiled call, :func:`exo_gym.patient.patient_drive`: the same values as
        :meth:`excitation` gives. Returns False, having written nothing, where that call does not apply (Numba
        off, no plan or ``k`` outside it, u_max = 0, spasticity, whose reflex is added in Python, an
        ``excitation`` overridden by a subclass or patched on the instance): then use :meth:`excitation`."""
        args = self.drive_args(k)
        if args is None:
            return False
        mujoco.mj_fullM(self.sim.model, self.sim.data, self._M)
        M, D, Mo, P, idx, prm, out = args
        return patient_drive(M, D, Mo, P, k, idx, prm, out) >= 0

    def drive_args(self, k: int) -> tuple | None:
        """:func:`exo_gym.patient.patient_drive`'s arguments but ``k`` (the mass matrix ``M`` is filled by the
        caller, MuJoCo's ``mj_fullM``), with this step's u_max set; None where :meth:`drive` does not apply."""
        P = self._packed_plan
        imp = self.imp
        umax = imp.u_max
        if (
            not self.compiled
            or P is None
            or imp.spasticity
            or not umax > 0.0
            or not 0 <= k < P.shape[1]
            or not self._own_excitation
            or "excitation" in self.__dict__
        ):
            return None
        self._prm[3] = umax
        return self._M, self._D, self._Mo, P, self._drive_idx, self._prm, self._out

    def _feedforward(self, q_ref: np.ndarray, qd_ref: np.ndarray) -> np.ndarray:
        """b q'_ref - tau_passive(q_ref) [N m]: the part of tau* that depends only on the reference (one step,
        or every step of a plan at once)."""
        return self.sim.model.dof_damping[self._dof] * qd_ref - self.sim.passive_joint_torque(q_ref)

    def excitation(self, ref: Reference, k: int | None = None) -> np.ndarray:
        """Muscle excitations (``sim.layout.muscles``) in [0, 1] for the current state and reference (``k``:
        the control step, whose feed-forward ``reset(plan)`` precomputed; without it, computed here)."""
        umax = self.imp.u_max
        if umax > 0.0:
            if not (k is not None and self._ff is not None and 0 <= k < self._ff.shape[0]):
                k = None  # not a step of the plan reset() made: the reference's own feed-forward
            u = self._voluntary_compiled(ref, k, umax) if self.compiled else None
            if u is None:  # Numba off, or (not seen) the kernel's active set did not terminate
                u = self._voluntary_numpy(ref, k, umax)
        else:
            u = np.zeros(self._nm)
        if self.imp.spasticity:
            u = np.clip(u + self.imp.reflex(self.sim.muscle_velocities(), self.sim.optimal_lengths), 0.0, 1.0)
        return u

    def _voluntary_compiled(self, ref: Reference, k: int | None, umax: float) -> np.ndarray | None:
        """The voluntary excitations by :func:`exo_gym.patient.patient_excitation` (None if its QP did not
        terminate). With ``k`` it reads row k of the plan and its feed-forward, not ``ref``."""
        mujoco.mj_fullM(self.sim.model, self.sim.data, self._M)
        if k is not None:
            (pq, pqd, pqdd), ff, row = self._plan, self._ff, int(k)
        else:
            pq, pqd, pqdd = (np.ascontiguousarray(x, dtype=np.float64).reshape(1, -1) for x in (ref.q, ref.qd, ref.qdd))
            ff, row = np.ascontiguousarray(self._feedforward(ref.q, ref.qd), dtype=np.float64).reshape(1, -1), 0
        self._prm[3] = umax
        if patient_excitation(self._M, *self._views, pq, pqd, pqdd, ff, row, *self._k_idx, self._prm, self._out) < 0:
            return None  # pragma: no cover - not seen
        return self._out.copy()

    def _voluntary_numpy(self, ref: Reference, k: int | None, umax: float) -> np.ndarray:
        """The same excitations in numpy: MuJoCo's actuation stage for the muscle gains (:meth:`Sim.muscle_gain_bias`)
        and DAQP cold-started (:func:`box_qp_daqp`)."""
        m, d = self.sim.model, self.sim.data
        dof = self._dof
        q, qd = d.qpos[self._qpos], d.qvel[dof]
        mujoco.mj_fullM(m, d, self._M)
        ff = self._ff[k] if k is not None else self._feedforward(ref.q, ref.qd)
        tau = self._M[self._Mix] @ ref.qdd + ff + d.qfrc_bias[dof] + self.kp * (ref.q - q) + self.kd * (ref.qd - qd)
        mujoco.mju_sparse2dense(self._J, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
        Jt = self._J[self._Jix].T  # (joints, muscles): minus the moment arms (flexion positive)
        gain, bias = self.sim.muscle_gain_bias()
        A = Jt * -gain  # R diag(gain), R = -Jt
        rhs = tau + Jt @ bias  # tau - R bias
        H = A.T @ A
        H += (self.lam * (float(np.vdot(A, A)) / A.size + 1e-12)) * self._eye
        self._hi.fill(umax)
        return box_qp_daqp(H, A.T @ -rhs, self._zeros, self._hi)  # in [0, umax], umax <= 1

    def excitation_reference(self, ref: Reference) -> np.ndarray:
        """The same excitations by the direct formulation (MuJoCo's muscle functions one muscle at a time, the
        feed-forward at every call, a warm-started QP): the cross-check of :meth:`excitation`."""
        sim, m, d = self.sim, self.sim.model, self.sim.data
        u = np.zeros(self._nm)
        umax = self.imp.u_max
        if umax > 0.0:
            q, qd = sim.joint_angles(), sim.joint_velocities()
            dof = sim.idx.dof_fin
            mujoco.mj_fullM(m, d, self._M)
            inertia = self._M[np.ix_(dof, dof)]
            tau = (
                inertia @ ref.qdd
                + m.dof_damping[dof] * ref.qd
                - sim.passive_joint_torque(ref.q)
                + d.qfrc_bias[dof]
                + self.kp * (ref.q - q)
                + self.kd * (ref.qd - qd)
            )
            R = sim.moment_arms()[self._muscles].T
            gain, bias = sim.muscle_force_map()
            A = R * gain
            rhs = tau - R @ bias
            scale = float(np.mean(A * A)) + 1e-12
            u = self._lsq(A, rhs, self._zeros, np.full(self._nm, umax), lam=self.lam * scale)
        u = u + self.imp.reflex(sim.muscle_velocities(), sim.optimal_lengths)
        return np.clip(u, 0.0, 1.0)


class PassivePatient:
    """No voluntary drive at all (only the stretch reflex, if any)."""

    def __init__(self, sim: Sim, impairment: Impairment):
        self.sim = sim
        self.imp = impairment

    def reset(self, plan=None) -> None:
        """Nothing carries over between episodes."""
        del plan

    def excitation(self, ref: Reference, k: int | None = None) -> np.ndarray:
        del ref, k
        return np.clip(self.imp.reflex(self.sim.muscle_velocities(), self.sim.optimal_lengths), 0.0, 1.0)


PATIENTS = {"voluntary": VoluntaryPatient, "passive": PassivePatient}


# ----------------------------------------------------------------------------------------------------
# The patient's compiled kernels: its torque demand, muscle gains and bounded least squares in one call, reading
# MuJoCo's buffers at the offsets the patient packs (``drive_args``)


@jit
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
    normal_equations(A, np.ones(nj), -rhs, 1.0, H, f)
    lo = np.zeros(nm)
    hi = np.full(nm, umax)
    for r in range(nm):
        H[r, r] += ridge
    return box_qp(H, f, lo, hi, out)


#: :func:`patient_drive`'s integer header: MjData offsets (qpos, qvel, qfrc_bias, ten_J, actuator_length,
#: actuator_velocity, ctrl), MjModel offsets (actuator_lengthrange, actuator_acc0, actuator_gainprm,
#: actuator_biasprm), then nq, nv, nJ (ten_J's size), nu, the parameter row's length, finger dofs nj and
#: muscles nm; then dof (nj), qpos addresses (nj), the muscles' actuator ids (nm) and the Jacobian map (nm x nj,
#: :func:`jacobian_map`)
DRIVE_HEADER = 18


@jit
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
