"""The patient's impairment: recovery level, weakness, hypertonia and spasticity.

* ``recovery`` r in [0, 1] (0 = complete motor disability, 1 = healthy) caps the *voluntary* excitation
  of the four finger muscles at u_max = r (seed 000 sec. III-E: 15 % and 85 %).
* ``weakness`` in [0, 1): fraction of max isometric force lost (F0 -> (1 - weakness) F0).
* ``hypertonia`` >= 1: passive joint stiffness scale, the resistance torques of seed 001's impaired TH1
  hand during opening (sec. 3.3); about the flexed rest posture, so it resists opening.
* ``spasticity`` >= 0: gain of a velocity-dependent stretch reflex (Lance 1980's definition of
  spasticity): a muscle stretched faster than ``reflex_threshold`` optimal lengths per second receives an
  involuntary excitation ``spasticity * (v / L0 - threshold)``, added on top of the voluntary drive and
  clipped to [0, 1]; the reflex is not capped by u_max (it is not voluntary).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from exo_gym.errors import check_range


@dataclass(frozen=True)
class Impairment:
    recovery: float = 1.0
    weakness: float = 0.0
    hypertonia: float = 1.0
    spasticity: float = 0.0
    reflex_threshold: float = 0.5  # optimal fibre lengths / s [OWN]

    def __post_init__(self) -> None:
        check_range("recovery", self.recovery, 0.0, 1.0)
        check_range("weakness", self.weakness, 0.0, 0.99)
        check_range("hypertonia", self.hypertonia, 1.0, 50.0)
        check_range("spasticity", self.spasticity, 0.0, 20.0)
        check_range("reflex_threshold", self.reflex_threshold, 0.0, 10.0)

    @property
    def u_max(self) -> float:
        """Cap on voluntary finger-muscle excitation."""
        return self.recovery

    @property
    def force_scale(self) -> float:
        """Scale on muscle max isometric force."""
        return 1.0 - self.weakness

    def reflex(self, lengthening_velocity: np.ndarray, optimal_length: np.ndarray) -> np.ndarray:
        """Involuntary stretch-reflex excitation of each muscle (>= 0)."""
        if self.spasticity == 0.0:
            return np.zeros_like(lengthening_velocity)
        v = lengthening_velocity / optimal_length
        return self.spasticity * np.maximum(v - self.reflex_threshold, 0.0)
