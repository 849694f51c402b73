"""System tests: simulated time for the stack, sim_robot's step service, real_time_factor.

Over DDS on a private domain, real node processes: the B7 milling program on a stack
that follows sim_robot's fast ``/clock`` (``use_sim_time``) gives the path deviation of
the wall-clock run, in less wall time; ``/kr6/sim/step`` advances a lock-step sim by
exactly N physics steps; ``real_time_factor`` paces the realtime clock.
"""

from __future__ import annotations

import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from kr6_bringup_scripts.bringup import sim_time_params
from kr6_bringup_scripts.program_runner import ProgramOutcome, run_program
from kr6_description.ros import names, qos
from kr6_description.ros.client import call_service
from kr6_description.ros.conversions import status_values, time_to_seconds
from kr6_interfaces.msg import ErrorCodes
from kr6_interfaces.srv import StepSimulation
from kr6_kinematics.program import load_program

START_TIMEOUT_S = 30.0
UP_TIMEOUT_S = 90.0
PROGRAM_TIMEOUT_S = 180.0
PHYSICS_DT = 1e-3
PUBLISH_EVERY = 4
#: The same plan, the same controller and the same physics on either clock: the
#: deviations agree to a few micrometres (the start of the plan on the measured state,
#: and which /joint_states reach motion_server, differ).
SAME_DEVIATION_TOL_M = 10e-6
#: ... unless the host stalled motion_server beyond its window lead in one of the runs
#: (the result says so): then the robot slowed down on the path there, within
#: test_milling_program's path tolerance.
STALLED_PATH_TOL_M = 1e-3
#: Simulated duration of the program on either clock (s): the plan's, plus the settling.
SAME_DURATION_TOL_S = 0.05
#: Measured real-time factor against the one asked for (relative).
RTF_TOL = 0.02
RTF_WINDOW_S = 4.0


def _ros_args(params: list[str]) -> list[str]:
    return [x for p in params for x in ("-p", p)]


def _run_milling(ros, sim_time: str | None) -> tuple[ProgramOutcome, float]:
    """Start sim_robot and motion_server (on ``sim_time`` or the wall clock), run B7;
    (outcome, wall seconds of the program), the nodes stopped again."""
    program = load_program()
    params = sim_time_params(sim_time, ["sim_robot", "motion_server"]) if sim_time else {}
    procs = [ros.start("sim_robot", _ros_args(params.get("sim_robot", []))),
             ros.start("motion_server", _ros_args(params.get("motion_server", []) +
                                                  [f"tool:={program.tool}"]))]
    states: list[JointState] = []
    sub = ros.node.create_subscription(JointState, names.JOINT_STATES, states.append,
                                       qos.STATE)
    try:
        assert ros.spin_until(lambda: bool(states) or not all(p.alive() for p in procs),
                              START_TIMEOUT_S), "\n".join(p.tail() for p in procs)
        started = time.monotonic()
        outcome = run_program(ros.node, ros.executor, program,
                              result_timeout_s=PROGRAM_TIMEOUT_S)
        wall = time.monotonic() - started
        logs = "\n".join(p.tail() for p in procs)
        assert outcome.error_code == ErrorCodes.SUCCESS, outcome.message + logs
        assert all(p.alive() for p in procs), logs
    finally:
        ros.node.destroy_subscription(sub)
        for proc in procs:
            proc.stop()
    return outcome, wall


def test_milling_in_fast_sim_time_matches_real_time(ros):
    realtime, realtime_wall = _run_milling(ros, None)
    fast, fast_wall = _run_milling(ros, "fast")
    stalled = any("stream stalled" in o.message for o in (realtime, fast))
    tolerance = STALLED_PATH_TOL_M if stalled else SAME_DEVIATION_TOL_M
    report = (f"real time: {realtime.message} ({realtime_wall:.1f} s wall); "
              f"fast: {fast.message} ({fast_wall:.1f} s wall)")
    assert abs(fast.max_deviation_on_path - realtime.max_deviation_on_path) <= tolerance, \
        report
    assert fast.max_blend_excess <= 0.0, report
    assert abs(fast.duration - realtime.duration) <= SAME_DURATION_TOL_S, report
    assert fast_wall < realtime_wall, report


def _start_lockstep_sim(ros):
    params = sim_time_params("lockstep", ["sim_robot"])["sim_robot"]
    return ros.start("sim_robot", _ros_args(params))


def test_step_service_advances_exactly_n_steps(ros):
    proc = _start_lockstep_sim(ros)
    client = ros.node.create_client(StepSimulation, names.SIM_STEP,
                                    qos_profile=qos.SERVICES)
    ros.wait_for_service(client, proc)
    states: list[JointState] = []
    clocks: list[Clock] = []
    # A step of 1,000 sends its 250 /joint_states in one burst: the consumer's depth.
    ros.node.create_subscription(JointState, names.JOINT_STATES, states.append,
                                 qos.STATE_CONSUMER)
    ros.node.create_subscription(Clock, names.CLOCK, clocks.append, qos.CLOCK)

    def step(n: int) -> StepSimulation.Response:
        return call_service(ros.executor, client, StepSimulation.Request(steps=n), 10.0)

    first = step(PUBLISH_EVERY)
    assert first.success, first.message
    # The subscriptions have matched once a stepped publish arrives (bounded).
    deadline = time.monotonic() + START_TIMEOUT_S
    while not states and time.monotonic() < deadline:
        first = step(PUBLISH_EVERY)
        ros.spin_for(0.05)
    assert states, proc.tail()
    assert first.total_steps % PUBLISH_EVERY == 0
    before = len(states)
    n = 1000
    res = step(n)
    assert res.success, res.message
    assert res.total_steps == first.total_steps + n
    assert abs(res.sim_time - res.total_steps * PHYSICS_DT) < 1e-9
    assert ros.spin_until(lambda: len(states) >= before + n // PUBLISH_EVERY, 5.0)
    ros.spin_for(0.3)
    new = states[before:]
    assert len(new) == n // PUBLISH_EVERY, "one /joint_states per publish period"
    stamps = [time_to_seconds(m.header.stamp) for m in new]
    assert abs(stamps[-1] - res.sim_time) < 1e-9, "simulated time from 0 on the stamps"
    assert abs(time_to_seconds(clocks[-1].clock) - res.sim_time) < 1e-9
    odd = step(3)
    assert odd.success and odd.total_steps == res.total_steps + 3
    for bad in (0, 100_001):
        refused = step(bad)
        assert not refused.success and "must be" in refused.message
        assert refused.total_steps == odd.total_steps, "nothing ran"
    assert proc.alive(), proc.tail()


def test_step_service_refused_on_a_running_clock(ros):
    proc = ros.start("sim_robot")
    client = ros.node.create_client(StepSimulation, names.SIM_STEP,
                                    qos_profile=qos.SERVICES)
    ros.wait_for_service(client, proc)
    res = call_service(ros.executor, client, StepSimulation.Request(steps=10), 10.0)
    assert not res.success and "lockstep" in res.message


class _Status:
    """/kr6/sim/status as (wall time received, values); rates from sim_robot's own
    figures (its ``wall_time``: a status delivered late on a loaded host, by 0.2 s
    once, does not skew them)."""

    def __init__(self, ros) -> None:
        self.seen: list[tuple[float, dict[str, str]]] = []
        ros.node.create_subscription(DiagnosticArray, names.SIM_STATUS, self._on, qos.STATE)

    def _on(self, msg: DiagnosticArray) -> None:
        self.seen.append((time.monotonic(), status_values(msg)))

    def rate_over(self, ros, seconds: float) -> float:
        """Simulated over wall seconds between two status messages ``seconds`` apart."""
        assert ros.spin_until(lambda: bool(self.seen), START_TIMEOUT_S)
        start = len(self.seen) - 1
        assert ros.spin_until(lambda: self.seen[-1][0] - self.seen[start][0] >= seconds,
                              seconds * 3)
        (_, s0), (_, s1) = self.seen[start], self.seen[-1]
        return ((float(s1["sim_time"]) - float(s0["sim_time"]))
                / (float(s1["wall_time"]) - float(s0["wall_time"])))


def _set_parameter(ros, node: str, name: str, value: float) -> None:
    client = ros.node.create_client(SetParameters, f"/{node}/set_parameters")
    request = SetParameters.Request(parameters=[ParameterMsg(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=value))])
    res = call_service(ros.executor, client, request, 10.0)
    assert res.results[0].successful, res.results[0].reason


def test_real_time_factor_paces_the_realtime_clock(ros):
    proc = ros.start("sim_robot", ["-p", "real_time_factor:=2.0"])
    status = _Status(ros)
    rate = status.rate_over(ros, RTF_WINDOW_S)
    assert abs(rate - 2.0) <= 2.0 * RTF_TOL, (rate, proc.tail())
    last = status.seen[-1][1]
    assert float(last["target_real_time_factor"]) == 2.0
    _set_parameter(ros, "sim_robot", "real_time_factor", 0.5)
    status.rate_over(ros, 1.5)   # the change lands within the first interval
    rate = status.rate_over(ros, RTF_WINDOW_S)
    assert abs(rate - 0.5) <= 0.5 * RTF_TOL, (rate, proc.tail())
    assert proc.alive(), proc.tail()


def test_up_on_lockstep_sim_time_steps_the_whole_stack(ros, tmp_path):
    """``./kr6 up --sim-time lockstep``: ready by the step service; every node follows
    /clock (use_sim_time), sim_robot's time starts at 0 and moves only when stepped."""
    runs = tmp_path / "runs"

    def bringup(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "kr6_bringup_scripts.bringup",
                               "--runs-dir", str(runs), *args], env=ros.lease.env,
                              capture_output=True, text=True, timeout=UP_TIMEOUT_S)
    up = bringup("up", "--domain", str(ros.lease.domain_id), "--sim-time", "lockstep",
                 "--only", "sim_robot,motion_server,kinematics_server")
    try:
        assert up.returncode == 0, up.stdout + up.stderr
        for node in ("sim_robot", "motion_server", "kinematics_server"):
            client = ros.node.create_client(GetParameters, f"/{node}/get_parameters")
            res = call_service(ros.executor, client, GetParameters.Request(
                names=["use_sim_time"]), 10.0)
            assert res.values[0].bool_value, node
        client = ros.node.create_client(StepSimulation, names.SIM_STEP,
                                        qos_profile=qos.SERVICES)
        first = call_service(ros.executor, client, StepSimulation.Request(steps=8), 10.0)
        assert first.success and first.total_steps == 8, first.message
        ros.spin_for(0.5)
        again = call_service(ros.executor, client, StepSimulation.Request(steps=8), 10.0)
        assert again.total_steps == 16, "simulated time stands still between steps"
        assert abs(again.sim_time - 16 * PHYSICS_DT) < 1e-9
    finally:
        down = bringup("down")
        assert down.returncode == 0, down.stdout + down.stderr
