"""The device protocol: what a device brings to a hand, and what it declares to every layer above.

A device is a capability set, not a name. Nothing above ``sim`` asks which device it has; it asks the
device (``env.device``) or the plant's :class:`~exo_gym.sim.Layout`. A device:

* **builds**: ``add_bodies(spec, bodies, hand)``, ``finalize(spec, m1, hand)``, ``add_actuators(spec, m1,
  hand)``, ``actuator_names``, ``link_joints``; ``bind(sim)`` returns its named accessors on a
  :class:`~exo_gym.sim.Sim` (a :class:`~exo_gym.sim.DeviceState`); ``build_key()`` identifies the
  compiled model (the environments cache one compile per key);
* **declares**: ``options`` (its keyword arguments and defaults; the env accepts exactly these beside the
  common ones, and ``design=PATH``, a file of option values: :mod:`exo_gym.devices.design`), and for
  ``exo-gym optimize-design`` ``design_variables()``, ``design_values(params, env_kwargs)``,
  ``baseline_designs``, ``design_measures(env)`` and ``design_constraints``, ``controls`` (the control modes it supports), ``state_blocks`` and ``actuator_blocks`` (its
  observation blocks), ``reward_terms`` and ``signals`` (extra reward terms and per-step signals the env
  puts in ``info``; the rollout records them), ``tendon_actuation`` (its actuators are tendons whose
  tension is limit x activation: what PID's and CMC's allocations need), ``controllers`` (its own entries
  for controller names, e.g. the linkage's speed PID for ``pid``), ``metrics_file``/``metric_columns``
  and ``episode_metrics`` (its own per-episode metrics, from rollouts);
* **runs**: ``attach(env)`` once the env has its Sim; per step ``apply(env, values)`` (device control:
  write its actuator controls from the action values, return the excitations the effort term counts),
  ``advance(env, n)`` (the physics steps: plain ``mj_step`` unless the device runs its own inner loop),
  ``observe(env, s)`` (its observation values: ``s`` is ``qpos + qvel`` as a list), ``effort(env, used)``,
  ``extra(env)`` (its reward terms and signals); ``reset(env)`` and ``restart(env)`` (after the state was
  reset because the simulation blew up); ``passive_action(env)`` (what a worn but passive device commands:
  controller ``none``).

Adding a device is a subclass in one module and one line of registration (``register_device``); see the
README's "Extending" section and ``tests/test_devices.py`` for a passive spring glove built only this way.
"""

from __future__ import annotations

import math
from typing import ClassVar

import mujoco
import numpy as np

from exo_gym.errors import ParameterError
from exo_gym.sensors import MapReader, SensorSpec
from exo_gym.sim import DeviceState, ObsBlock

#: A link encoder: a 14-bit magnetic rotary encoder (ams AS5048A datasheet: 14-bit, 2 pi / 16384 rad = 0.022 deg
#: resolution, read over SPI in well under a control period, so no latency at the 10 ms control period); its
#: noise, 0.05 deg s.d., is our choice [OWN] (a few counts).
ENCODER = dict(noise_sd=math.radians(0.05), resolution=2.0 * math.pi / 16384, rate_hz=1000.0, latency_steps=0)
#: A cable/tendon load cell: a miniature S-beam or button cell on an HX711 24-bit ADC (Avia Semiconductor HX711
#: datasheet: 10 or 80 samples/s; 80 used, so a 100 Hz controller sees a new value on 4 steps in 5, and the
#: conversion delays it by about one control step); noise 0.05 N s.d. and resolution 0.01 N are our choice
#: [OWN] (0.1 % and 0.02 % of a 50 N cell, the class of the 38 N exotendon limit).
LOAD_CELL = dict(noise_sd=0.05, resolution=0.01, rate_hz=80.0, latency_steps=1)

_NO_SENSOR = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)


class Device:
    """Base class: a device with no bodies, no actuators and nothing to observe (``none``)."""

    name: ClassVar[str] = "none"
    description: ClassVar[str] = "no device: the bare hand"
    #: keyword arguments of this device and their defaults
    options: ClassVar[dict[str, object]] = {}
    #: control modes: "device" (the action drives the device, the patient the muscles), "joint" (the
    #: action drives every actuator)
    controls: ClassVar[tuple[str, ...]] = ("device", "joint")
    actuator_names: tuple[str, ...] = ()
    link_joints: tuple[str, ...] = ()
    state_blocks: tuple[ObsBlock, ...] = ()
    actuator_blocks: tuple[ObsBlock, ...] = ()
    reward_terms: tuple[str, ...] = ()
    signals: tuple[str, ...] = ()
    tendon_actuation: ClassVar[bool] = False
    metrics_file: ClassVar[str | None] = None
    metric_columns: ClassVar[tuple[str, ...]] = ()
    #: whether an episode may start off the reference posture (the env's ``init_noise_deg``)
    free_initial_posture: ClassVar[bool] = True

    #: designs ``exo-gym optimize-design`` compares every study of this device with (name -> design-variable
    #: values); the first one normalises the weighted objective
    baseline_designs: ClassVar[dict[str, dict]] = {}
    #: lower bounds on this device's ``design_measures`` a study enforces by default (``min_<measure>``)
    design_constraints: ClassVar[dict[str, float]] = {}

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        if "name" not in cls.__dict__:
            raise TypeError(f"{cls.__qualname__} must set its own `name` (the device= value that selects it)")

    def __init__(self, **options):
        from exo_gym.devices.design import merge_design

        #: the design file these options came from (``design=PATH``, :mod:`exo_gym.devices.design`), or None
        options, self.design_path = merge_design(self.name, options)
        unknown = sorted(set(options) - set(self.options))
        if unknown:
            key, valid = unknown[0], ", ".join(self.options) or "none"
            owners = [n for n, c in DEVICES.items() if key in c.options]
            if owners:
                raise ParameterError(
                    f"{key}={options[key]!r} does not apply to device={self.name!r} (it is an option of "
                    f"{', '.join(f'device={n!r}' for n in owners)}); the options of {self.name!r}: {valid}"
                )
            raise ParameterError(
                f"{key}={options[key]!r} is neither an env keyword nor an option of device={self.name!r} "
                f"(its options: {valid}); see `exo-gym envs`"
            )
        self.values = {**self.options, **options}

    def copy(self) -> Device:
        """A fresh device with the same options (a device holds per-env state once attached)."""
        dup = type(self)(**{k: v for k, v in self.values.items() if k in self.options})
        dup.design_path = self.design_path
        return dup

    # ------------------------------------------------------------------ build protocol
    def build_key(self) -> tuple:
        """What makes two compiled models equal: the class and every option, unless a device says less."""
        return (type(self).__module__, type(self).__qualname__, tuple(sorted((k, repr(v)) for k, v in self.values.items())))

    def add_bodies(self, spec: mujoco.MjSpec, bodies, hand) -> None:
        pass

    def finalize(self, spec: mujoco.MjSpec, m1: mujoco.MjModel, hand) -> None:
        pass

    def add_actuators(self, spec: mujoco.MjSpec, m1: mujoco.MjModel, hand) -> None:
        pass

    def bind(self, sim) -> DeviceState:
        return DeviceState(sim)

    # ------------------------------------------------------------------ design protocol (optimize-design)
    @classmethod
    def design_variables(cls) -> dict[str, tuple[float, float]]:
        """The design variables a study may optimise: name -> the valid range (empty: nothing to optimise)."""
        return {}

    @classmethod
    def design_values(cls, params: dict, env_kwargs: dict) -> dict:
        """A point of the design space (variable -> value) -> this device's option values (a design file's
        ``values``); variables left out keep the defaults."""
        return {k: float(v) for k, v in params.items()}

    def design_measures(self, env) -> dict[str, float]:
        """Geometric measures of the built design that a study can bound (``min_<name>`` constraints)."""
        return {}

    # ------------------------------------------------------------------ declarations
    def action_size(self) -> int:
        """Action values in device control (at least 1: Gymnasium and SB3 have no empty Box; a device with
        nothing to drive takes one value and ignores it)."""
        return max(len(self.actuator_names), 1)

    def controllers(self) -> dict:
        """This device's own controllers by name (they take precedence over the generic ones)."""
        return {}

    def check_task(self, task) -> None:
        """Refuse a task this device cannot do (ParameterError)."""

    def max_timestep_s(self) -> float:
        """The largest physics step [s] at which this device's model stays stable (the env refuses a larger
        ``timestep``). The bare hand (``device="none"``, this class itself): 2 ms (0 of 16 bang-bang episodes
        unstable on StepHold-v0 and StepHoldJoint-v0 with spasticity 20, ``tests/test_timestep.py``). A device
        of your own: 1 ms, the step every figure here was measured at, unless it declares more."""
        return 0.002 if type(self) is Device else 0.001

    def default_timestep_s(self, control_dt) -> float:
        """The env's physics step when none is given: the largest ``control_dt / n`` (n = 1, 2, ...) that is at most
        :meth:`max_timestep_s` (2 ms for the serial device and the bare hand at the 10 ms control period, 1 ms for
        the linkage). A ``control_dt`` that is not a positive number gets ``max_timestep_s``, and the env's check of
        ``control_dt`` then names it."""
        top = self.max_timestep_s()
        if (
            isinstance(control_dt, bool)
            or not isinstance(control_dt, (int, float, np.integer, np.floating))
            or not math.isfinite(control_dt)
            or control_dt <= 0.0
        ):
            return top
        return float(control_dt) / math.ceil(float(control_dt) / top - 1e-9)

    # ------------------------------------------------------------------ runtime
    def attach(self, env) -> None:
        self._act = env.sim.idx.act_exo

    def apply(self, env, values: list[float]) -> list[float]:
        """Device control: action a -> excitation u = (a + 1) / 2 of each device actuator, in order (none:
        the one ignored value)."""
        if not self.actuator_names:
            return []
        used = [0.5 * x + 0.5 for x in values]
        env.sim.data.ctrl[self._act] = used
        return used

    def advance(self, env, n: int) -> None:
        """``n`` physics steps; the sensors (the joint reaction forces, read once per control step) only on the
        last one: the state is bit-identical, the physics ~13 % cheaper (measured; ``tests/test_speed.py``)."""
        m, d = env.sim.model, env.sim.data
        if n > 1:
            flags = m.opt.disableflags
            m.opt.disableflags = flags | _NO_SENSOR
            try:
                mujoco.mj_step(m, d, nstep=n - 1)
            finally:
                m.opt.disableflags = flags
        mujoco.mj_step(m, d)

    def observe(self, env, s: list[float]) -> tuple[list[float], list[float]]:
        return [], []

    def observe_spec(self, env) -> tuple[list[int], list[tuple[int, float]]] | None:
        """What :meth:`observe` gathers, so that the env can compute its observation in one compiled call
        (:func:`exo_gym.env.observe_reward`): the state block's indices into qpos + qvel and, for each entry
        of the actuator blocks, (actuator index, scale) of ``actuator_force`` x scale. None where ``observe`` is
        a device's own code: the env then calls it every step."""
        return ([], []) if type(self).observe is Device.observe else None

    def effort(self, env, used: list[float]) -> float:
        """Mean squared excitation of the commanded device actuators (0 with none)."""
        return mean_square(used)

    def extra(self, env) -> tuple[dict[str, float], dict[str, float]]:
        """(reward terms, signals) of this step beyond the env's own."""
        return {}, {}

    def reset(self, env) -> None:
        pass

    def restart(self, env) -> None:
        pass

    def passive_action(self, env) -> np.ndarray:
        """Device control: every device actuator at zero excitation (action -1)."""
        return -np.ones(env.action_space.shape, dtype=np.float32)

    def interaction_forces_n(self, sim) -> np.ndarray:
        """The forces the device exerts on the phalanges now, one per attachment [N] (empty: none)."""
        return np.zeros(0)

    # ------------------------------------------------------------------ sensors (exo_gym.sensors)
    def sensors(self) -> tuple[SensorSpec, ...]:
        """The sensors this device brings (none: the bare hand has none). A deployable controller sees only these
        (and EMG, where the env adds it): :class:`exo_gym.view.DeviceView`."""
        return ()

    def sensor_values(self, env) -> np.ndarray:
        """The true values of :meth:`sensors`, concatenated in their order, at the plant's current state: the
        :meth:`sensor_map` read in Python (a device whose sensors are no linear map overrides this)."""
        reader = self.__dict__.get("_sensor_reader")
        if reader is None or reader.data is not env.sim.data:
            rows = self.sensor_map(env)
            if rows is None:
                return np.zeros(0)
            reader = self._sensor_reader = MapReader(rows, env.sim.data)
        return reader()

    def sensor_map(self, env) -> list[list[tuple[str, int, float]]] | None:
        """The true values of :meth:`sensors` as linear maps of MuJoCo's arrays, one list per channel of (MjData array
        name, index, coefficient): the one statement of what they measure, which the env reads in its compiled
        sensor step, :meth:`sensor_values` in Python and a controller's observer on its own model
        (:class:`exo_gym.estimation.ModelObserver`). None: not linear (the device overrides ``sensor_values``)."""
        return None

    def finger_estimate(self, readings: dict[str, np.ndarray]) -> np.ndarray:
        """The finger joint angles MCP, PIP, DIP [rad] this device's kinematics makes of its sensor ``readings``
        (NaN: it has no sensor to make them from)."""
        return np.full(3, np.nan)

    def kinematic_finger_angles(self, env) -> np.ndarray:
        """The finger joint angles MCP, PIP, DIP [rad] that this device's own kinematics makes of its link state
        now, noise-free (what a controller estimates from perfect link sensors, assuming the cuffs hold the
        phalanges rigidly); minus the true angles it is the device-finger misalignment. NaN without links."""
        return np.full(3, np.nan)

    def episode_metrics(self, env, ro, bare_ro) -> dict[str, float]:  # pragma: no cover - devices with metrics_file
        raise NotImplementedError

    def format_metrics(self, rows: list[dict]) -> str:
        """A text summary of ``episode_metrics`` rows (one line per row)."""
        return "\n".join(
            "  " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()) for r in rows
        )


def mean_square(used: list[float]) -> float:
    """Mean of the squared excitations (0 for none): the effort term over the commanded actuators."""
    s = 0.0
    for x in used:  # left to right, as the compiled action sums it (sum() compensates from Python 3.12)
        s += x * x
    return s / len(used) if used else 0.0


DEVICES: dict[str, type[Device]] = {}


def register_device(cls: type[Device]) -> type[Device]:
    """Register a device class under its ``name`` (usable as a class decorator); another class may not take a
    name already registered."""
    old = DEVICES.get(cls.name)
    if old is not None and (old.__module__, old.__qualname__) != (cls.__module__, cls.__qualname__):
        raise ParameterError(
            f"device name {cls.name!r} is taken by {old.__module__}.{old.__qualname__}; give {cls.__qualname__} another `name`"
        )
    DEVICES[cls.name] = cls
    return cls


register_device(Device)


def load_device_class(spec: str) -> type[Device]:
    """A Device subclass from ``module:Class`` or ``path/file.py:Class``, registered under its ``name``."""
    from exo_gym.fileio import load_object

    mod_name, _, cls_name = spec.rpartition(":")
    cls = load_object(spec, "device", missing_ok=True)
    if not (isinstance(cls, type) and issubclass(cls, Device)):
        raise ParameterError(f"device={spec!r}: {cls_name!r} is not an exo_gym.devices.Device subclass in {mod_name!r}")
    return register_device(cls)


def make_device(name, **options) -> Device:
    """The device ``name`` (a registered name, or ``module:Class`` / ``file.py:Class`` of a Device subclass)
    with ``options`` (validated: unknown options name the device's valid ones)."""
    if isinstance(name, Device):
        if options:
            raise ParameterError(
                f"device={name!r} is already built; pass its options to it, not to the env ({', '.join(options)})"
            )
        return name.copy()  # each env gets its own: a device keeps per-env state once attached
    if isinstance(name, type) and issubclass(name, Device):
        return name(**options)
    if isinstance(name, str) and ":" in name:
        return load_device_class(name)(**options)
    if not isinstance(name, str) or name not in DEVICES:
        raise ParameterError(f"device={name!r} is unknown; valid values are {', '.join(map(repr, DEVICES))}")
    return DEVICES[name](**options)
