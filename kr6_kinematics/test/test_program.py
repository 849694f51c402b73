"""The B7 milling program file: loads, plans within the limits, mirrors the thesis."""

from __future__ import annotations

import numpy as np
import pytest

from kr6_kinematics.kinematics import Kinematics
from kr6_kinematics.motion import MotionPlanner, MotionSegment, SegmentType
from kr6_kinematics.program import ProgramError, load_program, program_path

LIMIT_TOL = 1e-6
CIRCLE_RADIUS_M = 0.04
RADIUS_TOL_M = 1e-5


def test_b7_program_structure():
    program = load_program()
    assert program.tool == "milling_spindle"
    np.testing.assert_allclose(program.start_joints, [0, 0, 0, 0, np.pi / 2, 0])
    routines = [s.routine for s in program.steps]
    assert list(dict.fromkeys(routines)) == ["circleA", "circleB", "triangle", "circleC",
                                             "circleD", "endpos"]
    kinds = [s.instruction for s in program.steps]
    assert kinds.count("MoveC") == 8 and kinds.count("MoveJ") == 4
    assert {s.zone for s in program.steps} == {"fine", "z100"}
    circ = [s.segment for s in program.steps if s.segment.type == SegmentType.CIRC]
    for segment in circ:
        assert segment.p_via[2] == 0.2 and segment.X_BT[2, 3] == 0.2
    # Orientation: the flange's at the B7 start configuration.
    R = Kinematics().forward_kinematics(program.start_joints, "flange")[:3, :3]
    for step in program.steps:
        np.testing.assert_array_equal(step.segment.X_BT[:3, :3], R)


def test_b7_program_plans_within_limits_and_circles_are_round():
    program = load_program()
    kin = Kinematics(tool=program.tool)
    planner = MotionPlanner(kin)
    plan = planner.plan([MotionSegment.ptp(joint_target=program.start_joints),
                         *program.segments], program.start_joints)
    model = kin.model
    assert np.all(np.abs(plan.v) <= model.v_max * (1 + LIMIT_TOL))
    assert np.all(np.abs(plan.a) <= model.a_max * (1 + LIMIT_TOL))
    assert np.all(model.within_limits(plan.q))
    p = kin.forward_kinematics_batch(plan.q)[:, :3, 3]
    for centre in ([0.7, 0.2433], [1.025, 0.2], [0.7, -0.2433], [1.025, -0.2]):
        on_plate = (np.abs(p[:, 2] - 0.2) < 1e-9) & ~plan.blend
        near = on_plate & (np.hypot(p[:, 0] - centre[0], p[:, 1] - centre[1]) < 0.05)
        r = np.hypot(p[near, 0] - centre[0], p[near, 1] - centre[1])
        assert len(r) > 10
        circle = r > CIRCLE_RADIUS_M - 0.001
        np.testing.assert_allclose(r[circle], CIRCLE_RADIUS_M, atol=RADIUS_TOL_M)


def test_malformed_programs_name_the_step(tmp_path):
    text = program_path().read_text()
    cases = {"[MoveL, tp0, vmax, z100]": ("[MoveX, tp0, vmax, z100]", "unknown instruction"),
             "[MoveL, tp1, vmax, fine]": ("[MoveL, tp9, vmax, fine]", "unknown target 'tp9'"),
             "[MoveC, tp2, tp3, vmax, fine]": ("[MoveC, tp2, tp3, fast, fine]",
                                               "speed 'fast'"),
             "[MoveJ, tp1, vmax, fine]": ("[MoveJ, tp1, vmax, z-5]", "zone 'z-5'")}
    for old, (new, message) in cases.items():
        bad = tmp_path / "bad.yaml"
        bad.write_text(text.replace(old, new, 1))
        with pytest.raises(ProgramError, match=message):
            load_program(bad)
    with pytest.raises(ProgramError, match="not valid YAML"):
        bad.write_text("main: [unclosed")
        load_program(bad)
