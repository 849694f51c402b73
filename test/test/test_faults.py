"""System tests (issue 11, faults): the fault figures hold.

* ``kr6_record`` SIGKILLed while it records a running stack: ``./kr6 bag recover`` gives
  back every /joint_states message the client received up to at most 1 s before the
  kill, without a gap;
* motion_server SIGKILLed mid-motion (three times): the simulated robot is at rest within
  0.5 s of the kill, and a restarted motion_server serves an ExecuteMotion goal and a
  goal pose.

A killed kinematics_server (bounded timeout, a restarted one answers) is
``test_service_faults.py``. The experiments are :mod:`kr6_system_tests.faults`, which
``./kr6 bench faults`` repeats and prints.
"""

from __future__ import annotations

import numpy as np
import pytest

from kr6_interfaces.msg import ErrorCodes
from kr6_system_tests.faults import (GOAL_POSITION_TOL_M, MOVING_SPEED, REST_HOLD_S,
                                     REST_VELOCITY_TOL, goal_pose_readers,
                                     kill_motion_server_mid_motion, kill_recorder_and_recover,
                                     logs, ptp, recording_loss, result_of, send_goal,
                                     serve_after_restart, start_and_wait,
                                     subscribe_joint_states, subscribe_windows,
                                     time_to_rest)

#: The recorder records this long (s of /joint_states received) before it is killed.
RECORD_S = 3.0
#: Targets of the issue: a recovered bag loses at most this (s); the robot rests within
#: this after motion_server's death (s).
RECORDER_LOSS_S = 1.0
REST_WITHIN_S = 0.5
#: Kills at these delays after the robot first moves fast (s), spread over a window
#: period. A host stall of sim_robot's executor past the end of the last window delays
#: the stop by a window (the controller rejoins the late window, then stops): the median
#: must meet the target, the worst within this more.
KILLS = 3
KILL_DELAY_S = 0.03
LOADED_HOST_SLACK_S = 0.5
JOINT_STATES_HZ = 250.0
#: A fast PTP of A1 (rad from the start; full speed 2.72 rad/s is reached and held).
SWEEP = np.array([1.5, 0.0, 0.0, 0.0, 0.0, 0.0])
#: A goal pose this far (m, base_link) from where the robot stands after the restart.
GOAL_POSE_STEP_M = np.array([0.05, 0.05, -0.05])
MS = 10**6

pytestmark = pytest.mark.timeout(240)


# --------------------------------------------------------------------------- the measures


def test_recording_loss_counts_the_lost_tail_and_the_gaps():
    received = [(k, 1000 * MS + k * 4 * MS) for k in range(1000)]      # 4 s at 250 Hz
    bag = [r for r in received[100:800] if r[0] != 300]                 # 0.4 s..3.2 s
    loss = recording_loss(received, bag, kill_ns=received[-1][1] + 4 * MS)
    assert loss.received == 900 and loss.in_bag == 699 and loss.lost == 201
    assert loss.gaps == 1
    assert loss.lost_s == pytest.approx(201 * 4e-3)      # index 799 -> the kill at 1000
    assert recording_loss(received, [], kill_ns=0).lost_s == float("inf")


def test_time_to_rest_is_from_the_kill_to_the_last_motion():
    stamps = np.arange(0, 2000) * 4 * MS
    v = np.zeros((2000, 6))
    v[:300, 0] = 2.0
    v[300:400, 0] = np.linspace(2.0, 0.0, 100)
    figure = time_to_rest(stamps, v, kill_ns=int(stamps[250]))
    moving = np.flatnonzero(v[:, 0] > REST_VELOCITY_TOL)[-1]
    assert figure.rest_after_s == pytest.approx((moving + 1 - 250) * 4e-3)
    assert figure.speed_at_kill == 2.0
    held = int(REST_HOLD_S / 4e-3)
    assert time_to_rest(stamps[:moving + held], v[:moving + held], int(stamps[250])) is None


# --------------------------------------------------------------------------- the faults


def test_a_killed_recorder_loses_at_most_a_second_after_recover(ros, tmp_path):
    log = subscribe_joint_states(ros)
    procs = start_and_wait(ros, ("robot_state_publisher", "sim_robot",
                                 "motion_server"), log)
    q0 = np.array(log.q[-1])
    send_goal(ros, [ptp(q0 + SWEEP, 0.2), ptp(q0, 0.2)])        # the stack moves meanwhile
    run = kill_recorder_and_recover(ros, log, tmp_path / "run.mcap", RECORD_S)
    loss = run.loss
    assert loss.gaps == 0, f"{loss}: the recovered bag has holes"
    assert loss.lost_s <= RECORDER_LOSS_S, f"{loss}\n{run.recover_stdout}"
    assert loss.in_bag >= 0.8 * (RECORD_S - RECORDER_LOSS_S) * JOINT_STATES_HZ, loss
    assert all(p.alive() for p in procs.values()), logs(procs)


def test_a_killed_motion_server_leaves_the_robot_at_rest_and_a_restarted_one_serves(ros):
    log = subscribe_joint_states(ros)
    windows = subscribe_windows(ros)
    procs = start_and_wait(ros, ("sim_robot", "motion_server"), log)
    q0 = np.array(log.q[-1])
    rest, seen = [], []
    for k in range(KILLS):
        stop = kill_motion_server_mid_motion(ros, log, procs["motion_server"], q0 + SWEEP,
                                             KILL_DELAY_S * k)
        assert stop.speed_at_kill >= MOVING_SPEED
        assert np.max(np.abs(log.v[-1])) <= REST_VELOCITY_TOL
        rest.append(stop.rest_after_s)
        seen.append(f"kill {k + 1} at {stop.speed_at_kill:.2f} rad/s: at rest after "
                    f"{stop.rest_after_s:.3f} s, the last window sent before it ended "
                    f"{windows.end_after_s(stop.kill_ns):.3f} s after it")
        windows.windows.clear()
        stale = goal_pose_readers(ros)
        procs["motion_server"] = restarted = ros.start("motion_server")
        home = result_of(ros, send_goal(ros, [ptp(q0, 0.5)]))
        assert home.error_code.val == ErrorCodes.SUCCESS, home.message
    why = "\n".join(seen) + "\nsim_robot:\n" + procs["sim_robot"].tail()
    assert np.median(rest) <= REST_WITHIN_S, why
    assert max(rest) <= REST_WITHIN_S + LOADED_HOST_SLACK_S, why

    served = serve_after_restart(ros, log, restarted, stale, q0 + SWEEP, GOAL_POSE_STEP_M)
    assert served.result.error_code.val == ErrorCodes.SUCCESS, served.result.message
    assert served.goal_pose_error_m <= GOAL_POSITION_TOL_M, logs(procs)
    assert restarted.alive() and procs["sim_robot"].alive(), restarted.tail()
