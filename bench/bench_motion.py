"""``./kr6 bench motion``: planning time, the hand-off to the controller, CPU, tracking.

Prints the core figures of :mod:`bench_motion_core` (planning time per PTP / LIN / CIRC
segment, ruckig's own calculate as the baseline), then with the stack of ``./kr6 up``
running (motion_server with the program's tool):

* CPU of every node and of the whole stack, the robot holding still (target <= 8 % of
  one core in all) and running the thesis's milling program (target <= 20 %), first the
  stack alone (no one reading /tf: robot_state_publisher then does not read
  /joint_states, nor does motion_server while idle), then with this client subscribed to
  /tf and /joint_states as a viewer (kept for the rest); a bare rclpy node idling in the
  same run is the baseline;
* before the stack starts, the floor of its idle data path (``--idle-seconds``): a bare
  publisher of a JointState at 250 Hz (``bare_publisher.py``: sim_robot's wake-ups,
  writer QoS and message, nothing else) with the stack's two receivers of /joint_states
  as bare subscribers (robot_state_publisher's woken thread, motion_server's untaken
  subscription), on a topic of its own; the idle stack is printed as a multiple of it;
* goal pose -> first window of its motion on ``joint_trajectory_controller/
  joint_trajectory`` (p50), and the windows' period (DDS source time);
* the milling program on the simulated robot: max deviation of the simulated tool0 from
  the programmed path outside blends (target <= 0.2 mm), and the tracking error of
  tool0 against the plan at matched stamps (max, RMS); missed physics steps (steps run
  vs simulated time: target 0), host stalls caught up, trajectories that ran out.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage
from trajectory_msgs.msg import JointTrajectory

from bench_motion_core import run_core
from kr6_bringup_scripts.bringup import STACK
from kr6_bringup_scripts.program_runner import run_program
from kr6_description.ros import names, qos
from kr6_description.ros.client import spin_until
from kr6_description.ros.conversions import (duration_to_seconds, pose_from_matrix,
                                             status_values, time_to_seconds)
from kr6_kinematics.kinematics import Kinematics
from kr6_kinematics.program import load_program
from ros_bench import bench_session, cpu_seconds, verdict

GOALS = 20
#: A goal pose whose first window has not come by then counts as lost (inf).
GOAL_WINDOW_TIMEOUT_S = 2.0
IDLE_CPU_TARGET = 0.08
PROGRAM_CPU_TARGET = 0.20
PATH_DEVIATION_TARGET_M = 0.2e-3
PHYSICS_DT = 1e-3
READY_TIMEOUT_S = 30.0
#: After the floor's processes are up: discovery and matching done, the stream steady.
FLOOR_SETTLE_S = 3.0
FLOOR_TOPIC = "/kr6_bench/joint_states"


def stamp_s(msg) -> float:
    return time_to_seconds(msg.header.stamp)


def cpu_shares(procs: dict, spin, seconds: float) -> dict[str, float]:
    """CPU of each process (fraction of one core) while ``spin(seconds)`` runs."""
    before = {n: cpu_seconds(p.pid) for n, p in procs.items()}
    t0 = time.monotonic()
    spin(seconds)
    wall = time.monotonic() - t0
    return {n: (cpu_seconds(p.pid) - before[n]) / wall for n, p in procs.items()}


def print_cpu(label: str, shares: dict[str, float], baseline: str, target: float) -> float:
    stack = sum(v for n, v in shares.items() if n != baseline)
    parts = ", ".join(f"{n} {v * 100:.1f} %" for n, v in shares.items() if n != baseline)
    print(f"{label}: {parts}")
    print(f"{label}: whole stack {stack * 100:.1f} % of one core (baseline: a bare rclpy node "
          f"{shares[baseline] * 100:.2f} %; target <= {target * 100:.0f} %) "
          f"{verdict(stack <= target)}")
    return stack


def idle_floor(session, seconds: float) -> float:
    """CPU (fraction of one core) of the idle stack's /joint_states path with nothing
    but sending and receiving: a bare publisher at 250 Hz and bare subscribers in the
    stack's two receiving ways (processes stopped again afterwards)."""
    parts = {
        "publisher (as sim_robot)": ("bare_publisher", [FLOOR_TOPIC]),
        "woken subscriber (as robot_state_publisher)": ("bare_subscriber",
                                                        ["--threaded", FLOOR_TOPIC]),
        "untaken subscriber (as motion_server)": ("bare_subscriber", ["--untaken", FLOOR_TOPIC]),
    }
    procs = {label: session.start_script(script, args) for label, (script, args) in
             parts.items()}
    try:
        for proc in procs.values():
            proc.wait_for_log("publishing" if proc.name == "bare_publisher" else "subscribed",
                              timeout_s=READY_TIMEOUT_S)
        node = session.node
        if not spin_until(session.executor, lambda: node.count_publishers(FLOOR_TOPIC) == 1
                          and node.count_subscribers(FLOOR_TOPIC) == 2, READY_TIMEOUT_S):
            raise SystemExit(f"the floor's processes did not find each other on "
                             f"{FLOOR_TOPIC}")
        spin_until(session.executor, lambda: False, FLOOR_SETTLE_S)
        shares = cpu_shares(procs, lambda s: spin_until(session.executor, lambda: False, s),
                            seconds)
    finally:
        for proc in procs.values():
            proc.stop()
            session.processes.remove(proc)
    floor = sum(shares.values())
    print("floor: " + ", ".join(f"{n} {v * 100:.1f} %" for n, v in shares.items()))
    print(f"floor: in all {floor * 100:.1f} % of one core (the idle stack's target "
          f"{IDLE_CPU_TARGET * 100:.0f} %)")
    return floor


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--idle-seconds", type=float, default=30.0)
    args = parser.parse_args()
    print("== motion core ==")
    run_core()
    program = load_program()
    with bench_session() as session:
        node, executor = session.node, session.executor
        print(f"\n== the floor of the idle stack's data path ({args.idle_seconds:.0f} s) ==")
        floor = idle_floor(session, args.idle_seconds)
        procs = {n: session.start(n, ["-p", f"tool:={program.tool}"]
                                       if n in ("motion_server", "robot_state_publisher")
                                       else None) for n in STACK}
        procs["bare rclpy node"] = session.start_script("bare_subscriber")
        states: list[JointState] = []
        windows: list[tuple[float, float]] = []   # (callback time, DDS source time), s
        plans: list[JointTrajectory] = []
        status: dict[str, str] = {}
        node.create_subscription(
            JointTrajectory, names.JTC_JOINT_TRAJECTORY,
            lambda m, info: windows.append((time.time(), info["source_timestamp"] * 1e-9)),
            qos.COMMAND)
        node.create_subscription(JointTrajectory, names.PLANNED_TRAJECTORY, plans.append,
                                 qos.LATCHED)
        node.create_subscription(
            DiagnosticArray, names.SIM_STATUS,
            lambda m: status.update(status_values(m)), qos.STATE)
        goal_pub = node.create_publisher(PoseStamped, names.GOAL_POSE, qos.COMMAND)
        ready = spin_until(executor, lambda: status and goal_pub.get_subscription_count() > 0,
                           30.0)
        if not ready:
            raise SystemExit("stack did not come up:\n" + "\n".join(
                p.tail() for p in procs.values()))

        def spin(seconds: float) -> None:
            spin_until(executor, lambda: False, seconds)
        print(f"\n== CPU, the robot holding still ({args.idle_seconds:.0f} s; this client "
              f"does not subscribe to /joint_states meanwhile) ==")
        spin(2.0)
        idle = print_cpu("idle", cpu_shares(procs, spin, args.idle_seconds),
                         "bare rclpy node", IDLE_CPU_TARGET)
        print(f"idle: whole stack {idle / floor:.2f}x the floor of its data path "
              f"({floor * 100:.1f} %); no one subscribes to {names.TF}, so no one to "
              f"{names.resolve(names.JOINT_STATES)}")

        print(f"\n== the milling program, no one reading {names.TF} (CPU; the stack "
              f"alone: this client does not subscribe to {names.resolve(names.JOINT_STATES)} "
              f"either) ==")
        alone: dict = {}
        shares = cpu_shares(procs, lambda _s: alone.update(
            outcome=run_program(node, executor, program)), 0.0)
        print(f"program: {alone['outcome'].message}")
        print_cpu("milling program, no reader", shares, "bare rclpy node", PROGRAM_CPU_TARGET)
        # motion_server reads /joint_states until joint_states_keep after the motion.
        if not spin_until(executor, lambda: node.count_subscribers(names.JOINT_STATES) == 0,
                          READY_TIMEOUT_S):
            print(f"(still {node.count_subscribers(names.JOINT_STATES)} readers of "
                  f"{names.resolve(names.JOINT_STATES)} {READY_TIMEOUT_S:.0f} s after the "
                  f"program)")
        tf_seen = [0]

        def count_tf(_data: bytes) -> None:
            tf_seen[0] += 1
        node.create_subscription(TFMessage, names.TF, count_tf, qos.TF, raw=True)
        if not spin_until(executor, lambda: tf_seen[0] > 10, READY_TIMEOUT_S):
            raise SystemExit(f"no {names.TF} from robot_state_publisher")
        print(f"\n== CPU, holding still, {names.TF} subscribed by this client (as a tf2 "
              f"listener or a viewer would; kept for the rest of the bench) ==")
        spin(2.0)
        print_cpu(f"idle, {names.TF} read", cpu_shares(procs, spin, args.idle_seconds),
                  "bare rclpy node", IDLE_CPU_TARGET)
        node.create_subscription(JointState, names.JOINT_STATES, states.append, qos.STATE)
        spin_until(executor, lambda: len(states) > 10, 10.0)

        print("\n== goal pose -> first window of its motion ==")
        kin = Kinematics(tool=program.tool)
        X_home = kin.forward_kinematics(np.array(states[-1].position)).copy()
        latencies = []
        for k in range(GOALS):
            spin_until(executor, lambda: np.abs(states[-1].velocity).max() < 1e-3
                       and (not windows or time.time() - windows[-1][0] > 0.3), 10.0)
            X = X_home.copy()
            X[1, 3] += 0.1 if k % 2 else -0.1
            msg = PoseStamped(pose=pose_from_matrix(X))
            msg.header.frame_id = "base_link"
            windows.clear()
            sent = time.time()
            goal_pub.publish(msg)
            if spin_until(executor, lambda: bool(windows), GOAL_WINDOW_TIMEOUT_S):
                latencies.append(windows[0][0] - sent)
            else:
                latencies.append(math.inf)
        lat = np.array(latencies)
        print(f"goal pose -> first window at a subscriber: p50 {np.median(lat) * 1e3:.2f} ms, "
              f"p99 {np.percentile(lat, 99) * 1e3:.2f} ms over {len(lat)} goals, "
              f"{np.isinf(lat).sum()} without a window within {GOAL_WINDOW_TIMEOUT_S:.0f} s "
              f"(target p50 <= 10 ms) {verdict(np.median(lat) <= 0.010)}; the first goal "
              f"(motion_server's first plan) {lat[0] * 1e3:.2f} ms")
        spin_until(executor, lambda: time.time() - windows[-1][0] > 0.5
                   and np.abs(states[-1].velocity).max() < 1e-3, 10.0)

        print(f"\n== the milling program '{program.name}' ({len(program.segments)} steps, "
              f"tool {program.tool}) ==")
        windows.clear()
        plans.clear()
        status_before = dict(status)
        start = len(states)
        holder = {}

        def run(_seconds: float) -> None:
            holder["outcome"] = run_program(node, executor, program)
        shares = cpu_shares(procs, run, 0.0)
        outcome = holder["outcome"]
        spin(1.5)
        print(f"program: {outcome.message}")
        print_cpu("milling program", shares, "bare rclpy node", PROGRAM_CPU_TARGET)
        print(f"max deviation of the simulated tool0 from the programmed path outside blends "
              f"{outcome.max_deviation_on_path * 1e3:.4f} mm (target <= 0.2 mm) "
              f"{verdict(outcome.ok and outcome.max_deviation_on_path <= PATH_DEVIATION_TARGET_M)}")
        plan = plans[-1]
        t_plan = stamp_s(plan) + np.array([duration_to_seconds(p.time_from_start)
                                           for p in plan.points])
        q_plan = np.array([p.positions for p in plan.points])
        run_states = [m for m in states[start:] if t_plan[0] <= stamp_s(m) <= t_plan[-1]]
        t_run = np.array([stamp_s(m) for m in run_states])
        q_run = np.array([m.position for m in run_states])
        index = np.clip(np.searchsorted(t_plan, t_run), 1, len(t_plan) - 1)
        w = ((t_run - t_plan[index - 1]) / (t_plan[index] - t_plan[index - 1]))[:, None]
        q_ref = (1 - w) * q_plan[index - 1] + w * q_plan[index]
        error = np.linalg.norm(kin.forward_kinematics_batch(q_run)[:, :3, 3]
                               - kin.forward_kinematics_batch(q_ref)[:, :3, 3], axis=1)
        print(f"tracking error of tool0 against the plan at matched stamps: max "
              f"{error.max() * 1e3:.4f} mm, RMS {np.sqrt(np.mean(error ** 2)) * 1e3:.4f} mm "
              f"over {len(error)} states")
        period = np.diff([w[1] for w in windows])
        print(f"windows sent: {len(windows)}, period p50 {np.median(period) * 1e3:.1f} ms, "
              f"max {period.max() * 1e3:.1f} ms")
        sim_time = float(status["sim_time"])
        missed = round(sim_time / PHYSICS_DT) - int(status["steps"])
        print(f"physics: {status['steps']} steps for {sim_time:.3f} s simulated, missed "
              f"{missed} {verdict(missed == 0)}; host stalls caught up "
              f"{int(status['stalls']) - int(status_before['stalls'])} (worst lag "
              f"{status['worst_lag_ms']} ms); trajectories that ran out "
              f"{int(status['trajectories_ran_out']) - int(status_before['trajectories_ran_out'])} "
              f"(target 0) {verdict(status['trajectories_ran_out'] == status_before['trajectories_ran_out'])}")


if __name__ == "__main__":
    main()
