"""Device sensors: what a real exoskeleton measures, with noise, bias, latency, quantisation and rate.

A device declares its sensors (:meth:`exo_gym.devices.Device.sensors`, a tuple of :class:`SensorSpec`) and
computes their true values from the plant (:meth:`~exo_gym.devices.Device.sensor_values`); the env adds the
optional surface-EMG envelopes of chosen patient muscles (``emg_muscles``). :class:`SensorSuite` turns the
true values into readings, once per control step, for every sensor at once:

    sample_k   = round((x_k + bias + noise_sd * n_k) / resolution) * resolution     (n_k ~ N(0, 1), seeded)
    held_k     = sample_k at the steps where the sensor samples (rate_hz), else held_(k-1)
    reading_k  = held_(k - latency_steps)                                             (held_0 before the start)

A sensor samples at control step k when floor(k dt rate) > floor((k - 1) dt rate), so an 80 Hz load cell
read by a 100 Hz controller gives a new value on 4 steps out of 5 and repeats one; a rate at or above the
control rate samples every step. ``resolution`` 0 and ``noise_sd`` 0 turn those off.

Env keyword ``sensors={name: {field: value}}`` changes any field of a sensor (``noise_sd``, ``bias``,
``latency_steps``, ``resolution``, ``rate_hz``) and ``sensors={name: False}`` removes it; each value is
checked by name against :data:`FIELD_RANGES`. The noise has its own generator, seeded from the episode's seed
(``reset(seed=s)``), so the same seed gives the same readings and adding sensors leaves the patient's and
the variability's draws untouched.

The defaults' sources are in each device's ``sensors()``. EMG (:func:`emg_spec`): the linear envelope of
surface EMG normalised to the maximal voluntary contraction follows a muscle's activation (Buchanan et al.
2004, J. Appl. Biomech. 20:367, the EMG-driven models' input), so its true value here is the muscle's
activation in [0, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from exo_gym.errors import ParameterError, check_int, check_range

#: the valid range of each field a user may change (``latency_steps`` in control steps)
FIELD_RANGES = {
    "noise_sd": (0.0, 1e3),
    "bias": (-1e3, 1e3),
    "latency_steps": (0, 50),
    "resolution": (0.0, 1e3),
    "rate_hz": (0.1, 1e5),
}
#: the seed offset of the sensors' own generator (``SeedSequence((seed, SENSOR_STREAM))``)
SENSOR_STREAM = 0x5E45


@dataclass(frozen=True)
class SensorSpec:
    """One sensor of a device: ``size`` channels of one quantity, and its error model (see the module)."""

    name: str
    size: int
    unit: str
    description: str
    noise_sd: float = 0.0  # white Gaussian noise, s.d. [unit]
    bias: float = 0.0  # constant offset [unit]
    latency_steps: int = 0  # control steps between sampling and reading
    resolution: float = 0.0  # quantisation step [unit] (0: none)
    rate_hz: float = 1e3  # sampling rate [Hz] (at or above the control rate: every step)
    source: str = ""  # where the defaults come from
    channels: tuple[str, ...] = ()  # a name per channel (e.g. the joints)

    def describe(self) -> str:
        """One line for ``exo-gym envs``: name, size, unit and the error model."""
        ch = f" ({', '.join(self.channels)})" if self.channels else ""
        return (
            f"{self.name} [{self.size} x {self.unit}]{ch}: {self.description}; noise s.d. {self.noise_sd:.3g} {self.unit}, "
            f"bias {self.bias:.3g}, resolution {self.resolution:.3g} {self.unit}, {self.rate_hz:g} Hz, "
            f"latency {self.latency_steps} step(s)"
        )


def emg_spec(muscles: tuple[str, ...]) -> SensorSpec:
    """Surface-EMG linear envelopes of ``muscles`` (normalised to MVC, 0..1).

    Defaults [OWN choices within published ranges]: noise s.d. 0.05 MVC (envelopes of repeated submaximal
    contractions vary by 5-10 % MVC); latency 5 control steps = 50 ms (the envelope's low-pass filter, 2nd
    order at 6 Hz, delays it by ~40-50 ms; the electromechanical delay of 30-50 ms is then already in the
    muscle's own activation dynamics); 100 Hz after the envelope; no quantisation (a 16-bit amplifier's step is
    ~1e-4 MVC)."""
    return SensorSpec(
        "emg",
        len(muscles),
        "MVC",
        "surface EMG envelopes (normalised to maximal voluntary contraction) of " + ", ".join(muscles),
        noise_sd=0.05,
        latency_steps=5,
        rate_hz=100.0,
        source="Buchanan et al. 2004 (envelope ~ activation); noise, latency [OWN]",
        channels=tuple(muscles),
    )


def configure(specs: tuple[SensorSpec, ...], overrides) -> tuple[SensorSpec, ...]:
    """``specs`` with the env keyword ``sensors`` applied ({name: {field: value}} or {name: False}); every
    name, field and value refused by name when invalid."""
    if overrides is None:
        return tuple(specs)
    if not isinstance(overrides, dict):
        raise ParameterError(f"sensors={overrides!r} must be a mapping of sensor name -> {{field: value}} (or False)")
    by = {s.name: s for s in specs}
    out = dict(by)
    for name, change in overrides.items():
        if name not in by:
            raise ParameterError(f"sensors[{name!r}] is not a sensor of this env; its sensors: {', '.join(by) or 'none'}")
        if change is False:
            del out[name]
            continue
        if not isinstance(change, dict):
            raise ParameterError(f"sensors[{name!r}]={change!r} must be a mapping of field -> value, or False to remove it")
        kw = {}
        for f, v in change.items():
            if f not in FIELD_RANGES:
                raise ParameterError(f"sensors[{name!r}] has no field {f!r}; valid fields: {', '.join(FIELD_RANGES)}")
            lo, hi = FIELD_RANGES[f]
            label = f"sensors[{name!r}][{f!r}]"
            if f == "latency_steps":
                kw[f] = check_int(label, v, lo)
                if kw[f] > hi:
                    raise ParameterError(f"{label}={v!r} is out of range; valid range is [{lo}, {hi}] control steps")
            else:
                kw[f] = check_range(label, v, lo, hi)
        out[name] = replace(by[name], **kw)
    return tuple(out[s.name] for s in specs if s.name in out)


def check_spec(s: SensorSpec) -> SensorSpec:
    """A device's own declaration checked: positive size, every field in its range."""
    if not isinstance(s, SensorSpec):
        raise ParameterError(f"sensor {s!r} must be an exo_gym.sensors.SensorSpec")
    check_int(f"sensor {s.name!r} size", s.size, 1)
    for f in fields(s):
        if f.name in FIELD_RANGES:
            lo, hi = FIELD_RANGES[f.name]
            v = getattr(s, f.name)
            if not (isinstance(v, (int, float)) and lo <= v <= hi):
                raise ParameterError(f"sensor {s.name!r} {f.name}={v!r} is out of range; valid range is [{lo}, {hi}]")
    return s


class SensorSuite:
    """The readings of a tuple of sensors, updated once per control step (see the module docstring)."""

    def __init__(self, specs: tuple[SensorSpec, ...], control_dt: float):
        self.specs = tuple(check_spec(s) for s in specs)
        names = [s.name for s in self.specs]
        if len(set(names)) != len(names):
            raise ParameterError(f"sensor names must be unique; got {names}")
        self.n = sum(s.size for s in self.specs)
        self.dt = float(control_dt)
        self.slices: dict[str, slice] = {}
        at = 0
        for s in self.specs:
            self.slices[s.name] = slice(at, at + s.size)
            at += s.size
        rep = [np.full(s.size, 1.0) for s in self.specs]
        self._sd = np.concatenate([r * s.noise_sd for r, s in zip(rep, self.specs)]) if self.specs else np.zeros(0)
        self._bias = np.concatenate([r * s.bias for r, s in zip(rep, self.specs)]) if self.specs else np.zeros(0)
        res = np.concatenate([r * s.resolution for r, s in zip(rep, self.specs)]) if self.specs else np.zeros(0)
        self._quant = res > 0.0
        self._res = np.where(self._quant, res, 1.0)
        self._any_quant = bool(self._quant.any())
        self._noisy = bool((self._sd > 0).any())
        lat = (
            np.concatenate([np.full(s.size, s.latency_steps, dtype=int) for s in self.specs]) if self.specs else np.zeros(0, int)
        )
        self._lat = lat
        self._depth = int(lat.max()) + 1 if self.n else 1
        self._cols = np.arange(self.n)
        self._rates = [(self.slices[s.name], float(s.rate_hz)) for s in self.specs]
        self._every_step = all(r * self.dt >= 1.0 - 1e-12 for _, r in self._rates)
        self._uniform_latency = bool(self.n == 0 or (lat == lat[0]).all())
        self._buf = np.zeros((self._depth, self.n))  # ring buffer of the held samples
        self._held = np.zeros(self.n)
        self._head = 0
        self._k = 0
        self.readings = np.zeros(self.n)
        self.rng = np.random.default_rng()

    def seed(self, seed: int | None) -> None:
        """A seeded noise stream for the episode (None: keep the current stream)."""
        if seed is not None:
            self.rng = np.random.default_rng(np.random.SeedSequence((int(seed), SENSOR_STREAM)))

    def _sample(self, x: np.ndarray) -> np.ndarray:
        y = x + self._bias
        if self._noisy:
            y = y + self._sd * self.rng.standard_normal(self.n)
        if self._any_quant:
            y = np.where(self._quant, np.round(y / self._res) * self._res, y)
        return y

    def reset(self, x: np.ndarray) -> np.ndarray:
        """Start an episode at true values ``x``: every past sample is the first one."""
        self._k = 0
        self._held = self._sample(np.asarray(x, dtype=float))
        self._buf[:] = self._held
        self._head = 0
        self.readings = self._held.copy()
        return self.readings

    def update(self, x: np.ndarray) -> np.ndarray:
        """One control step later, at true values ``x``: the readings the controller gets now."""
        self._k += 1
        if self.n == 0:
            return self.readings
        y = self._sample(np.asarray(x, dtype=float))
        if self._every_step:
            self._held = y
        else:
            k, dt = self._k, self.dt
            held = self._held.copy()
            for sl, rate in self._rates:
                if rate * dt >= 1.0 - 1e-12 or math.floor(k * dt * rate + 1e-9) > math.floor((k - 1) * dt * rate + 1e-9):
                    held[sl] = y[sl]
            self._held = held
        self._head = (self._head + 1) % self._depth
        self._buf[self._head] = self._held
        if self._uniform_latency:
            self.readings = self._buf[(self._head - int(self._lat[0])) % self._depth].copy()
        else:
            self.readings = self._buf[(self._head - self._lat) % self._depth, self._cols]
        return self.readings

    def as_dict(self, readings: np.ndarray | None = None) -> dict[str, np.ndarray]:
        r = self.readings if readings is None else readings
        return {name: r[sl].copy() for name, sl in self.slices.items()}
