"""Node processes: start a workspace node as its own process, log it, stop it cleanly."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

#: Console scripts of the stack and the module each runs.
NODE_MODULES = {
    "robot_state_publisher": "kr6_description.robot_state_publisher",
    "kinematics_server": "kr6_kinematics.kinematics_server",
    "motion_server": "kr6_kinematics.motion_server",
    "dynamics_server": "kr6_dynamics.dynamics_server",
    "sim_robot": "kr6_dynamics.sim_robot",
    "kr6_record": "kr6_bringup_scripts.bag.recorder",
    "kr6_replay": "kr6_bringup_scripts.bag.player",
    "foxglove_bridge": "kr6_bringup_scripts.foxglove_bridge",
}

SIGINT_GRACE_S = 5.0
SIGTERM_GRACE_S = 2.0


class NodeStartError(RuntimeError):
    """A node process could not be started or exited early."""


def node_command(node: str, ros_args: list[str] | None = None,
                 args: list[str] | None = None) -> list[str]:
    """Command line running ``node`` with the current interpreter (no `ros2 run`)."""
    if node not in NODE_MODULES:
        raise NodeStartError(f"unknown node '{node}' (known: {', '.join(NODE_MODULES)})")
    cmd = [sys.executable, "-m", NODE_MODULES[node], *(args or [])]
    if ros_args:
        cmd += ["--ros-args", *ros_args]
    return cmd


@dataclass
class NodeProcess:
    """One node running as a child process, its output in ``log_path``."""

    name: str
    cmd: list[str]
    env: dict[str, str]
    log_path: Path
    popen: subprocess.Popen | None = field(default=None, repr=False)
    started_at: float = 0.0

    @classmethod
    def start(cls, name: str, cmd: list[str], env: dict[str, str], log_dir: Path,
              detach: bool = False, pass_fds: tuple[int, ...] = ()) -> "NodeProcess":
        """Start ``cmd``; ``detach`` puts it in its own session (survives this process).

        ``pass_fds`` are inherited by the child (a domain lease stays held while it runs).
        """
        log_dir.mkdir(parents=True, exist_ok=True)
        log_path = log_dir / f"{name}.log"
        proc = cls(name=name, cmd=cmd, env=env, log_path=log_path)
        with open(log_path, "ab") as log:
            proc.popen = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT,
                                          stdin=subprocess.DEVNULL,
                                          start_new_session=detach, pass_fds=pass_fds)
        proc.started_at = time.monotonic()
        return proc

    @property
    def pid(self) -> int:
        return self.popen.pid if self.popen else -1

    def alive(self) -> bool:
        return self.popen is not None and self.popen.poll() is None

    def tail(self, lines: int = 20) -> str:
        """The last lines of the node's log."""
        try:
            text = self.log_path.read_text(errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-lines:])

    def wait_for_log(self, *texts: str, timeout_s: float) -> None:
        """Wait (bounded) until every text is in the log; NodeStartError with the log's
        tail if they are not there in time or the process ends first."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                log = self.log_path.read_text(errors="replace")
            except OSError:
                log = ""
            if all(t in log for t in texts):
                return
            if not self.alive():
                break
            time.sleep(0.05)
        raise NodeStartError(f"{self.name}: {texts} not in its log within {timeout_s} s "
                             f"(alive={self.alive()}):\n{self.tail(40)}")

    def wait_exit(self, timeout_s: float) -> int:
        """Wait (bounded) for the process to end on its own; its return code (TimeoutError
        with the log's tail if it is still running)."""
        assert self.popen is not None
        try:
            return self.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise TimeoutError(f"{self.name} still running after {timeout_s} s:\n"
                               f"{self.tail(40)}") from None

    def stop(self, grace_s: float = SIGINT_GRACE_S) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL, each after a bounded grace period."""
        if self.popen is None:
            return None
        for sig, wait_s in ((signal.SIGINT, grace_s), (signal.SIGTERM, SIGTERM_GRACE_S),
                            (signal.SIGKILL, SIGTERM_GRACE_S)):
            if self.popen.poll() is not None:
                break
            try:
                self.popen.send_signal(sig)
            except ProcessLookupError:
                break
            try:
                self.popen.wait(timeout=wait_s)
            except subprocess.TimeoutExpired:
                continue
        return self.popen.poll()


def stop_pid(pid: int, grace_s: float = SIGINT_GRACE_S) -> bool:
    """Stop a process that is not our child (``./kr6 down``): SIGINT, SIGTERM, SIGKILL."""
    for sig, wait_s in ((signal.SIGINT, grace_s), (signal.SIGTERM, SIGTERM_GRACE_S),
                        (signal.SIGKILL, SIGTERM_GRACE_S)):
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            return True
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            if not pid_alive(pid):
                return True
            time.sleep(0.05)
    return not pid_alive(pid)


def pid_alive(pid: int) -> bool:
    """True if ``pid`` runs and is not a zombie."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as stat:
            return stat.read().split(") ", 1)[1][0] != "Z"
    except OSError:
        return False

