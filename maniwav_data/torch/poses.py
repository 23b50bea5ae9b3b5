"""End-effector poses as the policy sees them: 4x4 matrices, relative to the current pose,
rotation as 6D.

A pose is UMI's ``(x, y, z, rx, ry, rz)``: position in metres and a rotation vector in
radians (``robot0_eef_pos`` and ``robot0_eef_rot_axis_angle`` side by side). The policy's
10-D action is position (3), the first two *rows* of the rotation matrix (6, UMI's
``mat_to_rot6d``) and gripper width (1). Pure numpy + scipy.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from maniwav_data.errors import ConfigError


def pose_to_mat(pose: np.ndarray) -> np.ndarray:
    """``(..., 6)`` position + rotation vector -> ``(..., 4, 4) float64`` homogeneous matrices."""
    pose = np.asarray(pose, np.float64)
    if pose.shape[-1] != 6:
        raise ConfigError(f"a pose has 6 values (x, y, z, rx, ry, rz), got shape {pose.shape}")
    lead = pose.shape[:-1]
    mat = np.zeros((*lead, 4, 4), np.float64)
    rot = Rotation.from_rotvec(pose.reshape(-1, 6)[:, 3:]).as_matrix()
    mat[..., :3, :3] = rot.reshape((*lead, 3, 3))
    mat[..., :3, 3] = pose[..., :3]
    mat[..., 3, 3] = 1.0
    return mat


def invert_mat(mat: np.ndarray) -> np.ndarray:
    """``(..., 4, 4)`` rigid transforms -> their inverses (``R^T``, ``-R^T t``)."""
    rot_t = np.swapaxes(mat[..., :3, :3], -1, -2)
    out = np.zeros_like(mat)
    out[..., :3, :3] = rot_t
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rot_t, mat[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def relative_to(mats: np.ndarray, base: np.ndarray, pose_repr: str = "relative") -> np.ndarray:
    """Express ``(..., 4, 4)`` poses in ``pose_repr``.

    ``relative``: ``inv(base) @ T``, the pose in the frame of ``base`` (the current pose),
    UMI's ``convert_pose_mat_rep(..., pose_rep="relative")``. ``abs``: unchanged.
    """
    if pose_repr == "abs":
        return np.asarray(mats, np.float64)
    if pose_repr != "relative":
        raise ConfigError(f"unknown pose representation {pose_repr!r}")
    return np.einsum("ij,...jk->...ik", invert_mat(np.asarray(base, np.float64)), mats)


def mat_to_rot6d(mat: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` (or ``(..., 4, 4)``) -> ``(..., 6)``: the first two rows of the
    rotation matrix, row-major (UMI's ``mat_to_rot6d``)."""
    rot = np.asarray(mat)[..., :3, :3]
    return rot[..., :2, :].reshape((*rot.shape[:-2], 6))


def rot6d_to_mat(d6: np.ndarray) -> np.ndarray:
    """``(..., 6)`` -> ``(..., 3, 3)`` by Gram-Schmidt (the inverse of :func:`mat_to_rot6d`
    for rotation matrices; the policy's outputs are mapped back with it)."""
    d6 = np.asarray(d6, np.float64)
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = a1 / np.maximum(np.linalg.norm(a1, axis=-1, keepdims=True), 1e-12)
    b2 = a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1
    b2 = b2 / np.maximum(np.linalg.norm(b2, axis=-1, keepdims=True), 1e-12)
    b3 = np.cross(b1, b2)
    return np.stack([b1, b2, b3], axis=-2)


def mat_to_pose9d(mat: np.ndarray) -> np.ndarray:
    """``(..., 4, 4)`` -> ``(..., 9)``: position (3) and rotation 6D (6)."""
    return np.concatenate([mat[..., :3, 3], mat_to_rot6d(mat)], axis=-1)


def pose9d_to_mat(d9: np.ndarray) -> np.ndarray:
    """``(..., 9)`` position + rotation 6D -> ``(..., 4, 4)``."""
    d9 = np.asarray(d9, np.float64)
    out = np.zeros((*d9.shape[:-1], 4, 4), np.float64)
    out[..., :3, :3] = rot6d_to_mat(d9[..., 3:])
    out[..., :3, 3] = d9[..., :3]
    out[..., 3, 3] = 1.0
    return out


def assemble(
    obs_pose: np.ndarray,
    obs_gripper: np.ndarray,
    action_pose: np.ndarray,
    action_gripper: np.ndarray,
    pose_repr: str = "relative",
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Observation and action arrays of one sample (or a batch of samples).

    Args:
        obs_pose: ``(..., To, 6)`` observed poses; the last step is the current pose.
        obs_gripper: ``(..., To, 1)`` observed gripper widths (m).
        action_pose: ``(..., Ta, 6)`` poses of the action steps.
        action_gripper: ``(..., Ta, 1)`` gripper widths of the action steps (m).
        pose_repr: ``relative`` (to the current pose) or ``abs``.

    Returns:
        ``(eef_pos (..., To, 3), eef_rot6d (..., To, 6), gripper (..., To, 1),
        action (..., Ta, 10))``, float32.
    """
    obs_mat = pose_to_mat(obs_pose)
    act_mat = pose_to_mat(action_pose)
    if pose_repr == "relative":
        base_inv = invert_mat(obs_mat[..., -1:, :, :])  # (..., 1, 4, 4), broadcast over steps
        obs_mat = base_inv @ obs_mat
        act_mat = base_inv @ act_mat
    elif pose_repr != "abs":
        raise ConfigError(f"unknown pose representation {pose_repr!r}")
    obs9 = mat_to_pose9d(obs_mat)
    action = np.concatenate([mat_to_pose9d(act_mat), np.asarray(action_gripper)], axis=-1)
    return (
        obs9[..., :3].astype(np.float32),
        obs9[..., 3:].astype(np.float32),
        np.asarray(obs_gripper, np.float32),
        action.astype(np.float32),
    )
