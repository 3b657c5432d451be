"""Frames ``Trans(x, y, z) · Rz(rz) · Ry(ry) · Rx(rx)`` and rotation helpers, vectorized.

Interface values are mm and degrees; ``*_rad`` helpers take radians.
"""

from __future__ import annotations

import numpy as np


def matrix_from_rpy_rad(rpy: np.ndarray) -> np.ndarray:
    """Rotation ``Rz(rz) Ry(ry) Rx(rx)`` from ``rpy = (rx, ry, rz)`` in rad; shape (..., 3, 3)."""
    rpy = np.asarray(rpy, dtype=float)
    cx, cy, cz = np.cos(rpy[..., 0]), np.cos(rpy[..., 1]), np.cos(rpy[..., 2])
    sx, sy, sz = np.sin(rpy[..., 0]), np.sin(rpy[..., 1]), np.sin(rpy[..., 2])
    out = np.empty(rpy.shape[:-1] + (3, 3))
    out[..., 0, 0] = cz * cy
    out[..., 0, 1] = cz * sy * sx - sz * cx
    out[..., 0, 2] = cz * sy * cx + sz * sx
    out[..., 1, 0] = sz * cy
    out[..., 1, 1] = sz * sy * sx + cz * cx
    out[..., 1, 2] = sz * sy * cx - cz * sx
    out[..., 2, 0] = -sy
    out[..., 2, 1] = cy * sx
    out[..., 2, 2] = cy * cx
    return out


def rpy_rad_from_matrix(rot: np.ndarray) -> np.ndarray:
    """``(rx, ry, rz)`` in rad with ``R = Rz Ry Rx``; ry in [-pi/2, pi/2]; shape (..., 3)."""
    rot = np.asarray(rot, dtype=float)
    ry = np.arcsin(np.clip(-rot[..., 2, 0], -1.0, 1.0))
    rz = np.arctan2(rot[..., 1, 0], rot[..., 0, 0])
    rx = np.arctan2(rot[..., 2, 1], rot[..., 2, 2])
    return np.stack([rx, ry, rz], axis=-1)


def transform_from_frame(frame: np.ndarray) -> np.ndarray:
    """4 × 4 transforms from frames ``(x, y, z, rx, ry, rz)`` in mm and degrees; (..., 4, 4)."""
    frame = np.asarray(frame, dtype=float)
    out = np.zeros(frame.shape[:-1] + (4, 4))
    out[..., :3, :3] = matrix_from_rpy_rad(np.radians(frame[..., 3:6]))
    out[..., :3, 3] = frame[..., :3]
    out[..., 3, 3] = 1.0
    return out


def frame_from_transform(transform: np.ndarray) -> np.ndarray:
    """Frames ``(x, y, z, rx, ry, rz)`` in mm and degrees from 4 × 4 transforms; (..., 6)."""
    transform = np.asarray(transform, dtype=float)
    return np.concatenate(
        [transform[..., :3, 3], np.degrees(rpy_rad_from_matrix(transform[..., :3, :3]))], axis=-1
    )


def rotation_error_rad(r_measured: np.ndarray, r_model: np.ndarray) -> np.ndarray:
    """Small-angle orientation error δφ (rad, base frame) with ``R_meas ≈ (I + [δφ]×) R_model``.

    Uses the exact rotation vector of ``R_meas · R_modelᵀ`` (log map); shape (..., 3).
    """
    d = np.einsum("...ij,...kj->...ik", r_measured, r_model)
    cos = np.clip((np.trace(d, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    vee = np.stack(
        [d[..., 2, 1] - d[..., 1, 2], d[..., 0, 2] - d[..., 2, 0], d[..., 1, 0] - d[..., 0, 1]],
        axis=-1,
    )
    sin = np.sin(angle)
    # angle / (2 sin angle) → 1/2 as angle → 0; rotations near pi are not small-angle errors.
    scale = np.where(sin > 1e-9, angle / (2.0 * np.maximum(sin, 1e-300)), 0.5)
    return vee * scale[..., None]
