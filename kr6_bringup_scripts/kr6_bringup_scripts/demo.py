"""``./kr6 demo``: the whole stack on a private domain, the thesis's milling program.

Brings every node up as its own process (with the recorder), runs the aluminium
milling program of appendix B7 on the simulated robot, sends a few goal poses and
FK / IK / inverse-dynamics requests as an outside node would, shuts everything down
cleanly and writes the MCAP bag and the plots under ``runs/<timestamp>/``. Prints a
summary and exits non-zero if anything failed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from kr6_bringup_scripts import bringup
from kr6_bringup_scripts.domain import lease_domain

GOAL_SETTLE_S = 3.0
GOAL_TOL_M = 0.5e-3
#: Goal poses of the demo: tool0 moved by these offsets (m, base_link) from where it is.
GOAL_OFFSETS_M = ([0.0, 0.0, 0.15], [-0.1, 0.2, 0.0], [0.1, -0.2, -0.05])


def _recorder_matched(stack_dir: Path, topic: str, timeout_s: float) -> bool:
    """Bounded wait until the recorder's log says it matched a publisher of ``topic``.

    The publisher seeing the recorder matched is not enough: a DDS reader drops what
    arrives before it has matched the writer on its own side.
    """
    deadline = time.monotonic() + timeout_s
    prefix = f"{topic}: "
    while time.monotonic() < deadline:
        for log in stack_dir.rglob("kr6_record*.log"):
            lines = [line for line in log.read_text(errors="replace").splitlines()
                     if prefix in line and "publisher(s) matched" in line]
            if lines and not lines[-1].split(prefix)[1].startswith("0 "):
                return True
        time.sleep(0.05)
    return False


def _outside_node_requests(session, goal_pub, tool: str, report: list[str],
                           stack_dir: Path) -> tuple[list[str], int]:
    """FK, IK and inverse dynamics over DDS, and goal poses on ``goal_pub``; returns the
    failures and how many goal poses were sent."""
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState

    from kr6_description.ros import names, qos
    from kr6_description.ros.client import call_service, spin_until, wait_for_subscribers
    from kr6_description.ros.conversions import pose_from_matrix
    from kr6_interfaces.msg import ErrorCodes
    from kr6_interfaces.srv import GetInverseDynamics, GetPositionFK, GetPositionIK
    from kr6_kinematics.kinematics import Kinematics

    failures: list[str] = []
    node, executor = session.node, session.executor
    q_thesis = [0.5, -0.5, math.pi / 6, 0.1, 0.1, 0.1]
    fk = call_service(executor, node.create_client(GetPositionFK, names.COMPUTE_FK),
                      GetPositionFK.Request(fk_link_names=["flange"],
                                            robot_state=JointState(position=q_thesis)))
    p = fk.pose_stamped[0].pose.position if fk.pose_stamped else None
    report.append(f"FK thesis q -> flange at [{p.x:.4f}, {p.y:.4f}, {p.z:.4f}] m "
                  f"(thesis: [0.6299, 0.3428, 1.2068])" if p else f"FK failed: {fk.message}")
    if fk.error_code.val != ErrorCodes.SUCCESS:
        failures.append(f"FK: {fk.message}")
    target = PoseStamped(pose=fk.pose_stamped[0].pose) if fk.pose_stamped else PoseStamped()
    target.header.frame_id = "base_link"
    ik = call_service(executor, node.create_client(GetPositionIK, names.COMPUTE_IK),
                      GetPositionIK.Request(pose_stamped=target, ik_link_name="flange",
                                            seed_state=JointState(position=q_thesis)))
    report.append(f"IK of that pose: {len(ik.solutions)} solutions, best "
                  f"{np.round(ik.solution.position, 4).tolist()}")
    if ik.error_code.val != ErrorCodes.SUCCESS:
        failures.append(f"IK: {ik.message}")
    dyn = call_service(executor, node.create_client(GetInverseDynamics,
                                                    names.COMPUTE_INVERSE_DYNAMICS),
                       GetInverseDynamics.Request(position=[0.0, math.pi / 2, -math.pi / 2,
                                                            0.0, 0.0, 0.0],
                                                  gravity=[0.0, 0.0, 9.81]))
    report.append(f"inverse dynamics, thesis q2 and gravity argument: "
                  f"{np.round(dyn.effort, 4).tolist()} N*m (thesis: 446.0656 on A2)")
    if dyn.error_code.val != ErrorCodes.SUCCESS:
        failures.append(f"inverse dynamics: {dyn.message}")

    states: list[JointState] = []
    node.create_subscription(JointState, names.JOINT_STATES, states.append, qos.STATE)
    kin = Kinematics(tool=tool)
    spin_until(executor, lambda: bool(states), 10.0)
    # motion_server and the recorder: every goal pose reaches both (the publisher was
    # created before the program, so the recorder has long matched it on its side too)
    if not wait_for_subscribers(node, goal_pub, 10.0, executor, at_least=2):
        failures.append(f"{names.GOAL_POSE}: motion_server and the recorder not matched")
    if not _recorder_matched(stack_dir, names.resolve(names.GOAL_POSE), 10.0):
        failures.append(f"{names.GOAL_POSE}: the recorder did not report the match")
    sent = 0
    for dp in GOAL_OFFSETS_M:
        if not states:
            failures.append("no /joint_states")
            break
        X = kin.forward_kinematics(np.array(states[-1].position)).copy()
        X[:3, 3] += dp
        goal = PoseStamped(pose=pose_from_matrix(X))
        goal.header.frame_id = "base_link"
        goal_pub.publish(goal)
        sent += 1
        deadline = time.monotonic() + GOAL_SETTLE_S
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        error = float(np.linalg.norm(kin.forward_kinematics(np.array(states[-1].position))
                                     [:3, 3] - X[:3, 3]))
        report.append(f"goal pose {np.round(X[:3, 3], 3).tolist()} m: reached within "
                      f"{error * 1e3:.3f} mm")
        if error > GOAL_TOL_M:
            failures.append(f"goal pose missed by {error * 1e3:.3f} mm")
    return failures, sent


def run_demo(runs_dir: Path) -> int:
    from geometry_msgs.msg import PoseStamped

    from kr6_bringup_scripts.bag.tools import bag_info
    from kr6_bringup_scripts.plots import plot_bag
    from kr6_bringup_scripts.program_runner import run_program
    from kr6_description.ros import names, qos
    from kr6_description.ros.client import ClientSession
    from kr6_kinematics.program import load_program

    started = time.monotonic()
    run_dir = runs_dir / time.strftime("%Y%m%d-%H%M%S")
    run_dir.mkdir(parents=True, exist_ok=True)
    bag = run_dir / "demo.mcap"
    program = load_program()
    report: list[str] = []
    failures: list[str] = []
    goals_sent = 0
    with lease_domain() as lease:
        lease.apply()
        params = {name: [f"tool:={program.tool}"] for name in
                  ("kinematics_server", "motion_server", "robot_state_publisher")}
        stack = [n for n in bringup.STACK if n != "foxglove_bridge"]    # no viewer needed
        rc = bringup.up(stack, lease.domain_id, str(bag), run_dir / "stack",
                        params=params)
        if rc != 0:
            bringup.down(run_dir)
            print("demo: the stack did not come up", file=sys.stderr)
            return 1
        session = ClientSession("kr6_demo_client")
        try:
            goal_pub = session.node.create_publisher(PoseStamped, names.GOAL_POSE,
                                                     qos.COMMAND)
            outcome = run_program(session.node, session.executor, program)
            report.append(f"milling program '{program.name}': {outcome.segments} segments, "
                          f"{outcome.message}")
            if not outcome.ok:
                failures.append(f"program: {outcome.message}")
            more, goals_sent = _outside_node_requests(session, goal_pub, program.tool, report,
                                                      run_dir / "stack")
            failures += more
        finally:
            session.close()
            if bringup.down(run_dir) != 0:
                failures.append("a node did not stop cleanly")
    try:
        info = bag_info(bag)
        report.append(f"bag {bag}: {info.message_count} messages over "
                      f"{info.duration_s:.1f} s")
        for topic in info.topics.values():
            report.append(f"    {topic.name:<30} {topic.count:>8}  {topic.type}")
        goal_topic = names.resolve(names.GOAL_POSE)
        goals = info.topics[goal_topic].count if goal_topic in info.topics else 0
        report.append(f"goal poses in the bag: {goals} of {goals_sent} sent")
        if goals != goals_sent:
            failures.append(f"the bag holds {goals} of the {goals_sent} goal poses sent")
        if info.unfinished:
            failures.append(f"bag not closed properly: {info.unfinished}")
        plots = plot_bag(bag, program.tool)
        report.append("plots: " + ", ".join(str(p.name) for p in plots))
    except Exception as exc:  # the summary names whatever went wrong with the files
        failures.append(f"bag/plots: {exc}")
    (run_dir / "summary.json").write_text(json.dumps({"report": report,
                                                      "failures": failures}, indent=2))
    print("\n== kr6 demo summary ==")
    for line in report:
        print(line)
    print(f"files: {run_dir}")
    print(f"took {time.monotonic() - started:.1f} s")
    if failures:
        print("FAILED:\n  " + "\n  ".join(failures), file=sys.stderr)
        return 1
    print("demo OK")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="kr6 demo", description=__doc__.splitlines()[0])
    parser.add_argument("--runs-dir", type=Path, default=Path.cwd() / "runs")
    args = parser.parse_args(argv)
    return run_demo(args.runs_dir)


if __name__ == "__main__":
    sys.exit(main())
