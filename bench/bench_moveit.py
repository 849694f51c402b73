"""``./kr6 bench moveit``: MoveIt's /compute_fk and /compute_ik round trips.

2,000 sequential calls each (client and server in separate processes, one run, in
10 interleaved rounds so that the host's changing load hits every service alike): the
MoveIt-typed services of kinematics_server (the request as pymoveit2 sends it: every
joint named, group ``manipulator``, ``avoid_collisions`` on), /kr6/compute_fk and
/kr6/compute_ik with the same pose and seed, and servers of the moveit_msgs types
answering a canned copy of the same response (``canned_servers.py``): the DDS + rclpy
floor of those (large) messages. Targets: p50 within 1.25x of the canned server, p99
<= 3 ms. kinematics_server takes and answers the MoveIt requests in C
(kr6_kinematics._moveit_io), below rclpy's conversions, so it may beat that floor.
Then the Python part of the two MoveIt answers in-process (from the fields the C reads,
and the whole message path for comparison), hot and with the caches evicted before
every call.
"""

from __future__ import annotations

import time

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from moveit_msgs.srv import GetPositionFK as MoveItGetPositionFK
from moveit_msgs.srv import GetPositionIK as MoveItGetPositionIK
from sensor_msgs.msg import JointState

from canned_servers import MOVEIT_FK_SERVICE, MOVEIT_IK_SERVICE, Q, moveit_requests
from kr6_description.ros import names
from kr6_description.ros.client import call_service
from kr6_interfaces.srv import GetPositionFK, GetPositionIK
from kr6_kinematics import Kinematics
from kr6_kinematics.moveit_kinematics import (FKQuery, IKQuery, compute_fk, compute_ik,
                                              fk_answer, ik_answer)
from ros_bench import SERVER_TIMEOUT_S, WARMUP_CALLS, Latency, bench_session, verdict

SERVICE_CALLS = 2000
#: In-process calls of each handler (hot and with the caches evicted).
HANDLER_CALLS = 500
#: Bytes walked before a "cold" handler call (this VM: L2 1 MiB per core, L3 8 MiB).
EVICT_BYTES = 8 << 20
ROUNDS = 10
P50_RATIO_TARGET = 1.25
P99_TARGET_S = 3e-3


def main() -> None:
    print("== MoveIt kinematics services, round trip (sequential calls) ==")
    moveit_fk_req, moveit_ik_req = moveit_requests()
    pose = moveit_ik_req.ik_request.pose_stamped
    kr6_fk_req = GetPositionFK.Request(robot_state=JointState(position=Q))
    kr6_ik_req = GetPositionIK.Request(pose_stamped=PoseStamped(header=pose.header,
                                                                pose=pose.pose),
                                       seed_state=JointState(position=Q),
                                       avoid_collisions=True)
    runs = [
        ("/" + names.MOVEIT_COMPUTE_FK, MoveItGetPositionFK, "/" + names.MOVEIT_COMPUTE_FK,
         moveit_fk_req),
        ("  same type, canned response", MoveItGetPositionFK, MOVEIT_FK_SERVICE, moveit_fk_req),
        ("  " + names.COMPUTE_FK, GetPositionFK, names.COMPUTE_FK, kr6_fk_req),
        ("/" + names.MOVEIT_COMPUTE_IK, MoveItGetPositionIK, "/" + names.MOVEIT_COMPUTE_IK,
         moveit_ik_req),
        ("  same type, canned response", MoveItGetPositionIK, MOVEIT_IK_SERVICE, moveit_ik_req),
        ("  " + names.COMPUTE_IK + " (avoid_collisions)", GetPositionIK, names.COMPUTE_IK,
         kr6_ik_req),
    ]
    with bench_session() as session:
        session.start("kinematics_server")
        session.start_script("canned_servers")
        results = interleaved_latency(session, [run[1:] for run in runs], SERVICE_CALLS)
    for first in (0, 3):
        (service, _, _, _), (canned, _, _, _), (kr6, _, _, _) = runs[first:first + 3]
        lat, floor = results[first], results[first + 1]
        ratio = lat.p50 / floor.p50
        print(lat.line(service))
        print(floor.line(canned))
        print(results[first + 2].line(kr6))
        print(f"  p50 ratio to the canned server {ratio:.2f}x (target <= {P50_RATIO_TARGET}) "
              f"{verdict(ratio <= P50_RATIO_TARGET)}; p99 {lat.p99 * 1e3:.3f} ms (target <= "
              f"3 ms) {verdict(lat.p99 <= P99_TARGET_S)}; p50 against the canned server "
              f"{(lat.p50 - floor.p50) * 1e3:+.3f} ms")
    handler_costs()


def handler_costs(calls: int = HANDLER_CALLS) -> None:
    """The MoveIt answers in-process (the same requests), median of ``calls``: hot, and
    with :data:`EVICT_BYTES` walked before every call, as the DDS threads and the client
    do between a server's requests. "fields": what kinematics_server runs in Python per
    request (the answer from the fields the C read); "messages": the same through rclpy
    messages (moveit_kinematics.compute_fk / compute_ik), what an rclpy server would run."""
    kin = Kinematics()
    fk_req, ik_req = moveit_requests()
    fk_query, ik_query = FKQuery.of(fk_req), IKQuery.of(ik_req)
    junk = np.ones(EVICT_BYTES // 8)
    handlers = [
        ("/" + names.MOVEIT_COMPUTE_FK + " fields",
         lambda: fk_answer(kin, fk_query, (0, 0))),
        ("/" + names.MOVEIT_COMPUTE_FK + " messages",
         lambda: compute_fk(kin, fk_req, MoveItGetPositionFK.Response(), Time())),
        ("/" + names.MOVEIT_COMPUTE_IK + " fields",
         lambda: ik_answer(kin, ik_query, time.monotonic())),
        ("/" + names.MOVEIT_COMPUTE_IK + " messages",
         lambda: compute_ik(kin, ik_req, MoveItGetPositionIK.Response(), time.monotonic())),
    ]
    print(f"== the answers in-process, median of {calls} calls ==")
    for name, handler in handlers:
        times = {False: [], True: []}
        for _ in range(calls):
            for cold in (False, True):
                if cold:
                    junk.sum()
                t0 = time.perf_counter()
                handler()
                times[cold].append(time.perf_counter() - t0)
        hot, cold = (float(np.median(times[c])) * 1e6 for c in (False, True))
        print(f"{name:<34} hot {hot:7.0f} us   caches evicted ({EVICT_BYTES >> 20} MB walked) "
              f"{cold:7.0f} us")


def interleaved_latency(session, services, calls: int) -> list[Latency]:
    """Round trips of every (type, name, request) in ``services``, ``calls`` each, taken in
    :data:`ROUNDS` interleaved rounds so that a change of the host's load hits all alike."""
    clients = []
    for srv_type, srv_name, request in services:
        client = session.node.create_client(srv_type, srv_name)
        if not client.wait_for_service(timeout_sec=SERVER_TIMEOUT_S):
            raise RuntimeError(f"{srv_name} not available")
        for _ in range(WARMUP_CALLS):
            call_service(session.executor, client, request, 2.0)
        clients.append((client, request))
    samples = [[] for _ in services]
    for _ in range(ROUNDS):
        for k, (client, request) in enumerate(clients):
            for _ in range(calls // ROUNDS):
                t0 = time.perf_counter()
                future = client.call_async(request)
                while not future.done():
                    session.executor.spin_once(timeout_sec=1.0)
                samples[k].append(time.perf_counter() - t0)
    return [Latency(np.array(s)) for s in samples]


if __name__ == "__main__":
    main()
