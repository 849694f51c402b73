"""System test: the ./kr6 client commands (cli.py) as processes: options after the
subcommand, distinct exit codes for usage errors and no answer, a bounded wait for a
missing server, and `topics` waiting for discovery."""

from __future__ import annotations

from kr6_bringup_scripts.cli import EXIT_ERROR, EXIT_NO_ANSWER, EXIT_OK, EXIT_USAGE
from kr6_bringup_scripts.domain import lease_domain
from kr6_description.ros import names
from kr6_interfaces.srv import GetPositionFK
from kr6_system_tests.harness import run_cli

Q_ZERO = ["0"] * 6
#: The bound asked of a command with no server, and how much longer than a usage error
#: (same start-up and shut-down) it may take: the old client took 3x its timeout.
NO_SERVER_TIMEOUT_S = 2.0
NO_SERVER_SLACK_S = 2.0


def test_usage_errors_and_no_answer_have_distinct_exit_codes():
    with lease_domain() as lease:       # a domain without any node
        _usage_errors_then_no_answer(lease.env)


def _usage_errors_then_no_answer(env: dict[str, str]) -> None:
    usage_errors = (["fk", "1", "2", "3"], ["fk", *Q_ZERO, "--bogus"],
                    ["fk", "a", *Q_ZERO[1:]], ["ik", "0", "0", "1"], ["topics", "echo"],
                    ["fk", *Q_ZERO, "--timeout", "0"], ["control", "bogus"],
                    ["control", "switch_controllers"])
    slowest_usage_error = 0.0
    for args in usage_errors:
        result, seconds = run_cli(env, *args)
        assert result.returncode == EXIT_USAGE, (args, result.stderr)
        slowest_usage_error = max(slowest_usage_error, seconds)

    for args in (["fk", *Q_ZERO, "--timeout", str(NO_SERVER_TIMEOUT_S)],
                 ["--timeout", str(NO_SERVER_TIMEOUT_S), "id", *Q_ZERO]):
        result, seconds = run_cli(env, *args)
        assert result.returncode == EXIT_NO_ANSWER, (args, result.stderr)
        assert "no server within" in result.stderr, result.stderr
        assert seconds < slowest_usage_error + NO_SERVER_TIMEOUT_S + NO_SERVER_SLACK_S, (
            args, seconds, slowest_usage_error)
        assert seconds >= NO_SERVER_TIMEOUT_S

    result, seconds = run_cli(env, "move", "ptp", *Q_ZERO, "--timeout", str(NO_SERVER_TIMEOUT_S))
    assert result.returncode == EXIT_NO_ANSWER and "not available" in result.stderr, result
    assert seconds < slowest_usage_error + NO_SERVER_TIMEOUT_S + NO_SERVER_SLACK_S, seconds

    result, _ = run_cli(env, "topics", "--timeout", "1")
    assert result.returncode == EXIT_NO_ANSWER and "no other node" in result.stderr


def test_commands_against_running_servers_and_topics_after_discovery(ros):
    description = ros.start("robot_state_publisher")
    kinematics = ros.start("kinematics_server")
    fk = ros.node.create_client(GetPositionFK, names.COMPUTE_FK)
    ros.wait_for_service(fk, kinematics)
    assert ros.spin_until(lambda: ros.node.count_publishers(names.ROBOT_DESCRIPTION) > 0,
                          20.0), description.tail()

    result, _ = ros.run_cli("fk", *Q_ZERO, "--link", "flange", "--timeout", "10")
    assert result.returncode == EXIT_OK, result.stderr
    assert result.stdout.startswith("flange") and "position [" in result.stdout

    result, _ = ros.run_cli("topics", "--timeout", "10")
    assert result.returncode == EXIT_OK, result.stderr
    listed = {line.split()[0] for line in result.stdout.splitlines()}
    assert {"/robot_description", "/rosout", "/parameter_events"} <= listed, result.stdout
    result, _ = ros.run_cli("topics", "echo", "/robot_description", "--timeout", "10")
    assert result.returncode == EXIT_OK, result.stderr
    assert "<robot" in result.stdout


def test_control_lists_and_switches_the_controllers_as_ros2_control_does(ros):
    sim = ros.start("sim_robot")
    assert ros.spin_until(lambda: ros.node.count_publishers(names.JOINT_STATES) > 0,
                          20.0), sim.tail()
    result, _ = ros.run_cli("control", "list_controllers", "--timeout", "10")
    assert result.returncode == EXIT_OK, result.stderr
    rows = {line.split()[0]: line.split()[1:] for line in result.stdout.splitlines()}
    assert rows == {
        "joint_trajectory_controller": ["joint_trajectory_controller/JointTrajectoryController",
                                        "active"],
        "joint_state_broadcaster": ["joint_state_broadcaster/JointStateBroadcaster", "active"]}
    switch = ("control", "switch_controllers", "--deactivate", "joint_trajectory_controller",
              "--strict", "--timeout", "10")
    result, _ = ros.run_cli(*switch)
    assert result.returncode == EXIT_OK and "Successfully" in result.stdout, result.stderr
    result, _ = ros.run_cli(*switch)
    assert result.returncode == EXIT_ERROR, result.stdout
    assert "can not be deactivated since it is not active" in result.stderr
    result, _ = ros.run_cli("control", "list_hardware_interfaces", "--timeout", "10")
    assert result.returncode == EXIT_OK, result.stderr
    assert "\tjoint_a1/position [available] [unclaimed]" in result.stdout.splitlines()
    result, _ = ros.run_cli("control", "switch_controllers", "--activate",
                            "joint_trajectory_controller", "--timeout", "10")
    assert result.returncode == EXIT_OK, result.stderr
    result, _ = ros.run_cli("control", "list_controllers", "--timeout", "10")
    assert "joint_trajectory_controller" in result.stdout and \
        "inactive" not in result.stdout, result.stdout
