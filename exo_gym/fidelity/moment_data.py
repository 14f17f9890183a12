"""Experimental moment arms: read, normalise to the model finger, fit 2nd-order polynomials (seed 000 §III-C1).

CSV schema (one measurement per row; header required, column order free, ``#`` lines are comments)::

    source,muscle,joint,angle_deg,moment_arm,unit,finger_length_mm
    Ketchum 1978,FDP,mcp,45,1.01,cm,
    An 1983,FDS,pip,30,8.1,mm,82

* ``source``: free text naming the study (citation key); used in plots and the report.
* ``muscle``: FDP, FDS, EDC or EIP; ``joint``: mcp, pip or dip (case-insensitive).
* ``angle_deg``: joint flexion angle [deg], 0 = straight, flexion positive, in [-90, 180]; empty when the
  study reports one value without its posture (Ketchum 1978): such values fit a constant, taken as valid over
  the joint's flexion range in the model (0 deg to its flexion limit: a cadaver value is not extrapolated
  into hyperextension), and cannot be mixed with angle-dependent rows of the same muscle and joint.
* ``moment_arm``: the moment-arm *magnitude* (>= 0) in ``unit`` (mm, cm or m); its sign follows from the
  muscle (flexors flex, extensors extend), as cadaver tables report it.
* ``finger_length_mm``: total finger length (MCP to fingertip) of the specimen or subject group the value
  was measured on; empty when the study does not give it, and the row is then used unscaled (the report
  counts such rows).

Normalisation (seed 000 §III-C1): a value measured on a finger of length L_s is multiplied by L_model / L_s.
Fits: per muscle and joint, least squares ``m(theta) = c0 + c1 theta + c2 theta^2`` (theta in deg, m in mm)
with R^2 and RMSE as in seed 000's Table I; the degree drops when there are too few distinct angles (a
single-angle study gives a constant).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from exo_gym.errors import ParameterError
from exo_gym.model.names import CROSSES, MUSCLES

COLUMNS = ("source", "muscle", "joint", "angle_deg", "moment_arm", "unit", "finger_length_mm")
UNITS_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
DEFAULT_DATA = Path(__file__).resolve().parent.parent / "data" / "moment_arms.csv"


@dataclass(frozen=True)
class Measurement:
    source: str
    muscle: str
    joint: str
    angle_deg: float | None  # None: posture not reported
    moment_arm_mm: float  # as measured, in mm
    finger_length_mm: float | None
    line: int
    file: str = ""


def read_moment_arm_csv(path: str | Path) -> list[Measurement]:
    """Read and validate a moment-arm CSV; every error names the file, the line and the valid values."""
    p = Path(path)
    if p.is_dir():
        raise ParameterError(f"moment-arm data {str(path)!r} is a folder, not a file (a CSV is expected)")
    if not p.is_file():
        raise ParameterError(f"moment-arm data {str(path)!r} does not exist")
    try:
        with p.open(newline="", encoding="utf-8-sig") as f:  # -sig: spreadsheet exports start with a BOM
            text = f.read()
    except UnicodeDecodeError:
        raise ParameterError(f"moment-arm data {str(path)!r} is not a UTF-8 text file (a CSV is expected)") from None
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise ParameterError(f"{p}: no header line; expected columns {','.join(COLUMNS)}")
    reader = csv.reader([ln for _, ln in lines])
    header = [h.strip().lower() for h in next(reader)]
    missing = [c for c in COLUMNS if c not in header]
    if len(header) == 1 and ";" in header[0]:
        raise ParameterError(f"{p}:{lines[0][0]}: the header is separated by ';'; use commas: {','.join(COLUMNS)}")
    if missing:
        hint = " (every row must give the unit of its moment arm: mm, cm or m)" if "unit" in missing else ""
        raise ParameterError(f"{p}:{lines[0][0]}: header misses column(s) {missing}{hint}; expected {','.join(COLUMNS)}")
    col = {c: header.index(c) for c in COLUMNS}
    out = []
    for (lineno, _), row in zip(lines[1:], reader):
        where = f"{p}:{lineno}"
        if len(row) != len(header):
            raise ParameterError(f"{where}: has {len(row)} fields, the header has {len(header)}")
        get = {c: row[col[c]].strip() for c in COLUMNS}
        muscle = get["muscle"].upper()
        if muscle not in MUSCLES:
            raise ParameterError(f"{where}: muscle={get['muscle']!r} is unknown; valid values are {', '.join(MUSCLES)}")
        joint = get["joint"].lower()
        if joint not in CROSSES[muscle]:
            raise ParameterError(
                f"{where}: joint={get['joint']!r} is not crossed by {muscle}; valid values are {', '.join(CROSSES[muscle])}"
            )
        unit = get["unit"].lower()
        if unit not in UNITS_TO_MM:
            raise ParameterError(f"{where}: unit={get['unit']!r} is unknown; valid values are {', '.join(UNITS_TO_MM)}")
        angle = None if get["angle_deg"] == "" else _number(where, "angle_deg", get["angle_deg"], -90.0, 180.0)
        arm = _number(where, "moment_arm", get["moment_arm"], 0.0, 100.0 / UNITS_TO_MM[unit])  # at most 100 mm
        # 20-200 mm: from a child's little finger to twice the 93 mm TH1 index (seed 001 Tables 1-2: 66-100 mm)
        L = None if get["finger_length_mm"] == "" else _number(where, "finger_length_mm", get["finger_length_mm"], 20.0, 200.0)
        if not get["source"]:
            raise ParameterError(f"{where}: source is empty; name the study the value comes from")
        out.append(Measurement(get["source"], muscle, joint, angle, arm * UNITS_TO_MM[unit], L, lineno, str(p)))
    if not out:
        raise ParameterError(f"{p}: has a header but no data rows")
    return out


def _number(where: str, name: str, text: str, lo: float, hi: float) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ParameterError(f"{where}: {name}={text!r} is not a number; valid range is [{lo:g}, {hi:g}]") from None
    if not math.isfinite(v) or not lo <= v <= hi:
        raise ParameterError(f"{where}: {name}={text!r} is out of range; valid range is [{lo:g}, {hi:g}]")
    return v


def normalised_mm(m: Measurement, model_length_mm: float) -> float:
    """Moment arm scaled to the model finger (seed 000 §III-C1): value x L_model / L_specimen [mm]."""
    return m.moment_arm_mm if m.finger_length_mm is None else m.moment_arm_mm * model_length_mm / m.finger_length_mm


@dataclass(frozen=True)
class Fit:
    """A polynomial moment-arm fit [mm] of joint angle [deg]: c[0] + c[1] theta + c[2] theta^2."""

    muscle: str
    joint: str
    coeffs: tuple[float, ...]
    r2: float  # nan when the data has no spread (a single angle)
    rmse_mm: float
    n: int
    angle_range_deg: tuple[float, float]
    sources: tuple[str, ...]
    unscaled_rows: int = 0
    #: False: the data gave no posture, the fit is a constant over the joint's flexion range.
    posture_reported: bool = True

    @property
    def degree(self) -> int:
        """The degree actually fitted (lower than asked when there are too few distinct angles)."""
        return len(self.coeffs) - 1

    def __call__(self, theta_deg) -> np.ndarray:
        th = np.asarray(theta_deg, dtype=float)
        return sum(c * th**k for k, c in enumerate(self.coeffs))

    @property
    def key(self) -> str:
        return f"{self.muscle}_{self.joint}"


def fit_polynomial(theta_deg, arm_mm, degree: int = 2) -> tuple[np.ndarray, float, float]:
    """Least-squares polynomial coefficients (increasing order), R^2 and RMSE [mm]."""
    th, y = np.asarray(theta_deg, float), np.asarray(arm_mm, float)
    deg = min(degree, len(np.unique(th)) - 1)
    A = np.vander(th, deg + 1, increasing=True)
    c, *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - A @ c
    rmse = float(np.sqrt(np.mean(res**2)))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum(res**2)) / ss_tot if ss_tot > 0 else float("nan")
    return c, r2, rmse


def fit_moment_arms(
    data: list[Measurement], model_length_mm: float, rom_deg: dict[str, tuple[float, float]], degree: int = 2
) -> dict[str, Fit]:
    """One fit per (muscle, joint) present in ``data``, on values normalised to ``model_length_mm``.

    ``rom_deg`` (joint -> (lo, hi) deg, the model's range of motion): its flexion part is the validity range of
    constant fits to data without a posture.
    """
    if not 0 <= degree <= 4:
        raise ParameterError(f"degree={degree!r} is out of range; valid range is [0, 4]")
    fits = {}
    for mus in MUSCLES:
        for j in CROSSES[mus]:
            rows = [m for m in data if m.muscle == mus and m.joint == j]
            if not rows:
                continue
            posed = [m for m in rows if m.angle_deg is not None]
            if posed and len(posed) != len(rows):
                bad = next(m for m in rows if m.angle_deg is None)
                raise ParameterError(
                    f"{bad.file}:{bad.line}: {mus} {j} has rows with and without angle_deg; give every "
                    f"row's angle or none (a value without posture fits a constant)"
                )
            y = [normalised_mm(m, model_length_mm) for m in rows]
            if posed:
                th = [m.angle_deg for m in rows]
                c, r2, rmse = fit_polynomial(th, y, degree)
                rng = (min(th), max(th))
            else:  # no posture: a constant (R^2 undefined), over the joint's flexion range (no hyperextension)
                c, _, rmse = fit_polynomial([0.0] * len(y), y, 0)
                r2 = float("nan")
                lo, hi = rom_deg[j]
                rng = (float(max(lo, 0.0)), float(hi))
            fits[f"{mus}_{j}"] = Fit(
                mus,
                j,
                tuple(float(v) for v in c),
                r2,
                rmse,
                len(rows),
                rng,
                tuple(sorted({m.source for m in rows})),
                sum(m.finger_length_mm is None for m in rows),
                bool(posed),
            )
    return fits


def table_i(fits: dict[str, Fit]) -> str:
    """Goodness of fit in the layout of seed 000's Table I (columns muscle/joint, rows R^2 and RMSE)."""
    keys = list(fits)
    head = "| fitting function | " + " | ".join(f"{fits[k].muscle} {fits[k].joint.upper()}" for k in keys) + " |"
    sep = "|---|" + "---|" * len(keys)

    def r2(f: Fit) -> str:
        return "n/a" if math.isnan(f.r2) else f"{f.r2:.2f}"

    rows = [
        "| R^2 | " + " | ".join(r2(fits[k]) for k in keys) + " |",
        "| RMSE (mm) | " + " | ".join(f"{fits[k].rmse_mm:.2f}" for k in keys) + " |",
        "| points | " + " | ".join(str(fits[k].n) for k in keys) + " |",
        "| degree | " + " | ".join(str(fits[k].degree) for k in keys) + " |",
        "| angles (deg) | "
        + " | ".join(
            f"{fits[k].angle_range_deg[0]:g}..{fits[k].angle_range_deg[1]:g}"
            + ("" if fits[k].posture_reported else " (no posture)")
            for k in keys
        )
        + " |",
    ]
    return "\n".join([head, sep, *rows])


def save_fits(fits: dict[str, Fit], path: str | Path, model_length_mm: float, data_path: str) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    doc = {
        "format": "exo_gym/moment-arm-fits-v1",
        "units": {"angle": "deg", "moment_arm": "mm"},
        "model_finger_length_mm": model_length_mm,
        "data": data_path,
        "fits": {k: {**asdict(f), "r2": None if math.isnan(f.r2) else f.r2} for k, f in fits.items()},
    }
    p.write_text(json.dumps(doc, indent=2))
    return p


def load_fits(path: str | Path, model_length_mm: float | None = None) -> dict[str, Fit]:
    """Read fits.json; with ``model_length_mm``, refuse fits normalised to another finger length."""
    p = Path(path)
    if p.is_dir():
        raise ParameterError(f"fits={str(path)!r} is a folder, not a file (a fits.json of `exo-gym fit-moment-arms` is expected)")
    if not p.is_file():
        raise ParameterError(f"fits={str(path)!r} does not exist (write one with `exo-gym fit-moment-arms`)")
    try:
        doc = json.loads(p.read_text())
        if not isinstance(doc, dict):
            raise ParameterError(
                f"fits={str(path)!r} holds a JSON {type(doc).__name__}, not a mapping: a moment-arm fit file "
                "(format exo_gym/moment-arm-fits-v1, from `exo-gym fit-moment-arms`) is expected"
            )
        if doc.get("format") != "exo_gym/moment-arm-fits-v1":
            raise ValueError("format")
        fits = {
            k: Fit(
                **{
                    **f,
                    "r2": float("nan") if f["r2"] is None else f["r2"],
                    "coeffs": tuple(f["coeffs"]),
                    "angle_range_deg": tuple(f["angle_range_deg"]),
                    "sources": tuple(f["sources"]),
                }
            )
            for k, f in doc["fits"].items()
        }
        L = float(doc["model_finger_length_mm"])
    except ParameterError:
        raise
    except (ValueError, KeyError, TypeError, AttributeError, UnicodeDecodeError):
        raise ParameterError(f"fits={str(path)!r} is not a moment-arm fit file (format exo_gym/moment-arm-fits-v1)") from None
    if model_length_mm is not None and abs(L - model_length_mm) > 0.05:
        raise ParameterError(
            f"fits={str(path)!r} were normalised to a {L:g} mm finger, the model's is {model_length_mm:g} mm; "
            f"refit with `exo-gym fit-moment-arms --subject/--finger` of the model"
        )
    return fits


def panel_grid(n: int):
    """pyplot (headless), a figure and its axes for ``n`` moment-arm panels, 4 to a row (unused ones hidden)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ncol = min(4, n)
    nrow = math.ceil(n / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 3.0 * nrow), squeeze=False)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    return plt, fig, axes


def plot_fits(data: list[Measurement], fits: dict[str, Fit], model_length_mm: float, path: str | Path) -> Path:
    """Seed 000 Fig. 4: the normalised data (one marker per source) and the fitted curves."""
    keys = list(fits)
    plt, fig, axes = panel_grid(len(keys))
    sources = sorted({m.source for m in data})
    markers = dict(zip(sources, "osd^v<>pPX*h" * 3))
    for ax, k in zip(axes.flat, keys):
        f = fits[k]
        for src in f.sources:
            rows = [m for m in data if m.muscle == f.muscle and m.joint == f.joint and m.source == src]
            if f.posture_reported:
                ax.plot(
                    [m.angle_deg for m in rows],
                    [normalised_mm(m, model_length_mm) for m in rows],
                    markers[src],
                    ms=4,
                    ls="none",
                    label=src,
                    alpha=0.8,
                )
            else:  # no posture: the value is drawn as a band over the range it is taken to hold
                for m in rows:
                    ax.axhline(normalised_mm(m, model_length_mm), color="C1", lw=4, alpha=0.3, label=f"{src} (no posture)")
        th = np.linspace(*f.angle_range_deg, 100) if f.angle_range_deg[1] > f.angle_range_deg[0] else np.array(f.angle_range_deg)
        ax.plot(th, f(th), "k-", lw=1.8, label="fit")
        r2 = "n/a" if math.isnan(f.r2) else f"{f.r2:.2f}"
        ax.set_title(f"{f.muscle} at {f.joint.upper()} (R²={r2}, RMSE={f.rmse_mm:.2f} mm)", fontsize=9)
        ax.set_xlabel("joint flexion (deg)")
        ax.set_ylabel("moment arm (mm)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    degs = sorted({f.degree for f in fits.values()})
    fig.suptitle(
        f"Moment-arm data normalised to a {model_length_mm:.0f} mm finger, polynomial fits of degree {'/'.join(map(str, degs))}",
        fontsize=10,
    )
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=120)
    plt.close(fig)
    return p
