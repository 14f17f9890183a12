"""Design files: a device's option values in one file, taken by every env as ``design=PATH``.

A design file is YAML (or JSON)::

    # written by exo-gym optimize-design
    device: serial              # the device it is a design of (must match the env's device)
    values:                     # that device's options (see `exo-gym envs`); anything left out keeps its default
      stiffness: [612.0, 430.5, 880.0, 1020.0]   # k1..k4 [N/m]
      pulley_radius_m: 0.009
      standoff_m: 0.008
      guide_offset_m: 0.003
      link_length_frac: 0.9

``exo-gym optimize-design`` writes ``best_design.yaml`` in this form. A linkage description written by
``exo-gym synthesize`` (``linkage_<subject>_<finger>.json``, with its ``R`` block) is read as the design
``device: linkage, values: {linkage: <that description>}``, so ``design=runs/synth/linkage_TH1_index.json`` runs
a synthesised mechanism on the linkage device.

Options given beside ``design`` are refused when the file also sets them (one value per option).
"""

from __future__ import annotations

import json
from pathlib import Path

import yaml

from exo_gym.errors import ParameterError

DESIGN_KEYS = ("device", "values")


def read_design(path) -> tuple[str, dict]:
    """(device name, option values) of the design file ``path``; a ParameterError names what is wrong."""
    if not isinstance(path, (str, Path)):
        raise ParameterError(f"design={path!r} must be the path of a design file (YAML with 'device' and 'values')")
    p = Path(path)
    if not p.is_file():
        raise ParameterError(f"design={str(path)!r}: no such file")
    try:
        text = p.read_text()
        data = json.loads(text) if p.suffix == ".json" else yaml.safe_load(text)
    except (OSError, UnicodeDecodeError, yaml.YAMLError, json.JSONDecodeError) as e:
        raise ParameterError(f"design={str(path)!r} is not a readable YAML/JSON file: {str(e).splitlines()[0]}") from None
    if isinstance(data, dict) and "R" in data and "device" not in data:  # a linkage description (exo-gym synthesize)
        return "linkage", {"linkage": data}
    if not isinstance(data, dict) or set(data) - set(DESIGN_KEYS) or "device" not in data:
        raise ParameterError(
            f"design={str(path)!r} must be a mapping with the keys 'device' and 'values' "
            f"(got {sorted(data) if isinstance(data, dict) else type(data).__name__})"
        )
    values = data.get("values") or {}
    if not isinstance(data["device"], str) or not isinstance(values, dict):
        raise ParameterError(f"design={str(path)!r}: 'device' must be a device name and 'values' a mapping of its options")
    return data["device"], dict(values)


def write_design(path, device: str, values: dict, header: str = "") -> Path:
    """Write a design file (atomically: a temporary file renamed over ``path``)."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    lines = "".join(f"# {ln}\n" for ln in header.splitlines())
    tmp.write_text(lines + yaml.safe_dump({"device": device, "values": values}, sort_keys=False))
    tmp.replace(p)
    return p


def merge_design(device_name: str, options: dict) -> tuple[dict, str | None]:
    """``options`` with a ``design`` entry replaced by the file's values (checked against ``device_name``);
    returns (options, the design path or None)."""
    if "design" not in options:
        return options, None
    options = dict(options)
    path = options.pop("design")
    if path is None:
        return options, None
    dev, values = read_design(path)
    if dev != device_name:
        raise ParameterError(
            f"design={str(path)!r} is a design of device={dev!r}, but this env's device is "
            f"{device_name!r}; pass device={dev!r} (or an env id of that device)"
        )
    both = sorted(set(values) & set(options))
    if both:
        raise ParameterError(
            f"{both[0]}={options[both[0]]!r} is given twice: design={str(path)!r} sets it too ({values[both[0]]!r}); give it once"
        )
    return {**values, **options}, str(path)
