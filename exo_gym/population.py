"""Seeded patient populations with held-out evaluation patients (issue 29: a fair comparison).

A :class:`Population` says how patients differ: hand size (the subject, seed 001 Tables 1-2: the env's
``subject`` keyword), muscle weakness, hypertonia (in this model the passive joint stiffness scale,
:mod:`exo_gym.impairment`) and spasticity (the stretch-reflex gain). Patient ``i`` of a *split* is drawn from
its own seed, so the same (population, split, i) is always the same patient, and the splits' seed sets are
disjoint by construction: a controller tuned or trained on ``"train"``/``"tune"`` patients is evaluated on
``"eval"`` patients it has never seen.

=========  ===================================  ======================================================
split      patient ``i`` (0 <= i < SPLIT_SIZE)   use
=========  ===================================  ======================================================
train      seed ``i``                            training a learned controller
tune       seed ``500_000 + i``                  tuning gains / hyper-parameters
eval       seed ``1_000_000 + i``                ``exo-gym evaluate --patients N`` (held out)
=========  ===================================  ======================================================

The recovery level is not drawn for evaluation: it is ``evaluate``'s own axis (one cell per level). A
population may carry a ``recovery`` range for training (:meth:`Patient.env_kwargs` with ``recovery=True``).

The default population's spreads ([OWN choice], inside ``exo_gym.variability.IMPAIRMENT_RANGES``):

* subject TH1 / TH2 50 / 50: the two hands whose phalanges seed 001 measured (Tables 1-2);
* weakness U(0, 0.4): 0-40 % of the maximal isometric force lost, the range of grip-strength deficits of
  chronic post-stroke hands relative to the unaffected side (a population-level [OWN choice]);
* hypertonia U(1, 3): passive joint stiffness 1-3 x the healthy hand's (1 = healthy; seed 001's impaired TH1
  hand is one instance, sec. 3.3) [OWN choice];
* spasticity U(0, 4): stretch-reflex gain from none to a reflex that saturates a muscle stretched at
  0.75 optimal lengths/s (threshold 0.5 L0/s) [OWN choice].
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from exo_gym.errors import ParameterError, check_int
from exo_gym.model.params import SUBJECTS
from exo_gym.variability import IMPAIRMENT_RANGES

#: the splits and the first seed of each: patient i of a split has seed SPLIT_OFFSET[split] + i
SPLIT_OFFSET = {"train": 0, "tune": 500_000, "eval": 1_000_000}
SPLIT_SIZE = 500_000  # patients per split (the gap between offsets): the seed sets cannot overlap
SPLITS = tuple(SPLIT_OFFSET)


def _range(name: str, value, lo: float, hi: float) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}={value!r} must be a (lo, hi) pair") from None
    if not (lo <= a <= b <= hi):
        raise ParameterError(f"{name}={value!r} must satisfy {lo:g} <= lo <= hi <= {hi:g}")
    return (a, b)


@dataclass(frozen=True)
class Patient:
    """One patient of a population: the split and index it was drawn as, its seed and its parameters."""

    split: str
    index: int
    seed: int
    subject: str
    weakness: float
    hypertonia: float
    spasticity: float
    recovery: float | None = None  # only where the population carries a recovery range (training)

    def env_kwargs(self, recovery: bool = False) -> dict:
        """The env keywords that make this patient (``subject, weakness, hypertonia, spasticity``; with
        ``recovery=True`` and a drawn recovery, ``recovery`` too)."""
        kw = {"subject": self.subject, "weakness": self.weakness, "hypertonia": self.hypertonia, "spasticity": self.spasticity}
        if recovery and self.recovery is not None:
            kw["recovery"] = self.recovery
        return kw

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Population:
    """A seeded distribution of patients (module docstring: the spreads and their sources).

    ``seed`` names the population's own stream: two populations with the same spreads and another ``seed``
    are other patients (a patient's generator is seeded with ``(seed, patient seed)``)."""

    name: str = "default"
    subjects: tuple[str, ...] = ("TH1", "TH2")
    subject_weights: tuple[float, ...] = (0.5, 0.5)
    weakness: tuple[float, float] = (0.0, 0.4)
    hypertonia: tuple[float, float] = (1.0, 3.0)
    spasticity: tuple[float, float] = (0.0, 4.0)
    recovery: tuple[float, float] | None = None  # for training only; evaluate's recovery is its own axis
    seed: int = 0

    def __post_init__(self) -> None:
        subjects = tuple(self.subjects)
        bad = [s for s in subjects if s not in SUBJECTS]
        if not subjects or bad:
            raise ParameterError(f"subjects={subjects!r}: each must be one of {', '.join(SUBJECTS)}")
        w = np.asarray(self.subject_weights, dtype=float)
        if w.shape != (len(subjects),) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
            raise ParameterError(
                f"subject_weights={self.subject_weights!r} must be {len(subjects)} non-negative numbers with a positive sum"
            )
        object.__setattr__(self, "subjects", subjects)
        object.__setattr__(self, "subject_weights", tuple(float(x) for x in w / w.sum()))
        for k in ("weakness", "hypertonia", "spasticity"):
            object.__setattr__(self, k, _range(k, getattr(self, k), *IMPAIRMENT_RANGES[k]))
        if self.recovery is not None:
            object.__setattr__(self, "recovery", _range("recovery", self.recovery, 0.0, 1.0))
        object.__setattr__(self, "seed", check_int("seed", self.seed, 0))

    def patient_seed(self, split: str, i: int) -> int:
        """The seed of patient ``i`` of ``split``: ``SPLIT_OFFSET[split] + i`` (refused outside the split)."""
        if split not in SPLIT_OFFSET:
            raise ParameterError(f"split={split!r} is not a patient split; valid: {', '.join(SPLITS)}")
        i = check_int("patient", i, 0)
        if i >= SPLIT_SIZE:
            raise ParameterError(f"patient={i} is out of range: a split holds patients 0..{SPLIT_SIZE - 1}")
        return SPLIT_OFFSET[split] + i

    def patient(self, split: str, i: int) -> Patient:
        """Patient ``i`` of ``split``, drawn from its own seed (the same every time)."""
        s = self.patient_seed(split, i)
        rng = np.random.default_rng([self.seed, s])
        subject = self.subjects[int(rng.choice(len(self.subjects), p=self.subject_weights))]
        draw = {k: float(rng.uniform(*getattr(self, k))) for k in ("weakness", "hypertonia", "spasticity")}
        rec = float(rng.uniform(*self.recovery)) if self.recovery is not None else None
        return Patient(split=split, index=i, seed=s, subject=subject, recovery=rec, **draw)

    def patients(self, split: str, n: int) -> list[Patient]:
        """Patients ``0 .. n - 1`` of ``split``."""
        n = check_int("patients", n, 0)
        return [self.patient(split, i) for i in range(n)]

    def describe(self) -> dict:
        """The population's settings (for population.json)."""
        return asdict(self)


#: the named populations (``exo-gym evaluate --population NAME``)
POPULATIONS = {"default": Population()}


def get_population(population) -> Population:
    """A :class:`Population` or the name of one in :data:`POPULATIONS`; anything else is refused by name."""
    if isinstance(population, Population):
        return population
    if isinstance(population, str) and population in POPULATIONS:
        return POPULATIONS[population]
    raise ParameterError(f"population={population!r} is not a population; valid: {', '.join(POPULATIONS)} (or a Population)")


def patient_env_kwargs(i: int, split: str = "eval", population="default") -> dict:
    """The env keywords of patient ``i`` of ``split`` of ``population`` (subject, weakness, hypertonia, spasticity)."""
    return get_population(population).patient(split, i).env_kwargs()
