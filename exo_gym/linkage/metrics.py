"""Metrics of the linkage device: interaction forces, cable tension and servo effort against the limits,
and transparency (seed 001 sec. 5.3: how much the device changes the natural phalanx trajectories).

Transparency = the Euclidean deviation [mm] of the dorsal skin points at the middle of the intermediate and
distal phalanges (the points the mechanism is synthesised for and the seed's phalanx markers) between a
rollout with the device and the same gesture, patient and seed without it (``device="none"``): mean and max
over time. Seed 001 measures 5-8 mm on its prototypes (TH2 max ~5 mm, TH1 max 8 mm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from exo_gym.linkage.kinematics import phalanx_points
from exo_gym.rollout import Rollout


@dataclass
class DeviceRecord:
    """Per-step device signals of one episode (rows aligned with the Rollout's)."""

    interaction_n: np.ndarray  # (T, 2) |bushing force| at the intermediate and distal phalanx
    cable_tension_n: np.ndarray  # (T,)
    servo_torque_nm: np.ndarray  # (T,)
    servo_speed_rad_s: np.ndarray  # (T,)

    @classmethod
    def empty(cls, n: int) -> DeviceRecord:
        return cls(np.zeros((n, 2)), np.zeros(n), np.zeros(n), np.zeros(n))


def device_record(ro: Rollout) -> DeviceRecord:
    """The linkage's signals of a rollout (``ro.signals``, recorded from the env's ``info`` every step)."""
    s = ro.signals
    if "cable_tension_n" not in s:
        raise ValueError("device_record: the rollout holds no linkage signals (was it run with device='linkage'?)")
    F = np.column_stack([s["interaction_mid_n"], s["interaction_dist_n"]]).reshape(-1, 2)
    return DeviceRecord(F, s["cable_tension_n"], s["servo_torque_nm"], s["servo_speed_rad_s"])


def dorsal_points(q: np.ndarray, lengths, radii) -> tuple[np.ndarray, np.ndarray]:
    """Intermediate and distal dorsal midpoints (T, 2) [m] of joint trajectories q (T, 3)."""
    p = phalanx_points(q, lengths, dorsal_offsets=radii)
    return p.dorsal[1], p.dorsal[2]


def transparency_mm(q_device: np.ndarray, q_free: np.ndarray, lengths, radii) -> dict[str, float]:
    """Mean and max deviation [mm] of the intermediate and distal dorsal midpoints between two joint
    trajectories sampled at the same times (device vs no device)."""
    n = min(len(q_device), len(q_free))
    if n == 0:
        return {k: float("nan") for k in ("inter_mean_mm", "inter_max_mm", "dist_mean_mm", "dist_max_mm", "mean_mm", "max_mm")}
    a = dorsal_points(q_device[:n], lengths, radii)
    b = dorsal_points(q_free[:n], lengths, radii)
    di = np.linalg.norm(a[0] - b[0], axis=1) * 1e3
    dd = np.linalg.norm(a[1] - b[1], axis=1) * 1e3
    return {
        "inter_mean_mm": float(di.mean()),
        "inter_max_mm": float(di.max()),
        "dist_mean_mm": float(dd.mean()),
        "dist_max_mm": float(dd.max()),
        "mean_mm": float(np.concatenate([di, dd]).mean()),
        "max_mm": float(max(di.max(), dd.max())),
    }


def gesture_transparency_mm(gesture: str, q_device: np.ndarray, q_bare: np.ndarray, lengths, radii) -> dict[str, float]:
    """``transparency_mm`` against the bare finger for the patient-driven closing; NaN for the device-driven
    opening, where the bare passive hand stays shut (the seed judges opening against the reference)."""
    if gesture == "open":
        return {"mean_mm": float("nan"), "max_mm": float("nan")}
    return transparency_mm(q_device, q_bare, lengths, radii)


DEVICE_COLUMNS = (
    "controller",
    "recovery",
    "interaction_mid_peak_n",
    "interaction_dist_peak_n",
    "interaction_rms_n",
    "cable_tension_peak_n",
    "cable_tension_limit_n",
    "servo_torque_peak_nm",
    "servo_torque_rms_nm",
    "servo_torque_limit_nm",
    "servo_speed_peak_rad_s",
    "servo_speed_limit_rad_s",
    "track_mean_mm",
    "track_max_mm",
    "transparency_mean_mm",
    "transparency_max_mm",
    "episodes",
)


def episode_summary(ro: Rollout, ro_bare: Rollout, finger, servo, gesture: str) -> dict[str, float]:
    """One episode with the device (``ro``) and the same episode on the bare finger (``ro_bare``): the device
    summary, the dorsal points' deviation from the reference (track) and from the bare finger
    (transparency, see ``gesture_transparency_mm``). ``finger``: the FingerParams; ``servo``: the ServoParams."""
    out = device_summary(device_record(ro), servo)
    tr = transparency_mm(ro.q, ro.q_ref, finger.lengths, finger.radii)
    tb = gesture_transparency_mm(gesture, ro.q, ro_bare.q, finger.lengths, finger.radii)
    out.update(
        track_mean_mm=tr["mean_mm"],
        track_max_mm=tr["max_mm"],
        transparency_mean_mm=tb["mean_mm"],
        transparency_max_mm=tb["max_mm"],
    )
    return out


def device_summary(rec: DeviceRecord, servo) -> dict[str, float]:
    """Peaks and RMS of the device signals, and the peaks as fractions of the servo's limits."""
    F = rec.interaction_n
    return {
        "interaction_mid_peak_n": float(F[:, 0].max(initial=0.0)),
        "interaction_dist_peak_n": float(F[:, 1].max(initial=0.0)),
        "interaction_rms_n": float(np.sqrt(np.mean(F**2))) if F.size else float("nan"),
        "cable_tension_peak_n": float(rec.cable_tension_n.max(initial=0.0)),
        "cable_tension_limit_n": servo.max_tension_n,
        "servo_torque_peak_nm": float(np.abs(rec.servo_torque_nm).max(initial=0.0)),
        "servo_torque_rms_nm": float(np.sqrt(np.mean(rec.servo_torque_nm**2))) if rec.servo_torque_nm.size else float("nan"),
        "servo_torque_limit_nm": servo.stall_torque_nm,
        "servo_speed_peak_rad_s": float(np.abs(rec.servo_speed_rad_s).max(initial=0.0)),
        "servo_speed_limit_rad_s": servo.no_load_speed_rad_s,
    }


def format_device_rows(rows: list[dict]) -> str:
    """The evaluate table of these metrics (means over episodes), one line per (controller, recovery)."""
    lines = [
        "linkage device (means over episodes): interaction peak N (mid / dist), cable peak N / limit, servo torque peak N m / limit, "
        "speed peak rad/s / limit, dorsal points vs reference mm (mean / max), vs bare finger mm (mean / max)"
    ]
    for d in rows:
        lines.append(
            f"  {d['controller']:<10} {d['recovery']:5.2f}  {d['interaction_mid_peak_n']:5.1f} / {d['interaction_dist_peak_n']:5.1f}  "
            f"{d['cable_tension_peak_n']:5.1f} / {d['cable_tension_limit_n']:.1f}  {d['servo_torque_peak_nm']:.3f} / {d['servo_torque_limit_nm']:.3f}  "
            f"{d['servo_speed_peak_rad_s']:.2f} / {d['servo_speed_limit_rad_s']:.2f}  {d['track_mean_mm']:.1f} / {d['track_max_mm']:.1f}  "
            f"{d['transparency_mean_mm']:.1f} / {d['transparency_max_mm']:.1f}"
        )
    return "\n".join(lines)
