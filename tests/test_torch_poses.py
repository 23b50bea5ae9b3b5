"""Pose math: matrices, relative poses, rotation 6D, action assembly."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

from scipy.spatial.transform import Rotation

from maniwav_data.torch.poses import (
    assemble,
    invert_mat,
    mat_to_rot6d,
    pose9d_to_mat,
    pose_to_mat,
    relative_to,
    rot6d_to_mat,
)


def _random_poses(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.normal(0, 0.2, (n, 3)), Rotation.random(n, rng).as_rotvec()], 1)


def test_pose_to_mat_and_inverse() -> None:
    poses = _random_poses(20, 0)
    mats = pose_to_mat(poses)
    assert mats.shape == (20, 4, 4)
    np.testing.assert_allclose(mats[:, :3, :3], Rotation.from_rotvec(poses[:, 3:]).as_matrix())
    np.testing.assert_allclose(mats[:, :3, 3], poses[:, :3])
    np.testing.assert_allclose(mats[:, 3], np.tile([0, 0, 0, 1.0], (20, 1)))
    np.testing.assert_allclose(invert_mat(mats), np.linalg.inv(mats), atol=1e-12)
    assert pose_to_mat(poses.reshape(4, 5, 6)).shape == (4, 5, 4, 4)


def test_relative_pose_is_the_pose_in_the_current_frame() -> None:
    poses = _random_poses(6, 1)
    mats = pose_to_mat(poses)
    rel = relative_to(mats, mats[-1])
    np.testing.assert_allclose(rel, np.linalg.inv(mats[-1]) @ mats, atol=1e-12)
    np.testing.assert_allclose(rel[-1], np.eye(4), atol=1e-12)
    np.testing.assert_allclose(relative_to(mats, mats[-1], "abs"), mats)


def test_rot6d_is_the_first_two_rows() -> None:
    rot = Rotation.random(10, np.random.default_rng(2)).as_matrix()
    d6 = mat_to_rot6d(rot)
    np.testing.assert_array_equal(d6[:, :3], rot[:, 0, :])
    np.testing.assert_array_equal(d6[:, 3:], rot[:, 1, :])
    np.testing.assert_allclose(rot6d_to_mat(d6), rot, atol=1e-12)
    # a perturbed 6D vector still maps to a rotation matrix
    back = rot6d_to_mat(d6 + 0.05)
    np.testing.assert_allclose(
        back @ np.swapaxes(back, -1, -2), np.tile(np.eye(3), (10, 1, 1)), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(back), 1.0)


def test_assemble_shapes_and_values() -> None:
    obs = _random_poses(2, 3)
    act = _random_poses(16, 4)
    g_obs = np.array([[0.03], [0.04]])
    g_act = np.linspace(0.02, 0.08, 16)[:, None]
    pos, rot6, grip, action = assemble(obs, g_obs, act, g_act)
    assert pos.shape == (2, 3) and rot6.shape == (2, 6) and grip.shape == (2, 1)
    assert action.shape == (16, 10) and action.dtype == np.float32
    # the current pose is the origin of the relative frame
    np.testing.assert_allclose(pos[-1], 0, atol=1e-7)
    np.testing.assert_allclose(rot6[-1], [1, 0, 0, 0, 1, 0], atol=1e-7)
    base = pose_to_mat(obs[-1])
    expected = np.linalg.inv(base) @ pose_to_mat(act)
    np.testing.assert_allclose(action[:, :3], expected[:, :3, 3], atol=1e-6)
    np.testing.assert_allclose(action[:, 3:9], expected[:, :2, :3].reshape(16, 6), atol=1e-6)
    np.testing.assert_allclose(action[:, 9:], g_act, atol=1e-7)
    np.testing.assert_allclose(grip, g_obs, atol=1e-7)
    np.testing.assert_allclose(pose9d_to_mat(action[:, :9]), expected, atol=1e-5)


def test_relative_poses_do_not_depend_on_the_world_frame() -> None:
    obs, act = _random_poses(2, 5), _random_poses(16, 6)
    world = pose_to_mat(np.array([0.5, -0.2, 1.0, 0.3, -1.2, 0.7]))

    def moved(p: np.ndarray) -> np.ndarray:
        m = world @ pose_to_mat(p)
        return np.concatenate([m[:, :3, 3], Rotation.from_matrix(m[:, :3, :3]).as_rotvec()], 1)

    g = np.zeros((2, 1)), np.zeros((16, 1))
    a = assemble(obs, g[0], act, g[1])
    b = assemble(moved(obs), g[0], moved(act), g[1])
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(x, y, atol=1e-5)
    # absolute poses do move with the world
    c = assemble(moved(obs), g[0], moved(act), g[1], pose_repr="abs")
    assert np.abs(c[3] - a[3]).max() > 0.1


def test_batched_assemble_equals_per_sample() -> None:
    obs = _random_poses(8, 7).reshape(4, 2, 6)
    act = _random_poses(64, 8).reshape(4, 16, 6)
    g_obs, g_act = np.ones((4, 2, 1)), np.ones((4, 16, 1))
    batched = assemble(obs, g_obs, act, g_act)
    for i in range(4):
        single = assemble(obs[i], g_obs[i], act[i], g_act[i])
        for x, y in zip(batched, single, strict=True):
            np.testing.assert_allclose(x[i], y, atol=1e-6)
