"""Gymnasium environments: the finger + serial exoskeleton with an impaired patient.

Observation (float32, all angles in rad, velocities in rad/s), in this order:

====================  =====  =====================================================================
block                 size   content
====================  =====  =====================================================================
q                     3      finger joint angles MCP, PIP, DIP (flexion +)
qd                    3      finger joint velocities
q_exo                 3      exo link angles relative to their phalanges (proximal, middle, distal)
qd_exo                3      exo link angular velocities
q_ref                 3      reference angles now
qd_ref                3      reference velocities now
q_ref_preview         3 x P  reference angles at t + preview_s[i] (default P = 2: +0.05 s, +0.10 s)
tension               3      exotendon tensions TFD, TFP, TE / tension limit (0..1)
recovery              1      recovery level r (0..1)
====================  =====  =====================================================================

Action in [-1, 1]: device control (``control="device"``): 3 values -> TFD, TFP, TE excitations
u = (a + 1) / 2 (tension = u x 38.2 N after a 20 ms lag); the finger muscles are driven by the patient
model. Joint control (``control="joint"``, seed 000's virtual experiment): 7 values -> FDP, FDS, EDC, EIP
excitations u_max (a + 1) / 2 and TFD, TFP, TE excitations (a + 1) / 2.

Reward = tracking + effort + joint-reaction terms, each returned in ``info``:
``reward_tracking = -w_track * mean_j(e_j^2) / (10 deg)^2``, ``reward_effort = -w_effort * mean(u^2)``
over the commanded actuators, ``reward_jrf = -w_jrf * mean_j |F_j| / 10 N``.
"""

from __future__ import annotations

import copy
import functools
import math

import gymnasium as gym
import mujoco
import numpy as np

from exo_gym.errors import ParameterError, check_choice, check_range
from exo_gym.impairment import Impairment
from exo_gym.model.build import BuiltModel, build_model
from exo_gym.model.params import EXOTENDONS, FINGERS, SUBJECTS, ExoParams, FingerParams, ModelParams, resolve_stiffness
from exo_gym.patient import PATIENTS
from exo_gym.sim import Sim
from exo_gym.tasks import make_task

CONTROL_MODES = ("device", "joint")
TRACK_SCALE_RAD = math.radians(10.0)
JRF_SCALE_N = 10.0


@functools.lru_cache(maxsize=32)
def _built(subject: str, finger: str, stiffness: tuple[float, ...], timestep: float) -> BuiltModel:
    params = ModelParams(finger=FingerParams(subject=subject, finger=finger), exo=ExoParams(stiffness=stiffness), timestep=timestep)
    return build_model(params)


def built_model(subject: str = "TH1", finger: str = "index", stiffness="high", timestep: float = 0.001) -> BuiltModel:
    """A fresh copy of the (cached) compiled model for these parameters."""
    check_choice("subject", subject, SUBJECTS)
    check_choice("finger", finger, FINGERS)
    k = resolve_stiffness(stiffness if isinstance(stiffness, str) else tuple(stiffness))
    b = _built(subject, finger, tuple(k), float(timestep))
    return BuiltModel(model=copy.copy(b.model), params=b.params, rest_qpos=b.rest_qpos.copy())


class ExoFingerEnv(gym.Env):
    """Index finger + serial exoskeleton tracking a reference, with a parametrised patient."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        task: str = "sinusoid",
        control: str = "device",
        recovery: float = 0.15,
        recovery_range: tuple[float, float] | None = None,
        weakness: float = 0.0,
        hypertonia: float = 1.0,
        spasticity: float = 0.0,
        stiffness: str | tuple[float, float, float, float] = "high",
        subject: str = "TH1",
        finger: str = "index",
        patient: str = "voluntary",
        control_dt: float = 0.01,
        timestep: float = 0.001,
        preview_s: tuple[float, ...] = (0.05, 0.10),
        w_track: float = 1.0,
        w_effort: float = 0.05,
        w_jrf: float = 0.01,
        task_kwargs: dict | None = None,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 360,
    ):
        super().__init__()
        check_choice("control", control, CONTROL_MODES)
        check_choice("patient", patient, PATIENTS)
        check_range("timestep", timestep, 1e-4, 0.005)
        check_range("control_dt", control_dt, timestep, 0.1)
        n_sub = round(control_dt / timestep)
        if abs(n_sub * timestep - control_dt) > 1e-9:
            raise ParameterError(f"control_dt={control_dt!r} must be a multiple of timestep={timestep!r}")
        if recovery_range is not None:
            lo, hi = (float(v) for v in recovery_range)
            check_range("recovery_range[0]", lo, 0.0, 1.0)
            check_range("recovery_range[1]", hi, lo, 1.0)
            self.recovery_range: tuple[float, float] | None = (lo, hi)
        else:
            self.recovery_range = None
        self.impairment = Impairment(recovery=recovery, weakness=weakness, hypertonia=hypertonia, spasticity=spasticity)
        if render_mode is not None:
            check_choice("render_mode", render_mode, self.metadata["render_modes"])
        self.task = make_task(task, **(task_kwargs or {}))
        self.control = control
        self.preview_s = tuple(float(p) for p in preview_s)
        for i, p in enumerate(self.preview_s):
            check_range(f"preview_s[{i}]", p, 0.0, 2.0)
        self.w = (float(w_track), float(w_effort), float(w_jrf))
        self.control_dt = control_dt
        self.n_substeps = n_sub
        self.sim = Sim(built_model(subject, finger, stiffness, timestep))
        self._patient_kind = patient
        self.patient = PATIENTS[patient](self.sim, self.impairment)
        self.max_tension_n = self.sim.max_force_n[4:]
        self.render_mode = render_mode
        self._size = (int(height), int(width))
        self._renderer = None
        n_act = 3 if control == "device" else 7
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(n_act,), dtype=np.float32)
        self.obs_size = 3 * 6 + 3 * len(self.preview_s) + 3 + 1
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(self.obs_size,), dtype=np.float32)
        self._obs = np.zeros(self.obs_size, dtype=np.float64)
        self._u = np.zeros(self.sim.model.nu)
        self._steps = 0
        self._n_steps = int(round(self.task.duration_s / control_dt))
        self.patient_time_s = 0.0  # wall time spent in the patient model (reported by the benchmark)

    # ---------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self.recovery_range is not None:
            r = float(self.np_random.uniform(*self.recovery_range))
            self.set_recovery(r)
        imp = self.impairment
        self.sim.apply_model_scales(imp.force_scale, imp.hypertonia)
        q0, qd0 = self.task.initial_state()
        self.sim.reset(q0, qd0)
        self._steps = 0
        self._u[:] = 0.0
        self.sim.set_excitations(self._u)
        return self._observation(), {"recovery": imp.recovery, "time": 0.0}

    def set_recovery(self, recovery: float) -> None:
        """Change the recovery level (takes effect immediately; use between episodes)."""
        self.impairment = Impairment(
            recovery=recovery, weakness=self.impairment.weakness, hypertonia=self.impairment.hypertonia,
            spasticity=self.impairment.spasticity, reflex_threshold=self.impairment.reflex_threshold,
        )
        self.patient.imp = self.impairment

    def _check_action(self, action) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        n = self.action_space.shape[0]
        if a.shape != (n,):
            raise ParameterError(f"action has shape {a.shape}; expected ({n},) with values in [-1, 1]")
        if not np.all(np.isfinite(a)):
            raise ParameterError(f"action={a.tolist()!r} contains non-finite values; valid range is [-1, 1]")
        return np.clip(a, -1.0, 1.0)

    def step(self, action):
        a = self._check_action(action)
        sim = self.sim
        u = self._u
        t = sim.data.time
        if self.control == "device":
            u[4:] = 0.5 * (a + 1.0)
            import time as _time

            t0 = _time.perf_counter()
            u[:4] = self.patient.excitation(self.task.reference(t))
            self.patient_time_s += _time.perf_counter() - t0
        else:
            umax = self.impairment.u_max
            reflex = self.impairment.reflex(sim.muscle_velocities(), self.patient._L0)
            u[:4] = np.clip(umax * 0.5 * (a[:4] + 1.0) + reflex, 0.0, 1.0)
            u[4:] = 0.5 * (a[4:] + 1.0)
        sim.set_excitations(u)
        qpos, qvel, act = sim.data.qpos.copy(), sim.data.qvel.copy(), sim.data.act.copy()
        sim.step(self.n_substeps)
        self._steps += 1
        unstable = not sim.is_finite()
        if unstable:  # restore the last finite state so the observation stays finite
            sim.data.qpos[:], sim.data.qvel[:], sim.data.act[:] = qpos, qvel, act
            mujoco.mj_forward(sim.model, sim.data)
        obs = self._observation()
        reward, info = self._reward(u)
        info["unstable"] = unstable
        truncated = unstable or self._steps >= self._n_steps
        if self.render_mode == "rgb_array":
            pass
        return obs, reward, False, truncated, info

    def _observation(self) -> np.ndarray:
        sim, o = self.sim, self._obs
        d = sim.data
        t = d.time
        i = sim.idx
        o[0:3] = d.qpos[i.qpos_fin]
        o[3:6] = d.qvel[i.dof_fin]
        o[6:9] = d.qpos[i.qpos_exo]
        o[9:12] = d.qvel[i.dof_exo]
        times = np.array((t,) + tuple(t + p for p in self.preview_s))
        ref = self.task.reference(times)
        o[12:15] = ref.q[0]
        o[15:18] = ref.qd[0]
        n = 18 + 3 * len(self.preview_s)
        o[18:n] = ref.q[1:].ravel()
        o[n : n + 3] = -d.actuator_force[i.act_exo] / self.max_tension_n
        o[n + 3] = self.impairment.recovery
        return o.astype(np.float32)

    def _reward(self, u: np.ndarray) -> tuple[float, dict]:
        o = self._obs
        err = o[0:3] - o[12:15]
        jrf = np.linalg.norm(self.sim.joint_reaction_forces(), axis=1)
        used = u[4:] if self.control == "device" else u
        w_track, w_eff, w_jrf = self.w
        r_track = -w_track * float(np.mean(err * err)) / TRACK_SCALE_RAD**2
        r_eff = -w_eff * float(np.mean(used * used))
        r_jrf = -w_jrf * float(np.mean(jrf)) / JRF_SCALE_N
        info = {
            "time": float(self.sim.data.time),
            "reward_tracking": r_track,
            "reward_effort": r_eff,
            "reward_jrf": r_jrf,
            "tracking_error_deg": float(np.degrees(np.sqrt(np.mean(err * err)))),
            "jrf_mean_n": float(np.mean(jrf)),
            "recovery": self.impairment.recovery,
        }
        return r_track + r_eff + r_jrf, info

    # ---------------------------------------------------------------- rendering
    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            h, w = self._size
            self._renderer = mujoco.Renderer(self.sim.model, height=h, width=w)
        self._renderer.update_scene(self.sim.data, camera="side")
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ---------------------------------------------------------------- helpers for controllers
    @property
    def exotendon_names(self) -> tuple[str, ...]:
        return EXOTENDONS

    @property
    def u_max(self) -> float:
        return self.impairment.u_max
