"""Starting a node loads what it needs and no more (start-up time and memory per node)."""

from __future__ import annotations

import subprocess
import sys

import pytest

#: The module of every node of ``./kr6 up`` and of the recorder and player.
NODE_MODULES = (
    "kr6_description.robot_state_publisher",
    "kr6_kinematics.kinematics_server",
    "kr6_kinematics.motion_server",
    "kr6_dynamics.dynamics_server",
    "kr6_dynamics.sim_robot",
    "kr6_bringup_scripts.foxglove_bridge",
    "kr6_bringup_scripts.bag.recorder",
    "kr6_bringup_scripts.bag.player",
)
IMPORT_TIMEOUT_S = 120.0


@pytest.mark.parametrize("module", NODE_MODULES)
def test_a_node_does_not_import_scipy_spatial_at_start(module):
    """``import scipy.spatial`` takes 0.23 s and 35 MB of resident memory per process;
    scipy's ``Rotation`` is loaded at first use (``kr6_description.poses.scipy_rotation``),
    which most nodes never reach (their single-pose conversions are hand-written)."""
    code = (f"import sys, {module}; "
            f"assert 'scipy.spatial' not in sys.modules, 'scipy.spatial imported'")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=IMPORT_TIMEOUT_S)


def test_scipy_rotation_is_loaded_at_first_use():
    """One triple takes the float path; a batch loads scipy, once."""
    code = ("import sys; from kr6_description import poses; "
            "R = poses.rotation_from_rpy([0.1, 0.2, 0.3]); "
            "assert 'scipy.spatial' not in sys.modules, 'one triple imported scipy'; "
            "R = poses.rotation_from_rpy([[0.1, 0.2, 0.3], [0.0, 0.1, 0.2]]); "
            "assert 'scipy.spatial' in sys.modules, 'a batch did not import scipy'; "
            "assert poses.scipy_rotation() is poses.scipy_rotation()")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=IMPORT_TIMEOUT_S)
