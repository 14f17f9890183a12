"""PID on the finger joints, with the joint-torque demand allocated to the antagonistic exotendons.

(A device may bring its own ``pid``: seed 001's linkage does, :class:`exo_gym.linkage.control.LinkagePID`.)

    tau = Kp e + Ki int(e) + Kd (q'_ref - q'),        e = q_ref - q        (per joint, N m)
    u   = argmin ||R_exo T_max u - tau||^2 + lam ||u||^2,  0 <= u <= 1      (TFD, TFP, TE excitations)

R_exo are the exotendons' moment arms about the finger joints from MuJoCo at the current state (TFD and
TFP flex, TE extends), so tensions stay non-negative: flexion demand goes to TFD/TFP, extension to TE. It
runs on any device whose actuators are tendons with tension = limit x activation (``tendon_actuation``);
``env.layout`` names which actuators are the muscles and which the device's.
lam = 1e-3 (N m)^2 penalises antagonistic co-contraction of TFD against TE, which the three-cable
device would otherwise use to shape the torque pattern (measured at recovery 0: JRF RMS 20 -> 17 N at the
MCP, tracking unchanged to 0.01 deg). In joint-control environments the same allocation runs over all
actuators (muscles capped at u_max; with ``device="none"``, the four muscles alone).

Gains [OWN, checked by ``exo-gym evaluate``]: Kp = 2.0 N m/rad, Ki = 4.0 N m/(rad s), Kd = 0.01 N m s/rad at
every joint. With the finger's damping b = 0.05 / 0.03 / 0.02 N m s/rad and a 10 ms control period, a
sampled loop stays stable only for Kd < b and Kp < 2 b / dt (4 N m/rad at the DIP), which caps the gains;
Ki removes the steady error against the springs and passive stiffness within ~0.5 s (Ki/Kp = 2 1/s), and
anti-windup clamps the integral term to +/-0.1 N m. Raising Kp to 4 or Ki to 15 changes the recovery-0
RMSE by < 0.7 deg (MCP / PIP / DIP 12.1 / 5.6 / 5.9 at Kp 4): the residual error is the device's authority (TE extends all three joints at once, TFP
flexes only the MCP), not the gains. Measured on the sinusoid, RMSE MCP / PIP / DIP: 12.3 / 5.5 / 5.3 deg
at recovery 0, 0.8 / 0.7 / 0.8 deg at recovery 0.5.
"""

from __future__ import annotations

import mujoco
import numpy as np

from exo_gym.controllers.base import require_tendon_actuation
from exo_gym.estimation import OBSERVER_ALPHA, OBSERVER_BETA, ModelObserver
from exo_gym.static_opt import WarmBoxLsq
from exo_gym.view import DeviceView


class PIDController:
    """Deployable on the device's view: the finger state from :class:`~exo_gym.estimation.ModelObserver` (the
    nominal model corrected by the link encoders; ``recovery_estimate`` its nominal patient's, default 0), the
    moment arms from the observer's model. Given the env (joint control, an analysis), it reads the plant."""

    name = "pid"

    def __init__(
        self,
        kp: float = 2.0,
        ki: float = 4.0,
        kd: float = 0.01,
        i_limit: float = 0.1,
        lam: float = 1e-3,
        recovery_estimate: float = 0.0,
        observer_alpha: float = OBSERVER_ALPHA,
        observer_beta: float = OBSERVER_BETA,
    ):
        self.kp, self.ki, self.kd = kp, ki, kd
        self.i_limit = i_limit
        self.lam = lam
        self._integral = np.zeros(0)
        self._lsq = WarmBoxLsq()
        self._observer_args = ModelObserver.check_args(recovery_estimate, "voluntary", observer_alpha, observer_beta)
        self.observer = None

    def reset(self, env) -> None:
        require_tendon_actuation(self.name, env)
        self.env = env
        self._dt = env.control_dt
        self._lsq.reset()
        if isinstance(env, DeviceView):  # the device's view: its own model, a state estimate from its sensors
            if self.observer is not None and self.observer.view is env:
                self.observer.rebind(env)  # the same env's next episode: its model is kept
            else:
                self.observer = ModelObserver(env, **self._observer_args)
            self.observer.reset()
            self._plant = self.observer.sim
        else:
            self._plant = env.sim
            self.observer = None
        lay = self._plant.layout
        self._integral = np.zeros(len(lay.joints))
        self._dev, self._nm = lay.device_slice, lay.n_muscles
        self._tmax = self._plant.max_force_n

    def finger_state(self, env) -> tuple[np.ndarray, np.ndarray]:
        """(q, q') of the finger [rad, rad/s]: the observer's on the device's view (its model then forward at the
        estimate, for the moment arms), the plant's own in an analysis."""
        if self.observer is None:
            return self._plant.joint_angles(), self._plant.joint_velocities()
        if env.control_step > 0:
            self.observer.update()
        mujoco.mj_forward(self._plant.model, self._plant.data)
        return self.observer.finger_state

    def torque_demand(self, env) -> np.ndarray:
        ref = env.current_reference()
        q, qd = self.finger_state(env)
        e = ref.q - q
        self._integral = np.clip(
            self._integral + e * self._dt, -self.i_limit / max(self.ki, 1e-12), self.i_limit / max(self.ki, 1e-12)
        )
        return self.kp * e + self.ki * self._integral + self.kd * (ref.qd - qd)

    def act(self, obs, env) -> np.ndarray:
        del obs
        tau = self.torque_demand(env)
        R = self._plant.moment_arms().T  # (3 joints, n_act) [m]
        tmax = self._tmax
        if env.control == "device":
            d = self._dev
            n = d.stop - d.start
            u = self._lsq(R[:, d] * tmax[d], tau, np.zeros(n), np.ones(n), lam=self.lam)
        else:  # muscles: tension per unit excitation ~ F0 (isometric, optimal length)
            n = len(tmax)
            hi = np.concatenate([np.full(self._nm, env.u_max), np.ones(n - self._nm)])
            u = self._lsq(R * tmax, tau, np.zeros(n), hi, lam=self.lam)
        if self.observer is not None:
            self.observer.command(env.control_step, u)
        return env.action_from_excitations(u)
