"""Hands: what builds the finger (bodies, joints, muscles, passive joint properties) for
:func:`exo_gym.model.build.build_model`. ``HANDS`` maps a name to its class; ``make_hand`` validates."""

from __future__ import annotations

from exo_gym.errors import ParameterError
from exo_gym.model.hands.parametric import HANDS, ParametricHand

__all__ = ["HANDS", "ParametricHand", "make_hand"]


def make_hand(name: str, params=None):
    """The hand ``name`` built from ``params`` (its parameter object; None = its defaults)."""
    if name not in HANDS:
        raise ParameterError(f"hand={name!r} is unknown; valid values are {', '.join(map(repr, HANDS))}")
    return HANDS[name](params)
