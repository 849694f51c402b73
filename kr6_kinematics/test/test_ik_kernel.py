"""The C branch enumeration of the single-pose IK equals its Python reference bit for bit.

``ScalarSolver.solve`` runs :mod:`kr6_kinematics._ik_kernel`; ``entries_reference`` is
the Python formulation it translates. Equal means the same entries in the same order
with the same floats (compared by ``repr``, which round-trips every double exactly):
random poses and seeds, with and without out-of-limit branches, for no tool, a
translated tool and a rotated one, at the wrist, shoulder and elbow singularities,
and for poses out of reach.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from kr6_description import Tool, default_model
from kr6_description.poses import rotation_x, rotation_z
from kr6_kinematics import Kinematics
from kr6_kinematics._ik_kernel import Kernel
from kr6_kinematics.ik import BRANCHES, IKSolution, _rows
from kr6_kinematics.fk import compose

SEED = 23
N_RANDOM = 3_000
#: How far (rad) beyond the joint limits the random configurations reach.
BEYOND_LIMITS = 0.3


def _tilted_tool() -> Tool:
    X_FT = np.eye(4)
    X_FT[:3, :3] = rotation_x(0.4) @ rotation_z(-1.1)
    X_FT[:3, 3] = [0.05, -0.02, 0.2]
    return Tool("tilted", X_FT)


def _robots() -> list[Kinematics]:
    model = default_model()
    shifted = np.eye(4)
    shifted[:3, 3] = [0.0, 0.03, 0.15]
    return [Kinematics(model, Tool("none", np.eye(4))),
            Kinematics(model, Tool("shifted", shifted)), Kinematics(model, _tilted_tool())]


def _both(kin: Kinematics, X: np.ndarray, seed, include: bool, link: str = "tool0"):
    """(C, reference) enumerations of pose X (4x4) of ``link`` (tool0 or flange)."""
    solver, g = kin._ik, kin.geometry
    target = kin._pose_values(X)
    tool = link == "tool0"
    X_BF = compose(target, g.X_TF, g.tool_kind) if tool else target
    seed = [float(x) for x in seed]
    return (solver._entries(X_BF, target, tool, seed, include),
            solver.entries_reference(X_BF, target, tool, seed, include))


def _fields(solution: IKSolution) -> str:
    assert type(solution) is IKSolution
    q = solution.q
    assert q.dtype == np.float64 and q.shape == (6,) and not q.flags.writeable
    return repr((q.tolist(), solution.within_limits, solution.branch,
                 solution.distance_to_seed, solution.residual_translation,
                 solution.residual_rotation))


def _assert_identical(kin: Kinematics, X: np.ndarray, seed, link: str = "tool0") -> None:
    """Entries, then the solution objects built from the sorted entries, identical."""
    for include in (False, True):
        fast, reference = _both(kin, X, seed, include, link)
        assert repr(fast) == repr(reference)
        entries = sorted(fast[0])
        built = kin._ik._solutions(entries)
        expected = kin._ik.solutions_reference(entries)
        assert list(map(_fields, built)) == list(map(_fields, expected))


@pytest.mark.parametrize("robot", range(3), ids=["no tool", "translated tool", "rotated tool"])
def test_random_poses_and_seeds_bit_identical(robot):
    kin = _robots()[robot]
    assert kin.geometry.tool_kind == robot
    rng = np.random.default_rng(SEED + robot)
    model = kin.model
    Q = rng.uniform(model.q_min - BEYOND_LIMITS, model.q_max + BEYOND_LIMITS, (N_RANDOM, 6))
    seeds = rng.uniform(model.q_min, model.q_max, (N_RANDOM, 6))
    found = 0
    for k, (q, seed) in enumerate(zip(Q, seeds)):
        link = "flange" if k % 2 else "tool0"
        X = kin.forward_kinematics(q, link)
        _assert_identical(kin, X, seed, link)
        found += bool(_both(kin, X, seed, False, link)[0][0])
    assert found > N_RANDOM // 2          # most poses have solutions within limits


def test_singular_poses_bit_identical():
    kin = _robots()[0]
    wrist = np.array([0.3, -0.4, 0.5, 0.7, 0.0, -0.2])
    _assert_identical(kin, kin.forward_kinematics(wrist), [0.3, -0.4, 0.5, 1.1, 0.0, 0.0])
    for q3 in kin.elbow_singular_q3:
        elbow = np.array([0.2, -0.3, q3, 0.4, 0.6, 0.1])
        _assert_identical(kin, kin.forward_kinematics(elbow), elbow)
    shoulder = np.eye(4)
    shoulder[:3, 3] = [0.0, 0.0, 1.2 - kin.model.d[5]]
    fast, _ = _both(kin, shoulder, [0.7, 0, 0, 0, 0, 0], True)
    assert "shoulder" in fast[2]
    _assert_identical(kin, shoulder, [0.7, 0, 0, 0, 0, 0])
    _assert_identical(kin, shoulder, [9.0, 0, 0, -9.0, 0, 0])      # seeds beyond the limits


def test_unreachable_poses_bit_identical():
    kin = _robots()[0]
    for x in (3.0, 0.0, -2.5):
        X = np.eye(4)
        X[:3, 3] = [x, 0.0, 0.675]
        fast, reference = _both(kin, X, [0.0] * 6, True)
        assert repr(fast) == repr(reference)
    X = np.eye(4)
    X[0, 3] = 3.0
    entries, out_of_reach_by, _, n_branches = _both(kin, X, [0.0] * 6, False)[0]
    assert entries == [] and n_branches == 0 and 1.0 < out_of_reach_by < math.inf


def test_kernel_refuses_malformed_arguments():
    kin = _robots()[0]
    constants = kin._ik.kernel_constants()
    with pytest.raises(ValueError, match="expected 69 values"):
        Kernel(constants[:-1], IKSolution, BRANCHES, _rows)
    with pytest.raises(TypeError, match="'q' is not a slot"):
        Kernel(constants, type("NoSlots", (), {"q": 1}), BRANCHES, _rows)
    with pytest.raises(ValueError, match="8 branch names"):
        Kernel(constants, IKSolution, BRANCHES[:7], _rows)
    kernel = Kernel(constants, IKSolution, BRANCHES, _rows)
    with pytest.raises(RuntimeError, match="not initialised"):
        Kernel.__new__(Kernel).solutions([])
    with pytest.raises(TypeError, match="entry 0 is not an entry"):
        kernel.solutions([(False, 0.0, 0, (0.0,) * 5, 0.0, 0.0)])
    with pytest.raises(ValueError, match="branch 8"):
        kernel.solutions([(False, 0.0, 8, (0.0,) * 6, 0.0, 0.0)])
    assert kernel.solutions([]) == ()
    pose = kin._pose_values(np.eye(4))
    with pytest.raises(ValueError, match="seed: expected 6 values"):
        kernel.entries(pose, pose, False, [0.0] * 5, False)
    with pytest.raises(TypeError):
        kernel.entries(pose, pose, False, ["a"] * 6, False)
    with pytest.raises(TypeError, match="X_BF: expected a sequence of 12 floats"):
        kernel.entries(None, pose, False, [0.0] * 6, False)
    with pytest.raises(TypeError):
        kernel.entries(pose, pose, False)
