import os
import sys
from pathlib import Path

from setuptools import Extension, find_packages, setup

package_name = "kr6_kinematics"
#: Libraries of the MoveIt services' take and answer in C (_moveit_io.c).
MOVEIT_IO_LIBRARIES = ("rcl", "rcutils", "rosidl_runtime_c", "moveit_msgs__rosidl_generator_c",
                       "geometry_msgs__rosidl_generator_c")


def _ros_prefixes() -> list[Path]:
    """AMENT_PREFIX_PATH (the workspace's moveit_msgs first) and this Python's prefix
    (the pip-installed Jazzy)."""
    candidates = [*os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep), sys.prefix]
    return [Path(p) for p in dict.fromkeys(filter(None, candidates)) if Path(p).is_dir()]


def _include_dirs() -> list[str]:
    """include/<package> of every ROS prefix (rosidl's C headers nest one level deeper)."""
    return [str(d) for prefix in _ros_prefixes() if (prefix / "include").is_dir()
            for d in sorted((prefix / "include").iterdir()) if d.is_dir()]


def _library_dirs() -> list[str]:
    """The lib/ of every prefix that holds one of MOVEIT_IO_LIBRARIES."""
    return [str(prefix / "lib") for prefix in _ros_prefixes()
            if any((prefix / "lib" / f"lib{name}.so").is_file()
                   for name in MOVEIT_IO_LIBRARIES)]


setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={"": ["programs/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    # The IK branch enumeration in C: no fused multiply-adds and glibc's sin/cos/atan2,
    # as in Python's math module, so that it matches ik.py's reference bit for bit.
    ext_modules=[Extension("kr6_kinematics._ik_kernel", ["kr6_kinematics/_ik_kernel.c"],
                           extra_compile_args=["-O2", "-ffp-contract=off", "-fno-builtin",
                                               "-fno-fast-math"]),
                 # kinematics_server's MoveIt services taken and answered on rcl:
                 # _moveit_io.c says why.
                 Extension("kr6_kinematics._moveit_io", ["kr6_kinematics/_moveit_io.c"],
                           include_dirs=_include_dirs(), library_dirs=_library_dirs(),
                           runtime_library_dirs=_library_dirs(),
                           libraries=list(MOVEIT_IO_LIBRARIES),
                           extra_compile_args=["-O2"])],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="kr6 developers",
    maintainer_email="kr6@example.com",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": [
            "kinematics_server = kr6_kinematics.kinematics_server:main",
            "motion_server = kr6_kinematics.motion_server:main",
        ],
    },
)
