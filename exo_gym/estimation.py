"""State estimation from the device's sensors: the finger's angles and velocities.

Two estimators:

* :class:`ModelObserver`, the deployable ``pid``'s and ``cmc``'s: the controller's nominal model simulated over each
  control period with the excitations that were applied, corrected by the link encoders (a Luenberger observer;
  its docstring and :data:`OBSERVER_ALPHA` have the gains and what they were measured to do). The links' deflection
  on their straps comes from the model, so the estimate is the finger's, not the links'.
* :class:`AlphaBetaFilter`, per channel, where a reading is a direct measure of the angle wanted (the linkage's
  ``pid`` on its hinge encoder): the steady-state Kalman filter of a constant-velocity model with white
  acceleration noise (Kalata 1984, "The tracking index: a generalized parameter for alpha-beta and
  alpha-beta-gamma target trackers", IEEE Trans. Aerosp. Electron. Syst. 20:174). With measurement noise s.d.
  sigma_v, acceleration s.d. sigma_a and period T, the tracking index is lambda = sigma_a T^2 / sigma_v and

      r     = (4 + lambda - sqrt(8 lambda + lambda^2)) / 4
      alpha = 1 - r^2,      beta = 2 (2 - alpha) - 4 sqrt(1 - alpha)

      predict   x- = x + T v
      correct   x  = x- + alpha (z - x-),    v = v + beta / T (z - x-)

  The measurement's s.d. includes its quantisation (resolution / sqrt(12)); a reading ``latency_steps`` old is
  extrapolated to now with the estimated velocity (x + latency T v). sigma_a = 20 rad/s^2 [OWN]: the sinusoid's
  peak acceleration is ~7 rad/s^2 (40 deg at 0.5 Hz), a step response's first 50 ms reach tens of rad/s^2.

Measured while choosing (not kept): the serial device's link encoders through an alpha-beta filter, the links
taken as rigid or deflected by a static strap compliance, gave the deployable cmc 18-35 deg RMSE per joint at
recovery 0.85; the observer gives its QP the finger within 0.2 deg (``tests/test_sensors.py``).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from exo_gym.errors import check_range
from exo_gym.sensors import MapReader, channel_slice

#: the process noise: white acceleration of the finger joints, s.d. [rad/s^2] [OWN] (see the module docstring)
ACCEL_SD_RAD_S2 = 20.0
#: the floor of the measurement s.d. [rad]: a noise-free sensor would make the filter differentiate raw
#: differences (alpha = 1, beta = 2: the stability boundary)
MIN_MEAS_SD = 1e-5


def alpha_beta_gains(meas_sd: float, accel_sd: float, dt: float) -> tuple[float, float]:
    """Kalata's steady-state (alpha, beta) for measurement s.d. ``meas_sd``, acceleration s.d. ``accel_sd`` and
    period ``dt``."""
    lam = accel_sd * dt * dt / max(meas_sd, MIN_MEAS_SD)
    r = (4.0 + lam - math.sqrt(8.0 * lam + lam * lam)) / 4.0
    alpha = 1.0 - r * r
    beta = 2.0 * (2.0 - alpha) - 4.0 * math.sqrt(max(1.0 - alpha, 0.0))
    return alpha, beta


class AlphaBetaFilter:
    """Angle and velocity per channel from noisy, quantised, delayed angle readings (see the module docstring)."""

    def __init__(
        self, dt: float, meas_sd: float, resolution: float = 0.0, latency_steps: int = 0, accel_sd: float = ACCEL_SD_RAD_S2
    ):
        self.dt = check_range("dt", dt, 0.0, 10.0, lo_open=True)
        sd = math.sqrt(float(meas_sd) ** 2 + float(resolution) ** 2 / 12.0)
        self.alpha, self.beta = alpha_beta_gains(sd, check_range("accel_sd", accel_sd, 0.0, 1e6, lo_open=True), self.dt)
        self.latency = int(latency_steps)
        self.x = np.zeros(0)
        self.v = np.zeros(0)

    @classmethod
    def for_sensor(cls, spec, dt: float, **kw) -> AlphaBetaFilter:
        """A filter tuned to a sensor's error model (:class:`exo_gym.sensors.SensorSpec`)."""
        return cls(dt, spec.noise_sd, spec.resolution, spec.latency_steps, **kw)

    def reset(self, z) -> tuple[np.ndarray, np.ndarray]:
        """Start at reading ``z``, at rest."""
        self.x = np.array(z, dtype=float)
        self.v = np.zeros_like(self.x)
        return self.x.copy(), self.v.copy()

    def update(self, z) -> tuple[np.ndarray, np.ndarray]:
        """One period later, reading ``z``: the (angle, velocity) estimate now (extrapolated over the latency)."""
        z = np.asarray(z, dtype=float)
        xp = self.x + self.dt * self.v
        e = z - xp
        self.x = xp + self.alpha * e
        self.v = self.v + (self.beta / self.dt) * e
        return self.x + (self.latency * self.dt) * self.v, self.v.copy()


#: The model observer's gains on the link-angle innovation [OWN, measured]. With perfect sensors any gains in
#: 0.2-1.0 track alike (the model carries the dynamics); the encoders' noise (0.05 deg) is what they trade against.
#: Measured on seed 0 (mean RMSE over MCP/PIP/DIP [deg] / sign changes of the MCP reaction force in an episode, a
#: chatter count; deployable cmc): gains (0.6, 0.2) Sinusoid-v0 recovery 0.15: 8.32 / 48, 0.85: 3.56 / 47,
#: StepHold-v0 recovery 0: 5.91 / 103, OpenClose-v0 recovery 0.5: 4.94 / 142; (0.4, 0.08): 8.11 / 30, 3.23 / 41,
#: 5.91 / 41, 4.72 / 65; (0.2, 0.02): 8.00 / 28, 3.56 / 37, 5.91 / 15, 4.82 / 36 (pid there 4.42 deg at 0.85, 3.75
#: with (0.4, 0.08)). (0.4, 0.08) is the default; noise-free sensors cut the chatter count to 9 (StepHold-v0).
OBSERVER_ALPHA, OBSERVER_BETA = 0.4, 0.08


class ModelObserver:
    """The state of the finger and the device's links from the device's own model and sensors: a Luenberger
    observer on the nominal model (``view.nominal.sim``).

    Each control step it **predicts** by simulating the nominal model over the period (``mj_step`` at the plant's
    physics step) with the excitations that were applied: its own commands on the device's actuators, and on
    the muscles a nominal patient's (the voluntary patient model at ``recovery_estimate``, following the same
    reference), then **corrects** with the link encoders: the innovation nu = y - h(x), h = the encoder angles of
    the model's state (the device's kinematics, :meth:`exo_gym.devices.Device.sensor_values`' link part), goes
    to the finger's angles (alpha nu) and velocities (beta nu / T). The links' deflection on their straps is the
    model's (the device knows its own straps and cables; it cannot measure them), so the split between finger
    angle and cuff deflection comes from the simulation, with the stops and the strap geometry. Where the
    device carries EMG (``emg_muscles``), those muscles' activations are set to the envelopes.

    Default ``recovery_estimate`` 0 [measured]: the observer (and the controller on it) assumes the patient adds
    nothing. Overestimating the patient is what hurts: the deployable cmc with estimate 0.15 at a true recovery 0
    tracks Sinusoid-v0's PIP at 42 deg RMS, with estimate 0 at 14 deg (the reserve-free optimum); underestimating
    costs less (estimate 0 at true 0.85: 3.7 / 2.0 / 5.0 deg against 3.7 / 1.4 / 1.7 with the true value).
    """

    @staticmethod
    def check_args(recovery_estimate=0.0, patient="voluntary", alpha=OBSERVER_ALPHA, beta=OBSERVER_BETA) -> dict:
        """The observer's parameters checked by name (a controller checks them when it is built)."""
        from exo_gym.errors import ParameterError
        from exo_gym.patient import PATIENTS

        if patient not in PATIENTS:
            raise ParameterError(f"patient={patient!r} is unknown; valid values are {', '.join(map(repr, PATIENTS))}")
        return dict(
            recovery_estimate=check_range("recovery_estimate", recovery_estimate, 0.0, 1.0),
            patient=patient,
            alpha=check_range("observer_alpha", alpha, 0.0, 1.0, lo_open=True),
            beta=check_range("observer_beta", beta, 0.0, 2.0),
        )

    def __init__(
        self,
        view,
        recovery_estimate: float = 0.0,
        patient: str = "voluntary",
        alpha: float = OBSERVER_ALPHA,
        beta: float = OBSERVER_BETA,
    ):
        from exo_gym.errors import ParameterError
        from exo_gym.impairment import Impairment
        from exo_gym.patient import PATIENTS, movement_plan

        a = self.check_args(recovery_estimate, patient, alpha, beta)
        self.view = view
        self.sim = sim = view.nominal.new_sim()
        # its own model copy: no sensors to compute (the joint reaction forces are the plant's business)
        sim.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        self.alpha, self.beta, self.recovery_estimate = a["alpha"], a["beta"], a["recovery_estimate"]
        names = [s.name for s in view.sensors]
        if "link_angle" not in names:
            raise ParameterError(
                f"device={view.device.name!r} has no link_angle sensor (sensors: {', '.join(names) or 'none'}): the observer "
                "has no measurement of the finger to correct its model with"
            )
        self.impairment = Impairment(recovery=self.recovery_estimate)
        self._silent = self.recovery_estimate == 0.0 and self.impairment.spasticity == 0.0
        self.patient = PATIENTS[patient](sim, self.impairment)
        dt = view.control_dt
        plan = movement_plan(view.ref_q, view.ref_qd, view.ref_qdd, dt) if getattr(self.patient, "plans", False) else None
        self.plan = plan if plan is not None else (view.ref_q, view.ref_qd, view.ref_qdd)
        self.patient.reset(self.plan)
        m = sim.model
        self.n_sub = max(int(round(dt / m.opt.timestep)), 1)
        self.dt = dt
        i = sim.idx
        self._qf, self._df = i.qpos_fin, i.dof_fin
        # MjData's arrays as views and the indices as plain ints, fetched once (this runs every control step)
        d = sim.data
        self._v = (d.qpos, d.qvel, d.act, d.ctrl)
        self._fin_at = [int(x) for x in i.qpos_fin]
        self._dof_at = [int(x) for x in i.dof_fin]
        self._mus_ctrl = [int(x) for x in i.act_muscle]
        self._dev_ctrl = [int(x) for x in i.act_exo]
        self._link = view.sensor_slice("link_angle")
        # what the encoders would read of the model's state: the device's own sensor map, on the model's MjData
        rows = view.device.sensor_map(view)
        if rows is None:
            raise ParameterError(
                f"device={view.device.name!r} declares no sensor_map: the observer cannot predict its link_angle readings"
            )
        self._encoders = MapReader(rows[channel_slice(view.device.sensors(), "link_angle")], d)
        emg = next((s for s in view.sensors if s.name == "emg"), None)
        muscles = sim.layout.muscles
        self._emg = (
            (np.array([m.actuator_actadr[i.act_muscle[muscles.index(c)]] for c in emg.channels], dtype=int))
            if emg is not None
            else None
        )
        self.innovation = np.zeros(3)

    def reset(self) -> None:
        """The model at rest at the finger angles the encoders read (the links aligned), the muscles relaxed."""
        sim = self.sim
        sim.reset(self.view.reading("link_angle"))
        self.patient.reset(self.plan)
        mujoco.mj_forward(sim.model, sim.data)

    def update(self) -> None:
        """A control step later: predict over the period, correct with the encoders (and EMG)."""
        mujoco.mj_step(self.sim.model, self.sim.data, nstep=self.n_sub)
        y = self.view.readings_now()[self._link]
        nu = (y - self._encoders()).tolist()
        qpos, qvel, act, _ = self._v
        ka, kb = self.alpha, self.beta / self.dt
        for j, (i, v) in enumerate(zip(self._fin_at, self._dof_at)):
            qpos[i] += ka * nu[j]
            qvel[v] += kb * nu[j]
        self.innovation = np.array(nu)
        if self._emg is not None:
            act[self._emg] = np.clip(self.view.reading("emg"), 0.0, 1.0)

    def command(self, k: int, device_excitation) -> None:
        """After the controller acted at step ``k`` (the model forward at the estimate): the excitations the next
        prediction holds, the device's commanded ones and the nominal patient's."""
        from exo_gym.tasks import Reference

        ctrl = self._v[3]
        if self._silent:  # a nominal patient with no voluntary drive and no reflex: no excitation to compute
            for i in self._mus_ctrl:
                ctrl[i] = 0.0
        else:
            P = self.plan
            kk = min(max(int(k), 0), len(P[0]) - 1)
            u = np.clip(self.patient.excitation(Reference(P[0][kk], P[1][kk], P[2][kk]), kk), 0.0, 1.0)
            for i, x in zip(self._mus_ctrl, u.tolist()):
                ctrl[i] = x
        for i, x in zip(self._dev_ctrl, np.asarray(device_excitation, dtype=float).tolist()):
            ctrl[i] = min(max(x, 0.0), 1.0)

    def rebind(self, view) -> None:
        """The same observer (its model and MjData kept: building them costs ~10 ms) for a new episode of ``view``'s
        env: the reference may have changed, so the nominal patient's plan is made again."""
        from exo_gym.patient import movement_plan

        self.view = view
        plan = movement_plan(view.ref_q, view.ref_qd, view.ref_qdd, self.dt) if getattr(self.patient, "plans", False) else None
        self.plan = plan if plan is not None else (view.ref_q, view.ref_qd, view.ref_qdd)

    @property
    def finger_state(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.sim.data
        return d.qpos[self._qf].copy(), d.qvel[self._df].copy()
