"""The device's view: everything a deployable controller may read, and nothing of the plant.

A deployable controller's ``reset(view)`` and ``act(obs, view)`` get a :class:`DeviceView` (``env.device_view``)
instead of the env. It holds:

* the sensor readings (:mod:`exo_gym.sensors`: the device's encoders, load cells, servo feedback, and EMG where
  the env adds it), with noise, bias, latency, quantisation and rate; ``finger_estimate()`` is what the device's
  kinematics makes of them (finger angles; no sensor measures those unless a device brings one);
* the reference trajectory (the therapy program is the device's own: ``reference``, ``reference_at(k)``,
  ``ref_q`` / ``ref_qd`` / ``ref_qdd``), the time and the control period;
* the device's nominal parameters (``device``: its declarations, design and options; its bound plant state is
  refused) and a *nominal* model (``nominal``: the nominal hand of ``nominal_subject`` wearing the same device,
  with no impairment: a model the controller may simulate, never the plant);
* the action space and the mapping from excitations to actions.

Reading the plant through it (``view.sim``, ``view.patient``, ``view.impairment``, the muscle activations, the
true joint angles) raises :class:`TierError`, which names the tier; a controller that needs the plant declares
``tier = "analysis"`` and gets the env (:func:`exo_gym.controllers.base.controller_input`).
"""

from __future__ import annotations

import numpy as np

from exo_gym.errors import ParameterError
from exo_gym.tasks import Reference

#: what the view refuses by name: the plant's state and the patient's truth
PLANT = frozenset(
    {
        "sim",
        "patient",
        "impairment",
        "recovery",
        "u_max",
        "set_reserves",
        "last_reserve",
        "stretch_reflex",
        "layout",
        "model",
        "data",
        "activations",
        "joint_angles",
        "joint_velocities",
        "variability",
    }
)
#: what a device proxy refuses: the device's binding to the plant
DEVICE_PLANT = frozenset(
    {
        "state",
        "attach",
        "apply",
        "advance",
        "observe",
        "observe_spec",
        "reset",
        "restart",
        "extra",
        "bind",
        "sensor_values",
        "kinematic_finger_angles",
        "interaction_forces_n",
        "effort",
        "design_measures",
        "episode_metrics",
    }
)


class TierError(ParameterError, AttributeError):
    """A deployable controller read plant state through the device's view."""


def _refuse(name: str) -> TierError:
    return TierError(
        f"{name!r} is plant state: a deployable controller sees only the device's view (sensor readings, the "
        "reference, the time, the device's nominal parameters and a nominal model: exo_gym.view.DeviceView). "
        "A controller that needs the plant declares tier = 'analysis' (an oracle, labelled as such in every output)"
    )


class DeviceProxy:
    """The device as a controller may see it: its declarations, design and methods, not its plant binding."""

    def __init__(self, device):
        object.__setattr__(self, "_device", device)

    def __getattr__(self, name: str):
        if name in DEVICE_PLANT or name.startswith("_"):  # its plant binding, and its private state (views of MjData)
            raise _refuse(f"device.{name}")
        return getattr(self._device, name)

    def __setattr__(self, name, value):
        raise TierError(f"device.{name}: the device's view is read-only")


class NominalModel:
    """The controller's own model: the nominal hand (``nominal_subject``) wearing the same device, unimpaired.

    ``sim`` is a :class:`~exo_gym.sim.Sim` of its own (its MjData belongs to the controller; writing a state
    into it changes nothing in the plant); ``subject`` and ``device_options`` say what is nominal."""

    def __init__(self, env):
        self._env = env
        self.subject = env.nominal_subject
        self.device_name = env.device.name
        self.device_options = dict(env.device.values)
        self._sim = None

    @property
    def sim(self):
        if self._sim is None:
            self._sim = self._env.nominal_sim()
        return self._sim

    def new_sim(self):
        """Another Sim of the nominal model, with an MjData of its own (a controller's observer runs in one)."""
        return self._env.nominal_sim()

    @property
    def max_tension_n(self) -> np.ndarray:
        """Tension limits of the device's actuators [N] (its design)."""
        s = self.sim
        return s.max_force_n[s.layout.device_slice]

    @property
    def layout(self):
        """The nominal model's layout (joints, muscles, device actuators, link joints)."""
        return self.sim.layout


class DeviceView:
    """What a deployable controller gets (see the module docstring)."""

    tier = "deployable"

    def __init__(self, env):
        object.__setattr__(self, "_env", env)
        object.__setattr__(self, "_nominal", None)
        object.__setattr__(self, "_device", DeviceProxy(env.device))

    def __getattr__(self, name: str):
        if name in PLANT:
            raise _refuse(name)
        raise AttributeError(
            f"DeviceView has no attribute {name!r}; it offers readings, reading(name), finger_estimate(), sensors, "
            "reference (current_reference()), reference_at(k), ref_q/ref_qd/ref_qdd, control_step, time, control_dt, n_steps, task, device, "
            "nominal, control, action_space, action_from_excitations(u), passive_action()"
        )

    def __setattr__(self, name, value):
        raise TierError(f"DeviceView.{name}: the device's view is read-only")

    # ---------------------------------------------------------------- time and reference
    @property
    def unwrapped(self) -> DeviceView:
        return self

    @property
    def control_dt(self) -> float:
        return self._env.control_dt

    @property
    def control_step(self) -> int:
        return self._env.control_step

    @property
    def timestep_s(self) -> float:
        """The simulation's physics step [s] (a setting, not the plant's state)."""
        return self._env.timestep_s

    def observation_shape(self, kind: str):
        return self._env.observation_shape(kind)

    @property
    def time(self) -> float:
        """Time since the episode started [s]."""
        return self._env.control_step * self._env.control_dt

    @property
    def n_steps(self) -> int:
        """Control steps in the episode."""
        return self._env._n_steps

    @property
    def task(self):
        """The task (the reference's generator: the therapy program the device runs)."""
        return self._env.task

    @property
    def reference(self) -> Reference:
        return self._env.current_reference()

    def current_reference(self) -> Reference:
        """:attr:`reference` (the env's name for it: code that runs on either reads this one)."""
        return self._env.current_reference()

    def reference_at(self, k: int) -> Reference:
        e = self._env
        k = min(max(int(k), 0), len(e.ref_q) - 1)
        return Reference(e.ref_q[k], e.ref_qd[k], e.ref_qdd[k])

    @property
    def ref_q(self) -> np.ndarray:
        return self._env.ref_q

    @property
    def ref_qd(self) -> np.ndarray:
        return self._env.ref_qd

    @property
    def ref_qdd(self) -> np.ndarray:
        return self._env.ref_qdd

    # ---------------------------------------------------------------- sensors
    @property
    def sensors(self):
        """The sensors' declarations (:class:`exo_gym.sensors.SensorSpec`), in reading order."""
        return self._env.sensor_suite.specs

    @property
    def readings(self) -> dict[str, np.ndarray]:
        """The latest readings by sensor name (copies)."""
        return self._env.sensor_readings()

    def reading(self, name: str) -> np.ndarray:
        """Sensor ``name``'s latest reading (a copy)."""
        return self.readings_now()[self.sensor_slice(name)].copy()

    def sensor_slice(self, name: str) -> slice:
        """Where sensor ``name`` sits in :meth:`readings_now`."""
        suite = self._env.sensor_suite
        if name not in suite.slices:
            raise ParameterError(f"sensor {name!r} is not on this device; its sensors: {', '.join(suite.slices) or 'none'}")
        return suite.slices[name]

    def readings_now(self) -> np.ndarray:
        """Every reading in one array (read-only: the sensors write it next step; :attr:`sensors` gives the order)."""
        self._env.start_sensing()
        r = self._env.sensor_suite.readings.view()
        r.flags.writeable = False
        return r

    def finger_estimate(self) -> np.ndarray:
        """The finger angles MCP, PIP, DIP [rad] the device's kinematics makes of the readings (noise, latency and
        the cuffs' misalignment included; NaN on a device without link sensors)."""
        return np.asarray(self._env.device.finger_estimate(self.readings), dtype=float)

    # ---------------------------------------------------------------- the device and the nominal model
    @property
    def device(self) -> DeviceProxy:
        return self._device

    @property
    def nominal(self) -> NominalModel:
        if self._nominal is None:
            object.__setattr__(self, "_nominal", NominalModel(self._env))
        return self._nominal

    @property
    def control(self) -> str:
        return self._env.control

    @property
    def action_space(self):
        return self._env.action_space

    @property
    def observation_space(self):
        return self._env.observation_space

    @property
    def max_tension_n(self) -> np.ndarray:
        """Tension limits of the device's actuators [N] (its design)."""
        return self._env.max_tension_n

    def controller_entries(self) -> dict:
        return self._env.controller_entries()

    def action_from_excitations(self, u) -> np.ndarray:
        """The action that commands device excitations ``u`` (device control)."""
        return self._env.action_from_excitations(u)

    def passive_action(self) -> np.ndarray:
        """The device's passive command (its firmware: the linkage pays its cable out on its own servo feedback)."""
        return self._env.passive_action()
