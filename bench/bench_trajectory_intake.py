"""``./kr6 bench trajectory_intake``: what sim_robot's joint_trajectory_controller pays
to take a trajectory from ``joint_trajectory_controller/joint_trajectory`` (core, no
DDS).

Per size: the message path (``rclpy`` deserialization into a JointTrajectory, then
``conversions.trajectory_fields`` and ``validate_trajectory``; what the
FollowJointTrajectory action still does, the baseline measured in the same run)
against the raw path sim_robot's topic takes (``trajectory_fields_from_cdr`` on the
CDR bytes, then the same validation). The windows are motion_server's: 0.25 s on the
wall clock, 6 s on simulated time (``./kr6 up --sim-time``); the fast sim runs about
50x real time, so a window taken in more than a few ms of wall time is taken seconds
of simulated time late, and with one every 2 s the callback fell behind (a CI run of
test_sim_time: the robot left the path by 735 mm). Targets for the 6 s window: <= 1 ms
(1/80 of its 4 s lead at 50x) and 10x the message path or better. Each figure is the
fastest of several repeats.
"""

from __future__ import annotations

import numpy as np
from rclpy.serialization import deserialize_message
from trajectory_msgs.msg import JointTrajectory

from bench_kinematics_core import Measurement, _fastest
from kr6_description.model import default_model
from kr6_description.ros.conversions import (trajectory_cdr, trajectory_fields,
                                             trajectory_fields_from_cdr)
from kr6_dynamics.joint_trajectory import validate_trajectory

SEED = 5
SAMPLE_DT = 0.004
BRAKE_SAMPLES = 50
#: (name, seconds of plan per window) of motion_server's windows, and a long upload.
SIZES = (("wall-clock window (0.25 s)", 0.25), ("sim-time window (6 s)", 6.0),
         ("60 s trajectory", 60.0))
SIM_WINDOW_TARGET_MS = 1.0
RATIO_TARGET = 10.0


def _window(seconds: float) -> bytes:
    model = default_model()
    n = int(round(seconds / SAMPLE_DT)) + BRAKE_SAMPLES
    rng = np.random.default_rng(SEED)
    mid = 0.5 * (model.q_min + model.q_max)
    q = mid + 0.1 * rng.uniform(-1, 1, (n, 6))
    return trajectory_cdr(list(model.joint_names), 1234.5, np.arange(n) * SAMPLE_DT, q,
                          rng.normal(size=(n, 6)), rng.normal(size=(n, 6)))


def run() -> list[Measurement]:
    model = default_model()
    kw = dict(controller_joints=list(model.joint_names), q_min=model.q_min,
              q_max=model.q_max, now=0.0, allow_nonzero_velocity_at_end=True)

    def validate(fields):
        names, stamp, *rest = fields
        return validate_trajectory(names, stamp, *rest, **kw)

    out = []
    for name, seconds in SIZES:
        data = _window(seconds)
        points = validate(trajectory_fields_from_cdr(data))
        same = validate(trajectory_fields(deserialize_message(data, JointTrajectory)))
        assert all(np.array_equal(getattr(points, f), getattr(same, f))
                   for f in ("t", "q", "v", "a", "has_v", "has_a"))
        message_ms = 1e3 * _fastest(lambda: validate(trajectory_fields(
            deserialize_message(data, JointTrajectory))))
        raw_ms = 1e3 * _fastest(lambda: validate(trajectory_fields_from_cdr(data)))
        ratio = message_ms / raw_ms
        sim = seconds == 6.0
        out += [
            Measurement(f"{name}: {len(points.t)} points, {len(data) / 1e3:.0f} kB",
                        len(points.t), "points"),
            Measurement("  message path (baseline)", message_ms, "ms"),
            Measurement("  CDR path (sim_robot's topic)", raw_ms, "ms",
                        f"<= {SIM_WINDOW_TARGET_MS:g} ms" if sim else None,
                        raw_ms <= SIM_WINDOW_TARGET_MS if sim else None),
            Measurement("  baseline / CDR path", ratio, "x",
                        f">= {RATIO_TARGET:g}x" if sim else None,
                        ratio >= RATIO_TARGET if sim else None),
        ]
    return out


def main() -> None:
    print("== joint_trajectory_controller: taking a trajectory from the topic ==")
    failed = []
    for measurement in run():
        print(measurement.line())
        if measurement.passed is False:
            failed.append(measurement.name.strip())
    print("all targets met" if not failed else f"targets missed: {', '.join(failed)}")


if __name__ == "__main__":
    main()
