"""The environment's reward, as data: which terms, their weights (env keywords), their scales, computed once.

Reward = sum over :data:`TERMS` of ``-weight x signal / scale``, plus the device's own terms
(:attr:`exo_gym.devices.Device.reward_terms`, e.g. the linkage's ``reward_interaction``). Each term is reported in
``info`` under its name; :meth:`exo_gym.env.ExoEnv.step` passes the signals, nothing else computes a reward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from exo_gym.errors import check_range


@dataclass(frozen=True)
class Term:
    """One reward term: ``-weight x signal / scale``."""

    weight_kwarg: str  #: the env keyword that sets its weight
    default_weight: float
    signal: str  #: what it penalises, in words, with units
    scale: float  #: the signal's normalisation (its unit of "one")


#: Tracking: the mean square of the finger joints' errors over (10 deg)^2 [OWN scale: 10 deg is the error of a
#: poor tracker, so a term of -1 means "poor"]; effort: the device's effort, already unitless (serial: mean u^2 of its
#: excitations; linkage: (servo torque / stall)^2); JRF: the mean of the three joints' reaction-force magnitudes
#: over 10 N [OWN: a finger's MCP carries tens of N when it moves, findings.md].
TERMS = {
    "reward_tracking": Term("w_track", 1.0, "mean_j (q_j - q_ref_j)^2 [rad^2]", math.radians(10.0) ** 2),
    "reward_effort": Term("w_effort", 0.05, "the device's effort [1]", 1.0),
    "reward_jrf": Term("w_jrf", 0.01, "mean_j |F_j|, joint reaction forces [N]", 10.0),
}
ENV_TERMS = tuple(TERMS)


def check_weights(**weights: float) -> tuple[float, ...]:
    """The weights in :data:`TERMS`' order, each checked (finite, in [0, 1e6]) by its keyword's name."""
    return tuple(check_range(t.weight_kwarg, weights[t.weight_kwarg], 0.0, 1e6) for t in TERMS.values())


def reward_terms(
    weights: tuple[float, ...], tracking_ms_rad2: float, effort: float, jrf_mean_n: float
) -> tuple[float, float, float]:
    """The terms of :data:`TERMS` for these signals (the weights as :func:`check_weights` returns them)."""
    (w_t, w_e, w_j), (t_t, t_e, t_j) = weights, TERMS.values()
    return -w_t * tracking_ms_rad2 / t_t.scale, -w_e * effort / t_e.scale, -w_j * jrf_mean_n / t_j.scale
