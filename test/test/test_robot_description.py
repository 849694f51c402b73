"""System test: robot_description_publisher as its own process, URDF received over DDS."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from std_msgs.msg import String

from kr6_description import default_model
from kr6_description.dh import dh_chain
from kr6_description.ros import names, qos

RECEIVE_TIMEOUT_S = 20.0
FLANGE_TOL = 1e-12
SEED = 11


def test_urdf_over_dds_loads_into_pinocchio_and_matches_dh(ros):
    proc = ros.start("robot_description_publisher", ros_args=["-p", "tool:=milling_spindle"])
    received: list[str] = []
    ros.node.create_subscription(String, names.ROBOT_DESCRIPTION,
                                 lambda msg: received.append(msg.data), qos.LATCHED)
    assert ros.spin_until(lambda: bool(received) or not proc.alive(), RECEIVE_TIMEOUT_S), \
        proc.tail()
    assert received, proc.tail()
    pin_model = pin.buildModelFromXML(received[0])
    data = pin_model.createData()
    model = default_model()
    rng = np.random.default_rng(SEED)
    for q in rng.uniform(model.q_min, model.q_max, size=(100, 6)):
        pin.framesForwardKinematics(pin_model, data, q)
        X_BF = dh_chain(model, q)[5]
        np.testing.assert_allclose(data.oMf[pin_model.getFrameId("flange")].homogeneous,
                                   X_BF, atol=FLANGE_TOL)
        np.testing.assert_allclose(data.oMf[pin_model.getFrameId("tool0")].homogeneous,
                                   X_BF @ model.tool("milling_spindle").X_FT, atol=FLANGE_TOL)
    assert proc.alive()
