"""Muscle-path parameters: offsets of each muscle's origin, via and insertion sites and wrap cylinders.

The default path geometry of ``exo_gym.model.build._muscle_path`` (sites and one wrap cylinder per crossed
joint, tuned to Ketchum 1978) is the initial model X0 of seed 000's eq. 2. A :class:`PathOffsets` moves
its elements: a site by (dx, dz) in its body frame, a wrap cylinder by (dx, dz) and its radius by dr.
Offsets are in mm at the reference finger length (``REFERENCE_FINGER_LENGTH_M``, 93 mm, the TH1 index)
and scale with the finger length like the rest of the path, so one file serves every subject and finger.

Elements of a muscle, in the order of its path (``path_elements``)::

    origin                    site on the hand            (dx, dz)
    <joint>_in                site on the parent phalanx  (dx, dz)      per crossed joint
    wrap_<joint>              cylinder on the child       (dx, dz, dr)  per crossed joint
    <joint>_out | insertion   site on the child           (dx, dz)      per crossed joint

The file format (YAML, written by ``exo-gym optimize-moment-arms``, read by every environment through the
``muscle_paths`` kwarg)::

    format: exo_gym/muscle-paths-v1
    units: mm
    muscles:
      FDP:
        wrap_mcp: [0.12, -0.40, 0.85]
        mcp_in: [0.0, 0.3]
    provenance: {...}      # free-form: what the offsets were fitted to

Elements not listed keep their default geometry.

``hand: mobl`` files (the MoBL-ARMS finger, ``exo_gym.model.hands.mobl``) move MyoHand's own sites instead:
each element is a site of the muscle's path by MyoHand's name (e.g. ``FDP2-P8_r``, or a side site that picks
the side a path wraps a surface on), offset by (dx, dz) [mm at the subject's size] in its body frame (x along
the bone, z dorsal); ``exo_gym.model.hands.mobl.path_sites`` lists them. A file without ``hand`` is the
parametric hand's.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import yaml

from exo_gym.errors import ParameterError
from exo_gym.fileio import read_yaml
from exo_gym.model.names import CROSSES, JOINTS, MUSCLES

FORMAT = "exo_gym/muscle-paths-v1"
#: Largest offset accepted [mm] [OWN]: the size of the largest moment arm (~12 mm); the builder's wrap
#: checks (``exo_gym.model.build.check_paths``) reject most paths long before that.
MAX_OFFSET_MM = 10.0
#: Smallest wrap-cylinder radius [m] after an offset: a tendon sheath is never thinner than ~0.3 mm.
MIN_WRAP_RADIUS_M = 0.3e-3
COORDS = {"site": ("dx", "dz"), "wrap": ("dx", "dz", "dr")}
PATH_HANDS = ("parametric", "mobl")
#: Muscles a ``hand: mobl`` file may name (MyoHand's finger muscles by plain name; EDM: the little finger's).
MOBL_MUSCLES = ("FDS", "FDP", "EDC", "EIP", "EDM", "RI", "LU", "UI")


def path_elements(insertion: int) -> list[tuple[str, str]]:
    """(element, kind) of a muscle's path that crosses the first ``insertion`` joints, in path order."""
    out = [("origin", "site")]
    for i in range(insertion):
        j = JOINTS[i]
        out += [(f"{j}_in", "site"), (f"wrap_{j}", "wrap"), ("insertion" if i == insertion - 1 else f"{j}_out", "site")]
    return out


def _check_offsets(where: str, vals, coords: tuple[str, ...]) -> None:
    """One element's offsets: as many numbers as ``coords``, each finite within +/- ``MAX_OFFSET_MM``."""
    if len(vals) != len(coords):
        raise ParameterError(f"{where}={list(vals)!r} must have {len(coords)} values {coords} in mm")
    rng = f"valid range is [-{MAX_OFFSET_MM:g}, {MAX_OFFSET_MM:g}] mm"
    for c, v in zip(coords, vals):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ParameterError(f"{where}.{c}={v!r} is not a number; {rng}")
        if not (math.isfinite(v) and abs(v) <= MAX_OFFSET_MM):
            raise ParameterError(f"{where}.{c}={v!r} is out of range; {rng}")


@dataclass(frozen=True)
class PathOffsets:
    """Immutable set of path offsets [mm at the reference finger length]; hashable, so models cache."""

    entries: tuple[tuple[str, str, tuple[float, ...]], ...] = ()
    hand: str = "parametric"

    def __post_init__(self) -> None:
        if self.hand not in PATH_HANDS:
            raise ParameterError(
                f"muscle_paths hand={self.hand!r} is unknown; valid values are {', '.join(map(repr, PATH_HANDS))}"
            )
        if self.hand == "mobl":
            return self._check_mobl()
        seen = set()
        for muscle, element, vals in self.entries:
            where = f"muscle_paths[{muscle}][{element}]"
            if muscle not in MUSCLES:
                raise ParameterError(
                    f"muscle_paths muscle={muscle!r} is unknown; valid values are {', '.join(map(repr, MUSCLES))}"
                )
            names = {e: k for e, k in path_elements(len(CROSSES[muscle]))}
            if element not in names:
                raise ParameterError(
                    f"{where}: element={element!r} is not on {muscle}'s path; valid elements are {', '.join(map(repr, names))}"
                )
            _check_offsets(where, vals, COORDS[names[element]])
            if (muscle, element) in seen:
                raise ParameterError(f"{where} is given twice")
            seen.add((muscle, element))

    def _check_mobl(self) -> None:
        """A ``hand: mobl`` file: known muscles, (dx, dz) per site; whether the site is on the muscle's path is
        checked where the hand is built (it needs the model)."""
        seen = set()
        for muscle, element, vals in self.entries:
            where = f"muscle_paths[{muscle}][{element}]"
            if muscle not in MOBL_MUSCLES:
                raise ParameterError(
                    f"muscle_paths muscle={muscle!r} is unknown on hand='mobl'; valid values are {', '.join(map(repr, MOBL_MUSCLES))}"
                )
            _check_offsets(where, vals, COORDS["site"])
            if (muscle, element) in seen:
                raise ParameterError(f"{where} is given twice")
            seen.add((muscle, element))

    def get(self, muscle: str, element: str, n: int) -> tuple[float, ...]:
        """The offset of one element (zeros when not set)."""
        for m, e, v in self.entries:
            if m == muscle and e == element:
                return v
        return (0.0,) * n

    def to_dict(self) -> dict[str, dict[str, list[float]]]:
        out: dict[str, dict[str, list[float]]] = {}
        for m, e, v in self.entries:
            out.setdefault(m, {})[e] = [float(x) for x in v]
        return out

    @classmethod
    def from_dict(cls, muscles: dict, hand: str = "parametric") -> PathOffsets:
        if not isinstance(muscles, dict):
            raise ParameterError(f"muscle_paths 'muscles'={muscles!r} must map muscle -> element -> offsets in mm")
        entries = []
        for m, elems in muscles.items():
            if not isinstance(elems, dict):
                raise ParameterError(f"muscle_paths[{m}]={elems!r} must map element -> offsets in mm")
            for e, vals in elems.items():
                if not isinstance(vals, (list, tuple)):
                    raise ParameterError(f"muscle_paths[{m}][{e}]={vals!r} must be a list of offsets in mm")
                entries.append((str(m), str(e), tuple(vals)))
        return cls(tuple(entries), hand)

    def save(self, path: str | Path, provenance: dict | None = None) -> Path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        doc = {
            "format": FORMAT,
            "units": "mm",
            **({"hand": self.hand} if self.hand != "parametric" else {}),
            "muscles": self.to_dict(),
            "provenance": provenance or {},
        }
        tmp = p.with_name(p.name + ".tmp")  # write then rename: an interrupt never leaves half a file
        tmp.write_text(yaml.safe_dump(doc, sort_keys=False))
        os.replace(tmp, p)
        return p


def load_path_offsets(path: str | Path) -> PathOffsets:
    """Read a muscle-path file (errors name the file and what is wrong)."""
    doc = read_yaml(path, "muscle_paths", "write one with `exo-gym optimize-moment-arms`")
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ParameterError(f"muscle_paths={str(path)!r} must be a mapping with format: {FORMAT}")
    if doc.get("units") != "mm":
        raise ParameterError(f"muscle_paths={str(path)!r}: units={doc.get('units')!r} must be 'mm'")
    try:
        return PathOffsets.from_dict(doc.get("muscles") or {}, doc.get("hand", "parametric"))
    except ParameterError as e:
        raise ParameterError(f"{path}: {e}") from None


def resolve_path_offsets(value: str | Path | PathOffsets | None) -> PathOffsets | None:
    """The ``muscle_paths`` env kwarg: None (default geometry), a file path, or a :class:`PathOffsets`."""
    if value is None or isinstance(value, PathOffsets):
        return value
    if isinstance(value, (str, Path)):
        return load_path_offsets(value)
    raise ParameterError(f"muscle_paths={value!r} must be a path to a muscle-path YAML file or None")


def relative_to_config(kwargs: dict, config_dir: Path) -> dict:
    """``muscle_paths`` in a config's env kwargs, resolved against the config's folder (then the working dir).

    A relative path that exists next to the config is made absolute, so the config runs from any folder
    (and in sweep workers); otherwise it is left as given, i.e. relative to the working directory.
    """
    v = kwargs.get("muscle_paths")
    if isinstance(v, str) and not Path(v).is_absolute() and (config_dir / v).is_file():
        kwargs = {**kwargs, "muscle_paths": str((config_dir / v).resolve())}
    return kwargs
