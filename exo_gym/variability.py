"""Seeded per-episode variability: patient, reference, initial posture and sensors.

Everything here is off by default (the registered envs and the published figures are deterministic); the
training configs switch it on (``configs/train/*.yaml``), and ``exo-gym evaluate --env-kwargs`` can too. All
draws come from the env's ``np_random``, in one fixed order per ``reset``, so the same seed gives the same
episode exactly and different seeds give different ones (``tests/test_variability.py``).

Env keywords (each ``None``/0 = off):

* ``weakness_range``, ``hypertonia_range``, ``spasticity_range`` = (lo, hi): uniform per episode, inside the
  impairment's own valid range (``exo_gym.impairment``); ``recovery_range`` (the env's) is drawn first.
* ``task_ranges`` = {task keyword: (lo, hi) or a (lo, hi) per element}: the task's reference parameters drawn
  uniformly per episode, e.g. ``{"freq_hz": (0.3, 0.7)}``, ``{"amplitude_deg": [(20, 30), (30, 40)]}``,
  ``{"open_s": (2.0, 3.0)}``, ``{"target_deg": [(35, 55), (45, 75), (30, 50)]}``. Every corner of the box is
  built once at construction, so a range that could leave the range of motion is refused then, by name.
* ``init_noise_deg``: s.d. of a Gaussian offset on the initial finger angles [deg], clipped to the range of
  motion (``exo_gym.tasks.ROM_DEG``).
* ``sensor_noise_deg``, ``sensor_noise_deg_s``: s.d. of Gaussian noise on the observed finger angles [deg] and
  velocities [deg/s]. Only the observation is noisy: the reward, the metrics and the classical controllers
  (which read the plant's state, as an encoder-based controller would) see the true state.

Physiological bounds of the defaults in ``configs/train``: sinusoid 0.3-0.7 Hz (finger flexion-extension
exercises in CPM and robot therapy run at 0.1-1 Hz; seed 000 uses 0.5 Hz), gesture times 2-3 s around seed
001's 2.5 s, step targets inside ``ROM_DEG`` (Hume et al. 1990). Joint-angle encoder noise of 0.2-0.5 deg is
typical of the potentiometers/encoders of finger exoskeletons [OWN choice of 0.3 deg].
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from exo_gym.errors import ParameterError, check_range, check_vector

#: the valid range of each impairment parameter (exo_gym.impairment.Impairment)
IMPAIRMENT_RANGES = {"weakness": (0.0, 0.99), "hypertonia": (1.0, 50.0), "spasticity": (0.0, 20.0)}
MAX_CORNERS = 4096  # a task_ranges box with more corners than this is not validated corner by corner


@dataclass(frozen=True)
class Variability:
    """Validated variability settings of one env (see the module docstring)."""

    impairment_ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    task_ranges: dict[str, tuple] = field(default_factory=dict)  # name -> (lo, hi) or ((lo, hi), ...)
    init_noise_rad: float = 0.0
    sensor_noise_rad: float = 0.0
    sensor_noise_rad_s: float = 0.0

    @property
    def draws_task(self) -> bool:
        return bool(self.task_ranges)

    @property
    def sensor(self) -> bool:
        return self.sensor_noise_rad > 0.0 or self.sensor_noise_rad_s > 0.0

    def sample_impairment(self, rng: np.random.Generator) -> dict[str, float]:
        return {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in self.impairment_ranges.items()}

    def sample_task(self, rng: np.random.Generator) -> dict:
        out = {}
        for k, r in self.task_ranges.items():
            if isinstance(r[0], tuple):
                out[k] = tuple(float(rng.uniform(lo, hi)) for lo, hi in r)
            else:
                out[k] = float(rng.uniform(*r))
        return out

    def sensor_noise(self, rng: np.random.Generator) -> np.ndarray:
        """Noise to add to the observed (q MCP, PIP, DIP, q' MCP, PIP, DIP) [rad, rad/s]."""
        return rng.standard_normal(6) * self._sensor_sd

    def __post_init__(self) -> None:  # the per-step scale, computed once
        object.__setattr__(self, "_sensor_sd", np.array((self.sensor_noise_rad,) * 3 + (self.sensor_noise_rad_s,) * 3))


def _pair(name: str, value, lo: float, hi: float) -> tuple[float, float]:
    p = check_vector(name, value, 2, lo, hi)
    check_range(f"{name}[1]", p[1], p[0], hi)
    return p


def make_variability(
    *,
    weakness_range=None,
    hypertonia_range=None,
    spasticity_range=None,
    task_ranges=None,
    init_noise_deg=0.0,
    sensor_noise_deg=0.0,
    sensor_noise_deg_s=0.0,
    task_name: str,
    task_kwargs=None,
    make_task=None,
) -> Variability:
    """Check every setting (one error naming it and its valid range) and every corner of ``task_ranges``."""
    imp = {}
    for name, v in (("weakness", weakness_range), ("hypertonia", hypertonia_range), ("spasticity", spasticity_range)):
        if v is not None:
            imp[name] = _pair(f"{name}_range", v, *IMPAIRMENT_RANGES[name])
    tr: dict[str, tuple] = {}
    if task_ranges is not None:
        if not isinstance(task_ranges, dict):
            raise ParameterError(f"task_ranges={task_ranges!r} must be a dict of task keyword -> (lo, hi) or a list of (lo, hi)")
        for k, r in task_ranges.items():
            if k in ("name", "gesture"):
                raise ParameterError(f"task_ranges[{k!r}] cannot be drawn: only numeric task parameters can")
            try:
                nested = np.ndim(r) == 2
            except ValueError:
                nested = False
            if nested:
                tr[k] = tuple(_pair(f"task_ranges[{k!r}][{i}]", p, -1e6, 1e6) for i, p in enumerate(r))
            elif np.ndim(r) == 1:
                tr[k] = _pair(f"task_ranges[{k!r}]", r, -1e6, 1e6)
            else:
                raise ParameterError(f"task_ranges[{k!r}]={r!r} must be (lo, hi) or a list of (lo, hi), one per element")
        _check_corners(tr, task_name, dict(task_kwargs or {}), make_task)
    return Variability(
        impairment_ranges=imp,
        task_ranges=tr,
        init_noise_rad=math.radians(check_range("init_noise_deg", init_noise_deg, 0.0, 30.0)),
        sensor_noise_rad=math.radians(check_range("sensor_noise_deg", sensor_noise_deg, 0.0, 30.0)),
        sensor_noise_rad_s=math.radians(check_range("sensor_noise_deg_s", sensor_noise_deg_s, 0.0, 3000.0)),
    )


def _check_corners(tr: dict, task_name: str, base: dict, make_task) -> None:
    """Build the task at every corner of the box (all of it is then valid: every task check is a bound on a
    sum or a difference of parameters, so its extremes lie on corners)."""
    axes = []  # (keyword, element index or None, (lo, hi))
    for k, r in tr.items():
        if isinstance(r[0], tuple):
            axes += [(k, i, p) for i, p in enumerate(r)]
        else:
            axes.append((k, None, r))
    if 2 ** len(axes) > MAX_CORNERS:
        raise ParameterError(f"task_ranges draws {len(axes)} numbers; at most {int(math.log2(MAX_CORNERS))} can be checked")
    for pick in itertools.product((0, 1), repeat=len(axes)):
        kw = dict(base)
        for (k, i, p), side in zip(axes, pick):
            if i is None:
                kw[k] = p[side]
            else:
                vec = list(kw.get(k, [q[0] for q in tr[k]]))
                if len(vec) != len(tr[k]):
                    raise ParameterError(f"task_ranges[{k!r}] has {len(tr[k])} ranges; the task's {k} has {len(vec)} values")
                vec[i] = p[side]
                kw[k] = tuple(vec)
        try:
            make_task(task_name, **kw)
        except ParameterError as e:
            corner = {k: kw[k] for k in tr}
            raise ParameterError(f"task_ranges reach an invalid {task_name!r} task at {corner}: {e}") from None
