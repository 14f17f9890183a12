"""CMC-style controller: desired accelerations + a static-optimisation QP over activations (seed 000 eq. 3).

At every control step, at the current state:

1. desired accelerations (OpenSim CMC's PD law, literature.md)
       q''*_fin = q''_ref + kv (q'_ref - q') + kp (q_ref - q)      (MCP, PIP, DIP)
       q''*_exo =           kv (0 - q'_exo) + kp (0 - q_exo)         (exo links, nominally aligned)
   with kp = wn^2, kv = 2 wn: critical damping of a natural frequency wn = 50 rad/s (8 Hz; wn dt = 0.5
   at the 100 Hz control rate, settling time 4 / wn = 0.08 s). Measured on SinusoidJoint-v0 at recovery 1:
   wn = 30 / 50 / 70 rad/s gives finger RMSE 1.0-2.7 / 0.3-1.0 / 0.2-0.5 deg; 50 is the lowest that tracks
   every joint within 1 deg, while keeping the step task's overshoot lower than 70 does.
   In device control the law has an integral term too, + ki int (q_ref - q) dt with ki = 5000 s^-3 (the
   integral clamped to +/-0.02 rad s, i.e. at most 100 rad/s^2; ki < kp kv keeps the error dynamics
   stable): the QP there trades the finger's accelerations against the exo links' and the reserves', and
   without integral action it settled StepHold-v0 at recovery 0 with MCP 2.1 deg short of its target
   (serial device on MoBL). Measured (ki 0 -> 2000 -> 5000): that offset 2.07 -> 1.42 -> 0.46 deg;
   Sinusoid-v0 MCP RMSE 10.1 / 5.3 / 2.0 -> 9.3 / 4.6 / 1.8 deg at recovery 0 / 0.15 / 0.85, JRF within
   +/-12 %; the price is StepHold-v0 at recovery 0.85, MCP JRF RMS 34.5 -> 43.7 N. In joint control the
   map is exact and the law stays CMC's PD (ki = 0: there it cost PIP 1.6 -> 2.3 deg at recovery 0.85);

2. the exact affine map from the decision variables to the accelerations at this state,
       q''(a, r) = q''_0 + B_a (a - a_now) + M^-1 r,     B_a[:, i] = M^-1 (moment_i * gain_i),
   from MuJoCo: q''_0 from ``mj_forward`` (passive torques, springs, coupling, gravity, joint-limit forces,
   the actuators at their current activation), moment arms from ``actuator_moment`` and the force gain
   dF/da = F0 FL(l) FV(v) of each muscle (``mju_muscleGain``; the exotendons' gain is their tension limit),
   M^-1 through ``mj_solveM``, or (M + J' D J)^-1 over the joint limits that are engaged (MuJoCo's soft
   constraints respond linearly in their quadratic regime), so the map equals finite differences of
   ``mj_forward`` (``tests/test_cmc.py``). The decision variables are the activations a of the controlled actuators
   and ideal reserve torques r at all six joints;

3. the QP (seed 000 eq. 3 plus reserves)
       min  sum_i a_i^2 + w_res sum_j r_j^2 + w_fin ||q''*_fin - q''_fin||^2 + w_exo ||q''*_exo - q''_exo||^2
       s.t. a_lo <= a <= a_hi,   |r_j| <= r_max,
   with a_hi <= u_max (recovery level on the four finger muscles, 1 on the exotendons) and the bounds
   narrowed to what the activation dynamics can reach within the look-ahead T (OpenSim CMC: T = 0.01 s).
   Weights: w_fin = 1e-2 (rad/s^2)^-2 (an error of 10 rad/s^2 costs as much as one full activation),
   w_exo = 1e-3 (w_exo < w_fin, as in seed 000; the exo links are light, so their accelerations are large
   and even this weight is a soft preference), w_res = 1e6 (N m)^-2: 1 mN m of reserve costs as much as
   a full activation, ~2e5x more than the same torque from an exotendon, so reserves are used only where
   the actuators cannot deliver. Measured (joint mode): with w_exo = 1e-5 the QP co-contracts TFD against
   TE to lever the compliant exo links (exo links at 6-11 deg, JRF ~50 N RMS); 1e-3 removes that (1.5 deg,
   ~20 N) at the price of a few mN m of reserve at PIP/DIP where the four extrinsic muscles cannot shape
   the torque. r_max = 2 N m at the finger joints, 1 N m at the exo pivots. Solved by DAQP
   (``exo_gym.static_opt``), warm-started from the previous step's active set;

4. excitations that drive each activation from a_now to its optimum a* in T through the first-order
   activation dynamics (MuJoCo's muscle model: time constant 10 ms (0.5 + 1.5 a) rising, 40 ms / (0.5 +
   1.5 a) falling; exotendons 20 ms):  u = (a* - a_now e^{-T/tau}) / (1 - e^{-T/tau}). T defaults to
   the env's control period (the excitation is held that long; OpenSim CMC's T = 0.01 s equals our
   default 10 ms period), and in joint control the stretch reflex the env will add (spasticity) is
   subtracted from the muscles' voluntary excitation.

The reference used is the one at the current control step k (the state the controller sees); the env
scores the state one period later against the reference at k + 1. Targeting k + 1 instead was measured
to help joint control slightly (0.33/0.95/0.72 -> 0.27/0.82/0.63 deg RMSE at recovery 1) and to hurt
device control (0.72/0.39/0.26 -> 0.83/0.49/0.55 deg at recovery 0.85), so we keep CMC's "now".

Modes: device control (``control="device"``): the QP runs over the three exotendons while the patient
model drives the muscles (their current activation is part of q''_0); joint control: over all seven
actuators. The reserve torques go to the environment through ``env.set_reserves`` and are reported by
``exo-gym evaluate`` (``reserve_rms_nm``, ``reserve_peak_nm``, ``exo_reserve_rms_nm``).
"""

from __future__ import annotations

from time import perf_counter

import mujoco
import numpy as np

from exo_gym import kernels
from exo_gym.controllers.base import require_tendon_actuation
from exo_gym.errors import ParameterError, check_range
from exo_gym.kernels import box_qp_from, jit, muscle_tension, normal_equations
from exo_gym.static_opt import solve_box_qp

_QUADRATIC = int(mujoco.mjtConstraintState.mjCNSTRSTATE_QUADRATIC)
_NONE = np.zeros(0, dtype=np.int64)
#: Integral gain of the finger error in device control [1/s^3] (see the module docstring, step 1).
DEVICE_KI = 5000.0


class CMCController:
    """Seed 000's CMC with ideal reserve torques, on the plant itself: an analysis (oracle) controller."""

    name = "cmc_oracle"
    tier = "analysis"

    def __init__(
        self,
        wn: float = 50.0,
        w_fin: float = 1e-2,
        w_exo: float = 1e-3,
        w_res: float = 1e6,
        r_max_fin: float = 2.0,
        r_max_exo: float = 1.0,
        lookahead_s: float | None = None,
        ki: float | None = None,
        i_max: float = 0.02,
    ):
        self.kp, self.kv = critical_gains(wn)
        if ki is not None:  # ki < kp kv: the error dynamics s^3 + kv s^2 + kp s + ki stay stable (Routh)
            if check_range("ki", ki, 0.0, self.kp * self.kv) >= self.kp * self.kv:
                raise ParameterError(f"ki={ki!r} must be below kp kv = {self.kp * self.kv:g} (stability of the error dynamics)")
        self.ki = ki
        self.i_max = check_range("i_max", i_max, 0.0, 1.0)
        self.w_fin, self.w_exo, self.w_res = w_fin, w_exo, w_res
        self.r_max = (r_max_fin, r_max_exo)
        self._lookahead = lookahead_s
        self.solve_times_s: list[float] = []
        self.saturated_steps = 0
        self.reflex_aware = True
        self.last: dict = {}

    # ------------------------------------------------------------------ set-up per episode
    def reset(self, env) -> None:
        require_tendon_actuation(self.name, env)
        self.env = env
        # the excitation is held for one control period, so that is the look-ahead unless told otherwise
        self.T = float(self._lookahead) if self._lookahead is not None else float(env.control_dt)
        sim = env.sim
        m = sim.model
        self.m, self.d = m, sim.data
        i = sim.idx
        self.dof_fin, self.dof_exo = i.dof_fin, i.dof_exo
        self.qpos_fin, self.qpos_exo = i.qpos_fin, i.qpos_exo
        self.device = env.control == "device"
        self._ki = (DEVICE_KI if self.device else 0.0) if self.ki is None else float(self.ki)
        self.act_ids = i.act_exo if self.device else np.concatenate([i.act_muscle, i.act_exo])
        self.is_muscle = np.isin(self.act_ids, i.act_muscle)
        self.actadr = m.actuator_actadr[self.act_ids]
        na = len(self.act_ids)
        self.na = na
        self.res_dofs = np.concatenate([self.dof_fin, self.dof_exo])
        nr = len(self.res_dofs)
        self.nr = nr
        nv = m.nv
        # tracking weights per dof, in dof order
        self.W = np.zeros(nv)
        self.W[self.dof_fin] = self.w_fin
        self.W[self.dof_exo] = self.w_exo
        self.D = np.concatenate([np.ones(na), np.full(nr, self.w_res)])
        nf = len(self.dof_fin)
        self.r_lo = np.concatenate([np.full(nf, -self.r_max[0]), np.full(nr - nf, -self.r_max[1])])
        self.r_hi = -self.r_lo
        self._mom = np.zeros((m.nu, nv))
        self._rhs = np.zeros((na + nr, nv))
        self._rhs[na + np.arange(nr), self.res_dofs] = 1.0
        self._cols = np.zeros((na + nr, nv))
        self._M = np.zeros((nv, nv))
        if mujoco.mj_isSparse(m):  # pragma: no cover - this model is small: MuJoCo uses dense Jacobians
            raise RuntimeError("CMCController expects a dense constraint Jacobian")
        self._sense = None
        self.umax = np.array([env.u_max if mus else 1.0 for mus in self.is_muscle])
        tc = m.actuator_dynprm[self.act_ids, :2]
        self.tau_act = np.where(self.is_muscle, tc[:, 0], m.actuator_dynprm[self.act_ids, 0])
        self.tau_deact = np.where(self.is_muscle, tc[:, 1], m.actuator_dynprm[self.act_ids, 0])
        self._ierr = np.zeros(len(self.dof_fin))
        self.solve_times_s = []
        self.saturated_steps = 0  # steps where an actuator sat at the most it could reach
        #: the compiled allocation (:func:`exo_gym.controllers.cmc_qp.cmc_allocate`) or, where Numba is missing or
        #: EXO_GYM_NO_NUMBA is set, numpy and DAQP: the same solution to 1e-9 (``tests/test_kernels.py``)
        self.compiled = kernels.enabled()
        self._k_arrays = (
            np.ascontiguousarray(self.tau_act, dtype=np.float64),
            np.ascontiguousarray(self.tau_deact, dtype=np.float64),
            self.is_muscle.astype(np.int64),
        )
        nx = na + nr
        self._k_out = (np.zeros(nx), np.zeros(na), np.zeros(na), np.zeros(na), np.zeros(nv))
        self._k_state = np.zeros(nx, dtype=np.int64)  # the QP's active set, carried from step to step
        # the compiled step reads every actuator's activation state; one without (a plain motor) takes numpy
        self._fast = self._fast_inputs(env) if self.compiled and np.all(self.actadr >= 0) else None

    def _fast_inputs(self, env) -> tuple:
        """The inputs of the compiled step (:func:`exo_gym.controllers.cmc_qp.cmc_rhs`, :func:`exo_gym.controllers.cmc_qp.cmc_control`):
        views of MjData's and MjModel's buffers, every index in one integer array, every constant in one float
        array, the output row. The gains, weights, bounds and look-ahead are read here, at ``reset``: change
        them between episodes (the numpy path reads them at every step)."""
        m, d, sim = self.m, self.d, env.sim
        D, od = kernels.arena(d, ("qpos", "qvel", "qacc", "act", "actuator_length", "actuator_velocity"))
        Mo, om = kernels.arena(m, ("actuator_lengthrange", "actuator_acc0", "actuator_gainprm", "actuator_biasprm"))
        head = (
            [od[n] for n in ("qpos", "qvel", "qacc", "act", "actuator_length", "actuator_velocity")]
            + [om[n] for n in ("actuator_lengthrange", "actuator_acc0", "actuator_gainprm", "actuator_biasprm")]
            + [m.nu, m.actuator_gainprm.shape[1], 0 if self.device else 1, self.na, self.nr, m.nv]
        )
        assert len(head) == CMC_HEADER and len(self.dof_fin) == 3 and len(self.dof_exo) == len(self.qpos_exo) == self.nr - 3
        I = np.concatenate(
            [
                head,
                self.act_ids,
                self.is_muscle.astype(int),
                self.actadr,
                self.qpos_fin,
                self.dof_fin,
                self.qpos_exo,
                self.dof_exo,
            ]
        ).astype(np.int64)
        P = np.concatenate(
            [
                [self.kp, self.kv, self._ki, self.i_max, float(env.control_dt), self.T],
                self.W,
                self.D,
                self.umax,
                self.tau_act,
                self.tau_deact,
                self.r_lo,
                self.r_hi,
                sim.optimal_lengths,
            ]
        ).astype(np.float64)
        na, nx, nv = self.na, self.na + self.nr, m.nv
        self._O = np.zeros(nx + 3 * na + 2 * nv + 1)  # cmc_control's output row, and its parts by name:
        self._O_parts = {
            "x": slice(0, nx),
            "a_lo": slice(nx, nx + na),
            "a_hi": slice(nx + na, nx + 2 * na),
            "excitation": slice(nx + 2 * na, nx + 3 * na),
            "qacc_pred": slice(nx + 3 * na, nx + 3 * na + nv),
            "qacc_target": slice(nx + 3 * na + nv, nx + 3 * na + 2 * nv),
        }
        self._action = np.zeros(self.na, dtype=np.float32)
        self._imp = np.zeros(4)
        self._ierr = np.zeros(3)
        self._ierr_saved = np.zeros(3)
        self._ref_src = None
        return D, Mo, I, P, (d.actuator_moment, d.moment_rownnz, d.moment_rowadr, d.moment_colind)

    def _act_compiled(self, env) -> np.ndarray | None:
        """One control step in two compiled calls around MuJoCo's ``mj_forward``, ``mju_sparse2dense`` and
        ``mj_solveM``: the same affine map, desired accelerations, allocation, reflex correction, clip and action
        as the numpy path (``tests/test_kernels.py``). None where it does not apply (a joint limit engaged: the
        map then needs (M + J' D J)^-1; or the QP did not terminate), with nothing changed."""
        m, d = self.m, self.d
        mujoco.mj_forward(m, d)
        if _engaged_limits(d).size:
            return None
        D, Mo, I, P, mom_views = self._fast
        mujoco.mju_sparse2dense(self._mom, *mom_views)
        cmc_rhs(D, Mo, I, self._mom, self._rhs)
        mujoco.mj_solveM(m, d, self._cols, self._rhs)
        if env.ref_q is not self._ref_src:  # the env drew a new reference at its reset
            self._ref_src = env.ref_q
            self._R = np.ascontiguousarray(np.stack([env.ref_q, env.ref_qd, env.ref_qdd]), dtype=np.float64)
        imp, ierr = self._imp, self._ierr
        imp[0], imp[1], imp[2], imp[3] = (
            env.u_max,
            env.impairment.spasticity,
            env.impairment.reflex_threshold,
            float(self.reflex_aware),
        )
        self._ierr_saved[:] = ierr
        O = self._O
        t0 = perf_counter()
        it = cmc_control(D, I, P, self._cols, self._R, env.control_step, ierr, self._k_state, O, self._action, imp)
        self.solve_times_s.append(perf_counter() - t0)  # desired accelerations, bounds, QP set-up and solve, the clip
        if it <= 0:  # pragma: no cover - not seen: the numpy path and DAQP decide, from the same integral term
            ierr[:] = self._ierr_saved
            self._k_state[:] = 0
            self.solve_times_s.pop()  # the numpy path times its own solve
            return None
        parts = {k: O[s].copy() for k, s in self._O_parts.items()}
        x = parts.pop("x")
        self.last = {"activation": x[: self.na], "reserve": x[self.na :], **parts, "saturated": bool(O[-1])}
        self.saturated_steps += int(self.last["saturated"])
        env.set_reserves(self.last["reserve"])
        return self._action.copy()

    # ------------------------------------------------------------------ one control step
    def affine_map(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(qacc0, B, a_now): q''(x) = qacc0 + B (x - [a_now, 0]) for x = [activations, reserves]."""
        m, d = self.m, self.d
        mujoco.mj_forward(m, d)
        mujoco.mju_sparse2dense(self._mom, d.actuator_moment, d.moment_rownnz, d.moment_rowadr, d.moment_colind)
        # actuator force per unit activation (MuJoCo sign: negative = pull)
        gain = m.actuator_gainprm[self.act_ids, 0].copy()
        if not self.device:
            gain[self.is_muscle] = -self.env.sim.muscle_gains()
        self._rhs[: self.na] = self._mom[self.act_ids] * gain[:, None]
        # joint limits in contact respond to the actuators too: MuJoCo's soft constraint force in its
        # quadratic regime is -D (J q'' - a_ref), so q'' = (M + J_a' D_a J_a)^-1 (...) on the active set
        active = _engaged_limits(d)
        if active.size == 0:
            mujoco.mj_solveM(m, d, self._cols, self._rhs)
            B = self._cols.T.copy()
        else:
            mujoco.mj_fullM(m, d, self._M)
            J = d.efc_J[: d.nefc * m.nv].reshape(d.nefc, m.nv)[active]
            A = self._M + J.T @ (d.efc_D[active][:, None] * J)
            B = np.linalg.solve(A, self._rhs.T)
        return d.qacc.copy(), B, d.act[self.actadr].copy()

    def desired_accelerations(self) -> np.ndarray:
        d = self.d
        ref = self.env.current_reference()
        target = np.zeros(self.m.nv)
        err = ref.q - d.qpos[self.qpos_fin]
        if self._ki:  # (np.minimum/np.maximum: np.clip's Python wrapper costs more than the arithmetic)
            self._ierr = np.minimum(np.maximum(self._ierr + err * self.env.control_dt, -self.i_max), self.i_max)
        target[self.dof_fin] = ref.qdd + self.kv * (ref.qd - d.qvel[self.dof_fin]) + self.kp * err + self._ki * self._ierr
        target[self.dof_exo] = -self.kv * d.qvel[self.dof_exo] - self.kp * d.qpos[self.qpos_exo]
        return target

    def _decay(self, a_now: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """exp(-T / tau) for rising and for falling activation (MuJoCo's activation-dependent muscle time
        constants; fixed for the exotendons)."""
        scale = np.where(self.is_muscle, 0.5 + 1.5 * np.minimum(np.maximum(a_now, 0.0), 1.0), 1.0)
        return np.exp(-self.T / (self.tau_act * scale)), np.exp(-self.T * scale / self.tau_deact)

    def act(self, obs, env) -> np.ndarray:
        del obs
        if self.compiled and self._fast is not None:
            a = self._act_compiled(env)
            if a is not None:
                return a
        qacc0, B, a_now = self.affine_map()
        target = self.desired_accelerations()
        if self.compiled:
            x, a_lo, a_hi, u, qacc_pred = self._k_out
            t0 = perf_counter()
            it = cmc_allocate(
                qacc0,
                np.ascontiguousarray(B),
                a_now,
                target,
                self.W,
                self.D,
                self.umax,
                *self._k_arrays,
                self.T,
                self.r_lo,
                self.r_hi,
                x,
                a_lo,
                a_hi,
                u,
                qacc_pred,
                self._k_state,
            )
            self.solve_times_s.append(perf_counter() - t0)  # bounds, QP set-up and solve: more than the solve alone
            if it > 0:
                return self._finish(env, x.copy(), a_lo.copy(), a_hi.copy(), u.copy(), qacc_pred.copy(), target)
            # not seen: the kernel's active set did not terminate; numpy and DAQP below decide
            self._k_state[:] = 0
        na = self.na
        # reachable activations within the look-ahead, capped at u_max
        e_up, e_dn = self._decay(a_now)
        a_hi = np.maximum(self.umax - (self.umax - a_now) * e_up, 0.0)
        a_hi = np.where(a_now > self.umax, np.maximum(a_now * e_dn, self.umax), a_hi)
        a_lo = np.minimum(a_now * e_dn, a_hi)
        lo = np.concatenate([a_lo, self.r_lo])
        hi = np.concatenate([a_hi, self.r_hi])
        c = qacc0 - B[:, :na] @ a_now - target  # residual at x = 0
        BW = B.T * self.W
        H = 2.0 * (BW @ B)
        H.flat[:: na + self.nr + 1] += 2.0 * self.D
        f = 2.0 * (BW @ c)
        t0 = perf_counter()
        x, self._sense = solve_box_qp(H, f, lo, hi, self._sense if self._sense is not None else None)
        self.solve_times_s.append(perf_counter() - t0)
        a_star = x[:na]
        e = np.where(a_star > a_now, e_up, e_dn)
        u = (a_star - a_now * e) / (1.0 - e)
        qacc_pred = qacc0 + B @ (x - np.concatenate([a_now, np.zeros(self.nr)]))
        return self._finish(env, x, a_lo, a_hi, u, qacc_pred, target)

    def _finish(self, env, x, a_lo, a_hi, u, qacc_pred, target) -> np.ndarray:
        """The reflex correction, the clip, the record of this step, the reserves and the action."""
        na = self.na
        a_star, r = x[:na], x[na:]
        if not self.device and self.reflex_aware:
            # the env adds the stretch reflex (involuntary) to the muscles' voluntary excitation: ask for
            # what remains (it cannot be negative: a reflex larger than the need stays a disturbance)
            u[self.is_muscle] -= env.stretch_reflex()
        u = np.minimum(np.maximum(u, 0.0), self.umax)
        self.last = {
            "activation": a_star,
            "excitation": u,
            "reserve": r,
            "qacc_target": target,
            "qacc_pred": qacc_pred,
            "a_lo": a_lo,
            "a_hi": a_hi,
            "saturated": bool(np.any((a_star >= a_hi - 1e-9) & (a_hi > a_lo + 1e-9))),
        }
        self.saturated_steps += int(self.last["saturated"])
        env.set_reserves(r)
        return env.action_from_excitations(u)


def _engaged_limits(d) -> np.ndarray:
    """The constraint rows (joint limits) in MuJoCo's quadratic regime now: where the affine map needs
    (M + J' D J)^-1 rather than M^-1."""
    return np.flatnonzero(d.efc_state[: d.nefc] == _QUADRATIC) if d.nefc else _NONE


def critical_gains(wn: float) -> tuple[float, float]:
    """(kp, kv) of a critically damped second-order error dynamics with natural frequency wn [rad/s]."""
    return wn * wn, 2.0 * wn


__all__ = ["CMCController", "critical_gains"]


# ----------------------------------------------------------------------------------------------------
# CMC's compiled kernels: its allocation QP, the actuator columns of its affine map, a whole control step


@jit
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
    normal_equations(B, W, c, 2.0, H, f)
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


#: :func:`cmc_rhs` / :func:`cmc_control`'s integer header: MjData offsets (qpos, qvel, qacc, act,
#: actuator_length, actuator_velocity), MjModel offsets (actuator_lengthrange, actuator_acc0, actuator_gainprm,
#: actuator_biasprm), nu, the parameter row's length, joint control (1) or not (0), na, nr, nv; then the
#: controlled actuators (na), whether each is a muscle (na), their activation addresses (na), the finger's
#: qpos addresses and dofs (3 each), the device links' qpos addresses and dofs (L each, L = (nr - 3))
CMC_HEADER = 16


@jit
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


@jit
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
