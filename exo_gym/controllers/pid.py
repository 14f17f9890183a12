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

import numpy as np

from exo_gym.controllers.base import require_tendon_actuation
from exo_gym.static_opt import WarmBoxLsq


class PIDController:
    name = "pid"

    def __init__(self, kp: float = 2.0, ki: float = 4.0, kd: float = 0.01, i_limit: float = 0.1, lam: float = 1e-3):
        self.kp, self.ki, self.kd = kp, ki, kd
        self.i_limit = i_limit
        self.lam = lam
        self._integral = np.zeros(0)
        self._lsq = WarmBoxLsq()

    def reset(self, env) -> None:
        require_tendon_actuation(self.name, env)
        self.env = env
        lay = env.layout
        self._integral = np.zeros(len(lay.joints))
        self._dev, self._nm = lay.device_slice, lay.n_muscles
        self._dt = env.control_dt
        self._tmax = env.sim.max_force_n

    def torque_demand(self, env) -> np.ndarray:
        sim = env.sim
        ref = env.current_reference()
        e = ref.q - sim.joint_angles()
        self._integral = np.clip(
            self._integral + e * self._dt, -self.i_limit / max(self.ki, 1e-12), self.i_limit / max(self.ki, 1e-12)
        )
        return self.kp * e + self.ki * self._integral + self.kd * (ref.qd - sim.joint_velocities())

    def act(self, obs, env) -> np.ndarray:
        del obs
        tau = self.torque_demand(env)
        R = env.sim.moment_arms().T  # (3 joints, n_act) [m]
        tmax = self._tmax
        if env.control == "device":
            d = self._dev
            n = d.stop - d.start
            u = self._lsq(R[:, d] * tmax[d], tau, np.zeros(n), np.ones(n), lam=self.lam)
        else:  # muscles: tension per unit excitation ~ F0 (isometric, optimal length)
            n = len(tmax)
            hi = np.concatenate([np.full(self._nm, env.u_max), np.ones(n - self._nm)])
            u = self._lsq(R * tmax, tau, np.zeros(n), hi, lam=self.lam)
        return env.action_from_excitations(u)
