"""Devices worn on a hand: ``none`` (the bare hand), ``serial`` (seed 000), ``linkage`` (seed 001), or yours
(:func:`register_device`). The protocol is :class:`exo_gym.devices.base.Device`."""

from exo_gym.devices import linkage as _linkage  # noqa: F401  (registers "linkage")
from exo_gym.devices import serial as _serial  # noqa: F401  (registers "serial")
from exo_gym.devices.base import DEVICES, Device, make_device, mean_square, register_device

__all__ = ["DEVICES", "Device", "make_device", "mean_square", "register_device"]
