"""Pose conversions: quaternion (xyzw) and RPY round trips, gimbal lock, angles, errors."""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kr6_description import poses
from kr6_description.poses import InvalidPoseError, InvalidQuaternionError

SEED = 11
N_SAMPLES = 500
ROUND_TRIP_TOL = 1e-12
SMALL_ANGLE = 1e-10
SMALL_ANGLE_TOL = 1e-15


def _random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    quat = rng.normal(size=(n, 4))
    return poses.rotation_from_quaternion(quat / np.linalg.norm(quat, axis=1, keepdims=True))


def test_quaternion_order_is_xyzw():
    assert poses.QUATERNION_ORDER == "xyzw"
    angle = 0.8
    R = poses.rotation_from_rpy([0.0, 0.0, angle])
    np.testing.assert_allclose(poses.quaternion_from_rotation(R),
                               [0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2)],
                               atol=ROUND_TRIP_TOL)


def test_quaternion_round_trip_batched_and_matches_scipy():
    rng = np.random.default_rng(SEED)
    R = _random_rotations(rng, N_SAMPLES)
    quat = poses.quaternion_from_rotation(R)
    assert quat.shape == (N_SAMPLES, 4)
    assert np.all(quat[:, 3] >= 0.0)
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=ROUND_TRIP_TOL)
    np.testing.assert_allclose(poses.rotation_from_quaternion(quat), R, atol=ROUND_TRIP_TOL)
    reference = Rotation.from_matrix(R).as_quat()  # scipy is scalar-last (xyzw) too
    reference *= np.sign(reference[:, 3:4])
    np.testing.assert_allclose(quat, reference, atol=ROUND_TRIP_TOL)


def test_quaternion_at_half_turns():
    for axis in np.eye(3):
        R = Rotation.from_rotvec(math.pi * axis).as_matrix()
        quat = poses.quaternion_from_rotation(R)
        np.testing.assert_allclose(np.abs(quat), [*axis, 0.0], atol=ROUND_TRIP_TOL)


def test_pose_position_quaternion_round_trip():
    rng = np.random.default_rng(SEED)
    R = _random_rotations(rng, N_SAMPLES)
    p = rng.uniform(-2.0, 2.0, size=(N_SAMPLES, 3))
    X = poses.pose_from_position_quaternion(p, poses.quaternion_from_rotation(R))
    p_back, quat_back = poses.position_quaternion_from_pose(X)
    np.testing.assert_allclose(p_back, p, atol=ROUND_TRIP_TOL)
    np.testing.assert_allclose(poses.rotation_from_quaternion(quat_back), R,
                               atol=ROUND_TRIP_TOL)
    single = poses.pose_from_position_quaternion(p[0], quat_back[0])
    assert single.shape == (4, 4)
    np.testing.assert_allclose(single, X[0], atol=ROUND_TRIP_TOL)


def test_quaternion_norm_check():
    np.testing.assert_allclose(poses.check_unit_quaternion([0.0, 0.0, 0.0, 1.0 + 1e-9]),
                               [0.0, 0.0, 0.0, 1.0], atol=ROUND_TRIP_TOL)
    with pytest.raises(InvalidQuaternionError, match="norm is 2"):
        poses.check_unit_quaternion([0.0, 0.0, 0.0, 2.0])
    with pytest.raises(InvalidQuaternionError, match="NaN"):
        poses.rotation_from_quaternion([0.0, math.nan, 0.0, 1.0])
    with pytest.raises(InvalidQuaternionError, match="shape"):
        poses.rotation_from_quaternion([0.0, 0.0, 1.0])


def test_rpy_round_trip_and_urdf_convention():
    rng = np.random.default_rng(SEED)
    rpy = np.column_stack([rng.uniform(-math.pi, math.pi, N_SAMPLES),
                           rng.uniform(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3, N_SAMPLES),
                           rng.uniform(-math.pi, math.pi, N_SAMPLES)])
    R = poses.rotation_from_rpy(rpy)
    np.testing.assert_allclose(poses.rpy_from_rotation(R), rpy, atol=1e-10)
    Rz, Ry, Rx = (Rotation.from_euler(a, rpy[:, i:i + 1]).as_matrix()
                  for a, i in (("z", 2), ("y", 1), ("x", 0)))
    np.testing.assert_allclose(R, Rz @ Ry @ Rx, atol=ROUND_TRIP_TOL)


@pytest.mark.parametrize("pitch", [math.pi / 2, -math.pi / 2])
def test_rpy_gimbal_lock_puts_everything_in_yaw(pitch):
    R = poses.rotation_from_rpy([0.4, pitch, -0.9])
    roll, pitch_back, yaw = poses.rpy_from_rotation(R)
    assert roll == 0.0
    assert pitch_back == pytest.approx(pitch, abs=1e-8)
    np.testing.assert_allclose(poses.rotation_from_rpy([roll, pitch_back, yaw]), R,
                               atol=1e-8)
    expected_yaw = -0.9 - 0.4 if pitch > 0 else -0.9 + 0.4
    assert yaw == pytest.approx(expected_yaw, abs=1e-8)


def test_rotation_angle_small_and_large():
    rng = np.random.default_rng(SEED)
    R = _random_rotations(rng, N_SAMPLES)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    tiny = Rotation.from_rotvec(SMALL_ANGLE * axis).as_matrix()
    assert poses.rotation_angle(R[0], R[0] @ tiny) == pytest.approx(SMALL_ANGLE,
                                                                     abs=SMALL_ANGLE_TOL)
    half = Rotation.from_rotvec(math.pi * axis).as_matrix()
    assert poses.rotation_angle(np.eye(3), half) == pytest.approx(math.pi, abs=1e-12)
    angles = rng.uniform(0.0, math.pi, N_SAMPLES)
    deltas = Rotation.from_rotvec(angles[:, None] * axis).as_matrix()
    np.testing.assert_allclose(poses.rotation_angle(R, R @ deltas), angles, atol=1e-9)


def test_pose_error():
    X_AB = np.eye(4)
    X_AB[:3, :3] = poses.rotation_from_rpy([0.2, 0.3, 0.4])
    X_AB[:3, 3] = [0.5, 0.2, -0.1]
    X_moved = X_AB.copy()
    X_moved[:3, 3] += [0.0, 0.3, 0.4]
    error = poses.pose_error(X_AB, X_moved)
    assert error.translation == pytest.approx(0.5)
    assert error.rotation == pytest.approx(0.0, abs=SMALL_ANGLE_TOL)
    batch = poses.pose_error(np.stack([X_AB, X_AB]), np.stack([X_AB, X_moved]))
    np.testing.assert_allclose(batch.translation, [0.0, 0.5], atol=ROUND_TRIP_TOL)


def test_check_pose_rejects_non_rigid():
    poses.check_pose(np.eye(4))
    bad = np.eye(4)
    bad[0, 0] = 1.1
    with pytest.raises(InvalidPoseError, match="orthonormal"):
        poses.check_pose(bad)
    bad = np.eye(4)
    bad[3, 0] = 1.0
    with pytest.raises(InvalidPoseError, match="last row"):
        poses.check_pose(bad)
    with pytest.raises(InvalidPoseError, match="shape"):
        poses.check_pose(np.eye(3))


def test_wrap_angle():
    assert poses.wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert poses.wrap_angle(-math.pi) == math.pi
    np.testing.assert_allclose(poses.wrap_angle(np.array([0.5, 7.0, -7.0])),
                               [0.5, 7.0 - 2 * math.pi, -7.0 + 2 * math.pi])


def test_docstring_examples():
    failures, tried = doctest.testmod(poses, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert tried >= 3 and failures == 0


def test_single_pose_float_paths_equal_scipy():
    """The hand-written float paths of single poses (kept for speed, bench/bench_poses.py)
    give scipy's rotations and quaternions (w >= 0), also at the half turns."""
    rng = np.random.default_rng(SEED + 1)
    quats = rng.normal(size=(500, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    quats[:4] = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    p = rng.uniform(-1.0, 1.0, size=(len(quats), 3))
    R_scipy = Rotation.from_quat(quats).as_matrix()
    q_scipy = Rotation.from_quat(quats).as_quat(canonical=True)
    for k in range(len(quats)):
        X = poses.pose_from_floats(*p[k], *quats[k])
        np.testing.assert_allclose(X[:3, :3], R_scipy[k], rtol=0, atol=1e-15)
        np.testing.assert_array_equal(X[:3, 3], p[k])
        values = poses.position_quaternion_floats(X)
        assert values[:3] == tuple(p[k])
        quat = np.array(values[3:])
        if quat[3] == 0.0:      # half turn: either sign of the axis is the same rotation
            quat *= np.sign(quat @ q_scipy[k])
        np.testing.assert_allclose(quat, q_scipy[k], rtol=0, atol=1e-15)


def test_one_rotation_takes_the_float_path_and_agrees_with_the_batched_one():
    """One quaternion, matrix or rpy triple is converted without scipy; the result equals
    the batched (scipy) conversion of the same values, also at half turns."""
    rng = np.random.default_rng(SEED)
    quat = rng.normal(size=(200, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    quat[:4] = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0, 1.0]]
    R = poses.rotation_from_quaternion(quat)
    rpy = rng.uniform(-math.pi, math.pi, size=(200, 3))
    R_rpy = poses.rotation_from_rpy(rpy)
    q_batch = poses.quaternion_from_rotation(R)
    for k in range(len(quat)):
        np.testing.assert_allclose(poses.rotation_from_quaternion(quat[k]), R[k],
                                   rtol=0, atol=ROUND_TRIP_TOL)
        np.testing.assert_allclose(poses.quaternion_from_rotation(R[k]), q_batch[k],
                                   rtol=0, atol=ROUND_TRIP_TOL)
        np.testing.assert_allclose(poses.rotation_from_rpy(rpy[k]), R_rpy[k],
                                   rtol=0, atol=ROUND_TRIP_TOL)
