"""Planar 3R finger of seed 001 (sec. 3.2, eq. 1-2): forward and inverse kinematics, phalanx trajectories.

Two planar frames are used, both with the MCP joint centre at the origin and the extended finger along +x:

* the **seed frame** of eq. 1 (``fk``/``ik``): (x, y) with y **palmar**, so that the joint angles are positive
  in flexion and counter-clockwise, exactly as eq. 1 is written;
* the **model plane** (``phalanx_points`` and everything in ``mechanism``/``synthesis``): the x-z plane of
  :mod:`exo_gym.model.build` (x distal, z **dorsal**, hinges about +y, positive = flexion), i.e.
  z = -y. The exoskeleton sits on the dorsal side, so its frames use this plane.

Lengths in metres, angles in radians. Phalanx lengths and radii come from seed 001 Tables 1-2
(:data:`exo_gym.model.params.SUBJECT_TABLES_CM`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from exo_gym.errors import ParameterError, check_choice, check_vector
from exo_gym.model.params import FINGERS, SUBJECT_TABLES_CM, SUBJECTS

#: Elbow branches of the inverse kinematics: +1 gives PIP flexion >= 0 (the physiological branch), -1 the
#: mirrored (hyperextended PIP) branch.
ELBOWS = (1, -1)


def finger_lengths(subject: str = "TH1", finger: str = "index") -> tuple[float, float, float]:
    """Phalanx lengths l1, l2, l3 [m] of a subject's finger (seed 001 Tables 1-2)."""
    check_choice("subject", subject, SUBJECTS)
    check_choice("finger", finger, FINGERS)
    return tuple(seg[0] / 100.0 for seg in SUBJECT_TABLES_CM[subject][finger])  # type: ignore[return-value]


def finger_radii(subject: str = "TH1", finger: str = "index") -> tuple[float, float, float]:
    """Phalanx radii r1, r2, r3 [m] of a subject's finger (seed 001 Tables 1-2)."""
    check_choice("subject", subject, SUBJECTS)
    check_choice("finger", finger, FINGERS)
    return tuple(seg[1] / 100.0 for seg in SUBJECT_TABLES_CM[subject][finger])  # type: ignore[return-value]


def _lengths(lengths) -> np.ndarray:
    return np.array(check_vector("lengths", lengths, 3, 1e-4, 1.0))


def fk(theta, lengths) -> np.ndarray:
    """Seed 001 eq. 1: fingertip pose (p_x, p_y, phi) in the seed frame for joint angles (..., 3) [rad].

    Returns an array (..., 3): p_x, p_y [m] (y palmar) and phi = theta1 + theta2 + theta3 [rad].
    """
    th = np.asarray(theta, dtype=float)
    if th.shape[-1:] != (3,):
        raise ParameterError(f"theta has shape {th.shape}; expected (..., 3) joint angles in rad")
    l1, l2, l3 = _lengths(lengths)
    a1 = th[..., 0]
    a12 = a1 + th[..., 1]
    a123 = a12 + th[..., 2]
    px = l1 * np.cos(a1) + l2 * np.cos(a12) + l3 * np.cos(a123)
    py = l1 * np.sin(a1) + l2 * np.sin(a12) + l3 * np.sin(a123)
    return np.stack([px, py, a123], axis=-1)


def ik(pose, lengths, elbow: int = 1) -> np.ndarray:
    """Seed 001 eq. 2: joint angles (..., 3) [rad] reaching fingertip poses (..., 3) = (p_x, p_y, phi).

    The DIP joint centre W = P - l3 (cos phi, sin phi) is placed first; the 2R sub-chain l1, l2 reaches it
    with cos(theta2) = (|W|^2 - l1^2 - l2^2) / (2 l1 l2), sin(theta2) = elbow * sqrt(1 - cos^2) (seed 001
    writes c1, c2 with the pose P; they hold for the 2R sub-chain, i.e. for W), theta1 from atan2 (the
    seed's s1 = +/- sqrt(1 - c1^2) leaves the sign open; atan2 of the two components fixes it), and

        theta3 = phi - theta1 - theta2.

    NOTE: seed 001 eq. 2 prints ``theta3 = phi - theta1 + theta2``; that is a typo, since eq. 1 defines
    phi = theta1 + theta2 + theta3. We implement the correct ``phi - theta1 - theta2``.

    ``elbow`` = +1 (PIP flexed, the physiological branch) or -1. An unreachable pose raises
    ``ParameterError`` naming the pose, its DIP-centre distance and the reachable range [|l1 - l2|, l1 + l2].
    """
    if elbow not in ELBOWS:
        raise ParameterError(f"elbow={elbow!r} is unknown; valid values are 1, -1")
    P = np.asarray(pose, dtype=float)
    if P.shape[-1:] != (3,) or not np.all(np.isfinite(P)):
        raise ParameterError(f"pose has shape {P.shape}; expected finite (..., 3) poses (p_x, p_y [m], phi [rad])")
    l1, l2, l3 = _lengths(lengths)
    wx = P[..., 0] - l3 * np.cos(P[..., 2])
    wy = P[..., 1] - l3 * np.sin(P[..., 2])
    r2 = wx * wx + wy * wy
    r = np.sqrt(r2)
    lo, hi = abs(l1 - l2), l1 + l2
    tol = 1e-9 * hi
    bad = (r > hi + tol) | (r < lo - tol)
    if np.any(bad):
        k = np.unravel_index(int(np.argmax(bad)), bad.shape) if bad.ndim else ()
        p = P[k] if bad.ndim else P
        raise ParameterError(
            f"pose=({p[0]:.4g} m, {p[1]:.4g} m, {math.degrees(p[2]):.4g} deg) is unreachable: its DIP centre lies "
            f"{float(r[k]) * 1e3:.4g} mm from the MCP; valid range is [{lo * 1e3:.4g}, {hi * 1e3:.4g}] mm "
            f"(lengths {l1 * 1e3:.4g}, {l2 * 1e3:.4g}, {l3 * 1e3:.4g} mm)"
        )
    c2 = np.clip((r2 - l1 * l1 - l2 * l2) / (2 * l1 * l2), -1.0, 1.0)
    s2 = elbow * np.sqrt(1.0 - c2 * c2)
    th2 = np.arctan2(s2, c2)
    th1 = np.arctan2(wy, wx) - np.arctan2(l2 * s2, l1 + l2 * c2)
    th1 = (th1 + np.pi) % (2 * np.pi) - np.pi
    th3 = P[..., 2] - th1 - th2  # the correct form of eq. 2 (the seed prints + theta2)
    th3 = (th3 + np.pi) % (2 * np.pi) - np.pi
    return np.stack([th1, th2, th3], axis=-1)


@dataclass(frozen=True)
class PhalanxPoints:
    """Points of the finger in the model plane (x distal, z dorsal) [m]; each array (T, 2)."""

    mcp: np.ndarray
    pip: np.ndarray
    dip: np.ndarray
    tip: np.ndarray
    mid: tuple[np.ndarray, np.ndarray, np.ndarray]  # midpoints of proximal, intermediate, distal phalanx
    dorsal: tuple[np.ndarray, np.ndarray, np.ndarray]  # midpoint + offset along the dorsal normal
    angle: tuple[np.ndarray, np.ndarray, np.ndarray]  # absolute flexion angle of each phalanx [rad]


def phalanx_points(theta, lengths, dorsal_offsets=(0.0, 0.0, 0.0)) -> PhalanxPoints:
    """Joint centres, fingertip, phalanx midpoints and dorsal points for joint trajectories (T, 3) [rad].

    ``dorsal_offsets`` [m] move each midpoint along its phalanx's dorsal normal (e.g. the phalanx radius:
    the skin on the back of the phalanx, where a coupling cuff sits). Model-plane coordinates: z = -y of
    the seed frame.
    """
    th = np.atleast_2d(np.asarray(theta, dtype=float))
    if th.shape[-1] != 3 or th.ndim != 2:
        raise ParameterError(f"theta has shape {np.shape(theta)}; expected (T, 3) joint angles in rad")
    L = _lengths(lengths)
    off = check_vector("dorsal_offsets", dorsal_offsets, 3, -0.1, 0.1)
    cum = np.cumsum(th, axis=1)  # absolute flexion angle of each phalanx
    d = np.stack([np.cos(cum), -np.sin(cum)], axis=-1)  # (T, 3, 2) unit vectors along the phalanges
    n = np.stack([np.sin(cum), np.cos(cum)], axis=-1)  # dorsal normals (d rotated +90 deg in x-z)
    joints = [np.zeros((len(th), 2))]
    for i in range(3):
        joints.append(joints[-1] + L[i] * d[:, i])
    mids = tuple(joints[i] + 0.5 * L[i] * d[:, i] for i in range(3))
    dors = tuple(mids[i] + off[i] * n[:, i] for i in range(3))
    return PhalanxPoints(
        mcp=joints[0],
        pip=joints[1],
        dip=joints[2],
        tip=joints[3],
        mid=mids,
        dorsal=dors,  # type: ignore[arg-type]
        angle=(cum[:, 0], cum[:, 1], cum[:, 2]),
    )


def gesture_joint_trajectory(gesture: str = "open", n: int = 41, closed_deg=None, open_deg=None) -> tuple[np.ndarray, np.ndarray]:
    """Joint trajectory (n, 3) [rad] of seed 001's opening or closing gesture, with its times (n,) [s].

    Seed 001 extracts TH2's joint trajectories from MoCap (its Fig. 7, not in the seed text); we use the
    minimum-jerk gesture of :class:`exo_gym.tasks.OpenClose` (2.5 s, closed (60, 80, 50) deg to open
    (0, 5, 3) deg by default) as that TH2 trajectory [OWN], sampled at ``n`` instants.
    """
    from exo_gym.tasks import OpenClose

    if gesture not in ("open", "close"):
        raise ParameterError(f"gesture={gesture!r} is unknown; valid values are 'open', 'close'")
    if int(n) != n or not 2 <= n <= 100000:
        raise ParameterError(f"n={n!r} must be an integer in [2, 100000]")
    kw = {}
    if closed_deg is not None:
        kw["closed_deg"] = tuple(closed_deg)
    if open_deg is not None:
        kw["open_deg"] = tuple(open_deg)
    task = OpenClose(gesture=gesture, hold_s=0.0, **kw)
    T = task.open_s if gesture == "open" else task.close_s
    t = np.linspace(0.0, T, int(n))
    return task.reference(t).q, t


def virtual_gesture(theta_source, source_lengths, target_lengths, elbow: int = 1) -> tuple[np.ndarray, PhalanxPoints]:
    """Seed 001's "virtual" gesture (sec. 3.4): the source hand's fingertip poses -> its joint angles by
    IK (eq. 2) -> the same joint angles applied to the target hand (eq. 1).

    ``theta_source`` (T, 3) [rad] is the source's (TH2's) joint trajectory; the source fingertip poses are
    computed with eq. 1 and inverted with eq. 2 as the seed does with its MoCap data. Returns the joint
    trajectory and the target hand's points (model plane).
    """
    poses = fk(theta_source, source_lengths)
    theta = ik(poses, source_lengths, elbow=elbow)
    return theta, phalanx_points(theta, target_lengths)


def segment_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Distance between planar segments a-b and c-d, row by row (arrays (N, 2)) [m]; 0 where they cross."""

    def point_seg(p, s0, s1):
        v = s1 - s0
        t = np.clip(np.einsum("ij,ij->i", p - s0, v) / np.maximum(np.einsum("ij,ij->i", v, v), 1e-18), 0.0, 1.0)
        return np.linalg.norm(p - (s0 + t[:, None] * v), axis=1)

    def cross(u, v):
        return u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]

    crossing = (np.sign(cross(b - a, c - a)) != np.sign(cross(b - a, d - a))) & (
        np.sign(cross(d - c, a - c)) != np.sign(cross(d - c, b - c))
    )
    dist = np.minimum.reduce([point_seg(a, c, d), point_seg(b, c, d), point_seg(c, a, b), point_seg(d, a, b)])
    return np.where(crossing, 0.0, dist)
