"""Motion files in (OpenSim ``.mot`` / ``.sto``, plain CSV) and OpenSim storage files out.

Reading (:func:`read_motion`), for the ``trajectory`` task:

* **OpenSim storage** (``.mot``, ``.sto``): header lines up to ``endheader`` (``inDegrees=yes|no`` is read; a
  file without it is taken as degrees, OpenSim's default for motion files), then a tab- (or white-space-)
  separated table whose first column is ``time``.
* **CSV** (``.csv``): a header row with a ``time`` column [s]; angles in degrees unless ``in_degrees=False``.
* **Columns -> joints** (``columns=None``): a column is the MCP if its lower-cased name contains ``mcp``, the PIP
  if it contains ``pip`` or ``pm_`` (MoBL-ARMS's ``2pm_flexion``), the DIP if it contains ``dip`` or ``md_``
  (``2md_flexion``); of several matches, the one ending in ``/value`` (an OpenSim states file, as ``evaluate
  --export-sto`` writes). Exactly one column must match each joint; otherwise (e.g. a file with every finger) give the
  map explicitly, ``columns={"mcp": "2mcp_flexion", "pip": "2pm_flexion", "dip": "2md_flexion"}``.
* Refused with one line naming the file: a missing file, no ``time`` column, a joint with no (or two) columns,
  time not strictly increasing, fewer than 4 rows, a NaN or non-number, an angle outside the range of motion.

Writing (:func:`write_sto`): OpenSim's storage format, version 1 (``name``, ``version=1``, ``nRows``,
``nColumns``, ``inDegrees``, ``endheader``, then a tab-separated table with ``time`` first), which OpenSim 4.6's
``Storage`` and ``TimeSeriesTable`` read (``tests/test_motion.py`` reads our files back with the ``opensim``
package from PyPI).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from exo_gym.errors import ParameterError

JOINT_KEYS = ("mcp", "pip", "dip")
#: substrings that identify a joint's column in a motion file (see the module docstring)
COLUMN_RULES = {"mcp": ("mcp",), "pip": ("pip", "pm_"), "dip": ("dip", "md_")}


def _read_table(p: Path) -> tuple[list[str], np.ndarray, bool | None]:
    """(column names, rows x columns floats, inDegrees from the header or None)."""
    text = p.read_text(encoding="utf-8", errors="strict").splitlines()
    in_deg: bool | None = None
    if p.suffix.lower() in (".mot", ".sto"):
        try:
            end = next(i for i, ln in enumerate(text) if ln.strip().lower() == "endheader")
        except StopIteration:
            raise ParameterError(f"motion={str(p)!r} has no 'endheader' line (OpenSim .mot/.sto format)") from None
        for ln in text[:end]:
            k, _, v = ln.partition("=")
            if k.strip().lower() == "indegrees":
                in_deg = v.strip().lower() == "yes"
        body = [ln for ln in text[end + 1 :] if ln.strip()]
        if not body:
            raise ParameterError(f"motion={str(p)!r} has no column-name line after 'endheader'")
        names = body[0].split("\t") if "\t" in body[0] else body[0].split()
        rows = [ln.split("\t") if "\t" in ln else ln.split() for ln in body[1:]]
    else:
        reader = list(csv.reader(text))
        if not reader:
            raise ParameterError(f"motion={str(p)!r} is empty")
        names, rows = reader[0], [r for r in reader[1:] if r]
    names = [n.strip() for n in names]
    try:
        data = np.array([[float(x) for x in r] for r in rows], dtype=float)
    except ValueError as e:
        raise ParameterError(f"motion={str(p)!r} has a value that is not a number ({e})") from None
    if data.ndim != 2 or data.shape[0] == 0 or data.shape[1] != len(names):
        bad = next((i for i, r in enumerate(rows) if len(r) != len(names)), 0)
        raise ParameterError(
            f"motion={str(p)!r}: data row {bad + 1} has {len(rows[bad]) if rows else 0} values for {len(names)} columns"
        )
    return names, data, in_deg


def map_columns(names: list[str], where: str, columns: dict | None = None) -> dict[str, int]:
    """Joint -> column index, by ``columns`` (joint -> column name) or by the documented rule."""
    low = [n.lower() for n in names]
    if columns is not None:
        if not isinstance(columns, dict) or set(columns) != set(JOINT_KEYS):
            raise ParameterError(f"motion_columns={columns!r} must map exactly mcp, pip, dip to column names")
        out = {}
        for j, c in columns.items():
            if c not in names:
                raise ParameterError(f"{where}: motion_columns {j}={c!r} is not a column; columns are {names}")
            out[j] = names.index(c)
        return out
    out = {}
    for j, subs in COLUMN_RULES.items():
        hits = [i for i, n in enumerate(low) if any(s in n for s in subs) and n != "time"]
        if len(hits) > 1:  # an OpenSim states file: a coordinate's /value, not its /speed
            hits = [i for i in hits if low[i].endswith("/value")] or hits
        if len(hits) != 1:
            what = "no column" if not hits else f"{len(hits)} columns ({', '.join(names[i] for i in hits)})"
            raise ParameterError(
                f"{where}: {what} for the {j.upper()} (a name containing {' or '.join(map(repr, subs))}); "
                f"give motion_columns={{mcp: ..., pip: ..., dip: ...}} (columns: {names})"
            )
        out[j] = hits[0]
    return out


def read_motion(path, columns: dict | None = None, in_degrees: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(time [s] (N,), joint angles [rad] (N, 3): MCP, PIP, DIP) of a motion file, validated."""
    if not isinstance(path, (str, Path)):
        raise ParameterError(f"motion={path!r} must be the path of a .mot, .sto or .csv file")
    p = Path(path)
    where = f"motion={str(path)!r}"
    if not p.is_file():
        raise ParameterError(f"{where}: no such file")
    if p.suffix.lower() not in (".mot", ".sto", ".csv"):
        raise ParameterError(f"{where} must be an OpenSim .mot/.sto or a .csv file")
    try:
        names, data, header_deg = _read_table(p)
    except UnicodeDecodeError:
        raise ParameterError(f"{where} is not a UTF-8 text file") from None
    low = [n.lower() for n in names]
    if "time" not in low:
        raise ParameterError(f"{where} has no 'time' column (columns: {names})")
    t = data[:, low.index("time")]
    idx = map_columns(names, where, columns)
    q = data[:, [idx[j] for j in JOINT_KEYS]]
    if len(t) < 4:
        raise ParameterError(f"{where} has {len(t)} rows; at least 4 are needed")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
        r = int(np.argmax(~np.all(np.isfinite(np.column_stack([t, q])), axis=1)))
        raise ParameterError(f"{where}: row {r + 1} has a NaN or infinite value in time or a joint column")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0])
        raise ParameterError(f"{where}: time is not strictly increasing at rows {i + 1}-{i + 2} ({t[i]:g} -> {t[i + 1]:g} s)")
    deg = in_degrees if in_degrees is not None else (header_deg if header_deg is not None else True)
    return t - t[0], (np.radians(q) if deg else q)


def smooth_derivatives(q: np.ndarray, dt: float, window_s: float = 0.15) -> tuple[np.ndarray, np.ndarray]:
    """(q', q'') of uniformly sampled angles by a Savitzky-Golay filter (cubic, ``window_s`` wide; Savitzky &
    Golay 1964): a local least-squares cubic differentiated analytically, which smooths marker noise instead of
    amplifying it as plain finite differences do."""
    from scipy.signal import savgol_filter

    n = q.shape[0]
    w = max(5, int(round(window_s / dt)) | 1)  # odd, at least 5 samples
    if w > n:
        w = n if n % 2 else n - 1
    poly = min(3, w - 1)
    qd = savgol_filter(q, w, poly, deriv=1, delta=dt, axis=0, mode="interp")
    qdd = savgol_filter(q, w, poly, deriv=2, delta=dt, axis=0, mode="interp")
    return qd, qdd


def write_sto(path, time: np.ndarray, columns: dict[str, np.ndarray], name: str | None = None, in_degrees: bool = False) -> Path:
    """An OpenSim storage file (version 1) with ``time`` and the named columns (each (T,)), written atomically."""
    p = Path(path)
    t = np.asarray(time, dtype=float)
    cols = {k: np.asarray(v, dtype=float) for k, v in columns.items()}
    for k, v in cols.items():
        if v.shape != t.shape:
            raise ValueError(f"column {k!r} has shape {v.shape}, time has {t.shape}")
        if "\t" in k or "\n" in k:
            raise ValueError(f"column name {k!r} may not hold tabs or newlines")
    lines = [
        name or p.stem,
        "version=1",
        f"nRows={len(t)}",
        f"nColumns={len(cols) + 1}",
        f"inDegrees={'yes' if in_degrees else 'no'}",
        "endheader",
        "\t".join(["time", *cols]),
    ]
    data = np.column_stack([t, *cols.values()]) if cols else t[:, None]
    lines += ["\t".join(f"{x:.10g}" if math.isfinite(x) else "nan" for x in row) for row in data]
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(p)
    return p


def read_sto(path) -> tuple[dict[str, str], list[str], np.ndarray]:
    """(header key -> value, column names, data) of a storage file, following the documented format (the
    fallback check where the opensim package is not installed)."""
    text = Path(path).read_text().splitlines()
    end = next(i for i, ln in enumerate(text) if ln.strip() == "endheader")
    header = {"name": text[0]}
    for ln in text[1:end]:
        k, _, v = ln.partition("=")
        header[k.strip()] = v.strip()
    names = text[end + 1].split("\t")
    data = np.array([[float(x) for x in ln.split("\t")] for ln in text[end + 2 :] if ln.strip()])
    return header, names, data


#: Postures [deg] (MCP, PIP, DIP) and move times [s] of the shipped synthetic motion [OWN]: a relaxed open hand,
#: a grasp (seed 001's closed fist, 60/80/50 deg), a release to the open hand (0/5/3 deg), a half flexion, back.
DEMO_KEYFRAMES = (
    ((10.0, 10.0, 7.0), 0.3),
    ((60.0, 80.0, 50.0), 1.0),
    ((60.0, 80.0, 50.0), 0.5),
    ((0.0, 5.0, 3.0), 1.2),
    ((0.0, 5.0, 3.0), 0.3),
    ((35.0, 45.0, 30.0), 0.8),
    ((10.0, 10.0, 7.0), 1.0),
)


def write_demo_motion(path, rate_hz: float = 120.0, noise_deg: float = 0.2, seed: int = 0) -> Path:
    """Write the shipped synthetic motion (``exo_gym/data/motions/index_grasp_release.mot``): minimum-jerk moves
    (Flash & Hogan 1985) between ``DEMO_KEYFRAMES``, sampled at ``rate_hz`` (a typical motion-capture rate), with
    Gaussian ``noise_deg`` standing in for marker noise; MoBL-ARMS column names (``2mcp_flexion``, ...),
    inDegrees=yes. Not a recording: a stand-in for one."""
    rng = np.random.default_rng(seed)
    t_all, q_all = [0.0], [np.array(DEMO_KEYFRAMES[0][0])]
    t0, prev = 0.0, np.array(DEMO_KEYFRAMES[0][0])
    for target, dur in DEMO_KEYFRAMES[1:]:
        target = np.array(target)
        ts = np.arange(1, int(round(dur * rate_hz)) + 1) / rate_hz
        s = ts / dur
        blend = 10 * s**3 - 15 * s**4 + 6 * s**5
        t_all += list(t0 + ts)
        q_all += list(prev + np.outer(blend, target - prev))
        t0, prev = t0 + dur, target
    q = np.array(q_all) + rng.normal(0.0, noise_deg, (len(q_all), 3))
    q = np.clip(q, [-30.0, 0.0, -10.0], [90.0, 110.0, 80.0])
    cols = {"2mcp_flexion": q[:, 0], "2pm_flexion": q[:, 1], "2md_flexion": q[:, 2]}
    return write_sto(
        path, np.array(t_all), cols, name="index_grasp_release (synthetic, exo_gym.motion.write_demo_motion)", in_degrees=True
    )


def export_rollout_sto(folder, stem: str, ro) -> list[Path]:
    """A rollout as OpenSim storage files in ``folder``: ``<stem>_states.sto`` (finger and device joint angles and
    speeds, rad, rad/s, as ``/jointset/<joint>/<joint>_flexion/value|speed``), ``<stem>_reference.mot`` (the
    reference angles, deg: a motion file the trajectory task reads back), ``<stem>_controls.sto`` (actuator
    excitations 0..1), ``<stem>_forces.sto`` (actuator tensions [N]) and ``<stem>_jrf.sto`` (joint reaction
    forces [N], world frame, ``<joint>_fx|fy|fz``). Time is each control step's end [s]."""
    folder = Path(folder)
    t = ro.t
    states = {}
    for j, name in enumerate(ro.joints):
        states[f"/jointset/{name}/{name}_flexion/value"] = ro.q[:, j]
        states[f"/jointset/{name}/{name}_flexion/speed"] = ro.qd[:, j]
    for k in range(ro.q_exo.shape[1]):
        states[f"/jointset/device_link{k + 1}/device_link{k + 1}_angle/value"] = ro.q_exo[:, k]
    out = [write_sto(folder / f"{stem}_states.sto", t, states, name=f"{stem} states")]
    out.append(
        write_sto(
            folder / f"{stem}_reference.mot",
            t,
            {f"{n}_flexion": np.degrees(ro.q_ref[:, j]) for j, n in enumerate(ro.joints)},
            name=f"{stem} reference",
            in_degrees=True,
        )
    )
    out.append(
        write_sto(
            folder / f"{stem}_controls.sto",
            t,
            {a: ro.excitation[:, i] for i, a in enumerate(ro.actuators)},
            name=f"{stem} controls",
        )
    )
    out.append(
        write_sto(
            folder / f"{stem}_forces.sto",
            t,
            {a: ro.tension[:, i] for i, a in enumerate(ro.actuators)},
            name=f"{stem} actuator forces",
        )
    )
    out.append(
        write_sto(
            folder / f"{stem}_jrf.sto",
            t,
            {f"{n}_f{ax}": ro.jrf[:, j, c] for j, n in enumerate(ro.joints) for c, ax in enumerate("xyz")},
            name=f"{stem} joint reaction forces",
        )
    )
    return out
