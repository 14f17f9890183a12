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
from exo_gym.kernels import jit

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
#: control steps of noise drawn per call of the generator (one call per step costs more than the rest of a step)
NOISE_BLOCK = 256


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


class MapReader:
    """A device's linear sensor map (:meth:`exo_gym.devices.Device.sensor_map`: per channel, (MjData array, index,
    coefficient) terms) read from one MjData in Python: the map's one evaluation outside the env's compiled sensor
    step (the device's ``sensor_values``, the observer's prediction of its encoders on its own model)."""

    def __init__(self, rows, data):
        self.data = data
        views: dict[str, np.ndarray] = {}
        self._rows = [[(views.setdefault(f, getattr(data, f)), int(i), float(k)) for f, i, k in row] for row in rows]

    def __call__(self) -> np.ndarray:
        out = []
        for row in self._rows:
            x = 0.0
            for v, i, k in row:  # left to right from 0, as the compiled step sums (sum() compensates from Python 3.12)
                x += k * v[i]
            out.append(x)
        return np.array(out)


def channel_slice(specs, name: str) -> slice:
    """Where sensor ``name``'s channels sit among ``specs``' (their declared order)."""
    at = 0
    for s in specs:
        if s.name == name:
            return slice(at, at + s.size)
        at += s.size
    raise ParameterError(f"sensor {name!r} is not declared; the sensors: {', '.join(s.name for s in specs) or 'none'}")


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
    """The readings of a tuple of sensors, updated once per control step (see the module docstring).

    One step is one call of :func:`sense` (compiled where Numba is, the same arithmetic in Python where not):
    bias, noise, quantisation, the sample-and-hold of the slower sensors and the latency buffer, for every channel;
    the noise is drawn by numpy (``rng.standard_normal``) before it, so both paths read the same numbers."""

    def __init__(self, specs: tuple[SensorSpec, ...], control_dt: float):
        self.specs = tuple(check_spec(s) for s in specs)
        names = [s.name for s in self.specs]
        if len(set(names)) != len(names):
            raise ParameterError(f"sensor names must be unique; got {names}")
        self.n = n = sum(s.size for s in self.specs)
        self.dt = float(control_dt)
        self.slices: dict[str, slice] = {}
        at = 0
        for s in self.specs:
            self.slices[s.name] = slice(at, at + s.size)
            at += s.size

        def per_channel(f, dtype=float):
            return np.array([f(s) for s in self.specs for _ in range(s.size)], dtype=dtype).reshape(n)

        self._bias = per_channel(lambda s: s.bias)
        self._sd = per_channel(lambda s: s.noise_sd)
        self._res = per_channel(lambda s: s.resolution)
        self._lat = per_channel(lambda s: s.latency_steps, np.int64)
        self._noisy = bool((self._sd > 0).any())
        self._depth = int(self._lat.max()) + 1 if n else 1
        #: the sensors slower than the control rate: (first channel, channels, rate [Hz]); the others sample every step
        self._slow = [
            (self.slices[s.name].start, s.size, float(s.rate_hz)) for s in self.specs if s.rate_hz * self.dt < 1.0 - 1e-12
        ]
        #: the kernel's constants, one row each: bias, noise s.d., resolution; and its integers: sample mask, latency,
        #: then the ring buffer's head in the last slot
        self._prm = np.ascontiguousarray(np.stack([self._bias, self._sd, self._res]) if n else np.zeros((3, 0)))
        self._ints = np.concatenate([np.ones(n, dtype=np.int64), self._lat, [0]]).astype(np.int64)
        self._mask = self._ints[:n]  # which channels sample at this step (a view)
        self._buf = np.zeros((self._depth, n))  # ring buffer of the held samples
        self._held = np.zeros(n)
        self._zeros = np.zeros(n)
        self._k = 0
        self.readings = np.zeros(n)
        self.rng = np.random.default_rng()
        self._block = np.zeros((0, n))  # noise drawn NOISE_BLOCK steps at a time (the same stream, fewer calls)
        self._at = 0

    def seed(self, seed: int | None) -> None:
        """A seeded noise stream for the episode (None: keep the current stream)."""
        if seed is not None:
            self.rng = np.random.default_rng(np.random.SeedSequence((int(seed), SENSOR_STREAM)))
            self._block = np.zeros((0, self.n))
            self._at = 0

    def _noise(self) -> np.ndarray:
        """This step's standard normal draws (row by row of a block drawn at once: the same numbers as one call per
        step would give, as numpy fills the block from the same stream in order)."""
        if not self._noisy:
            return self._zeros
        if self._at >= len(self._block):
            self._block = self.rng.standard_normal((NOISE_BLOCK, self.n))
            self._at = 0
        self._at += 1
        return self._block[self._at - 1]

    def reset(self, x: np.ndarray) -> np.ndarray:
        """Start an episode at true values ``x``: every past sample is the first one."""
        self._k = 0
        self._mask[:] = 1
        self.readings = np.zeros(self.n)
        sense(np.asarray(x, dtype=np.float64), self._noise(), self._prm, self._ints, self._held, self._buf, self.readings, 1)
        return self.readings

    def update(self, x: np.ndarray) -> np.ndarray:
        """One control step later, at true values ``x``: the readings the controller gets now."""
        self._k += 1
        if self.n == 0:
            return self.readings
        self._slow_mask()
        sense(np.asarray(x, dtype=np.float64), self._noise(), self._prm, self._ints, self._held, self._buf, self.readings, 0)
        return self.readings

    def update_mapped(self, D: np.ndarray, idx: np.ndarray, coef: np.ndarray) -> np.ndarray:
        """:meth:`update` with the true values read from MuJoCo's buffer ``D`` in the same compiled call: channel c
        is sum_j coef[c, j] D[idx[c, j]] (``idx`` -1: no term; a device's :meth:`~exo_gym.devices.Device.sensor_map`)."""
        self._k += 1
        if self.n == 0:
            return self.readings
        self._slow_mask()
        sense_mapped(D, idx, coef, self._noise(), self._prm, self._ints, self._held, self._buf, self.readings)
        return self.readings

    def _slow_mask(self) -> None:
        if self._slow:
            k, dt, mask = self._k, self.dt, self._mask
            for at, size, rate in self._slow:  # floor(k dt rate) > floor((k - 1) dt rate): a new sample
                mask[at : at + size] = int(math.floor(k * dt * rate + 1e-9) > math.floor((k - 1) * dt * rate + 1e-9))

    def as_dict(self, readings: np.ndarray | None = None) -> dict[str, np.ndarray]:
        r = self.readings if readings is None else readings
        return {name: r[sl].copy() for name, sl in self.slices.items()}


@jit
def sense(x, noise, prm, ints, held, buf, out, fill):
    """One step of every sensor (:class:`SensorSuite`): the sample x + bias + sd noise (``prm`` rows 0, 1),
    quantised to the resolution (row 2; 0: none), replaces the held value where the mask (``ints[:n]``) is 1; the
    held values enter the ring buffer ``buf`` at the row after the head (``ints[-1]``; with ``fill`` every row: the
    start), and ``out`` gets each channel's row its latency (``ints[n:2n]``) back."""
    n = x.shape[0]
    depth = buf.shape[0]
    for i in range(n):
        if ints[i]:
            y = x[i] + prm[0, i] + prm[1, i] * noise[i]
            r = prm[2, i]
            if r > 0.0:
                y = np.round(y / r) * r
            held[i] = y
    if fill:
        h = 0
        for row in range(depth):
            for i in range(n):
                buf[row, i] = held[i]
    else:
        h = (ints[2 * n] + 1) % depth
        for i in range(n):
            buf[h, i] = held[i]
    ints[2 * n] = h
    for i in range(n):
        out[i] = buf[(h - ints[n + i]) % depth, i]


@jit
def sense_mapped(D, idx, coef, noise, prm, ints, held, buf, out):
    """:func:`sense` (a step, not the start) of the true values x_c = sum_j coef[c, j] D[idx[c, j]] (idx -1: none)."""
    n = out.shape[0]
    x = np.zeros(n)
    for c in range(n):
        v = 0.0
        for j in range(idx.shape[1]):
            a = idx[c, j]
            if a >= 0:
                v += coef[c, j] * D[a]
        x[c] = v
    sense(x, noise, prm, ints, held, buf, out, 0)
