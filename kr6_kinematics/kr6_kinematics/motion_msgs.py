"""kr6_interfaces/MotionSegment <-> the motion core's MotionSegment: the one conversion.

The motion server reads goals with :func:`segment_from_msg`, clients (program runner,
``./kr6 move``) write them with :func:`segment_to_msg`. Poses are tool0 in base_link
(quaternion xyzw), joint values rad, lengths m.
"""

from __future__ import annotations

import numpy as np

from kr6_description.ros.conversions import (MessageConversionError, matrix_from_pose,
                                             point_to_array, pose_from_matrix)
from kr6_interfaces.msg import MotionSegment as MotionSegmentMsg
from kr6_kinematics.motion_types import MotionPlanningError, MotionSegment, SegmentType


def segment_from_msg(msg: MotionSegmentMsg, k: int) -> MotionSegment:
    """The core's MotionSegment of segment ``k`` of a goal (INVALID_GOAL if bad)."""
    try:
        kind = SegmentType(msg.type)
    except ValueError:
        raise MotionPlanningError("INVALID_GOAL", f"segment {k}: unknown type {msg.type} "
                                  f"(PTP=0, LIN=1, CIRC=2)", k) from None
    try:
        joint_target = None
        if kind == SegmentType.PTP and len(msg.joint_target) > 0:
            joint_target = np.array(msg.joint_target, dtype=float)
            if joint_target.shape != (6,) or not np.isfinite(joint_target).all():
                raise MessageConversionError("joint_target", "expected 6 finite values")
        X_BT = (None if joint_target is not None
                else matrix_from_pose(msg.pose, field=f"segments[{k}].pose"))
        p_via = (point_to_array(msg.via.position, f"segments[{k}].via")
                 if kind == SegmentType.CIRC else None)
    except MessageConversionError as exc:
        raise MotionPlanningError("INVALID_GOAL", f"segment {k}: {exc}", k) from None
    return MotionSegment(kind, X_BT=X_BT, joint_target=joint_target, p_via=p_via,
                         velocity_scaling=msg.velocity_scaling,
                         acceleration_scaling=msg.acceleration_scaling,
                         cartesian_velocity=msg.cartesian_velocity,
                         blend_radius=msg.blend_radius)


def segment_to_msg(segment: MotionSegment, tool: str = "") -> MotionSegmentMsg:
    """kr6_interfaces/MotionSegment of a core segment; ``tool`` names the goal's tool
    ('' -> the motion server's default)."""
    msg = MotionSegmentMsg(type=int(segment.type),
                           velocity_scaling=float(segment.velocity_scaling),
                           acceleration_scaling=float(segment.acceleration_scaling),
                           cartesian_velocity=float(segment.cartesian_velocity),
                           blend_radius=float(segment.blend_radius), tool=tool)
    if segment.joint_target is not None:
        msg.joint_target = [float(v) for v in segment.joint_target]
    if segment.X_BT is not None:
        msg.pose = pose_from_matrix(segment.X_BT)
    if segment.type == SegmentType.CIRC:
        msg.via.position.x, msg.via.position.y, msg.via.position.z = (
            float(v) for v in segment.p_via)
    return msg
