"""Pose conversions used everywhere in kr6: 4x4 homogeneous <-> position + quaternion / RPY.

Conventions (one place, no silent swaps):

* Quaternions are **xyzw** (:data:`QUATERNION_ORDER`), the order of ROS
  ``geometry_msgs/Quaternion``; returned quaternions are unit and have ``w >= 0``.
* Roll-pitch-yaw follows the thesis eq. 3.18: ``R = Rz(phi) Ry(theta) Rx(psi)``, i.e.
  roll ``psi`` about the fixed x axis first, then pitch ``theta`` about fixed y, then yaw
  ``phi`` about fixed z. Arrays hold ``(roll, pitch, yaw)`` in rad; the inverse is
  eq. 3.19-3.20 with pitch in [-pi/2, pi/2].
* Poses are ``X_AB`` (pose of frame B in frame A), shape (..., 4, 4), metres.

Every function accepts a single pose/rotation or a batch with leading dimensions.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

#: Component order of every quaternion in kr6.
QUATERNION_ORDER = "xyzw"
#: Largest accepted deviation of a quaternion's norm from 1 before it is rejected.
UNIT_QUATERNION_TOLERANCE = 1e-6
#: Largest deviation of a pose's rotation from orthonormal (and of its last row) accepted.
POSE_TOLERANCE = 1e-6
#: Below this ``|cos(pitch)|`` the RPY extraction is in gimbal lock (roll is set to 0).
GIMBAL_LOCK_TOLERANCE = 1e-9


class InvalidQuaternionError(ValueError):
    """A quaternion is not finite, has the wrong shape or is not of unit norm."""


class InvalidPoseError(ValueError):
    """A pose is not a finite 4x4 homogeneous transform with an orthonormal rotation."""


@dataclass(frozen=True)
class PoseError:
    """Distance between two poses: translation (m) and rotation angle (rad).

    Floats for a single pair of poses, arrays of the batch shape otherwise.
    """

    translation: float | np.ndarray
    rotation: float | np.ndarray


#: Arrays up to this size are checked for NaN/inf in plain Python (numpy's per-call
#: overhead dominates below it).
_SMALL_ARRAY = 64


@functools.cache
def scipy_rotation():
    """scipy's ``Rotation`` class, imported at first use: ``import scipy.spatial`` takes
    0.25 s and 35 MB of resident memory in a process (``./kr6 bench poses``; the A/B of
    ``./kr6 bench bringup`` and ``memory`` showed it in every node), while most nodes
    only ever take the hand-written single-pose paths below (motion_server, which needs
    it for LIN and CIRC, loads it at its start)."""
    from scipy.spatial.transform import Rotation
    return Rotation


def _all_finite(array: np.ndarray) -> bool:
    if array.size <= _SMALL_ARRAY:
        return all(map(math.isfinite, array.ravel().tolist()))
    return bool(np.isfinite(array).all())


def _as_array(value: np.ndarray, tail: tuple[int, ...], what: str,
              error: type[ValueError]) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.shape[array.ndim - len(tail):] != tail or array.ndim < len(tail):
        raise error(f"{what}: expected shape (..., {', '.join(map(str, tail))}), "
                    f"got {array.shape}")
    if not _all_finite(array):
        raise error(f"{what}: contains NaN or infinity")
    return array


def _scalar_or_array(value: np.ndarray) -> float | np.ndarray:
    return float(value) if np.ndim(value) == 0 else value


def check_unit_quaternion(quat_xyzw: np.ndarray,
                          tol: float = UNIT_QUATERNION_TOLERANCE) -> np.ndarray:
    """Return the xyzw quaternion(s) (..., 4) renormalised; reject norms off 1 by > ``tol``.

    >>> check_unit_quaternion([0.0, 0.0, 0.0, 1.0])
    array([0., 0., 0., 1.])

    Raises :class:`InvalidQuaternionError` naming the offending norm.
    """
    quat = _as_array(quat_xyzw, (4,), "quaternion_xyzw", InvalidQuaternionError)
    if quat.ndim == 1:
        x, y, z, w = quat.tolist()
        norm1 = math.sqrt(x * x + y * y + z * z + w * w)
        if abs(norm1 - 1.0) > tol:
            raise InvalidQuaternionError(
                f"quaternion_xyzw: norm is {norm1:.9g}, expected 1 within {tol:g}")
        return quat / norm1
    norm = np.linalg.norm(quat, axis=-1)
    bad = np.abs(norm - 1.0) > tol
    if np.any(bad):
        worst = float(np.ravel(norm)[np.argmax(np.ravel(np.abs(norm - 1.0)))])
        raise InvalidQuaternionError(
            f"quaternion_xyzw: norm is {worst:.9g}, expected 1 within {tol:g}")
    return quat / norm[..., None]


def rotation_from_quaternion(quat_xyzw: np.ndarray,
                             tol: float = UNIT_QUATERNION_TOLERANCE) -> np.ndarray:
    """Rotation matrix (..., 3, 3) of unit xyzw quaternion(s) (..., 4): scipy ``Rotation``;
    one quaternion by :func:`_rotation_scalar` (no scipy import in a node that only
    converts single poses, ``bench/bench_poses.py``)."""
    quat = check_unit_quaternion(quat_xyzw, tol)
    if quat.shape == (4,):
        return np.array(_rotation_scalar(*quat.tolist()))
    R = scipy_rotation().from_quat(quat.reshape(-1, 4)).as_matrix()
    return R.reshape(quat.shape[:-1] + (3, 3))


def quaternion_from_rotation(R: np.ndarray) -> np.ndarray:
    """Unit xyzw quaternion(s) (..., 4) with ``w >= 0`` of rotation matrices (..., 3, 3).

    scipy ``Rotation.from_matrix`` (accurate everywhere, also at 180 degrees); one matrix
    by :func:`_quaternion_scalar` (Shepperd's method, as accurate; ``bench/bench_poses.py``).

    >>> quaternion_from_rotation(np.diag([1.0, -1.0, -1.0]))
    array([1., 0., 0., 0.])
    """
    R = _as_array(R, (3, 3), "rotation", InvalidPoseError)
    if R.shape == (3, 3):
        return np.array(_quaternion_scalar(R.tolist()))
    quat = scipy_rotation().from_matrix(R.reshape(-1, 3, 3)).as_quat(canonical=False)
    quat = np.where(quat[:, 3:4] < 0.0, -quat, quat)
    return quat.reshape(R.shape[:-2] + (4,))


def _rotation_scalar(x: float, y: float, z: float, w: float) -> list[list[float]]:
    """Rotation of one unit xyzw quaternion as Python floats (the single-pose fast path).

    Kept by hand for the message conversions of single poses (:func:`pose_from_floats`):
    ``bench/bench_poses.py`` measures it against scipy ``Rotation`` for one pose.
    """
    return [[1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
            [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
            [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)]]


def _quaternion_scalar(R: list[list[float]]) -> tuple[float, float, float, float]:
    """Shepperd's method on one rotation as Python floats (the single-pose fast path).

    The largest of ``4w^2, 4x^2, 4y^2, 4z^2`` is taken from the diagonal, the others from
    the off-diagonal sums (accurate also at 180 degrees). Kept by hand for the message
    conversions of single poses (:func:`position_quaternion_floats`):
    ``bench/bench_poses.py`` measures it against scipy ``Rotation`` for one pose.
    """
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = R
    squares = (1.0 + m00 - m11 - m22, 1.0 - m00 + m11 - m22, 1.0 - m00 - m11 + m22,
               1.0 + m00 + m11 + m22)
    pick = max(range(4), key=squares.__getitem__)
    big = 0.5 * math.sqrt(max(squares[pick], 0.0))
    k = 0.25 / big
    if pick == 0:
        x, y, z, w = big, (m01 + m10) * k, (m02 + m20) * k, (m21 - m12) * k
    elif pick == 1:
        x, y, z, w = (m01 + m10) * k, big, (m12 + m21) * k, (m02 - m20) * k
    elif pick == 2:
        x, y, z, w = (m02 + m20) * k, (m12 + m21) * k, big, (m10 - m01) * k
    else:
        x, y, z, w = (m21 - m12) * k, (m02 - m20) * k, (m10 - m01) * k, big
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    n = math.sqrt(x * x + y * y + z * z + w * w)
    return x / n, y / n, z / n, w / n


def _assemble(p: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Homogeneous pose(s) (..., 4, 4) of positions (..., 3) and rotations (..., 3, 3)."""
    X = np.zeros(np.broadcast_shapes(p.shape[:-1], R.shape[:-2]) + (4, 4))
    X[..., :3, :3] = R
    X[..., :3, 3] = p
    X[..., 3, 3] = 1.0
    return X


def pose_from_position_quaternion(p: np.ndarray, quat_xyzw: np.ndarray) -> np.ndarray:
    """Homogeneous pose(s) (..., 4, 4) from position(s) (..., 3) in m and xyzw quaternion(s)."""
    return _assemble(_as_array(p, (3,), "position", InvalidPoseError),
                     rotation_from_quaternion(quat_xyzw))


def pose_from_floats(px: float, py: float, pz: float, x: float, y: float, z: float,
                     w: float, tol: float = UNIT_QUATERNION_TOLERANCE) -> np.ndarray:
    """X (4, 4) of a position (m) and an xyzw quaternion given as floats (renormalised).

    The single-pose path of :func:`pose_from_position_quaternion` in plain Python (for
    message fields); raises :class:`InvalidPoseError` on NaN/inf and
    :class:`InvalidQuaternionError` on a norm off 1 by more than ``tol``.
    """
    if not all(map(math.isfinite, (px, py, pz, x, y, z, w))):
        raise InvalidPoseError("pose: contains NaN or infinity")
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if abs(norm - 1.0) > tol:
        raise InvalidQuaternionError(
            f"quaternion_xyzw: norm is {norm:.9g}, expected 1 within {tol:g}")
    r0, r1, r2 = _rotation_scalar(x / norm, y / norm, z / norm, w / norm)
    return np.array([[*r0, px], [*r1, py], [*r2, pz], [0.0, 0.0, 0.0, 1.0]])


def position_quaternion_from_pose(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position (..., 3) in m, unit xyzw quaternion (..., 4) with w >= 0) of pose(s) X."""
    X = np.asarray(X, dtype=float)
    if X.shape == (4, 4):           # one pose: validated by the float path itself
        values = position_quaternion_floats(X)
        return np.array(values[:3]), np.array(values[3:])
    X = _as_array(X, (4, 4), "pose", InvalidPoseError)
    return X[..., :3, 3].copy(), quaternion_from_rotation(X[..., :3, :3])


def position_quaternion_floats(X: np.ndarray) -> tuple[float, ...]:
    """(px, py, pz, qx, qy, qz, qw) of one pose X (4, 4) as Python floats (m; w >= 0).

    The single-pose path of :func:`position_quaternion_from_pose` without numpy, for
    filling messages; raises :class:`InvalidPoseError` on a bad shape or NaN/inf.
    """
    if not (type(X) is np.ndarray and X.shape == (4, 4)):
        X = np.asarray(X, dtype=float)
        if X.shape != (4, 4):
            raise InvalidPoseError(f"pose: expected shape (4, 4), got {X.shape}")
    (r0, r1, r2, _last) = X.tolist()
    if not all(map(math.isfinite, (*r0, *r1, *r2))):
        raise InvalidPoseError("pose: contains NaN or infinity")
    return (r0[3], r1[3], r2[3], *_quaternion_scalar([r0[:3], r1[:3], r2[:3]]))


def rotation_x(angle: float) -> np.ndarray:
    """Elementary rotation (3, 3) about x by ``angle`` rad (thesis Rot(x, alpha))."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_z(angle: float) -> np.ndarray:
    """Elementary rotation (3, 3) about z by ``angle`` rad (thesis Rot(z, theta))."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_from_rpy(rpy: np.ndarray) -> np.ndarray:
    """``R = Rz(yaw) Ry(pitch) Rx(roll)`` (thesis eq. 3.18) of (..., 3) arrays (roll, pitch, yaw).

    scipy's extrinsic ``"xyz"`` Euler angles; one triple written out (the product of
    eq. 3.18: no scipy import for the fixed joints and tools of a model,
    ``bench/bench_poses.py``).

    >>> np.round(rotation_from_rpy([0.0, 0.0, np.pi / 2]), 12) + 0.0
    array([[ 0., -1.,  0.],
           [ 1.,  0.,  0.],
           [ 0.,  0.,  1.]])
    """
    rpy = _as_array(rpy, (3,), "rpy", InvalidPoseError)
    if rpy.shape == (3,):
        roll, pitch, yaw = rpy.tolist()
        cr, sr = math.cos(roll), math.sin(roll)
        cp, sp = math.cos(pitch), math.sin(pitch)
        cy, sy = math.cos(yaw), math.sin(yaw)
        return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                         [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                         [-sp, cp * sr, cp * cr]])
    R = scipy_rotation().from_euler("xyz", rpy.reshape(-1, 3)).as_matrix()
    return R.reshape(rpy.shape[:-1] + (3, 3))


def rpy_from_rotation(R: np.ndarray,
                      gimbal_tol: float = GIMBAL_LOCK_TOLERANCE) -> np.ndarray:
    """(roll, pitch, yaw) (..., 3) in rad of rotation matrices (..., 3, 3), thesis eq. 3.19-3.20.

    ``yaw = atan2(r10, r00)``, ``pitch = atan2(-r20, sqrt(r00^2 + r10^2))`` in
    [-pi/2, pi/2], ``roll = atan2(r21, r22)``. In gimbal lock (``|cos(pitch)| <=
    gimbal_tol``) only yaw -/+ roll is defined: roll is set to 0 and the whole rotation
    about z goes into ``yaw = atan2(-r01, r11)``. (Written out rather than scipy's
    ``as_euler``, which warns in gimbal lock and applies its own, wider threshold there.)
    """
    R = _as_array(R, (3, 3), "rotation", InvalidPoseError)
    cos_pitch = np.sqrt(R[..., 0, 0] ** 2 + R[..., 1, 0] ** 2)
    pitch = np.arctan2(-R[..., 2, 0], cos_pitch)
    locked = cos_pitch <= gimbal_tol
    roll = np.where(locked, 0.0, np.arctan2(R[..., 2, 1], R[..., 2, 2]))
    yaw = np.where(locked, np.arctan2(-R[..., 0, 1], R[..., 1, 1]),
                   np.arctan2(R[..., 1, 0], R[..., 0, 0]))
    return np.stack([roll, pitch, yaw], axis=-1)


def rotation_angle(R_1: np.ndarray, R_2: np.ndarray) -> float | np.ndarray:
    """Angle (rad, in [0, pi]) of the rotation ``R_1^T R_2`` between two orientations.

    The magnitude of scipy's ``Rotation`` of ``R_1^T R_2`` (``2 atan2(|v|, |w|)`` of its
    quaternion), accurate for small angles too (an ``acos`` of the trace is not below
    ~1e-8).
    """
    R_1 = _as_array(R_1, (3, 3), "rotation", InvalidPoseError)
    R_2 = _as_array(R_2, (3, 3), "rotation", InvalidPoseError)
    E = np.swapaxes(R_1, -1, -2) @ R_2
    angle = scipy_rotation().from_matrix(E.reshape(-1, 3, 3)).magnitude().reshape(E.shape[:-2])
    return _scalar_or_array(angle)


def pose_error(X_1: np.ndarray, X_2: np.ndarray) -> PoseError:
    """Translation distance (m) and rotation angle (rad) between poses X_1 and X_2 (..., 4, 4)."""
    X_1 = _as_array(X_1, (4, 4), "pose", InvalidPoseError)
    X_2 = _as_array(X_2, (4, 4), "pose", InvalidPoseError)
    translation = np.linalg.norm(X_1[..., :3, 3] - X_2[..., :3, 3], axis=-1)
    return PoseError(translation=_scalar_or_array(translation),
                     rotation=rotation_angle(X_1[..., :3, :3], X_2[..., :3, :3]))


def check_pose(X: np.ndarray, tol: float = POSE_TOLERANCE) -> np.ndarray:
    """Return X (..., 4, 4) as float array if it is a rigid homogeneous transform.

    Raises :class:`InvalidPoseError` when the shape is wrong, an entry is not finite,
    the last row is not ``[0, 0, 0, 1]`` or ``R^T R`` differs from the identity or
    ``det R`` from 1 by more than ``tol``.
    """
    X = _as_array(X, (4, 4), "pose", InvalidPoseError)
    if np.any(np.abs(X[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])) > tol):
        raise InvalidPoseError("pose: last row is not [0, 0, 0, 1]")
    R = X[..., :3, :3]
    gram = np.swapaxes(R, -1, -2) @ R
    if np.any(np.abs(gram - np.eye(3)) > tol) or np.any(np.abs(np.linalg.det(R) - 1.0) > tol):
        raise InvalidPoseError(f"pose: rotation is not orthonormal within {tol:g}")
    return X


def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """Angle(s) wrapped into (-pi, pi] (rad)."""
    if isinstance(angle, float):
        wrapped = math.remainder(angle, 2.0 * math.pi)
        return math.pi if wrapped == -math.pi else wrapped
    wrapped = np.remainder(np.asarray(angle, dtype=float) + math.pi, 2.0 * math.pi) - math.pi
    return np.where(wrapped == -math.pi, math.pi, wrapped)
