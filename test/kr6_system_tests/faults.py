"""Fault experiments of issue 11 (shared by test/test/test_faults.py and bench_faults.py).

* :func:`kill_recorder_and_recover`: ``kr6_record`` SIGKILLed while it records a running
  stack, the bag rewritten by ``./kr6 bag recover``; what was lost, judged against the
  /joint_states the client itself received (:func:`recording_loss`).
* :func:`kill_motion_server_mid_motion`: motion_server SIGKILLed while the robot moves
  fast; how long after the kill the simulated robot is at rest (:func:`time_to_rest`).
* :func:`serve_after_restart`: a (re)started motion_server takes an ExecuteMotion goal
  and a goal pose again.

Times: ``*_ns`` integers in ns of the system clock (ROS time: the nodes use it, the
/joint_states stamps are on it), ``*_s`` seconds. Every wait is bounded; readiness is
matched endpoints and received data, never a fixed sleep.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import weakref
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence
from uuid import uuid4

import numpy as np
from action_msgs.msg import GoalStatus, GoalStatusArray
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.action import ActionClient
from rclpy.action.client import ClientGoalHandle
from rclpy.qos import qos_profile_action_status_default
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from unique_identifier_msgs.msg import UUID

from kr6_bringup_scripts.bag import tools as bag_tools
from kr6_bringup_scripts.processes import NodeProcess
from kr6_description.ros import names, qos
from kr6_description.ros.conversions import duration_to_seconds, pose_from_matrix, status_values
from kr6_interfaces.action import ExecuteMotion
from kr6_interfaces.msg import MotionSegment
from kr6_kinematics.kinematics import Kinematics

#: Bounds of the waits (s): node start-up (1-2 s here, far more on a loaded host), a
#: goal's answer, a motion's result, a process's exit after SIGKILL.
START_TIMEOUT_S = 30.0
ANSWER_TIMEOUT_S = 1.0
ANSWER_ATTEMPTS = 30
MOTION_TIMEOUT_S = 60.0
EXIT_TIMEOUT_S = 10.0
RECOVER_TIMEOUT_S = 120.0
#: "At rest": every joint slower than this (rad/s; the controller's stopped-velocity
#: tolerance), and for at least ``REST_HOLD_S`` of states after it.
REST_VELOCITY_TOL = 0.01
REST_HOLD_S = 0.3
#: The robot is killed "mid-motion" once some joint moves at least this fast (rad/s).
MOVING_SPEED = 1.0
#: A goal pose counts as reached within this distance of tool0 (m).
GOAL_POSITION_TOL_M = 0.5e-3


# --------------------------------------------------------------------------- pure parts


@dataclass(frozen=True)
class RecordingLoss:
    """What a recovered bag lacks of the /joint_states the client received.

    ``received`` messages published (DDS source time) between the bag's first message
    and the kill; ``in_bag`` of them in the bag; ``gaps`` missing ones published before
    the bag's last message (a recovered bag may only lose its tail); ``lost_s`` from the
    last message in the bag to the kill (s): what SIGKILL cost.
    """

    received: int
    in_bag: int
    gaps: int
    lost_s: float

    @property
    def lost(self) -> int:
        return self.received - self.in_bag


def recording_loss(received: Sequence[tuple[int, int]], bag: Sequence[tuple[int, int]],
                   kill_ns: int) -> RecordingLoss:
    """Compare (header stamp ns, DDS source time ns) of the messages the client received
    with those of the recovered bag; ``kill_ns`` the time of the SIGKILL."""
    if not bag:
        return RecordingLoss(len(received), 0, 0, float("inf"))
    in_bag = {stamp for stamp, _source in bag}
    first = min(source for _stamp, source in bag)
    last = max(source for _stamp, source in bag)
    wanted = [(stamp, source) for stamp, source in received if first <= source < kill_ns]
    kept = sum(1 for stamp, _source in wanted if stamp in in_bag)
    gaps = sum(1 for stamp, source in wanted if source <= last and stamp not in in_bag)
    return RecordingLoss(len(wanted), kept, gaps, max(0, kill_ns - last) * 1e-9)


@dataclass(frozen=True)
class StopFigure:
    """How the robot stopped after a kill at ``kill_ns``: ``rest_after_s`` from the kill
    to the stamp of the first /joint_states from which on every joint stays within the
    rest tolerance; ``speed_at_kill`` the fastest joint (rad/s) in the last state before
    the kill."""

    kill_ns: int
    rest_after_s: float
    speed_at_kill: float


def time_to_rest(stamps_ns: np.ndarray, velocities: np.ndarray, kill_ns: int,
                 tol: float = REST_VELOCITY_TOL) -> StopFigure | None:
    """The :class:`StopFigure` of /joint_states (stamps (N,) ns, velocities (N, 6) rad/s),
    or None if the robot has not yet been at rest for ``REST_HOLD_S`` after the kill."""
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    speed = np.max(np.abs(np.asarray(velocities, dtype=float)), axis=1)
    before = np.flatnonzero(stamps_ns <= kill_ns)
    moving = np.flatnonzero(speed > tol)
    after = moving[-1] + 1 if moving.size else 0
    if after >= len(stamps_ns) or stamps_ns[-1] - stamps_ns[after] < REST_HOLD_S * 1e9:
        return None
    return StopFigure(kill_ns, (int(stamps_ns[after]) - kill_ns) * 1e-9,
                      float(speed[before[-1]]) if before.size else 0.0)


# --------------------------------------------------------------------------- the client side


@dataclass
class JointStateLog:
    """/joint_states as the client received them: stamps and DDS source times (ns),
    positions and velocities (6,) each."""

    stamps_ns: list[int] = field(default_factory=list)
    sources_ns: list[int] = field(default_factory=list)
    q: list[Sequence[float]] = field(default_factory=list)
    v: list[Sequence[float]] = field(default_factory=list)

    def __call__(self, msg: JointState, info: dict) -> None:
        self.stamps_ns.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
        self.sources_ns.append(int(info["source_timestamp"]))
        self.q.append(msg.position)
        self.v.append(msg.velocity)

    def __len__(self) -> int:
        return len(self.stamps_ns)

    def received(self) -> list[tuple[int, int]]:
        return list(zip(self.stamps_ns, self.sources_ns))

    def speed(self) -> float:
        """The fastest joint of the newest state (rad/s)."""
        return float(np.max(np.abs(self.v[-1]))) if self.v else 0.0


def subscribe_joint_states(session) -> JointStateLog:
    log = JointStateLog()
    session.node.create_subscription(JointState, names.JOINT_STATES, log, qos.STATE)
    return log


@dataclass
class WindowLog:
    """The windows motion_server sent on ``joint_trajectory_controller/joint_trajectory``
    as the client received them: (DDS source time, end stamp) ns each, the end being the
    header stamp + the last point's ``time_from_start``."""

    windows: list[tuple[int, int]] = field(default_factory=list)

    def __call__(self, msg: JointTrajectory, info: dict) -> None:
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        end = stamp + int(duration_to_seconds(msg.points[-1].time_from_start) * 1e9)
        self.windows.append((int(info["source_timestamp"]), end))

    def end_after_s(self, kill_ns: int) -> float:
        """From ``kill_ns`` to the end of the last window sent before it (s; NaN if none)."""
        sent = [end for source, end in self.windows if source < kill_ns]
        return (sent[-1] - kill_ns) * 1e-9 if sent else float("nan")


def subscribe_windows(session) -> WindowLog:
    log = WindowLog()
    session.node.create_subscription(JointTrajectory, names.JTC_JOINT_TRAJECTORY, log,
                                     qos.COMMAND)
    return log


def start_and_wait(session, names_: Sequence[str], log: JointStateLog,
                   ros_args: dict[str, list[str]] | None = None) -> dict[str, NodeProcess]:
    """Start nodes; wait (bounded) for /joint_states data and motion_server's endpoints."""
    procs = {n: session.start(n, (ros_args or {}).get(n)) for n in names_}
    action = ActionClient(session.node, ExecuteMotion, names.EXECUTE_MOTION)
    try:
        ok = session.spin_until(lambda: len(log) > 10 and (
            "motion_server" not in procs or action.server_is_ready())
            or any(not p.alive() for p in procs.values()), START_TIMEOUT_S)
    finally:
        action.destroy()
    if not ok or not all(p.alive() for p in procs.values()):
        raise AssertionError("stack did not come up:\n" + logs(procs))
    return procs


def logs(procs: dict[str, NodeProcess]) -> str:
    return "\n".join(f"--- {n}\n{p.tail()}" for n, p in procs.items())


def kill(proc: NodeProcess) -> int:
    """SIGKILL ``proc``; the system time (ns) of the kill. Waits (bounded) for its exit."""
    kill_ns = time.time_ns()
    os.kill(proc.pid, signal.SIGKILL)
    rc = proc.wait_exit(EXIT_TIMEOUT_S)
    if rc != -signal.SIGKILL:
        raise AssertionError(f"{proc.name} exited with {rc}, not by SIGKILL:\n{proc.tail()}")
    return kill_ns


# --------------------------------------------------------------------------- (a) recorder


@dataclass(frozen=True)
class RecorderKill:
    loss: RecordingLoss
    recovered: Path
    recover_stdout: str


def bag_joint_states(path: Path) -> list[tuple[int, int]]:
    """(header stamp ns, publish time ns) of every /joint_states message of a bag."""
    out = []
    topic = names.resolve(names.JOINT_STATES)
    for _channel, _schema, message in bag_tools.iter_messages(path, [topic]):
        msg = deserialize_message(message.data, JointState)
        out.append((msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec,
                    message.publish_time))
    return out


def recover_bag(bag: Path, env: dict[str, str]) -> tuple[Path, str]:
    """``./kr6 bag recover BAG`` (bag_tools' command line); the recovered file."""
    result = subprocess.run([sys.executable, "-m", "kr6_bringup_scripts.bag.tools", "recover",
                             str(bag)], env=env, capture_output=True, text=True,
                            timeout=RECOVER_TIMEOUT_S)
    if result.returncode != 0:
        raise AssertionError(f"bag recover failed ({result.returncode}):\n{result.stderr}")
    return bag_tools.default_recovered_path(bag), result.stdout


def kill_recorder_and_recover(session, log: JointStateLog, bag: Path,
                              record_s: float) -> RecorderKill:
    """Record the running stack into ``bag``, SIGKILL the recorder once the client has
    received ``record_s`` of /joint_states since the recorder's /joint_states matched on
    both sides, recover, compare.

    Matched: the recorder's reader says so in its log, and sim_robot's writer counts every
    reader in the graph in /kr6/sim/status (``joint_states_subscribers``; a state written
    before that never reaches the recorder). Under load the recorder's subscription was in the
    graph 2.3 s before it matched, and a bag that had recorded 1.5 s of the 3 failed the
    check of its size.
    """
    readers: list[int] = []
    status_sub = session.node.create_subscription(
        DiagnosticArray, names.SIM_STATUS,
        lambda m: readers.append(int(status_values(m)["joint_states_subscribers"])),
        qos.STATE)
    try:
        if not session.spin_until(lambda: bool(readers), START_TIMEOUT_S):
            raise AssertionError(f"no {names.SIM_STATUS}")
        before = readers[-1]
        recorder = session.start("kr6_record", args=[str(bag)])
        matched = f"{names.resolve(names.JOINT_STATES)}: 1 publisher(s) matched"
        # sim_robot's writer has matched every /joint_states subscription in the graph
        # (robot_state_publisher subscribes too once the recorder reads /tf, and
        # motion_server only while it moves: a count that grew is not the recorder's).
        ok = session.spin_until(lambda: (
            matched in recorder.tail(400) and readers[-1] > before and
            readers[-1] >= session.node.count_subscribers(names.JOINT_STATES))
            or not recorder.alive(), START_TIMEOUT_S)
    finally:
        session.node.destroy_subscription(status_sub)
    if not ok or not recorder.alive():
        raise AssertionError(f"the recorder's /joint_states did not match on both sides "
                             f"(sim's readers {before} -> {readers[-1]}):\n{recorder.tail()}")
    start = len(log)
    session.spin_until(lambda: len(log) > start and (log.stamps_ns[-1] - log.stamps_ns[start])
                       >= record_s * 1e9 or not recorder.alive(), record_s + START_TIMEOUT_S)
    if not recorder.alive():
        raise AssertionError(f"the recorder died:\n{recorder.tail()}")
    kill_ns = kill(recorder)
    session.spin_for(0.2)      # messages published before the kill, still on their way
    recovered, stdout = recover_bag(bag, session.lease.env)
    return RecorderKill(recording_loss(log.received(), bag_joint_states(recovered), kill_ns),
                        recovered, stdout)


# --------------------------------------------------------------------------- (b) motion_server


def ptp(q: np.ndarray, velocity_scaling: float = 1.0) -> MotionSegment:
    return MotionSegment(type=MotionSegment.PTP, joint_target=[float(x) for x in q],
                         velocity_scaling=velocity_scaling, acceleration_scaling=1.0)


#: action_msgs/GoalStatus values of a goal the server has accepted (accepted .. aborted).
ACCEPTED_STATES = frozenset(range(GoalStatus.STATUS_ACCEPTED, GoalStatus.STATUS_ABORTED + 1))
#: A result not received this long after the request is asked for again (s).
RESULT_RESEND_S = 2.0


@dataclass
class MotionClient:
    """The session's one ExecuteMotion client, and the newest status the server's
    ``_action/status`` topic gave each goal (uuid bytes -> action_msgs/GoalStatus value)."""

    action: ActionClient
    status: dict[bytes, int] = field(default_factory=dict)

    def on_status(self, msg: GoalStatusArray) -> None:
        for goal in msg.status_list:
            self.status[bytes(goal.goal_info.goal_id.uuid)] = goal.status


_MOTION_CLIENTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def motion_client(session) -> MotionClient:
    """The session's :class:`MotionClient`, made at first use (one per session: a client
    per goal would leave its endpoints behind, and every restarted server would have to
    discover them all)."""
    client = _MOTION_CLIENTS.get(session)
    if client is None:
        client = MotionClient(ActionClient(session.node, ExecuteMotion, names.EXECUTE_MOTION))
        session.node.create_subscription(GoalStatusArray,
                                         f"{names.EXECUTE_MOTION}/_action/status",
                                         client.on_status, qos_profile_action_status_default)
        _MOTION_CLIENTS[session] = client
    return client


def send_goal(session, segments: list[MotionSegment]) -> ClientGoalHandle:
    """Send an ExecuteMotion goal; its accepted handle. Resent every ``ANSWER_TIMEOUT_S``
    (bounded) while unanswered: a goal sent before a freshly started server matched this
    client is lost, and so is the answer the server sends before it matched this client's
    reader. A copy whose answer was lost but which the server's status topic shows
    accepted is that goal (it runs: a second copy would be refused or run after it). The
    first copy accepted, by either sign, wins."""
    client = motion_client(session)
    goal = ExecuteMotion.Goal(segments=segments)
    sent: list[tuple[UUID, object]] = []

    def first_accepted() -> ClientGoalHandle | None:
        for uuid, future in sent:
            if future.done() and future.result().accepted:
                return future.result()
            if client.status.get(bytes(uuid.uuid)) in ACCEPTED_STATES:
                return ClientGoalHandle(client.action, uuid,
                                        ExecuteMotion.Impl.SendGoalService.Response(
                                            accepted=True))
        return None

    def answered() -> bool:
        return first_accepted() is not None or all(f.done() for _, f in sent)
    for _ in range(ANSWER_ATTEMPTS):
        if not session.spin_until(client.action.server_is_ready, START_TIMEOUT_S):
            break
        uuid = UUID(uuid=list(uuid4().bytes))
        sent.append((uuid, client.action.send_goal_async(goal, goal_uuid=uuid)))
        if session.spin_until(answered, ANSWER_TIMEOUT_S):
            break
    handle = first_accepted()
    if handle is not None:
        return handle
    if sent and all(f.done() for _, f in sent):
        raise AssertionError("goal rejected")
    raise AssertionError(f"{names.EXECUTE_MOTION}: no answer to {len(sent)} goals")


def result_of(session, handle: ClientGoalHandle) -> ExecuteMotion.Result:
    """The goal's result (bounded); asked for again every ``RESULT_RESEND_S`` (an answer
    sent before the server matched this client's reader is lost)."""
    deadline = time.monotonic() + MOTION_TIMEOUT_S
    futures = []
    while True:
        futures.append(handle.get_result_async())
        remaining = deadline - time.monotonic()
        if session.spin_until(lambda: any(f.done() for f in futures),
                              min(RESULT_RESEND_S, max(remaining, 0.0))):
            return next(f for f in futures if f.done()).result().result
        if time.monotonic() >= deadline:
            raise AssertionError(f"no result within {MOTION_TIMEOUT_S} s")


def kill_motion_server_mid_motion(session, log: JointStateLog, server: NodeProcess,
                                  q_goal: np.ndarray, delay_s: float = 0.0) -> StopFigure:
    """A fast PTP to ``q_goal``; SIGKILL motion_server ``delay_s`` after the robot first
    moves at ``MOVING_SPEED``; wait (bounded) until the robot rests; the figure."""
    send_goal(session, [ptp(q_goal)])
    if not session.spin_until(lambda: log.speed() >= MOVING_SPEED or not server.alive(),
                              MOTION_TIMEOUT_S) or not server.alive():
        raise AssertionError(f"the robot never moved at {MOVING_SPEED} rad/s:\n{server.tail()}")
    if delay_s > 0.0:
        session.spin_for(delay_s)
    kill_ns = kill(server)
    start = len(log)
    figure: list[StopFigure | None] = [None]

    def rested() -> bool:
        figure[0] = time_to_rest(np.array(log.stamps_ns[start - 1:]),
                                 np.array(log.v[start - 1:]), kill_ns)
        return figure[0] is not None
    if not session.spin_until(rested, MOTION_TIMEOUT_S):
        raise AssertionError(f"the robot did not come to rest within {MOTION_TIMEOUT_S} s "
                             f"of the kill (speed now {log.speed():.3f} rad/s)")
    return figure[0]


@dataclass(frozen=True)
class Served:
    """A (re)started motion_server serving: ExecuteMotion's result and how far tool0
    ended from a goal pose (m); ``first_answer_s`` from its start to the goal's answer."""

    result: ExecuteMotion.Result
    goal_pose_error_m: float
    first_answer_s: float


def goal_pose_readers(session) -> set[tuple[int, ...]]:
    """GIDs of the /kr6/goal_pose subscriptions in the graph (a killed node's stay until
    its DDS lease ends)."""
    return {tuple(info.endpoint_gid) for info in
            session.node.get_subscriptions_info_by_topic(names.GOAL_POSE)}


def serve_after_restart(session, log: JointStateLog, server: NodeProcess,
                        stale_readers: set[tuple[int, ...]], q_home: np.ndarray,
                        dp_B: np.ndarray) -> Served:
    """ExecuteMotion PTP to ``q_home``, then a goal pose ``dp_B`` (m, base_link) away,
    sent once a goal-pose reader not in ``stale_readers`` (taken before the restart) is
    matched."""
    handle = send_goal(session, [ptp(q_home, velocity_scaling=0.5)])
    first_answer_s = time.monotonic() - server.started_at
    result = result_of(session, handle)
    kin = Kinematics()
    X_goal = kin.forward_kinematics(np.array(log.q[-1])).copy()
    X_goal[:3, 3] += dp_B
    publisher = session.node.create_publisher(PoseStamped, names.GOAL_POSE, qos.COMMAND)

    def matched() -> bool:
        readers = goal_pose_readers(session)
        return bool(readers - stale_readers) and \
            publisher.get_subscription_count() >= len(readers)

    def error() -> float:
        return float(np.linalg.norm(kin.forward_kinematics(np.array(log.q[-1]))[:3, 3]
                                    - X_goal[:3, 3]))
    try:
        if not session.spin_until(matched, START_TIMEOUT_S):
            raise AssertionError(f"no new {names.GOAL_POSE} reader matched:\n{server.tail()}")
        msg = PoseStamped(pose=pose_from_matrix(X_goal))
        msg.header.frame_id = kin.model.base_frame
        publisher.publish(msg)
        session.spin_until(lambda: error() <= GOAL_POSITION_TOL_M, MOTION_TIMEOUT_S)
        return Served(result, error(), first_answer_s)
    finally:
        session.node.destroy_publisher(publisher)
