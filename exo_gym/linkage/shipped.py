"""Seed 001's linkage designs as data: the table designs (Tables 3-4 mapped to R, its free entries fitted), the
shipped synthesised designs (``designs/linkage_<subject>_<finger>.json``, what ``exo-gym synthesize`` wrote),
their JSON form, and a design's clearance from the finger. The fitting itself is :mod:`exo_gym.linkage.synthesis`."""

from __future__ import annotations

import math

import numpy as np

from exo_gym.errors import ParameterError, check_choice
from exo_gym.linkage.mechanism import R_NAMES, Linkage, solve_raw
from exo_gym.linkage.synthesis import LINKAGE_CLOSED_DEG, LINKAGE_OPEN_DEG, R_SCALE, desired_from_gesture, r_as_dict, synthesize

#: Indices of the variables that the table mapping leaves open (guide 2's offset c2 and the alpha_2 range
#: at the open and closed hand); see :func:`exo_gym.linkage.mechanism.table_R`.
TABLE_FREE = (15, 16, 17)


#: Initial alpha_2 range for the table designs [rad] [OWN]: the open/closed angles where the table
#: mechanism's E is nearest the gesture's end points (found on a 5 deg grid).
TABLE_ALPHA2_START = (math.radians(-15.0), math.radians(-55.0))


DESIGN_DIR = __import__("pathlib").Path(__file__).with_name("designs")


def table_linkage(subject: str = "TH1", finger: str = "index", n: int = 41) -> Linkage:
    """The mechanism of seed 001 Tables 3-4 (mapping in :func:`~exo_gym.linkage.mechanism.table_R`), with
    the entries the tables leave open (c2, alpha_2 range) fitted to ``subject``'s gesture (eq. 15, every
    other entry held; max-error constraint relaxed to 50 mm)."""
    from exo_gym.linkage.mechanism import DEFAULT_BRANCH, DEFAULT_MOUNT_M, table_R

    R = table_R(subject, finger)
    lk = Linkage(
        R=tuple(R),
        branch=DEFAULT_BRANCH,
        mount_m=DEFAULT_MOUNT_M,
        alpha2_range_rad=TABLE_ALPHA2_START,
        name=f"table_{subject}_{finger}",
    )
    des = desired_from_gesture(subject, finger, mount_m=lk.mount_m, n=n)
    res = synthesize(des, lk, max_error_m=0.05, free=list(TABLE_FREE), maxiter=300)
    return Linkage(
        R=tuple(res.R),
        branch=lk.branch,
        mount_m=lk.mount_m,
        alpha2_range_rad=res.alpha2_range,
        cable_exit_m=lk.cable_exit_m,
        cable_anchor4_m=lk.cable_anchor4_m,
        name=lk.name,
    )


def linkage_to_dict(lk: Linkage) -> dict:
    """JSON-friendly description (lengths in mm, angles in deg), readable by :func:`linkage_from_dict`."""
    return {
        "name": lk.name,
        "R": r_as_dict(lk.R),
        "R_units": "mm for points and line offsets c1, c2; a, b unitless (frames as in exo_gym.linkage.mechanism)",
        "branch": list(lk.branch),
        "mount_mm": [v * 1e3 for v in lk.mount_m],
        "alpha2_open_closed_deg": [math.degrees(v) for v in lk.alpha2_range_rad],
        "cable_exit_mm": [v * 1e3 for v in lk.cable_exit_m],
        "cable_anchor4_mm": [v * 1e3 for v in lk.cable_anchor4_m],
    }


def linkage_from_dict(d: dict) -> Linkage:
    """Inverse of :func:`linkage_to_dict` (validated)."""
    try:
        R = [d["R"][k] * s for k, s in zip(R_NAMES, R_SCALE)]
        return Linkage(
            R=tuple(R),
            branch=tuple(d["branch"]),
            mount_m=tuple(v * 1e-3 for v in d["mount_mm"]),
            alpha2_range_rad=tuple(math.radians(v) for v in d["alpha2_open_closed_deg"]),
            cable_exit_m=tuple(v * 1e-3 for v in d["cable_exit_mm"]),
            cable_anchor4_m=tuple(v * 1e-3 for v in d["cable_anchor4_mm"]),
            name=str(d.get("name", "custom")),
        )
    except (KeyError, TypeError) as e:
        raise ParameterError(f"linkage description is missing or has a bad field: {e}") from None


def designed_linkage(subject: str = "TH1", finger: str = "index") -> Linkage:
    """The synthesised mechanism shipped in ``exo_gym/linkage/designs/linkage_<subject>_<finger>.json``
    (written by ``exo-gym synthesize --subject S --finger F --out exo_gym/linkage/designs``)."""
    import json

    from exo_gym.model.params import FINGERS, SUBJECTS

    check_choice("subject", subject, SUBJECTS)
    check_choice("finger", finger, FINGERS)
    path = DESIGN_DIR / f"linkage_{subject}_{finger}.json"
    if not path.is_file():
        have = sorted(p.stem.removeprefix("linkage_") for p in DESIGN_DIR.glob("linkage_*.json"))
        raise ParameterError(
            f"no synthesised design for subject={subject!r}, finger={finger!r}; valid: {', '.join(have)} "
            f"(or write one with `exo-gym synthesize --subject {subject} --finger {finger} "
            f"--out {DESIGN_DIR}`)"
        )
    return linkage_from_dict(json.loads(path.read_text()))


#: Links checked for clearance: the pin-to-pin segments of bodies 2 and 3 (body 4 sits on the intermediate
#: phalanx by design, and E on its skin), against the metacarpal and the proximal phalanx.
CLEARANCE_LINKS = (("A", "C"), ("C", "D"), ("A", "D"), ("B", "C"), ("C", "E"), ("B", "E"))


def clearance_mm(lk: Linkage, subject: str, finger: str, n: int = 41) -> float:
    """Smallest distance [mm] over the gesture between the straight pin-to-pin links of bodies 2 and 3 and
    the skin of the metacarpal (a 70 mm capsule behind the MCP, radius 1.1 r1, as the model's) and of the
    proximal phalanx (radius r1); negative = the straight link passes through the finger. The real parts
    can be shaped around the finger (seed 001 Fig. 18); this measures how much they would have to be."""
    from exo_gym.linkage.kinematics import (
        finger_lengths,
        finger_radii,
        gesture_joint_trajectory,
        phalanx_points,
        segment_distance,
        virtual_gesture,
    )

    theta, _ = gesture_joint_trajectory("open", n, closed_deg=LINKAGE_CLOSED_DEG, open_deg=LINKAGE_OPEN_DEG)
    L, r = finger_lengths(subject, finger), finger_radii(subject, finger)
    if subject != "TH2":
        theta, _ = virtual_gesture(theta, finger_lengths("TH2", finger), L)
    fp = phalanx_points(theta, L)
    a = lk.alpha2_range_rad
    s = (theta - theta[-1]) @ (theta[0] - theta[-1]) / ((theta[0] - theta[-1]) @ (theta[0] - theta[-1]))
    st = solve_raw(a[0] + (a[1] - a[0]) * s, lk.R, lk.branch)
    P = {k: v + np.asarray(lk.mount_m) for k, v in st.points.items()}
    meta = (np.tile([-0.070 * sum(L) / 0.093, 0.0], (n, 1)), np.tile([-1.1 * r[0], 0.0], (n, 1)), 1.1 * r[0])
    prox = (fp.mcp, fp.pip, r[0])
    worst = np.inf
    for p0, p1 in CLEARANCE_LINKS:
        for c0, c1, rad in (meta, prox):
            worst = min(worst, float((segment_distance(P[p0], P[p1], c0, c1) - rad).min()))
    return worst * 1e3
