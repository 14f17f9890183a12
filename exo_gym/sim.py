"""Named accessors over ``MjModel``/``MjData``: the only module that knows MuJoCo indices.

Units: rad, rad/s, N, N m, m. Tensions are positive when a tendon pulls.

Joint reaction force (JRF)
--------------------------
A MuJoCo ``force`` sensor at a site on each child phalanx at the joint centre gives the interaction
force between the child's subtree and its parent: the force the joint applies to the child, in the site
frame; we rotate it to world. MuJoCo 4 includes the Cartesian pull of spatial tendons (muscles,
exotendons, springs) in this interaction force, which is what makes it a joint *reaction* force as in
OpenSim's JointReaction analysis (seed 000). ``tendon_forces_on_subtrees`` computes that tendon pull
independently from the tendon paths; ``tests/test_model.py`` checks the sensor against statics
(sensor = -(subtree weight + tendon pull on the subtree), at rest).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from exo_gym import kernels
from exo_gym.model.build import BuiltModel
from exo_gym.model.passive import ModelPassiveTorque, passive_tendon_names

_WRAP_SITE = int(mujoco.mjtWrap.mjWRAP_SITE)
_TRN_TENDON = int(mujoco.mjtTrn.mjTRN_TENDON)


def fast_index(ids) -> slice | np.ndarray:
    """A slice where the indices are consecutive (numpy indexes with a slice ~10x faster than with an array)."""
    ids = np.asarray(ids, dtype=int)
    if len(ids) and np.array_equal(ids, np.arange(ids[0], ids[0] + len(ids))):
        return slice(int(ids[0]), int(ids[0]) + len(ids))
    return ids


@dataclass(frozen=True)
class Index:
    """Integer index arrays resolved once by name. ``*_exo``: the device's (its link joints, its actuators
    and the tendons of those that pull on a tendon); empty for the bare hand."""

    qpos_fin: np.ndarray
    dof_fin: np.ndarray
    qpos_exo: np.ndarray
    dof_exo: np.ndarray
    act_muscle: np.ndarray
    act_exo: np.ndarray
    ten_muscle: np.ndarray
    ten_exo: np.ndarray
    jrf_sensor_adr: np.ndarray
    jc_site: np.ndarray
    ten_passive: np.ndarray  # the hand's passive joint-moment tendons (exo_gym.model.passive), if any


@dataclass(frozen=True)
class ObsBlock:
    """One named block of an observation vector."""

    name: str
    size: int
    unit: str
    description: str = ""


@dataclass(frozen=True)
class Layout:
    """What the plant is made of, by name: the one map every layer reads instead of slicing by hand.

    Actuators are the hand's muscles, then the device's actuators (``muscle_slice``, ``device_slice`` into
    ``actuators``, ``data.ctrl``, ``Sim.actuator_tensions()``, ``Sim.excitations()``, ``Sim.max_force_n``).
    ``link_joints`` are the device's own DOFs a controller may regulate (seed 000's exo links). ``obs`` is the
    observation's blocks in order (filled by the environment: it adds the task's reference blocks).
    """

    joints: tuple[str, ...]
    muscles: tuple[str, ...]
    device_actuators: tuple[str, ...]
    link_joints: tuple[str, ...]
    obs: tuple[ObsBlock, ...] = ()

    @property
    def actuators(self) -> tuple[str, ...]:
        return self.muscles + self.device_actuators

    @property
    def n_muscles(self) -> int:
        return len(self.muscles)

    @property
    def n_device(self) -> int:
        return len(self.device_actuators)

    @property
    def muscle_slice(self) -> slice:
        return slice(0, len(self.muscles))

    @property
    def device_slice(self) -> slice:
        return slice(len(self.muscles), len(self.muscles) + len(self.device_actuators))

    @property
    def obs_size(self) -> int:
        return sum(b.size for b in self.obs)

    def obs_slices(self) -> dict[str, slice]:
        """Each observation block's slice, by name."""
        out, i = {}, 0
        for b in self.obs:
            out[b.name] = slice(i, i + b.size)
            i += b.size
        return out


class DeviceState:
    """A device's named accessors on a :class:`Sim` (``device.bind(sim)`` returns one).

    This default serves a device whose actuators MuJoCo models in full (tension = -actuator force,
    excitation = control, limit = -gain, e.g. seed 000's exotendons); with no actuators it is the bare
    hand's. Devices with their own actuation (seed 001's servo) subclass it."""

    def __init__(self, sim: Sim):
        self.sim = sim
        self._act = sim.idx.act_exo

    def tensions(self) -> np.ndarray:
        """Tension of each device actuator [N]."""
        return -self.sim.data.actuator_force[self._act]

    def excitations(self) -> np.ndarray:
        """Excitation of each device actuator in [0, 1]."""
        return self.sim.data.ctrl[self._act]

    def max_forces_n(self) -> np.ndarray:
        """Tension limit of each device actuator [N]."""
        return -self.sim.model.actuator_gainprm[self._act, 0]

    def plain_actuators(self) -> np.ndarray | None:
        """The device actuators whose tension is -``actuator_force`` and excitation ``ctrl`` (this class's own
        accessors), so that a compiled reader (``rollout``'s record) may read them there; None where a subclass
        computes its own (the linkage's servo)."""
        cls = type(self)
        return self._act if cls.tensions is DeviceState.tensions and cls.excitations is DeviceState.excitations else None


class Sim:
    """A MuJoCo model + data pair with named accessors used by envs, controllers and metrics."""

    def __init__(self, built: BuiltModel):
        self.built = built
        self.model = built.model
        self.data = mujoco.MjData(self.model)
        m = self.model
        hand, device = built.hand, built.device
        joints, muscles = tuple(hand.joints), tuple(hand.muscles)
        dev_act = tuple(device.actuator_names) if device is not None else ()
        links = tuple(getattr(device, "link_joints", ())) if device is not None else ()
        self.layout = Layout(joints=joints, muscles=muscles, device_actuators=dev_act, link_joints=links)

        def ids(kind, names):
            return np.array([m.__getattribute__(kind)(n).id for n in names], dtype=int)

        jf, je = ids("joint", joints), ids("joint", links)
        act_dev = ids("actuator", dev_act)
        self.idx = Index(
            qpos_fin=m.jnt_qposadr[jf].copy(),
            dof_fin=m.jnt_dofadr[jf].copy(),
            qpos_exo=m.jnt_qposadr[je].copy(),
            dof_exo=m.jnt_dofadr[je].copy(),
            act_muscle=ids("actuator", muscles),
            act_exo=act_dev,
            ten_muscle=ids("tendon", muscles),
            ten_exo=np.array([m.actuator_trnid[a, 0] for a in act_dev if m.actuator_trntype[a] == _TRN_TENDON], dtype=int),
            jrf_sensor_adr=np.array([m.sensor_adr[m.sensor(f"jrf_{j}").id] for j in joints]),
            jc_site=ids("site", [f"{j}_jc" for j in joints]),
            ten_passive=ids(
                "tendon", [n for n in passive_tendon_names(joints) if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, n) >= 0]
            ),
        )
        self.actuator_names = self.layout.actuators
        self.dev = device.bind(self) if device is not None else DeviceState(self)
        self.max_force_n = np.concatenate([[m.actuator_gainprm[i, 2] for i in self.idx.act_muscle], self.dev.max_forces_n()])
        self._init_jrf_tables()
        self._passive = ModelPassiveTorque(m, self.idx.ten_passive, self.idx.dof_fin)
        self.optimal_lengths = self.muscle_optimal_lengths()  # L0 as MuJoCo uses them [m]
        self._act_fast = fast_index(self.idx.act_muscle)
        #: whether muscle_gains runs the compiled kernel (``kernels.enabled()`` when the Sim is built)
        self.compiled = kernels.enabled()
        d = self.data  # MuJoCo's arrays as views, fetched once
        self._gain_views = (
            d.actuator_length,
            d.actuator_velocity,
            m.actuator_lengthrange,
            m.actuator_acc0,
            m.actuator_gainprm,
            m.actuator_biasprm,
            np.ascontiguousarray(self.idx.act_muscle, dtype=np.int64),
        )
        self._actadr_fast = fast_index(m.actuator_actadr[self.idx.act_muscle])
        self.nominal = {
            "jnt_stiffness": m.jnt_stiffness.copy(),
            "jnt_stiffnesspoly": m.jnt_stiffnesspoly.copy(),
            "tendon_stiffness": m.tendon_stiffness.copy(),
            "tendon_stiffnesspoly": m.tendon_stiffnesspoly.copy(),
            "actuator_gainprm": m.actuator_gainprm.copy(),
            "actuator_biasprm": m.actuator_biasprm.copy(),
        }

    # ------------------------------------------------------------------ state
    def reset(self, q_fin: np.ndarray | None = None, qd_fin: np.ndarray | None = None) -> None:
        """Reset to the rest posture, optionally with given finger angles/velocities (rad, rad/s)."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = self.built.rest_qpos
        if q_fin is not None:
            self.data.qpos[self.idx.qpos_fin] = q_fin
        if qd_fin is not None:
            self.data.qvel[self.idx.dof_fin] = qd_fin
        mujoco.mj_forward(self.model, self.data)

    def step(self, n: int) -> None:
        """Advance ``n`` physics steps with the current controls."""
        mujoco.mj_step(self.model, self.data, nstep=n)

    @property
    def time(self) -> float:
        """Simulation time [s]."""
        return float(self.data.time)

    def joint_angles(self) -> np.ndarray:
        """Finger joint angles MCP, PIP, DIP [rad], flexion positive."""
        return self.data.qpos[self.idx.qpos_fin].copy()

    def joint_velocities(self) -> np.ndarray:
        """Finger joint velocities [rad/s]."""
        return self.data.qvel[self.idx.dof_fin].copy()

    def exo_angles(self) -> np.ndarray:
        """The device's link angles [rad] (``layout.link_joints``; serial: the exo links relative to their
        phalanges, proximal, middle, distal); empty for the bare hand."""
        return self.data.qpos[self.idx.qpos_exo].copy()

    def exo_velocities(self) -> np.ndarray:
        """The device's link angular velocities [rad/s]."""
        return self.data.qvel[self.idx.dof_exo].copy()

    # ------------------------------------------------------------------ actuators
    def set_excitations(self, u: np.ndarray) -> None:
        """Set all actuator controls (``layout.actuators``: muscles, then the device's)."""
        self.data.ctrl[:] = u

    def excitations(self) -> np.ndarray:
        """Current excitations of all actuators (muscles, then the device's as it defines them)."""
        return np.concatenate([self.data.ctrl[self.idx.act_muscle], self.dev.excitations()])

    def activations(self) -> np.ndarray:
        """Activation state of all actuators (muscle activation, exotendon tension fraction)."""
        return self.data.act.copy()

    def actuator_tensions(self) -> np.ndarray:
        """Tension of every actuator [N] (muscle force incl. passive part, then the device's tensions)."""
        return np.concatenate([-self.data.actuator_force[self.idx.act_muscle], self.dev.tensions()])

    def tendon_tensions(self) -> np.ndarray:
        """Tension of every tendon [N]: actuator force plus passive spring/damper force."""
        m, d = self.model, self.data
        T = np.zeros(m.ntendon)
        np.add.at(T, self._act_tendon, -d.actuator_force[self._act_tendon_act])
        L = d.ten_length
        lo, hi = m.tendon_lengthspring[:, 0], m.tendon_lengthspring[:, 1]
        stretch = np.maximum(L - hi, 0.0) + np.minimum(L - lo, 0.0)
        poly = m.tendon_stiffnesspoly
        T += (m.tendon_stiffness * stretch + poly[:, 0] * stretch**2 + poly[:, 1] * stretch**3) * self._has_spring
        T += m.tendon_damping * d.ten_velocity
        return T

    def tendon_jacobian(self) -> np.ndarray:
        """Dense d(length)/dq of every tendon, shape (ntendon, nv) [m/rad]."""
        m, d = self.model, self.data
        J = np.zeros((m.ntendon, m.nv))
        mujoco.mju_sparse2dense(J, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
        return J

    def moment_arms(self) -> np.ndarray:
        """Moment arms at the finger joints of the muscles and of the device actuators that pull on a
        tendon, shape (n_muscles + n_tendon_actuators, 3) [m], flexion positive."""
        J = self.tendon_jacobian()
        ten = np.concatenate([self.idx.ten_muscle, self.idx.ten_exo])
        return -J[np.ix_(ten, self.idx.dof_fin)]

    def muscle_gains(self) -> np.ndarray:
        """dTension/dActivation of each muscle at the current state, F0 * FL(l) * FV(v) [N]: by the compiled
        kernel (:func:`exo_gym.kernels.muscle_gains`, ``compiled=True`` as the Sim is built) or one
        ``mju_muscleGain`` per muscle (the same values, ``tests/test_kernels.py``)."""
        if self.compiled:
            out = np.empty(len(self.idx.act_muscle))
            kernels.muscle_gains(*self._gain_views, out)
            return out
        m, d = self.model, self.data
        return np.array(
            [
                -mujoco.mju_muscleGain(
                    d.actuator_length[a],
                    d.actuator_velocity[a],
                    m.actuator_lengthrange[a],
                    m.actuator_acc0[a],
                    m.actuator_gainprm[a, :9],
                )
                for a in self.idx.act_muscle
            ]
        )

    def muscle_force_map(self) -> tuple[np.ndarray, np.ndarray]:
        """Muscle tension = gain * activation + bias at the current state: returns (gain, bias) [N].

        ``gain`` is F0 * FL(l) * FV(v) and ``bias`` the passive force, both as tensions (positive pull).
        """
        m, d = self.model, self.data
        bias = np.array(
            [
                -mujoco.mju_muscleBias(
                    d.actuator_length[a], m.actuator_lengthrange[a], m.actuator_acc0[a], m.actuator_biasprm[a, :9]
                )
                for a in self.idx.act_muscle
            ]
        )
        return self.muscle_gains(), bias

    def muscle_gain_bias(self) -> tuple[np.ndarray, np.ndarray]:
        """The same (gain, bias) as :meth:`muscle_force_map`, from MuJoCo's actuation stage run at activation 0
        and 1 (two C calls instead of one Python call per muscle). The activations and what that stage writes
        (forces, generalised forces, activation rates) are put back as ``mj_step`` left them."""
        m, d = self.model, self.data
        a, adr = self._act_fast, self._actadr_fast
        act = d.act
        saved = act[adr].copy()
        kept = (d.actuator_force.copy(), d.qfrc_actuator.copy(), d.act_dot.copy())
        act[adr] = 0.0
        mujoco.mj_fwdActuation(m, d)
        f0 = d.actuator_force[a].copy()  # a copy: with a slice this is a view, and MuJoCo writes it again
        act[adr] = 1.0
        mujoco.mj_fwdActuation(m, d)
        gain = f0 - d.actuator_force[a]
        act[adr] = saved
        d.actuator_force[:], d.qfrc_actuator[:], d.act_dot[:] = kept
        return gain, -f0  # tensions (MuJoCo's muscle force is negative when it pulls)

    def muscle_velocities(self) -> np.ndarray:
        """Muscle-tendon lengthening velocities [m/s] (positive = being stretched)."""
        return self.data.actuator_velocity[self.idx.act_muscle].copy()

    def muscle_optimal_lengths(self) -> np.ndarray:
        """Optimal fibre lengths L0 as MuJoCo uses them [m]."""
        m = self.model
        out = []
        for a in self.idx.act_muscle:
            r = m.actuator_gainprm[a, :2]
            lr = m.actuator_lengthrange[a]
            out.append((lr[1] - lr[0]) / (r[1] - r[0]))
        return np.array(out)

    # ------------------------------------------------------------------ joint reaction forces
    def _init_jrf_tables(self) -> None:
        m = self.model
        on_tendon = [i for i in range(m.nu) if m.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_TENDON]
        self._act_tendon = np.array([m.actuator_trnid[i, 0] for i in on_tendon], dtype=int)
        self._act_tendon_act = np.array(on_tendon, dtype=int)
        self._has_spring = (m.tendon_stiffness > 0).astype(float)
        site_bodies = []
        for t in range(m.ntendon):
            for w in range(m.tendon_adr[t], m.tendon_adr[t] + m.tendon_num[t]):
                if m.wrap_type[w] == _WRAP_SITE:
                    site_bodies.append(m.site_bodyid[m.wrap_objid[w]])
        self._site_bodies = np.array(site_bodies, dtype=int)
        # subtree membership of each body for the child of each finger joint
        child = [m.jnt_bodyid[m.joint(j).id] for j in self.layout.joints]
        member = np.zeros((len(child), m.nbody), dtype=np.int8)
        for b in range(m.nbody):
            a = b
            while a > 0:
                for k, c in enumerate(child):
                    if a == c:
                        member[k, b] = 1
                a = m.body_parentid[a]
        self._member = member

    def tendon_forces_on_subtrees(self) -> np.ndarray:
        """Cartesian force (world, N) that all tendons exert on the subtree of each finger joint's child."""
        m, d = self.model, self.data
        num = d.ten_wrapnum
        total = int(num.sum())
        pts = d.wrap_xpos.reshape(-1, 3)[:total]
        obj = d.wrap_obj.reshape(-1)[:total]
        body = np.empty(total, dtype=int)
        is_site = obj < 0
        body[is_site] = self._site_bodies
        body[~is_site] = m.geom_bodyid[obj[~is_site]]
        tid = np.repeat(np.arange(m.ntendon), num)
        same = (tid[1:] == tid[:-1]).astype(float)
        seg = pts[1:] - pts[:-1]
        ln = np.linalg.norm(seg, axis=1)
        u = seg / np.maximum(ln, 1e-12)[:, None]
        T = self.tendon_tensions()[tid[:-1]] * same
        inS = self._member[:, body]
        enter = (inS[:, 1:] - inS[:, :-1]).astype(float)  # +1: segment goes from outside into the subtree
        return -(enter * T) @ u

    def joint_reaction_forces(self) -> np.ndarray:
        """Force each finger joint applies to its child phalanx (MCP, PIP, DIP), world frame, shape (3, 3) [N]."""
        d = self.data
        f_local = d.sensordata[self.idx.jrf_sensor_adr[:, None] + np.arange(3)]
        R = d.site_xmat[self.idx.jc_site].reshape(3, 3, 3)
        return np.einsum("kij,kj->ki", R, f_local)

    # ------------------------------------------------------------------ impairment (the one place that edits
    # a compiled model, once per episode)
    def apply_model_scales(self, muscle_force_scale: float, passive_stiffness_scale: float) -> None:
        """Scale muscle max force (weakness) and the finger's passive joint moment (hypertonia: its joint springs
        and passive-moment tendons, every polynomial coefficient) from nominal."""
        m, nom = self.model, self.nominal
        for f in ("jnt_stiffness", "jnt_stiffnesspoly", "tendon_stiffness", "tendon_stiffnesspoly"):
            getattr(m, f)[:] = nom[f]
        jids = m.dof_jntid[self.idx.dof_fin]
        m.jnt_stiffness[jids] *= passive_stiffness_scale
        m.jnt_stiffnesspoly[jids] *= passive_stiffness_scale
        m.tendon_stiffness[self.idx.ten_passive] *= passive_stiffness_scale
        m.tendon_stiffnesspoly[self.idx.ten_passive] *= passive_stiffness_scale
        m.actuator_gainprm[:] = nom["actuator_gainprm"]
        m.actuator_biasprm[:] = nom["actuator_biasprm"]
        for a in self.idx.act_muscle:
            m.actuator_gainprm[a, 2] *= muscle_force_scale
            m.actuator_biasprm[a, 2] *= muscle_force_scale

    def passive_joint_torque(self, q: np.ndarray) -> np.ndarray:
        """The finger's passive elastic joint moment [N m] (flexion positive) at finger angles ``q`` [rad], as
        the model (with its current hypertonia scale) computes it; no damping, no joint limits."""
        return self._passive(np.asarray(q, dtype=float))
