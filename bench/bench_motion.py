"""``./kr6 bench motion``: planning time, streaming jitter, goal pose → first setpoint.

Prints the core figures of :mod:`bench_motion_core` (planning time per PTP / LIN / CIRC
segment, ruckig's own calculate as the baseline), then with the whole stack running
(sim_robot, kinematics_server, motion_server, dynamics_server, recorder), over
``--stream-seconds`` of continuous motion, the period of /kr6/joint_setpoint three ways:
as published by the streaming loop (the DDS source timestamps), as received at a
subscriber (DDS receive timestamps), and of the setpoints' own stamps (target: the
streaming loop's period p50 within 1 % of 4 ms); and the latency from publishing a goal
pose to the first setpoint of its motion (target <= 10 ms p50).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from bench_motion_core import run_core
from kr6_description.ros import names, qos
from kr6_description.ros.client import spin_until
from kr6_description.ros.conversions import pose_from_matrix, time_to_seconds
from kr6_kinematics.kinematics import Kinematics
from ros_bench import bench_session, swing_program, verdict

NOMINAL_PERIOD_S = 0.004
GOALS = 40


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stream-seconds", type=float, default=60.0)
    args = parser.parse_args()
    print("== motion core ==")
    run_core()
    with bench_session() as session:
        node, executor = session.node, session.executor
        bag = Path(tempfile.mkdtemp(prefix="kr6-bench-motion-")) / "stack.mcap"
        procs = [session.start_node(n) for n in ("sim_robot", "kinematics_server",
                                                 "dynamics_server", "motion_server")]
        from kr6_bringup_scripts.processes import NodeProcess, node_command
        recorder = NodeProcess.start("kr6_record", node_command("kr6_record", args=[str(bag)]),
                                     session.env, session.log_dir)
        session.processes.append(recorder)
        states: list[JointState] = []
        # (callback time, stamp, DDS source time, DDS receive time), s
        arrivals: list[tuple[float, float, float, float]] = []
        node.create_subscription(JointState, names.JOINT_STATES, states.append, qos.STATE)
        node.create_subscription(
            JointState, names.JOINT_SETPOINT,
            lambda m, info: arrivals.append((time.time(), time_to_seconds(m.header.stamp),
                                             info["source_timestamp"] * 1e-9,
                                             info["received_timestamp"] * 1e-9)),
            qos.STATE)
        goal_pub = node.create_publisher(PoseStamped, names.GOAL_POSE, qos.COMMAND)
        ready = spin_until(executor, lambda: bool(states) and goal_pub.get_subscription_count()
                           > 0, 30.0)
        if not ready:
            raise SystemExit("stack did not come up:\n" + "\n".join(p.tail() for p in procs))
        kin = Kinematics()
        X_home = kin.forward_kinematics(np.array(states[-1].position)).copy()

        def goal(offset: np.ndarray) -> PoseStamped:
            X = X_home.copy()
            X[:3, 3] += offset
            msg = PoseStamped(pose=pose_from_matrix(X))
            msg.header.frame_id = "base_link"
            return msg

        print("\n== goal pose -> first setpoint ==")
        latencies = []
        for k in range(GOALS):
            offset = np.array([0.0, 0.15 if k % 2 else -0.15, 0.0])
            spin_until(executor, lambda: not arrivals or time.time() - arrivals[-1][0] > 0.15,
                       5.0)
            arrivals.clear()
            sent = time.time()
            goal_pub.publish(goal(offset))
            if spin_until(executor, lambda: any(a[0] >= sent for a in arrivals), 1.0):
                latencies.append(min(a[0] for a in arrivals if a[0] >= sent) - sent)
        lat = np.array(latencies)
        print(f"goal pose -> first setpoint at a subscriber: p50 {np.median(lat) * 1e3:.2f} ms, "
              f"p99 {np.percentile(lat, 99) * 1e3:.2f} ms over {len(lat)} goals "
              f"(target p50 <= 10 ms) {verdict(np.median(lat) <= 0.010)}")

        print(f"\n== streaming at 250 Hz for about {args.stream_seconds:.0f} s, whole stack "
              f"running and recording ==")
        # One continuous program (PTPs back and forth with fine stops: the stream never
        # pauses) of about --stream-seconds.
        from rclpy.action import ActionClient
        from kr6_interfaces.action import ExecuteMotion
        segments = swing_program(np.array(states[-1].position), args.stream_seconds)
        client = ActionClient(node, ExecuteMotion, names.EXECUTE_MOTION)
        spin_until(executor, client.server_is_ready, 20.0)
        spin_until(executor, lambda: not arrivals or time.time() - arrivals[-1][0] > 0.3, 5.0)
        arrivals.clear()
        sent = client.send_goal_async(ExecuteMotion.Goal(segments=segments))
        spin_until(executor, sent.done, 10.0)
        result = sent.result().get_result_async()
        spin_until(executor, result.done, args.stream_seconds * 3 + 30)
        print(f"program of {len(segments)} PTP segments: "
              f"{result.result().result.message if result.done() else 'no result'}")
        columns = np.array(arrivals)
        d_cb, d_st, d_src, d_rx = np.diff(columns, axis=0).T
        print(f"setpoints received: {len(columns)}")
        for label, d in (("published (DDS source time)", d_src),
                         ("received (DDS receive time)", d_rx),
                         ("subscriber callback (Python)", d_cb)):
            print(f"  period {label:<29} p50 {np.median(d) * 1e3:.3f} ms, p99 "
                  f"{np.percentile(d, 99) * 1e3:.3f} ms, max {d.max() * 1e3:.1f} ms")
        p50 = float(np.median(d_src))
        print(f"streaming loop period p50 {p50 * 1e3:.3f} ms (target within 1 % of 4 ms) "
              f"{verdict(abs(p50 - NOMINAL_PERIOD_S) <= 0.01 * NOMINAL_PERIOD_S)}")
        print(f"setpoint stamps: period p50 {np.median(d_st) * 1e3:.3f} ms, max "
              f"{d_st.max() * 1e3:.3f} ms (absolute-time schedule: no tick skipped "
              f"{verdict(d_st.max() < 1.5 * NOMINAL_PERIOD_S)})")
        late = d_src > 0.010
        print(f"host stalls seen by the streaming loop (> 10 ms gaps): {int(late.sum())}, "
              f"caught up by absolute-time scheduling")
        recorder.stop()


if __name__ == "__main__":
    main()
