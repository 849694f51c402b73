"""``./kr6 bench faults``: the fault figures of issue 11, each run several times.

On a private domain, with the nodes as processes (the experiments are
:mod:`kr6_system_tests.faults`, the same as ``test/test/test_faults.py``):

* **recorder**: ``kr6_record`` records sim_robot + motion_server (+ the robot
  description) while the robot moves, is SIGKILLed, ``./kr6 bag recover`` rewrites the
  bag; what the bag lacks of the /joint_states this client received (target: only the
  tail, <= 1 s). Baseline: the recorder's chunk period (0.5 s), the loss it promises.
* **motion_server**: SIGKILLed while A1 moves fast, ``--kills`` times at delays spread
  over one window period; time from the kill to the robot at rest (every |v| <= 0.01
  rad/s; target <= 0.5 s), split into kill -> end of the last window the controller got
  (decided by motion_server's ``window_period`` + ``window_lead``) and that end -> rest
  (the controller's jerk-limited stop and the servo settling; a host stall of sim_robot's
  executor past that end adds a window: it rejoins the late window, then stops); then a
  restarted
  motion_server: time from its start to the first accepted goal, and a goal pose reached.
* **kinematics_server**: SIGKILLed; a call to the dead server ends at its bound (2 s
  asked), a restarted one answers (time from the restart to the first answer).
"""

from __future__ import annotations

import argparse
import re
import tempfile
import time
from pathlib import Path

import numpy as np
from sensor_msgs.msg import JointState

from kr6_description.ros import names, qos
from kr6_description.ros.client import ServiceTimeoutError, call_service
from kr6_interfaces.msg import ErrorCodes
from kr6_interfaces.srv import GetPositionFK
from kr6_system_tests.faults import (GOAL_POSITION_TOL_M, goal_pose_readers, kill,
                                     kill_motion_server_mid_motion, kill_recorder_and_recover,
                                     ptp, result_of, send_goal, serve_after_restart,
                                     start_and_wait, subscribe_joint_states,
                                     subscribe_windows)
from kr6_system_tests.harness import ros_test_session
from ros_bench import verdict

RECORDER_LOSS_TARGET_S = 1.0
CHUNK_PERIOD_S = 0.5
REST_TARGET_S = 0.5
SWEEP = np.array([1.5, 0.0, 0.0, 0.0, 0.0, 0.0])
GOAL_POSE_STEP_M = np.array([0.05, 0.05, -0.05])
DEAD_CALL_TIMEOUT_S = 2.0
RESTART_TIMEOUT_S = 30.0
RESTART_ATTEMPTS = 15
#: motion_server's default window period (s): the kills are spread over one.
WINDOW_PERIOD_S = 0.1
SEED = 11


def stats(values: list[float]) -> str:
    a = np.array(values)
    return f"min {a.min():.3f}  median {np.median(a):.3f}  max {a.max():.3f} s"


def bench_recorder(runs: int, record_s: float) -> None:
    print(f"== recorder SIGKILLed after {record_s:.0f} s of a running stack, then "
          f"`./kr6 bag recover` ({runs} runs) ==")
    losses = []
    for run in range(runs):
        with ros_test_session(Path(tempfile.mkdtemp(prefix="kr6-bench-faults-")),
                              "kr6_bench_faults") as ros:
            log = subscribe_joint_states(ros)
            start_and_wait(ros, ("robot_state_publisher", "sim_robot",
                                 "motion_server"), log)
            q0 = np.array(log.q[-1])
            send_goal(ros, [ptp(q0 + SWEEP, 0.2), ptp(q0, 0.2)])
            result = kill_recorder_and_recover(ros, log, ros.log_dir / "run.mcap", record_s)
            loss = result.loss
            losses.append(loss.lost_s)
            print(f"run {run + 1}: {loss.received} /joint_states received after the bag's "
                  f"first, {loss.in_bag} in the recovered bag, {loss.gaps} gaps; lost the "
                  f"last {loss.lost_s:.3f} s ({loss.lost} messages)")
    worst = max(losses)
    print(f"recorder SIGKILL: lost {stats(losses)} (baseline: the chunk period "
          f"{CHUNK_PERIOD_S} s; target <= {RECORDER_LOSS_TARGET_S} s) "
          f"{verdict(worst <= RECORDER_LOSS_TARGET_S)}")


def bench_motion_server(kills: int) -> None:
    print(f"\n== motion_server SIGKILLed mid-motion (A1 at full speed), {kills} kills ==")
    rng = np.random.default_rng(SEED)
    delays = (np.arange(kills) + rng.uniform(0, 1, kills)) * WINDOW_PERIOD_S / kills
    rest, to_window_end, window_end_to_rest, first_answer = [], [], [], []
    with ros_test_session(Path(tempfile.mkdtemp(prefix="kr6-bench-faults-")),
                          "kr6_bench_faults") as ros:
        log = subscribe_joint_states(ros)
        windows = subscribe_windows(ros)
        procs = start_and_wait(ros, ("sim_robot", "motion_server"), log)
        server = procs["motion_server"]
        match = re.search(r"windows of (\d+) ms every (\d+) ms", server.tail(40))
        if match:
            print(f"motion_server: windows of {match[1]} ms every {match[2]} ms "
                  f"(window_period + window_lead, window_period)")
        q0 = np.array(log.q[-1])
        for k, delay in enumerate(delays):
            stop = kill_motion_server_mid_motion(ros, log, server, q0 + SWEEP, float(delay))
            end_s = windows.end_after_s(stop.kill_ns)
            rest.append(stop.rest_after_s)
            to_window_end.append(end_s)
            window_end_to_rest.append(stop.rest_after_s - end_s)
            print(f"kill {k + 1} ({delay * 1e3:.0f} ms after 1 rad/s, "
                  f"{stop.speed_at_kill:.2f} rad/s): at rest after {stop.rest_after_s:.3f} s "
                  f"= {end_s:.3f} s to the end of the last window + "
                  f"{stop.rest_after_s - end_s:.3f} s stop")
            stale = goal_pose_readers(ros)
            server = ros.start("motion_server")
            procs["motion_server"] = server
            handle = send_goal(ros, [ptp(q0, 0.5)])
            first_answer.append(time.monotonic() - server.started_at)
            home = result_of(ros, handle)
            if home.error_code.val != ErrorCodes.SUCCESS:
                raise SystemExit(f"restarted motion_server: {home.message}")
            windows.windows.clear()
        served = serve_after_restart(ros, log, server, stale, q0 + SWEEP, GOAL_POSE_STEP_M)
    print(f"motion_server SIGKILL -> at rest: {stats(rest)} (target <= {REST_TARGET_S} s) "
          f"{verdict(max(rest) <= REST_TARGET_S)}")
    print(f"   kill -> end of the last window: {stats(to_window_end)}")
    print(f"   end of the last window -> rest: {stats(window_end_to_rest)}")
    ok = (served.result.error_code.val == ErrorCodes.SUCCESS
          and served.goal_pose_error_m <= GOAL_POSITION_TOL_M)
    print(f"restarted motion_server: first goal accepted {stats(first_answer)} after its "
          f"start; ExecuteMotion '{served.result.message[:60]}', goal pose reached within "
          f"{served.goal_pose_error_m * 1e3:.3f} mm {verdict(ok)}")


def bench_kinematics_server() -> None:
    print("\n== kinematics_server SIGKILLed, then restarted ==")
    with ros_test_session(Path(tempfile.mkdtemp(prefix="kr6-bench-faults-")),
                          "kr6_bench_faults") as ros:
        server = ros.start("kinematics_server")
        fk = ros.node.create_client(GetPositionFK, names.COMPUTE_FK, qos_profile=qos.SERVICES)
        ros.wait_for_service(fk, server)
        request = GetPositionFK.Request(robot_state=JointState(position=[0.0] * 6))
        call_service(ros.executor, fk, request, RESTART_TIMEOUT_S)
        kill(server)
        started = time.monotonic()
        try:
            call_service(ros.executor, fk, request, DEAD_CALL_TIMEOUT_S)
            dead = "answered (?)"
        except ServiceTimeoutError:
            dead = f"ServiceTimeoutError after {time.monotonic() - started:.3f} s"
        restarted = ros.start("kinematics_server")
        answer = call_service(ros.executor, fk, request, RESTART_TIMEOUT_S,
                              attempts=RESTART_ATTEMPTS)
        first = time.monotonic() - restarted.started_at
    print(f"call to the killed server (bound {DEAD_CALL_TIMEOUT_S} s): {dead}")
    print(f"restarted server: first answer {first:.2f} s after its start "
          f"{verdict(answer.error_code.val == ErrorCodes.SUCCESS)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recorder-runs", type=int, default=3)
    parser.add_argument("--record-seconds", type=float, default=4.0)
    parser.add_argument("--kills", type=int, default=5)
    args = parser.parse_args()
    bench_recorder(args.recorder_runs, args.record_seconds)
    bench_motion_server(args.kills)
    bench_kinematics_server()


if __name__ == "__main__":
    main()
