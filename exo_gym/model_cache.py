"""The compiled model of a hand wearing a device, built once per process and configuration.

Building composes the hand (:mod:`exo_gym.model.hands`) and the device (:mod:`exo_gym.devices`) with
:func:`exo_gym.model.build.build_model` and compiles it (0.06-0.2 s with the finger cached on disk, measured on the
2-core VM for the default, TH2 and linkage models;
:mod:`exo_gym.model.diskcache`); every env of the same configuration then takes a copy of the compiled model.
"""

from __future__ import annotations

import copy
from collections import OrderedDict
from dataclasses import replace

from exo_gym.devices import Device, make_device
from exo_gym.errors import ParameterError, check_choice
from exo_gym.model.build import BuiltModel, build_model
from exo_gym.model.hands import hand_from_options
from exo_gym.model.params import FINGERS, SUBJECTS
from exo_gym.model.paths import PathOffsets, resolve_path_offsets

#: the compiled models of this process, least recently used first (at most _CACHE_SIZE; each holds ~1 MB)
_CACHE: OrderedDict[tuple, BuiltModel] = OrderedDict()
_CACHE_SIZE = 32


def _built(
    hand: str, subject: str, finger: str, timestep: float, paths: PathOffsets | None, muscles: str | None, device: Device
) -> BuiltModel:
    """The compiled model, built once per (hand, subject, finger, timestep, paths, muscles, device.build_key())."""
    key = (hand, subject, finger, timestep, paths, muscles, device.build_key())
    if key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key]
    b = _CACHE[key] = build_model(hand_from_options(hand, subject, finger, timestep, paths, muscles), device.copy(), prune=True)
    if len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return b


def built_model(
    subject: str = "TH1",
    finger: str = "index",
    device: str | Device = "serial",
    timestep: float = 0.001,
    muscle_paths=None,
    hand: str = "mobl",
    muscles: str | None = None,
    **device_options,
) -> BuiltModel:
    """A fresh copy of the (cached) compiled model of this hand wearing this device (``muscle_paths``: see
    the env)."""
    for name, v in (("subject", subject), ("finger", finger), ("hand", hand)):
        if not isinstance(v, str):
            raise ParameterError(f"{name}={v!r} must be a name (a string)")
    if muscles is not None and not isinstance(muscles, str):
        raise ParameterError(f"muscles={muscles!r} must be None or a muscle set's name, e.g. 'all' or 'extrinsic'")
    check_choice("subject", subject, SUBJECTS)
    check_choice("finger", finger, FINGERS)
    dev = device if isinstance(device, Device) and not device_options else make_device(device, **device_options)
    # the cache builds with a copy, so it holds no env's device; the Sim binds this one
    b = _built(hand, subject, finger, float(timestep), resolve_path_offsets(muscle_paths), muscles, dev)
    return replace(b, model=copy.copy(b.model), rest_qpos=b.rest_qpos.copy(), device=dev)
