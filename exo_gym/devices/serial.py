"""``device="serial"``: seed 000's serial exoskeleton (three exo links, springs k1..k4, exotendons TFD, TFP, TE).

Geometry: :mod:`exo_gym.model.serial` and :class:`~exo_gym.model.params.ExoParams` (drawn in the README).
Option ``stiffness``: 'high' (seed 000's 800/900/1000/1100 N/m, default), 'low' (250/275/500/600 N/m) or
four values k1..k4 [N/m]. Geometry options (defaults, ranges and sources: :class:`~exo_gym.model.params.ExoParams`):
``pulley_radius_m`` (tension limit = servo torque / radius), ``standoff_m`` (TE's moment arm), ``guide_offset_m``
(every exotendon's moment arm), ``link_length_frac`` (where the straps and distal guides attach). All five are
the design variables of ``exo-gym optimize-design``; ``design=PATH`` reads them from a file. Device control: 3 values -> TFD, TFP, TE excitations u = (a + 1) / 2 (tension =
38.2 N x u after a 20 ms lag). Observation blocks: the exo link angles and velocities (relative to their
phalanges) and the exotendon tensions / limit. Its actuators are tendons with tension = limit x activation,
so PID and CMC allocate joint torques to them (``tendon_actuation``).
"""

from __future__ import annotations

import numpy as np

from exo_gym.devices.base import ENCODER, LOAD_CELL, Device, register_device
from exo_gym.errors import ParameterError
from exo_gym.model.params import EXO_JOINTS, EXOTENDONS, MAX_SPRING_N_M, SPRING_SETS, ExoParams, resolve_stiffness
from exo_gym.model.serial import SerialBuild
from exo_gym.sensors import SensorSpec
from exo_gym.sim import ObsBlock

#: The stiffest strap spring [N/m] with which the serial device runs at a 2 ms physics step (``max_timestep_s``).
MAX_SPRING_2MS_N_M = 10000.0


@register_device
class SerialDevice(Device):
    name = "serial"
    description = "seed 000: exo links on springs k1..k4, exotendons TFD, TFP, TE"
    #: design variables beside the springs (defaults and sources: ExoParams)
    GEOMETRY = ("pulley_radius_m", "standoff_m", "guide_offset_m", "link_length_frac")
    options = {"stiffness": "high", **{k: getattr(ExoParams(), k) for k in GEOMETRY}}
    actuator_names = EXOTENDONS
    link_joints = EXO_JOINTS
    state_blocks = (
        ObsBlock("q_exo", 3, "rad", "exo link angles relative to their phalanges (proximal, middle, distal)"),
        ObsBlock("qd_exo", 3, "rad/s", "exo link angular velocities"),
    )
    actuator_blocks = (ObsBlock("tension", 3, "1", "exotendon tensions TFD, TFP, TE / tension limit (0..1)"),)
    tendon_actuation = True
    #: seed 000's two spring sets k1..k4 [N/m] (its Figs. 8-9); "high" is the device default
    baseline_designs = {
        "high": dict(zip(("k1", "k2", "k3", "k4"), SPRING_SETS["high"])),
        "low": dict(zip(("k1", "k2", "k3", "k4"), SPRING_SETS["low"])),
    }

    @classmethod
    def design_variables(cls) -> dict[str, tuple[float, float]]:
        """k1..k4 [N/m] and the geometry options, each with the range ExoParams accepts."""
        return {
            **{k: (0.0, MAX_SPRING_N_M) for k in ("k1", "k2", "k3", "k4")},
            "pulley_radius_m": (0.001, 0.1),
            "standoff_m": (0.001, 0.05),
            "guide_offset_m": (0.0005, 0.02),
            "link_length_frac": (0.4, 0.95),
        }

    @classmethod
    def design_values(cls, params: dict, env_kwargs: dict) -> dict:
        """k1..k4 become ``stiffness`` (springs left out: the high set's); the geometry passes through."""
        params = dict(params)
        ks = [params.pop(k, None) for k in ("k1", "k2", "k3", "k4")]
        out: dict = {}
        if any(k is not None for k in ks):
            out["stiffness"] = [float(k if k is not None else d) for k, d in zip(ks, SPRING_SETS["high"])]
        out.update({k: float(v) for k, v in params.items()})
        return out

    def __init__(self, **options):
        super().__init__(**options)
        s = self.values["stiffness"]
        self.stiffness = resolve_stiffness(s if isinstance(s, str) or not isinstance(s, (list, tuple, np.ndarray)) else tuple(s))
        geo = {}
        for k in self.GEOMETRY:
            v = self.values[k]
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise ParameterError(f"{k}={v!r} must be a number (see ExoParams.{k})")
            geo[k] = float(v)
        self.exo = ExoParams(stiffness=tuple(self.stiffness), **geo)
        self._build = SerialBuild(self.exo)

    def max_timestep_s(self) -> float:
        """2 ms with springs up to ``MAX_SPRING_2MS_N_M`` (10,000 N/m), else 1 ms (the strap springs are explicit
        forces in MuJoCo: measured, all four at 20,000 N/m blow up 8 of 8 bang-bang episodes at 2 ms and 0 of 8
        at 1 ms, at 10,000 N/m 0 of 8 at 2 ms; ``tests/test_timestep.py``)."""
        return 0.002 if max(self.stiffness) <= MAX_SPRING_2MS_N_M else 0.001

    def build_key(self) -> tuple:
        return ("serial", tuple(self.stiffness), *(getattr(self.exo, k) for k in self.GEOMETRY))

    def add_bodies(self, spec, bodies, hand) -> None:
        self._build.add_bodies(spec, bodies, hand)

    def finalize(self, spec, m1, hand) -> None:
        self._build.finalize(spec, m1, hand)

    def add_actuators(self, spec, m1, hand) -> None:
        self._build.add_actuators(spec, m1, hand)

    # ------------------------------------------------------------------ runtime
    def attach(self, env) -> None:
        super().attach(env)
        i, nq = env.sim.idx, env.sim.model.nq
        self._state = [int(a) for a in i.qpos_exo] + [nq + int(a) for a in i.dof_exo]
        lim = env.sim.max_force_n[env.layout.device_slice]
        self._tension_scale = [(int(a), -1.0 / t) for a, t in zip(i.act_exo, lim)]
        self._straps = [env.sim.model.tendon(n).id for n in ("k2", "k3", "k4")]
        self._force = env.sim.data.actuator_force  # a view, fetched once
        # the sensors' and the interaction's inputs as views and plain indices, fetched once (they run every step)
        m, d = env.sim.model, env.sim.data
        self._ten = (d.ten_length, d.ten_velocity)
        self._fin_at = [int(a) for a in i.qpos_fin]
        self._exo_at = [int(a) for a in i.qpos_exo]
        self._act_at = [int(a) for a in i.act_exo]
        self._strap_prm = [
            (
                t,
                float(m.tendon_lengthspring[t, 0]),
                float(m.tendon_lengthspring[t, 1]),
                float(m.tendon_stiffness[t]),
                float(m.tendon_stiffnesspoly[t, 0]),
                float(m.tendon_stiffnesspoly[t, 1]),
                float(m.tendon_damping[t]),
            )
            for t in self._straps
        ]

    def interaction_forces_n(self, sim) -> np.ndarray:
        """Tensions of the strap springs k2, k3, k4 [N] (what carries the device's load to the phalanges; signed:
        a strap shorter than its rest length pushes): MuJoCo's passive tendon force, stiffness (and its polynomial)
        on the stretch beyond the spring's dead band plus damping x velocity, as :meth:`exo_gym.sim.Sim.tendon_tensions`
        computes it for every tendon (``tests/test_devices.py``), here for the straps only."""
        if sim is not getattr(self, "_sim_of_views", None):
            self._sim_of_views = sim
            self._ten = (sim.data.ten_length, sim.data.ten_velocity)
        L, V = self._ten
        out = []
        for t, lo, hi, k, k2, k3, b in self._strap_prm:
            x = L[t]
            s = (x - hi if x > hi else 0.0) + (x - lo if x < lo else 0.0)
            out.append(k * s + k2 * s * s + k3 * s * s * s + b * V[t])
        return np.array(out)

    def sensors(self) -> tuple[SensorSpec, ...]:
        """An encoder at each link pivot (the base plate to link 1, link 1 to 2, link 2 to 3) and a load cell on
        each exotendon (defaults and sources: :data:`exo_gym.devices.base.ENCODER`, ``LOAD_CELL``)."""
        return (
            SensorSpec(
                "link_angle",
                3,
                "rad",
                "exo link pivot encoders (base-1, 1-2, 2-3)",
                **ENCODER,
                source="ams AS5048A 14-bit (resolution); noise [OWN]",
                channels=("mcp", "pip", "dip"),
            ),
            SensorSpec(
                "tendon_tension",
                3,
                "N",
                "exotendon load cells",
                **LOAD_CELL,
                source="HX711 80 SPS (rate, latency); noise, resolution [OWN]",
                channels=EXOTENDONS,
            ),
        )

    def sensor_map(self, env) -> list[list[tuple[str, int, float]]]:
        """Encoder i = q_i + q_exo,i - q_exo,i-1 (exo link i pivots coaxially with finger joint i on phalanx i, its
        angle q_exo,i relative to that phalanx; the encoder sits between link i - 1, the hand's base plate for
        i = 0, and link i); load cell = -actuator_force (a pulling tendon's force is negative)."""
        f, e, a = self._fin_at, self._exo_at, self._act_at
        enc = [[("qpos", f[i], 1.0), ("qpos", e[i], 1.0)] + ([("qpos", e[i - 1], -1.0)] if i else []) for i in range(3)]
        return enc + [[("actuator_force", a[i], -1.0)] for i in range(3)]

    def finger_estimate(self, readings: dict[str, np.ndarray]) -> np.ndarray:
        """The link encoders' angles: the finger's, if the cuffs held the links rigidly to the phalanges. Under cable
        load the links swing on their straps (the ``misalignment_rms_deg`` of evaluate, 1-11 deg in ``make demo``),
        so the deployable controllers do not use this alone: their observer
        (:class:`exo_gym.estimation.ModelObserver`) splits each encoder's angle into the finger's and the strap's
        deflection with its nominal model."""
        return np.asarray(readings["link_angle"], dtype=float)

    def kinematic_finger_angles(self, env) -> np.ndarray:
        """The link encoders' noise-free angles (:meth:`sensor_map`): with rigid cuffs (q_exo = 0), the finger's."""
        return self.sensor_values(env)[:3]

    def observe(self, env, s: list[float]) -> tuple[list[float], list[float]]:
        fa = self._force.tolist()
        return [s[i] for i in self._state], [fa[i] * k for i, k in self._tension_scale]

    def observe_spec(self, env) -> tuple[list[int], list[tuple[int, float]]] | None:
        return (list(self._state), list(self._tension_scale)) if type(self).observe is SerialDevice.observe else None
