"""The environment: one hand x one device x one task, under device or joint control, with an impaired patient.

``ExoEnv(task=..., control=..., device=..., hand=...)`` is every registered id (``envs/*.yaml``): the
device (:mod:`exo_gym.devices`) declares its actuators, observation blocks, action mapping, reward terms
and signals; the hand (:mod:`exo_gym.model.hands`) the finger. The env adds the task's reference, the
patient, the reward and the instability guard, and asks the device for nothing by name.

Observation (float32), ``observation="device"`` (the default; the deployable tier's): the device's sensor
readings (:meth:`Device.sensors`, with noise, bias, latency, quantisation and rate: :mod:`exo_gym.sensors`; EMG
envelopes with ``emg_muscles``), then q_ref (3), qd_ref (3) and q_ref_preview (3 x P). ``observation="state"`` (an
analysis observation: it reads the plant), blocks in this order (``env.observation_slices`` gives each block's
slice, ``env.observation_structure`` its size; the ``Layout`` on ``env.layout`` their sizes and units):

==================  =====  =======================================================================
block               size   content
==================  =====  =======================================================================
q                   3      finger joint angles MCP, PIP, DIP [rad] (flexion +)
qd                  3      finger joint velocities [rad/s]
(device state)      ...    the device's state blocks (serial: q_exo 3, qd_exo 3; linkage: 3 + 1; none)
q_ref               3      reference angles now [rad]
qd_ref              3      reference velocities now [rad/s]
q_ref_preview       3 x P  reference angles at t + preview_s[i] (default P = 2: +0.05 s, +0.10 s)
(device actuators)  ...    the device's actuator blocks (serial: tension 3 / limit; linkage: 3; none)
recovery            1      recovery level r (0..1)
==================  =====  =======================================================================

A deployable controller gets :attr:`ExoEnv.device_view` (:class:`exo_gym.view.DeviceView`), an analysis one the
env (:func:`exo_gym.controllers.base.controller_input`). ``nominal_subject`` is the hand of the controllers'
nominal model (default: ``subject``).

Action in [-1, 1]. Device control (``control="device"``): the device's values (serial: TFD, TFP, TE
excitations u = (a + 1) / 2; linkage: the servo speed command); the patient model drives the finger
muscles. With ``device="none"`` there is nothing to drive: one value, ignored (Gymnasium and SB3 have no
empty action space), i.e. the patient alone. Joint control (``control="joint"``, seed 000's virtual
experiment): one value per actuator, muscles first (excitation u_max (a + 1) / 2), then the device's
(a + 1) / 2; only for devices whose actuators take an excitation (serial, none).

Reward = ``reward_tracking`` (-w_track mean_j e_j^2 / (10 deg)^2) + ``reward_effort`` (-w_effort x the
device's effort: mean u^2 over the commanded actuators; linkage: (servo torque / stall)^2) + ``reward_jrf``
(-w_jrf mean_j |F_j| / 10 N) + the device's terms (linkage: ``reward_interaction``), each in ``info``
(``env.reward_terms`` lists them) with the device's signals (``env.signal_names``).
"""

from __future__ import annotations

import math
import os
from dataclasses import replace
from pathlib import Path
from time import perf_counter

import gymnasium as gym
import mujoco
import numpy as np

from exo_gym import kernels
from exo_gym.devices import Device, make_device, mean_square
from exo_gym.errors import ParameterError, check_choice, report_mujoco_warnings
from exo_gym.kernels import finite, jit
from exo_gym.model.params import MIN_TIMESTEP_S, SUBJECTS
from exo_gym.model.paths import PathOffsets
from exo_gym.model_cache import built_model
from exo_gym.patient import PATIENTS, movement_plan
from exo_gym.reward import ENV_TERMS, check_weights, reward_terms
from exo_gym.sensors import SensorSuite, configure, emg_spec
from exo_gym.settings import CONTROL_MODES, check_control_dt, common_settings
from exo_gym.sim import ObsBlock, Sim
from exo_gym.tasks import ROM_DEG, Reference, make_task
from exo_gym.variability import make_variability

#: Joint speed above which the simulation is declared unstable [rad/s] [OWN]: 1000 rad/s = 57,000 deg/s,
#: beyond anything a finger does (the sinusoid peaks at ~1.1 rad/s; the step task, measured, < 60 rad/s).
MAX_SPEED_RAD_S = 1000.0
#: The physiological envelope (``info["outside_envelope"]``, a rollout's ``outside_envelope``): a finger joint
#: faster than 136 rad/s (7,800 deg/s, the peak of a finger snap, the fastest human limb movement measured,
#: J. R. Soc. Interface 2021) or more than ENVELOPE_MARGIN_DEG past its range of motion (the soft limits
#: give a few degrees for 0.1-1 N m, ``tests/test_model.py``) [OWN margin]. Such a state is not a numerical
#: blow-up, but no finger does it: its numbers describe the model, not a patient.
ENVELOPE_SPEED_RAD_S = math.radians(7800.0)
ENVELOPE_MARGIN_DEG = 10.0
#: the env's observations: "device" (the deployable tier's: the device's sensor readings and the reference) and
#: "state" (the analysis tier's: the plant's full state, the true recovery level included)
OBSERVATIONS = ("device", "state")


#: the action dtypes the compiled step takes (native byte order); any other goes through ``_check_action``
_COMPILED_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))
_F32, _F64 = _COMPILED_DTYPES  # (numpy's native dtypes are singletons: ``is`` is the cheap test)
#: the MjData arrays the compiled step reads and writes (one view of the buffer that holds them, ``kernels.arena``)
_ARENA = ("qpos", "qvel", "ctrl", "actuator_velocity", "sensordata", "actuator_force", "act")


class ExoEnv(gym.Env):
    """A hand wearing a device tracking a task's reference, with a parametrised patient."""

    #: Gymnasium's metadata, as ``MujocoEnv``'s: ``render_fps`` is 1 / :attr:`dt` (100 at the default control_dt
    #: of 10 ms; an env with another control_dt carries its own copy). The registry's entry point is
    #: :func:`make_env`, so ``gymnasium.make`` leaves ``render_mode`` to the env, which refuses a bad one by name
    #: (make's own handling fails with AttributeError on e.g. render_mode=1).
    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}
    #: the keys ``reset(options=...)`` takes: impairment parameters for this episode and the ones after it
    #: (applied after the per-episode draws, so they win), as :meth:`set_impairment`
    RESET_OPTIONS = ("recovery", "weakness", "hypertonia", "spasticity")

    def __init__(
        self,
        task: str = "sinusoid",
        control: str = "device",
        device: str | Device = "serial",
        hand: str = "mobl",
        muscles: str | None = None,
        recovery: float = 0.15,
        recovery_range: tuple[float, float] | None = None,
        weakness: float = 0.0,
        hypertonia: float = 1.0,
        spasticity: float = 0.0,
        subject: str = "TH1",
        finger: str = "index",
        muscle_paths: str | Path | PathOffsets | None = None,
        patient: str = "voluntary",
        control_dt: float = 0.01,
        timestep: float | None = None,
        preview_s: tuple[float, ...] = (0.05, 0.10),
        w_track: float = 1.0,
        w_effort: float = 0.05,
        w_jrf: float = 0.01,
        task_kwargs: dict | None = None,
        motion: str | None = None,
        motion_columns: dict | None = None,
        weakness_range: tuple[float, float] | None = None,
        hypertonia_range: tuple[float, float] | None = None,
        spasticity_range: tuple[float, float] | None = None,
        task_ranges: dict | None = None,
        init_noise_deg: float = 0.0,
        sensor_noise_deg: float = 0.0,
        sensor_noise_deg_s: float = 0.0,
        observation: str = "device",
        sensors: dict | None = None,
        emg_muscles: tuple[str, ...] | list[str] = (),
        nominal_subject: str | None = None,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 360,
        **device_options,
    ):
        super().__init__()
        self.device = dev = make_device(device, **device_options)
        check_choice("control", control, CONTROL_MODES)
        if control not in dev.controls:
            raise ParameterError(
                f"control={control!r} cannot run with device={dev.name!r}; valid: "
                + ", ".join(f"control={c!r}" for c in dev.controls)
                + " (or another device for this control mode)"
            )
        if timestep is None:  # the device's largest stable step that divides the control period
            timestep = dev.default_timestep_s(check_control_dt(control_dt))
        cs = common_settings(
            recovery=recovery,
            recovery_range=recovery_range,
            weakness=weakness,
            hypertonia=hypertonia,
            spasticity=spasticity,
            patient=patient,
            control_dt=control_dt,
            timestep=timestep,
            preview_s=preview_s,
            task_kwargs=task_kwargs,
            render_mode=render_mode,
            render_modes=self.metadata["render_modes"],
            width=width,
            height=height,
        )
        timestep, control_dt, n_sub = cs.timestep, cs.control_dt, cs.n_substeps
        if timestep > dev.max_timestep_s() + 1e-12:
            raise ParameterError(
                f"timestep={timestep!r} is too large for device={dev.name!r} with these options; valid range "
                f"is [{MIN_TIMESTEP_S:g}, {dev.max_timestep_s():g}] s (Device.max_timestep_s)"
            )
        self.impairment, self.recovery_range, self.preview_s = cs.impairment, cs.recovery_range, cs.preview_s
        if motion is not None or motion_columns is not None:  # the trajectory task's file, as an env keyword
            if task != "trajectory":
                raise ParameterError(f"motion={motion!r} applies to task='trajectory' (exo_gym/Trajectory-v0), not task={task!r}")
            both = sorted({"motion", "motion_columns"} & set(task_kwargs or {}))
            if both:
                raise ParameterError(f"{both[0]} is given twice (env keyword and task_kwargs); give it once")
            task_kwargs = {
                **(task_kwargs or {}),
                **({"motion": str(motion)} if motion is not None else {}),
                **({"motion_columns": motion_columns} if motion_columns is not None else {}),
            }
        self.task = make_task(task, **(task_kwargs or {}))
        self._task_name, self._task_kwargs = task, dict(task_kwargs or {})
        #: per-episode draws (exo_gym.variability); all off by default
        self.variability = make_variability(
            weakness_range=weakness_range,
            hypertonia_range=hypertonia_range,
            spasticity_range=spasticity_range,
            task_ranges=task_ranges,
            init_noise_deg=init_noise_deg,
            sensor_noise_deg=sensor_noise_deg,
            sensor_noise_deg_s=sensor_noise_deg_s,
            task_name=task,
            task_kwargs=task_kwargs,
            make_task=make_task,
        )
        self._sensor_noise = self.variability.sensor  # read every step
        if self.variability.init_noise_rad and not dev.free_initial_posture:
            raise ParameterError(
                f"init_noise_deg={init_noise_deg!r} cannot be used with device={dev.name!r}: it is "
                "assembled on the reference posture; valid: init_noise_deg=0"
            )
        if self.task.duration_s < control_dt:
            raise ParameterError(f"task duration_s={self.task.duration_s!r} must be at least control_dt={control_dt!r}")
        dev.check_task(self.task)
        self.control = control
        self.w = check_weights(w_track=w_track, w_effort=w_effort, w_jrf=w_jrf)  # exo_gym.reward.TERMS' order
        self.control_dt = control_dt
        self.n_substeps = n_sub
        if round(1.0 / control_dt, 9) != ExoEnv.metadata["render_fps"]:
            self.metadata = {**ExoEnv.metadata, "render_fps": 1.0 / control_dt}
        self.sim = Sim(built_model(subject, finger, dev, timestep, muscle_paths, hand, muscles))
        self._patient_kind = patient
        self.patient = PATIENTS[patient](self.sim, self.impairment)
        self.render_mode = render_mode
        self._size = (int(height), int(width))
        self._renderer = None
        lay = self.sim.layout
        self._is_device = control == "device"
        n_act = dev.action_size() if self._is_device else len(lay.actuators)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(n_act,), dtype=np.float32)
        self._act_shape = (n_act,)
        P = len(self.preview_s)
        ref_blocks = (
            ObsBlock("q_ref", 3, "rad", "reference angles now"),
            ObsBlock("qd_ref", 3, "rad/s", "reference velocities now"),
            ObsBlock("q_ref_preview", 3 * P, "rad", "reference angles at t + preview_s"),
        )
        self.observation_kind = check_choice("observation", observation, OBSERVATIONS)
        self.nominal_subject = subject if nominal_subject is None else check_choice("nominal_subject", nominal_subject, SUBJECTS)
        self._build_args = (finger, timestep, muscle_paths, hand, muscles)
        self.sensor_suite = SensorSuite(self._sensor_specs(sensors, emg_muscles, lay), control_dt)
        self._sensing = self._device_obs = self.observation_kind == "device"  # (the device obs senses every step)
        self._device_view = None
        self._sensed_at = -1  # the control step the sensors last read
        #: the blocks of each observation: "device" (the device's view: its sensors' readings and the reference) and
        #: "state" (the full state: an analysis observation, it reads the plant)
        self.observation_blocks = {
            "device": (*(ObsBlock(sp.name, sp.size, sp.unit, sp.description) for sp in self.sensor_suite.specs), *ref_blocks),
            "state": (
                ObsBlock("q", 3, "rad", "finger joint angles MCP, PIP, DIP"),
                ObsBlock("qd", 3, "rad/s", "finger joint velocities"),
                *dev.state_blocks,
                *ref_blocks,
                *dev.actuator_blocks,
                ObsBlock("recovery", 1, "1", "recovery level"),
            ),
        }
        blocks = self.observation_blocks[self.observation_kind]
        if self.observation_kind == "device" and (sensor_noise_deg or sensor_noise_deg_s):
            raise ParameterError(
                f"sensor_noise_deg={sensor_noise_deg!r} / sensor_noise_deg_s={sensor_noise_deg_s!r} apply to observation='state' "
                "(noise on the true finger state); the device observation's sensors have their own noise (sensors={name: "
                "{'noise_sd': ...}}): set both to 0 (a training config's state recipe may set them)"
            )
        self.layout = lay = replace(lay, obs=tuple(b for b in blocks if b.size))
        #: each observation block's slice in the observation vector
        self.observation_slices = lay.obs_slices()
        #: each observation block's size, as Gymnasium's MuJoCo envs' ``observation_structure``
        self.observation_structure = {k: v.stop - v.start for k, v in self.observation_slices.items()}
        self.obs_size = lay.obs_size
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(self.obs_size,), dtype=np.float32)
        self._obs_shape = (self.obs_size,)
        self.reward_terms = ENV_TERMS + tuple(dev.reward_terms)
        self.signal_names = tuple(dev.signals)
        self._has_extra = bool(dev.reward_terms or dev.signals)
        i = self.sim.idx
        nq = self.sim.model.nq
        self._fin_idx = np.concatenate([i.qpos_fin, nq + i.dof_fin]).tolist()
        rng = self.sim.model.jnt_range[[self.sim.model.dof_jntid[j] for j in i.dof_fin]]
        margin = math.radians(ENVELOPE_MARGIN_DEG)
        self._envelope = list(zip((rng[:, 0] - margin).tolist(), (rng[:, 1] + margin).tolist()))
        self._act_muscle = i.act_muscle
        self._nm = lay.n_muscles
        # reserve actuators (ideal joint torques, N m): the finger joints, then the device's link joints
        self._reserve_dofs = np.concatenate([i.dof_fin, i.dof_exo])
        self.last_reserve = np.zeros(len(self._reserve_dofs))
        self._reserve_pending = self._reserve_used = False
        self._jrf_adr = int(i.jrf_sensor_adr[0])  # the reward reads the 3 x 3 JRF sensor values in one block
        if not np.array_equal(i.jrf_sensor_adr, self._jrf_adr + 3 * np.arange(3)):  # pragma: no cover
            raise RuntimeError("the joint reaction force sensors must be contiguous in sensordata")
        self._u = np.zeros(self.sim.model.nu)
        d = self.sim.data  # views of MuJoCo's arrays, fetched once (each attribute access builds a new one)
        self._views = (d.qpos, d.qvel, d.sensordata)
        self._steps = 0
        self._warnings_seen: tuple[int, ...] | None = None  # MuJoCo's warning counters at the last report
        # MuJoCo's warning counters as live views, fetched once (data.warning builds all of them anew, ~100 us); the
        # divergence ones (bad qpos, qvel, qacc: MuJoCo then resets the state itself) are read after every step (0.5 us)
        ws = self.sim.data.warning
        self._warning_stats = tuple(ws[i] for i in range(len(ws)))
        W = mujoco.mjtWarning
        self._divergence = tuple(self._warning_stats[int(w)] for w in (W.mjWARN_BADQPOS, W.mjWARN_BADQVEL, W.mjWARN_BADQACC))
        self._n_steps = int(round(self.task.duration_s / control_dt))
        self._precompute_reference()
        dev.attach(self)
        # the compiled step's view of MjData's buffer and the offsets of what it reads in it (None: Numba off)
        self._arena = kernels.arena(self.sim.data, _ARENA) if kernels.enabled() else None
        #: the compiled observation's inputs (:meth:`_compiled_observation`), None where the Python path runs
        self._compiled = self._compiled_observation()
        #: the compiled sensor step's maps (:meth:`_compiled_sensors`), None where ``sensor_values`` runs
        self._sense_map = self._compiled_sensors()
        #: the compiled action's inputs after the action (:meth:`_compiled_action`), None where the Python path runs
        self._compiled_apply = self._compiled_action()
        self._drives = hasattr(self.patient, "drive")  # it writes its excitations itself where it can
        self.patient_time_s = 0.0  # wall time spent in the patient model (reported by the benchmark)
        self.physics_time_s = 0.0  # wall time spent in the physics

    # ---------------------------------------------------------------- gym API
    @property
    def timestep_s(self) -> float:
        """The physics step [s]."""
        return float(self.sim.model.opt.timestep)

    @property
    def dt(self) -> float:
        """The control period [s]: the time one ``step`` advances (``n_substeps`` physics steps of ``timestep``)."""
        return self.control_dt

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Gymnasium's reset. ``options``: impairment parameters for this episode on (:data:`RESET_OPTIONS`); any
        other key is refused by name. The info has the same keys as ``step``'s (reward terms of the initial
        state, effort 0)."""
        if options is not None:
            if not isinstance(options, dict):
                raise ParameterError(f"options={options!r} must be a dict with keys among {list(self.RESET_OPTIONS)}")
            bad = sorted(set(options) - set(self.RESET_OPTIONS), key=str)
            if bad:
                raise ParameterError(f"options key {bad[0]!r} is not a reset option; valid keys: {list(self.RESET_OPTIONS)}")
        super().reset(seed=seed)
        rng, var = self.np_random, self.variability
        if self.recovery_range is not None:  # drawn first (as before variability existed: same seeds, same levels)
            self.set_recovery(float(rng.uniform(*self.recovery_range)))
        if var.impairment_ranges:
            self.set_impairment(**var.sample_impairment(rng))
        if var.draws_task:
            self.task = make_task(self._task_name, **{**self._task_kwargs, **var.sample_task(rng)})
            self.device.check_task(self.task)
            self._n_steps = int(round(self.task.duration_s / self.control_dt))
            self._precompute_reference()
        if options:
            self.set_impairment(**options)
        imp = self.impairment
        self.sim.apply_model_scales(imp.force_scale, imp.hypertonia)
        q0, qd0 = self.task.initial_state()
        if var.init_noise_rad:
            lo, hi = np.radians(np.array(ROM_DEG)).T
            q0 = np.clip(q0 + var.init_noise_rad * rng.standard_normal(3), lo, hi)
        self.sim.reset(q0, qd0)  # mj_resetData: MuJoCo's warning counters back to 0
        self._warnings_seen = None
        self.patient.reset(self._plan)
        self._steps = 0
        self.device.reset(self)
        self._u[:] = 0.0
        self.sim.set_excitations(self._u)
        self.last_reserve[:] = 0.0
        self._reserve_pending = self._reserve_used = False
        self.sensor_suite.seed(seed)
        self._sensed_at = -1
        if self._sensing:
            self._sense()
        obs, _, info = self._observe_and_reward([0.0])
        info["unstable"] = False
        info["outside_envelope"] = self._outside
        return obs, info

    def _precompute_reference(self) -> None:
        """Reference q, q', q'' on the control grid, long enough for the preview past the last step, and the
        observation's reference block (q_ref, qd_ref, previews) per step."""
        dt = self.control_dt
        self._preview_k = np.array([int(round(p / dt)) for p in self.preview_s], dtype=int)
        n = self._n_steps + 1 + (int(self._preview_k.max()) if len(self._preview_k) else 0)
        ref = self.task.reference(np.arange(n) * dt)
        self.ref_q, self.ref_qd, self.ref_qdd = ref.q, ref.qd, ref.qdd
        if getattr(self.patient, "plans", False):  # what the voluntary patient intends (exo_gym.patient.movement_plan)
            self._plan = movement_plan(ref.q, ref.qd, ref.qdd, dt)
        else:
            self._plan = (ref.q, ref.qd, ref.qdd)
        k = np.arange(self._n_steps + 1)
        blocks = [ref.q[k], ref.qd[k]] + [ref.q[k + p] for p in self._preview_k]
        rows = np.concatenate(blocks, axis=1)
        self._ref_rows = rows.tolist()
        self._ref_arr = np.ascontiguousarray(rows, dtype=np.float64)

    @property
    def control_step(self) -> int:
        """The index of the current control step (0 after ``reset``; the reference row the next ``step`` starts from)."""
        return self._steps

    def current_reference(self) -> Reference:
        """The reference at the current control step (q, q', q'' in rad, rad/s, rad/s^2)."""
        k = self._steps
        return Reference(self.ref_q[k], self.ref_qd[k], self.ref_qdd[k])

    def set_recovery(self, recovery: float) -> None:
        """Change the recovery level (takes effect immediately; use between episodes)."""
        self.set_impairment(recovery=recovery)

    def set_impairment(self, **changes: float) -> None:
        """Change impairment parameters (recovery, weakness, hypertonia, spasticity; checked by name). The
        model's force and stiffness scales follow at the next ``reset``."""
        self.impairment = replace(self.impairment, **changes)
        self.patient.imp = self.impairment

    def _check_action(self, action) -> list[float]:
        """The action as a list of floats in [-1, 1] (clipped); clear errors for a wrong shape, a non-real
        value or NaN/inf, and for a step after the episode ended."""
        if self._steps >= self._n_steps:
            raise ParameterError(
                f"step() after the episode ended (truncated at t={self._steps * self.control_dt:g} s); "
                "call reset() to start the next one"
            )
        if type(action) is np.ndarray and action.dtype.kind == "f" and action.shape == self._act_shape:
            a = action  # the common case, checked without copies
        else:
            try:
                raw = np.asarray(action)
                if np.iscomplexobj(raw) or raw.dtype.kind not in "biuf":
                    raise TypeError
                a = raw.astype(np.float64)
            except (TypeError, ValueError):
                raise ParameterError(f"action={action!r} must be real numbers, shape {self._act_shape}, in [-1, 1]") from None
            if a.shape != self._act_shape:
                raise ParameterError(f"action has shape {a.shape}; expected {self._act_shape} with values in [-1, 1]")
        vals = a.tolist()
        lo, hi, tot = min(vals), max(vals), sum(vals)
        if not (lo >= -1.0 and hi <= 1.0) or tot != tot:  # a NaN makes the sum NaN (NaN != NaN)
            if not np.all(np.isfinite(a)):
                raise ParameterError(f"action={vals!r} contains non-finite values; valid range is [-1, 1]")
            vals = [min(max(x, -1.0), 1.0) for x in vals]  # out-of-range but finite: saturate
        return vals

    def step(self, action):
        """Gymnasium's step, in three public parts (the step protocol that :class:`exo_gym.vector.ExoVectorEnv`
        drives, so that a vector of plants makes the same transitions as one env): :meth:`begin_step` (action,
        patient, device commands), :meth:`advance` (the physics), :meth:`end_step` (observation, reward, guard)."""
        used = self.begin_step(action)
        self.advance()
        return self.end_step(used)

    def advance(self) -> None:
        """The physics of one control step (the device's ``advance``), its wall time added to
        ``physics_time_s``: :meth:`step` and :class:`exo_gym.vector.ExoVectorEnv`'s threads both call it."""
        t0 = perf_counter()
        self.device.advance(self, self.n_substeps)
        self.physics_time_s += perf_counter() - t0

    def begin_step(self, action) -> list[float] | float:
        """The part of ``step`` before the physics: the action checked, the patient's excitations and the
        device's commands written to ``ctrl``, the reserves applied. Returns the effort term's input: what the
        actuators were given, or the effort itself where one compiled call applied the action
        (:func:`exo_gym.env.apply_action`). :class:`exo_gym.vector.ExoVectorEnv` runs it, the physics of all
        its plants in threads, then :meth:`end_step`: the same code as ``step``, so the same transitions."""
        sim, dev = self.sim, self.device
        d = sim.data
        ctrl_at = self._compiled_apply
        if (
            ctrl_at is not None
            and type(action) is np.ndarray
            and action.dtype in _COMPILED_DTYPES
            and action.shape == self._act_shape
            and self._steps < self._n_steps
        ):
            if self._is_device:  # the effort, or -1 (nothing written)
                used = apply_action(action, self._compiled[0], *ctrl_at)
            else:
                imp = self.impairment
                used = apply_joint(action, self._compiled[0], *ctrl_at, imp.u_max, imp.spasticity, imp.reflex_threshold)
            if used < 0.0:
                self._check_action(action)  # raises, naming the non-finite values
            vals = None
        else:
            vals = self._check_action(action)
        if self._is_device:
            t0 = perf_counter()
            k = self._steps
            if not self._drives or not self.patient.drive(k):  # drive: the excitations written to ctrl in one call
                self._excitation_into_ctrl(k)
            self.patient_time_s += perf_counter() - t0
            if vals is not None:
                used = dev.apply(self, vals)
        elif vals is not None:
            u = self._u
            a = np.array(vals)
            nm = self._nm
            umax = self.impairment.u_max
            reflex = self.stretch_reflex()
            voluntary = np.minimum(umax * 0.5 * (a[:nm] + 1.0), umax)
            u[:nm] = np.clip(voluntary + reflex, 0.0, 1.0)
            u[nm:] = 0.5 * (a[nm:] + 1.0)
            used = u.tolist()
            d.ctrl[:] = u
        if self._reserve_pending:  # reserve torques requested by the controller for this step only
            d.qfrc_applied[self._reserve_dofs] = self.last_reserve
        return used

    def end_step(self, used: list[float] | float):
        """The part of ``step`` after the physics: reserves cleared, observation, reward, instability check."""
        self._clear_reserves()
        self._steps += 1
        if self._sensing:
            self._sense()
        return self._close_step(*self._observe_and_reward(used), used)

    def _excitation_into_ctrl(self, k: int) -> None:
        """The patient's excitations of plan step ``k`` from its ``excitation`` (the Python path) into ``ctrl``."""
        self.sim.data.ctrl[self._act_muscle] = self.patient.excitation(
            Reference(self._plan[0][k], self._plan[1][k], self._plan[2][k]), k
        )

    def _clear_reserves(self) -> None:
        """After a step's physics: the reserve torques it applied are taken off; the step after clears their record."""
        if self._reserve_pending:
            self.sim.data.qfrc_applied[self._reserve_dofs] = 0.0
            self._reserve_pending = False
        elif self._reserve_used:
            self.last_reserve[:] = 0.0
            self._reserve_used = False

    def _close_step(self, obs, reward, info, used):
        """The end of every step: the instability and envelope flags, a restart from a sane state after a
        blow-up, the truncation."""
        sim, dev = self.sim, self.device
        d = sim.data
        # MuJoCo resets the state itself on NaN/huge values, and counts it (a reset in a step's first substep leaves the
        # time as if nothing happened, so the counters, not the time, tell); a finger faster than MAX_SPEED_RAD_S is
        # unphysical too. Either terminates the episode (Gymnasium's MujocoEnv: divergence is ``terminated``), from a
        # sane (rest) state, so the observation holds no NaN.
        c = self._divergence
        unstable = bool(c[0].number or c[1].number or c[2].number) or self._vmax > MAX_SPEED_RAD_S
        done = self._steps >= self._n_steps
        if unstable or done:  # MuJoCo's warnings, read from its counters after the step (never raised inside MuJoCo)
            where = f"t={self._steps * self.control_dt:g} s"
            self._warnings_seen = report_mujoco_warnings(self._warning_stats, self._warnings_seen, where)
        if unstable:
            sim.reset()  # mj_resetData: the counters back to 0
            self._warnings_seen = None
            dev.restart(self)
            d.time = self._steps * self.control_dt
            obs, reward, info = self._observe_and_reward(used)
        info["unstable"] = unstable
        info["outside_envelope"] = not unstable and self._outside
        return obs, reward, unstable, done and not unstable, info

    def _compiled_observation(self) -> tuple | None:
        """The inputs of :func:`exo_gym.env.observe_reward` (a view of MjData's buffer, the offsets and
        constants, the output row), or None where the Python path runs: Numba off, or a device whose
        ``observe`` is its own code (:meth:`Device.observe_spec`, checked against its observation blocks)."""
        spec = self.device.observe_spec(self) if self._arena is not None else None
        if spec is None:
            return None
        state, act = self._checked_observe_spec(spec)
        m = self.sim.model
        D, off = self._arena
        at = [off["qpos"] + i if i < m.nq else off["qvel"] + i - m.nq for i in self._fin_idx + list(state)]
        ints = [len(at), len(act), off["sensordata"] + self._jrf_adr, off["qvel"], m.nv]
        I = np.array(ints + at + [off["actuator_force"] + a for a, _ in act], dtype=np.int64)
        F = np.array([x for lo_hi in self._envelope for x in lo_hi] + [ENVELOPE_SPEED_RAD_S] + [k for _, k in act])
        assert len(ints) == OBS_HEADER and len(F) == OBS_FLOATS + len(act)
        return D, I, F, np.zeros(7)

    def _checked_observe_spec(self, spec) -> tuple[list[int], list[tuple[int, float]]]:
        """A device's :meth:`Device.observe_spec` as (state indices, (actuator, scale) pairs), refused by name
        unless it fills the device's observation blocks with indices inside qpos + qvel and the actuators and
        finite scales (the compiled observation reads MuJoCo's buffer at these indices unchecked)."""
        m, dev = self.sim.model, self.device
        n_state, n_act = sum(b.size for b in dev.state_blocks), sum(b.size for b in dev.actuator_blocks)
        try:
            state, act = spec
            state = [int(i) for i in state]
            act = [(int(a), float(k)) for a, k in act]
        except (TypeError, ValueError):
            raise ParameterError(
                f"{type(dev).__name__}.observe_spec returned {spec!r}; expected (state indices, [(actuator index, scale), ...])"
            ) from None
        if (
            len(state) != n_state
            or len(act) != n_act
            or any(not 0 <= i < m.nq + m.nv for i in state)
            or any(not 0 <= a < m.nu or not math.isfinite(k) for a, k in act)
        ):
            raise ParameterError(
                f"{type(dev).__name__}.observe_spec returned {spec!r}; expected {n_state} indices in "
                f"[0, {m.nq + m.nv}) (qpos + qvel) and {n_act} (actuator in [0, {m.nu}), finite scale) pairs, "
                "as its state_blocks and actuator_blocks declare"
            )
        return state, act

    def _compiled_action(self) -> tuple | None:
        """The arguments after the action of the compiled action: device control, the offsets of the device
        actuators' ``ctrl`` that ``Device.apply`` writes (:func:`exo_gym.env.apply_action`); joint control,
        every actuator's ``ctrl``, the muscles' velocities and optimal lengths (:func:`exo_gym.env.apply_joint`).
        None where the Python path runs: Numba off, a device whose ``apply`` or ``effort`` is its own code,
        actuators out of the action's order."""
        if self._compiled is None:
            return None
        dev, i, off = self.device, self.sim.idx, self._arena[1]
        if self._is_device:
            if type(dev).apply is not Device.apply or type(dev).effort is not Device.effort:
                return None
            return (np.array([off["ctrl"] + int(a) for a in dev._act], dtype=np.int64),)
        n_act = self._act_shape[0]
        if not np.array_equal(i.act_muscle, np.arange(self._nm)) or self.sim.model.nu != n_act:
            return None
        return (
            np.arange(n_act, dtype=np.int64) + off["ctrl"],
            np.arange(self._nm, dtype=np.int64) + off["actuator_velocity"],
            np.ascontiguousarray(self.sim.optimal_lengths, dtype=np.float64),
        )

    def _observe_and_reward(self, used: list[float]) -> tuple[np.ndarray, float, dict]:
        """Observation, reward and its terms: the state's part in one compiled call (:func:`exo_gym.env.observe_reward`)
        or, without it, in one pass over Python floats (cheaper than numpy for the handful of numbers involved);
        both give the same values (``tests/test_kernels.py``). This is most of the env's overhead over physics."""
        if self._compiled is not None:
            D, I, F, S = self._compiled
            obs = observe_reward(D, self._ref_arr, self._steps, I, F, self.impairment.recovery, S)
            e0, e1, e2_, e2, jrf_mean, self._vmax, outside = S.tolist()
            self._outside = outside != 0.0
        else:
            qpos, qvel, sensordata = self._views
            qv = qvel.tolist()
            s = qpos.tolist() + qv
            st = [s[i] for i in self._fin_idx]
            t = sum(qv)
            self._vmax = max(max(qv), -min(qv)) if t == t else math.inf  # a NaN: infinitely fast, as compiled
            ref = self._ref_rows[self._steps]
            dev_state, dev_act = self.device.observe(self, s)
            obs = np.array(st + dev_state + ref + dev_act + [self.impairment.recovery], dtype=np.float32)
            self._outside = self.outside_envelope(st)
            e0, e1, e2_ = st[0] - ref[0], st[1] - ref[1], st[2] - ref[2]
            e2 = (e0 * e0 + e1 * e1 + e2_ * e2_) / 3.0
            f = sensordata.tolist()
            a = self._jrf_adr
            jrf_mean = (
                math.sqrt(f[a] ** 2 + f[a + 1] ** 2 + f[a + 2] ** 2)
                + math.sqrt(f[a + 3] ** 2 + f[a + 4] ** 2 + f[a + 5] ** 2)
                + math.sqrt(f[a + 6] ** 2 + f[a + 7] ** 2 + f[a + 8] ** 2)
            ) / 3.0
        return self._reward_and_info(obs, e0, e1, e2_, e2, jrf_mean, used)

    def _reward_and_info(self, obs, e0, e1, e2_, e2, jrf_mean, used):
        """The sensor noise on the observation, the reward and its info dict from the state's terms (the finger's
        errors, their mean square, the mean joint reaction force) and the effort term's input."""
        if self._device_obs:
            obs = np.empty(self._obs_shape, dtype=np.float32)
            n = self.sensor_suite.n
            obs[:n] = self.sensor_suite.readings
            obs[n:] = self._ref_arr[self._steps]
        elif self._sensor_noise:
            obs[:6] += self.variability.sensor_noise(self.np_random)
        if used.__class__ is float:  # the compiled action's effort
            effort = used
        else:
            effort = self.device.effort(self, used) if self._is_device else mean_square(used)
        r_track, r_eff, r_jrf = reward_terms(self.w, e2, effort, jrf_mean)  # exo_gym.reward.TERMS
        info = {
            "time": self._steps * self.control_dt,
            "reward_tracking": r_track,
            "reward_effort": r_eff,
            "reward_jrf": r_jrf,
            "tracking_error_deg": math.degrees(math.sqrt(e2)),
            "jrf_mean_n": jrf_mean,
            "joint_error_rad": (e0, e1, e2_),  # MCP, PIP, DIP: q - q_ref
            "effort": effort,
            "recovery": self.impairment.recovery,
        }
        reward = r_track + r_eff + r_jrf
        if self._has_extra:
            terms, signals = self.device.extra(self)
            for v in terms.values():
                reward += v
            info.update(terms)
            info.update(signals)
        return obs, reward, info

    def outside_envelope(self, state) -> bool:
        """Whether finger state (q MCP, PIP, DIP [rad], then q' [rad/s]) is outside the physiological envelope
        (a joint faster than ``ENVELOPE_SPEED_RAD_S`` or ``ENVELOPE_MARGIN_DEG`` past its range of motion)."""
        (l0, h0), (l1, h1), (l2, h2) = self._envelope  # plain float comparisons: this runs every step
        v = ENVELOPE_SPEED_RAD_S
        return not (
            l0 <= state[0] <= h0
            and l1 <= state[1] <= h1
            and l2 <= state[2] <= h2
            and -v <= state[3] <= v
            and -v <= state[4] <= v
            and -v <= state[5] <= v
        )

    # ---------------------------------------------------------------- sensors and the device's view
    def _sensor_specs(self, overrides, emg_muscles, lay) -> tuple:
        """The device's sensors, EMG of ``emg_muscles`` (patient muscles, by name) where asked, with the env
        keyword ``sensors``' changes (:func:`exo_gym.sensors.configure`)."""
        specs = tuple(self.device.sensors())
        if isinstance(emg_muscles, str) or not isinstance(emg_muscles, (tuple, list)):
            raise ParameterError(f"emg_muscles={emg_muscles!r} must be a list of muscle names among {list(lay.muscles)}")
        emg = tuple(emg_muscles)
        bad = [m for m in emg if m not in lay.muscles]
        if bad or len(set(emg)) != len(emg):
            raise ParameterError(
                f"emg_muscles={list(emg)!r}: {bad[0] if bad else 'a repeated name'!r} is not one of this hand's muscles "
                f"({', '.join(lay.muscles)}), each at most once"
            )
        self._emg_act = np.array(
            [self.sim.model.actuator_actadr[self.sim.idx.act_muscle[lay.muscles.index(m)]] for m in emg], dtype=int
        )
        if emg:
            specs += (emg_spec(emg),)
        kept = configure(specs, overrides)
        self._has_emg = bool(emg) and any(sp.name == "emg" for sp in kept)
        # the channels of the removed sensors (sensors={name: False}) are dropped from the true values
        names = {sp.name for sp in kept}
        at, keep = 0, []
        for sp in specs:
            if sp.name in names:
                keep.extend(range(at, at + sp.size))
            at += sp.size
        self._sensor_keep = None if len(keep) == at else np.array(keep, dtype=int)
        return kept

    def _sensor_true(self) -> np.ndarray:
        """The sensors' true values now: the device's, then the EMG envelopes (the muscles' activations)."""
        x = self.device.sensor_values(self)
        if self._has_emg or self._sensor_keep is not None:
            x = np.concatenate([x, self.sim.data.act[self._emg_act]])
            if self._sensor_keep is not None:
                x = x[self._sensor_keep]
        return x

    def _compiled_sensors(self) -> tuple | None:
        """(MuJoCo's buffer, index and coefficient arrays) of the true sensor values (:meth:`Device.sensor_map`,
        the EMG channels' activations, the removed sensors dropped), for :meth:`SensorSuite.update_mapped`; None
        where Numba is off or the device has no map."""
        if self._arena is None or not self.sensor_suite.n:
            return None
        rows = self.device.sensor_map(self)
        if rows is None:
            return None
        rows = list(rows) + [[("act", int(a), 1.0)] for a in self._emg_act]
        if self._sensor_keep is not None:
            rows = [rows[i] for i in self._sensor_keep]
        D, off = self._arena
        width = max(len(r) for r in rows)
        idx = np.full((len(rows), width), -1, dtype=np.int64)
        coef = np.zeros((len(rows), width))
        sizes = {"qpos": self.sim.model.nq, "actuator_force": self.sim.model.nu, "act": self.sim.model.na}
        for c, row in enumerate(rows):
            for j, (field, i, k) in enumerate(row):
                if field not in sizes or not 0 <= int(i) < sizes[field]:
                    raise ParameterError(
                        f"{type(self.device).__name__}.sensor_map: ({field!r}, {i!r}) is not an entry of qpos, actuator_force or act"
                    )
                idx[c, j], coef[c, j] = off[field] + int(i), float(k)
        return D, idx, coef

    def _sense(self) -> None:
        """The sensors read once per control step (at reset: their first sample fills the latency buffer)."""
        if self._sensed_at == self._steps:
            return
        if self._sensed_at < 0 or self._steps == 0:
            self.sensor_suite.reset(self._sensor_true())
        elif self._sense_map is not None:
            self.sensor_suite.update_mapped(*self._sense_map)
        else:
            self.sensor_suite.update(self._sensor_true())
        self._sensed_at = self._steps

    def observation_shape(self, kind: str) -> tuple[int]:
        """The shape of observation ``kind`` ("device" or "state") of this env, whichever it observes."""
        check_choice("observation", kind, OBSERVATIONS)
        return (sum(b.size for b in self.observation_blocks[kind]),)

    def state_observation(self) -> np.ndarray:
        """The full-state observation (``observation="state"``'s blocks, without its optional noise) now, whatever
        this env observes: what an analysis controller trained on that observation reads."""
        qpos, qvel = self._views[0], self._views[1]
        s = qpos.tolist() + qvel.tolist()
        st = [s[i] for i in self._fin_idx]
        dev_state, dev_act = self.device.observe(self, s)
        ref = self._ref_rows[self._steps]
        return np.array(st + dev_state + ref + dev_act + [self.impairment.recovery], dtype=np.float32)

    def start_sensing(self) -> None:
        """Turn the sensors on (a controller asked for them; they read nothing while no one does): their first
        sample is the state now."""
        if not self._sensing:
            self._sensing = True
            self._sense()

    def sensor_readings(self) -> dict[str, np.ndarray]:
        """The sensors' latest readings by name (sensing starts now if it was off)."""
        self.start_sensing()
        return self.sensor_suite.as_dict()

    @property
    def device_view(self):
        """The device's view (:class:`exo_gym.view.DeviceView`) a deployable controller gets; asking for it turns
        the sensors on (they cost nothing while no one reads them)."""
        if self._device_view is None:
            from exo_gym.view import DeviceView

            self._device_view = DeviceView(self)
        self.start_sensing()
        return self._device_view

    def nominal_sim(self) -> Sim:
        """A Sim of the nominal hand (``nominal_subject``) wearing a copy of this device, unimpaired: the model a
        deployable controller may simulate (its own MjData)."""
        finger, timestep, muscle_paths, hand, muscles = self._build_args
        return Sim(built_model(self.nominal_subject, finger, self.device.copy(), timestep, muscle_paths, hand, muscles))

    # ---------------------------------------------------------------- helpers for controllers
    def stretch_reflex(self) -> np.ndarray:
        """The involuntary excitation the spastic muscles get this step (added to any voluntary drive)."""
        return self.impairment.reflex(self.sim.muscle_velocities(), self.sim.optimal_lengths)

    def action_from_excitations(self, u: np.ndarray) -> np.ndarray:
        """The action that makes ``step`` apply excitations ``u`` (inverse of its mapping): the device
        actuators' excitations in device control; muscles (scaled by u_max), then the device's, in joint
        control."""
        u = np.asarray(u, dtype=np.float64)
        if self._is_device:
            return (2.0 * u - 1.0).astype(np.float32)
        a = 2.0 * u - 1.0
        umax = self.impairment.u_max
        nm = self._nm
        a[:nm] = 2.0 * u[:nm] / umax - 1.0 if umax > 0 else -1.0
        return np.minimum(np.maximum(a, -1.0), 1.0).astype(np.float32)

    def passive_action(self) -> np.ndarray:
        """The action of a passive device (controller ``none``): the device's own in device control; zero
        excitation on every actuator in joint control."""
        if self._is_device:
            return self.device.passive_action(self)
        return -np.ones(self._act_shape, dtype=np.float32)

    def controller_entries(self) -> dict:
        """Controllers this env's device brings for generic names (e.g. the linkage's own ``pid``)."""
        return self.device.controllers()

    def set_reserves(self, torques_nm) -> None:
        """Ideal reserve torques [N m] at MCP, PIP, DIP and the device's link joints (serial: the three exo
        pivots), applied during the next ``step`` only (CMC-style controllers use them, penalised, where the
        actuators fall short; they are recorded by ``rollout`` and reported by ``evaluate``)."""
        t = np.asarray(torques_nm, dtype=np.float64)
        if t.shape != self.last_reserve.shape or not np.all(np.isfinite(t)):
            raise ParameterError(f"reserve torques={t.tolist()!r} must be {self.last_reserve.shape[0]} finite values in N m")
        self.last_reserve[:] = t
        self._reserve_pending = self._reserve_used = True

    @property
    def u_max(self) -> float:
        return self.impairment.u_max

    @property
    def max_tension_n(self) -> np.ndarray:
        """Tension limits of the device's actuators [N]."""
        return self.sim.max_force_n[self.layout.device_slice]

    # ---------------------------------------------------------------- rendering
    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            h, w = self._size
            try:
                self._renderer = mujoco.Renderer(self.sim.model, height=h, width=w)
            except Exception as e:
                raise RuntimeError(
                    f"rendering needs an OpenGL context and none could be made ({type(e).__name__}: {e}); on a machine "
                    f"without a display set MUJOCO_GL=egl (or osmesa) before mujoco is first imported "
                    f"(MUJOCO_GL is {os.environ.get('MUJOCO_GL')!r} now)"
                ) from None
        self._renderer.update_scene(self.sim.data, camera="side")
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def make_env(**kwargs) -> ExoEnv:
    """The registry's entry point (``envs/*.yaml``): :class:`ExoEnv` with these keywords. A function, so that
    ``gymnasium.make`` passes ``render_mode`` on untouched and the env refuses a bad one by name."""
    return ExoEnv(**kwargs)


# ----------------------------------------------------------------------------------------------------
# The env's compiled kernels: the action written to ``ctrl``, the observation and the reward's state terms, at the
# offsets ExoEnv packs (``_compiled_observation``, ``_compiled_action``)

#: the layout of :func:`observe_reward`'s integer parameters: (state count, actuator-block count, offset of the
#: joint reaction force sensors, offset of qvel, nv), then the state's offsets, then the actuator forces' offsets
OBS_HEADER = 5


#: :func:`observe_reward`'s float parameters: the envelope's bounds (q lo, hi per finger joint), its speed
#: bound, then the actuator blocks' scales
OBS_FLOATS = 7


@jit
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


@jit
def apply_action(a, D, ctrl_at):
    """Device control's action ``a`` (clipped to [-1, 1]) as excitations (a + 1) / 2 into ``D`` (a view of
    MjData's buffer, :func:`arena`) at the offsets ``ctrl_at`` of the device's actuators in ``ctrl``
    (:meth:`exo_gym.devices.Device.apply`); returns their mean square (the effort term,
    :func:`exo_gym.devices.mean_square`), or -1.0, having written nothing, if ``a`` holds a NaN or an infinity."""
    if not finite(a):
        return -1.0
    s = 0.0
    n = ctrl_at.shape[0]
    for i in range(n):
        u = 0.5 * min(max(float(a[i]), -1.0), 1.0) + 0.5
        D[ctrl_at[i]] = u
        s += u * u
    return s / n if n else 0.0


@jit
def apply_joint(a, D, ctrl_at, vel_at, L0, umax, spasticity, threshold):
    """Joint control's action ``a`` (clipped to [-1, 1]) into ``ctrl`` (offsets ``ctrl_at`` in ``D``, a view
    of MjData's buffer, every actuator in order): the muscles (the first ``L0.shape[0]``) get
    min(u_max (a + 1) / 2, u_max) plus the stretch reflex spasticity max(v / L0 - threshold, 0) (v their
    lengthening velocities, at ``vel_at``), clipped to [0, 1]; the device's actuators (a + 1) / 2, as
    :meth:`exo_gym.env.ExoEnv.begin_step`'s Python path. Returns the mean square of what went to ``ctrl``
    (the effort term), or -1.0, having written nothing, if ``a`` holds a NaN or an infinity."""
    if not finite(a):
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
