"""``./kr6 bench kinematics``: the kinematics core and the FK/IK service round trips.

Prints the core figures of :mod:`bench_kinematics_core` (single-call FK/IK, batched
throughput for N = 100,000, Pinocchio baseline), then the round-trip latency p50/p99 of
/kr6/compute_fk and /kr6/compute_ik over 2,000 sequential calls next to an empty
std_srvs/Trigger service measured in the same run (targets: p50 within 1.3x of the
empty service, p99 <= 3 ms), and next to servers of the same types answering a canned
copy of the same response (``canned_servers.py``): the DDS + rclpy conversion floor of
those messages, so the handler's share shows.
"""

from __future__ import annotations


from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from bench_kinematics_core import run_core
from canned_servers import FK_SERVICE, IK_SERVICE, Q
from kr6_description.ros import names
from kr6_description.ros.client import call_service
from kr6_interfaces.srv import GetPositionFK, GetPositionIK
from ros_bench import bench_session, verdict

SERVICE_CALLS = 2000
P50_RATIO_TARGET = 1.3
P99_TARGET_S = 3e-3


def main() -> None:
    print("== kinematics core ==")
    run_core()
    print("\n== service round trip (sequential calls, client and server in separate "
          "processes) ==")
    with bench_session() as session:
        session.start_script("trigger_server")
        session.start("kinematics_server")
        session.start_script("canned_servers")
        fk_req = GetPositionFK.Request(robot_state=JointState(position=Q))
        fk_client = session.node.create_client(GetPositionFK, names.COMPUTE_FK)
        fk_client.wait_for_service(timeout_sec=20.0)
        pose = call_service(session.executor, fk_client, fk_req, 5.0).pose_stamped[0]
        session.node.destroy_client(fk_client)
        ik_req = GetPositionIK.Request(pose_stamped=PoseStamped(header=pose.header,
                                                                pose=pose.pose),
                                       seed_state=JointState(position=Q))
        trigger = session.latency(Trigger, "/kr6_bench/trigger", Trigger.Request(),
                                  SERVICE_CALLS)
        fk = session.latency(GetPositionFK, names.COMPUTE_FK, fk_req, SERVICE_CALLS)
        ik = session.latency(GetPositionIK, names.COMPUTE_IK, ik_req, SERVICE_CALLS)
        fk_floor = session.latency(GetPositionFK, FK_SERVICE, fk_req, SERVICE_CALLS)
        ik_floor = session.latency(GetPositionIK, IK_SERVICE, ik_req, SERVICE_CALLS)
        print(trigger.line("std_srvs/Trigger (empty, floor)"))
        for label, lat, floor in ((names.COMPUTE_FK, fk, fk_floor),
                                  (names.COMPUTE_IK, ik, ik_floor)):
            ratio = lat.p50 / trigger.p50
            print(lat.line(label))
            print(floor.line("  same type, canned response"))
            print(f"  p50 ratio to the empty service {ratio:.2f}x (target <= "
                  f"{P50_RATIO_TARGET}) {verdict(ratio <= P50_RATIO_TARGET)}; p99 "
                  f"{lat.p99 * 1e3:.3f} ms (target <= 3 ms) {verdict(lat.p99 <= P99_TARGET_S)}")
            print(f"  the canned floor alone is {floor.p50 / trigger.p50:.2f}x the empty "
                  f"service; computing adds {(lat.p50 - floor.p50) * 1e3:.3f} ms")


if __name__ == "__main__":
    main()
