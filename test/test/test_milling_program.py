"""System test: the thesis's B7 milling program runs on the simulated robot."""

from __future__ import annotations

from sensor_msgs.msg import JointState

from kr6_bringup_scripts.program_runner import run_program
from kr6_description.ros import names, qos
from kr6_interfaces.msg import ErrorCodes
from kr6_kinematics.program import load_program

START_TIMEOUT_S = 30.0
#: Max deviation of the simulated tool0 from the programmed path outside blends (bench
#: motion: 0.17 mm, the same when the host stalls motion_server 0.3-1 s beyond its window
#: lead: the robot then slows down and speeds up again on the path; a bent path or a
#: skipped sample at a window switch costs millimetres).
PATH_TOL_M = 1e-3


def test_b7_milling_program_on_sim_robot(ros):
    program = load_program()
    procs = [ros.start("sim_robot"),
             ros.start("motion_server", ros_args=["-p", f"tool:={program.tool}"])]
    states: list[JointState] = []
    ros.node.create_subscription(JointState, names.JOINT_STATES, states.append, qos.STATE)
    assert ros.spin_until(lambda: bool(states) or not all(p.alive() for p in procs),
                          START_TIMEOUT_S), "\n".join(p.tail() for p in procs)
    outcome = run_program(ros.node, ros.executor, program, result_timeout_s=120.0)
    logs = "\n".join(p.tail() for p in procs)
    assert outcome.error_code == ErrorCodes.SUCCESS, outcome.message + logs
    assert outcome.segments == len(program.steps) + 1
    assert outcome.feedback_count > 10
    assert outcome.max_deviation_on_path <= PATH_TOL_M, outcome.message
    assert outcome.max_blend_excess <= 0.0, outcome.message
    assert all(p.alive() for p in procs), logs
