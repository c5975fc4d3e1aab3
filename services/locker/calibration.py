"""Calibration of the marker -> depth-view mapping (paper eq 4-5), and its file.

Procedure (paper section 3.1.3): the subject stands at the depth view's centre (pose
"centre"), then near its edge (pose "edge"); at each pose the marker centroid m (IR
midpoint frame) and the subject's body pixel k (depth midpoint frame) are averaged over a
few frames. Eq 4: m_0 is the marker at the centre pose. Eq 5: s = k_e / (m_e - m_0) per axis.

Generalisation: the subject never stands exactly on the depth origin, so with the body at
k_c (not 0) at the centre pose, s = (k_e - k_c) / (m_e - m_c) and m_0 = m_c - k_c / s,
which keeps eq 6 (m_k = s * (m - m_0)) exact at both poses; with k_c = 0 it is the paper's.
The same two poses also give the angular mode's mounting yaw and pitch of the IR camera.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from services.common.files import FileRefused, read_text
from services.common.optics import focal_px


def calibration_offset(m, m_0) -> np.ndarray:
    """Eq 4: offset-calibrated marker m_c = m - m_0 (IR midpoint frame, px)."""
    return np.asarray(m, dtype=float) - np.asarray(m_0, dtype=float)


def scaling_factor(k_e, m_e, m_0, k_0=(0.0, 0.0), min_px: float = 1.0) -> np.ndarray:
    """Eq 5: s = (k_e - k_0) / (m_e - m_0) per axis; an axis moved < min_px keeps s = 1."""
    dm = calibration_offset(m_e, m_0)
    dk = np.asarray(k_e, dtype=float) - np.asarray(k_0, dtype=float)
    moved = (np.abs(dm) >= min_px) & (np.abs(dk) >= min_px)
    return np.where(moved, dk / np.where(moved, dm, 1.0), 1.0)


def offset_through(m_c, k_c, s) -> np.ndarray:
    """m_0 such that eq 6 maps the centre pose's marker m_c onto its body k_c."""
    return np.asarray(m_c, dtype=float) - np.asarray(k_c, dtype=float) / np.asarray(s, float)


def angular_offsets(m_c, k_c, ir_size, ir_fov, depth_size, depth_fov) -> tuple[float, float]:
    """(yaw, pitch) rad of the IR camera against the depth camera from one pose.

    Both points are midpoint-frame pixels (x right, y down); bearing + left, elevation + up.
    """
    ir_f = [focal_px(ir_size[a], ir_fov[a]) for a in (0, 1)]
    k_f = [focal_px(depth_size[a], depth_fov[a]) for a in (0, 1)]
    yaw = math.atan(-k_c[0] / k_f[0]) - math.atan(-m_c[0] / ir_f[0])
    pitch = math.atan(-k_c[1] / k_f[1]) - math.atan(-m_c[1] / ir_f[1])
    return yaw, pitch


def calibrate(m_c, k_c, m_e, k_e, geometry: dict | None = None, min_px: float = 1.0) -> dict:
    """Both poses -> {"m0", "scale", "ir_yaw_deg", "ir_pitch_deg"} (the locker's params).

    `geometry`: {"ir_size": (W_a, H_a), "ir_fov": (h, v) rad, "depth_size": ..., "depth_fov": ...};
    without it the angular offsets are left at 0.
    """
    s = scaling_factor(k_e, m_e, m_c, k_c, min_px)
    result = {
        "m0": offset_through(m_c, k_c, s).tolist(),
        "scale": s.tolist(),
        "ir_yaw_deg": 0.0,
        "ir_pitch_deg": 0.0,
    }
    if geometry is not None:
        yaw, pitch = angular_offsets(m_c, k_c, **geometry)
        result["ir_yaw_deg"], result["ir_pitch_deg"] = math.degrees(yaw), math.degrees(pitch)
    return result


def save_calibration(path, m0, scale, ir_yaw_deg: float = 0.0, ir_pitch_deg: float = 0.0):
    """Write the calibration as a small JSON file the locker loads (param `calibration`)."""
    data = {
        "m0": [float(x) for x in m0],
        "scale": [float(x) for x in scale],
        "ir_yaw_deg": float(ir_yaw_deg),
        "ir_pitch_deg": float(ir_pitch_deg),
    }
    Path(path).write_text(json.dumps(data, indent=2) + "\n")
    return data


def load_calibration(path) -> dict:
    """Read a calibration file; missing keys are refused, so a bad file fails loudly."""
    try:
        data = json.loads(read_text(path))
    except json.JSONDecodeError as e:
        raise FileRefused(str(path), "", f"not JSON: {e}") from None
    if not isinstance(data, dict):
        raise FileRefused(str(path), "", "not a JSON object")
    missing = {"m0", "scale", "ir_yaw_deg", "ir_pitch_deg"} - set(data)
    if missing:
        raise KeyError(f"{path}: calibration lacks {', '.join(sorted(missing))}")
    return data


class CalibrationSampler:
    """Collects frames at the two poses; a frame counts only with a marker and ONE body."""

    def __init__(self):
        self.samples = {"centre": [], "edge": []}
        self.skipped = 0

    def add(self, pose: str, marker: dict | None, bodies: list[dict]) -> bool:
        """One frame at `pose`: marker body and normalised bodies (kinect.normalise_bodies)."""
        if marker is None or not marker.get("visible") or len(bodies) != 1:
            self.skipped += 1
            return False
        self.samples[pose].append((marker["centroid"], bodies[0]["offset"]))
        return True

    def pose_mean(self, pose: str) -> tuple[np.ndarray, np.ndarray]:
        """(mean marker centroid, mean body offset) at `pose`."""
        if not self.samples[pose]:
            raise ValueError(f"calibration: no usable frame at pose {pose!r}")
        m, k = zip(*self.samples[pose], strict=True)
        return np.mean(m, axis=0), np.mean(k, axis=0)

    def result(self, geometry: dict | None = None, min_px: float = 1.0) -> dict:
        m_c, k_c = self.pose_mean("centre")
        m_e, k_e = self.pose_mean("edge")
        return calibrate(m_c, k_c, m_e, k_e, geometry, min_px)
