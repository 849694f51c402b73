"""KR 6-2 forward/inverse kinematics core, motion planning core, kinematics_server and motion_server."""

from kr6_kinematics.fk import InvalidJointStateError, UnknownLinkError, UnsupportedModelError
from kr6_kinematics.ik import (BRANCHES, IKBatchResult, IKResult, IKSolution,
                               NoIKSolutionError)
from kr6_kinematics.jacobian import SingularityReport
from kr6_kinematics.kinematics import Kinematics, default_joint_weights
from kr6_description.poses import (QUATERNION_ORDER, InvalidPoseError, InvalidQuaternionError,
                                  PoseError)

__all__ = ["BRANCHES", "IKBatchResult", "IKResult", "IKSolution", "InvalidJointStateError",
           "InvalidPoseError", "InvalidQuaternionError", "Kinematics", "NoIKSolutionError",
           "PoseError", "QUATERNION_ORDER", "SingularityReport", "UnknownLinkError",
           "UnsupportedModelError", "default_joint_weights"]
