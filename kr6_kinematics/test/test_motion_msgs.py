"""Unit tests of the one MotionSegment conversion (kr6_kinematics.motion_msgs)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kr6_description.poses import rotation_z
from kr6_interfaces.msg import MotionSegment as MotionSegmentMsg
from kr6_kinematics.motion_msgs import segment_from_msg, segment_to_msg
from kr6_kinematics.motion_types import MotionPlanningError, MotionSegment, SegmentType
from kr6_kinematics.program import load_program

#: A pose through a float64 geometry_msgs/Pose and back (quaternion renormalised).
POSE_TOL = 1e-12


def _pose(rng: np.random.Generator) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = rotation_z(rng.uniform(-math.pi, math.pi))
    X[:3, 3] = rng.uniform(-1.0, 1.0, 3)
    return X


def test_every_segment_type_survives_the_round_trip():
    rng = np.random.default_rng(15)
    options = dict(velocity_scaling=0.4, acceleration_scaling=0.3, cartesian_velocity=0.2,
                   blend_radius=0.01)
    segments = [MotionSegment.ptp(joint_target=rng.uniform(-1.0, 1.0, 6), **options),
                MotionSegment.ptp(X_BT=_pose(rng), **options),
                MotionSegment.lin(_pose(rng), **options),
                MotionSegment.circ(rng.uniform(-1.0, 1.0, 3), _pose(rng), **options)]
    for k, segment in enumerate(segments):
        msg = segment_to_msg(segment, "milling_spindle")
        assert msg.tool == "milling_spindle"
        back = segment_from_msg(msg, k)
        assert back.type == segment.type
        for name in options:
            assert getattr(back, name) == options[name]
        if segment.joint_target is not None:
            np.testing.assert_array_equal(back.joint_target, segment.joint_target)
            assert back.X_BT is None
        else:
            np.testing.assert_allclose(back.X_BT, segment.X_BT, atol=POSE_TOL)
        if segment.type == SegmentType.CIRC:
            np.testing.assert_array_equal(back.p_via, segment.p_via)
        else:
            assert back.p_via is None


def test_a_program_converts_whole():
    program = load_program()
    for k, step in enumerate(program.segments):
        assert segment_from_msg(segment_to_msg(step, program.tool), k).type == step.type


def test_bad_segments_are_invalid_goals_naming_the_segment():
    unknown = MotionSegmentMsg(type=7)
    with pytest.raises(MotionPlanningError, match="segment 3: unknown type 7") as exc:
        segment_from_msg(unknown, 3)
    assert exc.value.code == "INVALID_GOAL" and exc.value.segment == 3
    short = MotionSegmentMsg(type=MotionSegmentMsg.PTP, joint_target=[0.0] * 5)
    with pytest.raises(MotionPlanningError, match="segment 1: .*6 finite values"):
        segment_from_msg(short, 1)
    no_pose = MotionSegmentMsg(type=MotionSegmentMsg.LIN)
    no_pose.pose.orientation.w = 0.0
    with pytest.raises(MotionPlanningError, match=r"segments\[0\].pose"):
        segment_from_msg(no_pose, 0)
